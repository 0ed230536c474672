"""Decoding images held as bytes inside files from elsewhere (a character's glTF textures): the
header's size is checked before any pixel is decoded, and every decoder failure is one
InputError naming the file."""
import io
import warnings

import numpy as np

from scenes.errors import InputError

MAX_TEXTURE_PIXELS = 2 * 8192 * 8192  # two 8k textures' worth (PIL refuses past ~179M itself); a forged header may claim 10^10


def open_image_bytes(data, file=None, field=None):
    """The PIL image encoded in `data`, opened (not decoded), its size within MAX_TEXTURE_PIXELS."""
    from PIL import Image

    try:
        with warnings.catch_warnings():  # PIL's bomb warning before the refusal below is noise: one line
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError as exc:  # PIL's own header check, past 2 x its limit
        raise InputError(f"an embedded image claims too many pixels ({exc})", file=file, field=field) from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"an embedded image cannot be read ({type(exc).__name__}: {exc})", file=file,
                         field=field) from None
    if image.width * image.height > MAX_TEXTURE_PIXELS:
        raise InputError(f"an embedded image claims {image.width}x{image.height} pixels (at most "
                         f"{MAX_TEXTURE_PIXELS} are read)", file=file, field=field)
    return image


def decode_image_bytes(data, mode, file=None, field=None):
    """(H, W, C) uint8 of the image encoded in `data`, converted to `mode`, size checked first."""
    image = open_image_bytes(data, file, field)
    try:
        return np.array(image.convert(mode), np.uint8, order="C")
    except (OSError, ValueError, SyntaxError) as exc:  # truncated after the header
        raise InputError(f"an embedded image cannot be decoded ({type(exc).__name__}: {exc})", file=file,
                         field=field) from None
