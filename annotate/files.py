"""Where annotate/'s files lie in a sequence's output folder, and reading them back (render's
batch chunks, loaders). Light on purpose: readers import it without the annotators."""
from pathlib import Path

import numpy as np

from scenes.output_names import ANNOTATION_FILES, ANNOTATIONS_DIR


def annotation_path(out_dir, key):
    """out_dir/annotations/<the file of `key`> (scenes/output_names.py's table)."""
    return Path(out_dir) / ANNOTATIONS_DIR / ANNOTATION_FILES[key]


def touched_ids(contact_instance):
    """(V,) int32 instance ids (-1 none) -> (V,) uint32 with 0 for none, as render's contact pass wants."""
    return np.where(contact_instance >= 0, contact_instance, 0).astype(np.uint32)


def read_contact_labels(out_dir):
    """What annotate_sequence returned, from the contact.npz it wrote under out_dir (None when
    there is none): {frame: (V,) uint32 touched instance id (0 none)}."""
    path = annotation_path(out_dir, "contact")
    if not path.is_file():
        return None
    with np.load(path) as data:
        return {int(t): touched_ids(row) for t, row in zip(data["frames"], data["contact_instance"])}
