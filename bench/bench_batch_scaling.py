"""#23: the same demo dataset (2 sequences x 60 frames, 320x240, the default denoised 8 spp)
rendered by 1 and 2 local workers and by a 2-node Ray cluster (Ray's cluster_utils, two 1-CPU
worker nodes, in a loopback-only network namespace), in one run: frames/s of the render phase,
scaling efficiency against one worker, CPU utilisation (CPU time / (wall x cores), target
>= 85 %), scene builds, and the projection for 1.6 M frames on one 64-core node."""
import json
import subprocess
import sys
from pathlib import Path

from bench.bench_batch import _dataset
from bench.common import machine, scratch_dir

TRUMANS_FRAMES = 1_600_000
NODE_CORES = 64
SEQUENCE_FRAMES = 60
RAY_RUNNER = """
import json, sys
from ray.cluster_utils import Cluster
from render import BatchOptions, RenderSettings, run_batch
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
for _ in range(2):
    cluster.add_node(num_cpus=1)
cluster.wait_for_nodes()
options = BatchOptions(render=RenderSettings(width=320, height=240, spp=8), chunk=30, progress=False)
print("SUMMARY " + json.dumps(run_batch(sys.argv[1], sys.argv[2], options, ray_address=cluster.address)))
cluster.shutdown()
"""


def _figures(summary, slots):
    frames = summary["frames_rendered"]
    return {"frames": frames, "render_phase_fps": frames / summary["render_phase_s"],
            "cpu_utilisation": summary["cpu_utilisation"], "scene_builds": summary["scene_builds"],
            "per_node": {k[:8]: {"frames_per_s": v["frames_per_s"], "busy_fraction": v["busy_fraction"]}
                         for k, v in summary["per_node"].items()}, "slots": slots}


def run():
    from render import BatchOptions, RenderSettings, run_batch
    from tests.loopback import in_loopback_namespace

    root = scratch_dir()
    _dataset(root / "data", frames=SEQUENCE_FRAMES)
    out = {}
    for workers in (1, 2):
        options = BatchOptions(render=RenderSettings(width=320, height=240, spp=8), chunk=30, workers=workers,
                               progress=False)
        out[f"local_{workers}"] = _figures(run_batch(root / "data", root / f"local{workers}", options), workers)
    command = in_loopback_namespace([sys.executable, "-c", RAY_RUNNER, str(root / "data"), str(root / "ray")])
    if command is None:
        out["ray_2_nodes"] = "skipped: no loopback-only network namespace (needs unshare -n, as root)"
    else:
        run_ = subprocess.run(command, cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True)
        summary = json.loads(next(l for l in run_.stdout.splitlines() if l.startswith("SUMMARY "))[8:])
        out["ray_2_nodes"] = _figures(summary, 2)
    # Every run uses all of this machine's cores (one worker runs cores Dr.Jit threads), so the
    # efficiency of spreading the work over processes or nodes is the frame rate against one
    # worker's on the same cores.
    one = out["local_1"]["render_phase_fps"]
    for key in ("local_2", "ray_2_nodes"):
        if isinstance(out[key], dict):
            out[key]["scaling_efficiency"] = out[key]["render_phase_fps"] / one
    per_core = out["local_2"]["render_phase_fps"] / 2  # frames/s per core when every core is busy
    hours = TRUMANS_FRAMES / (per_core * NODE_CORES) / 3600
    return {"benchmark": "batch_scaling", "resolution": [320, 240], "spp": 8, **out,
            "projection": {"frames": TRUMANS_FRAMES, "node_cores": NODE_CORES, "hours_one_node": hours,
                           "assumes": "this machine's per-core rate with every core busy (2 local workers), "
                                      "linear in cores, the demo's scene size, 320x240 at 8 spp denoised"},
            **machine()}
