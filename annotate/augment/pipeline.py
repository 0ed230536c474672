"""`hsi-render augment`: vary one object of a sequence and re-target the motion (B.5).

1. Contact events from annotate/: frames where a hand (or foot) part touches the object.
2. For each contact frame, the contact point v_m (the touched surface point at the centre of
   the part's contact vertices), in object space, and its
   counterpart v'_m on the varied object: the same point scaled (scale variation) or the
   nearest point of the replacement mesh; the world offset is R(t)(v'_m − v_m).
3. Per contact interval, its offsets decay linearly over W frames around it (A3); intervals of
   the same joint whose windows overlap are blended by norm-weighted mean (A5/A6).
4. CCD IK moves each effector to l'_t = l_t + offset_t (A2) and then restores the effector's
   world orientation, so the hand keeps its grip on the surface; chains of untargeted joints keep
   their pose, so one hand's fix never moves the other arm (the drift B.5's second blend
   corrects cannot arise between our separate chains).
The output is a normal sequence (manifest + motion + the varied mesh) and a report.
"""
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
import yaml

from annotate.contact import ContactAnnotator, ContactConfig
from scenes.assembler import SceneAssembler
from scenes.body.smplx_layout import JOINT_INDEX, PART_NAMES
from scenes.conventions import Y_UP_TO_Z_UP, Z_UP_TO_Y_UP, transform_points, transform_vectors
from scenes.errors import InputError
from scenes.importers.meshes import load_mesh_parts
from scenes.io_utils import atomic_path, write_json, write_text
from scenes.sequence.manifest import absolute_paths, load_sequence
from scenes.sequence.motion import save_motion

from . import offsets as off
from .ik import effector_positions, solve_ccd

REACH_TOLERANCE = 0.005  # m: an effector farther than this from where it should be is reported
KEPT_WARNING = 0.9       # a kept-contact fraction below this is a warning
log = logging.getLogger(__name__)

EFFECTOR_PARTS = {"left_wrist": "left_hand", "right_wrist": "right_hand",
                  "left_ankle": "left_foot", "right_ankle": "right_foot"}


@dataclass
class ContactEvent:
    joint: str
    frames: list            # contiguous contact frames
    offsets: np.ndarray     # (len(frames), 3) world offsets v'_m − v_m
    contact_vertices: list  # per frame: indices of the effector part's vertices touching the object


def _object_annotator(assembler, instance):
    """B.6 contact against this one instance only."""
    return ContactAnnotator(assembler, ContactConfig(classes=(instance.class_name,)), instance_ids={instance.id})


def _effector_vertices(person, joint):
    return person.body_model.vertex_part == PART_NAMES.index(EFFECTOR_PARTS[joint]) + 1


def _intervals(frames):
    out, run = [], []
    for t in frames:
        if run and t != run[-1] + 1:
            out.append(run)
            run = []
        run.append(int(t))
    if run:
        out.append(run)
    return out


def contact_events(assembler, instance, varied_point, effectors=("left_wrist", "right_wrist"), min_vertices=3,
                   varied_mesh=None, person=None):
    """Contact events of each effector of `person` (default: the only one) with `instance`;
    varied_point maps object-space points (N, 3) on the original mesh to their counterparts on
    the varied object; varied_mesh (the varied object in object space): refine each offset so
    the contact vertices sit on it as they sat on the original (see _refine_offset)."""
    person = person or assembler.people[0]
    annotator = _object_annotator(assembler, instance)
    effector_parts = {e: _effector_vertices(person, e) for e in effectors}
    mesh = object_space_mesh(instance.parts, instance.object_from_part)
    per_joint = {e: [] for e in effectors}
    touched = {}  # (effector, frame) -> indices of the effector part's contact vertices
    for t in range(assembler.frames):
        body = person.body(t)
        touching = annotator.label(body.vertices, body.normals, t).instance == instance.id
        for e in effectors:
            index = np.flatnonzero(touching & effector_parts[e])
            if len(index) >= min_vertices:
                per_joint[e].append(t)
                touched[e, t] = index
    events = []
    for e, frames in per_joint.items():
        for run in _intervals(frames):
            world = np.stack([instance.world_from_object[t] if instance.world_from_object.ndim == 3
                              else instance.world_from_object for t in run])
            points = [person.body(t).vertices[touched[e, t]].astype(np.float64) for t in run]
            v_m = np.stack([_contact_point(mesh, world[i], points[i]) for i in range(len(run))])
            delta = varied_point(v_m) - v_m
            if varied_mesh is not None:
                delta = np.stack([_refine_offset(mesh, varied_mesh, world[i], points[i], delta[i])
                                  for i in range(len(run))])
            # One object-space offset per event, as B.5's single v_m at T_1 (per-frame contact
            # centroids jitter, and A4's smoothness bound assumes a constant offset); it turns
            # with the object, so a held object's rotation still carries the hand.
            delta = np.broadcast_to(delta.mean(0), delta.shape)
            events.append(ContactEvent(e, run, np.einsum("tij,tj->ti", world[:, :3, :3], delta),
                                       [touched[e, t] for t in run]))
    return events


def _refine_offset(mesh, varied_mesh, world, vertices, offset, steps=4):
    """B.5 moves the joint by v'_m - v_m, exact for a flat contact; on a curved surface the
    varied surface bends away under the moved hand. A few fixed-point steps on the translation
    make the contact vertices' mean vector to the varied surface equal their mean vector to the
    original one (the grip kept): on the office chair scaled 1.3, 88.5 -> 91.7 % of contacts kept."""
    local = (vertices - world[:3, 3]) @ np.linalg.inv(world[:3, :3]).T
    closest, _, _ = trimesh.proximity.closest_point(mesh, local)
    wanted = (closest - local).mean(0)
    for _ in range(steps):
        moved = local + offset
        now, _, _ = trimesh.proximity.closest_point(varied_mesh, moved)
        offset = offset + (now - moved).mean(0) - wanted
    return offset


def _contact_point(mesh, world, vertices):
    """v_m of B.5 (object space): where the part touches the object, i.e. the surface point
    nearest the centroid of the contact vertices' closest points (the point nearest the wrist
    joint instead lies off the touched surface, so scaling moved the hand into or off it)."""
    local = (vertices - world[:3, 3]) @ np.linalg.inv(world[:3, :3]).T
    closest, _, _ = trimesh.proximity.closest_point(mesh, local)
    point, _, _ = trimesh.proximity.closest_point(mesh, closest.mean(0, keepdims=True))
    return point[0]


def offset_tracks(events, frames, window=off.WINDOW):
    """{joint: (T, 3) blended world offset}: A3 decay per event, A5 blend across events."""
    tracks = {}
    for event in events:
        weight = off.decay_weights(frames, event.frames, window)
        # The offset at each frame: the event's own inside it, its nearest end's outside.
        idx = np.clip(np.searchsorted(event.frames, np.arange(frames)), 0, len(event.frames) - 1)
        before = np.arange(frames) < event.frames[0]
        idx = np.where(before, 0, np.where(np.arange(frames) > event.frames[-1], len(event.frames) - 1, idx))
        tracks.setdefault(event.joint, []).append(weight[:, None] * event.offsets[idx])
    return {joint: off.blend(parts) if len(parts) > 1 else parts[0] for joint, parts in tracks.items()}


def object_space_mesh(parts, object_from_part=None):
    """One mesh of the parts in object space (node transforms applied: a y-up file's parts are
    rotated into the z-up object frame, where poses, the wrist and the scale live)."""
    mats = [p.node_transform for p in parts] if object_from_part is None else object_from_part
    return trimesh.util.concatenate([trimesh.Trimesh(transform_points(m, p.vertices), p.faces, process=False)
                                     for p, m in zip(parts, mats)])


def _varied_object(instance, scale, replace_parts):
    """(point map original -> varied, varied mesh), both in object space."""
    if replace_parts is not None:
        target = object_space_mesh(replace_parts)
        return (lambda pts: trimesh.proximity.closest_point(target, pts)[0]), target
    s = np.broadcast_to(np.asarray(scale, np.float64), 3)
    varied = object_space_mesh(instance.parts, instance.object_from_part)
    varied.vertices = np.asarray(varied.vertices) * s
    return (lambda pts: pts * s), varied


def augment_sequence(seq_path, object_name, out_dir, scale=1.0, replace=None, window=off.WINDOW,
                     effectors=("left_wrist", "right_wrist"), iterations=300, keep_orientation=True, refine=True):
    """Write the augmented sequence under out_dir; returns (manifest path, report dict).
    keep_orientation / refine: the hand-orientation and contact-refinement steps (on by
    default; switches for measuring what each contributes)."""
    seq_path, out_dir = Path(seq_path).resolve(), Path(out_dir)
    sequence = load_sequence(seq_path)
    if not sequence.humans:
        raise InputError("augmentation needs a human", file=seq_path, field="human")
    assembler = SceneAssembler(sequence)
    try:
        instance = assembler.instance(object_name)
    except KeyError:
        names = [i.name for i in assembler.instances]
        raise InputError(f"no instance '{object_name}' (have {names})", file=seq_path, field="--object") from None
    if instance.kind == "articulated":
        raise InputError("augmentation varies rigid or static objects, not articulated ones", file=seq_path,
                         field=object_name)
    if np.ndim(instance.object_from_part) == 4:  # a dataset object scaled differently on each frame
        raise InputError("augmentation varies objects of one shape; this one changes scale per frame", file=seq_path,
                         field=object_name)
    replace_parts = load_mesh_parts(replace) if replace is not None else None
    varied_point, varied_mesh = _varied_object(instance, scale, replace_parts)
    # B.5 re-targets the person who interacts with the object: of several, the one with the most
    # contact frames with it (the first on a tie)
    candidates = [(p, contact_events(assembler, instance, varied_point, effectors,
                                     varied_mesh=varied_mesh if refine else None, person=p)) for p in assembler.people]
    person, events = max(candidates, key=lambda c: sum(len(e.frames) for e in c[1]))
    tracks = offset_tracks(events, assembler.frames, window)
    human = person.human
    params = {k: np.array(v, copy=True) for k, v in human.params.items()}
    new_params = {k: np.array(v, copy=True) for k, v in params.items()}
    model = person.body_model
    to_model = np.linalg.inv(human.model_to_world)
    original = effector_positions(model, params)                     # model frame
    targets, weights = {}, {}
    for joint, track in tracks.items():
        active = np.linalg.norm(track, axis=1) > 1e-12
        if active.any():
            targets[joint] = original[:, JOINT_INDEX[joint]] + transform_vectors(to_model, track)
            weights[joint] = active.astype(float)
    if targets:
        new_params["body_pose"] = solve_ccd(model, params, targets, weights, iterations=iterations,
                                            keep_orientation=keep_orientation)
    after = effector_positions(model, new_params)
    report = _report(events, tracks, targets, original, after, human.model_to_world, window)
    report["unreached"] = unreached_joints(targets, original, after)
    for miss in report["unreached"]:
        log.warning("augment %s: %s %s by up to %.1f cm in %d frame(s) (%s)", object_name, miss["joint"],
                    "misses its target" if miss["role"] == "target" else "moved off its original position",
                    miss["max_distance_m"] * 100, len(miss["frames"]), _frame_ranges(miss["frames"]))
    # The new sequence: the original manifest with absolute asset paths, the varied mesh and motion.
    manifest = yaml.safe_load(seq_path.read_text())
    absolute_paths(manifest, seq_path.parent)
    _written_out_takes(manifest, assembler, out_dir)
    section, entry = _find_entry(manifest, object_name)
    if replace is not None:
        entry["mesh"] = str(Path(replace).resolve())
        entry.pop("up", None)
    elif not np.allclose(scale, 1.0):
        mesh_out = out_dir / "assets" / f"{object_name}_scaled.glb"
        _write_scaled(Path(entry["mesh"]), np.broadcast_to(np.asarray(scale, float), 3), entry.get("up", "z"), mesh_out)
        entry["mesh"] = str(mesh_out.resolve())
        entry.pop("up", None)  # the written file is z-up glTF converted back: see _write_scaled
    motion_out = out_dir / "motion_augmented.npz"
    save_motion(motion_out, new_params)
    person_entry = manifest["humans"][assembler.people.index(person)] if manifest.get("humans") else manifest["human"]
    person_entry["motion"] = str(motion_out.resolve())
    person_entry["motion_format"] = "smplx"
    person_entry["frame_start"] = 0
    report["person"] = person.name
    manifest["name"] = f"{manifest['name']}_aug_{object_name}"
    manifest_path = out_dir / "sequence.yaml"
    write_text(manifest_path, yaml.safe_dump(manifest, sort_keys=False))
    report["contact_kept"] = contact_kept(manifest_path, object_name, events, person=person.name)
    kept = report["contact_kept"]["kept_fraction"]
    if kept < KEPT_WARNING:
        log.warning("augment %s: %.0f %% of the original hand-contact vertices are still in contact", object_name,
                    kept * 100)
    write_json(out_dir / "augment_report.json", report)
    _plot(report, out_dir / "augment_steps.png")
    return manifest_path, report


def unreached_joints(targets, original, after, tolerance=REACH_TOLERANCE):
    """Where IK could not do what was asked, per joint: a targeted wrist farther than
    `tolerance` from its target (role "target"), or the other wrist, which the spine's help
    should leave in place, moved farther than that (role "held"). Distances in the model frame
    (model_to_world is rigid). [{joint, role, frames, max_distance_m}]"""
    out = []
    for joint in sorted(set(targets) | {"left_wrist", "right_wrist"}):
        j = JOINT_INDEX[joint]
        wanted = targets[joint] if joint in targets else original[:, j]
        distance = np.linalg.norm(after[:, j] - wanted, axis=1)
        frames = np.flatnonzero(distance > tolerance)
        if len(frames):
            out.append({"joint": joint, "role": "target" if joint in targets else "held",
                        "frames": frames.tolist(), "max_distance_m": float(distance[frames].max())})
    return out


def _frame_ranges(frames):
    return ", ".join(f"{r[0]}" if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in _intervals(frames))


def contact_kept(augmented_manifest, object_name, events, min_vertices=3, person=None):
    """Per event, from a re-annotation of the augmented sequence (not from wrist distances):
    the fraction of the original hand-contact vertices (found by contact_events) still in
    contact with the varied object, and how many event frames still meet the >= min_vertices
    contact rule."""
    augmented = SceneAssembler(load_sequence(augmented_manifest))
    varied = augmented.instance(object_name)
    annotator = _object_annotator(augmented, varied)
    person = augmented.person(person) if person is not None else augmented.people[0]
    out = []
    total_before = total_kept = 0
    for event in events:
        part = _effector_vertices(person, event.joint)
        before = {t: set(index.tolist()) for t, index in zip(event.frames, event.contact_vertices)}
        after = {}
        for t in event.frames:
            body = person.body(t)
            after[t] = set(np.flatnonzero(part & (annotator.label(body.vertices, body.normals, t).instance ==
                                                  varied.id)).tolist())
        n_before = sum(len(v) for v in before.values())
        n_kept = sum(len(before[t] & after[t]) for t in event.frames)
        total_before += n_before
        total_kept += n_kept
        out.append({"joint": event.joint, "frames": [event.frames[0], event.frames[-1]],
                    "hand_contact_vertices_before": n_before,
                    "hand_contact_vertices_after": sum(len(v) for v in after.values()),
                    "kept_fraction": n_kept / n_before if n_before else 1.0,
                    "frames_meeting_rule": int(sum(len(after[t]) >= min_vertices for t in event.frames)),
                    "event_frames": len(event.frames)})
    return {"events": out, "kept_fraction": total_kept / total_before if total_before else 1.0}


def _write_scaled(mesh_path, scale, up, out):
    """The object's mesh with its object-space vertices scaled (materials kept), as glTF."""
    scene = trimesh.load(mesh_path, force="scene", process=False,
                         resolver=trimesh.resolvers.FilePathResolver(mesh_path.parent, allow_anywhere=True))
    is_gltf = mesh_path.suffix.lower() in (".glb", ".gltf")
    to_z = Y_UP_TO_Z_UP if (up == "y" or is_gltf) else np.eye(4)
    # Scale in the object's z-up space, then store in glTF's y-up (the loader converts back).
    m = Z_UP_TO_Y_UP @ np.diag(list(scale) + [1.0]) @ to_z
    baked = trimesh.Scene()
    for i, mesh in enumerate(scene.dump()):  # node transforms applied, so the scale is in the vertices
        mesh.apply_transform(m)
        baked.add_geometry(mesh, node_name=f"part_{i}")
    with atomic_path(out) as tmp:
        baked.export(tmp, file_type="glb")


def _written_out_takes(manifest, assembler, out_dir):
    """A manifest whose people come from a dataset's take (motion_format omomo, grab, ...) as
    plain entries: each take's objects `rigid` (their mesh and world pose track), its scene
    `static`, its person an smplx motion at the sequence's frames with its world transform,
    hands and template: what B.5 then varies and re-targets like any object and motion."""
    from scenes.importers.hsi_datasets import DATASET_FORMATS

    entries = manifest["humans"] if manifest.get("humans") else [manifest["human"]]
    if not any(e.get("motion_format") in DATASET_FORMATS for e in entries):
        return
    assets = out_dir / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    for inst in assembler.instances:
        if inst.source is None:
            continue
        mesh, up, scale = inst.source
        if np.ndim(scale):
            raise InputError(f"object '{inst.name}' is scaled differently on each frame; B.5 writes rigid tracks "
                             f"over one mesh", field="--object")
        if scale != 1.0:  # the take's uniform scale (OMOMO's obj_scale) baked into a mesh of its own
            scaled = assets / f"{inst.name}_take_scale.glb"
            _write_scaled(Path(mesh), np.full(3, scale), up, scaled)
            mesh, up = scaled.resolve(), "z"
        if inst.kind == "rigid":
            poses = assets / f"{inst.name}_poses.npy"
            with atomic_path(poses) as tmp, open(tmp, "wb") as fh:
                np.save(fh, inst.world_from_object)
            manifest.setdefault("rigid", []).append({"name": inst.name, "class": inst.class_name, "mesh": str(mesh),
                                                     "poses": str(poses.resolve()), "up": up})
        else:
            manifest.setdefault("static", []).append({"name": inst.name, "class": inst.class_name, "mesh": str(mesh),
                                                      "transform": np.asarray(inst.world_from_object).tolist(),
                                                      "up": up})
    for entry, person in zip(entries, assembler.people):
        human = person.human
        if entry.get("motion_format") not in DATASET_FORMATS:
            continue
        motion = assets / f"{human.name}_motion.npz"
        save_motion(motion, human.params)
        for key in ("sequence", "dataset_root", "dataset_scene", "objects", "rotations"):
            entry.pop(key, None)
        entry.update(motion=str(motion.resolve()), motion_format="smplx", frame_start=0,
                     model_to_world=np.asarray(human.model_to_world).tolist(), use_pca=bool(human.use_pca),
                     flat_hand_mean=bool(human.flat_hand_mean))
        if human.dataset and "template" in human.dataset:
            entry["template"] = human.dataset["template"]


def _find_entry(manifest, name):
    for section in ("static", "rigid"):
        for entry in manifest.get(section, []):
            if entry["name"] == name:
                return section, entry
    raise InputError(f"'{name}' is not a single static or rigid entry of the manifest", field="--object")


def _report(events, tracks, targets, original, after, model_to_world, window):
    R = model_to_world[:3, :3]
    out = {"window": window, "events": [], "steps": {}}
    for event in events:
        j = JOINT_INDEX[event.joint]
        frames = np.array(event.frames)
        target_world = (original[frames, j] @ R.T) + tracks[event.joint][frames]
        before = np.linalg.norm(original[frames, j] @ R.T - target_world, axis=1)
        achieved = np.linalg.norm(after[frames, j] @ R.T - target_world, axis=1)
        out["events"].append({"joint": event.joint, "frames": [int(frames[0]), int(frames[-1])],
                              "offset_norm_max_m": float(np.linalg.norm(event.offsets, axis=1).max()),
                              "distance_before_ik_m": {"mean": float(before.mean()), "max": float(before.max())},
                              "distance_after_ik_m": {"mean": float(achieved.mean()), "max": float(achieved.max())}})
    for joint, track in tracks.items():
        j = JOINT_INDEX[joint]
        l = original[:, j] @ R.T
        l_new = l + track
        step = np.linalg.norm(np.diff(l_new, axis=0), axis=1)
        norms = [float(np.linalg.norm(e.offsets, axis=1).max()) for e in events if e.joint == joint]
        bound = off.a4_bound(l, norms[0], window) if len(norms) == 1 else \
            off.a13_bound(l, max(norms), sorted(norms)[-2], window)
        # A4/A13 assume one constant offset per event; ours follows the object's rotation during a
        # contact, so a fast turn of a held object can step past the bound by |Δoffset|.
        within = step <= bound + 1e-9
        out["steps"][joint] = {"step_m": step.tolist(), "bound_m": bound.tolist(),
                               "bound": "A4" if len(norms) == 1 else "A13",
                               "within_bound_fraction": float(within.mean()),
                               "max_excess_m": float(max(0.0, (step - bound).max()))}
    return out


def _plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for joint, data in report["steps"].items():
        line, = ax.plot(np.array(data["step_m"]) * 100, label=f"{joint} |l'(t+1) − l'(t)|")
        ax.plot(np.array(data["bound_m"]) * 100, "--", color=line.get_color(), label=f"{joint} bound ({data['bound']})")
    ax.set_xlabel("frame"); ax.set_ylabel("cm per frame"); ax.legend(fontsize=7)
    ax.set_title("IK target steps against the smoothness bound")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
