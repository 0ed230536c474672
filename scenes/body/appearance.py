"""Body appearance: the UV layout a texture needs, and a generated clothes-like texture.

The official SMPL-X UV layout is distributed as an OBJ (`smplx_uv.obj`) whose faces list
`v/vt` pairs: texture coordinates are per face corner, with seams. That pairing is what a
texture needs, and trimesh's OBJ loader merges it away (it splits vertices per UV), so the two
record types used here (`vt`, `f`) are read directly.
"""
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import PART_NAMES
from scenes.errors import InputError

# Garment by body part (PART_NAMES order): what the generated texture paints there.
PART_GARMENT = {"head": "skin", "torso": "shirt", "left_upper_arm": "shirt", "right_upper_arm": "shirt",
                "left_forearm": "skin", "right_forearm": "skin", "left_hand": "skin", "right_hand": "skin",
                "left_thigh": "trousers", "right_thigh": "trousers", "left_calf": "trousers",
                "right_calf": "trousers", "left_foot": "shoes", "right_foot": "shoes"}
# Linear RGB. Skin tones span light to dark (approximate Fitzpatrick I-VI albedos); garments are
# common clothing colours.
SKIN_TONES = ((0.80, 0.60, 0.50), (0.70, 0.50, 0.38), (0.58, 0.40, 0.28), (0.45, 0.29, 0.19),
              (0.30, 0.18, 0.11), (0.18, 0.11, 0.07))
SHIRT_COLOURS = ((0.70, 0.08, 0.08), (0.08, 0.20, 0.55), (0.85, 0.85, 0.82), (0.10, 0.35, 0.12),
                 (0.60, 0.45, 0.10), (0.05, 0.05, 0.06))
TROUSER_COLOURS = ((0.05, 0.07, 0.18), (0.22, 0.20, 0.17), (0.04, 0.04, 0.04), (0.35, 0.28, 0.18))
SHOE_COLOURS = ((0.03, 0.03, 0.03), (0.60, 0.58, 0.55), (0.25, 0.12, 0.05))


def read_uv_obj(path, model_faces):
    """(texcoords (T, 2), texcoord_faces (F, 3)) from an OBJ whose faces match the model's."""
    path = Path(path)
    if not path.is_file():
        raise InputError("UV layout file not found", file=path, field="human.uv")
    texcoords, vertex_faces, uv_faces = [], [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, 1):
            if line.startswith("vt "):
                texcoords.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                corners = line.split()[1:]
                if len(corners) != 3 or any("/" not in c or not c.split("/")[1] for c in corners):
                    raise InputError(f"line {number}: faces must be triangles with v/vt indices", file=path,
                                     field="human.uv")
                vertex_faces.append([int(c.split("/")[0]) - 1 for c in corners])
                uv_faces.append([int(c.split("/")[1]) - 1 for c in corners])
    vertex_faces, uv_faces = np.array(vertex_faces, np.int64), np.array(uv_faces, np.int64)
    if len(vertex_faces) != len(model_faces):
        raise InputError(f"the UV layout has {len(vertex_faces)} faces, the body model {len(model_faces)}: "
                         "not this model's layout", file=path, field="human.uv")
    mismatch = np.flatnonzero((vertex_faces != model_faces).any(axis=1))
    if len(mismatch):
        raise InputError(f"face {mismatch[0]} of the UV layout uses other vertices than the model's", file=path,
                         field="human.uv")
    texcoords = np.array(texcoords, np.float32)
    if len(texcoords) == 0 or uv_faces.max() >= len(texcoords) or uv_faces.min() < 0:
        raise InputError("texture-coordinate index out of range", file=path, field="human.uv")
    return texcoords, uv_faces.astype(np.int32)


def split_at_seams(faces, texcoord_faces):
    """A mesh with one vertex per (vertex, texcoord) pair, as renderers need: -> vertex_index
    (R,) into the model's vertices, texcoord_index (R,), faces (F, 3) into the R vertices."""
    pairs = np.stack([faces.ravel(), texcoord_faces.ravel()], 1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return unique[:, 0], unique[:, 1], inverse.reshape(faces.shape).astype(np.uint32)


def palette_draw(seed):
    """Colours of skin, shirt, trousers and shoes drawn from `seed`."""
    rng = np.random.default_rng(int(seed))
    pick = lambda table: table[int(rng.integers(len(table)))]  # noqa: E731
    return {"skin": pick(SKIN_TONES), "shirt": pick(SHIRT_COLOURS), "trousers": pick(TROUSER_COLOURS),
            "shoes": pick(SHOE_COLOURS)}


def clothes_texture(model, seed=0, size=512):
    """(size, size, 3) uint8 sRGB texture on the model's own UV layout: each face painted with
    its body part's garment colour (a face belongs to the part most of its corners do)."""
    from PIL import Image, ImageDraw

    if model.texcoords is None:
        raise InputError("the body model has no UV layout (vt/ft) to paint a texture on", file=model.path)
    import colour

    colours = palette_draw(seed)
    srgb = {k: tuple(int(round(c * 255)) for c in colour.cctf_encoding(np.array(v), function="sRGB"))
            for k, v in colours.items()}
    corner_part = model.vertex_part[model.faces]  # (F, 3), 1-based
    face_part = np.array([np.bincount(row).argmax() for row in corner_part])
    image = Image.new("RGB", (size, size), srgb["skin"])
    draw = ImageDraw.Draw(image)
    uv = model.texcoords
    for f, part in enumerate(face_part):
        garment = PART_GARMENT[PART_NAMES[part - 1]]
        corners = uv[model.texcoord_faces[f]]
        # texture row 0 is the top (v = 1): the OBJ convention the UVs follow
        draw.polygon([(float(u) * size, (1.0 - float(v)) * size) for u, v in corners], fill=srgb[garment],
                     outline=srgb[garment])  # the outline bleeds a pixel over seams for bilinear lookups
    return np.asarray(image), colours
