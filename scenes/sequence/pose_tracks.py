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

from scenes.errors import InputError, check_finite
from scenes.io_utils import atomic_path


def _compose(location, rotation):
    out = np.tile(np.eye(4), (len(location), 1, 1))
    out[:, :3, :3] = rotation
    out[:, :3, 3] = location
    return out


def _array(data, key, shape, path):
    array = np.asarray(data[key])
    if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape)):
        want = "(" + ", ".join("T" if d is None else str(d) for d in shape) + ")"
        raise InputError(f"has shape {array.shape}, expected {want}", file=path, field=key)
    if array.dtype.kind not in "fiu":
        raise InputError(f"must be numbers, not {array.dtype}", file=path, field=key)
    return check_finite(array.astype(np.float64), file=path, field=key)


def _quaternions(quat, path, field):
    """(T, 4) in scipy's xyzw order -> rotation matrices; zero/NaN quaternions name the frame."""
    check_finite(quat, file=path, field=field)
    norms = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(norms < 1e-8)
    if len(bad):
        raise InputError("quaternion of zero length", file=path, field=field, frame=int(bad[0]))
    return Rotation.from_quat(quat).as_matrix()


def check_rigid(poses, path, field="poses", tolerance=1e-4):
    """Every pose a rotation + translation: an unnoticed scale or shear would stretch the
    object's ground truth (and a zero matrix make it vanish)."""
    R = poses[:, :3, :3]
    bottom = np.abs(poses[:, 3] - [0, 0, 0, 1]).max(axis=1) > 1e-9
    orth = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2)) > tolerance
    flip = np.linalg.det(R) < 0
    for bad, why in ((bottom, "bottom row is not [0, 0, 0, 1]"), (orth, "rotation part is not orthonormal "
                     "(scaled, sheared or zero); poses must be rigid"), (flip, "rotation part is a reflection")):
        if bad.any():
            raise InputError(why, file=path, field=field, frame=int(np.flatnonzero(bad)[0]))
    return poses


def load_pose_track(path) -> np.ndarray:
    """Returns (T, 4, 4) float64 rigid transforms; anything else is an InputError naming the
    file, the field and the first bad frame."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pose file not found", file=path)
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"cannot read poses as .npy/.npz ({' '.join(str(exc).split())[:200]})", file=path) from None
    if isinstance(data, np.ndarray):
        if data.dtype.kind not in "fiu":
            raise InputError(f"poses must be numbers, not {data.dtype}", file=path)
        check_finite(data.astype(np.float64), file=path, field="poses")
        if data.ndim == 3 and data.shape[1:] == (4, 4):
            poses = data.astype(np.float64)
        elif data.ndim == 2 and data.shape[1] == 7:
            poses = _compose(data[:, :3], _quaternions(data[:, [4, 5, 6, 3]].astype(np.float64), path, "poses"))
        else:
            raise InputError(f"poses have shape {data.shape}; expected (T, 4, 4) or (T, 7)", file=path)
    else:
        keys = set(data.files)
        if "location" not in keys:
            raise InputError("npz poses need 'location' (T, 3)", file=path, field="location")
        location = _array(data, "location", (None, 3), path)
        if "rotation_euler_xyz" in keys:
            rot = Rotation.from_euler("xyz", _array(data, "rotation_euler_xyz", (None, 3), path)).as_matrix()
            field = "rotation_euler_xyz"
        elif "quaternion_wxyz" in keys:
            rot = _quaternions(_array(data, "quaternion_wxyz", (None, 4), path)[:, [1, 2, 3, 0]], path, "quaternion_wxyz")
            field = "quaternion_wxyz"
        elif "rotation_matrix" in keys:
            rot = _array(data, "rotation_matrix", (None, 3, 3), path)
            field = "rotation_matrix"
        else:
            raise InputError("npz poses need rotation_euler_xyz, quaternion_wxyz or rotation_matrix",
                             file=path, field="rotation")
        if len(rot) != len(location):
            raise InputError(f"has {len(rot)} frames but 'location' has {len(location)}", file=path, field=field,
                             frame=min(len(rot), len(location)))
        poses = _compose(location, rot)
    check_finite(poses, file=path, field="poses")
    return check_rigid(poses, path)


def save_pose_track(path, poses):
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(poses, np.float64))
