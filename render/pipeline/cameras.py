"""Every camera of a render: fixed look-at, planned (camera/, TRUMANS B.7), from a camera.json,
with the settings' principal offset; and the views of a multi-view render.

Views (the manifest's `views:`, or `--views FILE.yaml`): `adaptive` (B.7's camera),
`alternative` (the planner's next-best distinct trajectory of rank r, at least
`min_separation_deg` from the better ones at every keyframe), `fixed` (a camera.json: a studio
rig), `stereo` (the right camera of a rectified pair with the view `of`, `baseline` metres along
its +x). A single-view render is one view: `adaptive`, or `fixed` on its --camera file.
"""
from pathlib import Path

import numpy as np
import yaml
from pydantic import TypeAdapter, ValidationError

from camera.pinhole import PinholeCamera, camera_file_resolution, cameras_for_frames, intrinsics_from_fov, look_at
from camera.planner import PlannerConfig, plan_sequence
from scenes.errors import InputError
from scenes.sequence.manifest import field_path
from scenes.sequence.manifest_schema import ViewSpec

from .effects import needs_neighbours, shake_path, with_lens
from .settings import DEFAULT_FOV_X, RenderPlan

SINGLE_VIEW = "main"  # the name of a single-view render's one view (its files lie in the render's folder)


def fixed_camera(assembler, width, height, fov_x=DEFAULT_FOV_X):
    """A look-at camera seeing the whole motion: the fallback and the preview default."""
    if assembler.followed is not None:
        path = assembler.followed.body_joints(range(0, assembler.frames, max(1, assembler.frames // 16)))[:, 0]
        target = path.mean(0)
        target[2] = 1.0
    else:
        pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
        target = (pts.min(0) + pts.max(0)) / 2
    eye = target + np.array([-2.2, -2.2, 0.6])
    return PinholeCamera(intrinsics_from_fov(width, height, fov_x), look_at(eye, target), width, height)


def offset_principal(camera, settings):
    """The camera with the settings' principal offset (pixels) added to its principal point."""
    dx, dy = settings.principal_offset
    if dx == 0 and dy == 0:
        return camera
    K = camera.K.copy()
    K[0, 2] += dx
    K[1, 2] += dy
    return camera.with_K(K)


def planner_config(settings, **planner):
    """The B.7 planner's config for these settings; `planner`: its own fields (keyframe_interval,
    proposals, ...) where a caller sets them (the `camera` command)."""
    return PlannerConfig(width=settings.width, height_px=settings.height, fov_x=settings.fov_x,
                         camera_height=settings.camera_height, radius=settings.camera_radius, **planner)


def plan_cameras(assembler, settings, camera_file=None, frames=None, **planner):
    """({frame: camera}, the planner's result or None): from camera_file, else the adaptive
    planner (camera/; `planner`: PlannerConfig fields to set), else (no human to follow) the
    fixed look-at camera."""
    frames = list(range(assembler.frames)) if frames is None else list(frames)
    if camera_file is not None:
        return cameras_for_frames(camera_file, frames, (settings.width, settings.height)), None
    if assembler.followed is None:
        cam = offset_principal(fixed_camera(assembler, settings.width, settings.height, settings.fov_x), settings)
        return {t: cam for t in frames}, None
    result = plan_sequence(assembler, planner_config(settings, **planner), variant=settings.variant)
    return {t: offset_principal(result.cameras[t], settings) for t in frames}, result


def settings_for_camera_file(settings, camera_file):
    """The plan (render/pipeline/settings.py) with a camera file checked up front: unless a
    resolution was asked for, the render is at the file's size."""
    plan = RenderPlan.of(settings)
    if camera_file is None:
        return plan
    width, height = camera_file_resolution(camera_file)
    if plan.explicit_resolution:
        return plan
    return plan.resolved(width=width, height=height)


def frames_to_plan(settings, frames, frame_count):
    """The frames that need a camera: flow projects into the neighbours' cameras, and motion
    blur's sub-frames lie between them."""
    if not {"flow", "scene_flow"} & set(settings.passes) and not needs_neighbours(settings.camera_effects):
        return list(frames)
    return sorted({u for t in frames for u in (t - 1, t, t + 1) if 0 <= u < frame_count})


def load_views(assembler, settings):
    """[ViewSpec] from --views FILE.yaml or the manifest (empty: a single-view render)."""
    if settings.views is None:
        return list(assembler.sequence.manifest.views)

    path = Path(settings.views)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
        raise InputError(f"cannot read the views file ({type(exc).__name__})", file=path) from None
    try:
        return TypeAdapter(list[ViewSpec]).validate_python(data.get("views", data) if isinstance(data, dict) else data)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise InputError(first["msg"], file=path, field=field_path(first["loc"])) from None


def single_view(camera_file=None):
    """The one view of a single-view render: the planner's, or a --camera file's."""
    if camera_file is None:
        return ViewSpec(name=SINGLE_VIEW)
    return ViewSpec(name=SINGLE_VIEW, type="fixed", camera=str(Path(camera_file).resolve()))


def stereo_partner(camera, baseline):
    """The right camera of a rectified pair: same K and orientation, centre moved by `baseline`
    along the camera's +x."""
    w2c = camera.world_to_camera.copy()
    w2c[0, 3] -= baseline
    return camera.moved(w2c)


def view_cameras(assembler, settings, views, frames):
    """({view name: {frame: camera}}, the planner's result or None) for these views."""
    names = [v.name for v in views]
    if len(set(names)) != len(names):
        raise InputError(f"view names must be unique: {names}", field="views")
    adaptive, plan = _planned(assembler, settings, views, frames)
    cameras = {}
    for v in views:
        if v.type == "adaptive":
            cameras[v.name] = adaptive
        elif v.type == "alternative":
            if plan is None or len(plan.alternatives) < v.rank:
                raise InputError("alternative views need the planner (a sequence with a human)", field="views")
            cameras[v.name] = {t: offset_principal(plan.alternatives[v.rank - 1][t], settings) for t in frames}
        elif v.type == "fixed":
            if v.camera is None:
                raise InputError(f"view '{v.name}': a fixed view needs `camera` (a camera.json)", field="views")
            path = Path(v.camera) if Path(v.camera).is_absolute() else assembler.sequence.path.parent / v.camera
            cameras[v.name] = cameras_for_frames(path, frames, (settings.width, settings.height))
    sequence, effects = assembler.sequence, settings.camera_effects
    for name in list(cameras):  # shake on each path; a stereo partner follows its shaken left camera
        cameras[name] = shake_path(cameras[name], effects, sequence.fps, assembler.frames, settings.seed,
                                   f"{sequence.name}:{name}")
    for v in views:
        if v.type == "stereo":
            if v.of not in cameras:
                raise InputError(f"view '{v.name}': `of` must name a non-stereo view ({', '.join(cameras)})",
                                 field="views")
            cameras[v.name] = {t: stereo_partner(cam, v.baseline) for t, cam in cameras[v.of].items()}
    return {v.name: with_lens(cameras[v.name], effects, assembler) for v in views}, plan


def _planned(assembler, settings, views, frames):
    """The adaptive cameras and the planner's result, planned once for every view that needs
    them (alternatives ask the planner for its next-best trajectories too); (None, None) when
    no view does."""
    if not any(v.type in ("adaptive", "alternative") for v in views):
        return None, None
    alternatives = [v for v in views if v.type == "alternative"]
    if not alternatives or assembler.followed is None:
        return plan_cameras(assembler, settings, frames=frames)
    plan = plan_sequence(assembler, planner_config(settings), variant=settings.variant,
                         alternatives=max(v.rank for v in alternatives),
                         min_separation_deg=max(v.min_separation_deg for v in alternatives))
    return {t: offset_principal(plan.cameras[t], settings) for t in frames}, plan
