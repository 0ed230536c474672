"""Seeded appearance, lighting and camera variation (the manifest's `variation:` block, or
`--variation FILE.yaml` for a whole batch; schema: manifest_schema.VariationSpec).

Everything is drawn from a generator seeded by (sequence name, --seed) only, in a fixed order,
so a frame can be re-rendered exactly and a batch gets a different, reproducible draw per
sequence. `vary` returns a new Sequence with the draw applied (materials, area-light emission,
lights; the loaded one is left as it was) and the draw itself, JSON-able: the renderer applies
its `camera` part to its settings and records it in meta.json as `variation_drawn`.
"""
import dataclasses
import fnmatch
import zlib
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from scenes.classes import class_id
from scenes.default_materials import effective_material
from scenes.errors import InputError
from scenes.sequence.manifest import load_sequence, read_spec_file
from scenes.sequence.manifest_schema import LAMP_INTENSITY, Front3dSceneSpec, LightSpec, VariationSpec
from scenes.sequence.placement import draw_people, drawn_human

HDR_SUFFIXES = (".exr", ".hdr")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec.709 / sRGB primaries


def load_variation_file(path):
    """--variation FILE.yaml -> VariationSpec (errors name the file and field)."""
    return read_spec_file(path, VariationSpec, "variation")


def _rng(sequence_name, seed):
    return np.random.default_rng([zlib.crc32(sequence_name.encode()), int(seed)])


def _uniform(rng, bounds):
    lo, hi = bounds
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def kelvin_to_rgb(kelvin):
    """Linear sRGB of a black-body-like source (Kang 2002 CCT -> xy), luminance 1."""
    import colour

    xy = colour.temperature.CCT_to_xy_Kang2002(float(kelvin))
    rgb = np.clip(colour.XYZ_to_sRGB(colour.xy_to_XYZ(xy), apply_cctf_encoding=False), 0, None)
    return rgb / float(rgb @ LUMINANCE)


def jitter_color(rgb, hue_deg, chroma_scale, lightness_scale):
    """Linear sRGB -> CIE LCh(ab), shifted/scaled, -> linear sRGB clipped to [0, 1]."""
    import colour

    lch = colour.Lab_to_LCHab(colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(rgb, float), apply_cctf_decoding=False)))
    lch = np.array([lch[0] * lightness_scale, lch[1] * chroma_scale, (lch[2] + hue_deg) % 360.0])
    out = colour.XYZ_to_sRGB(colour.Lab_to_XYZ(colour.LCHab_to_Lab(lch)), apply_cctf_encoding=False)
    return tuple(float(c) for c in np.clip(out, 0.0, 1.0))


def _files(entries, suffixes, root, field):
    found = []
    for entry in entries:
        path = (root / entry) if not Path(entry).is_absolute() else Path(entry)
        if path.is_dir():
            found += sorted(p for p in path.iterdir() if p.suffix.lower() in suffixes)
        elif path.is_file():
            found.append(path)
        else:
            raise InputError("not found", file=path, field=field)
    if not found:
        raise InputError(f"no {'/'.join(suffixes)} file found", field=field)
    return found


def manifest_light_name(index):
    """How a draw names the manifest's lights[index] (area lights go by their instance name)."""
    return f"lights[{index}]"


def draw(spec, sequence, seed, root):
    """The drawn values (JSON-able), in a fixed order: camera, lighting, materials, camera effects."""
    rng = _rng(sequence.manifest.name, seed)
    drawn = {"seed": int(seed), "sequence": sequence.manifest.name}
    if spec.camera is not None:
        drawn["camera"] = _draw_camera(spec.camera, rng)
    if spec.lighting is not None:
        drawn["lighting"] = _draw_lighting(spec.lighting, sequence, rng, root)
    materials = {}
    for k, m in enumerate(spec.materials):
        materials.update(_draw_materials(m, k, sequence, rng, root))
    if materials:
        drawn["materials"] = materials
    if spec.camera_effects is not None:  # last: adding it leaves the other draws as they were
        drawn["camera_effects"] = {name: _uniform(rng, bounds) for name, bounds in spec.camera_effects
                                   if bounds is not None}
    if spec.characters is not None:  # after every other draw: adding it leaves theirs as they were
        drawn["character"] = _draw_character(spec.characters, sequence, rng, root)
    if spec.people is not None:  # last of all, for the same reason
        drawn["people"] = draw_people(spec.people, sequence, rng, root)
    return drawn


def _draw_character(c, sequence, rng, root):
    """The first person's character (extra people draw theirs from variation.people.characters)."""
    if not sequence.humans:
        raise InputError("variation.characters needs a human in the sequence", field="variation.characters")
    files = [root / f for f in c.files]
    for i, path in enumerate(files):
        if not path.is_file():
            raise InputError("character file not found", file=path, field=f"variation.characters.files[{i}]")
    chosen = files[int(rng.integers(len(files)))]
    return {"file": str(chosen), "fit": c.fit, "tint": {"hue_deg": _uniform(rng, c.hue_deg),
                                                        "chroma_scale": _uniform(rng, c.chroma_scale),
                                                        "lightness_scale": _uniform(rng, c.lightness_scale)}}


def _draw_camera(c, rng):
    cam = {}
    if c.resolutions:
        cam["resolution"] = [int(x) for x in c.resolutions[int(rng.integers(len(c.resolutions)))]]
    if c.focal_mm is not None:
        focal = _uniform(rng, c.focal_mm)
        cam.update(focal_mm=focal, sensor_width_mm=c.sensor_width_mm,
                   fov_x_deg=float(np.degrees(2 * np.arctan(c.sensor_width_mm / (2 * focal)))))
    elif c.fov_deg is not None:
        cam["fov_x_deg"] = _uniform(rng, c.fov_deg)
    if c.principal_jitter_px > 0:
        cam["principal_offset_px"] = [float(v) for v in rng.uniform(-c.principal_jitter_px, c.principal_jitter_px, 2)]
    if c.height is not None:
        cam["height_m"] = _uniform(rng, c.height)
    if c.radius is not None:
        cam["radius_m"] = _uniform(rng, c.radius)
    return cam


def _draw_lighting(lighting, sequence, rng, root):
    out = {}
    if lighting.envmaps is not None:
        e = lighting.envmaps
        files = _files(e.files, HDR_SUFFIXES, root, "variation.lighting.envmaps.files")
        use = bool(rng.random() < e.probability)
        pick = files[int(rng.integers(len(files)))]
        rotation, strength = _uniform(rng, e.rotation_deg), _uniform(rng, e.strength)
        out["envmap"] = {"file": str(pick), "rotation_deg": rotation, "strength": strength} if use else None
    if lighting.lights is not None:
        lv = lighting.lights
        lights = []
        emitters = [i.name for i in sequence.instances if i.emission is not None] + \
            [manifest_light_name(k) for k, light in enumerate(sequence.manifest.lights) if light.type != "area"]
        for name in emitters:
            on = bool(rng.random() < lv.on_probability)
            scale = _uniform(rng, lv.intensity_scale)
            kelvin = _uniform(rng, lv.kelvin) if lv.kelvin is not None else None
            tint = kelvin_to_rgb(kelvin).tolist() if kelvin is not None else [1.0, 1.0, 1.0]
            lights.append({"light": name, "on": on, "scale": scale, "kelvin": kelvin, "tint": tint})
        out["lights"] = lights
    return out


def _draw_materials(m, k, sequence, rng, root):
    """{instance name: drawn material changes} of the spec's k-th materials entry."""
    for cls in m.classes:
        class_id(cls, field=f"variation.materials[{k}].classes")
    known = {i.name for i in sequence.instances}
    for name in m.instances:
        if name not in known:
            raise InputError(f"no instance named '{name}'", field=f"variation.materials[{k}].instances")
    textures = _files([m.textures], IMAGE_SUFFIXES, root, f"variation.materials[{k}].textures") if m.textures else []
    out = {}
    for inst in sequence.instances:
        if inst.emission is not None or (m.classes or m.instances) and not (
                inst.class_name in m.classes or inst.name in m.instances):
            continue
        hue, chroma, light = (_uniform(rng, m.hue_deg), _uniform(rng, m.chroma_scale),
                              _uniform(rng, m.lightness_scale))
        entry = {"hue_deg": hue, "chroma_scale": chroma, "lightness_scale": light}
        if m.roughness is not None:
            entry["roughness"] = _uniform(rng, m.roughness)
        if m.metallic is not None:
            entry["metallic"] = _uniform(rng, m.metallic)
        if textures:
            entry["texture"] = str(textures[int(rng.integers(len(textures)))])
        out[inst.name] = entry
    return out


def vary(sequence, spec, seed):
    """-> (a new Sequence with the draw applied, the draw); (sequence, None) without a spec.
    Files the spec names are found beside the sequence's manifest."""
    if spec is None:
        return sequence, None
    scene = None
    if spec.scenes is not None:  # first: the other draws are of the room drawn
        scene = draw_scene(spec.scenes, sequence.manifest.name, seed, sequence.path.parent)
        sequence = load_sequence(sequence.path, scene=scene_spec(scene))
    drawn = draw(spec, sequence, seed, sequence.path.parent)
    if scene is not None:
        drawn["scene"] = scene
    return apply(sequence, drawn), drawn


def draw_scene(spec, sequence_name, seed, root):
    """{front3d, room, models, textures, lamp_intensity}: a house of `spec.houses`, then one of
    its rooms that matches `spec.rooms` and has a floor. Its own generator: adding `scenes` to a
    variation leaves every other draw's values as they were."""
    from scenes.importers.front3d import room_summaries
    from scenes.importers.front3d_house import read_house

    rng = _rng(sequence_name + "/scenes", seed)
    houses = _files(spec.houses, (".json",), root, "variation.scenes.houses")
    house_path = houses[int(rng.integers(len(houses)))]
    rooms = [r for r in room_summaries(read_house(house_path)) if r["floor_area_m2"] > 0 and
             (not spec.rooms or any(fnmatch.fnmatch(name.lower(), pattern.lower()) for pattern in spec.rooms
                                    for name in (r["room"], r["type"])))]
    if not rooms:
        raise InputError(f"no room with a floor matches {spec.rooms or 'any room'}", file=house_path,
                         field="variation.scenes.rooms")
    room = rooms[int(rng.integers(len(rooms)))]
    return {"front3d": str(house_path), "room": room["room"], "models": str(root / spec.models),
            "textures": str(root / spec.textures), "lamp_intensity": float(spec.lamp_intensity)}


def scene_spec(drawn_scene):
    """A draw's (or a render's meta.json's) `scene` as the manifest block it stands for."""
    try:
        return Front3dSceneSpec(front3d=drawn_scene["front3d"], models=drawn_scene["models"],
                                textures=drawn_scene["textures"], rooms=[drawn_scene["room"]],
                                lamp_intensity=drawn_scene.get("lamp_intensity", LAMP_INTENSITY))
    except (KeyError, TypeError, ValidationError) as exc:
        raise InputError(f"is not a drawn scene ({type(exc).__name__})", field="variation_drawn.scene") from None


def apply(sequence, drawn):
    """A new Sequence: materials, area-light emission and lights as drawn (the given one is
    left unchanged; its parts' geometry is shared)."""
    gains = {d["light"]: (d["scale"] * np.asarray(d["tint"]) if d["on"] else np.zeros(3))
             for d in drawn.get("lighting", {}).get("lights", [])}
    instances = [_varied_instance(inst, drawn.get("materials", {}).get(inst.name), gains.get(inst.name))
                 for inst in sequence.instances]
    manifest = sequence.manifest.model_copy(update={"lights": _varied_lights(sequence, drawn, gains)})
    humans = list(sequence.humans)
    if "character" in drawn:  # the drawn character replaces the manifest's (its bones map was the other rig's)
        c = drawn["character"]
        humans[0] = dataclasses.replace(humans[0], character={"file": Path(c["file"]), "skin": None, "bones": None,
                                                              "fit": c["fit"], "tint": c["tint"]})
    humans += drawn_people(sequence, drawn.get("people", []), instances, humans)
    return dataclasses.replace(sequence, instances=instances, manifest=manifest, humans=humans, variation_drawn=drawn)


def drawn_people(sequence, people, instances=None, humans=None):
    """The Humans of a draw's `people` (placement.draw_people's entries), their ids after every
    other instance's: what apply adds, and what a reader of a render adds to its manifest's."""
    instances = sequence.instances if instances is None else instances
    humans = sequence.humans if humans is None else humans
    if not isinstance(people, list) or not all(isinstance(p, dict) for p in people):
        raise InputError("variation_drawn.people must be a list of drawn people", field="variation_drawn.people")
    next_id = max([i.id for i in instances] + [h.id for h in humans], default=0) + 1
    return [drawn_human(entry, sequence, next_id + k) for k, entry in enumerate(people)]


def _varied_instance(inst, entry, gain):
    changes = {}
    if entry is not None:
        from PIL import Image

        texture = np.asarray(Image.open(entry["texture"]).convert("RGB")) if "texture" in entry else None
        parts = []
        for part in inst.parts:
            base, color = effective_material(part.material, inst.class_name)
            material = dataclasses.replace(
                base, base_color=jitter_color(color, entry["hue_deg"], entry["chroma_scale"], entry["lightness_scale"]),
                given=True, roughness=entry.get("roughness", base.roughness),
                metallic=entry.get("metallic", base.metallic),
                texture=texture if texture is not None and part.uv is not None else base.texture)
            parts.append(dataclasses.replace(part, material=material))
        changes["parts"] = parts
    if gain is not None and inst.emission is not None:
        changes["emission"] = tuple(float(c) for c in np.asarray(inst.emission) * gain)
    return dataclasses.replace(inst, **changes) if changes else inst


def _varied_lights(sequence, drawn, gains):
    """The manifest's lights with their drawn gains; a drawn environment map replaces its
    constant and envmap lights (first, as the emitter the scene lists first)."""
    envmap = drawn.get("lighting", {}).get("envmap")
    lights = []
    if envmap is not None:
        lights.append(LightSpec(type="envmap", filename=str(Path(envmap["file"]).resolve()),
                                radiance=float(envmap["strength"]),
                                rotation_deg=float(envmap["rotation_deg"])))
    for i, light in enumerate(sequence.manifest.lights):
        if envmap is not None and light.type in ("constant", "envmap"):
            continue
        gain = gains.get(manifest_light_name(i))
        if gain is None or light.type == "area":  # area lights are varied as instances
            lights.append(light)
            continue
        update = {"radiance": (np.asarray(light.radiance, float) * np.ones(3) * gain).tolist(),
                  "intensity": (np.asarray(light.intensity, float) * np.ones(3) * gain).tolist()}
        if light.type == "envmap":
            update["radiance"] = float(light.radiance if isinstance(light.radiance, (int, float)) else 1.0) * \
                float(gain.mean())
        lights.append(light.model_copy(update=update))
    return lights
