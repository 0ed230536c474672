"""The camera-effect flags of the rendering commands, and the CameraEffectsSpec they make
(over the manifest's `camera_effects:` and an --effects file: render/pipeline/effects.py)."""
import argparse
import re

from camera.lens import parse_distortion
from scenes.errors import InputError

from . import values as v

# CameraEffectsSpec's (effect, field) -> the flag that sets it, for error lines
FLAG_OF_FIELD = {("motion_blur", "shutter"): "--shutter", ("motion_blur", "samples"): "--shutter-samples",
                 ("depth_of_field", "f_number"): "--f-number", ("depth_of_field", "aperture_radius_m"): "--aperture-radius",
                 ("depth_of_field", "focus"): "--focus", ("distortion", "model"): "--distortion",
                 ("distortion", "coeffs"): "--distortion", ("sensor", "iso"): "--iso",
                 ("sensor", "jpeg_quality"): "--jpeg-quality", ("shake", "rotation_deg"): "--shake",
                 ("shake", "translation_cm"): "--shake", ("shake", "band_hz"): "--shake-band"}
# Flags whose value may start with '-' (a negative coefficient or amplitude), which argparse
# would take for an option: joined as --flag=VALUE before parsing (joined_values).
SIGNED_VALUE_FLAGS = ("--distortion", "--shake", "--shake-band", "--focus")


def joined_values(argv):
    """argv with `--shake -0.3,0.5` written `--shake=-0.3,0.5` (what argparse reads as a value)."""
    out, rest = [], list(argv)
    while rest:
        arg = rest.pop(0)
        if arg in SIGNED_VALUE_FLAGS and rest and re.match(r"-[\d.]", rest[0]):
            arg = f"{arg}={rest.pop(0)}"
        out.append(arg)
    return out


def _distortion(text):
    """--distortion's type: parse_distortion's reason kept in argparse's one line."""
    try:
        return parse_distortion(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None


_distortion.__name__ = "distortion"


def add_effect_options(p):
    g = p.add_argument_group("camera effects (each off unless asked for; README 'Camera effects')")
    g.add_argument("--effects", type=v.existing_path, default=None, metavar="FILE.yaml",
                   help="a camera_effects block (motion_blur, depth_of_field, distortion, sensor, shake) over the "
                        "manifest's")
    g.add_argument("--shutter", type=v.finite_float(0.0, inclusive=False), default=None, metavar="FRACTION",
                   help="motion blur: the shutter open for this fraction of the frame interval (0.5 = 180 degrees)")
    g.add_argument("--shutter-samples", type=v.int_at_least(3), default=None, metavar="K",
                   help="motion blur: sub-frame times (odd; default 7)")
    g.add_argument("--f-number", type=v.finite_float(0.0, inclusive=False), default=None, metavar="N",
                   help="depth of field: the thin lens's f-number (with a 36 mm sensor width)")
    g.add_argument("--aperture-radius", type=v.finite_float(0.0), default=None, metavar="M",
                   help="depth of field: the aperture radius in metres (instead of --f-number)")
    g.add_argument("--focus", default=None, metavar="M|hand|body|NAME",
                   help="depth of field: a planar focus distance, or autofocus on the hand, the body or an instance")
    g.add_argument("--distortion", type=_distortion, default=None, metavar="MODEL:C1,C2,...",
                   help="OpenCV lens distortion: opencv:k1,k2,p1,p2[,k3[,k4,k5,k6]] or fisheye:k1,k2,k3,k4")
    g.add_argument("--iso", type=v.finite_float(0.0, inclusive=False), default=None,
                   help="the camera image (sensor noise + ISP) at this ISO")
    g.add_argument("--jpeg-quality", type=v.int_at_least(1), default=None, metavar="Q",
                   help="the camera image's JPEG quality (1-100)")
    g.add_argument("--shake", default=None, metavar="DEG,CM",
                   help="hand-held shake: RMS rotation (degrees) and translation (cm) per axis")
    g.add_argument("--shake-band", default=None, metavar="LO,HI", help="the shake's frequency band in Hz")


def effects_from_args(args):
    """A CameraEffectsSpec of what the flags set (None: no flag given)."""
    # deferred: the manifest schema (pydantic) is a tenth of a second `--help` need not pay
    from pydantic import ValidationError

    from scenes.sequence.manifest_schema import CameraEffectsSpec

    out = {}
    if args.shutter is not None or args.shutter_samples is not None:
        out["motion_blur"] = _given(shutter=args.shutter, samples=args.shutter_samples)
    if args.f_number is not None or args.aperture_radius is not None or args.focus is not None:
        out["depth_of_field"] = _given(f_number=args.f_number, aperture_radius_m=args.aperture_radius,
                                       focus=_focus(args.focus))
    if args.distortion is not None:
        out["distortion"] = {"model": args.distortion.model, "coeffs": list(args.distortion.coeffs)}
    if args.iso is not None or args.jpeg_quality is not None:
        out["sensor"] = _given(iso=args.iso, jpeg_quality=args.jpeg_quality)
    if args.shake is not None or args.shake_band is not None:
        deg, cm = _pair(args.shake, "--shake") if args.shake is not None else (None, None)
        out["shake"] = _given(rotation_deg=deg, translation_cm=cm,
                              band_hz=_pair(args.shake_band, "--shake-band") if args.shake_band else None)
    if not out:
        return None
    try:
        return CameraEffectsSpec.model_validate(out)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = tuple(str(x) for x in first["loc"])
        flag = FLAG_OF_FIELD.get(loc[:2], "--" + loc[0].replace("_", "-"))
        raise InputError(first["msg"].removeprefix("Value error, "), field=flag) from None


def _given(**values):
    return {k: val for k, val in values.items() if val is not None}


def _focus(text):
    if text is None:
        return None
    if text.strip().lower() in ("inf", "infinity"):  # focus at infinity, a word in the manifest too
        return "infinity"
    try:
        return float(text)
    except ValueError:
        return text


def _pair(text, flag):
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"expected two numbers A,B, got '{text}'", field=flag) from None
    return a, b
