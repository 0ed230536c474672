"""Render a sequence (or one preview frame): camera -> update -> ground truth -> RGB -> files."""
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.assembler import SceneAssembler
from scenes.io_utils import write_json
from scenes.sequence.manifest import load_sequence
from scenes.pinhole import PinholeCamera, cameras_for_frames, cameras_json, intrinsics_from_fov, look_at

from . import writers
from .passes import ALL_PASSES, DEFAULT_PASSES, cast_ground_truth, frame_seed, render_rgb

DEFAULT_FOV_X = 60.0
# The film's reconstruction filter (Mitsuba's `rfilter`), the same for raw and denoised frames.
# box: each pixel averages the samples inside it, the footprint the pixel-centre ground truth and
# the emitter image use, and uncorrelated noise for the denoiser; gaussian: Mitsuba's default
# (stddev 0.5 px, radius 2 px), softer edges, noise correlated across pixels (OIDN then barely
# denoises: relative MSE 0.079 -> 0.073 at 8 spp, bench/RESULTS.md).
FILMS = ("box", "gaussian")


def film_meta(rfilter):
    return {"rfilter": rfilter, "pixel_format": "rgb", "sample_border": False,
            **({"stddev_px": 0.5, "radius_px": 2.0} if rfilter == "gaussian" else {"radius_px": 0.5})}


@dataclass
class RenderSettings:
    width: int = 640
    height: int = 480
    spp: int = 8                      # denoised (the default); with denoise="none" the CLI uses 64
    max_depth: int = 8
    seed: int = 0
    variant: str = "llvm_ad_rgb"
    passes: tuple = DEFAULT_PASSES
    exposure: float = 0.0
    threads: int | None = None
    rfilter: str = "box"              # the film's reconstruction filter, both modes (--film); see FILMS
    fov_x: float = DEFAULT_FOV_X
    video: bool = True
    progress: bool = True
    explicit_resolution: bool = True  # False: a --camera file's own size wins over width/height
    denoise: str = "oidn"             # oidn | optix (cuda_* variants) | none; see render/denoise.py
    denoise_quality: str = "high"     # OIDN's high | balanced | fast
    half: bool = False                # half floats for RGB, normals, flow (depth float32, ids uint32)
    camera_height: float = 1.4        # B.7 ring height (m) and radius (m) for the planner
    camera_radius: float = 2.0
    principal_offset: tuple = (0.0, 0.0)  # pixels added to the planner's principal point
    variation: str | None = None      # a variation YAML for every sequence (else the manifest's block)
    views: str | None = None          # a views YAML (else the manifest's `views:`); see render/views.py
    target_error: float | None = None  # --spp auto: relative-MSE target of a per-sequence pilot (render/spp_pilot.py)
    amodal_instances: tuple = ()      # static instances (names) that get amodal masks too


@dataclass
class Timings:
    update: list = field(default_factory=list)
    ground_truth: list = field(default_factory=list)
    rgb: list = field(default_factory=list)
    rgb_update: list = field(default_factory=list)  # the path-tracing scene's update (in `update`)
    write: list = field(default_factory=list)
    motion: list = field(default_factory=list)      # flow, scene flow, correspondences, amodal, records (in `ground_truth`)
    denoise: list = field(default_factory=list)     # guides + denoiser + emitter image (in `rgb`)

    def summary(self):
        return {k: {"mean_s": float(np.mean(v)) if v else 0.0, "total_s": float(np.sum(v))}
                for k, v in self.__dict__.items()}


def parse_passes(text):
    passes = tuple(p.strip() for p in text.split(",") if p.strip())
    if not passes:
        from scenes.errors import InputError
        raise InputError(f"no pass named in '{text}'; choose from {', '.join(ALL_PASSES)}", field="--passes")
    unknown = [p for p in passes if p not in ALL_PASSES]
    if unknown:
        from scenes.errors import InputError
        raise InputError(f"unknown pass(es) {unknown}; choose from {', '.join(ALL_PASSES)}", field="--passes")
    return passes


def fixed_camera(assembler, width, height, fov_x=DEFAULT_FOV_X):
    """A look-at camera seeing the whole motion: the fallback and the preview default."""
    if assembler.sequence.human is not None:
        path = assembler.body_joints(range(0, assembler.frames, max(1, assembler.frames // 16)))[:, 0]
        target = path.mean(0)
        target[2] = 1.0
    else:
        pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
        target = (pts.min(0) + pts.max(0)) / 2
    eye = target + np.array([-2.2, -2.2, 0.6])
    return PinholeCamera(intrinsics_from_fov(width, height, fov_x), look_at(eye, target), width, height)


def plan_cameras(assembler, settings, camera_file=None, frames=None):
    """One PinholeCamera per frame: from camera_file, else the adaptive planner (camera/)."""
    frames = list(range(assembler.frames)) if frames is None else list(frames)
    if camera_file is not None:
        return cameras_for_frames(camera_file, frames, (settings.width, settings.height)), None
    if assembler.sequence.human is None:
        cam = _offset_principal(fixed_camera(assembler, settings.width, settings.height, settings.fov_x), settings)
        return {t: cam for t in frames}, None
    from camera.planner import PlannerConfig, plan_sequence

    result = plan_sequence(assembler, PlannerConfig(width=settings.width, height_px=settings.height,
                                                    fov_x=settings.fov_x, camera_height=settings.camera_height,
                                                    radius=settings.camera_radius), variant=settings.variant)
    return {t: _offset_principal(result.cameras[t], settings) for t in frames}, result


def _offset_principal(camera, settings):
    dx, dy = settings.principal_offset
    if dx == 0 and dy == 0:
        return camera
    K = camera.K.copy()
    K[0, 2] += dx
    K[1, 2] += dy
    return PinholeCamera(K, camera.world_to_camera, camera.width, camera.height)


DEPTH_RANGE_CAMERAS = 8     # cameras of a sequence sampled for its depth previews' scale
DEPTH_RANGE_RAYS = (32, 24)  # rays per sampled camera


def sequence_depth_range(ray_scenes, cameras):
    """(0, far) metres for a sequence's depth previews: far is the largest 99th percentile of
    planar depth over a few of its cameras, cast at low resolution against the static scene (a
    room's far walls). A function of the sequence and its cameras only, so every process and
    chunk colours a distance alike."""
    from scenes.pinhole import resized

    frames = sorted(cameras)
    picked = frames[:: max(1, len(frames) // DEPTH_RANGE_CAMERAS)][:DEPTH_RANGE_CAMERAS]
    far = 0.0
    for t in picked:
        camera = resized(cameras[t], *DEPTH_RANGE_RAYS)
        origin, dirs, cos_z = camera.pixel_rays()
        hit = ray_scenes.first_hit_static(np.broadcast_to(origin, dirs.shape), dirs, 1e4)
        depth = hit[np.isfinite(hit)] * cos_z[np.isfinite(hit)]
        if len(depth):
            far = max(far, float(np.percentile(depth, 99)))
    far = float(np.ceil(far * 10) / 10) if far > 0 else 10.0  # tenths of a metre: a readable legend
    return (0.0, far)


class FrameRenderer:
    """Builds the Mitsuba scene once; renders frames into files by parameter updates."""

    def __init__(self, assembler, settings: RenderSettings):
        from .mitsuba_scene import MitsubaScene

        self.assembler = assembler
        self.settings = settings
        passes = set(settings.passes)
        # Ground truth comes from the geometry scenes (static BVH built once); the path-tracing
        # scene exists only when RGB (or albedo) is asked for, and is updated only for it. It is
        # built on the first frame's camera, whose principal point it fixes.
        self.rgb_scene = None
        self._make_rgb_scene = None
        from .denoise import Denoiser

        self.denoiser = Denoiser(settings.denoise if "rgb" in passes else "none", settings.variant,
                                 settings.denoise_quality)
        rfilter = settings.rfilter  # one film for raw and denoised frames: --denoise never moves an edge
        if {"rgb", "albedo"} & passes:  # albedo needs the BSDFs, which only this scene holds
            self._make_rgb_scene = lambda cam: MitsubaScene(
                assembler, settings.variant, settings.width, settings.height, settings.max_depth,
                threads=settings.threads, rfilter=rfilter, camera=cam)
        from scenes.engines.mitsuba_runtime import init_mitsuba

        init_mitsuba(settings.variant, settings.threads)  # threads take effect before the first scene only
        self.ray_scenes = assembler.ray_scenes(settings.variant)
        model = assembler.body_model
        self.vertex_part = None if model is None else model.vertex_part.astype(np.uint32)
        self.timings = Timings()
        # Files are encoded and written on two background threads (zlib and OpenEXR release the
        # GIL), overlapping the next frame's ray casts; at most MAX_PENDING frames wait.
        from concurrent.futures import ThreadPoolExecutor

        self._writer = ThreadPoolExecutor(max_workers=2, thread_name_prefix="hsi-writer")
        self._pending = []
        self._view_cameras = {}  # view -> {frame: camera}: flow projects into the neighbours' (set_cameras)
        self.depth_range = {}    # view -> (near, far) metres of its depth previews (set_cameras)
        self._rgb_frame = None  # the frame the path-tracing scene was last updated to
        self._flow = bool(passes & {"flow", "scene_flow"})  # the hits stay on the device for these
        self.motion = self._flow or "amodal" in passes
        if self.motion:
            self.ray_scenes.keep_frames(3)  # t-1, t, t+1: one dynamic-scene update per frame in order
        self._amodal_static = {}
        self._recorder = None
        if "amodal" in passes:
            from .instances import InstanceRecorder
            from .motion import instance_scene

            for name in settings.amodal_instances:
                try:
                    inst = assembler.instance(name)
                except KeyError:
                    from scenes.errors import InputError
                    names = ", ".join(i.name for i in assembler.instances)
                    raise InputError(f"no instance named '{name}' (instances: {names})", field="--amodal") from None
                if inst.dynamic:
                    continue  # dynamic instances always get theirs
                self._amodal_static[inst.id] = instance_scene(self.ray_scenes.mi, assembler, inst.id)
            self._recorder = InstanceRecorder(assembler, self.ray_scenes, self._amodal_static)

    def set_cameras(self, cameras, view=0):
        """{frame: camera} of a view: flow projects into the cameras of t-1 and t+1; the depth
        previews take one colour scale from all of them."""
        self._view_cameras[view] = cameras
        if "depth" in self.settings.passes:
            self.depth_range[view] = sequence_depth_range(self.ray_scenes, cameras)

    def render(self, t, camera, vertex_contact=None, view=0, view_cameras=None):
        """One frame of one view. Multi-view: `view_cameras` lists every view's camera at t; the
        scenes are updated once per frame (at its first view), each view renders its sensor."""
        s = self.settings
        t0 = time.perf_counter()
        state = self.assembler.frame(t)
        body = state.body
        self.ray_scenes.set_frame(t, None if body is None else body.vertices, state.part_transforms)
        t_rgb_update = 0.0
        if self._make_rgb_scene is not None:
            sensors = list(view_cameras) if view_cameras is not None and len(view_cameras) > 1 else camera
            if self.rgb_scene is None:
                self.rgb_scene = self._make_rgb_scene(sensors)
            if self._rgb_frame != t or view_cameras is None:
                t_scene = time.perf_counter()
                self.rgb_scene.set_frame(state, sensors)
                self._rgb_frame = t
                t_rgb_update = time.perf_counter() - t_scene
        t1 = time.perf_counter()
        gt = cast_ground_truth(self.ray_scenes, camera, self.vertex_part, vertex_contact,
                               None if body is None else body.normals,
                               self.rgb_scene if "albedo" in s.passes else None,
                               motion=self._flow)
        if self.motion or "body_correspondence" in s.passes:
            t_motion = time.perf_counter()
            self._motion_passes(t, camera, gt, vertex_contact, self._view_cameras.get(view, {}))
            self.timings.motion.append(time.perf_counter() - t_motion)
        t2 = time.perf_counter()
        rgb = None
        if "rgb" in s.passes:
            seed = frame_seed(self.assembler.sequence.name, t, s.seed)
            if self.denoiser.kind == "none":
                rgb = render_rgb(self.rgb_scene, s.spp, seed, view)
            else:
                from .emission import emitter_pixels

                frame = self.denoiser.render(self.rgb_scene, s.spp, seed, view, emitter_pixels(gt))
                rgb = frame.rgb
                if "noisy" in s.passes:
                    gt.noisy = frame.noisy
                if "guides" in s.passes:
                    gt.guide_albedo, gt.guide_normal = frame.guides.albedo, frame.guides.normal
                self.timings.denoise.append(self.denoiser.last_denoise_s)
        t3 = time.perf_counter()
        self.timings.update.append(t1 - t0)
        self.timings.ground_truth.append(t2 - t1)
        self.timings.rgb.append(t3 - t2)
        self.timings.rgb_update.append(t_rgb_update)
        return rgb, gt

    def _motion_passes(self, t, camera, gt, vertex_contact, cameras):
        """Flow (both directions), scene flow, body correspondences, amodal masks and the
        instance record of frame t. Order matters: amodal and records use the scenes at t, then
        the scenes move to t-1 (held) and t+1 (the one update; the next frame reuses it)."""
        from . import motion

        passes, rays = self.settings.passes, self.ray_scenes
        hits = gt.hits
        if "body_correspondence" in passes:
            gt.body_vertex, gt.body_uv = motion.body_correspondence(rays, hits, camera)
        gt.amodal = None
        if "amodal" in passes:
            gt.amodal = motion.amodal_masks(rays, camera, self._amodal_static, self._recorder.part_leaves)
            gt.amodal_parts = gt.amodal.pop("parts", {})
            gt.instance_record = self._recorder.frame(t, camera, gt, gt.amodal, vertex_contact, gt.amodal_parts)
        if not self._flow:
            return
        prev = t - 1 if t > 0 else None
        nxt = t + 1 if t + 1 < self.assembler.frames else None
        for other in (prev, nxt):
            if other is not None and other not in cameras:
                from scenes.errors import InputError
                raise InputError(f"flow needs the camera of frame {other}", field="--passes", frame=t)
        # t-1 first (its scene is held from the previous frame), then t+1 (the one update, which
        # the next frame reuses)
        flow = "flow" in passes
        if flow and prev is not None:
            rays.set_frame(prev)
            gt.flow_bw, gt.flow_bw_valid, _ = motion.flow_to(rays, hits, camera, t, prev, cameras[prev])
        elif flow:
            gt.flow_bw, gt.flow_bw_valid, _ = motion.flow_to(rays, hits, camera, t, None, None)
        if nxt is not None:
            rays.set_frame(nxt)
        fw, fw_valid, sflow = motion.flow_to(rays, hits, camera, t, nxt, cameras.get(nxt), occlusion=flow,
                                             scene_flow="scene_flow" in passes)
        if flow:
            gt.flow_fw, gt.flow_fw_valid = fw, fw_valid
        if "scene_flow" in passes:
            gt.scene_flow = sflow

    MAX_PENDING = 3

    def write(self, out_dir, t, rgb, gt, view=0):
        """Queue the frame's files; returns the sRGB 8-bit image (or None without RGB)."""
        rgb8 = writers.encode_srgb8(rgb, self.settings.exposure) if rgb is not None else None
        while len(self._pending) >= self.MAX_PENDING:
            self._pending.pop(0).result()
        self._pending.append(self._writer.submit(self._write_files, Path(out_dir), t, rgb, rgb8, gt, view))
        return rgb8

    def flush(self):
        """Wait for every queued file; re-raises the first write error."""
        while self._pending:
            self._pending.pop(0).result()

    def _write_files(self, out_dir, t, rgb, rgb8, gt, view=0):
        t0 = time.perf_counter()
        s = self.settings
        name = f"{t:06d}"
        writers.write_exr(out_dir / "exr" / f"{name}.exr", writers.exr_channels(rgb, gt, s.passes, s.half))
        if getattr(gt, "amodal", None) is not None:
            writers.write_amodal(out_dir / "amodal" / f"{name}.json", t, gt.amodal, (s.height, s.width))
            from .instances import write_record

            write_record(out_dir / "instances" / f"{name}.npz", gt.instance_record)
        if "flow" in s.passes:
            writers.write_png(out_dir / "preview" / "flow" / f"{name}.png", writers.flow_preview(gt.flow_fw))
        if rgb8 is not None:
            writers.write_png(out_dir / "rgb" / f"{name}.png", rgb8)
        if "depth" in s.passes:
            writers.write_png(out_dir / "preview" / "depth" / f"{name}.png",
                              writers.depth_preview(gt.depth, self.depth_range.get(view)))
        if "instance" in s.passes:
            writers.write_png(out_dir / "preview" / "instance" / f"{name}.png", writers.id_palette(gt.instance))
        if "contact" in s.passes:
            writers.write_png(out_dir / "preview" / "contact" / f"{name}.png",
                              writers.contact_overlay(rgb8, gt.contact, gt.part))
        self.timings.write.append(time.perf_counter() - t0)


def _versions():
    import importlib.metadata as md

    out = {}
    for pkg in ("hsi-render", "mitsuba", "drjit", "numpy", "trimesh"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def settings_for_camera_file(settings, camera_file):
    """Validate a camera file up front; unless a resolution was asked for, render at its size."""
    if camera_file is None:
        return settings
    from dataclasses import replace

    from scenes.pinhole import camera_file_resolution

    width, height = camera_file_resolution(camera_file)
    if settings.explicit_resolution:
        return settings
    return replace(settings, width=width, height=height)


def frames_to_plan(settings, frames, frame_count):
    """The frames that need a camera: flow also projects into the neighbours' cameras."""
    if not {"flow", "scene_flow"} & set(settings.passes):
        return list(frames)
    return sorted({u for t in frames for u in (t - 1, t, t + 1) if 0 <= u < frame_count})


def render_meta(settings, frames, renderer, timings, drawn, spp_auto, **extra):
    """meta.json of a render (single- or multi-view)."""
    return {
        "versions": _versions(), "variant": settings.variant, "spp": settings.spp, "seed": settings.seed,
        "max_depth": settings.max_depth, "resolution": [settings.width, settings.height],
        "film": film_meta(settings.rfilter),
        "depth_preview_range_m": list(renderer.depth_range[0]) if 0 in renderer.depth_range else None,
        "passes": list(settings.passes), "frames": [frames[0], frames[-1]] if frames else [],
        **extra, "timings": timings, "denoise": renderer.denoiser.describe(),
        "variation_drawn": drawn, "spp_auto": spp_auto,
        "rgb_reproducibility": "ids/depth/normal/contact bit-identical for a seed; RGB up to float-atomics noise",
    }


def auto_spp(assembler, settings, cameras, frames):
    """--spp auto: one pilot on the middle frame picks spp (and the OIDN quality) for the whole
    sequence."""
    if settings.target_error is None or "rgb" not in settings.passes:
        return settings, None
    from dataclasses import replace

    from .spp_pilot import choose_spp

    middle = frames[len(frames) // 2]
    spp, quality, report = choose_spp(assembler, settings, cameras[middle], middle, settings.target_error)
    return replace(settings, spp=spp, denoise_quality=quality), report


def render_sequence(seq_path, out_dir, settings: RenderSettings, frames=None, camera_file=None,
                    assembler=None, annotate=True):
    """Render frames of a sequence into out_dir (layout in README). Returns meta dict."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    settings = settings_for_camera_file(settings, camera_file)  # checks the file before any work
    assembler = assembler or SceneAssembler(load_sequence(seq_path))
    from .variation import prepare as prepare_variation

    settings, drawn = prepare_variation(assembler, settings, settings.variation)
    frames = list(range(assembler.frames)) if frames is None else list(frames)
    bad = [t for t in frames if not 0 <= t < assembler.frames]
    if bad or not frames:
        from scenes.errors import InputError
        raise InputError(f"frames must lie in 0..{assembler.frames - 1}" if frames else "no frames to render",
                         file=seq_path, field="--frames", frame=bad[0] if bad else None)
    from .views import load_views, render_views

    views = load_views(assembler, settings)
    if views:
        return render_views(assembler, out_dir, settings, views, frames, drawn, annotate)
    t_plan = time.perf_counter()
    cameras, plan = plan_cameras(assembler, settings, camera_file, frames_to_plan(settings, frames, assembler.frames))
    plan_s = time.perf_counter() - t_plan
    settings, spp_auto = auto_spp(assembler, settings, cameras, frames)
    if plan is not None:
        from camera.outputs import write_plan
        write_plan(out_dir, plan, assembler, plot=True)
    contacts = None
    if assembler.sequence.human is not None and annotate:
        from annotate.export import annotate_sequence

        contacts = annotate_sequence(assembler, out_dir, cameras, frames, variant=settings.variant,
                                     progress=settings.progress)
    renderer = FrameRenderer(assembler, settings)
    renderer.set_cameras(cameras)
    if "depth" in settings.passes:
        writers.write_depth_legend(out_dir / "preview" / "depth_legend.png", renderer.depth_range[0])
    write_json(out_dir / "labels.json", assembler.sequence.labels())
    write_json(out_dir / "camera.json", cameras_json({t: cameras[t] for t in frames}))
    video = []
    bar = tqdm(frames, desc=f"render {assembler.sequence.name}", unit="frame", disable=not settings.progress)
    from scenes.io_utils import check_stop

    for t in bar:
        check_stop()
        rgb, gt = renderer.render(t, cameras[t], None if contacts is None else contacts[t])
        rgb8 = renderer.write(out_dir, t, rgb, gt)
        if rgb8 is not None and settings.video:
            video.append(rgb8)
    renderer.flush()
    check_stop()
    if "amodal" in settings.passes:
        from .instances import merge_instance_records

        merge_instance_records(out_dir)
    if video:
        writers.write_mp4(out_dir / "preview.mp4", video, assembler.sequence.fps)
    meta = render_meta(settings, frames, renderer, {"camera_plan_s": plan_s, **renderer.timings.summary()},
                       drawn, spp_auto)
    write_json(out_dir / "meta.json", meta)
    return meta


def render_preview(seq_path, frame, out_png, settings: RenderSettings, camera_file=None):
    """One shot: RGB of one frame as a PNG (fixed look-at camera unless camera_file is given)."""
    settings = settings_for_camera_file(settings, camera_file)
    assembler = SceneAssembler(load_sequence(seq_path))
    from .variation import prepare as prepare_variation

    settings, _ = prepare_variation(assembler, settings, settings.variation)
    if not 0 <= frame < assembler.frames:
        from scenes.errors import InputError
        raise InputError(f"frame {frame} outside 0..{assembler.frames - 1}", file=seq_path, frame=frame)
    if camera_file is not None:
        cameras, _ = plan_cameras(assembler, settings, camera_file, [frame])
        camera = cameras[frame]
    else:
        camera = _offset_principal(fixed_camera(assembler, settings.width, settings.height, settings.fov_x), settings)
    from dataclasses import replace

    renderer = FrameRenderer(assembler, replace(settings, passes=("rgb",)))
    rgb, _ = renderer.render(frame, camera)
    writers.write_png(out_png, writers.encode_srgb8(rgb, settings.exposure), compress_level=6)
    return out_png
