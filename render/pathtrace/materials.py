"""Materials -> Mitsuba BSDF dicts (per-class defaults where nothing was given:
scenes/default_materials.py)."""
import hashlib

import numpy as np

from scenes.body.appearance import read_uv_obj, split_at_seams
from scenes.default_materials import effective_material
from scenes.errors import InputError
from scenes.importers.safe_images import decode_image_bytes


def material_key(material, class_name, has_uv):
    """Equal keys give equal BSDFs (what bsdf_for builds from them): parts that share a key and a
    transform can be one mesh with one BSDF. Textures compare by content (PartNet loads the same
    image once per OBJ part)."""
    material, color = effective_material(material, class_name)
    texture = None
    if material.texture is not None and has_uv:
        texture = hashlib.blake2b(np.ascontiguousarray(material.texture[..., :3]).tobytes(), digest_size=16).digest()
    return (texture, tuple(float(c) for c in np.clip(color, 0, 1)), float(material.roughness), float(material.metallic))


def bsdf_for(mi, material, class_name, has_uv):
    """A `principled` BSDF (or `diffuse` for plain matte colours); textures need UVs."""
    material, color = effective_material(material, class_name)
    if material.texture is not None and has_uv:
        base = {"type": "bitmap", "bitmap": mi.Bitmap(np.array(material.texture[..., :3], np.uint8, order="C")),
                "raw": False, "filter_type": "bilinear"}
    else:
        base = {"type": "rgb", "value": [float(c) for c in np.clip(color, 0, 1)]}
    if material.metallic == 0.0 and material.roughness >= 0.95 and base["type"] == "rgb":
        return {"type": "diffuse", "reflectance": base}
    return {"type": "principled", "base_color": base, "roughness": float(material.roughness),
            "metallic": float(material.metallic)}


BODY_ROUGHNESS = 0.55  # skin-like: neither matte nor glossy


def textured_body_bsdf(mi, model, appearance):
    """(BSDF dict, render vertex -> model vertex, faces, uv) for a body with a texture: one
    render vertex per (vertex, texcoord) pair, so the layout's seams survive."""
    from PIL import Image

    if appearance.get("uv") is not None:
        texcoords, texcoord_faces = read_uv_obj(appearance["uv"], model.faces)
    elif model.texcoords is not None:
        texcoords, texcoord_faces = model.texcoords, model.texcoord_faces
    else:
        raise InputError("human.texture needs a UV layout: give human.uv (e.g. SMPL-X's smplx_uv.obj); this "
                         "model file has no vt/ft", file=appearance["texture"], field="human.uv")
    vertex_index, texcoord_index, faces = split_at_seams(model.faces, texcoord_faces)
    uv = texcoords[texcoord_index]
    uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], 1)  # Mitsuba's v runs down the image

    def image(key, mode):
        try:
            return np.array(Image.open(appearance[key]).convert(mode))  # writable: mi.Bitmap refuses read-only arrays
        except OSError as exc:
            raise InputError(f"cannot read the image ({exc})", file=appearance[key], field=f"human.{key}") from None

    albedo = np.ascontiguousarray(image("texture", "RGB"), np.uint8)
    bsdf = {"type": "principled", "base_color": {"type": "bitmap", "bitmap": mi.Bitmap(albedo), "raw": False,
                                                 "filter_type": "bilinear"},
            "roughness": BODY_ROUGHNESS, "specular": 0.35}
    if appearance.get("roughness_map") is not None:
        rough = np.ascontiguousarray(image("roughness_map", "L"), np.float32)[..., None] / 255.0
        bsdf["roughness"] = {"type": "bitmap", "bitmap": mi.Bitmap(rough), "raw": True}
    if appearance.get("normal_map") is not None:
        normal = np.ascontiguousarray(image("normal_map", "RGB"), np.float32) / 255.0
        bsdf = {"type": "normalmap", "normalmap": {"type": "bitmap", "bitmap": mi.Bitmap(normal), "raw": True},
                "bsdf": bsdf}
    return bsdf, vertex_index, faces, uv.astype(np.float32)


def tinted_colors(linear, tint):
    """(..., 3) linear sRGB jittered in CIE LCh(ab) by variation's tint {hue_deg, chroma_scale,
    lightness_scale}: scene materials' jitter_color (scenes/sequence/variation.py), vectorised."""
    import colour

    lch = colour.Lab_to_LCHab(colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(linear, float), apply_cctf_decoding=False)))
    lch = np.stack([lch[..., 0] * tint["lightness_scale"], lch[..., 1] * tint["chroma_scale"],
                    (lch[..., 2] + tint["hue_deg"]) % 360.0], -1)
    return np.clip(colour.XYZ_to_sRGB(colour.Lab_to_XYZ(colour.LCHab_to_Lab(lch)), apply_cctf_encoding=False), 0, 1)


def tinted_image(image, tint):
    """An sRGB-encoded uint8 image with its colours jittered (tinted_colors), texel by texel."""
    import colour

    linear = colour.cctf_decoding(image[..., :3] / 255.0, function="sRGB")
    return np.round(np.clip(colour.cctf_encoding(tinted_colors(linear, tint), function="sRGB"), 0, 1) * 255
                    ).astype(np.uint8)


def _decoded(data, mode, material, what):
    return decode_image_bytes(data, mode, file=material.source,
                              field=f"human.character: {what} texture of material '{material.name}'")


def character_bsdf(mi, material, has_uv, has_colors=False, tint=None, opaque=None):
    """A `principled` BSDF of a character mesh's glTF material: base colour texture (sRGB, times
    its factor) or factor or vertex colours; roughness and metallic from the metallic-roughness
    texture's G and B channels times their factors; the tangent-space normal map; `opaque` (H, W)
    bool: an alpha-tested piece's kept texels (scenes/human_surface.py), the same the ground
    truth casts through."""
    import colour

    if material.texture is not None and has_uv:
        image = _decoded(material.texture, "RGB", material, "base colour")
        factor = np.asarray(material.base_color[:3], np.float64)
        if np.any(factor != 1.0):
            # glTF multiplies the factor in linear: a 256-entry table per channel, never an
            # image-sized float64 copy (an 11k x 11k texture asked for 2.7 GiB)
            levels = colour.cctf_decoding(np.arange(256) / 255.0, function="sRGB")
            tables = [np.round(np.clip(colour.cctf_encoding(levels * f, function="sRGB"), 0, 1) * 255).astype(np.uint8)
                      for f in factor]
            image = np.stack([tables[c][image[..., c]] for c in range(3)], -1)
        if tint is not None:
            image = tinted_image(image, tint)
        base = {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image)), "raw": False,
                "filter_type": "bilinear"}
    elif has_colors:  # glTF: COLOR_0 times the base colour factor (a white factor: the colours)
        base = {"type": "mesh_attribute", "name": "vertex_color"}
    else:
        color = material.base_color[:3] if tint is None else tinted_colors(material.base_color[:3], tint)
        base = {"type": "rgb", "value": [float(c) for c in np.clip(color, 0, 1)]}
    bsdf = {"type": "principled", "base_color": base, "roughness": float(np.clip(material.roughness, 0, 1)),
            "metallic": float(np.clip(material.metallic, 0, 1))}
    if material.metallic_roughness_texture is not None and has_uv:
        channels = _decoded(material.metallic_roughness_texture, "RGB", material, "metallic-roughness")
        for key, channel, factor in (("roughness", 1, material.roughness), ("metallic", 2, material.metallic)):
            values = channels[..., channel:channel + 1].astype(np.float32) * np.float32(factor / 255.0)
            bsdf[key] = {"type": "bitmap", "bitmap": mi.Bitmap(values), "raw": True}
    if material.normal_texture is not None and has_uv:
        normal = np.ascontiguousarray(_decoded(material.normal_texture, "RGB", material, "normal"), np.float32) / 255.0
        bsdf = {"type": "normalmap", "normalmap": {"type": "bitmap", "bitmap": mi.Bitmap(normal), "raw": True},
                "bsdf": bsdf}
    if opaque is not None:  # alpha-tested (hair cards): the texels the ground truth keeps, and no others
        mask = np.ascontiguousarray(opaque[..., None], np.float32)
        bsdf = {"type": "mask", "opacity": {"type": "bitmap", "bitmap": mi.Bitmap(mask), "raw": True,
                                            "filter_type": "nearest"}, "bsdf": bsdf}
    return bsdf
