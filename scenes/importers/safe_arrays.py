"""Reading .npy and .npz files from elsewhere with every declared size checked before anything
is allocated: a header may claim a terabyte, an npz may hide a 6 GiB member the reader never
uses. Only the members asked for are read; each must be a numeric array whose header's shape
and dtype fit the bytes the member holds (and at most MAX_ARRAY_BYTES); object arrays are not
read (they would be pickles)."""
import zipfile
from pathlib import Path

import numpy as np

from scenes.errors import InputError

MAX_ARRAY_BYTES = 8 * 2 ** 30  # far past any model, motion or annotation array this project reads


def _checked_header(fh, available, path, field):
    """(shape, dtype) of the .npy stream at fh whose payload may be at most `available` bytes
    once the header is read; InputError naming the file and member otherwise."""
    start = fh.tell() if hasattr(fh, "tell") else 0
    try:
        version = np.lib.format.read_magic(fh)
        reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = reader(fh)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"not a .npy array ({exc})", file=path, field=field) from None
    if dtype.hasobject:
        raise InputError("is an object array (a pickle), which is not read", file=path, field=field)
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    header = (fh.tell() if hasattr(fh, "tell") else 0) - start
    if nbytes > MAX_ARRAY_BYTES or nbytes > available - header:
        raise InputError(f"declares {nbytes} bytes ({shape} {dtype}) but holds {max(available - header, 0)}",
                         file=path, field=field)
    return shape, dtype


def load_npy(path):
    """A numeric .npy file, its header checked against the file's size first."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            _checked_header(fh, size, path, None)
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"cannot read the .npy ({exc})", file=path) from None


def _object_member(fh, path, key):
    """An object member (np.savez of dicts: GRAB) through the numpy-only unpickler: its plain
    data, a 0-d array's one object unwrapped."""
    from scenes.importers.safe_pickle import NumpyOnlyUnpickler, plain_data

    version = np.lib.format.read_magic(fh)
    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    reader(fh)
    import pickle

    try:
        value = NumpyOnlyUnpickler(fh, encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, IndexError, OverflowError,
            KeyError, MemoryError, RecursionError) as exc:
        raise InputError(f"an object member that is not numpy-only data ({' '.join(str(exc).split())[:160]})",
                         file=path, field=key) from None
    if isinstance(value, np.ndarray) and value.dtype.hasobject and value.ndim == 0:
        value = value.item()
    return plain_data(value, path, key)


def load_npz(path, keys=None, skip_objects=False, objects=False):
    """{member: array} of an .npz: the `keys` asked for (those it has), else every member; each
    header checked against the member's declared uncompressed size before it is read (zipfile
    reads no further than that size). skip_objects: leave object arrays out instead of refusing;
    objects: read them through the numpy-only unpickler (scenes/importers/safe_pickle.py)."""
    path = Path(path)
    out = {}
    try:
        with zipfile.ZipFile(path) as archive:
            members = {info.filename[:-4]: info for info in archive.infolist() if info.filename.endswith(".npy")}
            for key in members if keys is None else [k for k in keys if k in members]:
                info = members[key]
                with archive.open(info) as fh:
                    try:
                        _checked_header(fh, info.file_size, path, key)
                    except InputError as exc:
                        if objects and "object array" in str(exc):
                            with archive.open(info) as again:
                                out[key] = _object_member(again, path, key)
                            continue
                        if skip_objects and "object array" in str(exc):
                            continue
                        raise
                with archive.open(info) as fh:
                    out[key] = np.lib.format.read_array(fh, allow_pickle=False)
    except InputError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:  # not a zip, truncated, bad member
        raise InputError(f"cannot read the .npz ({type(exc).__name__}: {exc})", file=path) from None
    return out
