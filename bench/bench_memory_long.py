"""#23: a batch worker's resident memory over 1,000 frames at 320x240 with every pass (RGB
denoised at 1 spp, flow, scene flow, correspondences, amodal, noisy, guides, albedo), the
scene built once: RSS after 1,000 frames within 5 % of RSS after 100 (what --recycle's default
rests on)."""
import time

from bench.common import demo_sequence, machine, rss_mib, scratch_dir

FRAMES = 1000


def run(frames=FRAMES, res=(320, 240)):
    from render import ALL_PASSES, FrameRenderer, FrameWriter, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(120)
    assembler = SceneAssembler(load_sequence(manifest))
    settings = RenderSettings(width=res[0], height=res[1], spp=1, progress=False, passes=ALL_PASSES)
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    camera = fixed_camera(assembler, *res)
    renderer.set_cameras({t: camera for t in range(assembler.frames)})
    out = scratch_dir()
    samples, t0 = [], time.perf_counter()
    for k in range(frames):
        t = k % assembler.frames  # the demo's 120 frames, over and over (a long sequence's worth)
        rgb, gt = renderer.render(t, camera)
        writer.write(out / f"pass{k // assembler.frames}", t, rgb, gt)
        if (k + 1) % 50 == 0:
            writer.flush()
            samples.append((k + 1, rss_mib()))
    writer.close()
    at100 = next(m for n, m in samples if n >= 100)
    final = samples[-1][1]
    return {"benchmark": "memory_long", "frames": frames, "resolution": list(res), "rss_mib_100": at100,
            "rss_mib_final": final, "growth_after_100": final / at100 - 1.0, "target_growth": 0.05,
            "seconds": time.perf_counter() - t0, "samples": samples, **machine()}
