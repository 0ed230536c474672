"""`hsi-render augment`: vary one object of a sequence and re-target the motion (B.5).

1. Contact events from annotate/: frames where a hand (or foot) part touches the object.
2. For each contact frame, the object point v_m nearest the joint, in object space, and its
   counterpart v'_m on the varied object: the same point scaled (scale variation) or the
   nearest point of the replacement mesh; the world offset is R(t)(v'_m − v_m).
3. Per contact interval, its offsets decay linearly over W frames around it (A3); intervals of
   the same joint whose windows overlap are blended by norm-weighted mean (A5/A6).
4. CCD IK moves each effector to l'_t = l_t + offset_t (A2); chains of untargeted joints keep
   their pose, so one hand's fix never moves the other arm (the drift B.5's second blend
   corrects cannot arise between our separate chains).
The output is a normal sequence (manifest + motion + the varied mesh) and a report.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
import yaml

from scenes.assembler import SceneAssembler
from scenes.conventions import transform_vectors
from scenes.errors import InputError
from scenes.io_utils import atomic_path, write_json, write_text
from scenes.manifest import load_sequence
from scenes.motion import save_motion
from scenes.smplx_layout import JOINT_INDEX, PART_NAMES

from . import offsets as off
from .ik import effector_positions, solve_ccd

EFFECTOR_PARTS = {"left_wrist": "left_hand", "right_wrist": "right_hand",
                  "left_ankle": "left_foot", "right_ankle": "right_foot"}


@dataclass
class ContactEvent:
    joint: str
    frames: list            # contiguous contact frames
    offsets: np.ndarray     # (len(frames), 3) world offsets v'_m − v_m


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


def contact_events(assembler, instance, varied_point, effectors=("left_wrist", "right_wrist"), min_vertices=3):
    """Contact events of each effector with `instance`; varied_point maps object-space points
    (N, 3) on the original mesh to their counterparts on the varied object."""
    from annotate.contact import ContactAnnotator, ContactConfig

    annotator = ContactAnnotator(assembler, ContactConfig(classes=(instance.class_name,)))
    annotator.targets = [t for t in annotator.targets if t.instance_id == instance.id]
    parts = assembler.body_model.vertex_part
    mesh = trimesh.util.concatenate([trimesh.Trimesh(p.vertices, p.faces, process=False) for p in instance.parts])
    per_joint = {e: [] for e in effectors}
    for t in range(assembler.frames):
        labels = annotator.frame(t)
        touching = labels.instance == instance.id
        for e in effectors:
            if (touching & (parts == PART_NAMES.index(EFFECTOR_PARTS[e]) + 1)).sum() >= min_vertices:
                per_joint[e].append(t)
    events = []
    for e, frames in per_joint.items():
        for run in _intervals(frames):
            world = np.stack([instance.world_from_object[t] if instance.world_from_object.ndim == 3
                              else instance.world_from_object for t in run])
            joints = np.stack([assembler.body(t).joints[JOINT_INDEX[e]] for t in run]).astype(np.float64)
            local = np.einsum("tij,tj->ti", np.linalg.inv(world)[:, :3, :3], joints - world[:, :3, 3])
            v_m, _, _ = trimesh.proximity.closest_point(mesh, local)
            delta = varied_point(v_m) - v_m
            events.append(ContactEvent(e, run, np.einsum("tij,tj->ti", world[:, :3, :3], delta)))
    return events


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


def _varied_point_fn(instance, scale, replace_parts):
    if replace_parts is not None:
        target = trimesh.util.concatenate([trimesh.Trimesh(p.vertices, p.faces, process=False) for p in replace_parts])
        return lambda pts: trimesh.proximity.closest_point(target, pts)[0]
    s = np.broadcast_to(np.asarray(scale, np.float64), 3)
    return lambda pts: pts * s


def augment_sequence(seq_path, object_name, out_dir, scale=1.0, replace=None, window=off.WINDOW,
                     effectors=("left_wrist", "right_wrist"), iterations=20):
    """Write the augmented sequence under out_dir; returns (manifest path, report dict)."""
    from scenes.meshes import load_mesh_parts

    seq_path, out_dir = Path(seq_path).resolve(), Path(out_dir)
    sequence = load_sequence(seq_path)
    if sequence.human is None:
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
    replace_parts = load_mesh_parts(replace) if replace is not None else None
    events = contact_events(assembler, instance, _varied_point_fn(instance, scale, replace_parts), effectors)
    tracks = offset_tracks(events, assembler.frames, window)
    human = sequence.human
    params = {k: np.array(v, copy=True) for k, v in human.params.items()}
    new_params = {k: np.array(v, copy=True) for k, v in params.items()}
    model = assembler.body_model
    to_model = np.linalg.inv(human.model_to_world)
    original = effector_positions(model, params)                     # model frame
    targets, weights = {}, {}
    for joint, track in tracks.items():
        active = np.linalg.norm(track, axis=1) > 1e-12
        if active.any():
            targets[joint] = original[:, JOINT_INDEX[joint]] + transform_vectors(to_model, track)
            weights[joint] = active.astype(float)
    if targets:
        new_params["body_pose"] = solve_ccd(model, params, targets, weights, iterations=iterations)
    after = effector_positions(model, new_params)
    report = _report(events, tracks, targets, original, after, human.model_to_world, window)
    # The new sequence: the original manifest with absolute asset paths, the varied mesh and motion.
    manifest = yaml.safe_load(seq_path.read_text())
    _absolute_paths(manifest, seq_path.parent)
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
    manifest["human"]["motion"] = str(motion_out.resolve())
    manifest["human"]["motion_format"] = "smplx"
    manifest["human"]["frame_start"] = 0
    manifest["name"] = f"{manifest['name']}_aug_{object_name}"
    manifest_path = out_dir / "sequence.yaml"
    write_text(manifest_path, yaml.safe_dump(manifest, sort_keys=False))
    write_json(out_dir / "augment_report.json", report)
    _plot(report, out_dir / "augment_steps.png")
    return manifest_path, report


def _write_scaled(mesh_path, scale, up, out):
    """The object's mesh with its object-space vertices scaled (materials kept), as glTF."""
    from scenes.conventions import Y_UP_TO_Z_UP, Z_UP_TO_Y_UP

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


def _find_entry(manifest, name):
    for section in ("static", "rigid"):
        for entry in manifest.get(section, []):
            if entry["name"] == name:
                return section, entry
    raise InputError(f"'{name}' is not a single static or rigid entry of the manifest", field="--object")


def _absolute_paths(manifest, root):
    def fix(d, key):
        if isinstance(d.get(key), str) and not Path(d[key]).is_absolute():
            d[key] = str((root / d[key]).resolve())

    for section in ("static", "rigid", "articulated"):
        for entry in manifest.get(section, []):
            for key in ("mesh", "poses", "urdf", "joints", "base_pose"):
                fix(entry, key)
            if isinstance(entry.get("material"), dict):
                fix(entry["material"], "texture")
    for key in ("model", "motion"):
        fix(manifest["human"], key)
    if manifest.get("actions"):
        fix(manifest["actions"], "labels")
    for light in manifest.get("lights", []):
        fix(light, "filename")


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
