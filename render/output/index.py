"""`hsi-render index DIR`: DIR/index.parquet, one row per rendered frame, to select frames with
pandas, DuckDB or `RenderedDataset.select` ("hands in contact with a chair, both visible,
train split") without opening a single EXR.

Columns (one row per frame of every sequence folder under DIR):
  folder (the sequence folder, relative to DIR), sequence, split, frame, spp, seed,
  variation_drawn (JSON text or null), actions (names active at the frame),
  visible_instances, visible_pixels (ids > 0 seen at pixel centres and their pixel counts, from
  the EXR's `instance` channel), visible_classes,
  hand_visible_left, hand_visible_right (fraction of the hand's 16 joints, wrist included, that
  are visible in keypoints.npz; the first person's, null without a human),
  contact_instances, contact_classes (what the bodies touch), contact_parts (the body parts that
  touch), contact_pairs (list of {part, instance, vertices}: body vertices in contact per part
  and object, from contact.npz; over every person),
  people_visible (names of the people with a pixel in the frame), people (list of {name, id,
  visible_pixels, hand_visible_left, hand_visible_right, contact_instances}: per person),
  K (9 values, row-major), world_to_camera (16 values, row-major).
"""
import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scenes.body.smplx_layout import HAND_JOINT_SETS
from scenes.errors import InputError
from scenes.io_utils import atomic_path

from .dataset import RenderedSequence
from .layout import SequenceFiles, index_path, rendered_folders


def _schema():
    import pyarrow as pa

    pair = pa.struct([("part", pa.string()), ("instance", pa.int32()), ("vertices", pa.int32())])
    person = pa.struct([("name", pa.string()), ("id", pa.uint32()), ("visible_pixels", pa.int64()),
                        ("hand_visible_left", pa.float32()), ("hand_visible_right", pa.float32()),
                        ("contact_instances", pa.list_(pa.int32()))])
    return pa.schema([
        ("folder", pa.string()), ("sequence", pa.string()), ("split", pa.string()), ("frame", pa.int32()),
        ("spp", pa.int32()), ("seed", pa.int64()), ("variation_drawn", pa.string()),
        ("actions", pa.list_(pa.string())),
        ("visible_instances", pa.list_(pa.uint32())), ("visible_pixels", pa.list_(pa.int64())),  # ids: the EXR's uint32
        ("visible_classes", pa.list_(pa.string())),
        ("hand_visible_left", pa.float32()), ("hand_visible_right", pa.float32()),
        ("contact_instances", pa.list_(pa.int32())), ("contact_classes", pa.list_(pa.string())),
        ("contact_parts", pa.list_(pa.string())), ("contact_pairs", pa.list_(pair)),
        ("K", pa.list_(pa.float64(), 9)), ("world_to_camera", pa.list_(pa.float64(), 16)),
        ("people_visible", pa.list_(pa.string())), ("people", pa.list_(person)),
    ])


def _meta_int(seq, key):
    """meta.json's integer `key` (0 when absent), one line naming it when it is not one."""
    value = seq.meta.get(key, 0)
    if not isinstance(value, int) or isinstance(value, bool) or not -2 ** 63 <= value < 2 ** 63:
        raise InputError(f"{key} {value!r} is not an integer", file=seq.files.meta_json, field=key)
    return value


def sequence_rows(folder, relative_to, pool=None):
    """The index rows of one sequence folder (its EXRs decoded on `pool`'s threads)."""
    seq = RenderedSequence(folder)
    meta, classes = seq.meta, {int(k): v["class"] for k, v in seq.labels["instances"].items()}
    actions = seq.annotation("actions")
    people = seq.people
    base = {"folder": str(Path(folder).relative_to(relative_to)), "sequence": seq.name,
            "split": meta.get("split", "none"), "spp": _meta_int(seq, "spp"), "seed": _meta_int(seq, "seed"),
            "variation_drawn": None if meta.get("variation_drawn") is None else json.dumps(meta["variation_drawn"])}
    rows = []
    frames = seq.files.exr_frames()
    visible = (pool.map if pool is not None else map)(lambda item: _visible(seq.frame(item[0]), item[1]), frames)
    for (t, exr), (ids, counts) in zip(frames, visible):
        contacts = [_contacts(seq, k, classes, t) for k in range(len(people))]
        hands = [hand_visibility(seq, t, k) for k in range(len(people))]
        pixels = dict(zip(ids, counts))
        row = {**base, "frame": t, "visible_instances": ids, "visible_pixels": counts,
               "visible_classes": [classes.get(i, "unknown") for i in ids],
               "actions": _actions(seq, actions, t),
               **(hands[0] if hands else {"hand_visible_left": None, "hand_visible_right": None}),
               **_union(contacts),
               "people_visible": [name for i, name in people if pixels.get(i, 0) > 0],
               "people": [{"name": name, "id": i, "visible_pixels": int(pixels.get(i, 0)), **hands[k],
                           "contact_instances": contacts[k]["contact_instances"]}
                          for k, (i, name) in enumerate(people)]}
        K, w2c = seq.cameras[t]
        row.update(K=K.ravel().tolist(), world_to_camera=w2c.ravel().tolist())
        rows.append(row)
    return rows


def _visible(frame, exr_path):
    ids = frame.channel("instance")
    if ids is None:
        raise InputError("has no `instance` channel: render with the instance pass to index it", file=exr_path)
    present, counts = np.unique(ids[ids > 0], return_counts=True)  # the cost follows the pixels, not the ids' values
    return present.astype(int).tolist(), counts.astype(int).tolist()


def _actions(seq, actions, t):
    row = seq.row_of("actions", t)
    if row is None:
        return []
    return [str(n) for n, on in zip(actions["names"], actions["labels"][row]) if on]


def hand_visibility(seq, t, person=0):
    """{hand_visible_left, hand_visible_right}: the fraction of each of a person's hands' joints
    visible (None without keypoints)."""
    row = seq.row_of("keypoints", t, person)
    if row is None:
        return {"hand_visible_left": None, "hand_visible_right": None}
    vis = seq.annotation("keypoints", person)["visibility"][row]
    return {f"hand_visible_{side}": float(np.mean(vis[list(joints)] == 2)) for side, joints in HAND_JOINT_SETS.items()}


def _union(contacts):
    """The contact columns over every person (one person: its own)."""
    if len(contacts) == 1:
        return contacts[0]
    instances = sorted({i for c in contacts for i in c["contact_instances"]})
    classes = dict(pair for c in contacts for pair in zip(c["contact_instances"], c["contact_classes"]))
    merged = {}
    for c in contacts:
        for pair in c["contact_pairs"]:
            key = (pair["part"], pair["instance"])
            merged[key] = merged.get(key, 0) + pair["vertices"]
    return {"contact_instances": instances, "contact_classes": [classes[i] for i in instances],
            "contact_parts": sorted({c for x in contacts for c in x["contact_parts"]}),
            "contact_pairs": [{"part": p, "instance": i, "vertices": n} for (p, i), n in sorted(merged.items())]}


def _contacts(seq, person, classes, t):
    empty = {"contact_instances": [], "contact_classes": [], "contact_parts": [], "contact_pairs": []}
    contact = seq.annotation("contact", person)
    row = seq.row_of("contact", t, person)
    if row is None:
        return empty
    part_names = [str(p) for p in contact["part_names"]] if "part_names" in contact else None
    touched = contact["contact_instance"][row]
    where = touched >= 0
    if not where.any():
        return empty
    parts = contact["vertex_part"][where].astype(np.int64) if part_names is not None else np.zeros(where.sum(), np.int64)
    pairs, counts = np.unique(np.stack([parts, touched[where].astype(np.int64)], 1), axis=0, return_counts=True)
    name = (lambda p: part_names[p - 1] if part_names is not None and p > 0 else "body")  # noqa: E731
    instances = sorted({int(i) for _, i in pairs})
    return {"contact_instances": instances, "contact_classes": [classes.get(i, "unknown") for i in instances],
            "contact_parts": sorted({name(int(p)) for p, _ in pairs}),
            "contact_pairs": [{"part": name(int(p)), "instance": int(i), "vertices": int(n)}
                              for (p, i), n in zip(pairs, counts)]}


def build_index(root, workers=None, progress=True):
    """Write root/index.parquet; returns (its path, the number of rows)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    if not root.is_dir():
        raise InputError("output folder to index not found", file=root)
    folders = rendered_folders(root)
    for folder in folders:  # refused before any work
        files = SequenceFiles(folder)
        if "instance" not in RenderedSequence(folder).meta.get("passes", []):
            raise InputError("the index counts visible instances: render with the instance pass", file=files.meta_json,
                             field="passes")
    rows = []
    # threads over frames: OpenEXR decodes without the GIL (2 threads: 2x here), and a thread
    # pool needs no importable __main__
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for folder in tqdm(folders, desc="index", unit="sequence", disable=not progress):
            rows += sequence_rows(folder, root, pool)
    table = pa.Table.from_pylist(rows, schema=_schema())
    path = index_path(root)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path, len(rows)
