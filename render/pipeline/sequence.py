"""Rendering a sequence. One prepare step (variation, every view's cameras, spp, the camera
plan, annotations, labels, depth scale) serves `render`, multi-view renders, `batch` and its
chunks; its frames then render view by view, and meta.json is built by one function."""
import importlib.metadata as md
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from annotate.export import annotate_sequence, annotate_view
from annotate.files import read_contact_labels
from camera.outputs import write_plan
from camera.pinhole import cameras_for_frames, cameras_json
from scenes.assembler import SceneAssembler
from scenes.errors import InputError
from scenes.io_utils import check_stop, write_json
from scenes.sequence.manifest import load_sequence
from scenes.sequence.variation import load_variation_file, vary

from ..output import writers
from ..output.frame_writer import FrameWriter
from ..output.layout import SequenceFiles, view_root
from ..output.records import merge_instance_records
from ..pathtrace.denoise import Denoiser
from ..pathtrace.spp_pilot import choose_spp
from ..truth.depth_range import sequence_depth_range
from .cameras import frames_to_plan, load_views, settings_for_camera_file, single_view, view_cameras
from .character_qc import character_records
from .effects import check_for_sequence as check_effects
from .effects import describe as describe_effects
from .effects import emitters_apart
from .effects import resolve as resolve_effects
from .frame import FrameRenderer
from .frame_loop import render_frames
from .settings import RenderPlan, RenderSettings, film_meta, with_camera_draw

RGB_REPRODUCIBILITY = "ids/depth/normal/contact bit-identical for a seed; RGB up to float-atomics noise"


@dataclass
class PreparedSequence:
    """What every frame of a sequence's render shares, as prepare_sequence left it on disk."""
    assembler: SceneAssembler
    plan: RenderPlan             # the request resolved: camera file, variation's camera draw, effects, spp pilot
    drawn: dict | None           # the variation's draw (meta.json `variation_drawn`)
    spp_auto: dict | None        # the spp pilot's report
    views: list                  # [ViewSpec]; one (SINGLE_VIEW) for a single-view render
    multi_view: bool             # outputs under DIR/views/<view>/ (else in DIR itself)
    cameras: dict                # view name -> {frame: camera} (flow's neighbours included)
    frames: list                 # the frames to render
    plan_s: float = 0.0
    depth_range: dict | None = None  # view name -> (near, far) metres of its depth previews
    planned: bool = False        # the B.7 planner made the first view's cameras (camera_plan.json)
    character: dict | None = None  # meta.json's `character`: the rigged character and its QC

    def root(self, out_dir, view):
        return view_root(out_dir, view, self.multi_view)


def load_varied(source, settings, assembler=None):
    """(assembler, plan, draw): the sequence (a manifest path, or the given assembler's) with
    its variation drawn and applied (--variation FILE, else the manifest's block), and the plan
    (settings: a request or a plan) with the draw's camera and the sequence's camera effects
    resolved. A sequence its caller varied already is taken as it is."""
    settings = RenderPlan.of(settings)
    sequence = assembler.sequence if assembler is not None else load_sequence(source)
    if sequence.variation_drawn is not None:
        drawn = sequence.variation_drawn
        return assembler or SceneAssembler(sequence), _with_effects(with_camera_draw(settings, drawn), sequence, drawn), \
            drawn
    spec = load_variation_file(settings.variation) if settings.variation is not None else sequence.manifest.variation
    varied, drawn = vary(sequence, spec, settings.seed)
    if drawn is None:
        return assembler or SceneAssembler(sequence), _with_effects(settings, sequence, None), None
    models = assembler.body_models if assembler is not None else None  # loaded once
    return SceneAssembler(varied, body_models=models), _with_effects(with_camera_draw(settings, drawn), sequence,
                                                                       drawn), drawn


def _with_effects(plan, sequence, drawn):
    """The plan with the sequence's camera effects resolved (render/pipeline/effects.py): the
    manifest's, then the request's --effects file and flags, then the draw."""
    request = plan.request
    effects = resolve_effects(sequence.manifest.camera_effects, request.effects_file, request.camera_effects, drawn)
    check_effects(effects, sequence.fps, None if plan.target_error is not None else plan.spp)
    return plan.resolved(camera_effects=effects)


def prepare_sequence(source, out_dir, settings, frames=None, camera_file=None, assembler=None, annotate=True,
                     views_allowed=True):
    """Everything before a sequence's frames, written under out_dir; -> (PreparedSequence,
    {frame: (V,) contact ids} or None). source: a manifest path (or None with `assembler`);
    settings: the request (RenderSettings), resolved here into the sequence's RenderPlan."""
    out_dir = Path(out_dir)
    plan = settings_for_camera_file(settings, camera_file)  # checks the file before any work
    assembler, plan, drawn = load_varied(source, plan, assembler)
    frames = _checked_frames(assembler, frames, source)
    views = load_views(assembler, plan)
    if views and not views_allowed:
        raise InputError("multi-view sequences are rendered with `render` (batch renders one view per sequence)",
                         file=source, field="views")
    prepared = PreparedSequence(assembler, plan, drawn, None, views or [single_view(camera_file)],
                                bool(views), {}, frames)
    t_plan = time.perf_counter()
    prepared.cameras, camera_plan = view_cameras(assembler, plan, prepared.views,
                                                 frames_to_plan(plan, frames, assembler.frames))
    prepared.plan_s = time.perf_counter() - t_plan
    prepared.plan, prepared.spp_auto = _auto_spp(assembler, plan, prepared.cameras[prepared.views[0].name], frames)
    prepared.character = character_records(assembler, prepared.cameras[prepared.views[0].name], frames,
                                           prepared.plan.variant)
    if camera_plan is not None:
        write_plan(out_dir, camera_plan, assembler, plot=True)
        prepared.planned = True
    _write_sequence_files(prepared, out_dir)
    contacts = _annotate(prepared, out_dir) if annotate and assembler.people else None
    return prepared, contacts


def _checked_frames(assembler, frames, source):
    frames = list(range(assembler.frames)) if frames is None else list(frames)
    bad = [t for t in frames if not 0 <= t < assembler.frames]
    if bad or not frames:
        raise InputError(f"frames must lie in 0..{assembler.frames - 1}" if frames else "no frames to render",
                         file=source, field="--frames", frame=bad[0] if bad else None)
    return frames


def _auto_spp(assembler, plan, cameras, frames):
    """--spp auto: one pilot on the middle frame picks spp (and the OIDN quality) for the whole
    sequence; -> (plan, the pilot's report or None)."""
    if plan.target_error is None or "rgb" not in plan.passes:
        return plan, None
    middle = frames[len(frames) // 2]
    spp, quality, report = choose_spp(assembler, plan.path_tracing, cameras[middle], middle,
                                      plan.target_error)
    blur = plan.camera_effects.motion_blur if plan.camera_effects is not None else None
    if blur is not None and spp < blur.samples:  # every sub-frame needs a sample
        spp = int(blur.samples)
        report = {**report, "pilot_spp": report["chosen_spp"], "chosen_spp": spp, "raised_for_motion_blur": True}
    return plan.resolved(spp=spp, denoise_quality=quality), report


def _annotate(prepared, out_dir):
    """annotate/'s files: scene-level under out_dir, camera-level per view; the contacts."""
    s, first = prepared.plan, prepared.views[0].name
    contacts = annotate_sequence(prepared.assembler, out_dir, prepared.cameras[first], prepared.frames,
                                 variant=s.variant, progress=s.progress, camera_level=not prepared.multi_view)
    if prepared.multi_view:
        for view in prepared.views:
            annotate_view(prepared.assembler, prepared.root(out_dir, view.name), prepared.cameras[view.name],
                          prepared.frames, s.variant)
    return contacts


def _write_sequence_files(prepared, out_dir):
    """labels.json, and per view camera.json and the depth previews' scale (legend PNG)."""
    labels = prepared.assembler.sequence.labels()
    write_json(SequenceFiles(out_dir).labels_json, labels)
    prepared.depth_range = {}
    for view in prepared.views:
        files = SequenceFiles(prepared.root(out_dir, view.name))
        cameras = prepared.cameras[view.name]
        if prepared.multi_view:
            write_json(files.labels_json, labels)
        content = cameras_json({t: cameras[t] for t in prepared.frames})
        if prepared.plan.camera_effects is not None:  # what made these cameras (and the RGB)
            content["camera_effects"] = describe_effects(prepared.plan.camera_effects, prepared.plan.spp)
        write_json(files.camera_json, content)
        if "depth" in prepared.plan.passes:
            rays = prepared.assembler.ray_scenes(prepared.plan.variant)
            prepared.depth_range[view.name] = sequence_depth_range(rays, cameras)
            writers.write_depth_legend(files.depth_legend, prepared.depth_range[view.name])


def sequence_meta(prepared, timings=None, **extra):
    """meta.json of a render, a batch sequence, or (with `view`) one view of a multi-view render."""
    s = prepared.plan
    first = prepared.views[0].name
    frames = prepared.frames
    sequence = prepared.assembler.sequence
    return {
        "sequence": sequence.name, "split": sequence.manifest.split, "fps": sequence.fps,
        "manifest": str(sequence.path.resolve()),  # exporters that need the geometry load it from here
        "versions": _versions(), "variant": s.variant, "spp": s.spp, "seed": s.seed,
        "max_depth": s.max_depth, "resolution": [s.width, s.height], "film": film_meta(s.rfilter),
        "depth_preview_range_m": list(prepared.depth_range[first]) if prepared.depth_range else None,
        "passes": list(s.passes), "frames": [frames[0], frames[-1]] if frames else [],
        "camera_planned": prepared.planned,  # readers tell a missing camera_plan.json from a fixed camera
        **extra, "timings": timings, "denoise": Denoiser.of(s.path_tracing).describe(emitters_apart(s.camera_effects)),
        "variation_drawn": prepared.drawn, "spp_auto": prepared.spp_auto,
        "camera_effects": describe_effects(s.camera_effects, s.spp),
        "rgb_reproducibility": RGB_REPRODUCIBILITY,
        "character": prepared.character,
        "people": people_record(prepared.assembler),
    }


def people_record(assembler):
    """meta.json `people`: each person's name and instance id, in order, and whom the camera follows."""
    if not assembler.people:
        return None
    return {"names": [p.name for p in assembler.people], "ids": [p.id for p in assembler.people],
            "followed": assembler.followed.name}


def _versions():
    out = {}
    for pkg in ("hsi-render", "mitsuba", "drjit", "numpy", "trimesh"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def reopen_prepared(manifest, seq_dir, settings):
    """A sequence prepare_sequence prepared (a batch's, in another process): the same
    variation, spp and depth scale from its meta.json, its cameras from camera.json, its
    contacts from annotate's contact.npz; -> (PreparedSequence, contacts or None)."""
    files = SequenceFiles(seq_dir)
    assembler, plan, drawn = load_varied(manifest, settings)
    meta = json.loads(files.meta_json.read_text())
    if plan.target_error is not None:  # --spp auto: what the sequence's pilot chose
        chosen = meta["spp_auto"]
        plan = plan.resolved(spp=chosen["chosen_spp"], denoise_quality=chosen["chosen_quality"])
    frames = list(range(assembler.frames))
    view = single_view()
    depth = meta.get("depth_preview_range_m")
    prepared = PreparedSequence(assembler, plan, drawn, meta.get("spp_auto"), [view], False,
                                {view.name: cameras_for_frames(files.camera_json, frames)}, frames,
                                depth_range=None if depth is None else {view.name: tuple(depth)},
                                planned=bool(meta.get("camera_planned")), character=meta.get("character"))
    contacts = read_contact_labels(seq_dir, [p.name for p in assembler.people]) if "contact" in plan.passes else None
    return prepared, contacts


def render_views(prepared, out_dir, contacts=None, frames=None):
    """Render `frames` (default: the prepared ones) of every view, in frame order; -> meta
    (also written as DIR/meta.json, and per view for a multi-view render)."""
    s, names = prepared.plan, [v.name for v in prepared.views]
    frames = prepared.frames if frames is None else list(frames)
    roots = {name: prepared.root(out_dir, name) for name in names}
    renderer = FrameRenderer(prepared.assembler, s)
    writer = FrameWriter(s.output, {roots[n]: r for n, r in (prepared.depth_range or {}).items()},
                         renderer.timings.write)
    for view, name in enumerate(names):
        renderer.set_cameras(prepared.cameras[name], view)
    done = render_frames(prepared, renderer, writer, roots, frames, contacts, keep_video=s.video, progress=s.progress)
    writer.close()
    check_stop()
    for name in names:
        if "amodal" in s.passes:
            merge_instance_records(roots[name])
        if done.video[name]:
            writers.write_mp4(SequenceFiles(roots[name]).video, done.video[name], prepared.assembler.sequence.fps)
    return _write_render_meta(prepared, out_dir, renderer.timings, done.rgb_seconds, len(frames))


def _write_render_meta(prepared, out_dir, timings, per_view_rgb, frame_count):
    summary = {"camera_plan_s": prepared.plan_s, **timings.summary()}
    extra = {}
    if prepared.multi_view:
        summary.update(rgb_per_view_mean_s={n: float(np.mean(v)) if v else 0.0 for n, v in per_view_rgb.items()},
                       scene_update_per_frame_mean_s=float(np.sum(timings.rgb_update) / max(frame_count, 1)))
        extra = {"views": [v.model_dump() for v in prepared.views],
                 "depth_preview_range_m_per_view": {n: list(r) for n, r in (prepared.depth_range or {}).items()}}
    meta = sequence_meta(prepared, summary, **extra)
    write_json(SequenceFiles(out_dir).meta_json, meta)
    if prepared.multi_view:  # each view folder stands alone (check, export-coco)
        for view in prepared.views:
            write_json(SequenceFiles(prepared.root(out_dir, view.name)).meta_json, {**meta, "view": view.name})
    return meta


def render_sequence(seq_path, out_dir, settings: RenderSettings, frames=None, camera_file=None,
                    assembler=None, annotate=True):
    """Render frames of a sequence into out_dir (layout: render/output/layout.py, README): the
    manifest's views, or its one view. Returns the meta dict."""
    prepared, contacts = prepare_sequence(seq_path, out_dir, settings, frames, camera_file, assembler, annotate)
    return render_views(prepared, out_dir, contacts)


def render_preview(seq_path, frame, out_png, settings: RenderSettings, camera_file=None):
    """One shot: the RGB of one frame as a PNG, seen by the camera `render` gives that frame (the
    planner's path or the manifest's first view, with its shake and lens; or camera_file), at
    the frame's own sampler seed: the image `render` writes for it."""
    plan = settings_for_camera_file(settings, camera_file)
    assembler, plan, _ = load_varied(seq_path, plan)
    if not 0 <= frame < assembler.frames:
        raise InputError(f"frame {frame} outside 0..{assembler.frames - 1}", file=seq_path, frame=frame)
    views = load_views(assembler, plan) or [single_view(camera_file)]
    cameras, _ = view_cameras(assembler, plan, views, frames_to_plan(plan, [frame], assembler.frames))
    first = cameras[views[0].name]
    renderer = FrameRenderer(assembler, plan.resolved(passes=("rgb",)))
    renderer.set_cameras(first)  # motion blur's sub-frames lie between this frame's camera and its neighbours'
    rgb, _ = renderer.render(frame, first[frame])
    writers.write_png(out_png, writers.encode_srgb8(rgb, plan.exposure), compress_level=6)
    return out_png
