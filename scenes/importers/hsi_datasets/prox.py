"""PROX (mohamedhassanmus/prox, its PROXD fits): a recording folder `PROXD/<scene>_<sub>_<k>/`
with one SMPL-X fit per frame, `results/<frame>/000.pkl` (arrays of one row: `global_orient`,
`body_pose` (63), `transl`, `betas`, `jaw_pose`, `leye_pose`, `reye_pose`, `expression`, and the
hands as 12 PCA coefficients, `left_hand_pose`/`right_hand_pose`, expanded with the model's own
hand components; `flat_hand_mean` false, as PROX's fitting config). The fits are in the Kinect
colour camera's frame; `cam2world/<scene>.json` (a 4x4) takes them to the scan's world, z up,
where the static scan `scenes/<scene>.ply` is the scene. PROX's colour frames are mirrored;
its fits are not (nothing here reads the images). 30 fps. InterCap keeps its per-frame fits in
this layout too (scenes/importers/hsi_datasets/intercap.py)."""
import json
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.take import (DatasetTake, TakeScene, array, betas_of, existing, listed,
                                                same_length)
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.io_utils import confined, safe_name

FPS = 30.0
ROW_KEYS = {"global_orient": 3, "body_pose": 63, "transl": 3, "jaw_pose": 3, "leye_pose": 3, "reye_pose": 3}
HAND_KEYS = ("left_hand_pose", "right_hand_pose")


def frame_fits(folder, fit_name="000.pkl"):
    """SMPL-X parameters over the frame folders `folder/<frame>/<fit_name>`, in name order, and
    the first fit's betas: (params, fit files)."""
    frames = listed(folder, sorted(p for p in Path(folder).iterdir() if p.is_dir())) if Path(folder).is_dir() else []
    if not frames:
        raise InputError(f"holds no frame folders with {fit_name}", file=folder)
    rows = {k: [] for k in (*ROW_KEYS, *HAND_KEYS, "expression")}
    files, betas = [], None
    for frame in frames:
        path = existing(frame / fit_name, "fit", "per-frame fit")
        fit = load_numpy_pickle(path, sparse=False)
        for key, width in ROW_KEYS.items():
            rows[key].append(array(fit, key, path, (1, width))[0])
        for key in HAND_KEYS:
            rows[key].append(array(fit, key, path, (1, None))[0])
        if "expression" in fit:
            rows["expression"].append(array(fit, "expression", path, (1, None))[0])
        if betas is None:
            betas = betas_of(fit, "betas", path)
        files.append(path)
    params = {k: np.stack(v) for k, v in rows.items() if v}
    if "expression" in params and len(params["expression"]) != len(frames):
        raise InputError("holds expression in some frames only", file=folder, field="expression")
    same_length(folder, **params)
    params["betas"] = betas
    return params, files


def _matrix(path, field_name):
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the camera-to-world JSON ({type(exc).__name__})", file=path) from None
    if isinstance(value, dict):
        value = value.get("cam2world", value.get("camera_to_world"))
    try:
        matrix = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise InputError("is not a 4x4 matrix of numbers", file=path, field=field_name) from None
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all() or np.abs(matrix[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise InputError(f"is not a finite 4x4 rigid transform (shape {matrix.shape})", file=path, field=field_name)
    r = matrix[:3, :3]
    if np.abs(r @ r.T - np.eye(3)).max() > 1e-4 or np.linalg.det(r) < 0:
        raise InputError("its rotation is not a rotation (orthonormal, determinant +1)", file=path, field=field_name)
    return matrix


def read(path, sequence=None, root=None, scene=None, **_):
    folder = Path(path)
    if not folder.is_dir():
        raise InputError("a PROX recording is a folder (PROXD/<scene>_<sub>_<k>)", file=folder)
    params, _ = frame_fits(folder / "results")
    scene_name = safe_name(folder.name.split("_")[0], what="scene name", file=folder)
    base = Path(root) if root is not None else folder.parent.parent
    cam2world = _matrix(existing(confined(base, "cam2world", f"{scene_name}.json"), "cam2world"), "cam2world")
    scan = Path(scene) if scene is not None else existing(confined(base, "scenes", f"{scene_name}.ply"), "scenes",
                                                          "scene scan")
    return DatasetTake("prox", safe_name(folder.name, what="sequence name", file=folder), params, FPS, cam2world,
                       [], [TakeScene(scan)], use_pca=True, flat_hand_mean=False)
