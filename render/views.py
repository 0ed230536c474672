"""Multi-view rendering: several cameras of one scene build, updated once per frame.

Views (the manifest's `views:`, or `--views FILE.yaml`): `adaptive` (B.7's camera),
`alternative` (the planner's next-best distinct trajectory of rank r, at least
`min_separation_deg` from the better ones at every keyframe), `fixed` (a camera.json: a studio
rig), `stereo` (the right camera of a rectified pair with the view `of`, `baseline` metres along
its +x). Outputs: DIR/views/<view>/ with the usual layout (exr/, rgb/, preview/, camera.json,
labels.json, annotations/keypoints.npz and smplx_camera.npz, instances with the amodal pass);
the scene-level annotations once under DIR/annotations/; DIR/meta.json for the whole render.
"""
import time
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.io_utils import write_json
from scenes.pinhole import PinholeCamera, cameras_for_frames, cameras_json


def load_views(assembler, settings):
    """[ViewSpec] from --views FILE.yaml or the manifest (empty: a single-view render)."""
    if settings.views is None:
        return list(assembler.sequence.manifest.views)
    import yaml
    from pydantic import TypeAdapter, ValidationError

    from scenes.sequence.manifest import field_path
    from scenes.sequence.manifest_schema import ViewSpec

    path = Path(settings.views)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise InputError(f"cannot read the views file ({type(exc).__name__})", file=path) from None
    try:
        return TypeAdapter(list[ViewSpec]).validate_python(data.get("views", data) if isinstance(data, dict) else data)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise InputError(first["msg"], file=path, field=field_path(first["loc"])) from None


def stereo_partner(camera, baseline):
    """The right camera of a rectified pair: same K and orientation, centre moved by `baseline`
    along the camera's +x."""
    w2c = camera.world_to_camera.copy()
    w2c[0, 3] -= baseline
    return PinholeCamera(camera.K, w2c, camera.width, camera.height)


def view_cameras(assembler, settings, views, frames):
    """{view name: {frame: camera}}, and the planner's result (or None)."""
    from .renderer import _offset_principal, plan_cameras

    names = [v.name for v in views]
    if len(set(names)) != len(names):
        raise InputError(f"view names must be unique: {names}", field="views")
    alternatives = [v for v in views if v.type == "alternative"]
    plan = None
    cameras = {}
    if any(v.type in ("adaptive", "alternative") for v in views):
        if alternatives and assembler.sequence.human is not None:
            from camera.planner import PlannerConfig, plan_sequence

            cfg = PlannerConfig(width=settings.width, height_px=settings.height, fov_x=settings.fov_x,
                                camera_height=settings.camera_height, radius=settings.camera_radius)
            plan = plan_sequence(assembler, cfg, variant=settings.variant,
                                 alternatives=max(v.rank for v in alternatives),
                                 min_separation_deg=max(v.min_separation_deg for v in alternatives))
            adaptive = {t: _offset_principal(plan.cameras[t], settings) for t in frames}
        else:
            adaptive, plan = plan_cameras(assembler, settings, frames=frames)
    for v in views:
        if v.type == "adaptive":
            cameras[v.name] = adaptive
        elif v.type == "alternative":
            if plan is None or len(plan.alternatives) < v.rank:
                raise InputError("alternative views need the planner (a sequence with a human)", field="views")
            cameras[v.name] = {t: _offset_principal(plan.alternatives[v.rank - 1][t], settings) for t in frames}
        elif v.type == "fixed":
            if v.camera is None:
                raise InputError(f"view '{v.name}': a fixed view needs `camera` (a camera.json)", field="views")
            path = Path(v.camera) if Path(v.camera).is_absolute() else assembler.sequence.path.parent / v.camera
            cameras[v.name] = cameras_for_frames(path, frames, (settings.width, settings.height))
    for v in views:
        if v.type == "stereo":
            if v.of not in cameras:
                raise InputError(f"view '{v.name}': `of` must name a non-stereo view ({', '.join(cameras)})",
                                 field="views")
            cameras[v.name] = {t: stereo_partner(cam, v.baseline) for t, cam in cameras[v.of].items()}
    return {v.name: cameras[v.name] for v in views}, plan


def render_views(assembler, out_dir, settings, views, frames, drawn=None, annotate=True):
    """Render every view of every frame; returns meta (also DIR/meta.json)."""
    from tqdm import tqdm

    from scenes.io_utils import check_stop

    from . import writers
    from .renderer import FrameRenderer, frames_to_plan, render_meta

    out_dir = Path(out_dir)
    t_plan = time.perf_counter()
    cameras, plan = view_cameras(assembler, settings, views, frames_to_plan(settings, frames, assembler.frames))
    plan_s = time.perf_counter() - t_plan
    names = list(cameras)
    from .renderer import auto_spp

    settings, spp_auto = auto_spp(assembler, settings, cameras[names[0]], frames)
    if plan is not None:
        from camera.outputs import write_plan

        write_plan(out_dir, plan, assembler, plot=True)
    contacts = None
    if assembler.sequence.human is not None and annotate:
        from annotate.export import annotate_sequence, annotate_view

        contacts = annotate_sequence(assembler, out_dir, cameras[names[0]], frames, variant=settings.variant,
                                     progress=settings.progress, camera_level=False)
        for name in names:
            annotate_view(assembler, out_dir / "views" / name, cameras[name], frames, settings.variant)
    renderer = FrameRenderer(assembler, settings)
    labels = assembler.sequence.labels()
    write_json(out_dir / "labels.json", labels)
    for view, name in enumerate(names):
        renderer.set_cameras(cameras[name], view)
        if "depth" in settings.passes:
            writers.write_depth_legend(out_dir / "views" / name / "preview" / "depth_legend.png",
                                       renderer.depth_range[view])
        write_json(out_dir / "views" / name / "labels.json", labels)
        write_json(out_dir / "views" / name / "camera.json", cameras_json({t: cameras[name][t] for t in frames}))
    video = {name: [] for name in names}
    per_view_rgb = {name: [] for name in names}
    bar = tqdm(frames, desc=f"render {assembler.sequence.name} ({len(names)} views)", unit="frame",
               disable=not settings.progress)
    for t in bar:
        check_stop()
        frame_cameras = [cameras[name][t] for name in names]
        for view, name in enumerate(names):
            before = len(renderer.timings.rgb)
            rgb, gt = renderer.render(t, frame_cameras[view], None if contacts is None else contacts[t], view=view,
                                      view_cameras=frame_cameras)
            per_view_rgb[name].append(renderer.timings.rgb[before])
            rgb8 = renderer.write(out_dir / "views" / name, t, rgb, gt, view)
            if rgb8 is not None and settings.video:
                video[name].append(rgb8)
    renderer.flush()
    check_stop()
    if "amodal" in settings.passes:
        from .instances import merge_instance_records

        for name in names:
            merge_instance_records(out_dir / "views" / name)
    for name, frames_u8 in video.items():
        if frames_u8:
            writers.write_mp4(out_dir / "views" / name / "preview.mp4", frames_u8, assembler.sequence.fps)
    timings = {"camera_plan_s": plan_s, **renderer.timings.summary(),
               "rgb_per_view_mean_s": {n: float(np.mean(v)) if v else 0.0 for n, v in per_view_rgb.items()},
               "scene_update_per_frame_mean_s": float(np.sum(renderer.timings.rgb_update) / max(len(frames), 1))}
    meta = render_meta(settings, frames, renderer, timings, drawn, spp_auto, views=[v.model_dump() for v in views],
                       depth_preview_range_m_per_view={name: list(renderer.depth_range[v])
                                                       for v, name in enumerate(names) if v in renderer.depth_range})
    write_json(out_dir / "meta.json", meta)
    for name in names:  # each view folder stands alone (check, export-coco)
        write_json(out_dir / "views" / name / "meta.json", {**meta, "view": name})
    return meta
