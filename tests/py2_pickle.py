"""Pickles laid out as Python 2 wrote them (protocol 2): byte strings as STRING opcodes (read
back as latin-1 text), numpy and scipy classes under their old module paths, and scipy sparse
matrices with an old scipy's instance state (`maxprint`, `format`). What the released SMPL and
SMPL-X .pkl files are."""
import copyreg
import io
import pickle
import struct

import scipy.sparse

_OLD_MODULES = {"numpy._core.multiarray": "numpy.core.multiarray", "numpy._core.numeric": "numpy.core.numeric",
                "scipy.sparse._csc": "scipy.sparse.csc", "scipy.sparse._csr": "scipy.sparse.csr"}


class _Python2Pickler(pickle._Pickler):
    dispatch = pickle._Pickler.dispatch.copy()

    def _save_py2_string(self, data: bytes):
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)

    def save_bytes(self, obj):
        self._save_py2_string(obj)
        self.memoize(obj)

    def save_str(self, obj):  # Python 2's str
        self._save_py2_string(obj.encode("latin1"))
        self.memoize(obj)

    dispatch[bytes] = save_bytes
    dispatch[str] = save_str

    def save_global(self, obj, name=None):
        module = getattr(obj, "__module__", None)
        name = name or obj.__qualname__
        self.write(pickle.GLOBAL + f"{_OLD_MODULES.get(module, module)}\n{name}\n".encode())
        self.memoize(obj)

    def reducer_override(self, obj):
        if isinstance(obj, scipy.sparse.spmatrix):
            state = {"_shape": obj.shape, "maxprint": 50, "format": obj.format, "indices": obj.indices,
                     "indptr": obj.indptr, "data": obj.data}
            return copyreg.__newobj__, (type(obj),), state
        return NotImplemented


def dumps_python2(obj) -> bytes:
    buffer = io.BytesIO()
    _Python2Pickler(buffer, protocol=2).dump(obj)
    return buffer.getvalue()
