"""Pickles and object .npy files that numpy 1.23 through 2.x read alike. numpy 2 pickles an
array through `numpy._core.multiarray._reconstruct`, a module numpy < 1.26 lacks (TRUMANS'
environment pins numpy 1.23); here every array is pickled as `numpy.array(values, dtype)` (an
empty one as `numpy.ndarray(shape, dtype)`), names that every numpy has, with its values as
plain Python numbers (exact: float64 by value, float32 and integers round-trip through Python's
float and int), and a numpy scalar as its Python value."""
import io
import pickle

import numpy as np

from scenes.io_utils import atomic_path

PROTOCOL = 4  # what np.save uses for object arrays


class _PortablePickler(pickle.Pickler):
    def reducer_override(self, obj):
        if isinstance(obj, np.ndarray):
            if obj.size == 0:
                return np.ndarray, (obj.shape, obj.dtype.str)
            values = obj.item() if obj.dtype.kind == "O" and obj.ndim == 0 else obj.tolist()
            return np.array, (values, obj.dtype.str)
        return NotImplemented


def _plain(obj):
    """Numpy scalars inside dicts, lists and tuples as their Python values."""
    if isinstance(obj, dict):
        return {_plain(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_plain(v) for v in obj)
    return obj.item() if isinstance(obj, np.generic) else obj


def dumps(obj):
    """Pickle bytes of `obj` (dicts, lists, arrays, scalars) without numpy-version-bound names."""
    buffer = io.BytesIO()
    _PortablePickler(buffer, protocol=PROTOCOL).dump(_plain(obj))
    return buffer.getvalue()


def write_pickle(path, obj):
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(dumps(obj))


def write_object_npy(path, obj):
    """A .npy holding one pickled object (a 0-d object array, as the TRUMANS release stores its
    dicts): np.load(path, allow_pickle=True).item() gives `obj` back."""
    array = np.empty((), dtype=object)
    array[()] = obj
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, np.lib.format.header_data_from_array_1_0(array))
        fh.write(dumps(array))
