"""Benchmarks for the issues' numbers. `python bench/run.py` lists them; `python bench/run.py NAME`
runs one and prints its figures as one JSON object on its last line."""
import importlib
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BENCHMARKS = {
    "body_model": ("bench.bench_body", "SMPL-X-sized stand-in, 1,000 frames, pose correctives on (>= 500 frames/s)"),
    "assembler_room": ("bench.bench_assembler", "load the real room.glb fixture and build the frame state"),
    "render_overhead": ("bench.bench_render", "640x480, 64 spp, depth 8, ~20k-triangle room + body: our frame vs plain Mitsuba (<= 10 %)"),
    "gt_passes": ("bench.bench_gt", "demo at 640x480, depth/normal/ids/contact without RGB, update + write (>= 8 frames/s)"),
    "memory": ("bench.bench_memory", "RSS over 300 frames in one process (< 10 % growth after frame 20)"),
    "camera_plan": ("bench.bench_camera", "plan 18,000 frames: 600 keyframes x 20 proposals x 16 joints (<= 15 s)"),
    "batch": ("bench.bench_batch", "demo dataset with 1 and 2 workers: frames/s, scheduling + I/O overhead (< 5 %)"),
    "scene_scaling": ("bench.bench_scene_scaling", "update/GT/write per frame vs static size 20k-4M triangles, 640x480 (update <= 60 ms, flat within 2x; GT >= 8 frames/s at 1M)"),
    "augment_contact": ("bench.bench_augment", "B.5 on the real TRUMANS chairs, scales 0.8-1.3: hand-contact vertices kept (>= 90 %)"),
    "batch_kitchen": ("bench.bench_batch_kitchen", "batch 160x120, 4 spp, TRUMANS scene + carried chair + PartNet cabinet + body vs the previous code (>= 5x)"),
    "equal_quality": ("bench.bench_equal_quality", "#12: relative MSE / PSNR vs a 1024-spp reference per second, raw and denoised, demo + room.glb, 640x480"),
    "flicker": ("bench.bench_flicker", "#12: frame-to-frame change on static pixels, raw / denoised vs a 512-spp reference, demo 320x240"),
    "motion_passes": ("bench.bench_motion", "#13: all GT passes + flow, scene flow, correspondences, amodal, demo 640x480, writing included (>= 5 frames/s); bytes per frame"),
    "multiview": ("bench.bench_views", "#14: 1 vs 3 views of the demo, 320x240, 16 spp: one scene update per frame, per-view RGB"),
    "cycles": ("bench.bench_cycles", "#12: hsi-render vs Blender Cycles + OIDN, same scene and run, 160x120, denoised error and time (needs a bpy interpreter)"),
    "emission": ("bench.bench_emission", "#20: emitter image's share of the denoised RGB time (<= 10 %) and default vs raw 16 spp, demo + room.glb + test.glb, 320x240"),
    "default_spp": ("bench.bench_default_spp", "#20: denoised error at 4-16 spp vs raw 1024 spp on the demo's frame 60 (320x240) and a preview (640x480): the defaults"),
    "train_ready": ("bench.bench_train_ready", "#22: index, export-hmr (annotations alone, >= 200 frames/s), export-bop, and 8 loader processes reading 1,000 frames at 320x240 (>= 100 frames/s)"),
    "batch_scaling": ("bench.bench_batch_scaling", "#23: 1 and 2 local workers and a 2-node Ray cluster, same demo dataset, 320x240: frames/s, scaling efficiency, CPU utilisation (>= 85 %), projection for 1.6 M frames"),
    "memory_long": ("bench.bench_memory_long", "#23: RSS of one worker over 1,000 frames at 320x240 with every pass (after 1,000 within 5 % of after 100)"),
    "camera_effects": ("bench.bench_camera_effects", "#24: motion blur (K=7) vs a sharp frame at the same spp (<= 1.3x), distortion vs the perspective sensor (<= 5 %), depth of field, the ISP image (<= 20 ms), 640x480, demo and ~1M triangles"),
    "viewer": ("bench.bench_viewer", "#25: hsi-render view on a 1,000-frame sequence in Debian's chromium: first frame shown (<= 2 s), scrubbing (>= 20 frames/s), site build rate"),
    "startup": ("bench.bench_startup", "#30: hsi-render --help, the imports of a preview before its first frame, and colour-science's import (fresh interpreters, median of 5)"),
    "character": ("bench.bench_character", "#32: rigged character per frame (retarget + skin, Mixamo 7.4k and CC 14k vertices) vs the SMPL-X body's forward pass (<= 1x)"),
    "people": ("bench.bench_people", "#33: per-frame update and ground truth (and B.6 contact per person) with 1, 3 and 6 people on the demo, 320x240"),
    "front3d_house": ("bench.bench_front3d", "#41: a 3D-FRONT house, 100 pieces / ~1M triangles: load (cold, warm), models held once, per-frame update + GT vs the house without them, 320x240"),
    "scale": ("bench.bench_scale", "#43: TRUMANS-style default render (640x480, 8 spp denoised, every pass, kitchen, character, 2 drawn people, 120 frames): s/frame by stage, peak memory, frames/day, node-days for 1.6 M"),
    "denoise_table": ("bench.bench_denoise_table", "#43: (spp, OIDN quality, prefiltered guides) -> error vs a converged reference and time per frame, demo + kitchen, 320x240"),
    "edge_slips": ("bench.bench_edge_slips", "#39: the ground truth's second look at rays that slip between triangles sharing an edge: cost vs the plain cast (same run), pixels cast again and mended, demo + kitchen, 640x480"),
    "contact": ("bench.bench_contact", "contact + penetration, 10,475 vertices vs the demo scene (>= 100 frames/s)"),
}


def main(argv):
    if len(argv) < 2:
        for name, (_, what) in BENCHMARKS.items():
            print(f"{name:16s} {what}")
        return 0
    name = argv[1]
    if name not in BENCHMARKS:
        print(f"unknown benchmark '{name}'; run without arguments for the list", file=sys.stderr)
        return 2
    result = importlib.import_module(BENCHMARKS[name][0]).run()
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
