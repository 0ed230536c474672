"""Run hsi-render's readers in subprocesses without paying Python's start-up each time: one server
process imports the readers once, then forks a child per run. Each child is a process of its own
(its own address-space limit, exit status, signal), with its stdout and stderr in files, and is
killed past its time limit. The server is started fresh (no Mitsuba, no BLAS threads in it, so
forking is safe) and stopped by the test that made it.

Protocol, one JSON object per line: the test writes {"id", "argv", "cwd", "stdout", "stderr",
"memory", "seconds"} to the server's stdin; the server answers {"id", "status", "timed_out"}
(status: the exit code, or minus the signal that ended the child).
"""
import importlib
import json
import os
import resource
import subprocess
import sys
import threading
import time
from concurrent.futures import Future
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRELOAD = ("numpy", "scipy.sparse", "yaml", "PIL.Image", "OpenEXR", "pyarrow.parquet", "trimesh", "render.cli.main",
           "render.view.site", "render.output.index", "render.output.check", "render.export.bop", "render.export.hmr",
           "render.export.coco", "render.export.trumans", "render.export.gltf", "scenes.importers.trumans",
           "scenes.assembler")


def _child(request):
    """In the forked child: limits, files, then the command; never returns."""
    status = 1
    try:
        os.chdir(request["cwd"])
        resource.setrlimit(resource.RLIMIT_AS, (request["memory"], request["memory"]))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        for fd, path in ((1, request["stdout"]), (2, request["stderr"])):
            target = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(target, fd)
            os.close(target)
        argv = request["argv"]
        if argv[0] == "-c":  # a script, as `python -c SCRIPT ARGS`
            sys.argv = ["-c", *argv[2:]]
            exec(compile(argv[1], "<script>", "exec"), {"__name__": "__main__"})
            status = 0
        else:
            from render.cli.main import main

            status = main(argv) or 0
    except SystemExit as exc:
        status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # noqa: BLE001  (a traceback is what the test looks for)
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def _wait(pid, seconds):
    """(status, timed_out) of child pid: its exit code or minus its signal."""
    deadline = time.monotonic() + seconds
    while True:
        done, code = os.waitpid(pid, os.WNOHANG)
        if done:
            return (-os.WTERMSIG(code) if os.WIFSIGNALED(code) else os.WEXITSTATUS(code)), False
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            return -9, True
        time.sleep(0.01)


def serve():
    for module in PRELOAD:
        importlib.import_module(module)
    lock = threading.Lock()

    def answer(request, pid):
        status, timed_out = _wait(pid, request["seconds"])
        with lock:
            print(json.dumps({"id": request["id"], "status": status, "timed_out": timed_out}), flush=True)

    threads = []
    for line in sys.stdin:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _child(request)
        thread = threading.Thread(target=answer, args=(request, pid))
        thread.start()
        threads.append(thread)
    for thread in threads:
        thread.join()


class Result:
    """What subprocess.run would give: returncode, stdout, stderr."""

    def __init__(self, returncode, stdout, stderr, timed_out):
        self.returncode, self.stdout, self.stderr, self.timed_out = returncode, stdout, stderr, timed_out


class ForkRunner:
    """The test's side: run(argv, cwd) -> Result, from any thread; close() stops the server."""

    def __init__(self, memory, seconds):
        env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        self.process = subprocess.Popen([sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        text=True, cwd=ROOT, env=env)
        self.memory, self.seconds = memory, seconds
        self.pending, self.lock, self.count = {}, threading.Lock(), 0
        self.reader = threading.Thread(target=self._answers, daemon=True)
        self.reader.start()

    def _answers(self):
        for line in self.process.stdout:
            answer = json.loads(line)
            with self.lock:
                future = self.pending.pop(answer["id"])
            future.set_result(answer)

    def run(self, argv, cwd, logs):
        """argv: a CLI command line (`render.cli` arguments) or ["-c", SCRIPT, ARGS...]; logs: a
        folder for the child's stdout and stderr (outside what the test watches)."""
        with self.lock:
            self.count += 1
            key, future = self.count, Future()
            self.pending[key] = future
        logs = Path(logs)
        logs.mkdir(parents=True, exist_ok=True)
        out, err = logs / f"{key}.out", logs / f"{key}.err"
        request = {"id": key, "argv": [str(a) for a in argv], "cwd": str(cwd), "stdout": str(out),
                   "stderr": str(err), "memory": self.memory, "seconds": self.seconds}
        with self.lock:
            self.process.stdin.write(json.dumps(request) + "\n")
            self.process.stdin.flush()
        answer = future.result(timeout=self.seconds + 60)
        return Result(answer["status"], out.read_text(errors="replace"), err.read_text(errors="replace"),
                      answer["timed_out"])

    def close(self):
        self.process.stdin.close()
        self.process.wait(timeout=120)
        self.reader.join(timeout=10)


if __name__ == "__main__":
    serve()
