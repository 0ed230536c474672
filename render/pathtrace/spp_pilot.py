"""`--spp auto --target-error E`: the (spp, OIDN quality) pair that reaches a relative-MSE target
in the least time measured on the machine at hand (raw frames: the smallest spp), from one short
pilot per sequence (not per frame, so a sequence's frames match), recorded in meta.json as
`spp_auto` with every candidate's error and time.

The pilot renders the sequence's middle frame at the render's own resolution (so its ranking is
the render's: noise and OIDN's behaviour both depend on it): a reference from two renders at
different seeds, averaged (a quarter of their relative mean squared difference is the
average's own error, subtracted from each candidate's as in bench/RESULTS.md's equal_quality).
The reference's own error must be at most REFERENCE_SHARE of the target, or the candidates'
errors below it would be noise: from REFERENCE_SPP its spp is raised (the error falls as
1/spp) up to REFERENCE_MAX_SPP, and a target even that cannot verify is refused in one line.
Then each candidate spp, denoised as the render will be, until one reaches the target. Error:
the mean over pixels and channels of (x - ref)^2 / (ref^2 + 0.01)."""
import gc
import math
import time

import numpy as np

from scenes.errors import InputError

from .denoise import QUALITIES, Denoiser
from .rgb import PILOT_CANDIDATE_SEED, PILOT_REFERENCE_SEEDS, pilot_seed, render_rgb
from .scene import MitsubaScene

CANDIDATE_SPPS = (1, 2, 4, 8, 16, 32, 64, 128)
REFERENCE_SPP = 256        # each of the reference's two renders, to start with
REFERENCE_MAX_SPP = 8192   # each; past that a target is refused as unverifiable
REFERENCE_SHARE = 0.25     # the reference's own error may be at most this part of the target


def relative_squared_error(x, ref):
    """Per pixel and channel: (x - ref)^2 / (ref^2 + 0.01), the error every #12 figure averages."""
    return (x - ref) ** 2 / (ref ** 2 + 0.01)


def relative_mse(x, ref):
    """The mean over pixels and channels of relative_squared_error(x, ref)."""
    return float(np.mean(relative_squared_error(x, ref)))


def choose_spp(assembler, settings, camera, frame, target_error):
    """-> (spp, denoiser quality, report dict). settings: the path tracing's (PathTracing:
    variant, max_depth, threads, rfilter, seed, denoise, denoise_quality). Raw frames: the
    smallest spp reaching the target. Denoised ones: for each OIDN quality the smallest spp
    reaching it, each timed once warm at the pilot's resolution on the machine at hand; the pair
    that took the least time wins (the pilot's timings scale with the pixel count, as both path
    tracing and OIDN do)."""
    t0 = time.perf_counter()
    w, h = camera.width, camera.height
    scene = MitsubaScene(assembler, settings.variant, w, h, settings.max_depth, threads=settings.threads,
                         rfilter=settings.rfilter, camera=camera)
    scene.set_frame(assembler.frame(frame), camera)
    seed = pilot_seed(settings.seed)
    reference, reference_error, reference_spp = _reference(scene, seed, target_error)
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
            error = relative_mse(image, reference) - reference_error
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
              "reference_spp": 2 * reference_spp, "reference_own_error": reference_error,
              "denoise": settings.denoise, "tried": tried, "seconds": time.perf_counter() - t0}
    return report["chosen_spp"], report["chosen_quality"], report


def _reference(scene, seed, target_error):
    """(the average of two renders at different seeds, its own relative MSE, each one's spp),
    with the own error at most REFERENCE_SHARE x target_error; else InputError."""
    spp = REFERENCE_SPP
    while True:
        a = render_rgb(scene, spp, seed + PILOT_REFERENCE_SEEDS[0])
        b = render_rgb(scene, spp, seed + PILOT_REFERENCE_SEEDS[1])
        reference = (a + b) / 2
        own_error = relative_mse(a, b) / 4  # of the average: each render's is half their difference's
        wanted = REFERENCE_SHARE * target_error
        if own_error <= wanted:
            return reference, own_error, spp
        needed = spp * own_error / wanted  # own error falls as 1 / spp
        if spp >= REFERENCE_MAX_SPP or needed > REFERENCE_MAX_SPP * 1.5:  # not reachable: refused before rendering
            floor = own_error * spp / REFERENCE_MAX_SPP
            raise InputError(f"target {target_error:g} cannot be verified: the pilot's reference would need "
                             f"{2 * needed:.0f} spp (at most {2 * REFERENCE_MAX_SPP}: own error {floor:.2g}); ask "
                             f"for {floor / REFERENCE_SHARE:.2g} or more", field="--target-error")
        spp = int(min(REFERENCE_MAX_SPP, 2 ** math.ceil(math.log2(needed))))
