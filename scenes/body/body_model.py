"""SMPL-X forward model in NumPy, vectorised over frames (after smplx/lbs.py's decomposition).

    v_shaped = v_template + shapedirs · [betas, expression]
    J        = J_regressor · v_shaped
    v_posed  = v_shaped + posedirs · (R(θ)[1:] − I)
    v        = Σ_j w_j G_j(θ, J) · v_posed   (+ transl)

Model files: the official SMPLX_{NEUTRAL,MALE,FEMALE}.npz/.pkl load as-is; tests and the demo use
the stand-in that scenes/standin_model.py writes in the same format.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse
from scipy.spatial.transform import Rotation

from scenes import exact_math
from scenes.errors import InputError, check_finite
from scenes.importers.safe_arrays import load_npz
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.body.smplx_layout import JOINT_TO_PART, NUM_BODY_JOINTS, NUM_JOINTS, PARENTS, PART_NAMES

REQUIRED_KEYS = ("v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table")
_CHUNK = 64  # frames per vectorised block: bounds memory at ~V·16·4·64 bytes


POSE_FEATURE_BOUND = 2.0      # entries of R − I for rotation matrices R lie in [−2, 2]
EXPRESSION_BOUND = 64.0       # expression coefficients (in standard deviations) beyond this are refused
EXPRESSION_SCALE = EXPRESSION_BOUND / POSE_FEATURE_BOUND  # a power of two
NUM_POSE_FEATURES = (NUM_JOINTS - 1) * 9


# Every member BodyModel reads; an npz's others (landmarks, joint2num, ...) are never decompressed.
MODEL_KEYS = REQUIRED_KEYS + ("hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr", "vt", "ft")


def _read_npz_numeric(path):
    """The model's members of an npz (MODEL_KEYS), each header checked against its bytes before
    it is read (scenes/importers/safe_arrays.py). A required key stored as an object array is an
    error naming it; the released files' other object arrays are not among the members read."""
    try:
        return load_npz(path, MODEL_KEYS)
    except InputError as exc:
        if "object array" in str(exc) and exc.field in REQUIRED_KEYS:
            raise InputError("is stored as a pickled object array, which is not read (resave it as a numeric array)",
                             file=path, field=exc.field) from None
        raise


def _numeric(data, key, path, dtype=None):
    try:
        array = np.asarray(data[key], dtype)
    except (TypeError, ValueError) as exc:
        kind = type(data[key]).__module__.split(".")[0]
        hint = " (a chumpy object: convert the file with smplx's tools/clean_ch.py)" if kind == "chumpy" else ""
        raise InputError(f"is not a numeric array ({exc}){hint}", file=path, field=key) from None
    if array.dtype == object:
        raise InputError("is not a numeric array", file=path, field=key)
    return array


def _shape_and_expression_dirs(shapedirs, num_verts, path):
    """Split shapedirs (V, 3, N) as smplx does: v1.1 files (N = 400) hold 300 shape + 100
    expression components; older files (N = 20) 10 + 10."""
    if shapedirs.ndim != 3 or shapedirs.shape[:2] != (num_verts, 3) or shapedirs.shape[2] < 10:
        raise InputError(f"shapedirs has shape {shapedirs.shape}, expected ({num_verts}, 3, 20 or 400)",
                         file=path, field="shapedirs")
    num_shape = 300 if shapedirs.shape[2] >= 400 else 10
    return (np.ascontiguousarray(shapedirs[:, :, :num_shape]),
            np.ascontiguousarray(shapedirs[:, :, num_shape:]))


def _pose_dirs(posedirs, num_verts, path):
    """posedirs as released, (V, 3, 486), or as smplx keeps it, (486, V·3) -> (486, V·3)."""
    if posedirs.shape == (num_verts, 3, NUM_POSE_FEATURES):
        return np.ascontiguousarray(posedirs.reshape(num_verts * 3, NUM_POSE_FEATURES).T)
    if posedirs.shape == (NUM_POSE_FEATURES, num_verts * 3):
        return np.ascontiguousarray(posedirs)
    if posedirs.shape == (num_verts * 3, NUM_POSE_FEATURES):
        return np.ascontiguousarray(posedirs.T)
    raise InputError(f"posedirs has shape {posedirs.shape}, expected ({num_verts}, 3, {NUM_POSE_FEATURES}) "
                     f"or ({NUM_POSE_FEATURES}, {num_verts * 3})", file=path, field="posedirs")


def _hand_array(data, key, default, path):
    if key not in data:
        return np.asarray(default, np.float32)
    array = _numeric(data, key, path, np.float32)
    if array.shape[-1] != 45 or array.ndim not in (1, 2):
        raise InputError(f"has shape {array.shape}, expected (45,) or (K, 45)", file=path, field=key)
    return array



@dataclass
class BodyOutput:
    """vertices (T, V, 3), joints (T, 55, 3), normals (T, V, 3): float32, metres, model frame."""
    vertices: np.ndarray
    joints: np.ndarray
    normals: np.ndarray


class BodyModel:
    """An SMPL-X body model (the official .npz/.pkl, or the generated stand-in): shape blend,
    pose correctives and linear blend skinning through scenes/exact_math.py's fixed-order
    products."""
    def __init__(self, data: dict, path="<memory>"):
        for key in REQUIRED_KEYS:
            if key not in data:
                raise InputError(f"missing key '{key}' (not an SMPL-X model file?)", file=path, field=key)
        self.path = str(path)
        self.v_template = _numeric(data, "v_template", path, np.float32)
        num_verts = self.v_template.shape[0]
        if self.v_template.shape != (num_verts, 3):
            raise InputError(f"v_template has shape {self.v_template.shape}, expected (V, 3)", file=path,
                             field="v_template")
        self.faces = _numeric(data, "f", path, np.int64).astype(np.int32)
        self.shape_dirs, self.expr_dirs = _shape_and_expression_dirs(_numeric(data, "shapedirs", path, np.float32),
                                                                      num_verts, path)
        self.pose_dirs = _pose_dirs(_numeric(data, "posedirs", path, np.float32), num_verts, path)  # (486, V*3)
        # dense: load_numpy_pickle checked and expanded a pickled sparse one (npz holds no sparse)
        self.joint_regressor = _numeric(data, "J_regressor", path, np.float32)
        self.weights = _numeric(data, "weights", path, np.float32)
        kintree = _numeric(data, "kintree_table", path, np.int64)
        parents = kintree[0].copy()
        parents[0] = -1
        if self.joint_regressor.shape != (NUM_JOINTS, num_verts) or not np.array_equal(parents, PARENTS):
            raise InputError("joint layout is not SMPL-X's 55 joints", file=path, field="kintree_table")
        if self.weights.shape != (num_verts, NUM_JOINTS):
            raise InputError(f"weights has shape {self.weights.shape}, expected ({num_verts}, {NUM_JOINTS})",
                             file=path, field="weights")
        self.hand_components = {side: _hand_array(data, f"hands_components{side[0]}", np.eye(45), path)
                                for side in ("left", "right")}
        self.hand_mean = {side: _hand_array(data, f"hands_mean{side[0]}", np.zeros(45), path)
                          for side in ("left", "right")}
        self.texcoords = _numeric(data, "vt", path, np.float32) if "vt" in data else None
        self.texcoord_faces = _numeric(data, "ft", path, np.int32) if "ft" in data else None
        self._check_indices_and_values(path)
        self.vertex_part = JOINT_TO_PART[np.argmax(self.weights, axis=1)]
        # Every product below is machine-independent (scenes/exact_math.py): sparse rows for the
        # regressor, the skinning weights and the normals' incidence, fixed point for the dense
        # blend shapes.
        self._regressor = exact_math.sparse_rows(self.joint_regressor)
        self._skinning = exact_math.sparse_rows(self.weights)
        self._blend_products = {}  # number of expression components -> FixedPointProduct
        self._expression_joint_dirs = {}
        rows = self.faces.reshape(-1)
        cols = np.repeat(np.arange(len(self.faces)), 3)
        self._incidence = scipy.sparse.csr_matrix(
            (np.ones(len(rows), np.float32), (rows, cols)), shape=(num_verts, len(self.faces))
        )

    def _check_indices_and_values(self, path):
        """Faces and texture faces index what exists; every array the body is made of is finite
        (a downloaded model with a face past the last vertex would crash the skinning or the BVH)."""
        num_verts = self.v_template.shape[0]
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or self.faces.min(initial=0) < 0 \
                or self.faces.max(initial=0) >= num_verts:
            raise InputError(f"faces must be (F, 3) indices into the {num_verts} vertices", file=path, field="f")
        if self.texcoord_faces is not None:
            uv_count = 0 if self.texcoords is None else len(self.texcoords)
            if self.texcoord_faces.shape != self.faces.shape or self.texcoord_faces.min(initial=0) < 0 \
                    or self.texcoord_faces.max(initial=0) >= uv_count:
                raise InputError(f"texture faces must be (F, 3) indices into the {uv_count} texture vertices",
                                 file=path, field="ft")
        for name, array in (("v_template", self.v_template), ("shapedirs", self.shape_dirs),
                            ("posedirs", self.pose_dirs), ("J_regressor", self.joint_regressor),
                            ("weights", self.weights), ("vt", self.texcoords)):
            if array is not None and not np.isfinite(array).all():
                raise InputError("contains NaN or inf", file=path, field=name)

    @classmethod
    def load(cls, path):
        path = Path(path)
        if not path.is_file():
            raise InputError("SMPL-X model file not found (point `human.model` at SMPLX_*.npz/.pkl)", file=path)
        if path.suffix == ".npz":
            data = _read_npz_numeric(path)
        elif path.suffix == ".pkl":
            data = load_numpy_pickle(path)
            if not isinstance(data, dict):
                raise InputError(f"holds a {type(data).__name__}, not a dict of model arrays", file=path)
        else:
            raise InputError("model file must be .npz or .pkl", file=path)
        return cls(data, path)

    def with_template(self, v_template, source=None):
        """The same model around a personalised template (GRAB's `vtemp`: a subject's own rest
        mesh in place of v_template + betas), sharing every other array."""
        import copy

        template = np.asarray(v_template, np.float32)
        if template.shape != self.v_template.shape:
            raise InputError(f"a personalised template of shape {template.shape}; the model {Path(self.path).name} "
                             f"has {self.v_template.shape}", file=source, field="vtemp")
        model = copy.copy(self)
        model.v_template = check_finite(template, file=source, field="vtemp")
        return model

    @property
    def num_vertices(self):
        return self.v_template.shape[0]

    def hand_pose_to_full(self, side, hand_pose, use_pca, flat_hand_mean):
        """(T, K) PCA coefficients or (T, 45) axis-angle -> (T, 45) axis-angle."""
        hand_pose = np.asarray(hand_pose, np.float32)
        if use_pca:
            hand_pose = exact_math.rows_times(hand_pose, self.hand_components[side][: hand_pose.shape[1]])
        if not flat_hand_mean:
            hand_pose = hand_pose + self.hand_mean[side]
        return hand_pose

    def rest_joints(self, betas=None):
        """(J, 3) joint positions of the shaped body in its rest pose."""
        return self._regressor @ (self.v_template + self._shape_offsets(betas))

    def rest_vertices(self, betas=None):
        """(V, 3) vertices of the shaped body in its rest pose (no pose correctives)."""
        return self.v_template + self._shape_offsets(betas)

    def rest_feet(self, betas=None):
        """{"left", "right": (the rest vertices of that foot part, each one's largest-weight joint)}:
        where a character's soles go."""
        rest, dominant = self.rest_vertices(betas), np.argmax(self.weights, axis=1)
        feet = {side: self.vertex_part == PART_NAMES.index(f"{side}_foot") + 1 for side in ("left", "right")}
        return {side: (rest[mask], dominant[mask]) for side, mask in feet.items()}

    def _shape_offsets(self, betas):
        if betas is None or len(betas) == 0:
            return 0.0
        betas = np.asarray(betas, np.float32)
        return exact_math.rows_times(betas, np.moveaxis(self.shape_dirs[:, :, : len(betas)], 2, 0))

    def _blend_product(self, num_expr):
        """Pose correctives and expression blend shapes as one exact product: rows are
        [R − I features, expression / EXPRESSION_SCALE], the basis [posedirs; exprdirs ·
        EXPRESSION_SCALE] (a power of two: the rescaling itself is exact)."""
        if num_expr not in self._blend_products:
            expr_dirs = self.expr_dirs[:, :, :num_expr].reshape(self.num_vertices * 3, num_expr).T * EXPRESSION_SCALE
            self._blend_products[num_expr] = exact_math.FixedPointProduct(
                np.concatenate([self.pose_dirs, expr_dirs]), POSE_FEATURE_BOUND)
        return self._blend_products[num_expr]

    def _expression_rows(self, expression):
        num_expr = min(expression.shape[1], self.expr_dirs.shape[2])
        coefficients = expression[:, :num_expr]
        if np.abs(coefficients).max(initial=0.0) > EXPRESSION_BOUND:
            raise InputError(f"expression coefficients beyond ±{EXPRESSION_BOUND:g}", field="expression")
        return coefficients

    def _expression_joints(self, coefficients):
        """(T, E) expression coefficients -> (T, J, 3) rest-joint offsets, exact."""
        num_expr = coefficients.shape[1]
        if num_expr not in self._expression_joint_dirs:
            dirs = self.expr_dirs[:, :, :num_expr].reshape(self.num_vertices, -1)
            self._expression_joint_dirs[num_expr] = np.moveaxis(
                (self._regressor @ dirs).reshape(NUM_JOINTS, 3, num_expr), 2, 0)
        return exact_math.rows_times(coefficients, self._expression_joint_dirs[num_expr])

    def _full_pose(self, global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose, leye_pose,
                   reye_pose, use_pca, flat_hand_mean):
        """(T, 55*3) axis-angle of every joint, in SMPL-X's joint order."""
        frames = len(global_orient)
        zeros3 = np.zeros((frames, 3), np.float32)
        full_pose = np.concatenate(
            [
                np.asarray(global_orient, np.float32).reshape(frames, 3),
                np.asarray(body_pose, np.float32).reshape(frames, NUM_BODY_JOINTS * 3),
                zeros3 if jaw_pose is None else np.asarray(jaw_pose, np.float32),
                zeros3 if leye_pose is None else np.asarray(leye_pose, np.float32),
                zeros3 if reye_pose is None else np.asarray(reye_pose, np.float32),
                self.hand_pose_to_full("left", left_hand_pose, use_pca, flat_hand_mean),
                self.hand_pose_to_full("right", right_hand_pose, use_pca, flat_hand_mean),
            ],
            axis=1,
        )
        return check_finite(full_pose, field="pose")

    @staticmethod
    def _rotations(full_pose):
        frames = len(full_pose)
        rot = Rotation.from_rotvec(full_pose.reshape(-1, 3).astype(np.float64)).as_matrix()
        return rot.reshape(frames, NUM_JOINTS, 3, 3).astype(np.float32)

    def joints(self, global_orient, body_pose, left_hand_pose, right_hand_pose, transl, betas=None,
               jaw_pose=None, leye_pose=None, reye_pose=None, expression=None, use_pca=False,
               flat_hand_mean=True):
        """Posed joints only (T, 55, 3), without skinning the mesh: cheap for long sequences."""
        return self.joint_frames(global_orient, body_pose, left_hand_pose, right_hand_pose, transl, betas, jaw_pose,
                                 leye_pose, reye_pose, expression, use_pca, flat_hand_mean)[1]

    def joint_frames(self, global_orient, body_pose, left_hand_pose, right_hand_pose, transl, betas=None,
                     jaw_pose=None, leye_pose=None, reye_pose=None, expression=None, use_pca=False,
                     flat_hand_mean=True):
        """(world rotations (T, 55, 3, 3) of the joints' frames — identity at the rest pose —,
        posed joints (T, 55, 3)): what a rig is driven by (scenes/character/retarget.py)."""
        full_pose = self._full_pose(global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose,
                                    leye_pose, reye_pose, use_pca, flat_hand_mean)
        frames = len(full_pose)
        joints_rest = np.broadcast_to(self.rest_joints(betas), (frames, NUM_JOINTS, 3))
        if expression is not None and np.asarray(expression).shape[1] > 0:
            joints_rest = joints_rest + self._expression_joints(self._expression_rows(np.asarray(expression, np.float32)))
        transforms, posed = self.chain_transforms(self._rotations(full_pose), np.ascontiguousarray(joints_rest))
        return transforms[..., :3], posed + np.asarray(transl, np.float32).reshape(frames, 1, 3)

    def forward(self, global_orient, body_pose, left_hand_pose, right_hand_pose, transl,
                betas=None, jaw_pose=None, leye_pose=None, reye_pose=None, expression=None,
                use_pca=False, flat_hand_mean=True, with_normals=True):
        """Pose arrays per frame (axis-angle, radians): global_orient (T,3), body_pose (T,63),
        hand poses (T,45) or (T,K) PCA, jaw/leye/reye (T,3), expression (T,E), transl (T,3) metres;
        betas (B,) for the whole sequence. Returns BodyOutput in the model's frame. Each frame's
        bits depend on its own parameters only: not on the block it is evaluated in, the
        math libraries' threads or the CPU's BLAS kernel (scenes/exact_math.py)."""
        full_pose = self._full_pose(global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose,
                                    leye_pose, reye_pose, use_pca, flat_hand_mean)
        frames = len(full_pose)
        v_shaped = (self.v_template + self._shape_offsets(betas)).astype(np.float32)
        transl = np.asarray(transl, np.float32).reshape(frames, 3)
        expression = None if expression is None else np.asarray(expression, np.float32)
        out_v = np.empty((frames, self.num_vertices, 3), np.float32)
        out_j = np.empty((frames, NUM_JOINTS, 3), np.float32)
        out_n = np.empty_like(out_v) if with_normals else None
        for start in range(0, frames, _CHUNK):
            block = slice(start, min(start + _CHUNK, frames))
            expr = None if expression is None else expression[block]
            verts, joints = self._forward_block(full_pose[block], v_shaped, expr)
            out_v[block] = verts + transl[block, None]
            out_j[block] = joints + transl[block, None]
            if with_normals:
                out_n[block] = self.vertex_normals(out_v[block])
        return BodyOutput(out_v, out_j, out_n)

    def _forward_block(self, full_pose, v_shaped, expression):
        """Vertex-major throughout: (V, 3, T) vertices against (V, 3, 4, T) blended transforms."""
        frames = len(full_pose)
        rot = self._rotations(full_pose)
        num_verts = self.num_vertices
        joints_rest = np.broadcast_to(self._regressor @ v_shaped, (frames, NUM_JOINTS, 3))
        rows = (rot[:, 1:] - np.eye(3, dtype=np.float32)).reshape(frames, -1)
        num_expr = 0
        if expression is not None and expression.shape[1] > 0:
            coefficients = self._expression_rows(expression)
            num_expr = coefficients.shape[1]
            joints_rest = joints_rest + self._expression_joints(coefficients)
            rows = np.concatenate([rows, coefficients / EXPRESSION_SCALE], axis=1)
        offsets = self._blend_product(num_expr)(rows).reshape(num_verts, 3, frames)
        v_posed = v_shaped[:, :, None] + offsets                                  # (V, 3, T)
        transforms, posed_joints = self.chain_transforms(rot, np.ascontiguousarray(joints_rest))
        # Per-vertex blended transforms: sparse (V, J) @ (J, 3·4·T), no BLAS.
        blended = self._skinning @ transforms.transpose(1, 2, 3, 0).reshape(NUM_JOINTS, -1)
        blended = np.asarray(blended, np.float32).reshape(num_verts, 3, 4, frames)
        verts = blended[:, :, 3].copy()
        for k in range(3):
            verts += blended[:, :, k] * v_posed[:, k, None]
        return verts.transpose(2, 0, 1), posed_joints

    def chain_transforms(self, rot, joints_rest):
        """World transforms G_j along the tree minus the rest joint offset (T, J, 3, 4), and the
        posed joint positions (T, J, 3)."""
        frames = rot.shape[0]
        rel = joints_rest.copy()
        rel[:, 1:] -= joints_rest[:, PARENTS[1:]]
        world_rot = np.empty_like(rot)
        world_pos = np.empty_like(joints_rest)
        world_rot[:, 0], world_pos[:, 0] = rot[:, 0], rel[:, 0]
        for j in range(1, NUM_JOINTS):
            p = PARENTS[j]
            world_rot[:, j] = exact_math.matmul(world_rot[:, p], rot[:, j])
            world_pos[:, j] = world_pos[:, p] + exact_math.matrix_vector(world_rot[:, p], rel[:, j])
        offset = world_pos - exact_math.matrix_vector(world_rot, joints_rest)
        out = np.empty((frames, NUM_JOINTS, 3, 4), rot.dtype)
        out[..., :3] = world_rot
        out[..., 3] = offset
        return out, world_pos

    def vertex_normals(self, vertices):
        """vertices (T, V, 3) -> area-weighted unit vertex normals (T, V, 3)."""
        return area_weighted_normals(self.faces, self._incidence, vertices)


def area_weighted_normals(faces, incidence, vertices):
    """(T, V, 3) area-weighted unit vertex normals of (T, V, 3) vertices: each face's cross
    product summed onto its corners by the sparse (V, F) `incidence` (exact_math's sparse rows:
    no BLAS), then normalised. The body's and a character's (scenes/human_surface.py)."""
    frames = vertices.shape[0]
    flat = vertices.transpose(1, 0, 2)  # (V, T, 3): gathers below read contiguous rows
    p0, p1, p2 = (flat[faces[:, c]] for c in range(3))
    a, b = p1 - p0, p2 - p0
    face_n = np.empty_like(a)  # the cross product, by components (np.cross is slow here)
    face_n[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    face_n[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    face_n[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    acc = (incidence @ face_n.reshape(len(faces), -1)).reshape(-1, frames, 3)
    inv = 1.0 / np.maximum(np.sqrt((acc * acc).sum(axis=2, keepdims=True)), 1e-12)
    return (acc * inv).transpose(1, 0, 2).astype(np.float32)
