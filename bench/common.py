"""Shared set-up for benchmarks: the demo sequence in a temporary folder, machine facts."""
import os
import platform
import tempfile
from pathlib import Path


def demo_sequence(frames=120):
    from scenes.demo import write_demo_sequence

    folder = Path(tempfile.mkdtemp(prefix="hsi-bench-"))
    return write_demo_sequence(folder / "sequence", frames=frames), folder


def machine():
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()}


def rss_mib():
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
