"""`batch` at 160x120, 4 spp on a kitchen-like real scene: the Draco-compressed TRUMANS scene
(333k triangles) + a carried 111k-triangle office chair + the PartNet-Mobility cabinet (door and
drawer moving) + the body, 1 worker. Baseline in the same run: the same dataset rendered by the
previous code (git revision BASELINE_REV, checked out in a temporary worktree).

Render-phase frames/s is the figure (the camera plan and annotations are one-off per sequence
and equal in both); overall frames/s is reported too. `floor`: the same frame's RGB call and
ground-truth cast with nothing moving (no update, no rebuild), the most any update scheme could
reach; both runs render raw (no denoising), as the baseline did."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from bench.common import demo_sequence, machine, scratch_dir
from bench.bench_scene_scaling import carried_chair_poses

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT.parent / "shared" / "fixtures"
BASELINE_REV = os.environ.get("HSI_BASELINE_REV", "afb3030")  # before the static/dynamic split

RUNNER = """
import json, sys
from render import BatchOptions, run_batch
from render import RenderSettings
raw = {"denoise": "none"} if "denoise" in RenderSettings.__dataclass_fields__ else {}  # as the baseline renders
summary = run_batch(sys.argv[1], sys.argv[2], BatchOptions(render=RenderSettings(width=160, height=120, spp=4, **raw),
                    chunk=10, workers=1, progress=False))
print("SUMMARY " + json.dumps(summary))
"""


def kitchen_dataset(root, frames):
    manifest, _ = demo_sequence(frames)
    data = yaml.safe_load(manifest.read_text())
    assets = manifest.parent / "assets"
    # The kitchen: the real scene instead of the demo's furniture (the demo room's floor/walls stay).
    data["static"] = [s for s in data["static"] if s["class"] in ("floor", "wall", "ceiling")]
    data["static"].append({"name": "kitchen", "class": "other", "mesh": str(FIXTURES / "trumans" / "test.glb"),
                           "expand": True})
    carried_chair_poses(frames, assets / "chair_poses.npy")
    data["rigid"].append({"name": "carried_chair", "class": "rigid_chair", "up": "y",
                          "mesh": str(FIXTURES / "trumans" / "objects" / "office_chair.obj"),
                          "poses": "assets/chair_poses.npy"})
    t = np.linspace(0, 1, frames)
    np.savez(assets / "partnet_joints.npz", joint_0=1.2 * t, joint_1=0.4 * t)
    base = np.eye(4)
    base[:3, 3] = [1.2, -1.0, 0.45]
    data["articulated"].append({"name": "partnet_cabinet", "class": "cabinet", "scale": 0.6, "up": "y",
                                "urdf": str(FIXTURES / "partnet-mobility" / "40147" / "mobility.urdf"),
                                "joints": "assets/partnet_joints.npz", "base_pose": base.tolist()})
    data["human"].pop("texture", None)  # the baseline revision predates body textures
    data["name"] = "kitchen"
    manifest.write_text(yaml.safe_dump(data))
    target = root / "data" / "kitchen"
    shutil.copytree(manifest.parent, target)
    return root / "data"


# The floor of a frame on this scene: the per-frame calls with nothing moving. No scene update
# at all, so no BVH rebuild: what is left if updates were free.
FLOOR_RUNNER = """
import json, sys, time
from render import cast_ground_truth, render_rgb
from render import FrameRenderer, RenderSettings, fixed_camera
from scenes.assembler import SceneAssembler
from scenes.sequence.manifest import load_sequence
assembler = SceneAssembler(load_sequence(sys.argv[1]))
renderer = FrameRenderer(assembler, RenderSettings(width=160, height=120, spp=4, denoise="none", progress=False))
camera = fixed_camera(assembler, 160, 120)
renderer.render(0, camera)
rgb_s, gt_s = [], []
for k in range(10):
    t0 = time.perf_counter()
    render_rgb(renderer.rgb_scene, 4, k)
    t1 = time.perf_counter()
    cast_ground_truth(renderer.ray_scenes, camera, renderer.vertex_part)
    gt_s.append(time.perf_counter() - t1)
    rgb_s.append(t1 - t0)
rgb_s.sort(); gt_s.sort()
print("FLOOR " + json.dumps({"rgb_call_s": rgb_s[5], "ground_truth_s": gt_s[5]}))
"""


def _floor(data):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    manifest = data / "kitchen" / "sequence.yaml"
    result = subprocess.run([sys.executable, "-c", FLOOR_RUNNER, str(manifest)], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=1800)
    line = next((l for l in result.stdout.splitlines() if l.startswith("FLOOR ")), None)
    if line is None:
        raise RuntimeError(f"floor run failed:\n{result.stderr[-3000:]}")
    floor = json.loads(line[len("FLOOR "):])
    floor["frame_s"] = floor["rgb_call_s"] + floor["ground_truth_s"]
    return floor


def _batch(tree, data, out):
    env = {**os.environ, "PYTHONPATH": str(tree)}
    result = subprocess.run([sys.executable, "-c", RUNNER, str(data), str(out)], cwd=tree, env=env,
                            capture_output=True, text=True, timeout=3600)
    line = next((l for l in result.stdout.splitlines() if l.startswith("SUMMARY ")), None)
    if result.returncode not in (0, 1) or line is None:
        raise RuntimeError(f"batch in {tree} failed:\n{result.stderr[-3000:]}")
    summary = json.loads(line[len("SUMMARY "):])
    return {"render_phase_fps": summary["frames_rendered"] / summary["render_phase_s"],
            # per-frame work alone (update + ground truth + RGB), without worker start and scene set-up:
            # what a long sequence converges to
            "frame_loop_fps": summary["frames_rendered"] / summary["frame_render_s_total"],
            "overall_fps": summary["frames_per_s"], "frames": summary["frames_rendered"],
            "failures": summary["failures"], "prepare_s": summary["prepare_s"]}


def run(frames=60):
    root = scratch_dir("hsi-bench-kitchen-")
    data = kitchen_dataset(root, frames)
    baseline_tree = root / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(baseline_tree), BASELINE_REV],
                   check=True, capture_output=True)
    try:
        current = _batch(ROOT, data, root / "out_current")
        baseline = _batch(baseline_tree, data, root / "out_baseline")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(baseline_tree)], capture_output=True)
    floor = _floor(data)
    floor["frame_loop_fps_ceiling"] = 1.0 / floor["frame_s"]
    floor["ceiling_over_baseline"] = floor["frame_loop_fps_ceiling"] / baseline["frame_loop_fps"]
    return {"benchmark": "batch_kitchen", "resolution": [160, 120], "spp": 4, "frames": frames, "floor": floor,
            "current": current, "baseline": {"rev": BASELINE_REV, **baseline},
            "speedup_render_phase": current["render_phase_fps"] / baseline["render_phase_fps"],
            "speedup_overall": current["overall_fps"] / baseline["overall_fps"],
            "speedup_frame_loop": current["frame_loop_fps"] / baseline["frame_loop_fps"], "target_speedup": 5.0,
            **machine()}
