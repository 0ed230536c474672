"""`hsi-render import-omomo FILE.p` / `import-grab FOLDER`: one sequence manifest per take of a
many-sequence dataset file or folder, ready for `batch` (as import-trumans writes them)."""
from pathlib import Path

import numpy as np
import yaml

from scenes.errors import InputError
from scenes.importers.hsi_datasets import grab, omomo, read_take
from scenes.io_utils import confined, write_text
from scenes.sequence.manifest_schema import FORMAT

FPS = 30.0


def _frames(take):
    total = len(take.params["transl"])
    return int(np.floor((total - 1) * FPS / take.fps + 1e-9)) + 1 if abs(take.fps - FPS) > 1e-9 else total


def _takes(dataset, source):
    """[(take name, DatasetTake, the manifest's person fields)] of a file or folder."""
    source = Path(source).resolve()
    if dataset == "omomo":
        names = omomo.sequences(source)
        return [(take.name, take, {"motion": str(source), "motion_format": "omomo", "sequence": name})
                for take, name in ((read_take("omomo", source, name), name) for name in names.values())]
    files = grab.sequences(source)
    if not files:
        raise InputError("holds no GRAB sequence (.npz)", file=source)
    return [(take.name, take, {"motion": str(path), "motion_format": "grab"})
            for take, path in ((read_take("grab", path), path) for path in files)]


def import_dataset(dataset, source, out, model):
    """Write out/<take>/sequence.yaml per take; returns their paths."""
    out = Path(out)
    model = "standin" if model == "standin" else str(Path(model).resolve())
    if model == "standin":
        from scenes.body.standin_model import write_standin

        model = str(write_standin(out / "SMPLX_NEUTRAL.npz"))
    written = []
    for name, take, person in _takes(dataset, source):
        folder = confined(out, name, what="sequence name")
        manifest = {"format": FORMAT, "name": name, "fps": FPS, "frames": _frames(take),
                    "human": {"model": model, **person}}
        path = folder / "sequence.yaml"
        folder.mkdir(parents=True, exist_ok=True)
        write_text(path, yaml.safe_dump(manifest, sort_keys=False))
        written.append(path)
    return written
