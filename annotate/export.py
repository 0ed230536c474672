"""`hsi-render annotate`: every label a dataset ships beside its images, under DIR/annotations/.
A file per person for the per-person labels (contact, penetration, keypoints, SMPL-X): the
first person's in annotations/, every other person's in annotations/people/<name>/ (a one-person
sequence's files are where they always were). Person–person contact: another person is an
object to B.6, its instance id in contact_instance.

  contact.npz        frames (T,), contact (T, V) bool, contact_instance (T, V) int32 (−1 none,
                     else a labels.json instance id), signed_distance (T, V) float32 (negative
                     inside, +inf farther than the query band), distance_threshold (m),
                     angle_threshold_deg, vertex_part (V,) uint8 (0 none, else part_names[k-1]),
                     part_names (P,)
  penetration.json   per-frame max/mean/median/count and the sequence summary (Fig. A3)
  keypoints.npz      see annotate/keypoints.py
  smplx_world.npz, smplx_camera.npz   SMPL-X parameters per frame in both frames (+ K)
  actions.npz        names (A,), labels (T, A) multi-hot, frames (T,)
  object_poses.npz   per dynamic instance `<name>` (T, 4, 4) world-from-object
  plots/penetration_curve.png, plots/penetration_bars.png
"""
import time

import numpy as np
from tqdm import tqdm

from scenes.body.smplx_layout import PART_NAMES
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT
from scenes.io_utils import check_stop, save_npz, write_json
from scenes.output_names import ANNOTATE_META, PENETRATION_JSON, PENETRATION_PLOTS, PLOTS_DIR

from . import penetration
from .contact import ContactAnnotator, ContactConfig
from .files import annotation_path, person_folder, touched_ids
from .keypoints import project_keypoints
from .smplx_params import world_and_camera_params, world_params


def annotate_view(assembler, out_dir, cameras, frames, variant=DEFAULT_VARIANT):
    """What depends on the camera, per person: keypoints.npz and smplx_camera.npz."""
    rays = assembler.ray_scenes(variant)
    for k, person in enumerate(assembler.people):
        kp = project_keypoints(rays, person, cameras, frames)
        save_npz(annotation_path(out_dir, "keypoints", k, person.name), **kp)
        _, camera = world_and_camera_params(person, cameras, frames)
        save_npz(annotation_path(out_dir, "smplx_camera", k, person.name), **camera)


def annotate_sequence(assembler, out_dir, cameras, frames=None, config: ContactConfig | None = None,
                      variant=DEFAULT_VARIANT, progress=True, camera_level=True):
    """Write all annotations; returns {frame: (V,) uint32 touched instance id (0 none)} for
    render, the people's SMPL-X vertices concatenated in person order. camera_level=False: only
    the scene-level ones (cameras are then used for nothing else). labels.json, which names the
    contact ids, is the caller's (render's prepare, the CLI)."""
    out = annotation_path(out_dir, "contact").parent
    frames = list(range(assembler.frames)) if frames is None else list(frames)
    seq = assembler.sequence
    timings = {}
    contact_labels = {}
    if assembler.people:
        annotator = ContactAnnotator(assembler, config)
        per_person = []
        t0 = time.perf_counter()
        for k, person in enumerate(assembler.people):
            per_person.append(_person_contact(annotator, person, k, out_dir, frames, progress))
        timings["contact_s"] = time.perf_counter() - t0
        for i, t in enumerate(frames):
            rows = [touched_ids(instance[i]) for instance in per_person]
            contact_labels[t] = rows[0] if len(rows) == 1 else np.concatenate(rows)
        t0 = time.perf_counter()
        for k, person in enumerate(assembler.people):  # needs no camera
            save_npz(annotation_path(out_dir, "smplx_world", k, person.name), **world_params(person, frames))
        if cameras is not None and camera_level:  # multi-view renders write these per view (annotate_view)
            annotate_view(assembler, out_dir, cameras, frames, variant)
        timings["keypoints_params_s"] = time.perf_counter() - t0
    if seq.action_labels is not None:
        save_npz(annotation_path(out_dir, "actions"), names=np.array(seq.action_names), labels=seq.action_labels[frames],
                 frames=np.asarray(frames, np.int32))
    poses = {}
    for inst in assembler.instances:
        if inst.dynamic:
            w = inst.world_from_object
            poses[inst.name] = w[frames] if w.ndim == 3 else np.tile(w, (len(frames), 1, 1))
            if inst.kind == "articulated":  # and every part's world pose, for part-level labels
                poses[f"{inst.name}.parts"] = np.stack([inst.part_transforms(t) for t in frames])
    if poses:
        save_npz(annotation_path(out_dir, "object_poses"), **poses)
    write_json(out / ANNOTATE_META, {"frames": [frames[0], frames[-1]] if frames else [], "timings": timings})
    return contact_labels



def _person_contact(annotator, person, k, out_dir, frames, progress):
    """One person's contact.npz, penetration.json and plots; -> its (T, V) contact instances."""
    cfg = annotator.config
    count, verts = len(frames), person.body_model.num_vertices
    contact = np.zeros((count, verts), bool)
    instance = np.full((count, verts), -1, np.int32)
    signed = np.zeros((count, verts), np.float32)
    label = "contact" if k == 0 else f"contact {person.name}"
    for i, t in enumerate(tqdm(frames, desc=label, unit="frame", disable=not progress)):
        check_stop()
        result = annotator.frame(t, person)
        contact[i], instance[i], signed[i] = result.contact, result.instance, result.signed_distance
    save_npz(annotation_path(out_dir, "contact", k, person.name), frames=np.asarray(frames, np.int32), contact=contact,
             contact_instance=instance, signed_distance=signed,
             vertex_part=person.body_model.vertex_part.astype(np.uint8), part_names=np.array(PART_NAMES),
             distance_threshold=np.float32(cfg.distance_threshold),
             angle_threshold_deg=np.float32(cfg.angle_threshold_deg))
    folder = person_folder(out_dir, k, person.name)
    per_frame = [dict(frame=int(t), **penetration.frame_stats(signed[i])) for i, t in enumerate(frames)]
    summary = penetration.summary(per_frame)
    write_json(folder / PENETRATION_JSON, {"per_frame": per_frame, "summary": summary,
                                           "non_watertight": annotator.non_watertight})
    penetration.plot(summary, folder / PLOTS_DIR / PENETRATION_PLOTS)
    return instance
