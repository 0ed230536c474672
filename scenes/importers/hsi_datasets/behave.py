"""BEHAVE (xiexh20/behave-dataset): a sequence folder `sequences/<Date>_<Sub>_<object>_<action>/`.
Two releases are read:

* per frame (the first release): `t<sec>.000/person/fit02/person_fit.pkl` (SMPL+H: `pose`
  (156,), `betas` (10,), `trans` (3,)) and `t<sec>.000/<object>/fit01/<object>_fit.pkl`
  (`angle` axis-angle, `trans`), frames in name order;
* packed (later releases, 30 fps): `smpl_fit_all.npz` (`poses` (T, 156), `betas` (T, 10),
  `trans` (T, 3), `frame_times`) and `object_fit_all.npz` (`angles`, `trans`, `frame_times`).

The object's template is `objects/<object>/<object>.obj` under the BEHAVE root, centred: its fit
places it as v = R(angle) v + trans. Everything is in Kinect camera 1's frame (OpenCV axes:
x right, y down, z forward), not a world: it is turned to the z-up world by (x, y, z) ->
(x, z, -y) and set on the floor by the body's lowest point (no floor is stored). SMPL+H bodies
are read as AMASS's are: their joints are SMPL-X's, their betas are not used."""
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.classes import object_class
from scenes.importers.hsi_datasets.take import (DatasetTake, TakeObject, array, axis_angle_poses, existing, listed,
                                                same_length)
from scenes.importers.safe_arrays import load_npz
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.io_utils import confined, safe_name

FPS = 30.0
# Kinect (OpenCV) camera axes -> the z-up world: x stays, forward (z) becomes +y, down (y) becomes -z
CAMERA_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def _object_name(folder):
    parts = folder.name.split("_")
    if len(parts) < 3:
        raise InputError("a BEHAVE sequence folder is named <Date>_<Sub>_<object>_<action>", file=folder)
    return safe_name(parts[2], what="object name", file=folder)


def _smplh(poses, trans, path):
    zeros = np.zeros((len(poses), 3))
    return {"global_orient": poses[:, 0:3], "body_pose": poses[:, 3:66], "left_hand_pose": poses[:, 66:111],
            "right_hand_pose": poses[:, 111:156], "jaw_pose": zeros, "leye_pose": zeros, "reye_pose": zeros,
            "transl": trans}


def _packed(folder, obj):
    body_file, object_file = folder / "smpl_fit_all.npz", folder / "object_fit_all.npz"
    body = load_npz(body_file)
    poses, trans = array(body, "poses", body_file, (None, 156)), array(body, "trans", body_file, (None, 3))
    same_length(body_file, poses=poses, trans=trans)
    fits = load_npz(existing(object_file, "object_fit_all.npz"))
    angles, obj_trans = array(fits, "angles", object_file, (None, 3)), array(fits, "trans", object_file, (None, 3))
    same_length(object_file, angles=angles, trans=obj_trans)
    if len(angles) != len(poses):
        raise InputError(f"has {len(angles)} frames but {body_file.name} has {len(poses)}", file=object_file,
                         field="angles")
    return _smplh(poses, trans, body_file), axis_angle_poses(angles, obj_trans)


def _per_frame(folder, obj):
    frames = listed(folder, sorted(p for p in folder.iterdir() if p.is_dir() and p.name.startswith("t")))
    if not frames:
        raise InputError("holds neither frame folders (t*.000) nor smpl_fit_all.npz", file=folder)
    poses, trans, angles, obj_trans = [], [], [], []
    for frame in frames:
        body_file = frame / "person" / "fit02" / "person_fit.pkl"
        fit = load_numpy_pickle(existing(body_file, "person_fit.pkl", "body fit"), sparse=False)
        poses.append(array(fit, "pose", body_file, (156,)))
        trans.append(array(fit, "trans", body_file, (3,)))
        object_file = confined(frame, obj, "fit01", f"{obj}_fit.pkl", what="object name")
        ofit = load_numpy_pickle(existing(object_file, f"{obj}_fit.pkl", "object fit"), sparse=False)
        angles.append(array(ofit, "angle", object_file, (3,)))
        obj_trans.append(array(ofit, "trans", object_file, (3,)))
    return _smplh(np.stack(poses), np.stack(trans), folder), axis_angle_poses(np.stack(angles), np.stack(obj_trans))


def read(path, sequence=None, root=None, **_):
    folder = Path(path)
    if not folder.is_dir():
        raise InputError("a BEHAVE sequence is a folder (sequences/<Date>_<Sub>_<object>_<action>)", file=folder)
    obj = _object_name(folder)
    params, poses = _packed(folder, obj) if (folder / "smpl_fit_all.npz").is_file() else _per_frame(folder, obj)
    base = Path(root) if root is not None else folder.parent.parent
    mesh = existing(confined(base, "objects", obj, f"{obj}.obj", what="object name", file=folder), "objects",
                    "object template")
    return DatasetTake("behave", safe_name(folder.name, what="sequence name", file=folder), params, FPS,
                       CAMERA_TO_Z_UP.copy(), [TakeObject(obj, object_class(obj), mesh, poses)], smplh_betas=True,
                       place_on_floor=True)
