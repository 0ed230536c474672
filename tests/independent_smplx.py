"""SMPL-X joints by a forward pass written here from the model's published definition (for the
dataset tests' truth): shape blend, joint regression, PCA hands with the file's components and
mean, Rodrigues rotations and the kinematic chain in float64 — none of the project's body code."""
import numpy as np


def _rodrigues(rotvec):
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    axis = rotvec / np.where(angle > 1e-12, angle, 1.0)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*rotvec.shape[:-1], 3, 3)
    a = angle[..., None]
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)


def smplx_joints(model_path, params, frames, use_pca=False, flat_hand_mean=True, v_template=None):
    """(len(frames), 55, 3) joints of the parameters at `frames` (source frames), model frame."""
    data = np.load(model_path)
    template = data["v_template"].astype(np.float64) if v_template is None else np.asarray(v_template, np.float64)
    betas = np.asarray(params.get("betas", np.zeros(0)), np.float64).reshape(-1)
    shaped = template + data["shapedirs"][:, :, :len(betas)].astype(np.float64) @ betas
    rest = data["J_regressor"].astype(np.float64) @ shaped
    parents = data["kintree_table"][0].astype(int)
    out = []
    for f in frames:
        def row(key, width):
            value = params.get(key)
            return np.zeros(width) if value is None else np.asarray(value[f], np.float64)

        hands = []
        for side, key in (("l", "left_hand_pose"), ("r", "right_hand_pose")):
            h = row(key, 45)
            if use_pca:
                h = h @ data[f"hands_components{side}"][:len(h)].astype(np.float64)
            if not flat_hand_mean:
                h = h + data[f"hands_mean{side}"].astype(np.float64)
            hands.append(h)
        pose = np.concatenate([row("global_orient", 3), row("body_pose", 63), row("jaw_pose", 3), row("leye_pose", 3),
                               row("reye_pose", 3), *hands]).reshape(55, 3)
        rot = _rodrigues(pose)
        world = np.zeros((55, 4, 4))
        for j in range(55):
            local = np.eye(4)
            local[:3, :3] = rot[j]
            local[:3, 3] = rest[j] - (rest[parents[j]] if j else 0)
            world[j] = local if j == 0 else world[parents[j]] @ local
        out.append(world[:, :3, 3] + row("transl", 3))
    return np.stack(out)
