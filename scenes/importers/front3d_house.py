"""A 3D-FRONT house JSON, as downloaded, read into checked plain data (no geometry is built here).

The file is downloaded data: every list length, index and number is checked, and an error is
one line naming the field and its index (`mesh[12].faces`). Names that later become paths
(jids, texture folders, room ids) are kept as given; scenes/importers/front3d.py makes paths of
them only through the safe-name rule. Units metres, Y up, quaternions [x, y, z, w] (the facts:
the dataset toolbox's `scripts/utils.py`).
"""
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.errors import InputError

MAX_HOUSE_BYTES = 256 * 2 ** 20   # the largest released houses are ~30 MB
MAX_CHILDREN = 100_000            # furniture and mesh references over all rooms (real houses: < 2,000)
MAX_ITEMS = 200_000               # entries of furniture[], mesh[] or material[]


@dataclass
class HouseMesh:
    """One architecture piece (`mesh[]`): house coordinates (Y up), triangles, optional UVs."""
    uid: str
    type: str
    vertices: np.ndarray          # (V, 3) float64
    faces: np.ndarray             # (F, 3) int64
    uv: np.ndarray | None         # (V, 2) or None (missing, or holding nulls)
    material: str | None          # a material[].uid


@dataclass
class HouseMaterial:
    uid: str
    jid: str | None
    texture: str | None           # the URL as given
    color: tuple | None           # RGBA 0-255
    uv_transform: np.ndarray | None  # (3, 3)


@dataclass
class Furniture:
    uid: str
    jid: str
    category: str                 # the given category, else the title's first segment (BlenderProc's rule)
    valid: bool
    where: str                    # its field, for messages


@dataclass
class Child:
    ref: str
    pos: np.ndarray               # (3,)
    rot: np.ndarray               # (4,) [x, y, z, w]
    scale: np.ndarray             # (3,)
    replace_jid: str | None
    where: str


@dataclass
class Room:
    instanceid: str
    type: str
    children: list[Child] = field(default_factory=list)


@dataclass
class House:
    path: Path
    uid: str
    furniture: dict               # uid -> Furniture
    meshes: dict                  # uid -> HouseMesh
    materials: dict               # uid -> HouseMaterial
    rooms: list[Room]

    def room(self, instanceid):
        for room in self.rooms:
            if room.instanceid == instanceid:
                return room
        known = ", ".join(r.instanceid for r in self.rooms[:8]) + (" ..." if len(self.rooms) > 8 else "")
        raise InputError(f"has no room '{instanceid}' (rooms: {known})", file=self.path, field="scene.room")


class _Reader:
    """Typed access to the parsed JSON with one-line errors naming the field."""

    def __init__(self, path):
        self.path = path

    def fail(self, where, message):
        raise InputError(message, file=self.path, field=where)

    def mapping(self, value, where):
        if not isinstance(value, dict):
            self.fail(where, f"must be an object, got {type(value).__name__}")
        return value

    def items(self, value, where, limit=MAX_ITEMS):
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(where, f"must be a list, got {type(value).__name__}")
        if len(value) > limit:
            self.fail(where, f"holds {len(value):,} entries, more than the {limit:,} a house may have")
        return value

    def text(self, value, where, required=True):
        if value is None and not required:
            return None
        if not isinstance(value, str) or (required and not value):
            self.fail(where, f"must be a non-empty string, got {value!r:.60}")
        return value

    def numbers(self, value, where, count=None, multiple=None):
        """A flat list of finite numbers as float64 (its length exactly `count`, or a multiple)."""
        if not isinstance(value, list):
            self.fail(where, f"must be a list of numbers, got {type(value).__name__}")
        if count is not None and len(value) != count:
            self.fail(where, f"has {len(value)} numbers, expected {count}")
        if multiple is not None and len(value) % multiple:
            self.fail(where, f"has {len(value)} numbers, not a multiple of {multiple}")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            bad = next(i for i, v in enumerate(value) if not isinstance(v, (int, float)) or isinstance(v, bool))
            self.fail(f"{where}[{bad}]", f"must be a number, got {value[bad]!r:.40}")
        array = np.asarray(value, np.float64)
        if not np.isfinite(array).all():
            self.fail(f"{where}[{int(np.flatnonzero(~np.isfinite(array))[0])}]", "is NaN or inf")
        return array


def _parse(path):
    path = Path(path)
    if not path.is_file():
        raise InputError("3D-FRONT house file not found" + (" (it is a folder)" if path.is_dir() else ""), file=path)
    size = path.stat().st_size
    if size > MAX_HOUSE_BYTES:
        raise InputError(f"is {size / 2 ** 20:.0f} MiB, more than the {MAX_HOUSE_BYTES // 2 ** 20} MiB a house "
                         f"JSON may be", file=path)
    try:
        return json.loads(path.read_bytes())
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise InputError(f"not a 3D-FRONT house JSON ({type(exc).__name__}: {str(exc)[:120]})", file=path) from None


def _mesh(r, entry, where):
    r.mapping(entry, where)
    uid = r.text(entry.get("uid"), f"{where}.uid")
    xyz = r.numbers(entry.get("xyz"), f"{where}.xyz", multiple=3).reshape(-1, 3)
    faces_raw = entry.get("faces")
    faces = r.numbers(faces_raw, f"{where}.faces", multiple=3)
    if (faces != np.round(faces)).any():
        r.fail(f"{where}.faces", "holds a number that is not a vertex index")
    faces = faces.astype(np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(xyz)):
        bad = int(np.flatnonzero((faces < 0) | (faces >= len(xyz)))[0])
        r.fail(f"{where}.faces[{bad}]", f"index {int(faces.ravel()[bad])} is outside the {len(xyz)} vertices")
    uv = entry.get("uv")
    if isinstance(uv, list) and len(uv) == 2 * len(xyz) and all(v is not None for v in uv):
        uv = r.numbers(uv, f"{where}.uv").reshape(-1, 2)
    elif uv is not None and not isinstance(uv, list):
        r.fail(f"{where}.uv", f"must be a list of numbers, got {type(uv).__name__}")
    else:
        uv = None  # missing, nulls, or a length that is not 2 per vertex: the toolbox drops such UVs too
    kind = entry.get("type")
    material = entry.get("material")
    return HouseMesh(uid, kind if isinstance(kind, str) else "", xyz, faces, uv,
                     material if isinstance(material, str) else None)


def _material(r, entry, where):
    r.mapping(entry, where)
    color = entry.get("color")
    if color is not None:
        color = r.numbers(color, f"{where}.color")
        if len(color) not in (3, 4):
            r.fail(f"{where}.color", f"has {len(color)} numbers, expected RGB or RGBA")
        color = tuple(float(c) for c in np.clip(color, 0, 255))
    transform = entry.get("UVTransform")
    if transform is not None:
        transform = r.numbers(transform, f"{where}.UVTransform", count=9).reshape(3, 3)
    jid = entry.get("jid")
    texture = entry.get("texture")
    return HouseMaterial(r.text(entry.get("uid"), f"{where}.uid"), jid if isinstance(jid, str) and jid else None,
                         texture if isinstance(texture, str) and texture else None, color, transform)


def _furniture(r, entry, where):
    r.mapping(entry, where)
    category = entry.get("category")
    if not isinstance(category, str) or not category:
        title = entry.get("title")
        category = title.split("/")[0] if isinstance(title, str) and title else ""
    return Furniture(r.text(entry.get("uid"), f"{where}.uid"), r.text(entry.get("jid"), f"{where}.jid"), category,
                     entry.get("valid", True) is not False, where)


def _child(r, entry, where):
    r.mapping(entry, where)
    pos = r.numbers(entry.get("pos", [0, 0, 0]), f"{where}.pos", count=3)
    rot = r.numbers(entry.get("rot", [0, 0, 0, 1]), f"{where}.rot", count=4)
    if not np.linalg.norm(rot) > 1e-9:
        r.fail(f"{where}.rot", "is a zero quaternion")
    scale = r.numbers(entry.get("scale", [1, 1, 1]), f"{where}.scale", count=3)
    if not (np.abs(scale) > 1e-9).all():
        r.fail(f"{where}.scale", f"has a zero scale {scale.tolist()}")
    replace = entry.get("replace_jid")
    return Child(r.text(entry.get("ref"), f"{where}.ref"), pos, rot, scale,
                 replace if isinstance(replace, str) and replace else None, where)


def read_house(path) -> House:
    """A 3D-FRONT house JSON -> House, every field it uses checked (InputError naming it)."""
    path = Path(path)
    r = _Reader(path)
    doc = r.mapping(_parse(path), "(top level)")
    scene = r.mapping(doc.get("scene", {}), "scene")
    rooms_raw = r.items(scene.get("room"), "scene.room")
    total = 0
    for i, room in enumerate(rooms_raw):
        children = r.items(r.mapping(room, f"scene.room[{i}]").get("children"), f"scene.room[{i}].children",
                           MAX_CHILDREN)
        total += len(children)
        if total > MAX_CHILDREN:  # before any child is read: a house of a million children is refused at once
            r.fail("scene.room", f"holds more than {MAX_CHILDREN:,} children over its rooms: not a house")
    furniture, meshes, materials = {}, {}, {}
    for i, entry in enumerate(r.items(doc.get("furniture"), "furniture")):
        f = _furniture(r, entry, f"furniture[{i}]")
        furniture[f.uid] = f
    for i, entry in enumerate(r.items(doc.get("mesh"), "mesh")):
        m = _mesh(r, entry, f"mesh[{i}]")
        meshes[m.uid] = m
    for i, entry in enumerate(r.items(doc.get("material"), "material")):
        m = _material(r, entry, f"material[{i}]")
        materials[m.uid] = m
    rooms = []
    for i, room in enumerate(rooms_raw):
        where = f"scene.room[{i}]"
        instanceid = r.text(room.get("instanceid"), f"{where}.instanceid")
        kind = room.get("type")
        children = [_child(r, c, f"{where}.children[{k}]") for k, c in enumerate(room.get("children") or [])]
        rooms.append(Room(instanceid, kind if isinstance(kind, str) else "", children))
    uid = doc.get("uid")
    return House(path, uid if isinstance(uid, str) else path.stem, furniture, meshes, materials, rooms)
