"""A 3D-FRONT house written from the format's facts (../shared/reference/front3d.md), as the
download lays it out: HOUSE.json, 3D-FUTURE-model/<jid>/raw_model.obj (+ model.mtl,
texture.png), 3D-FRONT-texture/<id>/texture.png. No real house can be had here.

Two rooms side by side (z-up world x in [-2.5, 1.5] and [1.5, 5.5], y in [-2, 1.5], 2.8 m
high), each with floor, ceiling and four walls wound inwards; the bedroom has a door and a
window (UVs, the window's texture missing from the download). Furniture: an L-shaped chiral
chair (textured, quads, a double space in a face line) referenced three times with different
rotations and scales, a wardrobe on the camera ring's path, a pendant lamp, a `valid: false`
piece and a missing model in the bedroom; in the living room a table whose MTL has Ke and Tf, and an unreadable model. Geometry is
made in the z-up world and written in the house's Y-up coordinates, (x, y, z)_house =
(x, z, -y)_world.
"""
import json
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

BEDROOM, LIVING = "MasterBedroom-28057", "LivingRoom-4417"
HEIGHT = 2.8
ROOMS = {BEDROOM: ((-2.5, -2.0), (1.5, 1.5)), LIVING: ((1.62, -2.0), (5.5, 1.5))}  # a 12 cm wall between
FLOOR_UV_TRANSFORM = [2.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 1.0]
CHIRAL = "chiral-L-0001"
WARDROBE = "wardrobe-0007"
WARDROBE_POS = (-1.5, 0.0, -0.9)  # z-up world (-1.5, 0.9): 2 m from where the demo person stands, on B.7's ring
# (house pos, rot [x, y, z, w], scale) of the three chairs: z-up world (-2.0, -0.4), (0.7, 0.9), (1.0, -1.4)
CHAIRS = [
    ([-2.0, 0.0, 0.4], Rotation.from_euler("y", 30, degrees=True).as_quat(), [1.0, 1.0, 1.0]),
    ([0.7, 0.0, -0.9], Rotation.from_euler("y", 200, degrees=True).as_quat(), [1.2, 0.9, 1.1]),
    ([1.0, 0.02, 1.4], (Rotation.from_euler("y", -75, degrees=True) * Rotation.from_euler("x", 4, degrees=True)).as_quat(),
     [0.8, 0.8, 0.8]),
]


def to_house(points):
    p = np.asarray(points, np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def _quad(a, b, c, d):
    """Two triangles a b c, a c d (counter-clockwise seen from the front)."""
    return np.array([a, b, c, d], np.float64), np.array([[0, 1, 2], [0, 2, 3]])


def _room_meshes(room, lo, hi):
    (x0, y0), (x1, y1) = lo, hi
    h = HEIGHT
    meshes = {
        "Floor": _quad([x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]),           # faces +z
        "Ceiling": _quad([x0, y0, h], [x0, y1, h], [x1, y1, h], [x1, y0, h]),          # faces -z
    }
    walls = [  # wound inwards (their fronts face the room)
        _quad([x0, y0, 0], [x0, y1, 0], [x0, y1, h], [x0, y0, h]),   # x = x0, faces +x
        _quad([x1, y1, 0], [x1, y0, 0], [x1, y0, h], [x1, y1, h]),   # x = x1, faces -x
        _quad([x1, y0, 0], [x0, y0, 0], [x0, y0, h], [x1, y0, h]),   # y = y0, faces +y
        _quad([x0, y1, 0], [x1, y1, 0], [x1, y1, h], [x0, y1, h]),   # y = y1, faces -y
    ]
    out = []
    for kind, (v, f) in meshes.items():
        out.append((f"{room}/{kind}", kind, v, f))
    for k, (v, f) in enumerate(walls):
        out.append((f"{room}/wall{k}", "WallInner", v, f))
    if room == BEDROOM:  # a door frame on the shared wall, a window on the far wall, 1 cm inside
        out.append((f"{room}/door", "Door", *_quad([x1 - 0.01, 0.2, 0], [x1 - 0.01, -0.7, 0], [x1 - 0.01, -0.7, 2.0],
                                                   [x1 - 0.01, 0.2, 2.0])))
        out.append((f"{room}/window", "Window", *_quad([-1.0, y1 - 0.01, 1.0], [0.2, y1 - 0.01, 1.0],
                                                       [0.2, y1 - 0.01, 2.0], [-1.0, y1 - 0.01, 2.0])))
    return out


def _uv_of(kind, vertices):
    """Planar UVs (metres) along the surface: x, y on floors and ceilings, along-wall and z on walls."""
    if kind in ("Floor", "Ceiling"):
        return vertices[:, :2].copy()
    along = vertices[:, 0] if np.ptp(vertices[:, 0]) > np.ptp(vertices[:, 1]) else vertices[:, 1]
    return np.stack([along, vertices[:, 2]], 1)


def chiral_model():
    """(vertices (V, 3) Y up, quads (Q, 4) outward, uv (V, 2)): an L-shaped prism, 0.5 x 0.4 m
    footprint in x/z, 0.8 m high, with no mirror symmetry (a long leg along +x, a short one along +z)."""
    outline = np.array([[0, 0], [0.5, 0], [0.5, 0.12], [0.12, 0.12], [0.12, 0.4], [0, 0.4]])  # (x, z)
    n = len(outline)
    bottom = np.column_stack([outline[:, 0], np.zeros(n), outline[:, 1]])
    top = bottom + [0, 0.8, 0]
    vertices = np.vstack([bottom, top]) - [0.25, 0, 0.2]
    quads = [[(k + 1) % n, k, n + k, n + (k + 1) % n] for k in range(n)]  # sides, outward
    uv = np.column_stack([np.linspace(0, 1, 2 * n), np.tile([0.0, 1.0], n)])
    return vertices, quads, uv, outline


def _write_chiral(folder):
    vertices, quads, uv, outline = chiral_model()
    n = len(outline)
    lines = ["# an L-shaped chiral test piece", "mtllib model.mtl", "usemtl wood"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
    for q in quads:
        lines.append("f " + " ".join(f"{i + 1}/{i + 1}" for i in q))
    # caps as triangles fanned over the L (it is not convex: fan from the inner corner 3)
    fan = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]
    for a, b, c in fan:  # counter-clockwise in (x, z) faces -y (x cross z = -y): the bottom as is, the top reversed
        lines.append(f"f {a + 1}/{a + 1}  {b + 1}/{b + 1} {c + 1}/{c + 1}")  # the double space of some releases
        lines.append(f"f {n + c + 1}/{n + c + 1} {n + b + 1}/{n + b + 1} {n + a + 1}/{n + a + 1}")
    (folder / "raw_model.obj").write_text("\n".join(lines) + "\n")
    (folder / "model.mtl").write_text("newmtl wood\nKd 0.8 0.8 0.8\nmap_Kd texture.png\n")
    _png(folder / "texture.png", (150, 90, 40))


def _write_box(folder, size, mtl, base_at_zero=True):
    w, h, d = size
    lo = np.array([-w / 2, 0 if base_at_zero else -h, -d / 2])
    corners = np.array([[x, y, z] for x in (0, w) for y in (0, h) for z in (0, d)]) + lo
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    lines = ["mtllib model.mtl", "usemtl m"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in corners]
    lines += ["f " + " ".join(str(i + 1) for i in q) for q in quads]
    (folder / "raw_model.obj").write_text("\n".join(lines) + "\n")
    (folder / "model.mtl").write_text(mtl)


def _png(path, rgb, size=8):
    path.parent.mkdir(parents=True, exist_ok=True)
    pixels = np.zeros((size, size, 3), np.uint8)
    pixels[:] = rgb
    pixels[::2, ::2] = 255 - np.asarray(rgb)
    Image.fromarray(pixels).save(path)


def write_house(root, *, edit=None):
    """root/HOUSE.json, root/3D-FUTURE-model, root/3D-FRONT-texture -> the house path. edit(doc):
    a change to the JSON before it is written (the fuzz cases)."""
    root = Path(root)
    models, textures = root / "3D-FUTURE-model", root / "3D-FRONT-texture"
    for folder in (models, textures):
        folder.mkdir(parents=True, exist_ok=True)
    _png(textures / "floor-wood-7" / "texture.png", (120, 80, 50))
    _png(textures / "wall-paint-3" / "texture.png", (200, 200, 190))
    (models / CHIRAL).mkdir(exist_ok=True)
    _write_chiral(models / CHIRAL)
    (models / "lamp-0005").mkdir(exist_ok=True)
    _write_box(models / "lamp-0005", (0.4, 0.3, 0.4), "newmtl m\nKd 0.9 0.9 0.8\n")
    (models / "glow-table-0004").mkdir(exist_ok=True)
    _write_box(models / "glow-table-0004", (1.2, 0.75, 0.8),
               "newmtl m\nKd 0.5 0.3 0.1\nKe 1.0 1.0 1.0\nTf 0.2 0.2 0.2\nd 0.3\n")
    (models / WARDROBE).mkdir(exist_ok=True)
    _write_box(models / WARDROBE, (1.0, 2.0, 0.6), "newmtl m\nKd 0.4 0.3 0.2\n")
    (models / "invalid-0002").mkdir(exist_ok=True)
    _write_box(models / "invalid-0002", (0.5, 0.5, 0.5), "newmtl m\nKd 1 0 0\n")
    (models / "corrupt-0006").mkdir(exist_ok=True)
    (models / "corrupt-0006" / "raw_model.obj").write_bytes(b"v 0 0 0\nf 1 2 3\n\x00\xff garbage")

    materials = [
        {"uid": "mat_floor", "jid": "", "texture": "https://3d-front.example/texture/floor-wood-7/texture.png",
         "color": [200, 180, 150, 255], "UVTransform": FLOOR_UV_TRANSFORM, "useColor": False},
        {"uid": "mat_wall", "jid": "wall-paint-3", "texture": "https://3d-front.example/t/x/texture.png",
         "color": [230, 225, 210, 255], "UVTransform": [1, 0, 0, 0, 1, 0, 0, 0, 1]},
        {"uid": "mat_ceiling", "color": [245, 245, 245, 255]},
        {"uid": "mat_window", "texture": "https://3d-front.example/texture/not-downloaded/texture.png",
         "color": [160, 190, 220, 255]},
    ]
    material_of = {"Floor": "mat_floor", "Ceiling": "mat_ceiling", "WallInner": "mat_wall", "Door": "mat_wall",
                   "Window": "mat_window"}
    meshes, rooms = [], []
    for room, (lo, hi) in ROOMS.items():
        children = []
        for uid, kind, vertices, faces in _room_meshes(room, lo, hi):
            entry = {"uid": uid, "type": kind, "xyz": to_house(vertices).ravel().tolist(),
                     "normal": [0.0] * vertices.size, "faces": faces.ravel().tolist(),
                     "material": material_of[kind], "constructid": uid, "instanceid": uid}
            entry["uv"] = _uv_of(kind, vertices).ravel().tolist() if kind != "Ceiling" else [None] * (2 * len(vertices))
            meshes.append(entry)
            children.append({"ref": uid, "instanceid": f"mesh/{len(meshes)}", "pos": [0, 0, 0], "rot": [0, 0, 0, 1],
                             "scale": [1, 1, 1]})
        rooms.append({"type": room.split("-")[0], "instanceid": room, "pos": [0, 0, 0], "rot": [0, 0, 0, 1],
                      "scale": [1, 1, 1], "children": children})
    furniture = [
        {"uid": "1/model", "jid": CHIRAL, "title": "armchair/left-handed", "category": "Armchair", "size": [0.5, 0.8, 0.4],
         "valid": True},
        {"uid": "2/model", "jid": "invalid-0002", "title": "cabinet", "category": "Wardrobe", "valid": False},
        {"uid": "3/model", "jid": "missing-0003", "title": "sofa/three-seat", "valid": True},  # category from the title
        {"uid": "4/model", "jid": "glow-table-0004", "category": "Dining Table", "valid": True},
        {"uid": "5/model", "jid": "lamp-0005", "category": "Pendant Lamp", "valid": True},
        {"uid": "6/model", "jid": "corrupt-0006", "category": "Nightstand", "valid": True},
        {"uid": "7/model", "jid": WARDROBE, "category": "Wardrobe", "valid": True},
    ]
    bedroom, living = rooms[0]["children"], rooms[1]["children"]
    for k, (pos, rot, scale) in enumerate(CHAIRS):
        bedroom.append({"ref": "1/model", "instanceid": f"furniture/{k}", "pos": list(pos),
                        "rot": [float(c) for c in rot], "scale": list(scale)})
    bedroom.append({"ref": "2/model", "instanceid": "furniture/10", "pos": [-2.0, 0, 1.5], "rot": [0, 0, 0, 1],
                    "scale": [1, 1, 1]})
    bedroom.append({"ref": "3/model", "instanceid": "furniture/11", "pos": [0, 0, -1.2], "rot": [0, 0, 0, 1],
                    "scale": [1, 1, 1]})
    bedroom.append({"ref": "5/model", "instanceid": "furniture/12", "pos": [-0.5, 2.3, 0.0], "rot": [0, 0, 0, 1],
                    "scale": [1, 1, 1]})
    bedroom.append({"ref": "7/model", "instanceid": "furniture/15", "pos": list(WARDROBE_POS), "rot": [0, 0, 0, 1],
                    "scale": [1, 1, 1]})
    living.append({"ref": "4/model", "instanceid": "furniture/13", "pos": [3.5, 0, 0], "rot": [0, 0.7071068, 0, 0.7071068],
                   "scale": [1, 1, 1]})
    living.append({"ref": "6/model", "instanceid": "furniture/14", "pos": [5.0, 0, 1.5], "rot": [0, 0, 0, 1],
                   "scale": [1, 1, 1]})
    doc = {"uid": "house-0001", "jobid": "test", "furniture": furniture, "mesh": meshes, "material": materials,
           "lights": [], "extension": {}, "scene": {"uid": "scene", "room": rooms}}
    if edit is not None:
        edit(doc)
    path = root / "house.json"
    path.write_text(json.dumps(doc))
    return path
