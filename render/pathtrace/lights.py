"""The manifest's non-geometric lights as Mitsuba emitter dicts (area lights are instances of
class `light`, built with the geometry). The manifest loader has checked centres and files; a
sequence's variation arrives already applied to its lights (scenes/sequence/variation.py)."""
import numpy as np


def envmap_dict(mi, filename, scale, rotation_deg):
    """Mitsuba's envmap is latitude-longitude with +Y up: turned so that its up is the world's
    +z, then rotated about +z by `rotation_deg`."""
    T = mi.ScalarTransform4f
    return {"type": "envmap", "filename": str(filename), "scale": float(scale),
            "to_world": T().rotate([0, 0, 1], float(rotation_deg)) @ T().rotate([1, 0, 0], 90.0)}


def _rgb(value):
    return (np.asarray(value, float) * np.ones(3)).tolist()


def emitter_dicts(mi, sequence):
    """{key: emitter dict} of the sequence's constant, point and envmap lights; a sequence
    without any light gets a white constant ambient one."""
    lights = sequence.manifest.lights
    if not lights:
        return {"ambient": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
    out = {}
    for i, light in enumerate(lights):
        key = f"light_{i}"
        if light.type == "constant":
            out[key] = {"type": "constant", "radiance": {"type": "rgb", "value": _rgb(light.radiance)}}
        elif light.type == "point":
            out[key] = {"type": "point", "position": list(light.center),
                        "intensity": {"type": "rgb", "value": _rgb(light.intensity)}}
        elif light.type == "envmap":
            scale = float(light.radiance) if isinstance(light.radiance, (int, float)) else 1.0
            out[key] = envmap_dict(mi, sequence.path.parent / light.filename, scale, light.rotation_deg)
    return out
