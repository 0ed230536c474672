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

from scenes.errors import InputError, check_finite
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.body.smplx_layout import JOINT_TO_PART, NUM_BODY_JOINTS, NUM_JOINTS, PARENTS

REQUIRED_KEYS = ("v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table")
_CHUNK = 64  # frames per vectorised block: bounds memory at ~V·16·4·64 bytes


@dataclass
class BodyOutput:
    """vertices (T, V, 3), joints (T, 55, 3), normals (T, V, 3): float32, metres, model frame."""
    vertices: np.ndarray
    joints: np.ndarray
    normals: np.ndarray


class BodyModel:
    def __init__(self, data: dict, path="<memory>"):
        for key in REQUIRED_KEYS:
            if key not in data:
                raise InputError(f"missing key '{key}' (not an SMPL-X model file?)", file=path, field=key)
        self.path = str(path)
        self.v_template = np.asarray(data["v_template"], np.float32)
        self.faces = np.asarray(data["f"], np.int64).astype(np.int32)
        num_verts = self.v_template.shape[0]
        shapedirs = np.asarray(data["shapedirs"], np.float32)
        if shapedirs.ndim != 3 or shapedirs.shape[:2] != (num_verts, 3):
            raise InputError(f"shapedirs has shape {shapedirs.shape}", file=path, field="shapedirs")
        # v1.1 files hold 300 shape + 100 expression components; v1.0 files 10 + 10.
        num_shape = 300 if shapedirs.shape[2] > 300 else 10
        self.shape_dirs = shapedirs[:, :, :num_shape]
        self.expr_dirs = shapedirs[:, :, num_shape:]
        posedirs = np.asarray(data["posedirs"], np.float32)
        self.pose_dirs = posedirs.reshape(num_verts * 3, -1).T.copy()  # (486, V*3)
        regressor = data["J_regressor"]
        if scipy.sparse.issparse(regressor):
            regressor = regressor.toarray()
        self.joint_regressor = np.asarray(regressor, np.float32)
        self.weights = np.asarray(data["weights"], np.float32)
        kintree = np.asarray(data["kintree_table"], np.int64)
        parents = kintree[0].copy()
        parents[0] = -1
        if self.joint_regressor.shape != (NUM_JOINTS, num_verts) or not np.array_equal(parents, PARENTS):
            raise InputError("joint layout is not SMPL-X's 55 joints", file=path, field="kintree_table")
        self.hand_components = {
            side: np.asarray(data.get(f"hands_components{side[0]}", np.eye(45)), np.float32)
            for side in ("left", "right")
        }
        self.hand_mean = {
            side: np.asarray(data.get(f"hands_mean{side[0]}", np.zeros(45)), np.float32)
            for side in ("left", "right")
        }
        self.texcoords = np.asarray(data["vt"], np.float32) if "vt" in data else None
        self.texcoord_faces = np.asarray(data["ft"], np.int32) if "ft" in data else None
        self.vertex_part = JOINT_TO_PART[np.argmax(self.weights, axis=1)]
        # Vertex × face incidence: per-vertex normals as one sparse product per block.
        rows = self.faces.reshape(-1)
        cols = np.repeat(np.arange(len(self.faces)), 3)
        self._incidence = scipy.sparse.csr_matrix(
            (np.ones(len(rows), np.float32), (rows, cols)), shape=(num_verts, len(self.faces))
        )

    @classmethod
    def load(cls, path):
        path = Path(path)
        if not path.is_file():
            raise InputError("SMPL-X model file not found (point `human.model` at SMPLX_*.npz/.pkl)", file=path)
        if path.suffix == ".npz":
            try:
                with np.load(path, allow_pickle=False) as npz:
                    data = {k: npz[k] for k in npz.files}
            except ValueError as exc:
                raise InputError(f"cannot read model npz ({exc})", file=path) from None
        elif path.suffix == ".pkl":
            data = load_numpy_pickle(path)
        else:
            raise InputError("model file must be .npz or .pkl", file=path)
        return cls(data, path)

    @property
    def num_vertices(self):
        return self.v_template.shape[0]

    def hand_pose_to_full(self, side, hand_pose, use_pca, flat_hand_mean):
        """(T, K) PCA coefficients or (T, 45) axis-angle -> (T, 45) axis-angle."""
        hand_pose = np.asarray(hand_pose, np.float32)
        if use_pca:
            hand_pose = hand_pose @ self.hand_components[side][: hand_pose.shape[1]]
        if not flat_hand_mean:
            hand_pose = hand_pose + self.hand_mean[side]
        return hand_pose

    def rest_joints(self, betas=None):
        v_shaped = self.v_template + self._shape_offsets(betas)
        return self.joint_regressor @ v_shaped

    def _shape_offsets(self, betas):
        if betas is None or len(betas) == 0:
            return 0.0
        betas = np.asarray(betas, np.float32)
        return np.einsum("vck,k->vc", self.shape_dirs[:, :, : len(betas)], betas)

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

    def joints(self, global_orient, body_pose, left_hand_pose, right_hand_pose, transl, betas=None,
               jaw_pose=None, leye_pose=None, reye_pose=None, expression=None, use_pca=False,
               flat_hand_mean=True):
        """Posed joints only (T, 55, 3), without skinning the mesh: cheap for long sequences."""
        full_pose = self._full_pose(global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose,
                                    leye_pose, reye_pose, use_pca, flat_hand_mean)
        frames = len(full_pose)
        rot = Rotation.from_rotvec(full_pose.reshape(-1, 3).astype(np.float64)).as_matrix()
        rot = rot.reshape(frames, NUM_JOINTS, 3, 3).astype(np.float32)
        v_shaped = self.v_template + self._shape_offsets(betas)
        joints_rest = np.broadcast_to(self.joint_regressor @ v_shaped, (frames, NUM_JOINTS, 3))
        if expression is not None and np.asarray(expression).shape[1] > 0:
            expression = np.asarray(expression, np.float32)
            num_expr = min(expression.shape[1], self.expr_dirs.shape[2])
            regressed = np.einsum("jv,vck->jck", self.joint_regressor, self.expr_dirs[:, :, :num_expr])
            joints_rest = joints_rest + np.einsum("jck,tk->tjc", regressed, expression[:, :num_expr])
        _, posed = self.chain_transforms(rot, np.ascontiguousarray(joints_rest))
        return posed + np.asarray(transl, np.float32).reshape(frames, 1, 3)

    def forward(self, global_orient, body_pose, left_hand_pose, right_hand_pose, transl,
                betas=None, jaw_pose=None, leye_pose=None, reye_pose=None, expression=None,
                use_pca=False, flat_hand_mean=True, with_normals=True):
        """Pose arrays per frame (axis-angle, radians): global_orient (T,3), body_pose (T,63),
        hand poses (T,45) or (T,K) PCA, jaw/leye/reye (T,3), expression (T,E), transl (T,3) metres;
        betas (B,) for the whole sequence. Returns BodyOutput in the model's frame."""
        full_pose = self._full_pose(global_orient, body_pose, left_hand_pose, right_hand_pose, jaw_pose,
                                    leye_pose, reye_pose, use_pca, flat_hand_mean)
        frames = len(full_pose)
        v_shaped = self.v_template + self._shape_offsets(betas)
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
        frames = len(full_pose)
        rot = Rotation.from_rotvec(full_pose.reshape(-1, 3).astype(np.float64)).as_matrix()
        rot = rot.reshape(frames, NUM_JOINTS, 3, 3).astype(np.float32)
        num_verts = self.num_vertices
        joints_shaped = self.joint_regressor @ v_shaped                      # (J, 3)
        v = np.broadcast_to(v_shaped.reshape(1, -1), (frames, num_verts * 3))
        joints_rest = np.broadcast_to(joints_shaped, (frames, NUM_JOINTS, 3))
        if expression is not None and expression.shape[1] > 0:
            num_expr = min(expression.shape[1], self.expr_dirs.shape[2])
            dirs = self.expr_dirs[:, :, :num_expr].reshape(-1, num_expr)     # (V*3, E)
            v = v + expression[:, :num_expr] @ dirs.T
            joints_rest = joints_rest + (expression[:, :num_expr] @ (
                self.joint_regressor @ self.expr_dirs[:, :, :num_expr].reshape(num_verts, -1)
            ).reshape(NUM_JOINTS * 3, num_expr).T).reshape(frames, NUM_JOINTS, 3)
        pose_feature = (rot[:, 1:] - np.eye(3, dtype=np.float32)).reshape(frames, -1)
        v_posed = (v + pose_feature @ self.pose_dirs).reshape(frames, num_verts, 3)
        transforms, posed_joints = self.chain_transforms(rot, np.ascontiguousarray(joints_rest))
        # Per-vertex blended transforms: (V, J) @ (J, T*12) as one BLAS product, kept in its
        # (V, T, 3, 4) layout; the (smaller) posed vertices are moved to (V, T, 3) instead.
        blended = (self.weights @ transforms.transpose(1, 0, 2, 3).reshape(NUM_JOINTS, -1))
        blended = blended.reshape(num_verts, frames, 3, 4)
        v_posed = np.ascontiguousarray(v_posed.transpose(1, 0, 2))
        verts = blended[..., 3].copy()
        for k in range(3):
            verts += blended[..., k] * v_posed[:, :, k, None]
        verts = verts.transpose(1, 0, 2)
        return verts, posed_joints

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
            world_rot[:, j] = world_rot[:, p] @ rot[:, j]
            world_pos[:, j] = world_pos[:, p] + np.einsum("tck,tk->tc", world_rot[:, p], rel[:, j])
        offset = world_pos - np.einsum("tjck,tjk->tjc", world_rot, joints_rest)
        out = np.empty((frames, NUM_JOINTS, 3, 4), rot.dtype)
        out[..., :3] = world_rot
        out[..., 3] = offset
        return out, world_pos

    def vertex_normals(self, vertices):
        """vertices (T, V, 3) -> area-weighted unit vertex normals (T, V, 3)."""
        frames = vertices.shape[0]
        flat = vertices.transpose(1, 0, 2)  # (V, T, 3): gathers below read contiguous rows
        p0, p1, p2 = (flat[self.faces[:, c]] for c in range(3))
        a, b = p1 - p0, p2 - p0
        face_n = np.empty_like(a)  # the cross product, by components (np.cross is slow here)
        face_n[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
        face_n[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
        face_n[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        acc = (self._incidence @ face_n.reshape(len(self.faces), -1)).reshape(-1, frames, 3)
        inv = 1.0 / np.maximum(np.sqrt((acc * acc).sum(axis=2, keepdims=True)), 1e-12)
        return (acc * inv).transpose(1, 0, 2).astype(np.float32)
