"""Load and validate a sequence manifest into plain data: instances, human motion, actions."""
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydantic import ValidationError

from scenes import exact_math
from scenes.classes import class_id, classes_json
from scenes.conventions import Y_UP_TO_Z_UP, transform_points
from scenes.errors import InputError, check_finite, check_shape
from scenes.io_utils import check_stop
from scenes.importers.articulated import ArticulatedModel
from scenes.importers.hsi_datasets import DATASET_FORMATS
from scenes.importers.meshes import MeshPart, ensure_uv, group_parts, load_mesh_parts
from scenes.sequence.manifest_schema import SequenceManifest
from scenes.sequence.motion import load_motion
from scenes.sequence.pose_tracks import load_pose_track
from scenes.subframe import screw_interpolate

log = logging.getLogger(__name__)


@dataclass
class Instance:
    """One labelled thing in the world. Part p's world transform at frame t is
    `world_from_object(t) @ object_from_part(t)[p]`."""
    id: int
    name: str
    class_name: str
    kind: str                      # "static" | "rigid" | "articulated"
    parts: list[MeshPart]
    world_from_object: np.ndarray  # (4, 4) or (T, 4, 4)
    object_from_part: np.ndarray   # (P, 4, 4) or (T, P, 4, 4)
    emission: tuple | None = None  # area-light radiance (linear RGB, W m^-2 sr^-1); None: not an emitter
    attributes: dict = field(default_factory=dict)  # kept in labels.json beside the class (a 3D-FRONT piece's category, jid, room)
    source: tuple | None = None    # (mesh file, up, scale) it was read from, where no manifest entry names it (a dataset's object)

    @property
    def class_id(self):
        return class_id(self.class_name)

    @property
    def dynamic(self):
        return self.kind != "static"

    def motion_groups(self) -> list[list[int]]:
        """Part indices that share their transform at every frame (an articulated link, or all
        parts of a rigid or static object): what can be one mesh under one transform."""
        ofp = self.object_from_part
        groups = {}
        for p in range(len(self.parts)):
            motion = np.ascontiguousarray(ofp[..., p, :, :] if ofp.ndim == 4 else ofp[p]).tobytes()
            groups.setdefault(motion, []).append(p)
        return list(groups.values())

    def object_mesh(self, t: int = 0):
        """(vertices (V, 3), faces (F, 3)) of all parts as one mesh in object space at frame t
        (what exporters write as the object's model)."""
        ofp = self.object_from_part if self.object_from_part.ndim == 3 else self.object_from_part[t]
        vertices = [exact_math.transform_points(ofp[p], part.vertices) for p, part in enumerate(self.parts)]
        offsets = np.cumsum([0] + [len(v) for v in vertices[:-1]])
        return np.vstack(vertices), np.vstack([part.faces + o for part, o in zip(self.parts, offsets)]).astype(np.int64)

    def part_transforms(self, t: int) -> np.ndarray:
        """(P, 4, 4) world-from-part at frame t."""
        w = self.world_from_object if self.world_from_object.ndim == 2 else self.world_from_object[t]
        o = self.object_from_part if self.object_from_part.ndim == 3 else self.object_from_part[t]
        return exact_math.matmul(w, o)

    def part_transforms_between(self, t0: int, alpha: float) -> np.ndarray:
        """(P, 4, 4) world-from-part at time t0 + alpha (0 < alpha < 1): the object's pose and
        each part's pose on it screw-interpolated apart (a revolute link on a moving base
        still swings about its hinge), then composed."""
        def between(track, rest_ndim):
            if track.ndim == rest_ndim:
                return track
            a, b = track[t0], track[min(t0 + 1, len(track) - 1)]
            if rest_ndim == 2:
                return screw_interpolate(a, b, alpha)
            return np.stack([screw_interpolate(a[p], b[p], alpha) for p in range(len(a))])

        return exact_math.matmul(between(self.world_from_object, 2), between(self.object_from_part, 3))


@dataclass
class Human:
    id: int
    name: str
    model_path: Path
    params: dict                   # per-frame SMPL-X parameters, see scenes/motion.py
    use_pca: bool
    flat_hand_mean: bool
    model_to_world: np.ndarray     # (4, 4)
    appearance: dict = field(default_factory=dict)  # texture / normal_map / roughness_map / uv: resolved paths
    character: dict | None = None  # {file (resolved), skin, bones, fit}: scenes/character/, or None
    gender: str = "neutral"        # the model the labels were made with (smplx_*.npz, exports)
    field: str = "human"           # where the manifest gives this person (human, humans[i]): for messages
    motion_path: Path | None = None
    v_template: np.ndarray | None = None  # a personalised template (GRAB's vtemp) in place of the model's
    dataset: dict | None = None  # the dataset take it came from (scenes/importers/hsi_datasets/)


@dataclass
class Sequence:
    path: Path
    manifest: SequenceManifest
    instances: list[Instance]
    humans: list[Human]           # the people, in the manifest's order (each an instance of class human)
    action_names: list[str] = field(default_factory=list)
    action_labels: np.ndarray | None = None   # (T, A) bool
    variation_drawn: dict | None = None       # scenes/sequence/variation.py: what was drawn and applied

    @property
    def human(self) -> Human | None:
        """The only person (None without one): for one-person callers; several: `humans`."""
        if len(self.humans) > 1:
            raise ValueError(f"{self.name} holds several people: use Sequence.humans")
        return self.humans[0] if self.humans else None

    @property
    def frames(self):
        return self.manifest.frames

    @property
    def fps(self):
        return self.manifest.fps

    @property
    def name(self):
        return self.manifest.name

    def labels(self) -> dict:
        """labels.json content: instance ids, names and classes, and the class table."""
        instances = {str(i.id): {**i.attributes, "name": i.name, "class": i.class_name} for i in self.instances}
        for human in self.humans:
            instances[str(human.id)] = {"name": human.name, "class": "human", **({"dataset": human.dataset}
                                                                                if human.dataset else {})}
        return {"instances": instances, "classes": classes_json()}


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        raise InputError("sequence manifest not found" + (" (it is a folder)" if path.is_dir() else ""), file=path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"manifest is not UTF-8 text (byte {exc.start})", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot read manifest ({exc.strerror})", file=path) from None
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", file=path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"not valid YAML{where}: {problem}", file=path) from None
    except RecursionError:  # yaml's composer and json recurse per nesting level
        raise InputError("nested too deeply to be a manifest", file=path) from None
    if not isinstance(data, dict):
        raise InputError("manifest must be a mapping", file=path)
    return data


def field_path(loc):
    """pydantic's ('static', 0, 'mesh') -> 'static[0].mesh', as every other message writes it."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def read_spec_file(path, model, what, key=None):
    """A YAML file -> a validated pydantic `model` (its `key` block when the file has one);
    errors name the file and the field. what: the file's kind, for the message."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
        raise InputError(f"cannot read the {what} file ({type(exc).__name__})", file=path) from None
    if key is not None and isinstance(data, dict) and key in data:
        data = data[key]
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = (key, *first["loc"]) if key is not None else first["loc"]
        raise InputError(first["msg"], file=path, field=field_path(loc)) from None


def _matrix(value, file, field_name, invertible=True):
    m = check_shape(np.asarray(value, np.float64), (4, 4), file=file, field=field_name)
    m = check_finite(m, file=file, field=field_name)
    if np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise InputError("bottom row must be [0, 0, 0, 1]", file=file, field=field_name)
    if invertible and abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise InputError("transform is singular (zero scale on some axis)", file=file, field=field_name)
    return m


def _frames_match(array, frames, file, field_name):
    if len(array) != frames:
        raise InputError(f"has {len(array)} frames but the manifest says frames: {frames}",
                         file=file, field=field_name, frame=min(len(array), frames))
    return array


def load_sequence(path, scene=None) -> Sequence:
    """A sequence manifest (YAML or JSON) -> a validated Sequence: instances, human, motion,
    cameras' views, effects and variation, every path resolved from the manifest's folder.
    scene: a Front3dSceneSpec in place of the manifest's `scene:` (a variation's drawn room).
    Bad input raises InputError naming the file, field and frame."""
    path = Path(path).resolve()
    raw = _read_manifest(path)
    try:
        manifest = SequenceManifest.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise InputError(first["msg"], file=path, field=field_path(first["loc"])) from None
    root = path.parent
    frames = manifest.frames
    _check_lights(manifest, path)
    instances: list[Instance] = []
    next_id = 1

    for i, spec in enumerate(manifest.static):
        check_stop()
        where = f"static[{i}]"
        class_id(spec.class_, file=path, field=f"{where}.class")
        if (root / spec.mesh).is_dir():
            raise InputError("is a folder, not a mesh file", file=root / spec.mesh, field=f"{where}.mesh")
        parts = load_mesh_parts(root / spec.mesh, spec.up, spec.exclude)
        world = np.eye(4) if spec.transform is None else _matrix(spec.transform, path, f"{where}.transform")
        for pattern_class in spec.node_classes.values():
            class_id(pattern_class, file=path, field=f"{where}.node_classes")
        for name, (cls, group) in group_parts(parts, spec.expand, spec.node_classes, spec.class_, spec.name).items():
            _apply_material(group, spec.material, root)
            instances.append(Instance(next_id, name, cls, "static", group, world,
                                      np.stack([p.node_transform for p in group])))
            next_id += 1

    house = None
    if scene is not None:
        manifest = manifest.model_copy(update={"scene": scene})
    if manifest.scene is not None:
        house = _house(manifest.scene, root)
        for piece in house.pieces:
            instances.append(Instance(next_id, piece.name, piece.class_name, "static", piece.parts, piece.world,
                                      piece.object_from_part, attributes=piece.attributes))
            next_id += 1
        manifest = manifest.model_copy(update={"lights": list(manifest.lights) + house.lights})

    for i, spec in enumerate(manifest.rigid):
        where = f"rigid[{i}]"
        class_id(spec.class_, file=path, field=f"{where}.class")
        parts = load_mesh_parts(root / spec.mesh, spec.up)
        _apply_material(parts, spec.material, root)
        poses = _frames_match(load_pose_track(root / spec.poses), frames, root / spec.poses, f"{where}.poses")
        instances.append(Instance(next_id, spec.name, spec.class_, "rigid", parts, poses,
                                  np.stack([p.node_transform for p in parts])))
        next_id += 1

    for i, spec in enumerate(manifest.articulated):
        where = f"articulated[{i}]"
        class_id(spec.class_, file=path, field=f"{where}.class")
        model = ArticulatedModel(root / spec.urdf)
        joint_values = {}
        if spec.joints:
            jpath = root / spec.joints
            if not jpath.is_file():
                raise InputError("joint-value file not found", file=jpath)
            joint_values = _joint_values(jpath)
            for name, values in joint_values.items():
                _frames_match(values, frames, jpath, name)
                check_finite(values, file=jpath, field=name)
            model.check_limits(joint_values, file=jpath)
        if isinstance(spec.base_pose, str):
            base = _frames_match(load_pose_track(root / spec.base_pose), frames, root / spec.base_pose,
                                 f"{where}.base_pose")
        else:
            base = np.eye(4) if spec.base_pose is None else _matrix(spec.base_pose, path, f"{where}.base_pose")
        fix = exact_math.matmul(Y_UP_TO_Z_UP if spec.up == "y" else np.eye(4), np.diag([spec.scale] * 3 + [1.0]))
        base = exact_math.matmul(base, fix)
        instances.append(Instance(next_id, spec.name, spec.class_, "articulated", model.parts, base,
                                  model.part_transforms(joint_values, frames)))
        next_id += 1

    _check_unique_people_names(manifest, path)  # before any motion is read: a long list fails at once
    humans = []
    for where, spec in people_fields(manifest):
        check_stop()  # SIGTERM holds while a long list of people loads, as between frames
        take = None
        if spec.motion_format in DATASET_FORMATS:  # the dataset's objects and scene come first, then its person
            take = _dataset_take(spec, where, manifest, path)
            for mesh in take.scenes:
                instances.append(Instance(next_id, mesh.name, mesh.class_name, "static", mesh.parts, mesh.poses,
                                          np.stack([p.node_transform for p in mesh.parts]),
                                          attributes={"dataset": take.take.dataset}, source=(mesh.mesh, mesh.up, 1.0)))
                next_id += 1
            for mesh in take.objects:
                name = f"{spec.name}_{mesh.name}" if len(manifest.people) > 1 else mesh.name
                instances.append(Instance(next_id, name, mesh.class_name, "rigid", mesh.parts, mesh.poses,
                                          mesh.object_from_part,
                                          attributes={"dataset": take.take.dataset, "object": mesh.name},
                                          source=(mesh.mesh, mesh.up, mesh.scale)))
                next_id += 1
        humans.append(_load_human(spec, where, next_id, manifest, path, take))
        next_id += 1

    for i, light in enumerate(manifest.lights):
        if light.type == "area":
            instances.append(_area_light_instance(next_id, i, light, path))
            next_id += 1

    names, labels = [], None
    if manifest.actions is not None:
        lpath = root / manifest.actions.labels
        if not lpath.is_file():
            raise InputError("action-label file not found", file=lpath)
        try:
            labels = np.load(lpath, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise InputError(f"cannot read action labels as .npy ({' '.join(str(exc).split())[:160]})", file=lpath,
                             field="actions.labels") from None
        if not isinstance(labels, np.ndarray):
            raise InputError("action labels must be one .npy array (T, A), not an .npz", file=lpath, field="actions.labels")
        check_shape(labels, (frames, len(manifest.actions.names)), file=lpath, field="actions.labels")
        labels = labels.astype(bool)
        names = list(manifest.actions.names)
    _check_unique_names(instances, humans, path)
    _check_follow(manifest, humans, path)
    if house is not None:
        _warn_outside_the_rooms(humans, house.floors, house.walls)
    return Sequence(path, manifest, instances, humans, names, labels)


def _house(spec, root):
    from scenes.importers.front3d import house_scene

    return house_scene(root / spec.front3d, root / spec.models, root / spec.textures, spec.rooms, spec.lamp_intensity)


WALL_TEST_HEIGHT_M = 1.0  # the root's path is tested against the walls at torso height above the floor


def _warn_outside_the_rooms(humans, floors, walls):
    """One warning per person whose root leaves the chosen rooms' floors (a motion captured in
    another room), and one per person whose root's path between two frames passes through a
    wall (doors are openings in 3D-FRONT's walls, so walking through one is not a crossing): it
    is rendered where its file puts it. Both by trimesh's ray cast: down onto the floors, along
    each step at WALL_TEST_HEIGHT_M above the floor against the walls."""
    if not floors:
        return
    floor, wall = _triangle_mesh(floors), _triangle_mesh(walls) if walls else None
    height = float(floor.bounds[0, 2]) + WALL_TEST_HEIGHT_M
    for human in humans:
        transl = np.asarray(human.params.get("transl", np.zeros((1, 3))), np.float64).reshape(-1, 3)
        root = transform_points(human.model_to_world, transl)
        above = np.column_stack([root[:, :2], np.full(len(root), floor.bounds[1, 2] + 1.0)])
        over = floor.ray.intersects_any(above, np.tile([0.0, 0.0, -1.0], (len(root), 1)))
        if not over.all():
            first = int(np.flatnonzero(~over)[0])
            log.warning("%s (%s): the motion leaves the room's floor on %d of %d frames (first: frame %d); it is "
                        "rendered where the file puts it: move it with model_to_world, or draw people with "
                        "variation.people, which are placed on the floor", human.motion_path, human.name,
                        int((~over).sum()), len(over), first)
        crossing = _through_a_wall(root[:, :2], height, wall)
        if crossing.any():
            first = int(np.flatnonzero(crossing)[0])
            log.warning("%s (%s): the motion passes through a wall between %d pair(s) of frames (first: frames %d-%d); "
                        "it is rendered where the file puts it: move it with model_to_world, or draw people with "
                        "variation.people, which are placed inside the walls", human.motion_path, human.name,
                        int(crossing.sum()), first, first + 1)


def _triangle_mesh(triangles_by_room):
    import trimesh

    tris = np.concatenate(list(triangles_by_room.values()))
    return trimesh.Trimesh(tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3), process=False)


def _through_a_wall(xy, height, wall):
    """(T-1,) whether the horizontal step from frame t to t+1 at `height` meets the wall mesh
    within its length."""
    crossing = np.zeros(max(len(xy) - 1, 0), bool)
    if wall is None or len(xy) < 2:
        return crossing
    start = np.column_stack([xy[:-1], np.full(len(xy) - 1, height)])
    step = np.column_stack([xy[1:] - xy[:-1], np.zeros(len(xy) - 1)])
    length = np.linalg.norm(step, axis=1)
    moving = np.flatnonzero(length > 1e-9)
    if len(moving):
        hits, rays, _ = wall.ray.intersects_location(start[moving], step[moving] / length[moving, None],
                                                    multiple_hits=False)
        near = np.linalg.norm(hits - start[moving][rays], axis=1) <= length[moving][rays]
        crossing[moving[rays[near]]] = True
    return crossing


def people_fields(manifest):
    """[(field, HumanSpec)] of the manifest's people: `human`, or `humans[i]`."""
    if manifest.humans:
        return [(f"humans[{i}]", spec) for i, spec in enumerate(manifest.humans)]
    return [("human", manifest.human)] if manifest.human is not None else []


def _model_file(spec, where, root):
    model_path = root / spec.model
    if not model_path.is_file():
        raise InputError("SMPL-X model file not found", file=model_path, field=f"{where}.model")
    return model_path


def _dataset_take(spec, where, manifest, path):
    from scenes.sequence.dataset_takes import take_in_sequence

    if spec.model_to_world is not None:
        _matrix(spec.model_to_world, path, f"{where}.model_to_world")
    return take_in_sequence(spec, where, path.parent, manifest, path, _model_file(spec, where, path.parent))


def _load_human(spec, where, human_id, manifest, path, take=None):
    """One person of the manifest (its `human:` or a `humans:` entry) -> Human; take: its
    dataset take (scenes/sequence/dataset_takes.py) when its motion is a dataset's."""
    root = path.parent
    model_path = _model_file(spec, where, root)
    if take is None and not (root / spec.motion).is_file():
        raise InputError("motion file not found", file=root / spec.motion, field=f"{where}.motion")
    if take is not None:
        params = take.params
    else:
        params = load_motion(root / spec.motion, spec.motion_format, spec.frame_start, manifest.frames,
                             fps=manifest.fps, resample_fps=spec.resample, use_pca=spec.use_pca,
                             betas_given=spec.betas is not None, manifest=path)
    if spec.betas is not None:
        params["betas"] = check_finite(np.asarray(spec.betas, np.float64), file=path, field=f"{where}.betas")
    if take is not None:
        to_world = take.model_to_world
    else:
        to_world = np.eye(4) if spec.model_to_world is None else _matrix(spec.model_to_world, path,
                                                                         f"{where}.model_to_world")
    appearance = {}
    for key in ("texture", "normal_map", "roughness_map", "uv"):
        value = getattr(spec, key)
        if value is not None:
            if not (root / value).is_file():
                raise InputError("file not found", file=root / value, field=f"{where}.{key}")
            appearance[key] = root / value
    if appearance and "texture" not in appearance:
        raise InputError("normal_map, roughness_map and uv describe a texture: give a texture too",
                         file=path, field=f"{where}.texture")
    character = None
    if spec.character is not None:
        if not (root / spec.character.file).is_file():
            raise InputError("character file not found", file=root / spec.character.file, field=f"{where}.character")
        character = {**spec.character.model_dump(), "file": root / spec.character.file}
    use_pca, flat_hand_mean = (take.take.use_pca, take.take.flat_hand_mean) if take is not None else \
        (spec.use_pca, spec.flat_hand_mean)
    return Human(human_id, spec.name, model_path, params, use_pca, flat_hand_mean, to_world, appearance,
                 character, gender=spec.gender, field=where, motion_path=root / spec.motion,
                 v_template=take.take.v_template if take is not None else _template(spec, where, root),
                 dataset=None if take is None else {"dataset": take.take.dataset, "take": take.take.name,
                                                    **take.take.notes,
                                                    **({"template": str(take.take.v_template_path)}
                                                       if take.take.v_template_path is not None else {})})


def _template(spec, where, root):
    """`human.template`: a mesh whose vertices are this person's own rest shape (GRAB's vtemp)."""
    if spec.template is None:
        return None
    from scenes.importers.hsi_datasets.take import mesh_vertices

    return mesh_vertices(root / spec.template, f"{where}.template")


def _check_follow(manifest, humans, path):
    follow = manifest.camera.follow if manifest.camera is not None else None
    if follow is not None and follow not in [h.name for h in humans]:
        known = ", ".join(h.name for h in humans) or "nobody: the sequence has no human"
        raise InputError(f"follows '{follow}', who is not in the sequence (people: {known})", file=path,
                         field="camera.follow")


def _joint_values(jpath):
    """{joint: (T,)} from an .npz with one 1-D array per actuated joint."""
    try:
        data = np.load(jpath, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"cannot read joint values ({' '.join(str(exc).split())[:160]})", file=jpath) from None
    if isinstance(data, np.ndarray):
        raise InputError("joint values must be an .npz with one (T,) array per joint, not a plain .npy", file=jpath)
    out = {}
    with data:
        for k in data.files:
            values = np.asarray(data[k])
            if values.ndim != 1 or values.dtype.kind not in "fiu":
                raise InputError(f"has shape {values.shape} ({values.dtype}), expected (T,) numbers", file=jpath, field=k)
            out[k] = values.astype(np.float64)
    return out


def _area_light_instance(inst_id, index, light, path):
    """An area light as a static instance of class `light`: a downward-facing rectangle, so depth,
    ids, export and contact see the same geometry the path tracer emits from."""
    where = f"lights[{index}]"
    if light.center is None:
        raise InputError("an area light needs `center`", file=path, field=f"{where}.center")
    w, d = light.size or (1.0, 1.0)
    if not (w > 0 and d > 0):
        raise InputError(f"area light size must be positive, got {light.size}", file=path, field=f"{where}.size")
    vertices = np.array([[-w / 2, -d / 2, 0], [w / 2, -d / 2, 0], [w / 2, d / 2, 0], [-w / 2, d / 2, 0]])
    faces = np.array([[0, 2, 1], [0, 3, 2]])  # wound so the geometric normal points down (-z)
    world = np.eye(4)
    world[:3, 3] = light.center
    rgb = tuple(float(c) for c in np.broadcast_to(np.asarray(light.radiance, np.float64), 3))
    part = MeshPart(f"light_{index}", vertices, faces)
    part.material.base_color = (0.8, 0.8, 0.8)
    part.material.given = True
    return Instance(inst_id, f"light_{index}", "light", "static", [part], world, np.eye(4)[None], emission=rgb)


def _apply_material(parts, spec, root):
    if spec is None:
        return
    from PIL import Image

    for part in parts:
        if spec.base_color is not None:
            part.material.base_color = tuple(spec.base_color)
            part.material.given = True
        if spec.roughness is not None:
            part.material.roughness = spec.roughness
        if spec.metallic is not None:
            part.material.metallic = spec.metallic
        if spec.texture is not None:
            part.material.texture = _read_texture(root / spec.texture)
            part.material.given = True
            ensure_uv(part)


def _read_texture(path):
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise InputError("texture not found", file=path)
    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"cannot read texture image ({type(exc).__name__}: {exc})", file=path) from None


def _check_lights(manifest, path):
    for i, light in enumerate(manifest.lights):
        where = f"lights[{i}]"
        if light.type == "point" and light.center is None:
            raise InputError("a point light needs `center`", file=path, field=f"{where}.center")
        if light.type == "envmap":
            if not light.filename:
                raise InputError("an envmap light needs `filename`", file=path, field=f"{where}.filename")
            env = path.parent / light.filename
            if not env.is_file():
                raise InputError("environment map not found", file=env, field=f"{where}.filename")


def _check_unique_people_names(manifest, path):
    _unique([(spec.name, f"{where}.name") for where, spec in people_fields(manifest)], path)


def _check_unique_names(instances, humans, path):
    _unique([(i.name, "name") for i in instances] + [(h.name, f"{h.field}.name") for h in humans], path)


def _unique(names, path):
    """[(name, field)]: one line naming the field of the first name used twice."""
    seen = set()
    for name, where in names:
        if name in seen:
            raise InputError(f"instance name '{name}' is used twice", file=path, field=where)
        seen.add(name)


def absolute_paths(manifest, root):
    """A manifest dict (as read from YAML) with every file path made absolute against root, so
    that it can be written elsewhere (augment, tests)."""
    root = Path(root)
    def fix(d, key):
        if isinstance(d.get(key), str) and not Path(d[key]).is_absolute():
            d[key] = str((root / d[key]).resolve())

    for section in ("static", "rigid", "articulated"):
        for entry in manifest.get(section, []):
            for key in ("mesh", "poses", "urdf", "joints", "base_pose"):
                fix(entry, key)
            if isinstance(entry.get("material"), dict):
                fix(entry["material"], "texture")
    for person in ([manifest["human"]] if manifest.get("human") else []) + list(manifest.get("humans") or []):
        for key in ("model", "motion", "texture", "normal_map", "roughness_map", "uv", "dataset_root",
                    "dataset_scene", "template"):
            fix(person, key)
        if isinstance(person.get("character"), dict):
            fix(person["character"], "file")
        elif isinstance(person.get("character"), str):
            person["character"] = str((root / person["character"]).resolve())
    if manifest.get("actions"):
        fix(manifest["actions"], "labels")
    for light in manifest.get("lights", []):
        fix(light, "filename")
    variation = manifest.get("variation") or {}
    envmaps = (variation.get("lighting") or {}).get("envmaps") or {}
    envmaps["files"] = [str((root / f).resolve()) if not Path(f).is_absolute() else f for f in envmaps.get("files", [])]
    for entry in variation.get("materials", []):
        fix(entry, "textures")
    for view in manifest.get("views", []):
        fix(view, "camera")
    if isinstance(manifest.get("scene"), dict):
        for key in ("front3d", "models", "textures"):
            fix(manifest["scene"], key)
    scenes = variation.get("scenes")
    if isinstance(scenes, dict):
        for key in ("models", "textures"):
            fix(scenes, key)
        scenes["houses"] = [str((root / f).resolve()) if not Path(f).is_absolute() else f
                            for f in scenes.get("houses", [])]
