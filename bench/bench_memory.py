"""Resident memory over 300 frames rendered in one process (scene built once)."""
import time
from pathlib import Path

from bench.common import demo_sequence, machine, rss_mib, scratch_dir


def run(frames=300, res=(320, 240)):
    from render import FrameRenderer, FrameWriter, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(frames)
    assembler = SceneAssembler(load_sequence(manifest))
    settings = RenderSettings(width=res[0], height=res[1], spp=4, progress=False)
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    camera = fixed_camera(assembler, *res)
    out = scratch_dir()
    samples = []
    t0 = time.perf_counter()
    for t in range(frames):
        rgb, gt = renderer.render(t, camera)
        writer.write(out, t, rgb, gt)
        if t % 10 == 0 or t == frames - 1:
            samples.append((t, rss_mib()))
    writer.flush()
    at20 = next(m for t, m in samples if t >= 20)
    final = samples[-1][1]
    return {"benchmark": "memory", "frames": frames, "rss_mib_frame20": at20, "rss_mib_final": final,
            "growth_after_20": final / at20 - 1.0, "target_growth": 0.10, "seconds": time.perf_counter() - t0,
            "samples": samples, **machine()}
