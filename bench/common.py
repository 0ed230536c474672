"""Shared set-up for benchmarks: scratch folders, the demo sequence in one, machine facts."""
import atexit
import os
import platform
import shutil
import tempfile
from pathlib import Path


def scratch_dir(prefix="hsi-bench-"):
    """A temporary folder, removed when the benchmark's process exits: runs leave nothing behind."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def demo_sequence(frames=120):
    from scenes.demo import write_demo_sequence

    folder = scratch_dir()
    return write_demo_sequence(folder / "sequence", frames=frames), folder


def machine():
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()}


def rss_mib():
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
