"""OMOMO (lijiaman/omomo_release, `manip/data/hand_foot_dataset.py`): one joblib `.p` (a
pickle) holding every sequence, keyed by index, each a dict with `seq_name`, the SMPL-X body
(`trans`, `root_orient`, `pose_body` (T, 63), `betas` (1, 16), `gender`; no hands) and its one
object (`obj_rot` (T, 3, 3), `obj_trans` (T, 3[, 1]), `obj_scale` (T[, 1])), placed on
`captured_objects/<object>_cleaned_simplified.obj` as v = s R v + t. The object's name is the
second field of `seq_name` (`sub3_largetable_004`). Z up, 30 fps: the world as stored."""
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.classes import object_class
from scenes.importers.hsi_datasets.take import (DatasetTake, TakeObject, array, betas_of, existing, rigid_poses,
                                                rotation_check, same_length, text)
from scenes.importers.safe_pickle import load_numpy_pickle
from scenes.io_utils import confined, safe_name

FPS = 30.0
MESH_FOLDER = "captured_objects"


def sequences(path):
    """{index: seq_name} of the file's sequences, in the file's order."""
    data = _read(path)
    return {key: text(entry, "seq_name", path) for key, entry in data.items()}


def _read(path):
    data = load_numpy_pickle(path, sparse=False, joblib=True)
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise InputError("an OMOMO file holds a dict of sequences (index -> dict of arrays)", file=path)
    return data


def _select(data, sequence, path):
    if isinstance(sequence, int) or (isinstance(sequence, str) and sequence.isdigit()):
        index = int(sequence)
        keys = list(data)
        if index in data:
            return data[index]
        if 0 <= index < len(keys):
            return data[keys[index]]
        raise InputError(f"has {len(keys)} sequences; index {index} is not one", file=path, field="sequence")
    names = {text(entry, "seq_name", path): entry for entry in data.values()}
    if sequence is None:
        if len(names) == 1:
            return next(iter(names.values()))
        raise InputError(f"holds {len(names)} sequences: name one with `human.sequence` (e.g. "
                         f"{', '.join(list(names)[:3])})", file=path, field="sequence")
    if sequence not in names:
        raise InputError(f"has no sequence '{sequence}' (e.g. {', '.join(list(names)[:3])})", file=path,
                         field="sequence")
    return names[sequence]


def read(path, sequence=None, root=None, **_):
    path = Path(path)
    entry = _select(_read(path), sequence, path)
    name = text(entry, "seq_name", path)
    trans = array(entry, "trans", path, (None, 3))
    params = {"transl": trans, "global_orient": array(entry, "root_orient", path, (None, 3)),
              "body_pose": array(entry, "pose_body", path, (None, 63))}
    params["betas"] = betas_of(entry, "betas", path)
    rot = array(entry, "obj_rot", path, (None, 3, 3))
    obj_trans = array(entry, "obj_trans", path, (None, 3) + ((1,) if np.ndim(entry.get("obj_trans")) == 3 else ()))
    scale = array(entry, "obj_scale", path, (None,) + ((1,) if np.ndim(entry.get("obj_scale")) == 2 else ()))
    same_length(path, trans=trans, root_orient=params["global_orient"], pose_body=params["body_pose"], obj_rot=rot,
                obj_trans=obj_trans, obj_scale=scale)
    rotation_check(rot, path, "obj_rot")
    objects = []
    parts = name.split("_")
    if len(parts) < 2:
        raise InputError(f"seq_name '{name}' names no object (sub<N>_<object>_<take>)", file=path, field="seq_name")
    obj = safe_name(parts[1], what="object name", file=path, field="seq_name")
    base = Path(root) if root is not None else path.parent
    mesh = existing(confined(base, MESH_FOLDER, f"{obj}_cleaned_simplified.obj", what="object name", file=path,
                             field="seq_name"), "seq_name", "object mesh")
    objects.append(TakeObject(obj, object_class(obj), mesh, rigid_poses(rot, obj_trans.reshape(-1, 3), scale)))
    gender = text(entry, "gender", path, "neutral")
    return DatasetTake("omomo", safe_name(name, what="sequence name", file=path, field="seq_name"), params, FPS,
                       np.eye(4), objects, gender=gender if gender in ("male", "female", "neutral") else "neutral")
