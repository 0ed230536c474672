"""Real-camera effects of a sequence: which are on (the manifest's `camera_effects:`, then
`--effects FILE.yaml`, then the CLI flags, then a variation's draw), and what they do to the
cameras: shake on the planned path, OpenCV lens distortion and the thin lens (autofocus per
frame) on every camera, and the camera between frames for motion blur's sub-frames.

Ground truth stays the sharp pinhole's at each frame's instant, through the same distorted
pixel -> ray mapping as the RGB (README, "Camera effects").
"""
import dataclasses

import numpy as np
from pydantic import ValidationError

from camera.lens import Distortion, ThinLens
from camera.pinhole import check_lens
from camera.shake import Shake, shaken
from scenes import exact_math
from scenes.conventions import transform_points
from scenes.errors import InputError
from scenes.sequence.manifest import read_spec_file
from scenes.sequence.manifest_schema import DRAWN_EFFECT_FIELDS, CameraEffectsSpec
from scenes.subframe import screw_interpolate

from ..pathtrace.motion_blur import split_spp, subframe_offsets

LEFT_WRIST, RIGHT_WRIST, PELVIS = 20, 21, 0  # SMPL-X joints autofocus aims at
MIN_FOCUS_M = 0.05
DISTORTION_DRAWN = ("k1", "k2", "p1", "p2", "k3")
APERTURE_FIELDS = ("f_number", "aperture_radius_m")  # one or the other: an override of one drops the other


def load_effects_file(path):
    """--effects FILE.yaml (a camera_effects block, or the file is one) -> CameraEffectsSpec."""
    return read_spec_file(path, CameraEffectsSpec, "camera-effects", key="camera_effects")


def merged(base, override):
    """Effects of `base` with those `override` sets replaced field by field (None: unchanged)."""
    if override is None:
        return base
    out = {} if base is None else base.model_dump()
    for name, spec in override:
        if spec is None:
            continue
        given = spec.model_dump(exclude_unset=True)
        kept = dict(out.get(name) or {})
        if any(k in given for k in APERTURE_FIELDS):
            for k in APERTURE_FIELDS:
                kept.pop(k, None)
        out[name] = {**kept, **given}
    return CameraEffectsSpec.model_validate(out)


def with_draw(effects, drawn):
    """A variation's `camera_effects` draw applied: each drawn value switches its effect on."""
    values = (drawn or {}).get("camera_effects")
    if not values:
        return effects
    out = {} if effects is None else effects.model_dump()
    for key, value in values.items():
        if key in DISTORTION_DRAWN:
            dist = out.get("distortion") or {"model": "opencv", "coeffs": [0.0] * 5}
            coeffs = list(dist["coeffs"]) + [0.0] * (5 - len(dist["coeffs"]))
            coeffs[DISTORTION_DRAWN.index(key)] = value
            out["distortion"] = {**dist, "coeffs": coeffs}
            continue
        effect, field = DRAWN_EFFECT_FIELDS[key]
        kept = {k: v for k, v in (out.get(effect) or {}).items() if not (field in APERTURE_FIELDS and k in APERTURE_FIELDS)}
        out[effect] = {**kept, field: int(round(value)) if field == "jpeg_quality" else value}
    try:
        return CameraEffectsSpec.model_validate(out)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise InputError(f"the drawn camera effects are invalid: {first['msg']}",
                         field="variation.camera_effects." + ".".join(str(x) for x in first["loc"])) from None


def resolve(manifest_effects, effects_file=None, flags=None, drawn=None):
    """The sequence's effects: manifest, then --effects FILE, then CLI flags, then the draw."""
    effects = merged(manifest_effects, load_effects_file(effects_file) if effects_file else None)
    effects = merged(effects, flags)
    effects = with_draw(effects, drawn)
    if effects is not None and not any(spec is not None for _, spec in effects):
        return None
    return effects


def check_for_sequence(effects, fps, spp=None):
    """What the effects ask of this sequence and render, checked before any work: a shake band
    below the frame rate's Nyquist limit (a per-frame path cannot hold faster motion), and an
    spp of at least one sample per motion-blur sub-frame (spp None: --spp auto, raised to it)."""
    if effects is None:
        return
    if effects.shake is not None and effects.shake.band_hz[1] > fps / 2:
        raise InputError(f"the shake band's high end {effects.shake.band_hz[1]:g} Hz is above the Nyquist limit "
                         f"{fps / 2:g} Hz of this {fps:g}-fps sequence", field="camera_effects.shake.band_hz")
    if effects.motion_blur is not None and spp is not None:
        split_spp(spp, effects.motion_blur.samples)  # its refusal, before any work rather than at the first frame


def emitters_apart(effects):
    """Whether the denoised RGB renders directly visible emitters apart (sharp, added after
    denoising): not where motion blur or a thin lens must blur them too."""
    return effects is None or (effects.motion_blur is None and effects.depth_of_field is None)


def needs_neighbours(effects):
    """Motion blur reads the cameras of t - 1 and t + 1 (the camera between frames)."""
    return effects is not None and effects.motion_blur is not None


def shake_path(cameras, effects, fps, frame_count, seed, view_name):
    """A view's {frame: camera} with the shake on (unchanged without it)."""
    if effects is None or effects.shake is None:
        return cameras
    return shaken(cameras, Shake(effects.shake, fps, frame_count, seed, view_name))


def with_lens(cameras, effects, assembler):
    """{frame: camera} with the lens distortion and the thin lens (focused per frame) attached."""
    if effects is None or (effects.distortion is None and effects.depth_of_field is None):
        return cameras
    distortion = None
    if effects.distortion is not None:
        try:
            distortion = Distortion(effects.distortion.model, tuple(effects.distortion.coeffs))
        except ValueError as exc:
            raise InputError(str(exc), field="camera_effects.distortion.coeffs") from None
    dof = effects.depth_of_field
    focus = _focus_distances(cameras, dof, assembler) if dof is not None else {}
    out, checked = {}, set()
    for t, cam in cameras.items():
        lens = ThinLens(aperture_radius(dof, cam), focus[t]) if dof is not None else None
        out[t] = dataclasses.replace(cam, distortion=distortion, lens=lens)
        if out[t].intrinsics_key not in checked:
            check_lens(out[t], field="camera_effects.distortion.coeffs", frame=t)
            checked.add(out[t].intrinsics_key)
    return out


def aperture_radius(dof, camera):
    """Metres: given, or focal length / (2 N), the focal length from fx and the sensor width."""
    if dof.aperture_radius_m is not None:
        return float(dof.aperture_radius_m)
    if dof.f_number is None:
        raise InputError("depth of field needs f_number or aperture_radius_m", field="camera_effects.depth_of_field")
    focal_m = camera.K[0, 0] * dof.sensor_width_mm / 1000.0 / camera.width
    return float(focal_m / (2 * dof.f_number))


def _focus_distances(cameras, dof, assembler):
    """{frame: planar focus distance (m)}: fixed, or the target's camera-z at each frame."""
    frames = sorted(cameras)
    focus = dof.focus
    if focus == "infinity":  # a legitimate focus: distant scenery sharp, the near scene blurred
        return {t: float("inf") for t in frames}
    if not isinstance(focus, str):
        if not focus > 0:
            raise InputError(f"focus distance must be positive, got {focus}", field="camera_effects.depth_of_field.focus")
        return {t: float(focus) for t in frames}
    if focus in ("hand", "body"):
        if assembler.followed is None:
            raise InputError(f"focus: {focus} needs a human in the sequence", field="camera_effects.depth_of_field.focus")
        joints = assembler.followed.body_joints(frames).astype(np.float64)  # the person the camera follows
        targets = {t: joints[i][[LEFT_WRIST, RIGHT_WRIST] if focus == "hand" else [PELVIS]]
                   for i, t in enumerate(frames)}
    elif focus in [p.name for p in assembler.people]:  # a person by name: its pelvis
        joints = assembler.person(focus).body_joints(frames).astype(np.float64)
        targets = {t: joints[i][[PELVIS]] for i, t in enumerate(frames)}
    else:
        try:
            inst = assembler.instance(focus)
        except KeyError:
            known = ", ".join(["hand", "body", *(i.name for i in assembler.instances), *(p.name for p in assembler.people)])
            raise InputError(f"focus '{focus}' is no instance (choose a distance or one of: {known})",
                             field="camera_effects.depth_of_field.focus") from None
        targets = {t: _instance_centre(inst, t)[None] for t in frames}
    out = {}
    for t in frames:
        _, z = cameras[t].project(targets[t])
        z = z[z > MIN_FOCUS_M]
        out[t] = float(z.min()) if len(z) else MIN_FOCUS_M  # hand: the nearer wrist
    return out


def _instance_centre(inst, t):
    pts = np.vstack([transform_points(m, p.vertices) for p, m in zip(inst.parts, inst.part_transforms(t))])
    return (pts.min(0) + pts.max(0)) / 2


def camera_between(cameras, time, fallback=None):
    """The camera at a fractional frame time: the pose screw-interpolated between the frames'
    cameras, K and focus linearly; clamped to the frames there are."""
    known = sorted(cameras) if cameras else []
    if not known:
        return fallback
    time = min(max(time, known[0]), known[-1])
    t0 = int(np.floor(time))
    alpha = time - t0
    if t0 not in cameras:
        return cameras[min(known, key=lambda t: abs(t - time))]
    a = cameras[t0]
    if alpha == 0 or t0 + 1 not in cameras:
        return a
    b = cameras[t0 + 1]
    c2w = screw_interpolate(a.camera_to_world, b.camera_to_world, alpha)
    lens = a.lens if a.lens is None else ThinLens(a.lens.aperture_radius, _between(a.lens.focus_distance,
                                                                                    b.lens.focus_distance, alpha))
    return dataclasses.replace(a, K=(1 - alpha) * a.K + alpha * b.K, world_to_camera=exact_math.inverse_rigid(c2w),
                               lens=lens)


def describe(effects, spp=None):
    """meta.json's `camera_effects`: every effect's parameters, and how motion blur split spp."""
    if effects is None:
        return None
    out = effects.model_dump(exclude_none=True)
    if effects.motion_blur is not None and spp is not None:
        blur = effects.motion_blur
        out["motion_blur"].update(
            subframe_offsets_frames=subframe_offsets(blur.shutter, blur.samples),
            spp_per_subframe=split_spp(spp, blur.samples), subframe_weights="equal (a box shutter)",
            ground_truth="the frame's instant (sharp)")
    if effects.depth_of_field is not None:
        out["depth_of_field"]["ground_truth"] = "pinhole through the lens centre"
    return out


def _between(a, b, alpha):
    """a..b linearly (a focus at infinity stays there: inf - inf is no distance)."""
    return a if a == b else (1 - alpha) * a + alpha * b
