"""Multi-view (#14): N views from one scene build and one update per frame. The demo at 320x240,
16 spp, 12 frames: 1 view against 3 (adaptive, the planner's next-best distinct path, a stereo
partner), same process. Per frame: wall time, the path-tracing scene's update, per-view RGB."""
import time
from pathlib import Path

import yaml

from bench.common import demo_sequence, machine, scratch_dir


def _run(manifest, views, frames):
    from render import RenderSettings, render_sequence

    data = yaml.safe_load(manifest.read_text())
    data["views"] = views
    path = manifest.parent / f"views_{len(views)}.yaml"
    path.write_text(yaml.safe_dump(data))
    settings = RenderSettings(width=320, height=240, spp=16, progress=False, video=False)
    out = scratch_dir()
    render_sequence(path, out / "warm", settings, frames=[frames[0]], annotate=False)  # kernels compiled
    t0 = time.perf_counter()
    meta = render_sequence(path, out / "run", settings, frames=frames, annotate=False)  # rendering alone
    wall = time.perf_counter() - t0
    timing = meta["timings"]
    per_view = timing["rgb_per_view_mean_s"]
    return {"views": len(views), "wall_s_per_frame": wall / len(frames) - timing["camera_plan_s"] / len(frames),
            "camera_plan_s": timing["camera_plan_s"], "scene_update_per_frame_s": timing["scene_update_per_frame_mean_s"],
            "rgb_per_view_s": per_view, "ground_truth_mean_s": timing["ground_truth"]["mean_s"]}


def run(frames=12):
    manifest, _ = demo_sequence(60)
    frame_list = list(range(20, 20 + frames))
    one = _run(manifest, [{"name": "main"}], frame_list)
    three = _run(manifest, [{"name": "main"}, {"name": "alt", "type": "alternative"},
                            {"name": "main_right", "type": "stereo", "of": "main", "baseline": 0.12}], frame_list)
    bound = sum(three["rgb_per_view_s"].values()) + three["scene_update_per_frame_s"]
    return {"benchmark": "multiview", "resolution": [320, 240], "spp": 16, "frames": frames,
            "one_view": one, "three_views": three,
            "three_view_frame_vs_one": three["wall_s_per_frame"] / one["wall_s_per_frame"],
            "rgb_plus_one_update_s": bound, **machine()}
