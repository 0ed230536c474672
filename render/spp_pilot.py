"""`--spp auto --target-error E`: the smallest spp whose (denoised, if denoising) frame reaches a
relative-MSE target, from one short pilot per sequence (not per frame, so a sequence's frames
match), recorded in meta.json as `spp_auto`.

The pilot renders the sequence's middle frame at half the resolution: a reference at
REFERENCE_SPP twice with different seeds (half their relative mean squared difference is the
reference's own error, subtracted as in bench/RESULTS.md's equal_quality), then each candidate
spp, denoised as the render will be, until one reaches the target. Error: the mean over pixels
and channels of (x - ref)^2 / (ref^2 + 0.01)."""
import gc
import time

import numpy as np

CANDIDATE_SPPS = (1, 2, 4, 8, 16, 32, 64, 128)
REFERENCE_SPP = 256


def relative_squared_error(x, ref):
    """Per pixel and channel: (x - ref)^2 / (ref^2 + 0.01), the error every #12 figure averages."""
    return (x - ref) ** 2 / (ref ** 2 + 0.01)


def relative_mse(x, ref):
    return float(np.mean(relative_squared_error(x, ref)))


def choose_spp(assembler, settings, camera, frame, target_error):
    """-> (spp, report dict)."""
    from scenes.pinhole import resized

    from .denoise import Denoiser
    from .mitsuba_scene import MitsubaScene
    from .passes import render_rgb

    t0 = time.perf_counter()
    w, h = max(camera.width // 2, 8), max(camera.height // 2, 8)
    pilot_camera = resized(camera, w, h)
    denoiser = Denoiser(settings.denoise, settings.variant, settings.denoise_quality)
    rfilter = settings.rfilter
    scene = MitsubaScene(assembler, settings.variant, w, h, settings.max_depth, threads=settings.threads,
                         rfilter=rfilter, camera=pilot_camera)
    scene.set_frame(assembler.frame(frame), pilot_camera)
    ref_a = render_rgb(scene, REFERENCE_SPP, 7001)
    ref_b = render_rgb(scene, REFERENCE_SPP, 7002)
    reference_error = relative_mse(ref_b, ref_a) / 2
    tried, chosen = [], None
    for spp in CANDIDATE_SPPS:
        if denoiser.kind == "none":
            image = render_rgb(scene, spp, 7100 + spp)
        else:
            image = denoiser.render(scene, spp, 7100 + spp).rgb
        error = relative_mse(image, ref_a) - reference_error
        tried.append({"spp": spp, "relative_mse": error})
        if error <= target_error:
            chosen = spp
            break
    del scene  # its shapes would otherwise slow every later path-tracing call (Dr.Jit traces them all)
    gc.collect()
    report = {"target_relative_mse": target_error, "chosen_spp": chosen or CANDIDATE_SPPS[-1],
              "reached": chosen is not None, "pilot_frame": int(frame), "pilot_resolution": [w, h],
              "reference_spp": REFERENCE_SPP, "reference_own_error": reference_error,
              "denoise": denoiser.kind, "tried": tried, "seconds": time.perf_counter() - t0}
    if target_error < reference_error:
        report["note"] = "the target is below the pilot reference's own error: the choice is not reliable"
    return report["chosen_spp"], report
