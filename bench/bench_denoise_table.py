"""#43: denoising at equal error, cheaper. For spp 4 / 8 / 16, OIDN quality high / balanced /
fast and the guides as given (clean_aux, today's), prefiltered (OIDN run on the albedo and
normal first) or declared noisy (clean_aux off): the denoised frame's relative MSE against a
converged reference and its time (beauty + guides + OIDN), on the demo's frame 60 through its
planned camera and on the TRUMANS kitchen (bench `scale`'s scene), 320x240, two seeds each.

Reference as bench `default_spp`: two raw renders of REFERENCE_SPP / 2, their mean, with the
reference's own error (mean (A - B)^2 / 4) subtracted. The recommended default: the cheapest
entry (time summed over both scenes) whose error is at most the current default's (8 spp, high,
clean guides) on both scenes."""
import time

import numpy as np

from bench.common import demo_sequence, machine
from render import relative_squared_error

SPPS = (4, 8, 16)
QUALITIES = ("high", "balanced", "fast")
GUIDES = ("clean", "prefiltered", "noisy")
SEEDS = (11, 23, 37)
REFERENCE_SPP = 1024
CURRENT = (8, "high", "clean")


def _scene_rows(assembler, camera, frame):
    import render.pathtrace.denoise as denoise_module
    from render import Denoiser, MitsubaScene, render_rgb

    scene = MitsubaScene(assembler, width=camera.width, height=camera.height, camera=camera)
    scene.set_frame(assembler.frame(frame), camera)
    a = render_rgb(scene, REFERENCE_SPP // 2, 1001)
    b = render_rgb(scene, REFERENCE_SPP // 2, 2002)
    reference, own = (a + b) / 2, float(np.mean(relative_squared_error(a, b))) / 4
    for quality in QUALITIES:  # warm-up: each spp's kernels compiled and each quality's filter built once
        for spp in SPPS:
            Denoiser("oidn", "llvm_ad_rgb", quality).render(scene, spp, 1)
    rows = {}
    defaults = denoise_module.PREFILTER_GUIDES, denoise_module.CLEAN_AUX
    try:
        for quality in QUALITIES:
            denoiser = Denoiser("oidn", "llvm_ad_rgb", quality)
            for guides in GUIDES:
                denoise_module.PREFILTER_GUIDES = guides == "prefiltered"
                denoise_module.CLEAN_AUX = guides != "noisy"
                for spp in SPPS:
                    errors, seconds = [], []
                    for seed in SEEDS:
                        t0 = time.perf_counter()
                        image = denoiser.render(scene, spp, seed).rgb
                        seconds.append(time.perf_counter() - t0)
                        errors.append(float(np.mean(relative_squared_error(image, reference))) - own)
                    rows[(spp, quality, guides)] = {"relative_mse": float(np.mean(errors)),
                                                    "seconds": float(np.median(seconds))}
    finally:
        denoise_module.PREFILTER_GUIDES, denoise_module.CLEAN_AUX = defaults
    return rows


def run():
    from bench.bench_scale import scale_manifest
    from render import RenderSettings, fixed_camera, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(120)
    demo = SceneAssembler(load_sequence(manifest))
    cameras, _ = plan_cameras(demo, RenderSettings(width=320, height=240, progress=False), None, list(range(120)))
    kitchen_manifest = scale_manifest(24)
    kitchen = SceneAssembler(load_sequence(kitchen_manifest))
    tables = {"demo": _scene_rows(demo, cameras[60], 60), "kitchen": _scene_rows(kitchen, fixed_camera(kitchen, 320, 240), 12)}
    keys = list(tables["demo"])
    ok = [k for k in keys if all(t[k]["relative_mse"] <= t[CURRENT]["relative_mse"] for t in tables.values())]
    cost = {k: sum(t[k]["seconds"] for t in tables.values()) for k in keys}
    best = min(ok, key=cost.get)
    table = [{"spp": k[0], "quality": k[1], "guides": k[2],
              **{f"{name}_relative_mse": t[k]["relative_mse"] for name, t in tables.items()},
              **{f"{name}_s": t[k]["seconds"] for name, t in tables.items()},
              "within_current_error": k in ok} for k in keys]
    return {"benchmark": "denoise_table", "resolution": [320, 240], "current_default": list(CURRENT),
            "cheapest_within_current_error": list(best), "time_ratio_to_current": cost[best] / cost[CURRENT],
            "table": table, **machine()}
