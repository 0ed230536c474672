"""Temporal stability of denoised RGB (issue #12): per-frame denoising can flicker in video.

A demo segment seen by a fixed camera, 320x240. Flicker is the mean absolute frame-to-frame
difference of the linear RGB on static background pixels: pixels whose pixel-centre hit is
static geometry in both frames, away (8 px) from any moving instance, so that the body's own
motion is not counted; its shadow and bounce light still change a little, which the reference
shows. Compared: raw and OIDN-denoised at a few spp against a high-spp raw reference. The
reference's own noise flickers too and is not subtracted, so a ratio to it flatters neither side
more than that noise."""
import time

import numpy as np

from bench.common import demo_sequence, machine

FRAMES = range(30, 36)
SPPS = (4, 16)
REFERENCE_SPP = 512
MARGIN_PX = 8


def _static_mask(assembler, rays, camera, t):
    from render import cast_ground_truth
    from scipy.ndimage import binary_dilation

    rays.set_frame(t)
    gt = cast_ground_truth(rays, camera)
    static_ids = [i.id for i in assembler.instances if not i.dynamic]
    moving = (gt.alpha > 0) & ~np.isin(gt.instance, static_ids)
    return np.isin(gt.instance, static_ids) & ~binary_dilation(moving, iterations=MARGIN_PX)


def run(width=320, height=240):
    from render import Denoiser
    from render import MitsubaScene
    from render import frame_seed, render_rgb
    from render import fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(60)
    assembler = SceneAssembler(load_sequence(manifest))
    camera = fixed_camera(assembler, width, height)
    scene = MitsubaScene(assembler, width=width, height=height, rfilter="box", camera=camera)
    rays = assembler.ray_scenes()
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    images = {("reference", REFERENCE_SPP): []}
    images.update({(kind, spp): [] for spp in SPPS for kind in ("raw", "denoised")})
    masks = []
    t0 = time.perf_counter()
    for t in FRAMES:
        masks.append(_static_mask(assembler, rays, camera, t))
        scene.set_frame(assembler.frame(t), camera)
        seed = frame_seed("flicker", t)
        images[("reference", REFERENCE_SPP)].append(render_rgb(scene, REFERENCE_SPP, seed))
        for spp in SPPS:
            images[("raw", spp)].append(render_rgb(scene, spp, seed + spp))
            images[("denoised", spp)].append(denoiser.render(scene, spp, seed + spp).rgb)
        print(f"frame {t} done, {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    reference = images[("reference", REFERENCE_SPP)]
    for (kind, spp), frames in images.items():
        diffs, errors = [], []
        for k in range(len(frames) - 1):
            mask = masks[k] & masks[k + 1]
            diffs.append(float(np.mean(np.abs(frames[k + 1] - frames[k])[mask])))
            errors.append(float(np.mean(np.abs(frames[k] - reference[k])[mask])))
        rows.append({"kind": kind, "spp": spp, "flicker_mean_abs": float(np.mean(diffs)),
                     "mean_abs_error_vs_reference": float(np.mean(errors)) if kind != "reference" else 0.0,
                     "static_pixels": int(np.mean([m.sum() for m in masks]))})
        print(rows[-1], flush=True)
    ref_flicker = rows[0]["flicker_mean_abs"]
    for row in rows:
        row["flicker_vs_reference"] = row["flicker_mean_abs"] / ref_flicker
    return {"benchmark": "flicker", "resolution": [width, height], "frames": [FRAMES.start, FRAMES.stop - 1],
            "reference_spp": REFERENCE_SPP, "rows": rows, **machine()}
