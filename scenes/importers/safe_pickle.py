"""Load pickles that may hold only numpy arrays, scalars, strings, containers and scipy sparse
matrices.

Plain `pickle.load` runs arbitrary code from the file; TRUMANS segments and SMPL-X .pkl files
come from the internet, so only the classes needed to rebuild numpy arrays are allowed. The
released SMPL/SMPL-X .pkl files are Python 2 pickles (protocol 2, byte strings read as latin-1)
naming modules by their old paths (`numpy.core.multiarray`, `scipy.sparse.csc`): each allowed
name maps to today's object here, so no deprecated module is imported.

Nothing but plain data leaves: scipy sparse matrices are rebuilt as per-load stand-ins that only
collect their state, which is then checked completely (format, dtypes, shape, every index and
pointer) and turned into a dense numpy array by numpy alone: scipy's C code trusts `indices` and
`indptr`, and a forged pair reads or writes outside its buffers. Each load gets its own
stand-ins and copyreg wrapper, so a pickle that sets attributes on what it was allowed to name
changes nothing for the rest of the process.
"""
import bz2
import copyreg
import gzip
import io
import lzma
import pickle
import struct
import zlib
from pathlib import Path

import numpy as np

from scenes.errors import InputError

_RECONSTRUCT = np.ndarray.__reduce__(np.zeros(1))[0]   # numpy's array rebuilder, wherever it lives
_SCALAR = np.float64(0).__reduce__()[0]

_ALLOWED = {
    "dtype": np.dtype, "scalar": _SCALAR,  # ndarray, _reconstruct, _reconstructor, sparse: per load (below)
    "array": np.array,  # hsi-render's own portable pickles (render/export/portable_pickle.py)
    "float64": np.float64, "float32": np.float32, "int64": np.int64, "int32": np.int32,
    "uint32": np.uint32, "bool_": np.bool_, "set": set, "frozenset": frozenset,
    "OrderedDict": __import__("collections").OrderedDict,
    "object": object,  # protocol 0/1 objects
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


MAX_SPARSE_ELEMENTS = 2 ** 26  # a dense SMPL-X J_regressor is 55 x 10,475 (576k); 64M is far past any model


MAX_ARRAY_BYTES = 2 ** 30  # an array a pickle asks to allocate: far past any model (SMPL-X's shapedirs: 100 MB)
MAX_PICKLE_BYTES = 4 * 2 ** 30  # a pickle file read whole into memory (its declared lengths then cannot
# reach past its real bytes: BINBYTES8 or FRAME declaring a terabyte asked a file read to allocate it)


def _checked_size(shape, dtype):
    try:
        dims = (int(shape),) if isinstance(shape, (int, np.integer)) else tuple(int(n) for n in shape)
        itemsize = np.dtype(dtype).itemsize
    except (TypeError, ValueError):
        raise pickle.UnpicklingError(f"an array of shape {shape!r} and dtype {dtype!r}") from None
    if any(n < 0 for n in dims) or int(np.prod(dims, dtype=object)) * itemsize > MAX_ARRAY_BYTES:
        raise pickle.UnpicklingError(f"an array of shape {dims} ({dtype}) is larger than {MAX_ARRAY_BYTES} bytes")
    return dims


class _BoundedArray(np.ndarray):
    """What `numpy.ndarray` means inside a pickle read here: the same array, its size checked
    before the allocation (a forged shape asked for a terabyte); a plain ndarray once loaded."""

    def __new__(cls, shape, dtype=float, *args, **kwargs):
        return np.ndarray.__new__(cls, _checked_size(shape, dtype), dtype, *args, **kwargs)


def _bounded_reconstruct(subtype, shape, dtype):
    """numpy's array rebuilder with its shape checked first (pickles call it with (0,) and set
    the real shape with its bytes; a forged shape would allocate before that)."""
    _checked_size(shape, dtype)
    return _RECONSTRUCT(subtype, shape, dtype)


class _SparseState:
    """What a pickled scipy sparse matrix's state rebuilds into here: its attributes, nothing run."""
    format = None


class _JoblibArrayState:
    """What joblib's NumpyArrayWrapper rebuilds into here: its attributes (shape, order, dtype,
    alignment); the array's bytes follow it in the file and are read by JoblibUnpickler."""


def _own_classes():
    """Fresh per load: what a pickle does to them stays with this load."""
    return {
        "csc_matrix": type("csc_matrix", (_SparseState,), {"format": "csc"}),
        "csr_matrix": type("csr_matrix", (_SparseState,), {"format": "csr"}),
        "_reconstructor": lambda cls, base, state: copyreg._reconstructor(cls, base, state),
        "ndarray": type("ndarray", (_BoundedArray,), {}),
        "_reconstruct": lambda subtype, shape, dtype: _bounded_reconstruct(subtype, shape, dtype),
        "NumpyArrayWrapper": type("NumpyArrayWrapper", (_JoblibArrayState,), {}),
    }


def _find_allowed(own, module, name, extra=None):
    if name in _MODULES.get(module, ()) or name in (extra or {}).get(module, ()):
        return own[name] if name in own else _ALLOWED[name]
    hint = " (a chumpy object: convert the file with smplx's tools/clean_ch.py)" if module.startswith("chumpy") else ""
    raise pickle.UnpicklingError(f"refusing to load {module}.{name}: only numpy data is allowed{hint}")


class NumpyOnlyUnpickler(pickle.Unpickler):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._own = _own_classes()

    def find_class(self, module, name):
        return _find_allowed(self._own, module, name)


class JoblibUnpickler(pickle._Unpickler):
    """A joblib `.p`/`.pkl` (joblib.dump): a pickle whose arrays are NumpyArrayWrapper records,
    each followed in the stream by the array's raw bytes (after one padding-length byte and its
    padding, in joblib >= 1.2). The same allowed names as NumpyOnlyUnpickler, plus the wrapper,
    which rebuilds into its attributes only; the bytes are read here with the shape and dtype
    checked first. Python's own unpickler: joblib hooks its BUILD opcode the same way."""
    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._own = _own_classes()

    def find_class(self, module, name):
        return _find_allowed(self._own, module, name, {"joblib.numpy_pickle": {"NumpyArrayWrapper"}})

    def load_build(self):
        pickle._Unpickler.load_build(self)
        if isinstance(self.stack[-1], _JoblibArrayState):
            self.stack[-1] = self._joblib_array(vars(self.stack[-1]))

    dispatch[pickle.BUILD[0]] = load_build

    def _joblib_array(self, state):
        shape, order, dtype = state.get("shape"), state.get("order", "C"), state.get("dtype")
        if not isinstance(dtype, np.dtype) or dtype.hasobject:
            raise pickle.UnpicklingError(f"a joblib array of dtype {dtype!r}: only numeric arrays are read")
        if not isinstance(shape, tuple) or order not in ("C", "F"):
            raise pickle.UnpicklingError(f"a joblib array of shape {shape!r} and order {order!r}")
        dims = _checked_size(shape, dtype)
        if state.get("numpy_array_alignment_bytes") is not None:
            padding = self.read(1)
            if len(padding) != 1:
                raise pickle.UnpicklingError("a joblib array's data is cut short")
            self.read(padding[0])
        nbytes = int(np.prod(dims, dtype=object)) * dtype.itemsize
        data = self.read(nbytes)
        if len(data) != nbytes:
            raise pickle.UnpicklingError(f"a joblib array of shape {dims} holds {len(data)} of its {nbytes} bytes")
        array = np.frombuffer(data, dtype=dtype).copy()
        return array.reshape(dims[::-1]).T if order == "F" else array.reshape(dims)


def _decompressed(raw):
    """joblib.dump(..., compress=...) files: zlib (joblib's default), gzip, bz2, xz/lzma by their
    magic (stdlib decoders, output bounded); anything else as it is."""
    if raw.startswith(b"x"):  # a zlib stream (a pickle starts with 0x80)
        out = zlib.decompressobj().decompress(raw, MAX_PICKLE_BYTES + 1)
    else:
        opener = next((o for magic, o in _COMPRESSED if raw.startswith(magic)), None)
        if opener is None:
            return raw
        with opener(io.BytesIO(raw)) as fh:
            out = fh.read(MAX_PICKLE_BYTES + 1)
    if len(out) > MAX_PICKLE_BYTES:
        raise InputError(f"decompresses past {MAX_PICKLE_BYTES} bytes")
    return out


_COMPRESSED = ((b"\x1f\x8b", lambda b: gzip.GzipFile(fileobj=b)), (b"BZh", bz2.BZ2File),
               (b"\xfd7zXZ", lzma.LZMAFile), (b"\x5d\x00\x00", lzma.LZMAFile))  # xz, then legacy .lzma


def load_numpy_pickle(path, sparse=True, joblib=False):
    """The pickle's content as plain data: dicts, lists, numpy arrays and scalars, strings; its
    sparse matrices as checked dense arrays (InputError naming the file otherwise). sparse=False:
    a sparse matrix anywhere is refused, naming its key (motions hold dense arrays only).
    joblib: the file is joblib.dump's (its arrays' bytes inline, maybe compressed)."""
    try:
        size = Path(path).stat().st_size
        if size > MAX_PICKLE_BYTES:
            raise InputError(f"a pickle of {size} bytes (at most {MAX_PICKLE_BYTES} are read)", file=path)
        raw = Path(path).read_bytes()
        if joblib:
            try:
                raw = _decompressed(raw)
            except InputError as exc:
                raise InputError(str(exc), file=path) from None
            except (OSError, EOFError, lzma.LZMAError, zlib.error) as exc:
                raise InputError(f"not a joblib file (a compressed stream that does not decode: {exc})",
                                 file=path) from None
        reader = JoblibUnpickler if joblib else NumpyOnlyUnpickler
        data = reader(io.BytesIO(raw), encoding="latin1").load()
    except FileNotFoundError:
        raise InputError("file not found", file=path) from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, IndexError, OverflowError,
            KeyError, struct.error) as exc:  # Python's own unpickler (joblib files) raises the last two
        raise InputError(f"not a numpy-only pickle ({' '.join(str(exc).split())[:200]})", file=path) from None
    except MemoryError:
        raise InputError("not a numpy-only pickle (it asks for more memory than the machine has)", file=path) from None
    except RecursionError:
        raise InputError("not a numpy-only pickle (its containers nest too deeply)", file=path) from None
    try:
        return _plain(data, path, "", sparse)
    except RecursionError:
        raise InputError("its containers nest too deeply to be data", file=path) from None


def plain_data(value, path, where=""):
    """What a NumpyOnlyUnpickler loaded, as plain data (sparse matrices refused)."""
    try:
        return _plain(value, path, where, sparse=False)
    except RecursionError:
        raise InputError("its containers nest too deeply to be data", file=path) from None


def _plain(value, path, where, sparse=True):
    """Sparse stand-ins inside dicts, lists and tuples replaced by their checked dense arrays."""
    if isinstance(value, _SparseState):
        if not sparse:
            raise InputError("is a sparse matrix: this file's arrays must be dense", file=path,
                             field=where.lstrip(".") or None)
        return sparse_state_to_dense(value, path, where.lstrip("."))
    if isinstance(value, np.ndarray) and type(value) is not np.ndarray:
        return value.view(np.ndarray)  # a _BoundedArray: the plain array it holds
    if isinstance(value, dict):
        return {k: _plain(v, path, f"{where}.{k}", sparse) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v, path, f"{where}[{i}]", sparse) for i, v in enumerate(value))
    return value


def sparse_state_to_dense(state, path, field):
    """(rows, cols) float64 of a pickled CSC/CSR matrix's state, every part checked first: 1-D
    data/indices/indptr of numeric/integer dtypes, indptr from 0 to nnz without decreasing, its
    length the major axis + 1, every index inside the minor axis, a shape of at most
    MAX_SPARSE_ELEMENTS. Built by numpy alone (no scipy C code runs on unchecked arrays)."""
    kind = type(state).format  # the class the pickle named, not a `format` its state may claim

    def bad(message):
        raise InputError(f"a {kind.upper()} sparse matrix {message}", file=path, field=field or None)

    attrs = vars(state)
    shape = attrs.get("_shape", attrs.get("shape"))
    if not (isinstance(shape, (tuple, list)) and len(shape) == 2
            and all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 0 for n in shape)):
        bad(f"has no valid shape ({shape!r})")
    rows, cols = int(shape[0]), int(shape[1])
    if rows * cols > MAX_SPARSE_ELEMENTS:
        bad(f"of shape {rows} x {cols} is larger than any body model's ({MAX_SPARSE_ELEMENTS} elements at most)")
    parts = {}
    for name, kinds in (("data", "fiub"), ("indices", "iu"), ("indptr", "iu")):
        array = attrs.get(name)
        if not isinstance(array, np.ndarray) or array.ndim != 1 or array.dtype.kind not in kinds:
            bad(f"has no valid `{name}` (a 1-D {'numeric' if name == 'data' else 'integer'} array)")
        parts[name] = array
    data, indices, indptr = parts["data"], parts["indices"].astype(np.int64), parts["indptr"].astype(np.int64)
    major, minor = (cols, rows) if kind == "csc" else (rows, cols)
    nnz = len(indices)
    if len(indptr) != major + 1 or indptr[0] != 0 or indptr[-1] != nnz or len(data) != nnz \
            or (np.diff(indptr) < 0).any():
        bad("has an inconsistent `indptr` (not 0 .. nnz without decreasing, one per major index + 1)")
    if nnz and (indices.min() < 0 or indices.max() >= minor):
        bad(f"has `indices` outside 0..{minor - 1}")
    if data.dtype.kind == "f" and not np.isfinite(data).all():
        bad("holds NaN or inf")
    dense = np.zeros((rows, cols), np.float64)
    major_index = np.repeat(np.arange(major), np.diff(indptr))
    target = (indices, major_index) if kind == "csc" else (major_index, indices)
    np.add.at(dense, target, data.astype(np.float64))
    return dense
