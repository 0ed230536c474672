"""Batch rendering: determinism across worker counts and kills, failure isolation, check, Ray."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.loopback import in_loopback_namespace

from render import BatchOptions, discover, run_batch
from render import check_output
from render import RenderSettings
from render import read_exr

FRAMES = 8
GT = ("depth.Z", "normal.X", "normal.Y", "normal.Z", "instance", "semantic", "contact", "part")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from scenes.demo import write_demo_sequence

    root = tmp_path_factory.mktemp("dataset")
    for name, split in (("seq_a", "train"), ("seq_b", "test")):
        manifest = write_demo_sequence(root / name, frames=FRAMES)
        data = yaml.safe_load(manifest.read_text())
        data.update(name=name, split=split)
        manifest.write_text(yaml.safe_dump(data))
    return root


def _options(**kw):
    base = dict(render=RenderSettings(width=32, height=24, spp=1), chunk=2, workers=1, progress=False)
    base.update(kw)
    return BatchOptions(**base)


def _channels(out):
    return {(p.parent.parent.name, p.name): read_exr(p) for p in sorted(Path(out).glob("*/exr/*.exr"))}


def _assert_same_ground_truth(a, b):
    assert a.keys() == b.keys() and len(a) == 2 * FRAMES
    for key in a:
        for name in GT:
            np.testing.assert_array_equal(a[key][name], b[key][name], err_msg=f"{key} {name}")
        np.testing.assert_allclose(a[key]["R"], b[key]["R"], atol=2e-2)


@pytest.fixture(scope="module")
def reference(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    summary = run_batch(dataset, out, _options())
    assert summary["failures"] == 0 and summary["frames_rendered"] == 2 * FRAMES
    return out


def test_discover_filters_by_split(dataset):
    assert [name for _, name, _ in discover(dataset, "train")[0]] == ["seq_a"]
    assert len(discover(dataset, "all")[0]) == 2


def test_reference_run_passes_check_and_writes_summary(reference):
    seq_dirs, problems = check_output(reference)
    assert len(seq_dirs) == 2 and problems == []
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["frames_rendered"] == 2 * FRAMES and summary["disk_bytes"] > 0
    assert (reference / "batch.log").is_file()
    _assert_timings_cover_every_frame(reference, summary)


def _assert_timings_cover_every_frame(out, summary=None):
    """Per-pass timings merged over chunks, as render's meta.json has them (#20)."""
    for name in ("seq_a", "seq_b"):
        timings = json.loads((out / name / "meta.json").read_text())["timings"]
        assert {"update", "ground_truth", "rgb", "write"} <= timings.keys()
        assert all(t["frames"] == FRAMES for k, t in timings.items() if k in ("update", "ground_truth", "rgb"))
        assert timings["rgb"]["total_s"] > 0 and timings["rgb"]["mean_s"] > 0
    if summary is not None:
        assert summary["timings"]["rgb"]["frames"] == 2 * FRAMES


def test_rerun_skips_finished_work(dataset, reference):
    before = {p: p.stat().st_mtime_ns for p in reference.glob("*/exr/*.exr")}
    summary = run_batch(dataset, reference, _options())
    assert summary["frames_rendered"] == 0
    assert {p: p.stat().st_mtime_ns for p in reference.glob("*/exr/*.exr")} == before


def test_two_workers_give_the_same_outputs(dataset, reference, tmp_path):
    run_batch(dataset, tmp_path, _options(workers=2))
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))


def test_two_writers_racing_on_one_folder(dataset, reference, tmp_path):
    """Two batches started at once on one output folder (as two nodes' launches would): one
    holds the folder's lock and renders, the other is refused at once; a rerun afterwards
    resumes (nothing left to do) and the output equals the reference."""
    import threading

    from scenes.errors import InputError

    outcomes, start = [], threading.Barrier(2)

    def writer():
        start.wait()
        try:
            outcomes.append(run_batch(dataset, tmp_path, _options()))
        except InputError as exc:
            outcomes.append(exc)

    threads = [threading.Thread(target=writer) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(600)
    refused = [o for o in outcomes if isinstance(o, InputError)]
    finished = [o for o in outcomes if isinstance(o, dict)]
    assert len(refused) == 1 and "another hsi-render batch" in str(refused[0]) and len(finished) == 1
    assert finished[0]["failures"] == 0 and finished[0]["frames_rendered"] == 2 * FRAMES
    assert run_batch(dataset, tmp_path, _options())["frames_rendered"] == 0  # resumed: nothing to redo
    assert check_output(tmp_path)[1] == []
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))


def test_check_finds_missing_and_corrupt_frames(reference, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    (copy / "seq_a" / "exr" / "000003.exr").unlink()
    (copy / "seq_b" / "exr" / "000005.exr").write_bytes(b"not an exr")
    _, problems = check_output(copy)
    assert any("seq_a: frame 3: missing" in p for p in problems)
    assert any("seq_b: frame 5: corrupt" in p for p in problems)
    from render.cli import main
    assert main(["check", str(copy)]) == 1


def test_bad_sequence_fails_alone(dataset, tmp_path):
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(dataset / "seq_a", root / "seq_a")
    bad = root / "broken"
    bad.mkdir()
    (bad / "sequence.yaml").write_text(yaml.safe_dump({"format": "hsi-render/sequence-1", "name": "broken",
                                                        "frames": 4, "static": [{"name": "x", "class": "other",
                                                                                 "mesh": "missing.obj"}]}))
    summary = run_batch(root, tmp_path / "out", _options())
    assert summary["failures"] == 1 and summary["failed_sequences"] == ["broken"]
    failures = json.loads((tmp_path / "out" / "failures.json").read_text())
    assert failures[0]["unit"]["name"] == "broken" and "missing.obj" in failures[0]["error"]
    assert "Traceback" in failures[0]["traceback"]
    assert len(list((tmp_path / "out" / "seq_a" / "exr").glob("*.exr"))) == FRAMES
    problems = check_output(tmp_path / "out")[1]  # the failed sequence has no folder: failures.json tells
    assert [p for p in problems if p.startswith("broken: ")] and "missing.obj" in problems[0]


def _batch_process(dataset, out, workers):
    cmd = [sys.executable, "-m", "render.cli", "batch", str(dataset), "--out", str(out), "--workers", str(workers),
           "--res", "32x24", "--spp", "1", "--chunk", "2", "--quiet"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for_markers(out, count, proc, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if len(list(Path(out).glob("*/.done/chunk_*.json"))) >= count:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    raise TimeoutError("batch made no progress")


def _children(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def test_sigkill_of_the_parent_then_rerun_is_bit_identical(dataset, reference, tmp_path):
    proc = _batch_process(dataset, tmp_path, workers=1)
    _wait_for_markers(tmp_path, 1, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)  # orphaned workers notice the closed pipe and exit
    for child in _children(proc.pid):
        os.kill(child, signal.SIGKILL)
    assert len(list(tmp_path.glob("*/.done/chunk_*.json"))) < 2 * FRAMES // 2
    summary = run_batch(dataset, tmp_path, _options())
    assert summary["failures"] == 0 and 0 < summary["frames_rendered"] < 2 * FRAMES
    assert check_output(tmp_path)[1] == []
    _assert_timings_cover_every_frame(tmp_path)  # the killed run's chunks count too
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))


def test_sigkill_of_a_worker_is_survived(dataset, reference, tmp_path):
    proc = _batch_process(dataset, tmp_path, workers=2)
    _wait_for_markers(tmp_path, 1, proc)
    victims = [c for c in _children(proc.pid) if Path(f"/proc/{c}/cmdline").is_file()
               and b"multiprocessing" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert victims, "no worker process found"
    os.kill(victims[0], signal.SIGKILL)
    assert proc.wait(timeout=300) == 0  # the unit is retried on a new worker
    assert check_output(tmp_path)[1] == []
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))


RAY_RUNNER = """
import json, sys
from render import BatchOptions, run_batch
from render import RenderSettings
summary = run_batch(sys.argv[1], sys.argv[2], BatchOptions(render=RenderSettings(width=32, height=24, spp=1),
                    chunk=2, workers=1, progress=False), ray_address="local")
print("SUMMARY " + json.dumps(summary))
"""


def _ray_script(script, dataset, out):
    """Run a Ray script in a loopback-only network namespace; what it printed after SUMMARY."""
    pytest.importorskip("ray", reason="the Ray extra is not installed (pip install hsi-render[ray])")
    command = in_loopback_namespace([sys.executable, "-c", script, str(dataset), str(out)])
    if command is None:
        pytest.skip("cannot make a network namespace with only loopback (needs unshare -n, as root)")
    run = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(next(l for l in run.stdout.splitlines() if l.startswith("SUMMARY "))[8:])


def test_ray_cluster_renders_the_same_dataset(dataset, reference, tmp_path):
    summary = _ray_script(RAY_RUNNER, dataset, tmp_path)
    assert summary["backend"] == "ray" and summary["failures"] == 0
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))


RAY_CLUSTER_RUNNER = """
import json, sys, threading, time
from pathlib import Path
from ray.cluster_utils import Cluster
from render import BatchOptions, RenderSettings, run_batch

cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})  # the head runs no task
keep = cluster.add_node(num_cpus=1)
lost = cluster.add_node(num_cpus=1)
cluster.wait_for_nodes()
out = Path(sys.argv[2])
removed = {}
def lose_a_busy_node():  # mid-run: the node that just finished a chunk (its sequence's home)
    while len(list(out.glob("*/.done/chunk_*.json"))) < 2:
        time.sleep(0.05)
    newest = max(out.glob("*/.done/chunk_*.json"), key=lambda p: p.stat().st_mtime)
    busy = json.loads(newest.read_text())["node"]
    victim = next(n for n in (keep, lost) if n.node_id == busy)
    removed.update(node=busy, markers=len(list(out.glob("*/.done/chunk_*.json"))))
    cluster.remove_node(victim)
threading.Thread(target=lose_a_busy_node, daemon=True).start()
options = BatchOptions(render=RenderSettings(width=32, height=24, spp=1), chunk=2, progress=False)
summaries = [run_batch(sys.argv[1], out, options, ray_address=cluster.address)]
if summaries[-1]["failures"]:  # what the README tells users: run the same command again
    summaries.append(run_batch(sys.argv[1], out, options, ray_address=cluster.address))
print("SUMMARY " + json.dumps({"summaries": summaries, "removed": removed}))
cluster.shutdown()
"""


def test_ray_cluster_losing_a_node_mid_run_gives_the_same_bits(dataset, reference, tmp_path):
    """A real multi-node cluster (Ray's cluster_utils: a head and two 1-CPU worker nodes, in a
    loopback-only network namespace); one worker node is removed mid-run. The batch finishes
    (or its rerun does), `check` passes and every ground-truth channel equals the local run."""
    report = _ray_script(RAY_CLUSTER_RUNNER, dataset, tmp_path)
    summaries, removed = report["summaries"], report["removed"]
    assert summaries[-1]["failures"] == 0 and summaries[0]["backend"] == "ray"
    assert sum(s["frames_rendered"] for s in summaries) >= 2 * FRAMES
    markers = [json.loads(m.read_text()) for m in tmp_path.glob("*/.done/chunk_*.json")]
    # a node that was rendering was lost before the batch was done; the other node finished it
    assert removed and removed["markers"] < len(markers) == 2 * FRAMES // 2
    assert {m["node"] for m in markers} - {removed["node"]}
    assert check_output(tmp_path)[1] == []
    _assert_same_ground_truth(_channels(reference), _channels(tmp_path))
    _assert_timings_cover_every_frame(tmp_path)


def test_motion_passes_across_chunks_equal_one_render(dataset, tmp_path):
    """Flow at a chunk's first and last frames needs the neighbouring chunk's frames: batch
    (chunks of 3) must give exactly what one render of the whole sequence gives."""
    from render import render_sequence

    passes = ("depth", "instance", "flow", "scene_flow", "amodal")
    settings = RenderSettings(width=32, height=24, spp=1, passes=passes, progress=False, video=False)
    summary = run_batch(dataset, tmp_path / "batch", _options(render=settings, chunk=3), split="train")
    assert summary["failures"] == 0
    render_sequence(dataset / "seq_a" / "sequence.yaml" if (dataset / "seq_a" / "sequence.yaml").is_file()
                    else next((dataset / "seq_a").glob("*.yaml")), tmp_path / "single", settings)
    for t in range(FRAMES):
        a = read_exr(tmp_path / "batch" / "seq_a" / "exr" / f"{t:06d}.exr")
        b = read_exr(tmp_path / "single" / "exr" / f"{t:06d}.exr")
        for name in ("flow_fw.X", "flow_bw.Y", "flow_fw_valid", "flow_bw_valid", "scene_flow.Z"):
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"frame {t} {name}")
    merged = np.load(tmp_path / "batch" / "seq_a" / "annotations" / "instances.npz")
    assert list(merged["frames"]) == list(range(FRAMES))
    assert check_output(tmp_path / "batch")[1] == []


def test_variation_file_gives_each_sequence_its_own_reproducible_draw(dataset, tmp_path):
    variation = tmp_path / "variation.yaml"
    variation.write_text(yaml.safe_dump({"camera": {"fov_deg": [40, 80], "resolutions": [[32, 24], [40, 30]]},
                                         "lighting": {"lights": {"intensity_scale": [0.5, 2.0]}}}))
    settings = RenderSettings(width=32, height=24, spp=1, progress=False, video=False, variation=str(variation),
                              passes=("rgb", "depth", "instance"))
    drawn = {}
    for run in ("a", "b"):
        summary = run_batch(dataset, tmp_path / run, _options(render=settings, chunk=4))
        assert summary["failures"] == 0
        drawn[run] = {name: json.loads((tmp_path / run / name / "meta.json").read_text())["variation_drawn"]
                      for name in ("seq_a", "seq_b")}
    assert drawn["a"] == drawn["b"]  # reproducible
    assert drawn["a"]["seq_a"] != drawn["a"]["seq_b"]  # per sequence
    for name in ("seq_a", "seq_b"):  # every chunk rendered with its sequence's draw
        w, h = drawn["a"][name]["camera"]["resolution"]
        assert check_output(tmp_path / "a")[1] == []
        assert read_exr(tmp_path / "a" / name / "exr" / "000007.exr")["depth.Z"].shape == (h, w)


def test_a_batch_chunk_writes_what_render_writes(dataset, tmp_path):
    """One frame loop (render/pipeline/frame_loop.py): the same frames from `batch` (chunks of
    3) and from `render` are the same files; ground truth and annotations bit for bit, the RGB
    within the float-atomics bound of the README, the camera images (per-frame sensor seed,
    vignetting) within one DN of it."""
    from PIL import Image

    from render import render_sequence
    from scenes.sequence.manifest_schema import CameraEffectsSpec, SensorSpec

    effects = CameraEffectsSpec(sensor=SensorSpec(vignetting=0.6, iso=800, jpeg_quality=None))
    settings = RenderSettings(width=32, height=24, spp=2, progress=False, video=False, camera_effects=effects,
                              denoise="none")
    assert run_batch(dataset, tmp_path / "batch", _options(render=settings, chunk=3), split="train")["failures"] == 0
    render_sequence(next((dataset / "seq_a").glob("*.yaml")), tmp_path / "render", settings)
    batch, single = tmp_path / "batch" / "seq_a", tmp_path / "render"

    def files(root):
        return {p.relative_to(root) for p in root.rglob("*") if p.is_file() and ".done" not in p.parts}

    names = files(batch) - {Path("meta.json")}
    assert names == files(single) - {Path("meta.json")}
    assert {p for p in names if p.parts[0] == "camera"} and {p for p in names if p.parts[0] == "annotations"}
    for name in sorted(names):
        a, b = batch / name, single / name
        if name.suffix == ".exr":
            ea, eb = read_exr(a), read_exr(b)
            assert ea.keys() == eb.keys()
            for channel in ea:
                if channel in ("R", "G", "B"):
                    np.testing.assert_allclose(ea[channel], eb[channel], atol=2.4e-7, rtol=0, err_msg=f"{name}")
                else:
                    np.testing.assert_array_equal(ea[channel], eb[channel], err_msg=f"{name} {channel}")
        elif name.parts[0] in ("camera", "rgb"):
            diff = np.abs(np.asarray(Image.open(a), np.int16) - np.asarray(Image.open(b), np.int16))
            assert diff.max() <= 1, f"{name}: {diff.max()} DN apart"
        elif name.suffix == ".json":  # seconds differ from run to run
            ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
            assert {k: v for k, v in ja.items() if k != "timings"} == {k: v for k, v in jb.items() if k != "timings"}
        else:
            assert a.read_bytes() == b.read_bytes(), name
    assert check_output(single)[1] == []
    (single / "camera" / "000001.png").unlink()  # check knows the camera images
    (single / "camera" / "000002.png").write_bytes(b"\x89PNG not really")
    assert sorted(check_output(single)[1]) == ["render: frame 1: camera/000001.png missing",
                                               "render: frame 2: camera/000002.png corrupt (UnidentifiedImageError)"]
