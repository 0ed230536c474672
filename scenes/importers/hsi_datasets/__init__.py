"""Human–object datasets read as their own loaders read them (one module each): OMOMO, GRAB,
BEHAVE, InterCap, PROX, CIRCLE, HOI-M3. `read_take(format, ...)` -> take.DatasetTake. LINGO
ships in TRUMANS' release layout: `hsi-render import-trumans` reads it."""
import importlib

DATASET_FORMATS = ("omomo", "grab", "behave", "intercap", "prox", "circle", "hoim3")


def read_take(dataset, path, sequence=None, root=None, scene=None, rotations="auto"):
    """The take `sequence` of the dataset file or folder at `path` (root: the dataset's folder
    for meshes, scans and calibration, else found from `path` by its layout)."""
    module = importlib.import_module(f"scenes.importers.hsi_datasets.{dataset}")
    return module.read(path, sequence=sequence, root=root, scene=scene, rotations=rotations)
