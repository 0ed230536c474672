"""The dataset page's table: one row per sequence folder — split, frames, visible classes,
contact frames, hand visibility, spp, failures, missing outputs — from index.parquet
(`hsi-render index`) when it is there, else from the outputs themselves. The classes are one
definition either way: the classes of the instances visible in some rendered frame (the site
build finds them in each frame's instance channel, as the index does)."""
import numpy as np

from ..output.dataset import RenderedSequence, read_failures, read_index_file
from ..output.index import hand_visibility
from ..output.layout import INDEX_FILE


def _from_index(rows):
    if not rows:
        return None
    contact_frames = sum(len(r["contact_instances"]) > 0 for r in rows)
    hands = [v for r in rows for v in (r["hand_visible_left"], r["hand_visible_right"]) if v is not None]
    return {"frames": len(rows), "contact_frames": int(contact_frames),
            "hand_visibility": round(float(np.mean(hands)), 3) if hands else None, "source": INDEX_FILE}


def _from_outputs(seq):
    frames = seq.frames
    contact = seq.annotation("contact")
    rows = [seq.row_of("contact", t) for t in frames] if contact is not None else []
    contact_frames = None if contact is None else \
        int(sum((contact["contact_instance"][r] >= 0).any() for r in rows if r is not None))  # None: unknown
    values = [v for t in frames for v in hand_visibility(seq, t).values() if v is not None]
    return {"frames": len(frames), "contact_frames": contact_frames,
            "hand_visibility": round(float(np.mean(values)), 3) if values else None, "source": "outputs"}


def _failures(failures_file):
    if not failures_file.is_file() and not failures_file.is_symlink():
        return {}
    out = {}
    for entry in read_failures(failures_file):
        out.setdefault(entry["unit"]["name"], []).append(entry["error"])
    return out


def visible_classes(seq, instance_ids):
    """The classes of these instance ids by labels.json (unlabelled ids and 'unknown' left out)."""
    labels = seq.labels["instances"]
    return sorted({labels[str(i)]["class"] for i in instance_ids if str(i) in labels} - {"unknown"})


def dataset_rows(root, folders, keys, index_file, failures_file, built):
    """built: {folder: {seen: instance ids seen in its frames, missing: its missing outputs'
    lines, thumbnail: its image's path in the site, frame_rows: per frame what a query
    matches}}, as the site's build found them."""
    index = None
    if index_file.is_file() or index_file.is_symlink():
        index = {}  # folder -> its frames' rows, grouped in one pass
        for r in read_index_file(index_file, columns=["folder", "visible_classes", "contact_instances",
                                                      "hand_visible_left", "hand_visible_right"]):
            index.setdefault(r["folder"], []).append(r)
    failures = _failures(failures_file)
    rows = []
    for folder in folders:
        seq = RenderedSequence(folder)
        folder_name = str(folder.resolve().relative_to(root.resolve())) if folder != root else "."
        row = (_from_index(index.get(folder_name)) if index is not None else None) or _from_outputs(seq)
        meta = seq.meta
        made = built[str(folder)]
        row.update(key=keys[str(folder)], sequence=seq.name, view=meta.get("view"),
                   classes=visible_classes(seq, made["seen"]), missing=made["missing"],
                   split=meta.get("split", "none"), spp=meta.get("spp"),
                   failures=failures.get(seq.name, []), url=f"seq/{keys[str(folder)]}/index.html",
                   thumbnail=made["thumbnail"], frame_rows=made["frame_rows"])
        rows.append(row)
    shown = {r["sequence"] for r in rows}
    for name, errors in sorted(failures.items()):  # failed before anything viewable was written
        if name not in shown:
            rows.append({"key": None, "sequence": name, "view": None, "split": None, "spp": None, "frames": 0,
                         "classes": [], "contact_frames": None, "hand_visibility": None, "failures": errors,
                         "missing": [], "thumbnail": None, "frame_rows": [],
                         "url": None, "source": failures_file.name})
    return rows
