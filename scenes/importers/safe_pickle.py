"""Load pickles that may hold only numpy arrays, scalars, strings, containers and scipy sparse
matrices.

Plain `pickle.load` runs arbitrary code from the file; TRUMANS segments and SMPL-X .pkl files
come from the internet, so only the classes needed to rebuild numpy arrays are allowed. The
released SMPL/SMPL-X .pkl files are Python 2 pickles (protocol 2, byte strings read as latin-1)
naming modules by their old paths (`numpy.core.multiarray`, `scipy.sparse.csc`): each allowed
name maps to today's object here, so no deprecated module is imported.
"""
import copyreg
import pickle

import numpy as np
import scipy.sparse

from scenes.errors import InputError

_RECONSTRUCT = np.ndarray.__reduce__(np.zeros(1))[0]   # numpy's array rebuilder, wherever it lives
_SCALAR = np.float64(0).__reduce__()[0]

_ALLOWED = {
    "ndarray": np.ndarray, "dtype": np.dtype, "_reconstruct": _RECONSTRUCT, "scalar": _SCALAR,
    "array": np.array,  # hsi-render's own portable pickles (render/export/portable_pickle.py)
    "float64": np.float64, "float32": np.float32, "int64": np.int64, "int32": np.int32,
    "uint32": np.uint32, "bool_": np.bool_, "set": set, "frozenset": frozenset,
    "OrderedDict": __import__("collections").OrderedDict,
    "csc_matrix": scipy.sparse.csc_matrix, "csr_matrix": scipy.sparse.csr_matrix,
    "_reconstructor": copyreg._reconstructor, "object": object,  # protocol 0/1 objects
}
_MODULES = {
    "numpy": {"ndarray", "array", "dtype", "float64", "float32", "int64", "int32", "uint32", "bool_"},
    "numpy.core.multiarray": {"_reconstruct", "scalar"}, "numpy._core.multiarray": {"_reconstruct", "scalar"},
    "builtins": {"set", "frozenset", "object"}, "__builtin__": {"set", "frozenset", "object"},
    "collections": {"OrderedDict"}, "copyreg": {"_reconstructor"}, "copy_reg": {"_reconstructor"},
    "scipy.sparse": {"csc_matrix", "csr_matrix"},
    "scipy.sparse.csc": {"csc_matrix"}, "scipy.sparse._csc": {"csc_matrix"},
    "scipy.sparse.csr": {"csr_matrix"}, "scipy.sparse._csr": {"csr_matrix"},
}


class NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if name in _MODULES.get(module, ()):
            return _ALLOWED[name]
        hint = " (a chumpy object: convert the file with smplx's tools/clean_ch.py)" if module.startswith("chumpy") else ""
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: only numpy data is allowed{hint}")


def load_numpy_pickle(path):
    try:
        with open(path, "rb") as fh:
            return NumpyOnlyUnpickler(fh, encoding="latin1").load()
    except FileNotFoundError:
        raise InputError("file not found", file=path) from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, IndexError) as exc:
        raise InputError(f"not a numpy-only pickle ({exc})", file=path) from None


def sparse_to_dense(matrix):
    """A scipy sparse matrix as a dense array, also one unpickled from an old scipy (its state
    is `data`, `indices`, `indptr`, `_shape`, which today's methods may not all accept)."""
    try:
        return np.asarray(matrix.toarray())
    except AttributeError:
        kind = scipy.sparse.csc_matrix if isinstance(matrix, scipy.sparse.csc_matrix) else scipy.sparse.csr_matrix
        state = matrix.__dict__
        return kind((state["data"], state["indices"], state["indptr"]), shape=tuple(state["_shape"])).toarray()
