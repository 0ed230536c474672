"""`hsi-render batch`: a whole dataset, resumable, in parallel (process pool or Ray).

Work runs in two phases. `prepare` units plan each sequence's camera and write its labels,
cameras and annotations (a sequence-wide step); `chunk` units render (sequence, frames a..b)
by parameter updates of a Mitsuba scene their worker builds once per sequence. Each finished
chunk leaves a marker `DIR/<seq>/.done/chunk_AAAAAA_BBBBBB.json`, written last and atomically;
a re-run skips units whose marker exists and redoes the rest. Every file is written under a
temporary name and renamed, so a kill at any moment leaves no half-written file under a final
name (stale temporaries are swept at start). A unit that fails is recorded in
DIR/failures.json with its traceback and the batch goes on; a worker that dies is replaced and
its units are retried once.
"""
import contextlib
import gc
import json
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from scenes.engines.mitsuba_runtime import init_mitsuba
from scenes.errors import InputError
from scenes.io_utils import check_stop, safe_name, sweep_temporaries, write_json

from ..output.dataset import read_failures
from ..output.frame_writer import FrameWriter
from ..output.layout import BatchFiles, SequenceFiles
from ..output.records import merge_instance_records
from .frame import FrameRenderer
from .frame_loop import render_frames
from .sequence import prepare_sequence, reopen_prepared, sequence_meta
from .settings import RenderSettings

log = logging.getLogger("hsi-render.batch")


@dataclass(frozen=True)
class Unit:
    kind: str           # "prepare" | "chunk"
    manifest: str
    name: str
    start: int = 0
    stop: int = 0

    @property
    def label(self):
        return f"{self.name}[{self.start}:{self.stop}]" if self.kind == "chunk" else f"{self.name}:prepare"


@dataclass
class BatchOptions:
    """How to render (the same settings as `render`) and how to schedule it."""
    render: RenderSettings = field(default_factory=RenderSettings)
    chunk: int = 30
    workers: int | None = None  # local: worker processes (None: 1); Ray: a cap on tasks in flight (None: none)
    recycle: int = 4          # sequences per worker process before it is replaced (Mitsuba leaks per load)
    force: bool = False
    progress: bool = True


def discover(dataset, split="all"):
    """Manifest paths under a folder (recursively) or listed in an index file (one per line, or
    a JSON list), filtered by their split tag."""
    dataset = Path(dataset)
    if dataset.is_dir():
        candidates = sorted(p for p in dataset.rglob("*") if p.suffix in (".yaml", ".yml", ".json") and p.is_file())
    elif dataset.is_file():
        text = dataset.read_text()
        entries = json.loads(text) if dataset.suffix == ".json" else [l.strip() for l in text.splitlines() if l.strip()]
        candidates = [(dataset.parent / e).resolve() for e in entries]
    else:
        raise InputError("dataset folder or index file not found", file=dataset)
    manifests, invalid = [], []
    for path in candidates:
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            invalid.append((path, f"cannot read manifest ({type(exc).__name__}: {exc})"))
            continue
        try:
            data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
        except (json.JSONDecodeError, yaml.YAMLError, RecursionError) as exc:
            invalid.append((path, "manifest does not parse: " + (" ".join(str(exc).split()) if not isinstance(
                exc, RecursionError) else "nested too deeply")))
            continue
        if not isinstance(data, dict) or data.get("format") != "hsi-render/sequence-1":
            continue  # another kind of file (a config, an index): not a sequence
        if split != "all" and data.get("split", "none") != split:
            continue
        try:
            name = safe_name(data.get("name"), what="sequence name", file=path, field="name")
            frames = int(data["frames"])
        except (InputError, KeyError, TypeError, ValueError) as exc:
            invalid.append((path, str(exc) if isinstance(exc, InputError) else f"bad 'name'/'frames' ({exc})"))
            continue
        manifests.append((path.resolve(), name, frames))
    names = [n for _, n, _ in manifests]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"two sequences are named '{dup}': output folders would collide", file=dataset)
    return manifests, invalid


def _marker(out_dir, unit):
    files = SequenceFiles(Path(out_dir) / unit.name)
    return files.chunk_marker(unit.start, unit.stop) if unit.kind == "chunk" else files.prepare_marker


def plan_units(manifests, out_dir, options):
    prepare, chunks = [], []
    for path, name, frames in manifests:
        prepare.append(Unit("prepare", str(path), name))
        for a in range(0, frames, options.chunk):
            chunks.append(Unit("chunk", str(path), name, a, min(a + options.chunk, frames)))
    if options.force:
        return prepare, chunks
    todo = lambda units: [u for u in units if not _marker(out_dir, u).is_file()]  # noqa: E731
    return todo(prepare), todo(chunks)


@contextlib.contextmanager
def output_lock(out_dir):
    """One batch per output folder: a second run refuses at once instead of rendering the same
    units and sweeping the first run's files. The lock dies with its process (flock)."""
    import fcntl

    fh = open(BatchFiles(out_dir).lock, "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        owner = fh.read().strip() or "?"
        fh.close()
        raise InputError(f"another hsi-render batch (pid {owner}) is writing to this folder; wait for it "
                         f"to finish or use another --out", file=out_dir, field="--out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(str(os.getpid()))
    fh.flush()
    try:
        yield
    finally:
        fh.close()


# ---- worker side --------------------------------------------------------------------------

_worker_state = {}


def _die_with_parent(parent=None):
    """A worker must not outlive the batch: the kernel kills it when its parent dies (Linux
    PR_SET_PDEATHSIG), and a watcher thread exits if it is re-parented (other systems, or a
    parent that died before the signal was armed). parent: the batch's pid, as the batch saw it
    (a worker started just after its parent died reads its new parent from getppid; that one
    once lived on). Orphaned workers once ran for 14+ minutes."""
    parent = os.getppid() if parent is None else parent
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="hsi-parent-watch", daemon=True).start()


def _init_worker(options, threads, parent=None):
    _die_with_parent(parent)
    _worker_state.clear()
    _worker_state["options"] = options
    _worker_state["threads"] = threads
    # Dr.Jit's thread count must be set before the first scene of the process (cores / workers).
    try:
        init_mitsuba(options.render.variant, threads)
    except Exception as exc:  # reported by each unit, not as a broken pool
        _worker_state["init_error"] = exc


def _settings(options, threads):
    return replace(options.render, threads=threads, progress=False, video=False)


def _prepare(unit, out_dir, settings):
    """The sequence-wide step of prepare_sequence (cameras, labels, annotations, depth scale)
    and its meta.json, which the chunks reopen; batch renders one view per sequence."""
    seq_dir = Path(out_dir) / unit.name
    prepared, _ = prepare_sequence(unit.manifest, seq_dir, settings, views_allowed=False)
    write_json(SequenceFiles(seq_dir).meta_json, sequence_meta(prepared))  # timings: merged from the chunks
    return prepared.assembler.frames


def _chunk(unit, out_dir, settings):
    """Frames [start, stop) of a prepared sequence, by a renderer built once per sequence and
    worker; -> (frames, render seconds, set-up seconds, per-pass timings of these frames)."""
    seq_dir = Path(out_dir) / unit.name
    cached = _worker_state.get("sequence")
    setup_s = 0.0
    if cached is None or cached[0] != unit.manifest:
        if cached is not None:  # the previous sequence's scenes, before this one's are built
            _worker_state.pop("sequence")
            cached[2].close()
            cached = None
            gc.collect()
        t_setup = time.perf_counter()
        prepared, contacts = reopen_prepared(unit.manifest, seq_dir, settings)
        renderer = FrameRenderer(prepared.assembler, prepared.plan)  # the scene is built once per sequence
        view = prepared.views[0].name
        renderer.set_cameras(prepared.cameras[view])  # flow projects into the neighbouring frames' cameras
        writer = FrameWriter(prepared.plan.output, {seq_dir: (prepared.depth_range or {}).get(view)},
                             renderer.timings.write)
        cached = (unit.manifest, renderer, writer, prepared, contacts)
        _worker_state["sequence"] = cached
        setup_s = time.perf_counter() - t_setup
    _, renderer, writer, prepared, contacts = cached
    timings = renderer.timings
    before = {k: len(v) for k, v in vars(timings).items()}
    render_frames(prepared, renderer, writer, {prepared.views[0].name: seq_dir}, range(unit.start, unit.stop),
                  contacts)
    writer.flush()
    per_pass = {k: [float(x) for x in v[before[k]:]] for k, v in vars(timings).items()}  # this chunk's frames
    render_s = sum(sum(per_pass[k]) for k in ("update", "ground_truth", "rgb"))
    return unit.stop - unit.start, render_s, setup_s, per_pass


def run_unit(unit, out_dir, options=None, threads=None):
    """Run one unit; returns a result dict (never raises: failures are data)."""
    options = options or _worker_state["options"]
    threads = threads if threads is not None else _worker_state.get("threads")
    t0, cpu0 = time.perf_counter(), time.process_time()
    where = {"node": _worker_state.get("node", "local"), "pid": os.getpid()}
    try:
        if "init_error" in _worker_state:
            raise _worker_state["init_error"]
        settings = _settings(options, threads)
        frames, render_s, setup_s, per_pass = 0, 0.0, 0.0, None
        if unit.kind == "prepare":
            _prepare(unit, out_dir, settings)
            # Its scenes must be gone before this worker path-traces: Dr.Jit traces every live
            # Shape into each call (bench/RESULTS.md).
            gc.collect()
        else:
            frames, render_s, setup_s, per_pass = _chunk(unit, out_dir, settings)
        write_json(_marker(out_dir, unit), {"unit": asdict(unit), "seconds": time.perf_counter() - t0,
                                            "timings": per_pass, "node": where["node"]})
        return {"unit": asdict(unit), "ok": True, "frames": frames, "render_s": render_s, "setup_s": setup_s,
                "scene_built": unit.kind == "chunk" and setup_s > 0, "seconds": time.perf_counter() - t0,
                "cpu_s": time.process_time() - cpu0, **where}
    except Exception as exc:
        return {"unit": asdict(unit), "ok": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(), "seconds": time.perf_counter() - t0,
                "cpu_s": time.process_time() - cpu0, **where}


# ---- parent side --------------------------------------------------------------------------

class Progress:
    """The overall bar (frames/s, ETA) and a status line per finished unit with its sequence's
    progress, frames/s and ETA."""

    def __init__(self, total_frames, enabled, frames_per_sequence=None):
        self.bar = tqdm(total=total_frames, unit="frame", desc="batch", disable=not enabled, smoothing=0.1)
        self.enabled = enabled
        self.todo = dict(frames_per_sequence or {})
        self.done = {name: 0 for name in self.todo}
        self.started = {}

    def update(self, result):
        unit = result["unit"]
        self.bar.update(result.get("frames", 0))
        label = Unit(**unit).label
        status = "ok" if result["ok"] else f"FAILED ({result['error']})"
        message = f"{label}: {status} in {result['seconds']:.1f} s"
        name = unit["name"]
        if result["ok"] and result.get("frames"):
            self.started.setdefault(name, time.perf_counter() - result["seconds"])
            self.done[name] = self.done.get(name, 0) + result["frames"]
            elapsed = time.perf_counter() - self.started[name]
            rate = self.done[name] / max(elapsed, 1e-9)
            left = self.todo.get(name, self.done[name]) - self.done[name]
            message += (f"; {name}: {self.done[name]}/{self.todo.get(name, self.done[name])} frames, "
                        f"{rate:.2f} frames/s, ETA {left / max(rate, 1e-9):.0f} s")
        log.info(message)
        if self.enabled:
            self.bar.write(message)

    def close(self):
        self.bar.close()


def _run_local(units, out_dir, options, progress, results, nodes):
    """Process pool; a broken pool (a worker died) is rebuilt and its in-flight units retried once."""
    if not units:
        return
    workers = options.workers or 1
    threads = max(1, (os.cpu_count() or 1) // workers)
    nodes["local"] = {"cores": os.cpu_count() or 1, "slots": workers}
    # Recycling counts sequences: a worker takes about `recycle` sequences' worth of chunks.
    per_sequence = max(sum(1 for u in units if u.name == name) for name in {u.name for u in units})
    tasks_per_child = max(1, options.recycle * per_sequence)
    attempts = {u: 0 for u in units}
    queue = list(units)
    while queue:
        # spawn, not fork: forking a process whose Dr.Jit thread pool is running is unsafe.
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(options, threads, os.getpid()),
                                   max_tasks_per_child=tasks_per_child)
        futures = {}
        try:
            while queue or futures:
                while queue and len(futures) < workers * 2:
                    unit = queue.pop(0)
                    attempts[unit] += 1
                    futures[pool.submit(run_unit, unit, out_dir)] = unit
                done, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
                check_stop()
                for future in done:
                    unit = futures.pop(future)
                    result = future.result()
                    results.append(result)
                    progress.update(result)
        except BrokenProcessPool:
            lost = list(futures.values())
            for unit in lost:
                if attempts[unit] < 2:
                    log.warning("worker died; retrying %s", unit.label)
                    queue.insert(0, unit)
                else:
                    result = {"unit": asdict(unit), "ok": False, "error": "worker process died (twice)",
                              "traceback": "", "seconds": 0.0}
                    results.append(result)
                    progress.update(result)
        except BaseException:  # SIGTERM/SIGINT in the parent: stop now, not after the running units
            _kill_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _kill_workers(pool):
    for process in list(getattr(pool, "_processes", {}).values()):
        with contextlib.suppress(Exception):
            process.kill()
            process.join(2)


def _run_ray(units, out_dir, options, address, progress, results, nodes):
    """Units as Ray tasks, each asking for the CPUs it uses (--threads, default 1) and the GPU of
    a cuda_* variant; a sequence's chunks prefer the node that built its scene. A task lost with
    its node is retried by Ray (RAY_TASK_RETRIES), on another node."""
    import ray

    ray.init(address=None if address in (None, "local") else address, ignore_reinit_error=True,
             include_dashboard=False, log_to_driver=False)
    try:
        scheduler = _RayScheduler(ray, units, out_dir, options)
        for node in ray.nodes():
            cores = int(node.get("Resources", {}).get("CPU", 0))
            if node.get("Alive") and cores:
                nodes[node["NodeID"]] = {"cores": cores, "slots": max(1, cores // scheduler.threads),
                                         "address": node.get("NodeManagerAddress")}
        scheduler.run(progress, results)
    finally:
        ray.shutdown()


RAY_TASK_RETRIES = 2     # a unit whose node (or worker) dies is run again this many times
RAY_IN_FLIGHT = 2        # tasks submitted per task slot of the cluster: the next one waits on the node


class _RayScheduler:
    def __init__(self, ray, units, out_dir, options):
        self.ray, self.out_dir, self.options = ray, str(out_dir), options
        self.threads = options.render.threads or 1
        per_sequence = max(sum(1 for u in units if u.name == name) for name in {u.name for u in units})
        self.remote = ray.remote(num_cpus=self.threads, num_gpus=1 if options.render.variant.startswith("cuda") else 0,
                                 max_calls=options.recycle * per_sequence, max_retries=RAY_TASK_RETRIES)(_ray_unit)
        self.pending = {}
        for unit in units:
            self.pending.setdefault(unit.name, []).append(unit)
        self.home = {}        # sequence -> the node that last ran one of its units (its scene is built there)
        self.in_flight = {}   # ref -> unit
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)) // self.threads)
        self.capacity = RAY_IN_FLIGHT * slots if options.workers is None else min(options.workers, RAY_IN_FLIGHT * slots)

    def _next(self):
        """The next unit, in sequence order: a sequence's chunks go out one after another (a
        worker process holds one sequence's scene at a time), to its home node once its first
        unit found one; a sequence without a home gets one unit out, then the next sequence does."""
        busy = {u.name for u in self.in_flight.values()}
        names = [n for n in self.pending if self.pending[n]]
        for name in names:
            if name in self.home or name not in busy:
                return self.pending[name].pop(0)
        return self.pending[names[0]].pop(0) if names else None

    def _submit(self, unit):
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        home = self.home.get(unit.name)
        strategy = NodeAffinitySchedulingStrategy(home, soft=True) if home else "DEFAULT"
        ref = self.remote.options(scheduling_strategy=strategy).remote(unit, self.out_dir, self.options, self.threads)
        self.in_flight[ref] = unit

    def run(self, progress, results):
        while any(self.pending.values()) or self.in_flight:
            while len(self.in_flight) < self.capacity:
                unit = self._next()
                if unit is None:
                    break
                self._submit(unit)
            done, _ = self.ray.wait(list(self.in_flight), num_returns=1)
            unit = self.in_flight.pop(done[0])
            try:
                result = self.ray.get(done[0])
            except Exception as exc:  # retried RAY_TASK_RETRIES times and lost each time
                result = {"unit": asdict(unit), "ok": False, "error": f"ray task lost: {type(exc).__name__}: {exc}",
                          "traceback": "", "seconds": 0.0}
            if result.get("node"):
                self.home[unit.name] = result["node"]
            results.append(result)
            progress.update(result)


def _ray_unit(unit, out_dir, options, threads):
    """A unit in a Ray worker process, set up once per process (Dr.Jit's thread count is fixed
    by its first scene; the scene cache lives across the process's tasks)."""
    import ray

    if "options" not in _worker_state:
        _init_worker(options, threads)
        _worker_state["node"] = ray.get_runtime_context().get_node_id()
    return run_unit(unit, out_dir)


def node_figures(results, wall_s, cores_of_node):
    """Per node: frames, frames/s over the phase, busy fraction (task seconds / (wall x its task
    slots)); and the whole phase's CPU utilisation (CPU seconds / (wall x cores))."""
    per_node = {}
    for r in results:
        if "node" not in r:
            continue
        entry = per_node.setdefault(r["node"], {"frames": 0, "units": 0, "busy_s": 0.0, "cpu_s": 0.0})
        entry["frames"] += r.get("frames", 0)
        entry["units"] += 1
        entry["busy_s"] += r.get("seconds", 0.0)
        entry["cpu_s"] += r.get("cpu_s", 0.0)
    for node, entry in per_node.items():
        slots = cores_of_node.get(node, {}).get("slots", 1)
        entry["frames_per_s"] = entry["frames"] / wall_s if wall_s else 0.0
        entry["busy_fraction"] = entry["busy_s"] / (wall_s * slots) if wall_s else 0.0
        entry["cores"] = cores_of_node.get(node, {}).get("cores")
    cores = sum(c["cores"] for c in cores_of_node.values() if c.get("cores"))
    cpu = sum(entry["cpu_s"] for entry in per_node.values())
    return per_node, (cpu / (wall_s * cores) if wall_s and cores else None)


def disk_usage(path):
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


def run_batch(dataset, out_dir, options: BatchOptions, split="all", ray_address=None):
    """Render every sequence of a dataset. Returns the summary dict (summary['failures'] > 0 on failure)."""
    files = BatchFiles(out_dir)
    files.root.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(files.log)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False  # the log file and the progress bar report; no duplicate stderr lines
    try:
        with output_lock(files.root):
            try:
                sweep_temporaries(files.root)
                summary = _run_phases(dataset, files, options, split, ray_address)
                write_json(files.summary, summary)
                log.info("summary: %s", summary)
                return summary
            except BaseException:
                sweep_temporaries(files.root)  # what the killed workers were writing
                raise
    finally:  # also when the lock is refused: no handler is left on the logger
        log.removeHandler(handler)
        handler.close()


def _run_phases(dataset, files, options, split, ray_address):
    """Prepare units, then chunks (of the sequences whose prepare succeeded), then merges."""
    t0 = time.perf_counter()
    out_dir = files.root
    manifests, invalid = discover(dataset, split)
    prepare, chunks = plan_units(manifests, out_dir, options)
    total = sum(u.stop - u.start for u in chunks)
    log.info("%d sequences, %d prepare + %d chunk units to run (%d frames)", len(manifests), len(prepare),
             len(chunks), total)
    per_sequence = {}
    for u in chunks:
        per_sequence[u.name] = per_sequence.get(u.name, 0) + u.stop - u.start
    progress = Progress(total, options.progress, per_sequence)
    results = [{"unit": {"kind": "prepare", "manifest": str(path), "name": path.stem, "start": 0, "stop": 0},
                "ok": False, "error": error, "traceback": "", "seconds": 0.0} for path, error in invalid]
    for result in results:
        log.error("%s: %s", result["unit"]["manifest"], result["error"])
    nodes = {}
    runner = (lambda units: _run_ray(units, out_dir, options, ray_address, progress, results, nodes)) if ray_address \
        else (lambda units: _run_local(units, out_dir, options, progress, results, nodes))
    t_prepare = time.perf_counter()
    runner(prepare)
    t_chunks = time.perf_counter()
    failed = {r["unit"]["name"] for r in results if not r["ok"]}
    before = len(results)
    runner([u for u in chunks if u.name not in failed])  # no cameras/labels: nothing to render
    phases = {"prepare_s": t_chunks - t_prepare, "render_phase_s": time.perf_counter() - t_chunks}
    per_node, utilisation = node_figures(results[before:], phases["render_phase_s"], nodes)
    for node, figures in per_node.items():
        log.info("node %s: %d frames, %.2f frames/s, busy %.0f %%", node, figures["frames"], figures["frames_per_s"],
                 100 * figures["busy_fraction"])
    progress.close()
    failed = {r["unit"]["name"] for r in results if not r["ok"]}
    if "amodal" in options.render.passes:  # per-frame records -> annotations/instances.npz
        for name in {u.name for u in chunks} - failed:
            merge_instance_records(out_dir / name)
    _record_failures(files, results)
    # every sequence, resumed ones included: their earlier chunks' timings are on disk
    rendered = {name for _, name, _ in manifests} - failed
    timings = merge_timings([sequence_timings(out_dir / name) for name in sorted(rendered)])
    elapsed = time.perf_counter() - t0
    frames = sum(r.get("frames", 0) for r in results if r["ok"])
    failures = [r for r in results if not r["ok"]]
    return {"sequences": len(manifests), "frames_rendered": frames, "seconds": elapsed,
            "frames_per_s": frames / elapsed if elapsed else 0.0, "failures": len(failures),
            "failed_sequences": sorted({r["unit"]["name"] for r in failures}),
            "disk_bytes": disk_usage(out_dir), "workers": options.workers,
            "backend": "ray" if ray_address else "process-pool", **phases,
            "frame_render_s_total": sum(r.get("render_s") or 0.0 for r in results if r["ok"]),
            "scene_setup_s_total": sum(r.get("setup_s") or 0.0 for r in results if r["ok"]),
            "scene_builds": _scene_builds(results), "per_node": per_node, "cpu_utilisation": utilisation,
            "timings": timings}


def _scene_builds(results):
    """{sequence: how many times its chunks' scene was built} (once per worker process that
    rendered it: the placement keeps a sequence on one node)."""
    builds = {}
    for r in results:
        if r.get("ok") and r["unit"]["kind"] == "chunk":
            builds[r["unit"]["name"]] = builds.get(r["unit"]["name"], 0) + int(bool(r.get("scene_built")))
    return builds


def sequence_timings(seq_dir):
    """Per-pass timings of a batch-rendered sequence, merged over its chunks' markers (earlier
    runs' too, after a resume) and written into its meta.json as `render` writes them."""
    files = SequenceFiles(seq_dir)
    per_pass = {}
    for marker in files.chunk_markers():
        for key, values in (json.loads(marker.read_text()).get("timings") or {}).items():
            per_pass.setdefault(key, []).extend(values)
    merged = {k: {"mean_s": float(np.mean(v)) if v else 0.0, "total_s": float(np.sum(v)), "frames": len(v)}
              for k, v in per_pass.items()}
    meta_path = files.meta_json
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        meta["timings"] = merged
        write_json(meta_path, meta)
    return merged


def merge_timings(parts):
    """Per-pass {mean_s, total_s, frames} of several sequences as one."""
    out = {}
    for part in parts:
        for key, value in part.items():
            entry = out.setdefault(key, {"total_s": 0.0, "frames": 0})
            entry["total_s"] += value["total_s"]
            entry["frames"] += value["frames"]
    for entry in out.values():
        entry["mean_s"] = entry["total_s"] / entry["frames"] if entry["frames"] else 0.0
    return out


def _record_failures(files, results):
    """failures.json keeps earlier failures of sequences that did not succeed since."""
    path = files.failures
    previous = read_failures(path) if path.is_file() else []
    fixed = {(r["unit"]["name"], r["unit"]["kind"], r["unit"]["start"]) for r in results if r["ok"]}
    keep = [f for f in previous if (f["unit"]["name"], f["unit"]["kind"], f["unit"].get("start")) not in fixed]
    new = [{"unit": r["unit"], "error": r["error"], "traceback": r["traceback"]} for r in results if not r["ok"]]
    write_json(path, keep + new)


def print_summary(summary, stream=sys.stdout):
    gib = summary["disk_bytes"] / 2**30
    print(f"{summary['sequences']} sequence(s), {summary['frames_rendered']} frames in {summary['seconds']:.1f} s "
          f"({summary['frames_per_s']:.2f} frames/s), {summary['failures']} failed, {gib:.2f} GiB on disk",
          file=stream)
    if summary["failed_sequences"]:
        print("failed: " + ", ".join(summary["failed_sequences"]) + " (see failures.json)", file=stream)
