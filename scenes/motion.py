"""SMPL-X motion files -> one dict of per-frame parameter arrays.

Formats:
  * `amass`: npz with `poses (T, 165)` [root, body 63, jaw, leye, reye, lhand 45, rhand 45],
    `trans (T, 3)`, `betas`, optional `expression`;
  * `smplx`: npz with the SMPL-X parameter names (what hsi-render itself writes);
  * `trumans`: the per-segment pickle (numpy arrays only; see scenes/safe_pickle.py).
"""
from pathlib import Path

import numpy as np

from .errors import InputError, check_finite
from .safe_pickle import load_numpy_pickle

PARAM_WIDTHS = {
    "global_orient": 3, "body_pose": 63, "left_hand_pose": None, "right_hand_pose": None,
    "jaw_pose": 3, "leye_pose": 3, "reye_pose": 3, "expression": None, "transl": 3,
}
REQUIRED = ("global_orient", "body_pose", "transl")


def _from_amass(data):
    poses = np.asarray(data["poses"])
    if poses.ndim != 2 or poses.shape[1] < 165:
        raise InputError(f"'poses' has shape {poses.shape}, expected (T, 165)", field="poses")
    out = {
        "global_orient": poses[:, 0:3], "body_pose": poses[:, 3:66], "jaw_pose": poses[:, 66:69],
        "leye_pose": poses[:, 69:72], "reye_pose": poses[:, 72:75],
        "left_hand_pose": poses[:, 75:120], "right_hand_pose": poses[:, 120:165],
        "transl": np.asarray(data["trans"]),
    }
    for key in ("betas", "expression"):
        if key in data:
            out[key] = np.asarray(data[key])
    return out


def load_motion(path, motion_format="auto", frame_start=0, frames=None) -> dict:
    """Returns {name: array}: per-frame (T, D) arrays for frames [frame_start, frame_start+frames),
    plus `betas (B,)` (zeros when absent or empty). Raises InputError naming file/field/frame."""
    path = Path(path)
    if not path.is_file():
        raise InputError("motion file not found", file=path)
    if path.suffix == ".pkl":
        data = load_numpy_pickle(path)
        if not isinstance(data, dict):
            raise InputError("TRUMANS pickle must hold a dict of arrays", file=path)
    else:
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
        except (ValueError, OSError) as exc:
            raise InputError(f"cannot read motion npz ({exc})", file=path) from None
    if motion_format == "auto":
        motion_format = "amass" if "poses" in data else "smplx"
    try:
        params = _from_amass(data) if motion_format == "amass" else {
            k: np.asarray(data[k]) for k in list(PARAM_WIDTHS) + ["betas"] if k in data
        }
    except InputError as exc:
        raise InputError(str(exc), file=path) from None
    for key in REQUIRED:
        if key not in params:
            raise InputError("missing motion parameter", file=path, field=key)
    total = len(params["global_orient"])
    hand_width = 45
    for side in ("left_hand_pose", "right_hand_pose"):
        if side not in params:
            params[side] = np.zeros((total, hand_width))
    for key, width in PARAM_WIDTHS.items():
        if key not in params:
            continue
        arr = np.asarray(params[key], np.float64)
        if arr.ndim != 2 or len(arr) != total or (width is not None and arr.shape[1] != width):
            want = f"({total}, {width if width else 'K'})"
            raise InputError(f"has shape {arr.shape}, expected {want}", file=path, field=key)
        check_finite(arr, file=path, field=key)
        params[key] = arr
    betas = np.asarray(params.get("betas", np.zeros(10)), np.float64).reshape(-1)
    if betas.size == 0:  # TRUMANS stores an empty array: the mean shape
        betas = np.zeros(10)
    params["betas"] = betas[:300] if betas.ndim == 1 else betas
    frames = total - frame_start if frames is None else frames
    if frame_start + frames > total:
        raise InputError(f"motion has {total} frames; the manifest needs frames "
                         f"{frame_start}..{frame_start + frames - 1}", file=path, field="frames",
                         frame=total)
    window = slice(frame_start, frame_start + frames)
    return {k: (v if k == "betas" else v[window]) for k, v in params.items()}


def save_motion(path, params):
    """Write an `smplx`-format npz atomically."""
    from .io_utils import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in params.items()})
