"""One frame of one view, in memory: the scenes moved to frame t, exact ground truth, motion
passes, path-traced (and denoised) RGB. Files are render/output/'s."""
import time
from dataclasses import dataclass, field

import numpy as np

from scenes.engines.mitsuba_runtime import init_mitsuba
from scenes.errors import InputError

from ..pathtrace.denoise import Denoiser, Guides
from ..pathtrace.emission import emitter_pixels
from ..pathtrace.motion_blur import average, split_spp, subframe_seed, subframe_times
from ..pathtrace.rgb import frame_seed, render_rgb
from ..pathtrace.scene import MitsubaScene
from ..truth import motion
from ..truth.instances import InstanceRecorder
from ..truth.passes import cast_ground_truth
from .effects import camera_between, emitters_apart
from .settings import RenderPlan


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


class FrameRenderer:
    """Builds the scenes of a sequence once; renders frames by parameter updates."""

    def __init__(self, assembler, settings):
        """settings: the sequence's RenderPlan (a RenderSettings is taken as its own plan)."""
        settings = RenderPlan.of(settings)
        self.assembler = assembler
        self.settings = settings
        passes = set(settings.passes)
        pt = settings.path_tracing
        # Ground truth comes from the geometry scenes (static BVH built once); the path-tracing
        # scene exists only when RGB (or albedo) is asked for, and is updated only for it. It is
        # built on the first frame's camera, whose principal point it fixes.
        self.rgb_scene = None
        self._wants_rgb_scene = bool({"rgb", "albedo"} & passes)  # albedo needs the BSDFs this scene holds
        self.denoiser = Denoiser.of(pt)
        init_mitsuba(pt.variant, pt.threads)  # threads take effect before the first scene only
        self.ray_scenes = assembler.ray_scenes(pt.variant)
        surface = assembler.human_surface  # the people as rendered: their bodies, or characters
        self.vertex_part = None if surface is None else surface.vertex_part
        self._label_index = None if surface is None or (surface.is_body and len(assembler.people) == 1) \
            else assembler.label_index()
        self.timings = Timings()
        self._cameras_of_view = {}  # view -> {frame: camera}: flow projects into the neighbours' (set_cameras)
        self._rgb_frame = None  # the frame the path-tracing scene was last updated to
        self._flow = bool(passes & {"flow", "scene_flow"})  # the hits stay on the device for these
        self.motion = self._flow or "amodal" in passes
        if self.motion:
            self.ray_scenes.keep_frames(3)  # t-1, t, t+1: one dynamic-scene update per frame in order
        effects = settings.camera_effects
        self.blur = None if effects is None else effects.motion_blur
        # a thin lens blurs emitters too: they stay in the image the denoiser sees
        self._emitters_apart = emitters_apart(effects)
        self._blurred = (None, {})  # (frame, {view: image or DenoisedFrame}): every view's, rendered at view 0
        self._frame_cameras = []
        self._amodal_static = {}
        self._recorder = None
        if "amodal" in passes:
            self._amodal_static = self._static_amodal_scenes(settings.amodal_instances)
            self._recorder = InstanceRecorder(assembler, self.ray_scenes, self._amodal_static)

    def _static_amodal_scenes(self, names):
        """{instance id: a scene of it alone} for the static instances asked for by name."""
        scenes = {}
        for name in names:
            try:
                inst = self.assembler.instance(name)
            except KeyError:
                known = ", ".join(i.name for i in self.assembler.instances)
                raise InputError(f"no instance named '{name}' (instances: {known})", field="--amodal") from None
            if not inst.dynamic:  # dynamic instances always get theirs
                scenes[inst.id] = motion.instance_scene(self.ray_scenes.mi, self.assembler, inst.id)
        return scenes

    def set_cameras(self, cameras, view=0):
        """{frame: camera} of a view: flow projects into the cameras of t-1 and t+1."""
        self._cameras_of_view[view] = cameras

    def render(self, t, camera, vertex_contact=None, view=0, frame_cameras=None):
        """(RGB or None, GroundTruth) of frame t seen by `camera`. Multi-view: `frame_cameras`
        lists every view's camera at t; the scenes are updated once per frame (at its first
        view), each view renders its sensor."""
        s = self.settings
        t0 = time.perf_counter()
        self._frame_cameras = list(frame_cameras) if frame_cameras is not None else [camera]
        state = self.assembler.frame(t)
        surface = state.surface
        self.ray_scenes.set_frame(t, None if surface is None else surface.vertices, state.part_transforms)
        vertex_contact = self._on_surface(vertex_contact)
        t_rgb_update = self._update_rgb_scene(t, state, camera, frame_cameras)
        t1 = time.perf_counter()
        gt = cast_ground_truth(self.ray_scenes, camera, self.vertex_part, vertex_contact,
                               None if surface is None else surface.normals,
                               self.rgb_scene if "albedo" in s.passes else None,
                               motion=self._flow)
        if self.motion or "body_correspondence" in s.passes:
            t_motion = time.perf_counter()
            self._motion_passes(t, camera, gt, vertex_contact, self._cameras_of_view.get(view, {}))
            self.timings.motion.append(time.perf_counter() - t_motion)
        t2 = time.perf_counter()
        rgb = self._rgb(t, view, gt) if "rgb" in s.passes else None
        t3 = time.perf_counter()
        self.timings.update.append(t1 - t0)
        self.timings.ground_truth.append(t2 - t1)
        self.timings.rgb.append(t3 - t2)
        self.timings.rgb_update.append(t_rgb_update)
        return rgb, gt

    def _on_surface(self, vertex_contact):
        """Per-SMPL-X-vertex labels (the people's, concatenated in person order) on the rendered
        surface's vertices: a character's through the SMPL-X vertex under each
        (scenes/human_surface.py)."""
        if vertex_contact is None or self._label_index is None:
            return vertex_contact
        return vertex_contact[self._label_index]

    def _update_rgb_scene(self, t, state, camera, frame_cameras):
        """Build (first frame) or update the path-tracing scene to frame t; its seconds."""
        if not self._wants_rgb_scene:
            return 0.0
        sensors = list(frame_cameras) if frame_cameras is not None and len(frame_cameras) > 1 else camera
        if self.rgb_scene is None:
            pt = self.settings.path_tracing
            self.rgb_scene = MitsubaScene(self.assembler, pt.variant, pt.width, pt.height, pt.max_depth,
                                          threads=pt.threads, rfilter=pt.rfilter, camera=sensors)
        if self._rgb_frame == t and frame_cameras is not None:
            return 0.0
        t_scene = time.perf_counter()
        self.rgb_scene.set_frame(state, sensors)
        self._rgb_frame = t
        return time.perf_counter() - t_scene

    def _rgb(self, t, view, gt):
        """The frame's RGB (denoised unless --denoise none); noisy and guides into gt on request."""
        s = self.settings
        seed = frame_seed(self.assembler.sequence.name, t, s.seed)
        if self.blur is not None:
            if self._blurred[0] != t:
                self._blurred = (t, self._render_over_shutter(t, seed))
            frame = self._blurred[1][view]
            if self.denoiser.kind == "none":
                return frame
        elif self.denoiser.kind == "none":
            return render_rgb(self.rgb_scene, s.spp, seed, view)
        elif self._emitters_apart:
            frame = self.denoiser.render(self.rgb_scene, s.spp, seed, view, emitter_pixels(gt))
        else:
            frame = self.denoiser.denoise_whole(*self.denoiser.sample(self.rgb_scene, s.spp, seed, view),
                                                self.rgb_scene, view)
        if "noisy" in s.passes:
            gt.noisy = frame.noisy
        if "guides" in s.passes:
            gt.guide_albedo, gt.guide_normal = frame.guides.albedo, frame.guides.normal
        self.timings.denoise.append(self.denoiser.last_denoise_s)
        return frame.rgb

    def _render_over_shutter(self, t, seed):
        """{view: RGB (or DenoisedFrame)} of frame t, motion-blurred: every view rendered at
        each sub-frame time (one scene update per sub-frame; a stereo pair shares the shutter),
        averaged with equal weights, then denoised (render/pathtrace/motion_blur.py)."""
        s, blur, scene = self.settings, self.blur, self.rgb_scene
        views = list(range(len(self._frame_cameras)))
        noisy, guides = {v: [] for v in views}, {v: [] for v in views}
        times = subframe_times(t, blur.shutter, blur.samples, self.assembler.frames)
        for k, (when, spp) in enumerate(zip(times, split_spp(s.spp, blur.samples))):
            cameras = [camera_between(self._cameras_of_view.get(v), when, self._frame_cameras[v]) for v in views]
            scene.set_frame(self.assembler.frame_at(when), cameras if len(cameras) > 1 else cameras[0])
            for v in views:
                if self.denoiser.kind == "none":
                    noisy[v].append(render_rgb(scene, spp, subframe_seed(seed, k), v))
                else:
                    image, guide = self.denoiser.sample(scene, spp, subframe_seed(seed, k), v)
                    noisy[v].append(image)
                    guides[v].append(guide)
        self._rgb_frame = None  # the scene is at the last sub-frame now, not at t
        if self.denoiser.kind == "none":
            return {v: average(noisy[v]) for v in views}
        return {v: self.denoiser.denoise_whole(
            average(noisy[v]), Guides(average([g.albedo for g in guides[v]]), average([g.normal for g in guides[v]])),
            scene, v) for v in views}

    def _motion_passes(self, t, camera, gt, vertex_contact, cameras):
        """Flow (both directions), scene flow, body correspondences, amodal masks and the
        instance record of frame t. Order matters: amodal and records use the scenes at t, then
        the scenes move to t-1 (held) and t+1 (the one update; the next frame reuses it)."""
        passes, rays = self.settings.passes, self.ray_scenes
        hits = gt.hits
        if "body_correspondence" in passes:
            gt.body_vertex, gt.body_person, gt.body_uv = motion.body_correspondence(rays, hits, camera)
        gt.amodal = None
        if "amodal" in passes:
            gt.amodal = motion.amodal_masks(rays, camera, self._amodal_static, self._recorder.part_leaves)
            gt.amodal_parts = gt.amodal.pop("parts", {})
            gt.instance_record = self._recorder.frame(t, camera, gt, gt.amodal, vertex_contact, gt.amodal_parts)
        if self._flow:
            self._flow_passes(t, camera, gt, cameras)

    def _flow_passes(self, t, camera, gt, cameras):
        passes, rays, hits = self.settings.passes, self.ray_scenes, gt.hits
        prev = t - 1 if t > 0 else None
        nxt = t + 1 if t + 1 < self.assembler.frames else None
        for other in (prev, nxt):
            if other is not None and other not in cameras:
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
