"""SMPL-X motion files -> one dict of per-frame parameter arrays.

Formats:
  * `amass`: npz with `poses (T, 165)` (SMPL-X: root, body 63, jaw, leye, reye, lhand 45,
    rhand 45) or `poses (T, 156)` (SMPL+H: root, body 63, lhand 45, rhand 45; jaw and eyes are
    set to zero), `trans (T, 3)`, `betas`, optional `expression`, `mocap_framerate`;
  * `smplx`: npz with the SMPL-X parameter names (what hsi-render itself writes);
  * `trumans`: the per-segment pickle (numpy arrays only; see scenes/safe_pickle.py).
"""
import logging
from pathlib import Path

import numpy as np

from scenes.errors import InputError, check_finite
from scenes.importers.safe_arrays import load_npz
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.io_utils import atomic_path

log = logging.getLogger(__name__)

PARAM_WIDTHS = {
    "global_orient": 3, "body_pose": 63, "left_hand_pose": None, "right_hand_pose": None,
    "jaw_pose": 3, "leye_pose": 3, "reye_pose": 3, "expression": None, "transl": 3,
}
REQUIRED = ("global_orient", "body_pose", "transl")


SMPLH_WIDTH, SMPLX_WIDTH = 156, 165


def _from_smplh(poses, data, path, betas_given=False):
    """SMPL+H's 21 body joints and 2x15 hand joints are SMPL-X's, in the same order."""
    zeros = np.zeros((len(poses), 3))
    out = {"global_orient": poses[:, 0:3], "body_pose": poses[:, 3:66], "jaw_pose": zeros,
           "leye_pose": zeros, "reye_pose": zeros, "left_hand_pose": poses[:, 66:111],
           "right_hand_pose": poses[:, 111:156], "transl": np.asarray(data["trans"])}
    if "betas" in data and np.any(np.asarray(data["betas"]) != 0):
        if betas_given:
            log.info("%s: SMPL+H motion; its SMPL+H betas are replaced by the manifest's `human.betas`", path)
        else:
            log.warning("%s: SMPL+H motion; its betas are SMPL+H shape coefficients, not SMPL-X's, so they "
                        "are not used (mean shape). Give SMPL-X betas with `human.betas` in the manifest.", path)
    return out


def from_amass(data, path=None, betas_given=False):
    poses = np.asarray(data["poses"])
    if poses.ndim == 2 and poses.shape[1] == SMPLH_WIDTH:
        return _from_smplh(poses, data, path, betas_given)
    if poses.ndim != 2 or poses.shape[1] < SMPLX_WIDTH:
        raise InputError(f"'poses' has shape {poses.shape}, expected (T, 165) (SMPL-X) or (T, 156) (SMPL+H)",
                         field="poses")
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


def checked_params(params, path):
    """The motion parameters with the required ones present, every array numeric of its width
    and frame count and finite (float64), missing hands at rest and betas one vector (zeros when
    empty): InputError naming the file and field otherwise. Every motion reader (the motion
    loader, import-trumans) checks through here."""
    for key in REQUIRED:
        if key not in params:
            raise InputError("missing motion parameter", file=path, field=key)
    orient = np.asarray(params["global_orient"])
    total = len(orient) if orient.ndim else 0
    params = dict(params)
    for side in ("left_hand_pose", "right_hand_pose"):
        if side not in params:
            params[side] = np.zeros((total, 45))
    for key, width in PARAM_WIDTHS.items():
        if key not in params:
            continue
        arr = np.asarray(params[key])
        if arr.dtype.kind not in "fiub" or arr.ndim != 2 or len(arr) != total or \
                (width is not None and arr.shape[1] != width):
            want = f"({total}, {width if width else 'K'})"
            raise InputError(f"has shape {arr.shape} ({arr.dtype}), expected {want} numbers", file=path, field=key)
        params[key] = check_finite(arr.astype(np.float64), file=path, field=key)
    betas = np.asarray(params.get("betas", np.zeros(10)))
    if betas.ndim == 2 and betas.shape[0] == 1:
        betas = betas[0]
    if betas.dtype.kind not in "fiub" or betas.ndim != 1:
        raise InputError(f"has shape {betas.shape} ({betas.dtype}); betas are one shape vector (B,) of numbers "
                         f"per sequence", file=path, field="betas")
    betas = check_finite(betas.astype(np.float64), file=path, field="betas")
    if betas.size == 0:  # TRUMANS stores an empty array: the mean shape
        betas = np.zeros(10)
    params["betas"] = betas[:300]
    return params


def check_hand_widths(params, use_pca, file=None):
    """Full axis-angle hands are 45 values; PCA coefficients (use_pca) at most 45."""
    for side in ("left_hand_pose", "right_hand_pose"):
        width = params[side].shape[1]
        if not use_pca and width != 45:
            raise InputError(f"has {width} values per frame; full hand poses have 45 (15 joints x 3), or set "
                             f"`human.use_pca: true` for PCA coefficients", file=file, field=side)
        if use_pca and not 1 <= width <= 45:
            raise InputError(f"has {width} PCA coefficients; 1..45 are possible", file=file, field=side)


def source_fps(data):
    """The motion file's own frame rate, if it says (AMASS: `mocap_framerate`)."""
    for key in ("mocap_framerate", "mocap_frame_rate", "fps"):
        if key in data:
            value = float(np.asarray(data[key]).reshape(-1)[0])
            return value if np.isfinite(value) and value > 0 else None
    return None


ROTATION_KEYS = ("global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose",
                 "right_hand_pose")


def resample(params, src_fps, dst_fps, use_pca=False):
    """Per-frame parameters at dst_fps: joint rotations by slerp, translation and blend-shape
    coefficients linearly. Frame k of the result is at time k / dst_fps."""
    return params_at(params, resampled_times(len(params["global_orient"]), src_fps, dst_fps), use_pca)


def resampled_times(total, src_fps, dst_fps):
    """The source frame (fractional) of each frame at dst_fps, over a motion of `total` frames."""
    count = int(np.floor((total - 1) * dst_fps / src_fps + 1e-9)) + 1
    return np.arange(count) * (src_fps / dst_fps)


def params_at(params, times, use_pca=False):
    """The parameters at fractional frame times (T',): joint rotations by slerp between the
    neighbouring frames, translation and blend-shape coefficients linearly (resampling, and
    motion blur's sub-frames)."""
    from scipy.spatial.transform import Rotation

    total = len(params["global_orient"])
    times = np.asarray(times, np.float64)
    count = len(times)
    lo = np.minimum(np.floor(times).astype(int), total - 1)
    hi = np.minimum(lo + 1, total - 1)
    alpha = (times - lo)[:, None]
    out = {}
    for key, value in params.items():
        if key == "betas":
            out[key] = value
        elif key in ROTATION_KEYS and not (use_pca and key.endswith("hand_pose")):
            joints = value.reshape(total, -1, 3)
            a = Rotation.from_rotvec(joints[lo].reshape(-1, 3))
            b = Rotation.from_rotvec(joints[hi].reshape(-1, 3))
            step = (a.inv() * b).as_rotvec() * np.repeat(alpha, joints.shape[1], axis=0)
            interpolated = (a * Rotation.from_rotvec(step)).as_rotvec().reshape(count, -1)
            # On a recorded frame keep the file's own axis-angle (scipy returns the equivalent
            # one with angle <= pi; AMASS stores some beyond pi).
            out[key] = np.where(alpha < 1e-12, value[lo], interpolated)
        else:
            out[key] = value[lo] * (1 - alpha) + value[hi] * alpha
    return out


def load_motion(path, motion_format="auto", frame_start=0, frames=None, fps=None, resample_fps=True,
                use_pca=False, betas_given=False, manifest=None) -> dict:
    """Returns {name: array}: per-frame (T, D) arrays for frames [frame_start, frame_start+frames),
    plus `betas (B,)` (zeros when absent or empty). fps: the sequence's frame rate; a file at
    another rate is resampled to it (or refused if resample_fps is False). Raises InputError
    naming file/field/frame. betas_given: the manifest gives `human.betas` (they replace the
    file's). manifest: the manifest's path, named when its frame_start/frames do not fit."""
    path = Path(path)
    if not path.is_file():
        raise InputError("motion file not found", file=path)
    if path.suffix == ".pkl":
        data = load_numpy_pickle(path, sparse=False)
        if not isinstance(data, dict):
            raise InputError("TRUMANS pickle must hold a dict of arrays", file=path)
    else:
        data = load_npz(path)
    if motion_format == "auto":
        motion_format = "amass" if "poses" in data else "smplx"
    try:
        params = from_amass(data, path, betas_given) if motion_format == "amass" else {
            k: np.asarray(data[k]) for k in list(PARAM_WIDTHS) + ["betas"] if k in data
        }
    except InputError as exc:
        raise InputError(str(exc), file=path) from None
    return windowed(params, source_fps(data), path, frame_start, frames, fps, resample_fps, use_pca, manifest)[0]


def windowed(params, rate, path, frame_start=0, frames=None, fps=None, resample_fps=True, use_pca=False,
             manifest=None):
    """(params, times): a motion's parameters checked, resampled from its rate to the sequence's
    fps and cut to [frame_start, frame_start + frames); times (T,) the source frame (fractional)
    each output frame is taken at, for what moves with the motion (a dataset's objects)."""
    params = checked_params(params, path)
    total = len(params["global_orient"])
    times = np.arange(total, dtype=np.float64)
    if fps is not None and rate is not None and abs(rate - fps) > 1e-6 * fps:
        if not resample_fps:
            raise InputError(f"motion is at {rate:g} fps but the sequence is at {fps:g} fps; set "
                             f"`human.resample: true` or the manifest's fps to {rate:g}", file=path,
                             field="mocap_framerate")
        times = resampled_times(total, rate, fps)
        params = params_at(params, times, use_pca)
        total = len(params["global_orient"])
        log.warning("%s: resampled from %g to %g fps (%d frames; slerp for rotations, linear for translation)",
                    path, rate, fps, total)
    frames = total - frame_start if frames is None else frames
    if frame_start + frames > total:
        # A start beyond what the motion leaves is the start's fault, not the frame count's.
        field = "human.frame_start" if frame_start > 0 else "frames"
        raise InputError(f"motion {path.name} has {total} frames (at {fps or rate or 0:g} fps); human.frame_start "
                         f"{frame_start} + frames {frames} needs frames {frame_start}..{frame_start + frames - 1}",
                         file=manifest or path, field=field, frame=total)
    check_hand_widths(params, use_pca, path)
    window = slice(frame_start, frame_start + frames)
    return {k: (v if k == "betas" else v[window]) for k, v in params.items()}, times[window]


def save_motion(path, params):
    """Write an `smplx`-format npz atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in params.items()})
