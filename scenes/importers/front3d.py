"""A 3D-FRONT house (its JSON, 3D-FUTURE furniture and 3D-FRONT textures, as downloaded) -> the
project's static instances and lights, for the manifest's `scene:` block.

* The house is Y up; it is turned to the z-up world by one proper rotation, (x, y, z) ->
  (x, -z, y) (conventions.Y_UP_TO_Z_UP), never by swapping y and z, which mirrors it.
* Furniture: v = C (pos + R(q) (scale * v_model)), q = [x, y, z, w] (w last), C that turn. A
  model is read once per process while its file is unchanged and its parts are shared by every
  piece that references it. `valid: false`, missing and unreadable models are skipped with one
  warning (the count and the first jids). MTL emission (Ke) and transmission (Tf) have no
  meaning here (the project's materials have neither); `texture.png` is the base colour.
* Architecture (`mesh[]`, house coordinates): one instance per room and kind (floor, ceiling,
  wall, door, window, other: front3d_classes), one part per material (colour /255 as sRGB,
  texture with its UVTransform's 2x2 block).
* Light: each lamp (class `light`) gets a point light beside it (below a hanging lamp, above a
  standing one, so its own shade does not hide it); a room with no lamp gets one area light
  under its ceiling's centre.
"""
import functools
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from scenes import exact_math
from scenes.conventions import Y_UP_TO_Z_UP
from scenes.errors import InputError
from scenes.io_utils import confined, safe_name
from scenes.sequence.manifest_schema import LAMP_INTENSITY, LightSpec
from scenes.importers.front3d_classes import KIND_CLASS, architecture_kind, furniture_class
from scenes.importers.front3d_house import House, read_house
from scenes.importers.meshes import Material, MeshPart, part_from_trimesh, srgb_to_linear
from scenes.importers.safe_images import decode_image_bytes

log = logging.getLogger(__name__)

MODEL_FILE = "raw_model.obj"
MODEL_TEXTURE = "texture.png"
ROOM_LIGHT_SIZE = (0.8, 0.8)
ROOM_LIGHT_RADIANCE = 12.0  # W m^-2 sr^-1, as the demo's
HANGING_LAMP_M = 1.5        # a lamp whose bottom is higher hangs: its light goes below it
LAMP_LIGHT_GAP_M = 0.15
DEFAULT_CEILING_M = 2.6     # above the floor, for a room whose ceiling is not in the file
SKIPPED_SHOWN = 5


@dataclass
class HousePiece:
    """One static instance-to-be: the manifest's loader numbers it (scenes/sequence/manifest.py)."""
    name: str
    class_name: str
    parts: list
    world: np.ndarray           # (4, 4) world from its parts' space
    attributes: dict            # kept in labels.json: room, kind / category, jid, uid

    @property
    def object_from_part(self):
        return np.stack([p.node_transform for p in self.parts])


@dataclass
class HouseScene:
    """What a house adds to a sequence: its static pieces, lights, and per room its summary
    (hsi-render rooms)."""
    pieces: list                # HousePiece
    lights: list                # LightSpec
    rooms: list                 # [{room, type, ...}]
    floors: dict = field(default_factory=dict)  # room -> (N, 3, 3) floor triangles, world
    walls: dict = field(default_factory=dict)   # room -> (N, 3, 3) wall triangles, world (doors are holes in them)


def room_summaries(house: House) -> list[dict]:
    """Per room: its id, type, floor size (x, y extent in the z-up world, m), floor area (m2) and
    the valid furniture pieces it references (hsi-render rooms)."""
    out = []
    for room in house.rooms:
        floor = [house.meshes[c.ref] for c in room.children
                 if c.ref in house.meshes and architecture_kind(house.meshes[c.ref].type) == "floor"]
        tris = [exact_math.transform_points(Y_UP_TO_Z_UP, m.vertices)[m.faces] for m in floor if len(m.faces)]
        if tris:
            tris = np.concatenate(tris)
            size = np.ptp(tris.reshape(-1, 3)[:, :2], axis=0)
            area = float(np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum() / 2)
        else:
            size, area = np.zeros(2), 0.0
        furniture = sum(1 for c in room.children if c.ref in house.furniture and house.furniture[c.ref].valid)
        out.append({"room": room.instanceid, "type": room.type, "size_m": [round(float(s), 3) for s in size],
                    "floor_area_m2": round(area, 3), "furniture": furniture})
    return out


def child_transform(child):
    """The z-up world from a model (or mesh) of this child: C T(pos) R(q) S(scale)."""
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_quat(child.rot).as_matrix()  # scipy's order is 3D-FRONT's: [x, y, z, w]
    local = np.eye(4)
    local[:3, :3] = rotation * child.scale[None, :]  # R diag(s), term by term
    local[:3, 3] = child.pos
    return exact_math.matmul(Y_UP_TO_Z_UP, local)


def _slug(text):
    return re.sub(r"[^a-z0-9]+", "_", (text or "").lower()).strip("_")[:40] or "furniture"


def _texture_folder(material, house, where):
    """The 3D-FRONT-texture folder of a material: its jid, else the texture URL's last folder."""
    if material.jid is not None:
        return safe_name(material.jid, what="texture id", file=house.path, field=f"{where}.jid")
    parts = [p for p in urlparse(material.texture).path.split("/") if p]
    folder = parts[-2] if len(parts) >= 2 and "." in parts[-1] else (parts[-1] if parts else "")
    return safe_name(folder, what="texture folder", file=house.path, field=f"{where}.texture")


def _read_image(path):
    return decode_image_bytes(path.read_bytes(), "RGB", file=path)


class _Builder:
    def __init__(self, house, models, textures, lamp_intensity):
        self.house, self.models, self.textures = house, Path(models), Path(textures)
        self.lamp_intensity = lamp_intensity
        self.pieces, self.lights, self.floors, self.walls = [], [], {}, {}
        self.skipped = {"not valid": [], "missing": [], "unreadable": [], "unknown reference": []}
        self.missing_textures = set()
        self._textures = {}
        self._names = set()
        self._material_index = {uid: i for i, uid in enumerate(house.materials)}

    def _instance(self, name, cls, parts, world, **attributes):
        base, k = name, 1
        while name in self._names:
            k += 1
            name = f"{base}_{k}"
        self._names.add(name)
        piece = HousePiece(name, cls, parts, world, attributes)
        self.pieces.append(piece)
        return piece

    # -- architecture ------------------------------------------------------------------------
    def _material(self, uid):
        """(Material, uv transform or None) of a material[] uid (none: the class's default colour)."""
        material = self.house.materials.get(uid)
        if material is None:
            return Material(), None
        out = Material(name=material.uid, given=material.color is not None)
        if material.color is not None:
            out.base_color = tuple(float(c) for c in srgb_to_linear(np.asarray(material.color[:3]) / 255.0))
        if material.texture is not None or material.jid is not None:
            where = f"material[{self._material_index[uid]}]"
            folder = _texture_folder(material, self.house, where)
            path = confined(self.textures, folder, MODEL_TEXTURE, what="texture folder", file=self.house.path,
                            field=f"{where}.texture")
            if path.is_file():
                if path not in self._textures:
                    self._textures[path] = _read_image(path)
                out.texture, out.base_color, out.given = self._textures[path], (1.0, 1.0, 1.0), True
            else:
                self.missing_textures.add(folder)
        return out, material.uv_transform

    def architecture(self, room, meshes):
        """One instance per kind of this room's meshes, one part per material."""
        by_kind = {}
        for child, mesh in meshes:
            by_kind.setdefault(architecture_kind(mesh.type), []).append((child, mesh))
        for kind, members in by_kind.items():
            groups = {}
            for child, mesh in members:
                if not len(mesh.faces):
                    continue
                groups.setdefault((mesh.material, mesh.uv is not None), []).append((child, mesh))
            parts, types = [], set()
            for (uid, has_uv), group in groups.items():
                material, uv_transform = self._material(uid)
                vertices, faces, uvs, offset = [], [], [], 0
                for child, mesh in group:
                    types.add(mesh.type)
                    vertices.append(exact_math.transform_points(child_transform(child), mesh.vertices))
                    faces.append(mesh.faces + offset)
                    offset += len(mesh.vertices)
                    if has_uv:
                        uv = mesh.uv if uv_transform is None else \
                            exact_math.transform_points(_uv_affine(uv_transform), np.column_stack(
                                [mesh.uv, np.zeros(len(mesh.uv))]))[:, :2]
                        uvs.append(uv)
                uv = np.concatenate(uvs) if has_uv and material.texture is not None else None
                if material.texture is not None and uv is None:
                    material.texture = None  # a texture needs UVs: the material's colour instead
                    material.base_color = (0.6, 0.6, 0.6) if not material.given else material.base_color
                parts.append(MeshPart(f"{kind}_{uid or 'default'}", np.concatenate(vertices),
                                      np.concatenate(faces).astype(np.int64), uv, material))
            if not parts:
                continue
            inst = self._instance(f"{room.instanceid}_{kind}", KIND_CLASS[kind], parts, np.eye(4),
                                  room=room.instanceid, kind=kind, mesh_types=sorted(types))
            if kind in ("floor", "wall"):
                (self.floors if kind == "floor" else self.walls)[room.instanceid] = \
                    np.concatenate([p.vertices[p.faces] for p in inst.parts])

    # -- furniture ---------------------------------------------------------------------------
    def furniture(self, room, child, piece):
        jid = child.replace_jid or piece.jid
        if not piece.valid:
            self.skipped["not valid"].append(jid)
            return
        # each file through confined: a model folder or file linked out of the download is refused
        path, texture = (confined(self.models, jid, name, what="jid", file=self.house.path, field=f"{piece.where}.jid")
                         for name in (MODEL_FILE, MODEL_TEXTURE))
        if not path.is_file():
            self.skipped["missing"].append(jid)
            return
        stat = path.stat()
        tstat = texture.stat() if texture.is_file() else None
        try:
            parts = _model_parts(str(path), stat.st_mtime_ns, stat.st_size,
                                 None if tstat is None else (tstat.st_mtime_ns, tstat.st_size))
        except InputError as exc:
            log.info("%s", exc)
            self.skipped["unreadable"].append(jid)
            return
        cls, world = furniture_class(piece.category), child_transform(child)
        self._instance(f"{room.instanceid}_{_slug(piece.category)}", cls, parts, world,
                       room=room.instanceid, category=piece.category, jid=jid, uid=piece.uid)
        if cls == "light":
            self._lamp_light(parts, world)

    def _lamp_light(self, parts, world):
        corners = np.concatenate([exact_math.transform_points(exact_math.matmul(world, p.node_transform), p.vertices)
                                  for p in parts])
        lo, hi = corners.min(0), corners.max(0)
        centre = (lo + hi) / 2
        z = lo[2] - LAMP_LIGHT_GAP_M if lo[2] > HANGING_LAMP_M else hi[2] + LAMP_LIGHT_GAP_M
        self.lights.append(LightSpec(type="point", center=(float(centre[0]), float(centre[1]), float(z)),
                                     intensity=self.lamp_intensity))

    def room_light(self, room, ceiling_parts):
        """The documented default of a room without a lamp: an area light under its ceiling's centre."""
        floor = self.floors.get(room.instanceid)
        if floor is None:
            return
        points = floor.reshape(-1, 3)
        lo, hi = points.min(0), points.max(0)
        if ceiling_parts:
            ceiling = np.concatenate([p.vertices for p in ceiling_parts])
            inside = np.all((ceiling[:, :2] >= lo[:2]) & (ceiling[:, :2] <= hi[:2]), axis=1)
            top = float(ceiling[inside, 2].min()) if inside.any() else float(hi[2]) + DEFAULT_CEILING_M
        else:
            top = float(hi[2]) + DEFAULT_CEILING_M
        self.lights.append(LightSpec(type="area", center=(float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2),
                                                          top - 0.02), size=ROOM_LIGHT_SIZE,
                                     radiance=ROOM_LIGHT_RADIANCE))

    def warn_skipped(self):
        counts = {why: len(jids) for why, jids in self.skipped.items() if jids}
        if counts:
            jids = [j for why in self.skipped for j in self.skipped[why]]
            log.warning("%s: %d furniture piece(s) skipped (%s): %s", self.house.path, len(jids),
                        ", ".join(f"{n} {why}" for why, n in counts.items()), _first_few(jids))
        if self.missing_textures:
            names = sorted(self.missing_textures)
            log.warning("%s: %d texture(s) not in the textures folder, their colour used instead: %s", self.house.path,
                        len(names), _first_few(names))


def _first_few(names):
    return ", ".join(names[:SKIPPED_SHOWN]) + (" ..." if len(names) > SKIPPED_SHOWN else "")


def _uv_affine(m):
    """The UVTransform's 2x2 block as a 4x4 acting on (u, v, 0): what the toolbox applies."""
    out = np.eye(4)
    out[:2, :2] = m[:2, :2]
    return out


@functools.lru_cache(maxsize=256)
def _model_parts(path, mtime_ns, size, texture_stamp):
    """A 3D-FUTURE model's parts (its own Y-up space), read once per process while its files
    are unchanged: the pieces that reference it share them (never written)."""
    import trimesh

    path = Path(path)
    folder = path.parent
    try:
        # The MTL is read for its colours only: images come from texture.png below, through the
        # size-checked decoder (a resolver that serves nothing else keeps the MTL's paths inside).
        scene = trimesh.load(path, force="scene", process=False, resolver=_MtlOnly(folder))
    except Exception as exc:  # trimesh raises many kinds for corrupt files
        raise InputError(f"cannot read model ({type(exc).__name__}: {exc})", file=path) from None
    texture = _read_image(folder / MODEL_TEXTURE) if texture_stamp is not None else None
    parts = []
    for name, mesh in scene.geometry.items():
        part = part_from_trimesh(name, mesh, path)
        if part is None:
            continue
        uv = getattr(mesh.visual, "uv", None)
        if texture is not None and uv is not None and len(uv) == len(part.vertices):
            part.uv = np.asarray(uv, np.float64)
            part.material = Material(texture=texture, base_color=(1.0, 1.0, 1.0), name=part.material.name, given=True)
        else:
            part.uv, part.material.texture = None, None
        parts.append(part)
    if not parts:
        raise InputError("model holds no triangles", file=path)
    return tuple(parts)


class _MtlOnly:
    """A trimesh resolver that serves the model folder's .mtl files and nothing else."""

    def __init__(self, folder):
        import trimesh

        self._files = trimesh.resolvers.FilePathResolver(folder)

    def get(self, name):
        if not str(name).lower().endswith(".mtl"):
            raise FileNotFoundError(name)
        return self._files.get(name)

    def namespaced(self, namespace):
        return self

    def write(self, name, data):
        raise PermissionError(name)

    def keys(self):
        return []


def house_scene(path, models, textures, rooms=None, lamp_intensity=LAMP_INTENSITY, field_name="scene") -> HouseScene:
    """The instances and lights of a house's rooms (every room when `rooms` is None)."""
    from scenes.io_utils import check_stop

    house = read_house(path)
    for what, folder in (("models", models), ("textures", textures)):
        if not Path(folder).is_dir():
            raise InputError(f"{what} folder not found", file=folder, field=f"{field_name}.{what}")
    chosen = house.rooms if rooms is None else [house.room(r) for r in rooms]
    builder = _Builder(house, models, textures, lamp_intensity)
    for room in chosen:
        check_stop()
        safe_name(room.instanceid, what="room id", file=house.path, field="scene.room.instanceid")
        meshes, lamps_before = [], len(builder.lights)
        for child in room.children:
            if child.ref in house.meshes:
                meshes.append((child, house.meshes[child.ref]))
        builder.architecture(room, meshes)
        for child in room.children:
            if child.ref in house.furniture:
                builder.furniture(room, child, house.furniture[child.ref])
            elif child.ref not in house.meshes:
                builder.skipped["unknown reference"].append(child.ref)
        if len(builder.lights) == lamps_before:
            ceilings = [p for i in builder.pieces if i.attributes.get("room") == room.instanceid
                        and i.class_name == "ceiling" for p in i.parts]
            builder.room_light(room, ceilings)
    builder.warn_skipped()
    if not builder.pieces:
        raise InputError("the chosen rooms hold no geometry", file=house.path, field=f"{field_name}.rooms")
    return HouseScene(builder.pieces, builder.lights, room_summaries(house), builder.floors, builder.walls)
