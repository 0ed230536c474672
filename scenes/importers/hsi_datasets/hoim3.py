"""HOI-M3 / HODome (Juzezhang/NeuralDome_Toolbox): per sequence `smplx/<Seq>.npz` (SMPL-X
parameters by smplx's names: `global_orient`, `body_pose`, `transl`, `betas`, hands as 45
axis-angle values, optional jaw/eyes/expression) and `object/<Seq>.npz` with `object_R`
(T, 3, 3), `object_T` (T, 3) and `object_name`, on the mesh `object_mesh/<name>.obj` under the
root: v = R v + T. Z up as stored, 30 fps. The toolbox's README warns that one upload stored
`object_R` transposed: `human.rotations: transposed` reads it so; `auto` (the default) takes,
of R and Rᵀ, the one whose object ever comes to rest on the floor (its lowest point over the
take closest to z = 0 without going under), and `as_stored` reads it as it is."""
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.importers.hsi_datasets.classes import object_class
from scenes.importers.hsi_datasets.take import (DatasetTake, TakeObject, array, betas_of, existing, mesh_vertices,
                                                rigid_poses, rotation_check, same_length, text)
from scenes.importers.safe_arrays import load_npz
from scenes.io_utils import confined, safe_name

FPS = 30.0
BODY = {"global_orient": 3, "body_pose": 63, "transl": 3, "left_hand_pose": 45, "right_hand_pose": 45}
OPTIONAL = {"jaw_pose": 3, "leye_pose": 3, "reye_pose": 3}
AMBIGUOUS_M = 0.005  # both readings rest within this of the floor: the file's own reading is kept


def rotation_layout(rotations, translations, vertices, choice):
    """'as_stored' or 'transposed' for `choice` auto|as_stored|transposed (auto: module docstring)."""
    if choice != "auto":
        return choice

    def floor_gap(r):
        lowest = np.einsum("tij,vj->tvi", r, vertices)[..., 2].min(axis=1) + translations[:, 2]
        low = float(lowest.min())
        return abs(low) + (10.0 * -low if low < 0 else 0.0)  # under the floor is worse than above it

    stored, transposed = floor_gap(rotations), floor_gap(np.swapaxes(rotations, 1, 2))
    if abs(stored - transposed) <= AMBIGUOUS_M:
        return "as_stored"
    return "as_stored" if stored < transposed else "transposed"


def read(path, sequence=None, root=None, rotations="auto", **_):
    path = Path(path)
    data = load_npz(path)
    params = {k: array(data, k, path, (None, w)) for k, w in BODY.items()}
    params.update({k: array(data, k, path, (None, w)) for k, w in OPTIONAL.items() if k in data})
    if "expression" in data:
        params["expression"] = array(data, "expression", path, (None, None))
    same_length(path, **params)
    if "betas" in data:
        params["betas"] = betas_of(data, "betas", path)
    base = Path(root) if root is not None else path.parent.parent
    object_file = existing(confined(base, "object", path.name), "object", "object track")
    track = load_npz(object_file)
    r = rotation_check(array(track, "object_R", object_file, (None, 3, 3)), object_file, "object_R")
    t = array(track, "object_T", object_file, (None, 3))
    same_length(object_file, object_R=r, object_T=t)
    if len(r) != len(params["transl"]):
        raise InputError(f"has {len(r)} frames but the body has {len(params['transl'])}", file=object_file,
                         field="object_R")
    name = safe_name(text(track, "object_name", object_file), what="object name", file=object_file,
                     field="object_name")
    mesh = existing(confined(base, "object_mesh", f"{name}.obj"), "object_mesh", "object mesh")
    layout = rotation_layout(r, t, mesh_vertices(mesh, "object_mesh"), rotations)
    r = np.swapaxes(r, 1, 2) if layout == "transposed" else r
    take = DatasetTake("hoim3", safe_name(path.stem, what="sequence name", file=path), params, FPS, np.eye(4),
                       [TakeObject(name, object_class(name), mesh, rigid_poses(r, t))])
    take.notes = {"object_R": layout}
    return take
