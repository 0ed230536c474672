"""#43: TRUMANS' scale, measured: the configuration a TRUMANS-style dataset would render —
640x480, 8 spp denoised (the defaults), every pass, the TRUMANS kitchen (test.glb, 333k
triangles, in the demo room), a rigged character (the Soldier fixture) driven by the demo motion
and two drawn people — for FRAMES frames with `hsi-render render`'s own code. Reports seconds per
frame by stage (meta.json's timings), peak memory, and the projection to frames per day on one
64-core node and on a Ray cluster, and TRUMANS' ~1.6 M frames in node-days.

Projection: this machine's per-core rate (frames/s over its cores, all busy: batch keeps >= 94 %
of them so, bench `batch_scaling`), linear in cores; on Ray times the 2-node cluster's measured
efficiency against local workers in the same run (0.95, `batch_scaling`, bench/RESULTS.md #23)."""
import os
import resource
import time
from pathlib import Path

import numpy as np
import yaml

from bench.common import demo_sequence, machine, scratch_dir

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures"
FRAMES = 120
TRUMANS_FRAMES = 1.6e6
NODE_CORES = 64
RAY_EFFICIENCY = 0.95  # 2-node Ray cluster vs local workers on the same cores, measured (#23)


def scale_manifest(frames=FRAMES):
    manifest, _ = demo_sequence(frames)
    data = yaml.safe_load(manifest.read_text())
    data["static"] = [s for s in data["static"] if s["class"] in ("floor", "wall", "ceiling")]
    data["static"].append({"name": "kitchen", "class": "other", "mesh": str(FIXTURES / "trumans" / "test.glb"),
                           "expand": True, "exclude": ["CC_Base_Body"]})
    data["human"]["character"] = str(FIXTURES / "characters" / "Soldier.glb")
    data["variation"] = {"people": {"count": [2, 2], "motions": str(manifest.parent / "assets" / "motion.npz"),
                                    "motion_format": "smplx", "up": "y"}}
    data["name"] = "scale"
    manifest.write_text(yaml.safe_dump(data))
    return manifest


def run(frames=FRAMES):
    from render import RenderSettings, render_sequence
    from render.output.layout import ALL_PASSES

    manifest = scale_manifest(frames)
    out = scratch_dir("hsi-scale-") / "out"
    passes = tuple(ALL_PASSES)
    settings = RenderSettings(width=640, height=480, spp=8, progress=False, video=False, passes=passes)
    t0 = time.perf_counter()
    meta = render_sequence(manifest, out, settings)
    wall = time.perf_counter() - t0
    timings = meta["timings"]
    per_frame = {k: v["total_s"] / frames for k, v in timings.items() if isinstance(v, dict) and "total_s" in v}
    cores = os.cpu_count()
    rate = frames / wall
    per_core = rate / cores
    node_per_day = per_core * NODE_CORES * 86400
    ray_per_day = node_per_day * RAY_EFFICIENCY
    return {"benchmark": "scale", "frames": frames, "resolution": [640, 480], "spp": 8, "denoise": "oidn",
            "passes": list(passes), "people": (meta.get("people") or {}).get("names"),
            "wall_s": wall, "seconds_per_frame": wall / frames, "per_frame_by_stage_s": per_frame,
            "camera_plan_s": timings.get("camera_plan_s"),
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "frames_per_day_one_64_core_node": node_per_day, "frames_per_day_per_ray_node": ray_per_day,
            "trumans_1_6M_frames_node_days": TRUMANS_FRAMES / node_per_day,
            "trumans_1_6M_frames_ray_node_days": TRUMANS_FRAMES / ray_per_day,
            "per_core_frames_per_s": per_core, **machine()}
