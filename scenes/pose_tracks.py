"""Per-frame 6D poses of rigid objects, from the encodings users have.

Accepted (world-from-object, metres):
  * .npy (T, 4, 4) homogeneous matrices;
  * .npy (T, 7) rows [x, y, z, qw, qx, qy, qz];
  * .npz with `location (T, 3)` and one of `rotation_euler_xyz (T, 3)` (radians, extrinsic xyz,
    as TRUMANS' Object_pose), `quaternion_wxyz (T, 4)` or `rotation_matrix (T, 3, 3)`.
"""
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InputError, check_finite


def _compose(location, rotation):
    out = np.tile(np.eye(4), (len(location), 1, 1))
    out[:, :3, :3] = rotation
    out[:, :3, 3] = location
    return out


def load_pose_track(path) -> np.ndarray:
    """Returns (T, 4, 4) float64."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pose file not found", file=path)
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise InputError(f"cannot read poses ({exc})", file=path) from None
    if isinstance(data, np.ndarray):
        if data.ndim == 3 and data.shape[1:] == (4, 4):
            poses = data.astype(np.float64)
        elif data.ndim == 2 and data.shape[1] == 7:
            quat_xyzw = data[:, [4, 5, 6, 3]]
            poses = _compose(data[:, :3], Rotation.from_quat(quat_xyzw).as_matrix())
        else:
            raise InputError(f"poses have shape {data.shape}; expected (T, 4, 4) or (T, 7)", file=path)
    else:
        keys = set(data.files)
        if "location" not in keys:
            raise InputError("npz poses need 'location' (T, 3)", file=path, field="location")
        location = data["location"]
        if "rotation_euler_xyz" in keys:
            rot = Rotation.from_euler("xyz", data["rotation_euler_xyz"]).as_matrix()
        elif "quaternion_wxyz" in keys:
            rot = Rotation.from_quat(data["quaternion_wxyz"][:, [1, 2, 3, 0]]).as_matrix()
        elif "rotation_matrix" in keys:
            rot = data["rotation_matrix"]
        else:
            raise InputError("npz poses need rotation_euler_xyz, quaternion_wxyz or rotation_matrix",
                             file=path, field="rotation")
        poses = _compose(location, rot)
    check_finite(poses, file=path, field="poses")
    return poses


def save_pose_track(path, poses):
    from .io_utils import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(poses, np.float64))
