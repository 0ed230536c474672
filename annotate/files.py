"""Where annotate/'s files lie in a sequence's output folder, and reading them back (render's
batch chunks, loaders). Light on purpose: readers import it without the annotators."""
from pathlib import Path

import numpy as np

from scenes.output_names import ANNOTATION_FILES, ANNOTATIONS_DIR, PERSON_ANNOTATIONS, person_parts


def annotation_path(out_dir, key, person=0, name=None):
    """out_dir/annotations/<the file of `key`> (scenes/output_names.py's table); a per-person
    key of person `person` (index, named `name`) in that person's folder (person_parts)."""
    folder = Path(out_dir) / ANNOTATIONS_DIR
    if key in PERSON_ANNOTATIONS:
        folder = folder.joinpath(*person_parts(person, name))
    return folder / ANNOTATION_FILES[key]


def person_folder(out_dir, person=0, name=None):
    """out_dir/annotations/ (first person) or annotations/people/<name>/: a person's own files."""
    return (Path(out_dir) / ANNOTATIONS_DIR).joinpath(*person_parts(person, name))


def touched_ids(contact_instance):
    """(V,) int32 instance ids (-1 none) -> (V,) uint32 with 0 for none, as render's contact pass wants."""
    return np.where(contact_instance >= 0, contact_instance, 0).astype(np.uint32)


def read_contact_labels(out_dir, names=None):
    """What annotate_sequence returned, from the contact.npz files it wrote under out_dir (None
    when there is none): {frame: (V,) uint32 touched instance id (0 none)}, the people's SMPL-X
    vertices concatenated in person order. names: the people's names (default: one person)."""
    names = names or [None]
    per_person = []
    for k, name in enumerate(names):
        path = annotation_path(out_dir, "contact", k, name)
        if not path.is_file():
            return None
        with np.load(path) as data:
            per_person.append({int(t): touched_ids(row) for t, row in zip(data["frames"], data["contact_instance"])})
    if len(per_person) == 1:
        return per_person[0]
    return {t: np.concatenate([labels[t] for labels in per_person]) for t in per_person[0]}
