"""The SMPL-X motion carried onto a rig's bones.

Both skeletons are first put in one frame: the rig's bind pose turned so its up (pelvis to
head) and its left (right to left shoulder) are SMPL-X's (+y, +x), and scaled uniformly to the
SMPL-X body's height (a character's absolute size is not to be trusted: the Mixamo fixture's
bind pose is 0.22 units tall). Then each mapped bone gets a rest correction A_k: the rotation
that turns its bind-pose direction(s) towards its mapped children onto SMPL-X's rest (T-pose)
directions — the minimal rotation for one child, the best fit (Kabsch) for several. At frame t
the bone's rotation is Δ_k(t) = R_j(t) · A_k, R_j the world rotation of its SMPL-X joint's frame,
so every mapped bone points where SMPL-X's does and twists with it (with the fit, the bone's
rest map is F_k · S_k, a frame and a stretch, F_k = A_k on limbs: `_frames_and_stretches`). Bones that map to no joint
(CC's share bones, spine extras, finger tips) turn with their parent; twist bones (a `Twist` in
their name) take the twist, about their bone, of the next mapped joint down the limb, in
proportion to where they sit along it (none at the parent joint, all at the child's).

Fit (the default, as TRUMANS B.4 matched each character's bone lengths to the actor's): every
mapped joint is placed on the SMPL-X joint of the sequence's betas, so the rig's hands and feet
are where the body's are and contacts survive, and each bone's mesh is stretched along it to the
new length (the trunk's sheared onto SMPL-X's spine: see `_frames_and_stretches`), so a bone's
far end meets its child's near end; an unmapped bone keeps its offset from its parent (mapped as
the parent's mesh is). What it keeps: limbs' girth, hands' and head's shape. Where bones moved
by different amounts fold the skin between them at the rest pose, the folds are unfolded once
(unfold.py): `vertices` are the bind vertices every pose skins. `fit: none` keeps
the rig's own bone lengths (uniformly scaled), each bone rigid: only the root follows the SMPL-X
pelvis.
"""
import numpy as np

from scenes import exact_math
from scenes.body.smplx_layout import JOINT_INDEX, PARENTS

from .skinning import dominant_joint, skin_vertices
from .unfold import unfolded_vertices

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


def _outer(a, b):
    return a[:, None] * b[None, :]


def _polar_rotation(h):
    """The rotation nearest the (3, 3) matrix h (its polar factor), by Newton's iteration
    R <- (R + R^-T) / 2 in elementwise arithmetic (LAPACK's SVD would not give the same bits
    under every kernel); None when h is singular or its factor a reflection."""
    det = exact_math.determinant_3x3(h)
    if not det > 1e-12 * float(exact_math.dot(h.ravel(), h.ravel())) ** 1.5:
        return None
    r = h / np.cbrt(det)
    for _ in range(60):  # quadratic once close; a fixed count keeps the bits schedule-free
        r = (r + exact_math.inverse_3x3(r).T) / 2
    return r


def _turn(sources, targets):
    """The rotation taking the source directions onto the target ones: the minimal one for one
    pair; for several, the best fit of their unit directions (Kabsch: the polar factor of
    sum t s^T), with the normals of consecutive pairs fitted too, so three nearly coplanar
    directions (a pelvis's spine and hips) still fix the rotation. A rig shaped as SMPL-X maps
    exactly; a sum of directions (the former rule) nearly cancels at the pelvis and turned it
    by up to 140 degrees."""
    if len(sources) == 1:
        a, b = _unit(sources[0]), _unit(targets[0])
        axis, cos = _cross(a, b), float(exact_math.dot(a, b))
        if _norm(axis) < 1e-12:
            return np.eye(3) if cos > 0 else _axis_angle(_unit(_cross(a, [1.0, 0, 0]) + 1e-9), np.pi)
        return _axis_angle(_unit(axis), np.arctan2(_norm(axis), cos))
    units_s, units_t = [_unit(v) for v in sources], [_unit(v) for v in targets]
    h = sum(_outer(t, s) for s, t in zip(units_s, units_t))
    for i in range(len(units_s) - 1):
        h = h + _outer(_cross(units_t[i], units_t[i + 1]), _cross(units_s[i], units_s[i + 1]))
    rotation = _polar_rotation(h)
    if rotation is None:  # directions all along one line: the minimal turn of their mean
        return _turn([sum(units_s)], [sum(units_t)])
    return rotation


def _linear_fit(sources, targets):
    """The (3, 3) map S taking bind offsets `sources` onto rest offsets `targets` (in the bone's
    frame): for one, the shear and stretch that maps it exactly and leaves its normal plane
    alone; for several, least squares ridged by RIDGE towards I."""
    if len(sources) == 1:
        s, t = sources[0], targets[0]
        length_squared = float(exact_math.dot(s, s))
        return np.eye(3) + _outer(t - s, s) / length_squared if length_squared > 1e-18 else np.eye(3)
    ridge = RIDGE * sum(float(exact_math.dot(s, s)) for s in sources) / len(sources) * np.eye(3)
    return exact_math.matmul(sum(_outer(t, s) for s, t in zip(sources, targets)) + ridge,
                             exact_math.inverse_3x3(sum(_outer(s, s) for s in sources) + ridge))


# The trunk's joints whose bones shear rather than turn, in the frame of the first vertebra (see
# Retarget._frames_and_stretches); spine1 itself turns: sheared in the pelvis's frame, it left
# the waist 3 flipped faces at the Soldier's groin.
SHEARED = {JOINT_INDEX[name] for name in ("spine2", "spine3", "neck")}
# How far a fit to several children is held towards no stretch: a fraction of the children's
# mean squared offset (at 1 a direction no child spans keeps its length; measured on the fixture
# rigs, flips at the rest pose fall from 0.03 to 1 and level off: bench/RESULTS.md, stop 14).
RIDGE = 1.0
# SMPL-X joints whose bone direction does not define their parent's rest orientation: the jaw
# and eyes sit at rig-specific places in the head (CC's head turned 36 degrees by them), so the
# head keeps its parent's correction, as a bone with no mapped children does.
FACE_LEAVES = {JOINT_INDEX[name] for name in ("jaw", "left_eye_smplhf", "right_eye_smplhf")}


class Retarget:
    """A rig (CharacterSkin + bone map) set up against the SMPL-X rest skeleton of one betas;
    `pose(world_rot, joints)` gives the rig's skinning matrices per frame."""

    def __init__(self, skin, bone_map, rest_joints, fit="skeleton", body_feet=None, up_axis=None):
        """body_feet: {"left", "right": (N, 3) the SMPL-X body's foot-part vertices at the rest
        pose}, to keep the rig's soles at the body's (see `sole_lifts`); up: the world's up in
        the model frame (up_axis; default: the body's own at rest, head over pelvis)."""
        self.skin, self.bone_map, self.fit = skin, dict(bone_map), fit
        self.joint_of = {bone: joint for joint, bone in self.bone_map.items()}
        parents = skin.parents
        self.order = self._topological(parents)
        bind = skin.bind
        positions = bind[:, :3, 3]
        smplx = self.rest_joints = np.asarray(rest_joints, np.float64)
        b = {name: positions[self.bone_map[JOINT_INDEX[name]]] for name in
             ("pelvis", "head", "left_shoulder", "right_shoulder", "left_hip", "right_hip", "left_ankle", "right_ankle")}
        s = {name: smplx[JOINT_INDEX[name]] for name in b}
        rig_frame = _frame(b["head"] - b["pelvis"], b["left_shoulder"] - b["right_shoulder"] + b["left_hip"] - b["right_hip"])
        body_frame = _frame(s["head"] - s["pelvis"], s["left_shoulder"] - s["right_shoulder"] + s["left_hip"] - s["right_hip"])
        turn = exact_math.matmul(body_frame.T, rig_frame)  # the rig's up and left onto SMPL-X's
        up = body_frame[0]
        self.up = up if up_axis is None else _unit(np.asarray(up_axis, np.float64))
        rig_height = exact_math.dot(exact_math.matrix_vector(turn, b["head"] - (b["left_ankle"] + b["right_ankle"]) / 2), up)
        body_height = exact_math.dot(s["head"] - (s["left_ankle"] + s["right_ankle"]) / 2, up)
        self.scale = float(body_height / rig_height)
        self.to_body = self.scale * turn                     # bind space -> SMPL-X model axes (no offset)
        self.bind_positions = exact_math.matrix_vector(self.to_body, positions)  # p~_k
        self.corrections = self._corrections(smplx)
        self.frames, self.stretches = self._frames_and_stretches(smplx)
        self.rest_linear = exact_math.matmul(self.frames, self.stretches)  # bind offsets -> rest offsets
        self.rest = self._rest_positions(smplx)
        self.twists = self._twists()
        self.anchors = [self._anchor(k) for k in range(len(self.order))]  # walked once, read per frame block
        # each bone's rest offset from its anchor in the anchor's bind-aligned frame (Δ applies to it)
        self.offsets = np.zeros_like(self.rest)
        for k in self.placement[1:]:
            anchor = self.anchors[k]
            self.offsets[k] = exact_math.matrix_vector(exact_math.inverse_3x3(self.rest_linear[anchor]),
                                                       self.rest[k] - self.rest[anchor])
        self.vertices = [None] * len(skin.meshes)  # each mesh's own bind vertices, until unfolded below
        self.feet = {}
        if body_feet is not None and fit == "skeleton":
            self.feet = self._foot_points(body_feet)
        # The rest pose's folds turned back (unfold.py), with the soles' lifts in place: the
        # feet's own points stay as measured on the rig's mesh (7 of the Soldier's 88 moved
        # vertices are on a foot, none its lowest: its sole heights keep their bits).
        rest_matrices, _ = self.rest_pose()
        self.vertices = [unfolded_vertices(mesh, rest_matrices[0], self.to_body) for mesh in skin.meshes]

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

    def _orienting_children(self, joint):
        """The mapped children whose directions set the joint's rest correction."""
        return [c for c in self._mapped_children(joint) if c not in FACE_LEAVES]

    def _corrections(self, smplx):
        """A_k per bone (3, 3): mapped bones from their children's directions, others their
        parent's (the root's: identity)."""
        out = np.tile(np.eye(3), (len(self.order), 1, 1))
        p = self.bind_positions
        for k in self.order:
            joint = self.joint_of.get(k)
            children = [] if joint is None else self._orienting_children(joint)
            if children:
                sources = [p[self.bone_map[c]] - p[k] for c in children]
                targets = [smplx[c] - smplx[joint] for c in children]
                out[k] = _turn(sources, targets)
            elif self.skin.parents[k] >= 0:
                out[k] = out[self.skin.parents[k]]
        return out

    def _frames_and_stretches(self, smplx):
        """Each bone's bind -> rest linear map as F_k S_k (3, 3 each, in the aligned bind frame):
        F_k its frame (a rotation, the one Δ turns), S_k its stretch. With fit: skeleton a mapped
        bone is stretched so its far end lands on its child's joint, where the child's own near
        end is: S = I + (F^T t - s) s^T / |s|^2 for one child (s the bind offset, t SMPL-X's), a
        least-squares fit ridged towards I for several (a fan of finger bases says nothing of the
        palm's thickness). Limbs turn: F is the bone's rest correction, and S only stretches
        along the bone. The spine above its first vertebra and the neck shear instead: F is the
        first vertebra's, and S takes each offset to SMPL-X's, leaving the torso's
        cross-sections as they are; turned one by one (20-27 degrees apart, a spine curved
        unlike SMPL-X's), neighbouring vertebrae tore the torso between them. Bones with no
        orienting children keep their parent's frame unstretched; unmapped bones take both (a
        limb's twist bones stretch with it). Rigid bones moved onto SMPL-X's joints had overrun
        or fallen short of their children and turned the faces between them over: at the rest
        pose 179 of the Soldier's 11,186 faces and 294 of the CC body's 28,092, now 28 and 43,
        and none once unfolded (unfold.py, tests/test_character.py)."""
        frames = np.tile(np.eye(3), (len(self.order), 1, 1))
        stretches = frames.copy()
        p, parents = self.bind_positions, self.skin.parents
        for k in self.order:
            joint, parent = self.joint_of.get(k), parents[k]
            inherited = frames[parent] if parent >= 0 else np.eye(3)
            children = [] if joint is None else self._orienting_children(joint)
            if self.fit != "skeleton":
                frames[k] = self.corrections[k]
            elif joint is None:
                frames[k], stretches[k] = inherited, stretches[parent] if parent >= 0 else np.eye(3)
            elif not children:
                frames[k] = inherited
            else:
                frames[k] = inherited if joint in SHEARED else self.corrections[k]
                sources = [p[self.bone_map[c]] - p[k] for c in children]
                targets = [exact_math.matrix_vector(frames[k].T, smplx[c] - smplx[joint]) for c in children]
                stretches[k] = _linear_fit(sources, targets)
        return frames, stretches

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
                rest[k] = rest[anchor] + exact_math.matrix_vector(self.rest_linear[anchor], p[k] - p[anchor])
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
            along = exact_math.dot(exact_math.matrix_vector(self.rest_linear[limb], self.bind_positions[k] -
                                                            self.bind_positions[limb]), bone)
            out[k] = (limb, child, _unit(bone), float(np.clip(along / exact_math.dot(bone, bone), 0.0, 1.0)))
        return out

    foot_side = {JOINT_INDEX[f"{side}_{j}"]: side for side in ("left", "right") for j in ("ankle", "foot")}

    def _descends_from(self, bone):
        """(K,) bool: the bones that are `bone` or below it (one pass, parents before children)."""
        out = np.zeros(len(self.skin.parents), bool)
        for k in self.order:
            out[k] = bone >= 0 and (k == bone or (self.skin.parents[k] >= 0 and out[self.skin.parents[k]]))
        return out

    def foot_vertices(self, mesh, side):
        """(V,) bool: the mesh's vertices whose largest weight is on a bone of the `side` foot
        (the ankle, the ball and the bones below them); computed once per mesh and side."""
        cache = self.__dict__.setdefault("_foot_masks", {})
        key = (id(mesh), side)
        if key not in cache:
            bones = np.zeros(len(self.skin.parents), bool)
            for j in ("ankle", "foot"):
                if JOINT_INDEX[f"{side}_{j}"] in self.bone_map:
                    bones |= self._descends_from(self.bone_map[JOINT_INDEX[f"{side}_{j}"]])
            cache[key] = bones[dominant_joint(mesh)]
        return cache[key]

    def sole_heights(self, matrices):
        """{"left", "right": (T,) the lowest foot vertex along up} of posed skinning matrices."""
        lows = {"left": [], "right": []}
        for mesh, vertices in zip(self.skin.meshes, self.vertices):
            masks = {side: self.foot_vertices(mesh, side) for side in lows}
            if not any(m.any() for m in masks.values()):
                continue
            posed = skin_vertices(mesh, matrices, vertices)  # once per mesh, for both feet
            for side, mask in masks.items():
                if mask.any():
                    lows[side].append(exact_math.dot(posed[:, mask], self.up).min(1))
        return {side: np.min(v, 0) if v else np.full(len(matrices), np.nan) for side, v in lows.items()}

    def _foot_points(self, body_feet):
        """{side: [(SMPL-X joint, the body's points, the rig's points)]}: each foot in two rigid
        pieces, the ankle's and the ball's (toes), relative to that joint at the rest pose."""
        matrices, _ = self.rest_pose()  # self.feet: {} yet
        rest = [posed[0] for posed in self.skinned(matrices)]
        feet = {}
        for side in ("left", "right"):
            ankle, ball = JOINT_INDEX[f"{side}_ankle"], JOINT_INDEX[f"{side}_foot"]
            if ankle not in self.bone_map:
                continue
            body_points, body_joint = body_feet[side]
            under_ball = self._descends_from(self.bone_map.get(ball, -1))
            rig_points, rig_joint = [], []
            for mesh, posed in zip(self.skin.meshes, rest):
                on_foot = self.foot_vertices(mesh, side)
                rig_points.append(posed[on_foot])
                rig_joint.append(np.where(under_ball[dominant_joint(mesh)[on_foot]], ball, ankle))
            rig_points, rig_joint = np.concatenate(rig_points), np.concatenate(rig_joint)
            body_joint = np.where(np.asarray(body_joint) == ball, ball, ankle)
            pieces = []
            for joint in (ankle, ball):
                body, rig = body_points[body_joint == joint], rig_points[rig_joint == joint]
                if len(body) or len(rig):
                    pieces.append((joint, np.asarray(body, np.float64) - self.rest_joints[joint],
                                   rig - self.rest_joints[joint]))
            if any(len(rig) for _, _, rig in pieces) and any(len(body) for _, body, _ in pieces):
                feet[side] = pieces
        return feet

    def sole_lifts(self, world_rot, joints):
        """{side: (T,) the lift along up} that puts the rig's lowest foot point at the body's on
        every frame. The fit places the ankle on SMPL-X's, but the foot is rigid with the rig's
        own sole depth and slope: a thicker sole sank (11 cm in a crouch), a thinner one floated.
        Each foot is two pieces rigid with an SMPL-X joint (ankle, ball) of rotation R and
        position a, so a piece's lowest point along up u is a . u + min_p p . R^T u: the lift is
        the body's lowest less the rig's."""
        frames = len(world_rot)
        up = np.broadcast_to(self.up, (frames, 3))
        out = {}
        for side, pieces in self.feet.items():
            lows = {"body": np.full(frames, np.inf), "rig": np.full(frames, np.inf)}
            for joint, body, rig in pieces:
                local_up = exact_math.matrix_vector(np.swapaxes(world_rot[:, joint], 1, 2), up)
                base = exact_math.dot(joints[:, joint], up)
                for who, points in (("body", body), ("rig", rig)):
                    if len(points):
                        lows[who] = np.minimum(lows[who], base + (points[None] * local_up[:, None]).sum(-1).min(1))
            out[side] = lows["body"] - lows["rig"]
        return out

    def rotations(self, world_rot):
        """Δ (T, K, 3, 3): each bone's frame (F_k) turned by the motion at each frame; `pose`
        applies the bone's stretch S_k before it."""
        world_rot = np.asarray(world_rot, np.float64)
        frames = len(world_rot)
        delta = np.empty((frames, len(self.order), 3, 3))
        for k in self.placement:
            joint, anchor = self.joint_of.get(k), self.anchors[k]
            if joint is not None:
                delta[:, k] = exact_math.matmul(world_rot[:, joint], np.broadcast_to(self.frames[k], (frames, 3, 3)))
            else:
                delta[:, k] = delta[:, anchor]
        for k, (parent, child, axis, fraction) in self.twists.items():
            # The twist is split and applied in one frame, SMPL-X's rest frame, where `axis` (the
            # limb's rest direction) lives: the child joint's rotation relative to the limb's, then
            # Δ = R_limb · twist · A. Split in the bind frame, it swung the bone off the limb
            # (43 degrees in a deep knee bend) and overstated the twist.
            limb_rot = world_rot[:, self.joint_of[parent]]
            relative = exact_math.matmul(np.swapaxes(limb_rot, 1, 2), world_rot[:, self.joint_of[child]])
            twist = _axis_angle(axis, fraction * twist_angle(relative, axis))
            delta[:, k] = exact_math.matmul(exact_math.matmul(limb_rot, twist),
                                            np.broadcast_to(self.frames[k], (frames, 3, 3)))
        return delta

    def skinned(self, matrices):
        """[(T, V, 3)] each mesh's vertices in the SMPL-X model frame under skinning matrices
        (T, K, 3, 4) from `pose`: the unfolded bind vertices skinned."""
        return [skin_vertices(mesh, matrices, vertices) for mesh, vertices in zip(self.skin.meshes, self.vertices)]

    def rest_pose(self):
        """`pose` at SMPL-X's rest pose (no joint turned), one frame."""
        return self.pose(np.tile(np.eye(3), (1, len(PARENTS), 1, 1)), self.rest_joints[None])

    def pose(self, world_rot, joints):
        """(skinning matrices (T, K, 3, 4) taking bind-space points to the SMPL-X model frame,
        joint positions (T, K, 3)) at frames of SMPL-X joint rotations and positions."""
        joints, world_rot = np.asarray(joints, np.float64), np.asarray(world_rot, np.float64)
        frames = len(joints)
        # Δ S: each bone's stretch, then its frame turned by the motion
        linear_parts = exact_math.matmul(self.rotations(world_rot),
                                         np.broadcast_to(self.stretches, (frames, *self.stretches.shape)))
        lifts = self.sole_lifts(world_rot, joints)
        x = np.empty((frames, len(self.order), 3))
        for k in self.placement:
            joint, anchor = self.joint_of.get(k), self.anchors[k]
            if anchor is None or (joint is not None and self.fit == "skeleton"):
                x[:, k] = joints[:, joint]
                side = self.foot_side.get(joint)
                if side in lifts:
                    x[:, k] += lifts[side][:, None] * self.up
            else:
                x[:, k] = x[:, anchor] + exact_math.matrix_vector(linear_parts[:, anchor], np.broadcast_to(
                    self.offsets[k], (frames, 3)))
        linear = exact_math.matmul(linear_parts, np.broadcast_to(self.to_body, linear_parts.shape))
        offset = x - exact_math.matrix_vector(linear_parts, np.broadcast_to(self.bind_positions, x.shape))
        return np.concatenate([linear, offset[..., None]], -1), x
