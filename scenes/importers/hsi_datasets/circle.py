"""CIRCLE (Stanford-TML/circle_dataset): SMPL-X motions as `.npz` in AMASS's layout (`poses`
(T, 165), `trans`, `betas`, `mocap_framerate`), Y up with -Z forward, and the room it was
captured in as a static GLB. The body goes through the AMASS reader (resampled to the
manifest's fps as AMASS is) and is turned to z up by the proper rotation (x, y, z) -> (x, -z, y)
(-Z forward becomes +Y); the GLB, glTF's own +Y up, is turned the same way by the mesh loader.
The scene is `human.dataset_scene`, else `scene.glb` beside the motion."""
from pathlib import Path

from scenes.conventions import Y_UP_TO_Z_UP
from scenes.errors import InputError
from scenes.importers.hsi_datasets.take import DatasetTake, TakeScene, existing
from scenes.importers.safe_arrays import load_npz
from scenes.io_utils import safe_name
from scenes.sequence.motion import from_amass, source_fps


def read(path, sequence=None, root=None, scene=None, **_):
    path = Path(path)
    data = load_npz(path)
    if "poses" not in data:
        raise InputError("missing key (CIRCLE motions are in AMASS's layout)", file=path, field="poses")
    try:
        params = from_amass(data, path)
    except InputError as exc:
        raise InputError(str(exc), file=path) from None
    fps = source_fps(data)
    if fps is None:
        raise InputError("missing or invalid frame rate", file=path, field="mocap_framerate")
    glb = existing(Path(scene) if scene is not None else path.parent / "scene.glb", "dataset_scene", "scene GLB")
    return DatasetTake("circle", safe_name(path.stem, what="sequence name", file=path), params, fps,
                       Y_UP_TO_Z_UP.copy(), [], [TakeScene(glb)])
