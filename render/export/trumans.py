"""`hsi-render export-trumans DATASET --out Data_release/`: a rendered dataset as the TRUMANS
release its trainer (jnnan/trumans_utils, trumans/datasets/trumans.py with
trumans/config/dataset/trumans.yaml) reads: y-up, metres, 30 fps (other rates are resampled:
rotations by slerp, translations linearly).

Per-frame arrays, all segments concatenated (N rows): human_orient, human_transl (N, 3),
human_pose (N, 63), left_hand_pose, right_hand_pose (N, 45) (full axis-angle, flat hand mean),
human_joints (N, 24, 3) = SMPL-X joints JOINTS of the sequence's own body model and betas (the
release's are the male model's with zero betas: export_report.json says where a sequence's body
differs), seg_name (augmented copies `<segment>_augment<k>`), frame_id (the frame within its
segment), scene_flag into scene_list (the sorted listing of Scene/), action_label (N, 10) in
ACTIONS order, object_flag (N, 35) (-1 absent, else a slot of object_mat), object_mat
(N, 5, 4, 4) applied row-vector style (p @ M[:3, :3] + M[:3, 3]) to Object_chairs/Object/<name>.npy
(object-space surface points, at most POINTS_PER_OBJECT each so five stay within the trainer's
9000), object_list (the sorted object names). idx_start: the rows where a 16-frame window at
step 3 starts inside one segment; norm.npy: {'(16, 3)': [min, max]} of the canonicalised window
joints (the trainer's rules). Scene/<name>.npy: occupancy, bool (300, 100, 400) over x in
[-3, 3], y in [0, 2], z in [-4, 4] m (2 cm voxels, y-up), true where a voxel centre lies inside
the scene's static meshes (winding-number inside test). Beside them, for the release's other
users: Scene_mesh/<name>.obj (y-up; kept out of Scene/, whose listing the trainer loads),
Object_all/Object_mesh/<name>.obj, Object_all/Object_pose/<seg>.npy ({name: {'location' (T, 3),
'rotation' (T, 3) xyz Euler}}), Actions/<seg>.txt (start, end, text), smplx_result/ and
smplx_result_in_cam/<seg>_smplx_results.pkl (numpy-only pickles; in_cam: OpenCV camera axes),
video_render/<seg>.mp4 (the render's preview). `--append` adds segments to an existing release
and recomputes norm.npy and idx_start.
"""
import re
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation, Slerp
from tqdm import tqdm

from annotate.smplx_params import rigid_reparameterise
from scenes.assembler import SceneAssembler
from scenes.conventions import Y_UP_TO_Z_UP
from scenes.engines.geometry_queries import MeshQuery
from scenes.engines.mitsuba_runtime import concatenate_meshes
from scenes.errors import InputError
from scenes.importers.safe_arrays import load_npy
from scenes.importers.trumans import TRUMANS_ACTIONS
from scenes.io_utils import atomic_path, confined, readable_inside, write_json

from ..output.dataset import RenderedSequence
from ..output.layout import rendered_folders
from .portable_pickle import write_object_npy, write_pickle

FPS = 30.0
JOINTS = (*range(22), 25, 40)           # trumans.yaml joints_ind
WINDOW, STEP = 16, 3                    # trumans.yaml seq_len, step
MAX_OBJECTS, SLOTS = 35, 5              # object_flag columns, object_mat slots
POINTS_PER_OBJECT = 9000 // SLOTS
GRID_LO, GRID_HI, GRID_SHAPE = np.array([-3.0, 0.0, -4.0]), np.array([3.0, 2.0, 4.0]), (300, 100, 400)
Z_UP_TO_Y_UP = np.linalg.inv(Y_UP_TO_Z_UP)
PER_FRAME = ("human_orient", "human_transl", "human_pose", "left_hand_pose", "right_hand_pose", "human_joints",
             "seg_name", "frame_id", "scene_flag", "action_label", "object_flag", "object_mat")


def trumans_label(name, action_map=None):
    """The TRUMANS_ACTIONS index an action maps to, or None. `action_map` ({action name: TRUMANS
    label or None}) decides where it names the action; otherwise the label whose every word is
    a word of the action's name, the longest such ("lift bottle" -> bottle, "lie down on the
    sofa" -> lie down, "walk" -> none)."""
    if action_map is not None and name in action_map:
        label = action_map[name]
        return None if label is None else TRUMANS_ACTIONS.index(label)
    words = set(re.findall(r"[a-z]+", name.lower()))
    matches = [k for k, label in enumerate(TRUMANS_ACTIONS) if set(label.split()) <= words]
    return max(matches, key=lambda k: len(TRUMANS_ACTIONS[k].split()), default=None)


def read_action_map(path):
    """--action-map FILE (YAML or JSON): {action name: TRUMANS label or null}."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
        raise InputError(f"cannot read the action map ({type(exc).__name__})", file=path) from None
    if not isinstance(data, dict):
        raise InputError("an action map is a mapping {action name: TRUMANS label or null}", file=path)
    for name, label in data.items():
        if label is not None and label not in TRUMANS_ACTIONS:
            raise InputError(f"'{label}' is no TRUMANS label (choose from {', '.join(TRUMANS_ACTIONS)}, or null)",
                             file=path, field=str(name))
    return {str(k): v for k, v in data.items()}


def _resampled(values, fps, rotations=False):
    """(T, ...) at `fps` -> at FPS; rotations (T, K, 3) axis-angle by slerp, returned (T', 3K);
    the rest linearly, in their own shape."""
    if abs(fps - FPS) < 1e-9 or len(values) < 2:
        values = np.asarray(values)
        return values.reshape(len(values), -1) if rotations else values
    src = np.arange(len(values)) / fps
    dst = np.arange(int(np.floor(src[-1] * FPS + 1e-9)) + 1) / FPS
    if rotations:
        values = np.asarray(values, np.float64).reshape(len(values), -1, 3)
        return np.stack([Slerp(src, Rotation.from_rotvec(values[:, k]))(dst).as_rotvec()
                         for k in range(values.shape[1])], 1).reshape(len(dst), -1)
    flat = np.asarray(values, np.float64).reshape(len(values), -1)
    return np.stack([np.interp(dst, src, flat[:, k]) for k in range(flat.shape[1])], 1).reshape(
        (len(dst),) + np.shape(values)[1:])


def _poses_resampled(poses, fps):
    """(T, 4, 4) rigid poses at fps -> at FPS."""
    rot = _resampled(Rotation.from_matrix(poses[:, :3, :3]).as_rotvec()[:, None], fps, rotations=True)
    out = np.tile(np.eye(4), (len(rot), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(rot.reshape(-1, 3)).as_matrix()
    out[:, :3, 3] = _resampled(poses[:, :3, 3], fps)
    return out


class _Segment:
    """One person of a sequence folder as a TRUMANS segment, y-up, 30 fps: a sequence with
    several people is a segment per person (`<sequence>_<person>` after the first), each with
    the same scene and objects."""

    def __init__(self, folder, person=0):
        self.rendered = RenderedSequence(folder)
        self.person_index = person
        meta = self.rendered.meta
        manifest = meta.get("manifest")
        if not manifest or not Path(manifest).is_file():
            raise InputError("the sequence manifest this render came from is gone (meta.json `manifest`): the "
                             "release needs its meshes and body model", file=self.rendered.files.meta_json)
        self.assembler = SceneAssembler(self.rendered.source_sequence())  # with the people its variation drew
        self.world = self.rendered.annotation("smplx_world", person)
        if self.world is None or not self.assembler.people:
            raise InputError("no smplx_world.npz: export-trumans needs a sequence with a human, annotated",
                             file=self.rendered.files.annotations)
        if len(self.assembler.people) != len(self.rendered.people):
            raise InputError(f"the render has {len(self.rendered.people)} people but its manifest "
                             f"{len(self.assembler.people)}", file=self.rendered.files.labels_json)
        self.person = self.assembler.people[person]
        self.name = self.assembler.sequence.name if person == 0 else f"{self.assembler.sequence.name}_{self.person.name}"
        self.gender = str(self.person.human.gender)  # the body the labels were made with
        self.fps = float(meta.get("fps", FPS))
        self.frames = [int(t) for t in self.world["frames"]]
        if self.frames != list(range(self.frames[0], self.frames[0] + len(self.frames))):
            raise InputError("the annotated frames are not consecutive: a release segment needs every frame",
                             file=self.rendered.files.annotation("smplx_world"), field="frames")

    def human(self):
        """{key: (T30, ...)} y-up parameters and joints, and notes on how the body differs."""
        w, model = self.world, self.person.body_model
        betas = np.asarray(w["betas"], np.float64)
        pelvis = model.rest_joints(betas)[0].astype(np.float64)
        orient, transl = rigid_reparameterise(w["global_orient"], w["transl"], pelvis, Z_UP_TO_Y_UP[:3, :3],
                                              np.zeros(3))
        out = {"human_orient": _resampled(orient[:, None], self.fps, rotations=True),
               "human_transl": _resampled(transl, self.fps)}
        for key, width in (("human_pose", 63), ("left_hand_pose", 45), ("right_hand_pose", 45)):
            source = w["body_pose" if key == "human_pose" else key]
            out[key] = _resampled(source.reshape(len(source), width // 3, 3), self.fps, rotations=True)
        joints = model.joints(out["human_orient"], out["human_pose"], out["left_hand_pose"], out["right_hand_pose"],
                              out["human_transl"], betas=betas)
        out["human_joints"] = joints[:, list(JOINTS)].astype(np.float64)
        notes = []
        if np.any(betas != 0):
            notes.append("nonzero betas (the release's joints use zero betas)")
        if self.gender != "male":
            notes.append(f"a {self.gender} body (the release uses the male model)")
        if abs(self.fps - FPS) > 1e-9:
            notes.append(f"resampled from {self.fps:g} fps")
        return out, notes

    @cached_property
    def object_poses(self):
        """{name: (T30, 4, 4) y-up world-from-object} of the rigid objects."""
        out = {}
        for inst in self.assembler.instances:
            if inst.kind != "rigid":
                continue
            wfo = inst.world_from_object if inst.world_from_object.ndim == 3 else \
                np.tile(inst.world_from_object, (self.assembler.frames, 1, 1))
            out[inst.name] = _poses_resampled(Z_UP_TO_Y_UP @ wfo[self.frames] @ Y_UP_TO_Z_UP, self.fps)
        return out

    def actions(self, count, action_map=None):
        """(labels (count, 10) over TRUMANS_ACTIONS, [(start, end, text)] spans of every action
        by its own name, {action name: TRUMANS label or None}), at 30 fps."""
        labels = np.zeros((count, len(TRUMANS_ACTIONS)), np.float64)
        data = self.rendered.annotation("actions")
        spans, mapped = [], {}
        if data is None:
            return labels, spans, mapped
        for k, name in enumerate(str(n) for n in data["names"]):
            column = np.round(_resampled(data["labels"][:, k].astype(np.float64), self.fps))[:count]
            label = trumans_label(name, action_map)
            mapped[name] = None if label is None else TRUMANS_ACTIONS[label]
            if label is not None:
                labels[:, label] = np.maximum(labels[:, label], column)
            on = np.flatnonzero(np.diff(np.concatenate([[0], column > 0, [0]]).astype(int)))
            spans += [(int(a), int(b) - 1, name) for a, b in zip(on[::2], on[1::2])]
        return labels, sorted(spans), mapped

    def static_meshes(self):
        """(vertices, faces) of the static instances, y-up world."""
        parts = [(vertices, part.faces) for inst, part, vertices in self.assembler.world_parts(0)
                 if not inst.dynamic and inst.emission is None]
        if not parts:
            return None
        vertices, faces, _ = concatenate_meshes(parts)
        return np.asarray(vertices, np.float64) @ Z_UP_TO_Y_UP[:3, :3].T, np.asarray(faces)

    def scene_key(self):
        """The scene's identity: its static mesh files (sequences in one room share it)."""
        meshes = sorted(str(s.mesh) for s in self.assembler.sequence.manifest.static)
        return tuple(meshes)


def occupancy(vertices, faces):
    """(300, 100, 400) bool: voxel centres inside the mesh (winding-number sign), y-up grid."""
    grid = np.zeros(GRID_SHAPE, bool)
    if len(faces) == 0:
        return grid
    size = (GRID_HI - GRID_LO) / np.array(GRID_SHAPE)
    lo = np.clip(np.floor((vertices.min(0) - GRID_LO) / size).astype(int), 0, GRID_SHAPE)
    hi = np.clip(np.ceil((vertices.max(0) - GRID_LO) / size).astype(int), 0, GRID_SHAPE)
    if np.any(hi <= lo):
        return grid
    axes = [GRID_LO[k] + (np.arange(lo[k], hi[k]) + 0.5) * size[k] for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    _, _, sign, _ = MeshQuery(vertices, faces).query(centres, 1e3)
    grid[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = (sign < 0).reshape(hi - lo)
    return grid


def window_starts(seg_names):
    """Rows where a WINDOW-frame window at STEP stays inside one segment."""
    span = (WINDOW - 1) * STEP
    seg_names = np.asarray(seg_names)
    if len(seg_names) <= span:
        return np.zeros(0, np.int64)
    same = seg_names[:-span] == seg_names[span:]
    # a segment is one contiguous run of rows, so equal names at both ends mean one segment
    return np.flatnonzero(same).astype(np.int64)


def canonical_window(joints, orient, start):
    """The trainer's canonicalisation of the window at `start`: joints minus the first frame's
    pelvis on the floor plane, turned by minus its yaw (z-x-y Euler's y angle)."""
    window = joints[start: start + STEP * WINDOW: STEP]
    init = np.array([window[0, 0, 0], 0.0, window[0, 0, 2]])
    yaw = Rotation.from_rotvec(orient[start]).as_euler("zxy")[2]
    shift = Rotation.from_euler("zxy", [0.0, 0.0, -yaw]).as_matrix()
    return (window - init) @ shift.T


def norm_range(joints, orient, starts):
    """[min (3,), max (3,)] over every canonicalised window."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for start in starts:
        w = canonical_window(joints, orient, start).reshape(-1, 3)
        lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
    return [lo.astype(np.float32), hi.astype(np.float32)]


def _save(path, array):
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, array)


def _obj(path, vertices, faces):
    import trimesh

    with atomic_path(path) as tmp:
        Path(tmp).write_text(trimesh.exchange.obj.export_obj(trimesh.Trimesh(vertices, faces, process=False),
                                                             include_normals=False, include_texture=False))


def _segment_names(segments):
    """seg_name per segment: augmented copies (`<name>_aug_<object>`, from `augment`) become
    `<segment>_augment<k>`, k counting each segment's copies in name order."""
    names, counts = [], {}
    for seg in segments:
        if "_aug_" in seg.name:
            base = seg.name.split("_aug_")[0]
            counts[base] = counts.get(base, 0) + 1
            names.append(f"{base}_augment{counts[base]}")
        else:
            names.append(seg.name)
    return names


def _read_release(out_dir):
    """The per-frame arrays and lists of an existing release (for --append)."""
    arrays = {}
    for key in PER_FRAME + ("scene_list", "object_list"):
        path = out_dir / f"{key}.npy"
        if not path.is_file():
            raise InputError("--append needs an existing release: missing", file=path)
        arrays[key] = load_npy(readable_inside(out_dir, path))  # a release from elsewhere: headers checked, no link
    return arrays


def _remapped(arrays, scene_list, object_list):
    """An existing release's flags renumbered onto the merged scene and object lists."""
    old_scenes = [str(s) for s in arrays["scene_list"]]
    arrays["scene_flag"] = np.array([scene_list.index(old_scenes[f]) for f in arrays["scene_flag"]], np.int64)
    old_objects = [str(o) for o in arrays["object_list"]]
    flags = np.full((len(arrays["object_flag"]), MAX_OBJECTS), -1, np.int64)
    for column, name in enumerate(old_objects):
        flags[:, object_list.index(name)] = arrays["object_flag"][:, column]
    arrays["object_flag"] = flags
    return arrays


def export_trumans(root, out_dir, append=False, progress=True, action_map=None):
    """Write the release under out_dir; returns the export report (also export_report.json).
    action_map: {action name: TRUMANS label or None} over trumans_label's word match."""
    root, out_dir = Path(root), Path(out_dir)
    folders = rendered_folders(root)
    segments = [_Segment(f, k) for f in folders for k in range(max(1, len(RenderedSequence(f).people)))]
    seg_names = _segment_names(segments)
    previous = _read_release(out_dir) if append else None
    taken = set() if previous is None else {str(s) for s in previous["seg_name"]}
    clash = sorted(taken & set(seg_names))
    if clash:
        raise InputError(f"segment(s) {clash} are in the release already", file=out_dir / "seg_name.npy")
    scene_names = _scene_names(segments, [] if previous is None else [str(s) for s in previous["scene_list"]])
    scene_list = sorted(set(scene_names.values()) | ({str(s) for s in previous["scene_list"]} if previous else set()))
    object_names = {name for seg in segments for name in seg.object_poses}
    object_list = sorted(object_names | ({str(o) for o in previous["object_list"]} if previous else set()))
    if len(object_list) > MAX_OBJECTS:
        raise InputError(f"{len(object_list)} rigid objects: the release's object_flag has {MAX_OBJECTS} columns",
                         file=root)
    rows = {key: [] for key in PER_FRAME}
    report = {"segments": {}, "scene_list": scene_list, "object_list": object_list}
    for seg, name in tqdm(list(zip(segments, seg_names)), desc="export-trumans", unit="segment",
                          disable=not progress):
        human, notes = seg.human()
        count = len(human["human_orient"])
        poses = seg.object_poses
        if len(poses) > SLOTS:
            raise InputError(f"{len(poses)} rigid objects in one segment: the release has {SLOTS} slots",
                             file=seg.rendered.files.meta_json)
        flags = np.full((count, MAX_OBJECTS), -1, np.int64)
        mats = np.zeros((count, SLOTS, 4, 4))
        for slot, (obj, pose) in enumerate(sorted(poses.items())):
            flags[:, object_list.index(obj)] = slot
            mats[:, slot] = _row_vector(pose[:count])
        for key in ("human_orient", "human_transl", "human_pose", "left_hand_pose", "right_hand_pose", "human_joints"):
            rows[key].append(human[key])
        rows["seg_name"].append(np.full(count, name))
        rows["frame_id"].append(np.arange(count))
        rows["scene_flag"].append(np.full(count, scene_list.index(scene_names[seg.scene_key()])))
        actions, spans, mapped = seg.actions(count, action_map)
        rows["action_label"].append(actions)
        rows["object_flag"].append(flags)
        rows["object_mat"].append(mats)
        _segment_files(seg, name, out_dir, human, poses, count, spans)
        report["segments"][name] = {"folder": str(seg.rendered.root.relative_to(root)) or ".", "frames": count,
                                    "body_differs": notes, "action_labels": mapped}
    arrays = {key: np.concatenate(value) for key, value in rows.items()}
    if previous is not None:
        previous = _remapped(previous, scene_list, object_list)
        arrays = {key: np.concatenate([previous[key], arrays[key]]) for key in PER_FRAME}
    _scene_files(segments, scene_names, out_dir)
    _object_files(segments, out_dir)
    _write_arrays(out_dir, arrays, scene_list, object_list)
    report["rows"] = int(len(arrays["seg_name"]))
    write_json(out_dir / "export_report.json", report)
    return report


def _row_vector(poses):
    """(T, 4, 4) world-from-object -> the release's row-vector form: p @ M[:3, :3] + M[:3, 3]."""
    out = np.array(poses, np.float64)
    out[:, :3, :3] = np.transpose(poses[:, :3, :3], (0, 2, 1))
    return out


def _scene_names(segments, existing):
    """{scene key: name}: the first static mesh file's stem, made unique."""
    names, used = {}, set(existing)
    for seg in segments:
        key = seg.scene_key()
        if key in names:
            continue
        stem = Path(key[0]).stem if key else f"{seg.name}_scene"
        name, k = stem, 2
        while name in used and name not in existing:
            name, k = f"{stem}_{k}", k + 1
        names[key] = name
        used.add(name)
    return names


def _write_arrays(out_dir, arrays, scene_list, object_list):
    for key, value in arrays.items():
        _save(out_dir / f"{key}.npy", value if key != "seg_name" else value.astype(str))
    _save(out_dir / "scene_list.npy", np.array(scene_list))
    _save(out_dir / "object_list.npy", np.array(object_list))
    starts = window_starts(arrays["seg_name"])
    _save(out_dir / "idx_start.npy", starts)
    norm = norm_range(arrays["human_joints"], arrays["human_orient"], starts) if len(starts) else \
        [np.zeros(3, np.float32), np.ones(3, np.float32)]
    write_object_npy(out_dir / "norm.npy", {f"{(WINDOW, 3)}": norm})


def _segment_files(seg, name, out_dir, human, poses, count, spans):
    """Object_pose, Actions (every action's spans, by its own name), smplx_result{,_in_cam} and
    the video of one segment."""
    write_object_npy(confined(out_dir, "Object_all", "Object_pose", f"{name}.npy", what="segment name"),
                {obj: {"location": pose[:count, :3, 3], "rotation": Rotation.from_matrix(pose[:count, :3, :3]).as_euler("xyz")}
                 for obj, pose in poses.items()})
    with atomic_path(confined(out_dir, "Actions", f"{name}.txt", what="segment name")) as tmp:
        Path(tmp).write_text("".join(f"{a}\t{b}\t{text}\n" for a, b, text in spans))
    params = {"global_orient": human["human_orient"], "body_pose": human["human_pose"],
              "left_hand_pose": human["left_hand_pose"], "right_hand_pose": human["right_hand_pose"],
              "transl": human["human_transl"], "betas": np.asarray(seg.world["betas"]), "gender": seg.gender}
    for key in ("jaw_pose", "leye_pose", "reye_pose", "expression"):
        if key in seg.world:
            params[key] = _resampled(seg.world[key], seg.fps, rotations=key != "expression")[:count]
    write_pickle(confined(out_dir, "smplx_result", f"{name}_smplx_results.pkl", what="segment name"), params)
    camera = seg.rendered.annotation("smplx_camera", seg.person_index)
    if camera is not None:
        write_pickle(confined(out_dir, "smplx_result_in_cam", f"{name}_smplx_results.pkl", what="segment name"),
                {**{k: np.asarray(v) for k, v in camera.items() if k not in ("use_pca", "flat_hand_mean", "gender")},
                      "gender": seg.gender})
    video = seg.rendered.files.video
    if video.is_file():
        with atomic_path(confined(out_dir, "video_render", f"{name}.mp4", what="segment name")) as tmp:
            Path(tmp).write_bytes(seg.rendered.readable(video).read_bytes())


def _scene_files(segments, scene_names, out_dir):
    done = set()
    for seg in segments:
        name = scene_names[seg.scene_key()]
        if name in done:
            continue
        done.add(name)
        mesh = seg.static_meshes()
        vertices, faces = mesh if mesh is not None else (np.zeros((0, 3)), np.zeros((0, 3), int))
        _save(confined(out_dir, "Scene", f"{name}.npy", what="scene name"), occupancy(vertices, faces))
        if len(faces):
            _obj(confined(out_dir, "Scene_mesh", f"{name}.obj", what="scene name"), vertices, faces)


def _object_files(segments, out_dir):
    """Object_all/Object_mesh/<name>.obj (object space, y-up) and the trainer's point sets. The
    folders are written with no rigid object too: TrumansDataset lists Object_chairs/Object
    (FileNotFoundError without it)."""
    import trimesh

    for folder in (("Object_all", "Object_mesh"), ("Object_all", "Object_pose"), ("Object_chairs", "Object")):
        confined(out_dir, *folder, what="release folder").mkdir(parents=True, exist_ok=True)

    for seg in segments:
        for inst in seg.assembler.instances:
            if inst.kind != "rigid":
                continue
            vertices, faces = inst.object_mesh()
            vertices = vertices @ Z_UP_TO_Y_UP[:3, :3].T
            _obj(confined(out_dir, "Object_all", "Object_mesh", f"{inst.name}.obj", what="object name"), vertices, faces)
            points, _ = trimesh.sample.sample_surface(trimesh.Trimesh(vertices, faces, process=False),
                                                      POINTS_PER_OBJECT, seed=0)
            _save(confined(out_dir, "Object_chairs", "Object", f"{inst.name}.npy", what="object name"),
                  points.astype(np.float32))
