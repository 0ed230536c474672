"""All ground-truth passes with the motion ones (#13) on the demo at 640x480, no RGB, update and
writing included: flow both directions, scene flow, body correspondences, the human's and the
dynamic objects' amodal masks and per-instance records. Also bytes per frame on disk for the
default passes, with the new ones, and with --half."""
import time
from pathlib import Path

import numpy as np

from bench.common import demo_sequence, machine, scratch_dir

DEFAULT_GT = ("depth", "normal", "instance", "semantic", "contact", "part", "alpha")
MOTION = ("flow", "scene_flow", "body_correspondence", "amodal")


def _bytes_per_frame(folder, frames):
    return sum(f.stat().st_size for f in Path(folder).rglob("*") if f.is_file()
               and f.parent.name in ("exr", "amodal", "instances")) / frames


def _run(assembler, cameras, contacts, passes, frames, half=False, start=1):
    from render import FrameRenderer, FrameWriter, RenderSettings

    settings = RenderSettings(width=640, height=480, progress=False, passes=passes, half=half)
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    renderer.set_cameras(cameras)
    out = scratch_dir()
    renderer.render(start - 1, cameras[start - 1], contacts[start - 1])  # warm-up
    renderer.timings.__init__()
    t0 = time.perf_counter()
    for t in range(start, start + frames):
        _, gt = renderer.render(t, cameras[t], contacts[t])
        writer.write(out, t, None, gt)
    writer.flush()
    total = time.perf_counter() - t0
    split = {k: v["mean_s"] for k, v in renderer.timings.summary().items() if k not in ("rgb", "rgb_update", "denoise")}
    return {"fps": frames / total, "split_mean_s": split, "bytes_per_frame": _bytes_per_frame(out, frames)}


def run(frames=60):
    from annotate.contact import ContactAnnotator
    from render import RenderSettings, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(120)
    assembler = SceneAssembler(load_sequence(manifest))
    cameras, _ = plan_cameras(assembler, RenderSettings(width=640, height=480, progress=False))
    annotator = ContactAnnotator(assembler)
    contacts = {t: np.maximum(annotator.frame(t).instance, 0).astype(np.uint32) for t in range(frames + 2)}
    default = _run(assembler, cameras, contacts, DEFAULT_GT, frames)
    motion = _run(assembler, cameras, contacts, DEFAULT_GT + MOTION, frames)
    half = _run(assembler, cameras, contacts, DEFAULT_GT + MOTION, frames, half=True)
    return {"benchmark": "motion_passes", "frames": frames, "resolution": [640, 480],
            "default_gt": default, "with_motion": motion, "with_motion_half": half,
            "fps": motion["fps"], "target_fps": 5,
            "half_saving": 1 - half["bytes_per_frame"] / motion["bytes_per_frame"], **machine()}
