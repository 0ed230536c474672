"""Error against a converged reference per second of compute, raw and denoised (issue #12).

Scenes: the demo (textured room, body, objects) and the real textured TRUMANS room (room.glb),
640x480 unless given. Reference: 1024 spp raw, twice with different seeds; half the mean
(relative) squared difference of the two is the reference's own noise, subtracted from every
error, so that the figures measure the image, not the reference. Error: relative MSE, the mean
over pixels and channels of (x - ref)^2 / (ref^2 + 0.01), and PSNR of the sRGB-encoded images;
for the demo also on the textured checker floor alone. All renders use the box film that
denoising needs. Cycles is compared in its own benchmark (`cycles`), which needs a `bpy`
interpreter.
"""
import time
from pathlib import Path

import numpy as np
import yaml

from bench.common import demo_sequence, machine, scratch_dir
from render import relative_squared_error

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures"
SPPS = (1, 2, 4, 8, 16, 32, 64, 128)
REFERENCE_SPP = 1024


def _room_sequence():
    folder = scratch_dir("hsi-bench-room-")
    path = folder / "room.yaml"
    path.write_text(yaml.safe_dump({"name": "room", "frames": 1, "lights": [
        {"type": "constant", "radiance": 0.6}, {"type": "point", "center": [0.0, 0.0, 2.2], "intensity": 6.0}],
        "static": [{"name": "room", "class": "other", "mesh": str(FIXTURES / "trumans" / "room.glb"), "expand": True}]}))
    return path


def _psnr(x, ref):
    from render import encode_srgb8

    a, b = encode_srgb8(x).astype(np.float64), encode_srgb8(ref).astype(np.float64)
    mse = np.mean((a - b) ** 2)
    return float(10 * np.log10(255.0 ** 2 / mse)) if mse > 0 else float("inf")


def _scene_figures(name, manifest, frame, width, height, reference_spp):
    from render import Denoiser
    from render import MitsubaScene
    from render import cast_ground_truth, render_rgb
    from render import fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(manifest))
    camera = fixed_camera(assembler, width, height)
    scene = MitsubaScene(assembler, width=width, height=height, rfilter="box", camera=camera)
    scene.set_frame(assembler.frame(frame), camera)
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    t0 = time.perf_counter()
    ref_a = render_rgb(scene, reference_spp, 101)
    reference_s = time.perf_counter() - t0
    ref_b = render_rgb(scene, reference_spp, 202)
    ref_noise = float(np.mean(relative_squared_error(ref_b, ref_a)) / 2)  # one 1024-spp estimate's own error
    textured = None
    if name == "demo":
        rays = assembler.ray_scenes()
        rays.set_frame(frame)
        gt = cast_ground_truth(rays, camera)
        floor = assembler.instance("floor").id
        textured = gt.instance == floor
        ref_noise_textured = float(np.mean(relative_squared_error(ref_b, ref_a)[textured]) / 2)
    for spp in SPPS:  # warm-up: every kernel compiled before anything is timed
        render_rgb(scene, spp, 0)
        denoiser.render(scene, spp, 0)
    rows = []
    for spp in SPPS:
        t0 = time.perf_counter()
        raw = render_rgb(scene, spp, 7 + spp)
        render_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        denoised = denoiser.render(scene, spp, 9 + spp).rgb  # beauty, guides, OIDN, emitter image
        denoised_s = time.perf_counter() - t0
        for kind, image, seconds in (("raw", raw, render_s), ("denoised", denoised, denoised_s)):
            se = relative_squared_error(image, ref_a)
            row = {"scene": name, "spp": spp, "kind": kind, "seconds": seconds,
                   "relative_mse": float(np.mean(se)) - ref_noise, "psnr_srgb": _psnr(image, ref_a)}
            if textured is not None:
                row["relative_mse_textured"] = float(np.mean(se[textured])) - ref_noise_textured
            if kind == "denoised" and spp <= 16:  # near the target one seed is not enough to tell
                row["relative_mse_other_seeds"] = [
                    float(np.mean(relative_squared_error(denoiser.render(scene, spp, seed).rgb, ref_a))) - ref_noise
                    for seed in (1009 + spp, 2009 + spp)]
            rows.append(row)
            print(row, flush=True)
    return {"rows": rows, "reference_spp": reference_spp, "reference_s": reference_s,
            "raw_reference_error": ref_noise, "resolution": [width, height]}


def _whole_frame_s(manifest, spp, width=640, height=480, frames=6, overlap_writes=False):
    """A whole demo frame at `spp`, denoised, with all default ground-truth passes and writing.
    overlap_writes: the files of a frame are written on the writer threads while the next frame
    renders, as in a dataset run (seconds per frame over the segment); else each frame's files
    are waited for (the median frame)."""
    from render import FrameRenderer, FrameWriter, RenderSettings, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(manifest))
    settings = RenderSettings(width=width, height=height, spp=spp, progress=False, denoise="oidn")
    cameras, _ = plan_cameras(assembler, settings, frames=range(10, 10 + frames + 1))
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    out = scratch_dir()
    renderer.render(10, cameras[10])  # warm-up
    times = []
    start = time.perf_counter()
    for t in range(11, 11 + frames):
        t0 = time.perf_counter()
        rgb, gt = renderer.render(t, cameras[t])
        writer.write(out, t, rgb, gt)
        if not overlap_writes:
            writer.flush()
        times.append(time.perf_counter() - t0)
    writer.flush()
    return (time.perf_counter() - start) / frames if overlap_writes else float(np.median(times))


def run(width=640, height=480, reference_spp=REFERENCE_SPP):
    manifest, _ = demo_sequence(60)
    scenes = {"demo": _scene_figures("demo", manifest, 40, width, height, reference_spp)}
    if (FIXTURES / "trumans" / "room.glb").is_file():
        scenes["room"] = _scene_figures("room", _room_sequence(), 0, width, height, reference_spp)
    summary = {}
    for name, data in scenes.items():
        target = data["raw_reference_error"]
        reached = [r["spp"] for r in data["rows"] if r["kind"] == "denoised" and r["relative_mse"] <= target]
        summary[name] = {"raw_1024_error": target, "smallest_denoised_spp_reaching_it": min(reached) if reached else None}
    best = summary["demo"]["smallest_denoised_spp_reaching_it"] or 8
    return {"benchmark": "equal_quality", "scenes": scenes, "summary": summary,
            "whole_frame_s_demo_640x480": _whole_frame_s(manifest, best),
            "whole_frame_spp": best,
            "whole_frame_s_demo_640x480_at_8_spp": _whole_frame_s(manifest, 8),  # the denoised default
            "sequence_frame_s_demo_640x480_at_8_spp": _whole_frame_s(manifest, 8, overlap_writes=True),
            "targets": {"denoised_spp_max": 8, "whole_frame_s_max": 2.0},
            **machine()}
