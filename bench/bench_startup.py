"""#30: start-up of the command line, each in a fresh interpreter (median of 5): `hsi-render
--help`, the imports a `preview` makes before its first frame, and what importing colour-science
costs (the reason the sRGB encoding is written out in render/output/writers.py)."""
import statistics
import subprocess
import sys
from pathlib import Path

from bench.common import machine

ROOT = Path(__file__).resolve().parents[1]
RUNS = 5
TIMED = "import time; t = time.perf_counter(); {imports}; print(time.perf_counter() - t)"


def _seconds(code):
    runs = []
    for _ in range(RUNS):
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
        runs.append(float(out.stdout.strip().splitlines()[-1]))
    return statistics.median(runs)


def _help_seconds():
    runs = []
    for _ in range(RUNS):
        code = "import time, subprocess, sys; t = time.perf_counter(); subprocess.run([sys.executable, '-m', " \
               "'render.cli', '--help'], capture_output=True, check=True); print(time.perf_counter() - t)"
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
        runs.append(float(out.stdout.strip()))
    return statistics.median(runs)


def run():
    preview = _seconds(TIMED.format(imports="import render.cli.main, render.pipeline.sequence"))
    colour = _seconds(TIMED.format(imports="import colour"))
    return {"machine": machine(), "help_s": _help_seconds(), "preview_imports_s": preview,
            "colour_import_s": colour, "preview_imports_with_colour_s_estimate": preview + colour, "runs": RUNS}
