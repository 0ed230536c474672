"""Atomic writes, safe names and output-folder confinement: a file appears under its final name
only once it is complete, only inside the folder it was meant for, under a name we vetted."""
import contextlib
import errno
import json
import os
import re
import shutil
import threading
from pathlib import Path

import numpy as np

from scenes.errors import InputError

_TMP_RE = re.compile(r"^\..+\.tmp-(\d+)(\.[^.]*)?$")
_active = set()          # temporaries being written now (any thread), for clean-up on a signal
_active_lock = threading.Lock()


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary sibling path; rename it to `path` on success, delete it on failure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")
    with _active_lock:
        _active.add(tmp)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            raise InputError("no space left on the device; nothing half-written was kept", file=path) from None
        raise
    finally:
        with _active_lock:
            _active.discard(tmp)


class Stopped(BaseException):
    """A stop signal (SIGTERM/SIGINT) seen at a safe point: raised between frames, never from
    the signal handler itself (which would land inside a Mitsuba call and come out garbled)."""

    def __init__(self, signal_name):
        super().__init__(signal_name)
        self.signal_name = signal_name


_stop_signal = []


def request_stop(signal_name):
    if not _stop_signal:
        _stop_signal.append(signal_name)


def check_stop():
    """Raise Stopped if a stop signal arrived: long loops call this once per unit of work."""
    if _stop_signal:
        raise Stopped(_stop_signal[0])


def remove_active_temporaries():
    """Delete the temporaries still being written (a signal is ending the process)."""
    with _active_lock:
        pending = list(_active)
    for tmp in pending:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return pending


def pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def sweep_temporaries(out_dir):
    """Remove `.name.tmp-PID.ext` files whose writer process is dead (a live one, e.g. another
    run's worker, is still writing them)."""
    removed = []
    for path in Path(out_dir).rglob(".*.tmp-*"):
        match = _TMP_RE.match(path.name)
        if match is None or pid_alive(int(match.group(1))):
            continue
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path)
    return removed


def write_json(path, data):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2))


def save_npz(path, compressed=True, **arrays):
    """An .npz written atomically (compressed unless asked otherwise)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def write_text(path, text):
    with atomic_path(path) as tmp:
        tmp.write_text(text)


# One rule for every name that becomes part of a file name (sequence, segment, object names).
SAFE_NAME = re.compile(r"^[A-Za-z0-9_@+=,-][A-Za-z0-9._@+=, -]{0,199}$")


def safe_name(name, *, what="name", file=None, field=None):
    """`name` if it can be one path component: letters, digits, `._@+=,- ` and spaces, no
    separators, not `.`/`..`, at most 200 characters, not starting with a dot or space."""
    text = str(name)
    if not SAFE_NAME.match(text) or text.strip(". ") == "" or text.endswith(" "):
        raise InputError(f"{what} {text!r} cannot be used as a file name (allowed: letters, digits, "
                         f"'._@+=,-' and spaces; no '/', no leading '.')", file=file, field=field)
    return text


def inside(root, path, *, file=None, field=None):
    """`path`, resolved, if it lies inside `root`; an error naming both otherwise."""
    root_r, path_r = Path(root).resolve(), Path(path).resolve()
    if path_r != root_r and root_r not in path_r.parents:
        raise InputError(f"{path_r} lies outside its folder {root_r} (a name or a link that leaves it)", file=file,
                         field=field)
    return path_r


def readable_inside(root, path):
    """`path` if it is a regular file of the output folder `root`: no link on the way from root
    to it, and its resolved path inside root (InputError otherwise). Readers of an output from
    elsewhere open files through this, so a link to a system file is never read, copied or served."""
    root, path = Path(root), Path(path)
    try:
        relative = path.relative_to(root)
    except ValueError:
        raise InputError(f"lies outside the output folder {root}", file=path) from None
    current = root
    for part in relative.parts:
        current = current / part
        if current.is_symlink():
            raise InputError("is a symbolic link: an output's readers follow none", file=current)
    inside(root, path, file=path)
    return path


def confined(root, *parts, what="name", file=None, field=None):
    """root/part/... where every part is one safe path component (safe_name) and the result
    lies inside root: how a name read from a file (a split, a sequence or instance name in
    meta.json or a manifest) becomes a path."""
    path = Path(root).joinpath(*(safe_name(p, what=what, file=file, field=field) for p in parts))
    inside(root, path, file=file, field=field)
    return path


def remove_if_holds_no_files(path):
    """Remove a folder this command created if bad input stopped it before any file was written
    (empty sub-folders aside): a failed command leaves nothing behind."""
    path = Path(path)
    if path.is_dir() and not any(p.is_file() or p.is_symlink() for p in path.rglob("*")):
        shutil.rmtree(path, ignore_errors=True)


def remove_written_folder(path):
    """Remove a folder this command created, with what it wrote, when bad input stopped it: a
    site or an export is whole or absent (a render keeps its finished frames instead)."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)


def check_output_folder(path, field="--out"):
    """The output folder can be created and written (checked before any work)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError("output folder is a file", file=path, field=field)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output folder ({exc.strerror})", file=path, field=field) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError("output folder is not writable", file=path, field=field)
    return path
