"""`--spp auto --target-error E`: the (spp, OIDN quality) pair that reaches a relative-MSE target
in the least time measured on the machine at hand (raw frames: the smallest spp), from one short
pilot per sequence (not per frame, so a sequence's frames match), recorded in meta.json as
`spp_auto` with every candidate's error and time.

The pilot renders the sequence's middle frame at half the resolution: a reference at
REFERENCE_SPP twice with different seeds (half their relative mean squared difference is the
reference's own error, subtracted as in bench/RESULTS.md's equal_quality), then each candidate
spp, denoised as the render will be, until one reaches the target. Error: the mean over pixels
and channels of (x - ref)^2 / (ref^2 + 0.01)."""
import gc
import time

import numpy as np

from scenes.pinhole import resized

from .denoise import QUALITIES, Denoiser
from .rgb import PILOT_CANDIDATE_SEED, PILOT_REFERENCE_SEEDS, pilot_seed, render_rgb
from .scene import MitsubaScene

CANDIDATE_SPPS = (1, 2, 4, 8, 16, 32, 64, 128)
REFERENCE_SPP = 256


def relative_squared_error(x, ref):
    """Per pixel and channel: (x - ref)^2 / (ref^2 + 0.01), the error every #12 figure averages."""
    return (x - ref) ** 2 / (ref ** 2 + 0.01)


def relative_mse(x, ref):
    return float(np.mean(relative_squared_error(x, ref)))


def choose_spp(assembler, settings, camera, frame, target_error):
    """-> (spp, denoiser quality, report dict). settings: the path tracing's (PathTracing:
    variant, max_depth, threads, rfilter, seed, denoise, denoise_quality). Raw frames: the
    smallest spp reaching the target. Denoised ones: for each OIDN quality the smallest spp
    reaching it, each timed once warm at the pilot's resolution on the machine at hand; the pair
    that took the least time wins (the pilot's timings scale with the pixel count, as both path
    tracing and OIDN do)."""
    t0 = time.perf_counter()
    w, h = max(camera.width // 2, 8), max(camera.height // 2, 8)
    pilot_camera = resized(camera, w, h)
    scene = MitsubaScene(assembler, settings.variant, w, h, settings.max_depth, threads=settings.threads,
                         rfilter=settings.rfilter, camera=pilot_camera)
    scene.set_frame(assembler.frame(frame), pilot_camera)
    seed = pilot_seed(settings.seed)
    ref_a = render_rgb(scene, REFERENCE_SPP, seed + PILOT_REFERENCE_SEEDS[0])
    ref_b = render_rgb(scene, REFERENCE_SPP, seed + PILOT_REFERENCE_SEEDS[1])
    reference_error = relative_mse(ref_b, ref_a) / 2
    qualities = (None,) if settings.denoise == "none" else (QUALITIES if settings.denoise == "oidn" else ("high",))
    tried, reached = [], []
    for quality in qualities:
        denoiser = Denoiser(settings.denoise, settings.variant, quality or "high")
        for spp in CANDIDATE_SPPS:
            def render():
                if denoiser.kind == "none":
                    return render_rgb(scene, spp, seed + PILOT_CANDIDATE_SEED + spp)
                return denoiser.render(scene, spp, seed + PILOT_CANDIDATE_SEED + spp).rgb
            render()  # warm: the first call of a setting compiles its kernels
            t_render = time.perf_counter()
            image = render()
            seconds = time.perf_counter() - t_render
            error = relative_mse(image, ref_a) - reference_error
            tried.append({"spp": spp, "quality": quality, "relative_mse": error, "seconds": seconds})
            if error <= target_error:
                reached.append(tried[-1])
                break
    del scene  # its shapes would otherwise slow every later path-tracing call (Dr.Jit traces them all)
    gc.collect()
    best = min(reached, key=lambda c: c["seconds"]) if reached else min(tried, key=lambda c: c["relative_mse"])
    report = {"target_relative_mse": target_error, "chosen_spp": best["spp"],
              "chosen_quality": best["quality"] or settings.denoise_quality,
              "chosen_relative_mse": best["relative_mse"], "chosen_pilot_seconds": best["seconds"],
              "reached": bool(reached), "pilot_frame": int(frame), "pilot_resolution": [w, h],
              "reference_spp": REFERENCE_SPP, "reference_own_error": reference_error,
              "denoise": settings.denoise, "tried": tried, "seconds": time.perf_counter() - t0}
    if target_error < reference_error:
        report["note"] = "the target is below the pilot reference's own error: the choice is not reliable"
    return report["chosen_spp"], report["chosen_quality"], report
