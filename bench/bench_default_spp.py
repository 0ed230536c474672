"""#20: the demo's and preview's default spp, chosen from the error they reach at their own
resolution and camera: the demo's frame 60 through its planned camera at 320x240, and a preview
of frame 60 (its fixed look-at camera) at 640x480. Denoised at 4, 8, 12 and 16 spp (three seeds
each) against the error of a raw 1024-spp frame.

Reference: two independent raw renders A, B of REFERENCE_SPP / 2 each, R = (A + B) / 2. With
σ² the per-sample variance, mean (A − B)² / 4 estimates σ² / REFERENCE_SPP (R's own error, and a
raw REFERENCE_SPP frame's), subtracted from each candidate's squared error against R. The
default is the smallest spp whose mean error over the seeds is at most that."""
import time

import numpy as np

from bench.common import demo_sequence, machine
from render import relative_squared_error

SPPS = (4, 8, 12, 16)
SEEDS = (11, 23, 37)
REFERENCE_SPP = 1024


def _figures(assembler, camera, frame):
    from render import Denoiser
    from render import MitsubaScene
    from render import render_rgb

    scene = MitsubaScene(assembler, width=camera.width, height=camera.height, camera=camera)
    scene.set_frame(assembler.frame(frame), camera)
    t0 = time.perf_counter()
    a = render_rgb(scene, REFERENCE_SPP // 2, 1001)
    b = render_rgb(scene, REFERENCE_SPP // 2, 2002)
    reference_s = time.perf_counter() - t0
    reference = (a + b) / 2
    raw_reference_error = float(np.mean(relative_squared_error(a, b))) / 4
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    rows = []
    for spp in SPPS:
        errors = [float(np.mean(relative_squared_error(denoiser.render(scene, spp, seed).rgb, reference)))
                  - raw_reference_error for seed in SEEDS]
        rows.append({"spp": spp, "relative_mse": float(np.mean(errors)), "per_seed": errors,
                     "ratio_to_raw_1024": float(np.mean(errors)) / raw_reference_error})
        print(rows[-1], flush=True)
    reached = [r["spp"] for r in rows if r["ratio_to_raw_1024"] <= 1.0]
    return {"resolution": [camera.width, camera.height], "raw_1024_error": raw_reference_error,
            "reference_s": reference_s, "rows": rows, "smallest_spp_reaching_raw_1024": min(reached) if reached else None}


def run():
    from render import RenderSettings, fixed_camera, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(120)
    assembler = SceneAssembler(load_sequence(manifest))
    cameras, _ = plan_cameras(assembler, RenderSettings(width=320, height=240, progress=False), None, list(range(120)))
    demo = _figures(assembler, cameras[60], 60)
    preview = _figures(assembler, fixed_camera(assembler, 640, 480), 60)
    return {"benchmark": "default_spp", "demo_320x240_frame60": demo, "preview_640x480_frame60": preview,
            "targets": {"ratio_to_raw_1024": "<= 1.0 at the default spp"}, **machine()}
