"""Per-frame instance records (render/truth/instances.py) on disk: one npz per frame (so batch
chunks and resumed runs need no shared state), stacked into annotations/instances.npz."""
import numpy as np

from scenes.io_utils import save_npz, write_json

from .layout import SequenceFiles


def write_record(path, record):
    save_npz(path, compressed=False, **record)


def merge_instance_records(out_dir):
    """instances/*.npz -> annotations/instances.npz (+ a per-sequence hand-visibility summary
    beside camera_plan.json). Returns the summary, or None when no frame recorded any."""
    layout = SequenceFiles(out_dir)
    files = layout.records()
    if not files:
        return None
    records = []
    for f in files:
        with np.load(f) as data:
            records.append({k: data[k] for k in data.files})
    keys = records[0].keys()
    constant = ("instance_ids", "instance_names", "part_instance", "part_index", "hand_person")  # the same in every record
    stacked = {k: (records[0][k] if k in constant else np.stack([r[k] for r in records])) for k in keys}
    stacked["frames"] = stacked.pop("frame")
    save_npz(layout.instances, **stacked)
    summary = None
    if "hand_visible_fraction" in stacked:
        hv = stacked["hand_visible_fraction"]  # (T, people, 2): over every person
        summary = {"frames": int(len(files)),
                   "hand_visible_fraction_mean": {"left": float(hv[..., 0].mean()), "right": float(hv[..., 1].mean())},
                   "frames_with_hand_half_visible": {"left": float((hv[..., 0] >= 0.5).mean()),
                                                     "right": float((hv[..., 1] >= 0.5).mean())},
                   "note": "measured on the rendered frames: fraction of each hand's vertices with nothing "
                           "nearer along the camera ray (what the B.7 camera optimises)"}
        write_json(layout.visibility, summary)
    return summary
