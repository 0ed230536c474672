"""The one error type a user sees for bad input: it says what, where, and what to do."""

import numpy as np


class InputError(ValueError):
    """Bad user input. The message names the file, the field and (where relevant) the frame."""

    def __init__(self, message: str, *, file=None, field=None, frame=None):
        where = []
        if file is not None:
            where.append(f"file {file}")
        if field is not None:
            where.append(f"field '{field}'")
        if frame is not None:
            where.append(f"frame {frame}")
        self.file, self.field, self.frame = file, field, frame
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


def check_finite(array, *, file=None, field=None):
    """Raise InputError naming the first frame that holds NaN or inf (axis 0 is frames)."""
    array = np.asarray(array)
    if array.dtype.kind not in "fc" or array.size == 0:
        return array
    bad = ~np.isfinite(array)
    if bad.any():
        frame = int(np.argwhere(bad)[0][0]) if array.ndim > 0 else None
        raise InputError("contains NaN or inf", file=file, field=field, frame=frame)
    return array


def check_shape(array, shape, *, file=None, field=None):
    """shape: tuple with None for free dimensions. Returns the array."""
    array = np.asarray(array)
    ok = array.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, array.shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"has shape {array.shape}, expected {want}", file=file, field=field)
    return array
