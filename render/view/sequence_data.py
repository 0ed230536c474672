"""What a sequence page shows beside its images, as one JSON-able dict: frames and fps, the
label table with palette colours, per-frame overlays (boxes with names; per person, in its
label colour: 2-D keypoints with visibility, projected contact vertices, hand visibility), the camera plan (θ(t) with
keyframes and captures, the top-down map) and the render's meta. Overlay coordinates are
render pixels (OpenCV: pixel centres at integers); the page scales them to the image."""
import json
import logging
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import JOINT_NAMES, PARENTS, PART_NAMES
from scenes.errors import InputError

from ..output import writers
from ..output.index import hand_visibility
from ..output.layout import plan_files
from .missing import missing_frames, missing_outputs, plan_missing

log = logging.getLogger(__name__)
CONTACT_VERTEX_STRIDE = 4  # a quarter of the touching vertices is enough to see where a hand rests


def label_table(seq):
    """[{id, name, class, colour}] of the instances, colours from the viewer's (and previews') palette."""
    instances = {int(k): v for k, v in seq.labels["instances"].items()}
    return [{"id": i, "name": v["name"], "class": v["class"], "colour": _hex(i)} for i, v in sorted(instances.items())]


def class_table(seq):
    classes = {int(k): v for k, v in seq.labels.get("classes", {}).items()}
    return [{"id": i, "name": v, "colour": _hex(i)} for i, v in sorted(classes.items())]


def _hex(i):
    return "#%02x%02x%02x" % tuple(int(c) for c in writers.id_palette(i))


def visible_boxes(frame, names):
    """[[id, name, x0, y0, x1, y1]] of each visible instance (pixel edges, render pixels), from
    the frame's instance channel in one sort: the cost follows the pixels, never the ids'
    values (scipy's find_objects made a list as long as the largest id: 2^32 - 1 in a forged EXR)."""
    instance = frame.channel("instance")
    if instance is None:
        return []
    ids = instance.ravel().astype(np.int64)
    hit = np.flatnonzero(ids > 0)
    if not len(hit):
        return []
    order = hit[np.argsort(ids[hit], kind="stable")]
    present, starts = np.unique(ids[order], return_index=True)
    rows, cols = np.divmod(order, instance.shape[1])
    boxes = zip(present, np.minimum.reduceat(cols, starts), np.minimum.reduceat(rows, starts),
                np.maximum.reduceat(cols, starts), np.maximum.reduceat(rows, starts))
    return [[int(i), names.get(int(i), str(int(i))), float(c0 - 0.5), float(r0 - 0.5), float(c1 + 0.5), float(r1 + 0.5)]
            for i, c0, r0, c1, r1 in boxes]


def _keypoints(seq, t, person=0):
    row = seq.row_of("keypoints", t, person)
    if row is None:
        return None
    kp = seq.annotation("keypoints", person)
    return [[round(float(x), 3), round(float(y), 3), int(v)] for (x, y), v in zip(kp["joints_2d"][row], kp["visibility"][row])]


class ContactProjector:
    """The touching body vertices of each frame, projected by its camera: the body re-posed from
    the sequence's manifest (meta.json `manifest`), the contacts from contact.npz."""

    def __init__(self, seq):
        self.seq = seq
        self.assembler = None
        contact = seq.annotation("contact")
        manifest = seq.meta.get("manifest")
        if contact is None or not manifest or not seq.people:
            return
        seq.cameras  # camera.json is the output's own: a corrupt one is an error, not a missing overlay
        try:
            from scenes.assembler import SceneAssembler
            from camera.pinhole import load_cameras

            self.assembler = SceneAssembler(seq.source_sequence())
            if [p.name for p in self.assembler.people] != [name for _, name in seq.people]:
                raise ValueError("its people are not the render's")
            cams, frames = load_cameras(seq.files.camera_json)
            self.cameras = dict(zip(frames, cams))
        except InputError as exc:
            if Path(exc.file or "") == seq.files.meta_json:
                raise  # the output's own record is forged (a NaN matrix): an error, not a missing overlay
            self._left_out(exc)
        except Exception as exc:  # noqa: BLE001  (the overlay is optional; the page says it is missing)
            self._left_out(exc)

    def _left_out(self, exc):
        log.warning("contact vertices left out of %s: its manifest cannot be loaded (%s)", self.seq.root, exc)
        self.assembler = None

    def touched(self, t, person=0):
        """(the number of the person's touching vertices in contact.npz, the instance ids they
        touch) at frame t: what the side panel and the contact legend say (the overlay draws a
        sample)."""
        row = self.seq.row_of("contact", t, person)
        if row is None:
            return None, []
        touched = self.seq.annotation("contact", person)["contact_instance"][row]
        return int((touched >= 0).sum()), sorted(int(i) for i in np.unique(touched[touched >= 0]))

    def __call__(self, t, person=0):
        """[[x, y, touched id]] of a person's touching vertices at frame t (None: no overlay)."""
        if self.assembler is None or t not in self.cameras:
            return None
        row = self.seq.row_of("contact", t, person)
        if row is None:
            return []
        touched = self.seq.annotation("contact", person)["contact_instance"][row]
        ids = np.flatnonzero(touched >= 0)[::CONTACT_VERTEX_STRIDE]
        if not len(ids):
            return []
        body = self.assembler.people[person].body(t)
        pix, z = self.cameras[t].project(body.vertices[ids].astype(np.float64))
        return [[round(float(x), 2), round(float(y), 2), int(touched[v])] for (x, y), v, d in zip(pix, ids, z) if d > 0]


def camera_plan(seq):
    """The planner's record for the side panel: θ(t) per frame, keyframes, each keyframe's
    chosen angle and capturing proposals, the top-down map; None for fixed cameras. A view of a
    multi-view render shows the render's plan (its adaptive path; a stereo or alternative view
    is drawn against it)."""
    path = next((p for p in plan_files(seq.root) if p.is_file()), None)
    view = seq.meta.get("view")
    kinds = {v["name"]: v.get("type", "adaptive") for v in seq.meta.get("views") or []}
    if path is None or kinds.get(view, "adaptive") == "fixed":
        return None
    def bad(why):
        raise InputError(f"is not a camera plan ({why})", file=path)
    if path.is_symlink():
        bad("a link, never followed")
    try:
        plan = json.loads(path.read_text(encoding="utf-8"))
        angles = np.asarray(plan["proposal_angles"], np.float64)
        chosen = np.asarray(plan["chosen"])
        keyframes = [int(k) for k in plan["keyframes"]]
    except (ValueError, TypeError, KeyError, UnicodeDecodeError, RecursionError) as exc:
        bad(f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}")
    if angles.ndim != 1 or not np.isfinite(angles).all() or chosen.dtype.kind not in "iu" or \
            (chosen.size and (chosen.min() < 0 or chosen.max() >= len(angles))):
        bad("its proposal angles are not finite, or a chosen index names no proposal")
    out = {"theta": plan.get("theta_per_frame"), "keyframes": keyframes,
           "chosen_theta": angles[chosen].tolist(), "proposal_angles": angles.tolist(),
           "captures": plan.get("captures"), "map": plan.get("map")}
    try:
        json.dumps(out, allow_nan=False)  # what the page's script is written with
    except (ValueError, TypeError):
        bad("it holds NaN, infinity or values that are not JSON")
    return out


STRUCTURE_CLASSES = ("floor", "wall", "ceiling")  # their boxes are off unless asked for


def part_table():
    """[{id, name, colour}] of the body parts (the `part` channel's ids, 1-based)."""
    return [{"id": k + 1, "name": name, "colour": _hex(k + 1)} for k, name in enumerate(PART_NAMES)]


def skeleton():
    """SMPL-X's kinematic tree as [child, parent] joint pairs, and the joint names."""
    return {"bones": [[int(j), int(p)] for j, p in enumerate(PARENTS) if p >= 0], "joints": list(JOINT_NAMES)}


def timeline(seq, frames, plan):
    """Per frame, what the strip under the player marks: the frames each instance is touched
    (any person's contact.npz), each action's frames, and the plan's keyframes."""
    names = instance_names(seq)
    touched = {}
    for k in range(len(seq.people)):
        contact = seq.annotation("contact", k)
        if contact is None:
            continue
        for row, t in enumerate(contact["frames"]):
            for iid in np.unique(contact["contact_instance"][row]):
                if iid >= 0:
                    touched.setdefault(int(iid), set()).add(int(t))
    shown = set(frames)
    rows = [{"id": i, "name": names.get(i, str(i)), "colour": _hex(i), "frames": sorted(f & shown)}
            for i, f in sorted(touched.items())]
    actions = seq.annotation("actions")
    action_rows = []
    if actions is not None:
        for a, name in enumerate(str(n) for n in actions["names"]):
            on = [int(t) for t, v in zip(actions["frames"], actions["labels"][:, a]) if v and int(t) in shown]
            action_rows.append({"name": name, "frames": on})
    return {"contact": rows, "actions": action_rows, "keyframes": list(plan["keyframes"]) if plan else []}


def instance_names(seq):
    return {int(k): v["name"] for k, v in seq.labels["instances"].items()}


def sequence_data(seq, frames, channels, site_size, ext, depth_range, boxes):
    """The dict a sequence page reads (window.HSI_SEQUENCE); boxes: {frame: visible_boxes}, made
    while the frame's images were (its EXR decoded once)."""
    meta = seq.meta
    plan = camera_plan(seq)
    contact = ContactProjector(seq)
    per_frame = {}
    for t in frames:
        people = []
        for k, (iid, name) in enumerate(seq.people):  # each person's overlays in its label colour
            hands = hand_visibility(seq, t, k)
            count, touched = contact.touched(t, k) if seq.annotation("contact", k) is not None else (None, [])
            people.append({"id": iid, "name": name, "colour": _hex(iid), "keypoints": _keypoints(seq, t, k),
                           "contact": contact(t, k), "contact_count": count, "contact_ids": touched,
                           "hands": [hands["hand_visible_left"], hands["hand_visible_right"]]})
        per_frame[str(t)] = {"boxes": boxes[t], "people": people}
    return {
        "name": seq.name, "split": meta.get("split", "none"), "fps": float(meta.get("fps", 30.0)),
        "frames": list(frames), "channels": channels, "ext": ext,
        "render_size": list(meta.get("resolution", site_size)), "site_size": list(site_size),
        "labels": label_table(seq), "classes": class_table(seq),
        "depth_range_m": None if depth_range is None else [float(depth_range[0]), float(depth_range[1])],
        "overlays": per_frame, "plan": plan, "parts": part_table(), "skeleton": skeleton(),
        "structure_classes": list(STRUCTURE_CLASSES), "depth_colours": writers.depth_colours(),
        "timeline": timeline(seq, frames, plan),
        "missing": missing_outputs(seq), "missing_frames": {"rgb": missing_frames(seq)["rgb"]},
        "plan_missing": plan_missing(seq),
        "meta": {k: meta.get(k) for k in ("spp", "seed", "variant", "resolution", "passes", "variation_drawn",
                                          "camera_effects", "spp_auto", "denoise", "timings", "frames")},
    }
