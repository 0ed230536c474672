"""Load pickles that may hold only numpy arrays, scalars, strings and containers.

Plain `pickle.load` runs arbitrary code from the file; TRUMANS segments and SMPL-X .pkl files
come from the internet, so only the classes needed to rebuild numpy arrays are allowed.
"""
import pickle

from scenes.errors import InputError

_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"), ("numpy", "float64"), ("numpy", "float32"),
    ("numpy", "int64"), ("numpy", "int32"), ("numpy", "uint32"), ("numpy", "bool_"),
    ("builtins", "set"), ("builtins", "frozenset"), ("collections", "OrderedDict"),
    # Official SMPL-X .pkl files store J_regressor as a scipy sparse matrix.
    ("scipy.sparse._csc", "csc_matrix"), ("scipy.sparse.csc", "csc_matrix"),
    ("scipy.sparse._csr", "csr_matrix"), ("scipy.sparse.csr", "csr_matrix"),
}


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: only numpy data is allowed")


def load_numpy_pickle(path):
    try:
        with open(path, "rb") as fh:
            return _NumpyOnlyUnpickler(fh, encoding="latin1").load()
    except FileNotFoundError:
        raise InputError("file not found", file=path) from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise InputError(f"not a numpy-only pickle ({exc})", file=path) from None
