"""Batch rendering of a small demo dataset: frames/s with 1 and 2 workers, and the scheduling +
I/O overhead per frame: the render phase's wall time × workers, less the workers' own
update/ground-truth/RGB time, per frame, as a share of the mean frame time."""
import shutil
from pathlib import Path

import yaml

from bench.common import machine, scratch_dir


def _dataset(root, sequences=2, frames=60):
    from scenes.demo import write_demo_sequence

    for i in range(sequences):
        manifest = write_demo_sequence(root / f"seq_{i}", frames=frames)
        data = yaml.safe_load(manifest.read_text())
        data["name"] = f"seq_{i}"
        manifest.write_text(yaml.safe_dump(data))


def run(frames=150):
    from render import BatchOptions, run_batch
    from render import RenderSettings

    root = scratch_dir()
    _dataset(root / "data", frames=frames)
    out = {}
    for workers in (1, 2):
        target = root / f"out{workers}"
        options = BatchOptions(render=RenderSettings(width=320, height=240, spp=8), chunk=30, workers=workers,
                               progress=False)
        summary = run_batch(root / "data", target, options)
        frames = summary["frames_rendered"]
        per_frame = summary["frame_render_s_total"] / frames
        busy = summary["render_phase_s"] * workers
        overhead = (busy - summary["frame_render_s_total"]) / frames           # all of it
        per_frame_overhead = overhead - summary["scene_setup_s_total"] / frames  # less one-off scene builds
        out[f"workers_{workers}"] = {"frames": frames, "render_phase_fps": frames / summary["render_phase_s"],
                                     "overall_fps": summary["frames_per_s"], "prepare_s": summary["prepare_s"],
                                     "frame_s": per_frame, "scene_setup_s_total": summary["scene_setup_s_total"],
                                     "overhead_s_per_frame": overhead, "overhead_fraction": overhead / per_frame,
                                     "per_frame_overhead_fraction": per_frame_overhead / per_frame}
        shutil.rmtree(target)
    speedup = out["workers_2"]["render_phase_fps"] / out["workers_1"]["render_phase_fps"]
    return {"benchmark": "batch", "resolution": [320, 240], "spp": 8, **out, "speedup_2_vs_1": speedup,
            "target_overhead_fraction": 0.05, **machine()}
