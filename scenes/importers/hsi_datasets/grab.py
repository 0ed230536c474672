"""GRAB (otaheri/GRAB, `grab/grab_preprocessing.py` and its `tools/`): one `.npz` per sequence
(`grab/s<N>/<object>_<intent>_<k>.npz`) whose members are pickled dicts (object arrays), read
through the numpy-only unpickler. The body: `body.params` (SMPL-X `transl`, `global_orient`,
`body_pose`, `jaw_pose`, `leye_pose`, `reye_pose`, and the hands as `n_comps` PCA
coefficients), `body.vtemp`, the subject's personalised template (a mesh path relative to the
GRAB root, used instead of betas), `gender`, `framerate` (120). The objects: `object.params`
(`global_orient` axis-angle, `transl`) on `object.object_mesh`, and the table likewise
(`table.params`, `table.table_mesh`). As GRAB's own loader builds the body:
`smplx.create(num_pca_comps=n_comps, v_template=vtemp)` with smplx's defaults (PCA hands,
`flat_hand_mean` false). Z up, as stored. Per-vertex `contact` ids are not read (B.6 contact
is computed)."""
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.classes import object_class
from scenes.importers.hsi_datasets.take import (DatasetTake, TakeObject, array, axis_angle_poses, existing, listed,
                                                mapping, mesh_vertices, relative_file, same_length, text)
from scenes.importers.safe_arrays import load_npz
from scenes.io_utils import safe_name

BODY_KEYS = ("global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "transl")


def grab_root(path):
    """<root>/grab/s1/x.npz -> <root> (where `tools/` is)."""
    return Path(path).resolve().parent.parent.parent


def sequences(folder):
    """The sequence files under a GRAB folder (grab/s*/*.npz, or any .npz below it), sorted."""
    return listed(folder, sorted(Path(folder).rglob("*.npz")))


def _rigid(data, key, mesh_key, root, path, frames):
    entry = mapping(data, key, path)
    params = mapping(entry, "params", path)
    orient = array(params, "global_orient", path, (None, 3))
    transl = array(params, "transl", path, (None, 3))
    same_length(path, **{f"{key}.params.global_orient": orient, f"{key}.params.transl": transl})
    if len(orient) != frames:
        raise InputError(f"has {len(orient)} frames but the body has {frames}", file=path, field=f"{key}.params")
    mesh = existing(relative_file(root, entry.get(mesh_key), path, f"{key}.{mesh_key}"), f"{key}.{mesh_key}",
                    "object mesh")
    return mesh, axis_angle_poses(orient, transl)


def read(path, sequence=None, root=None, **_):
    path = Path(path)
    data = load_npz(path, objects=True)
    root = Path(root) if root is not None else grab_root(path)
    body = mapping(data, "body", path)
    params_in = mapping(body, "params", path)
    params = {k: array(params_in, k, path, (None, 3 if k != "body_pose" else 63)) for k in BODY_KEYS}
    n_comps = int(array(data, "n_comps", path, ()) if "n_comps" in data else
                  np.shape(params_in.get("left_hand_pose", np.zeros((0, 24))))[-1])
    for side in ("left_hand_pose", "right_hand_pose"):
        params[side] = array(params_in, side, path, (None, n_comps))
    same_length(path, **{f"body.params.{k}": v for k, v in params.items()})
    frames = len(params["transl"])
    vtemp_path = relative_file(root, body.get("vtemp"), path, "body.vtemp")
    vtemp = mesh_vertices(vtemp_path, "body.vtemp")
    fps = float(array(data, "framerate", path, ())) if "framerate" in data else 120.0
    objects = []
    mesh, poses = _rigid(data, "object", "object_mesh", root, path, frames)
    name = safe_name(text(data, "obj_name", path, mesh.stem), what="object name", file=path, field="obj_name")
    objects.append(TakeObject(name, object_class(name), mesh, poses))
    if "table" in data:
        mesh, poses = _rigid(data, "table", "table_mesh", root, path, frames)
        objects.append(TakeObject("table", "table", mesh, poses))
    gender = text(data, "gender", path, "neutral")
    name = safe_name(f"{path.parent.name}_{path.stem}", what="sequence name", file=path)
    return DatasetTake("grab", name, params, fps, np.eye(4), objects, v_template=vtemp, v_template_path=vtemp_path,
                       use_pca=True,
                       flat_hand_mean=False, gender=gender if gender in ("male", "female", "neutral") else "neutral")
