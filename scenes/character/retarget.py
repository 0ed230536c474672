"""The SMPL-X motion carried onto a rig's bones.

Both skeletons are first put in one frame: the rig's bind pose turned so its up (pelvis to
head) and its left (right to left shoulder) are SMPL-X's (+y, +x), and scaled uniformly to the
SMPL-X body's height (a character's absolute size is not to be trusted: the Mixamo fixture's
bind pose is 0.22 units tall). Then each mapped bone gets a rest correction A_k: the rotation
that turns its bind-pose direction(s) towards its mapped children onto SMPL-X's rest (T-pose)
directions — the minimal rotation for one child, the best fit (Kabsch) for several. At frame t
the bone's rotation is Δ_k(t) = R_j(t) · A_k, R_j the world rotation of its SMPL-X joint's frame,
so every mapped bone points where SMPL-X's does and twists with it. Bones that map to no joint
(CC's share bones, spine extras, finger tips) turn with their parent; twist bones (a `Twist` in
their name) take the twist, about their bone, of the next mapped joint down the limb, in
proportion to where they sit along it (none at the parent joint, all at the child's).

Fit (the default, as TRUMANS B.4 matched each character's bone lengths to the actor's): every
mapped joint is placed on the SMPL-X joint of the sequence's betas, so the rig's hands and feet
are where the body's are and contacts survive; an unmapped bone keeps its offset from its parent
(turned by the parent's correction, at the uniform scale). What it keeps: the mesh around each
bone, which moves rigidly with it (proportions of limbs' girth, hands, head). `fit: none`
keeps the rig's own bone lengths (uniformly scaled): only the root follows the SMPL-X pelvis.
"""
import numpy as np

from scenes import exact_math
from scenes.body.smplx_layout import JOINT_INDEX, PARENTS

FITS = ("skeleton", "none")


# Every product below goes through scenes/exact_math.py (no BLAS, no LAPACK): the rig's pose has
# the same bits under any thread count and CPU kernel, as the SMPL-X body's (tests/test_same_bits.py).

def _norm(v):
    return np.sqrt(exact_math.dot(v, v))


def _unit(v):
    return v / _norm(v)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _axis_angle(axis, angle):
    """(..., 3, 3) rotations by `angle` (...) about the unit `axis` (3,): Rodrigues' formula,
    term by term (scipy's Rotation orthogonalises through LAPACK)."""
    angle = np.asarray(angle, np.float64)
    c, s, t = np.cos(angle), np.sin(angle), 1 - np.cos(angle)
    x, y, z = axis
    return np.stack([np.stack([c + t * x * x, t * x * y - s * z, t * x * z + s * y], -1),
                     np.stack([t * x * y + s * z, c + t * y * y, t * y * z - s * x], -1),
                     np.stack([t * x * z - s * y, t * y * z + s * x, c + t * z * z], -1)], -2)


def twist_angle(rotation, axis):
    """(...,) the twist of (..., 3, 3) rotations about the unit axis (swing-twist split): twice
    atan2(q_v . axis, q_w) for their quaternion, written in the matrix's entries."""
    v = np.stack([rotation[..., 2, 1] - rotation[..., 1, 2], rotation[..., 0, 2] - rotation[..., 2, 0],
                  rotation[..., 1, 0] - rotation[..., 0, 1]], -1)
    trace = rotation[..., 0, 0] + rotation[..., 1, 1] + rotation[..., 2, 2]
    return 2 * np.arctan2(exact_math.dot(v, axis), 1 + trace)


def _frame(primary, secondary):
    """Rows: an orthonormal frame whose first axis is along `primary`, the second in the plane
    of `secondary`."""
    first = _unit(primary)
    second = _unit(secondary - exact_math.dot(secondary, first) * first)
    return np.stack([first, second, _cross(first, second)])


def _turn(sources, targets):
    """The rotation taking the source directions onto the target ones: the minimal one for one
    pair; for several, the one taking the frame of their mean direction and the first-minus-last
    difference onto the targets' (both sets built alike, so a rig shaped as SMPL-X maps exactly)."""
    if len(sources) == 1:
        a, b = _unit(sources[0]), _unit(targets[0])
        axis, cos = _cross(a, b), float(exact_math.dot(a, b))
        if _norm(axis) < 1e-12:
            return np.eye(3) if cos > 0 else _axis_angle(_unit(_cross(a, [1.0, 0, 0]) + 1e-9), np.pi)
        return _axis_angle(_unit(axis), np.arctan2(_norm(axis), cos))
    def frame(vectors):
        units = [_unit(v) for v in vectors]
        return _frame(sum(units), units[0] - units[-1])
    return exact_math.matmul(frame(targets).T, frame(sources))


class Retarget:
    """A rig (CharacterSkin + bone map) set up against the SMPL-X rest skeleton of one betas;
    `pose(world_rot, joints)` gives the rig's skinning matrices per frame."""

    def __init__(self, skin, bone_map, rest_joints, fit="skeleton"):
        self.skin, self.bone_map, self.fit = skin, dict(bone_map), fit
        self.joint_of = {bone: joint for joint, bone in self.bone_map.items()}
        parents = skin.parents
        self.order = self._topological(parents)
        bind = skin.bind
        positions = bind[:, :3, 3]
        smplx = np.asarray(rest_joints, np.float64)
        b = {name: positions[self.bone_map[JOINT_INDEX[name]]] for name in
             ("pelvis", "head", "left_shoulder", "right_shoulder", "left_hip", "right_hip", "left_ankle", "right_ankle")}
        s = {name: smplx[JOINT_INDEX[name]] for name in b}
        rig_frame = _frame(b["head"] - b["pelvis"], b["left_shoulder"] - b["right_shoulder"] + b["left_hip"] - b["right_hip"])
        body_frame = _frame(s["head"] - s["pelvis"], s["left_shoulder"] - s["right_shoulder"] + s["left_hip"] - s["right_hip"])
        turn = exact_math.matmul(body_frame.T, rig_frame)  # the rig's up and left onto SMPL-X's
        up = body_frame[0]
        rig_height = exact_math.dot(exact_math.matrix_vector(turn, b["head"] - (b["left_ankle"] + b["right_ankle"]) / 2), up)
        body_height = exact_math.dot(s["head"] - (s["left_ankle"] + s["right_ankle"]) / 2, up)
        self.scale = float(body_height / rig_height)
        self.to_body = self.scale * turn                     # bind space -> SMPL-X model axes (no offset)
        self.bind_positions = exact_math.matrix_vector(self.to_body, positions)  # p~_k
        self.corrections = self._corrections(smplx)
        self.rest = self._rest_positions(smplx)
        self.twists = self._twists()
        self.anchors = [self._anchor(k) for k in range(len(self.order))]  # walked once, read per frame block
        # each bone's rest offset from its anchor in the anchor's bind-aligned frame (Δ applies to it)
        self.offsets = np.zeros_like(self.rest)
        for k in self.placement[1:]:
            anchor = self.anchors[k]
            self.offsets[k] = exact_math.matrix_vector(self.corrections[anchor].T, self.rest[k] - self.rest[anchor])

    @staticmethod
    def _topological(parents):
        order, seen = [], set()

        def visit(k):
            if k in seen:
                return
            if parents[k] >= 0:
                visit(parents[k])
            seen.add(k)
            order.append(k)
        for k in range(len(parents)):
            visit(k)
        return order

    def _mapped_children(self, joint):
        return [c for c in range(len(PARENTS)) if PARENTS[c] == joint and c in self.bone_map]

    def _corrections(self, smplx):
        """A_k per bone (3, 3): mapped bones from their children's directions, others their
        parent's (the root's: identity)."""
        out = np.tile(np.eye(3), (len(self.order), 1, 1))
        p = self.bind_positions
        for k in self.order:
            joint = self.joint_of.get(k)
            children = [] if joint is None else self._mapped_children(joint)
            if children:
                sources = [p[self.bone_map[c]] - p[k] for c in children]
                targets = [smplx[c] - smplx[joint] for c in children]
                out[k] = _turn(sources, targets)
            elif self.skin.parents[k] >= 0:
                out[k] = out[self.skin.parents[k]]
        return out

    def _anchor(self, k):
        """Where bone k is placed from: the nearest mapped ancestor for a mapped bone (unmapped
        bones between two mapped ones, as CC's Pelvis between Hip and Thigh, do not bend the
        limb), the parent otherwise; the pelvis bone is placed on the SMPL-X pelvis, and the
        bones above it (a rig's root bone) from it."""
        pelvis, parents = self.bone_map[0], self.skin.parents
        if k == pelvis:
            return None
        if k in self.ancestors_of_pelvis:
            return pelvis
        a = parents[k]
        if k in self.joint_of:
            while a >= 0 and a not in self.joint_of:
                a = parents[a]
        return a

    def _rest_positions(self, smplx):
        """The fitted (or kept) rest skeleton in SMPL-X's model frame, T-pose. Fitted: mapped
        joints on SMPL-X's. Kept: each mapped bone at its own (scaled) length from its anchor,
        along SMPL-X's rest direction there, so its posed direction is SMPL-X's."""
        p, pelvis = self.bind_positions, self.bone_map[0]
        self.ancestors_of_pelvis = set()
        a = self.skin.parents[pelvis]
        while a >= 0:
            self.ancestors_of_pelvis.add(a)
            a = self.skin.parents[a]
        self.placement = [pelvis] + [k for k in self.order if k != pelvis]  # the pelvis first: all hang from it
        rest = np.zeros_like(p)
        for k in self.placement:
            joint, anchor = self.joint_of.get(k), self._anchor(k)
            if anchor is None or (joint is not None and self.fit == "skeleton"):
                rest[k] = smplx[joint]
            elif joint is not None:
                direction = _unit(smplx[joint] - smplx[self.joint_of[anchor]])
                rest[k] = rest[anchor] + _norm(p[k] - p[anchor]) * direction
            else:
                rest[k] = rest[anchor] + exact_math.matrix_vector(self.corrections[anchor], p[k] - p[anchor])
        return rest

    def _twists(self):
        """{twist bone: (the limb bone it twists with, the next mapped bone down the limb, axis,
        fraction)}: a chain of twist bones (CC's Twist01 -> Twist02) all twist about their limb."""
        out = {}
        parents = self.skin.parents
        for k, name in enumerate(self.skin.joint_names):
            limb = parents[k]
            while limb >= 0 and limb not in self.joint_of and "twist" in self.skin.joint_names[limb].lower():
                limb = parents[limb]
            if k in self.joint_of or "twist" not in name.lower() or limb < 0 or limb not in self.joint_of:
                continue
            children = self._mapped_children(self.joint_of[limb])
            if len(children) != 1:
                continue
            child = self.bone_map[children[0]]
            bone = self.rest[child] - self.rest[limb]
            along = exact_math.dot(exact_math.matrix_vector(self.corrections[limb], self.bind_positions[k] -
                                                            self.bind_positions[limb]), bone)
            out[k] = (limb, child, _unit(bone), float(np.clip(along / exact_math.dot(bone, bone), 0.0, 1.0)))
        return out

    def rotations(self, world_rot):
        """Δ (T, K, 3, 3): each bone's rotation from the aligned bind pose at each frame."""
        world_rot = np.asarray(world_rot, np.float64)
        frames = len(world_rot)
        delta = np.empty((frames, len(self.order), 3, 3))
        for k in self.placement:
            joint, anchor = self.joint_of.get(k), self.anchors[k]
            if joint is not None:
                delta[:, k] = exact_math.matmul(world_rot[:, joint], np.broadcast_to(self.corrections[k], (frames, 3, 3)))
            else:
                delta[:, k] = delta[:, anchor]
        for k, (parent, child, axis, fraction) in self.twists.items():
            relative = exact_math.matmul(np.swapaxes(delta[:, parent], 1, 2), delta[:, child])
            twist = _axis_angle(axis, fraction * twist_angle(relative, axis))
            delta[:, k] = exact_math.matmul(delta[:, parent], twist)
        return delta

    def pose(self, world_rot, joints):
        """(skinning matrices (T, K, 3, 4) taking bind-space points to the SMPL-X model frame,
        joint positions (T, K, 3)) at frames of SMPL-X joint rotations and positions."""
        joints = np.asarray(joints, np.float64)
        delta = self.rotations(world_rot)
        frames = len(joints)
        x = np.empty((frames, len(self.order), 3))
        for k in self.placement:
            joint, anchor = self.joint_of.get(k), self.anchors[k]
            if anchor is None or (joint is not None and self.fit == "skeleton"):
                x[:, k] = joints[:, joint]
            else:
                x[:, k] = x[:, anchor] + exact_math.matrix_vector(delta[:, anchor], np.broadcast_to(
                    self.offsets[k], (frames, 3)))
        linear = exact_math.matmul(delta, np.broadcast_to(self.to_body, delta.shape))
        offset = x - exact_math.matrix_vector(delta, np.broadcast_to(self.bind_positions, x.shape))
        return np.concatenate([linear, offset[..., None]], -1), x
