"""InterCap (the release's `Res/<subject>/<object>/Seg_<k>/` folders): SMPL-X fits per frame in
PROX's layout (`<frame>/000.pkl`, hands as PCA coefficients, `flat_hand_mean` false), in the
colour camera's frame, and the object's track in `res.pkl`: a list of per-frame dicts (or one
dict of per-frame arrays) with `ob_pose` (axis-angle) and `ob_trans`, on the object mesh
`objects/<object>.ply` (or .obj) under the InterCap root, the object named by `obj_name` in
res.pkl or else the folder above the segment. The camera's calibration JSON beside the segment
(`calibration.json`: `camera_to_world` 4x4, or `R` 3x3 and `T` 3 taking camera points to the world)
takes bodies and objects to its world, z up; without one the OpenCV camera axes are turned to
z up, (x, y, z) -> (x, z, -y), and the take set on the floor by the body's lowest point. 30 fps."""
import json
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.behave import CAMERA_TO_Z_UP
from scenes.importers.hsi_datasets.classes import object_class
from scenes.importers.hsi_datasets.prox import frame_fits
from scenes.importers.hsi_datasets.take import DatasetTake, TakeObject, array, axis_angle_poses, same_length, text
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.io_utils import confined, safe_name

FPS = 30.0


def _track(path, frames):
    data = load_numpy_pickle(path, sparse=False)
    if isinstance(data, list):
        if not all(isinstance(d, dict) for d in data):
            raise InputError("res.pkl holds a list of per-frame dicts", file=path)
        pose = np.stack([array(d, "ob_pose", path, (None,))[:3] if np.ndim(d.get("ob_pose", 0)) == 1 else
                         array(d, "ob_pose", path, (1, 3))[0] for d in data]) if data else np.zeros((0, 3))
        trans = np.stack([array(d, "ob_trans", path, (None,))[:3] if np.ndim(d.get("ob_trans", 0)) == 1 else
                          array(d, "ob_trans", path, (1, 3))[0] for d in data]) if data else np.zeros((0, 3))
        name = data[0].get("obj_name") if data else None
    elif isinstance(data, dict):
        pose, trans = array(data, "ob_pose", path, (None, 3)), array(data, "ob_trans", path, (None, 3))
        name = data.get("obj_name")
    else:
        raise InputError("res.pkl holds per-frame object poses (a list of dicts, or a dict of arrays)", file=path)
    if pose.shape[1] != 3 or trans.shape[1] != 3:
        raise InputError("ob_pose and ob_trans hold 3 numbers per frame", file=path, field="ob_pose")
    same_length(path, ob_pose=pose, ob_trans=trans)
    if len(pose) != frames:
        raise InputError(f"has {len(pose)} frames but the segment has {frames} fits", file=path, field="ob_pose")
    return axis_angle_poses(pose, trans), name


def _calibration(path):
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the calibration ({type(exc).__name__})", file=path) from None
    if not isinstance(value, dict):
        raise InputError("a calibration JSON is an object", file=path)
    try:
        if "camera_to_world" in value:
            matrix = np.asarray(value["camera_to_world"], np.float64)
        else:
            matrix = np.eye(4)
            matrix[:3, :3] = np.asarray(value["R"], np.float64)
            matrix[:3, 3] = np.asarray(value["T"], np.float64).reshape(3)
    except (KeyError, TypeError, ValueError):
        raise InputError("needs camera_to_world (4x4) or R (3x3) and T (3)", file=path) from None
    r = matrix[:3, :3] if matrix.shape == (4, 4) else np.zeros((3, 3))
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all() or np.abs(r @ r.T - np.eye(3)).max() > 1e-4 \
            or np.linalg.det(r) < 0:
        raise InputError("is not a finite rigid camera-to-world transform", file=path)
    return matrix


def read(path, sequence=None, root=None, **_):
    folder = Path(path)
    if not folder.is_dir():
        raise InputError("an InterCap segment is a folder (Res/<subject>/<object>/Seg_<k>)", file=folder)
    fits = folder / "frames" if (folder / "frames").is_dir() else folder
    params, _ = frame_fits(fits)
    frames = len(params["transl"])
    res = folder / "res.pkl"
    if not res.is_file():
        raise InputError("object track not found", file=res)
    poses, name = _track(res, frames)
    name = safe_name(text({"obj_name": name}, "obj_name", res) if name is not None else folder.parent.name,
                     what="object name", file=res, field="obj_name")
    base = Path(root) if root is not None else folder.parents[3]  # <root>/Res/<subject>/<object>/Seg_<k>
    mesh = next((m for m in (confined(base, "objects", f"{name}{ext}") for ext in (".ply", ".obj")) if m.is_file()),
                None)
    if mesh is None:
        raise InputError(f"object mesh not found (objects/{name}.ply or .obj)", file=base / "objects")
    calibration = folder / "calibration.json"
    to_world = _calibration(calibration) if calibration.is_file() else CAMERA_TO_Z_UP.copy()
    return DatasetTake("intercap", safe_name(f"{folder.parent.name}_{folder.name}", what="sequence name", file=folder),
                       params, FPS, to_world, [TakeObject(name, object_class(name), mesh, poses)], use_pca=True,
                       flat_hand_mean=False, place_on_floor=not calibration.is_file())
