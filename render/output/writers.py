"""File formats of render/'s outputs: multi-channel EXR, PNG previews, MP4, COCO RLE JSON.
Atomic writes only; which file goes where is render/output/layout.py's."""
import contextlib
import os
import sys
import tempfile
import threading
import warnings

import numpy as np

from scenes.errors import InputError
from scenes.io_utils import atomic_path, write_json

from .layout import HALF_SOURCES, ID_CHANNELS, channels_for


def exr_channels(rgb, gt, passes, half=False):
    """{channel name: (H, W) array} for the requested passes (layout.channels_for); ids as
    uint32, the rest float32 (float16 for HALF_SOURCES when `half`). A source the frame lacks
    (noisy/guides without denoising) is left out."""
    out = {}
    for name, (source, comp) in channels_for(passes).items():
        arr = rgb if source == "rgb" else getattr(gt, source)
        if arr is None:
            continue
        arr = arr if comp is None else arr[..., comp]
        dtype = np.uint32 if name in ID_CHANNELS else (np.float16 if half and source in HALF_SOURCES else np.float32)
        out[name] = np.ascontiguousarray(arr, dtype)
    return out


def write_exr(path, channels: dict):
    """Write {channel name: (H, W) array} as a ZIP-compressed scanline EXR, atomically (a
    temporary name, then renamed)."""
    import OpenEXR

    # zlib level 1: faster than the default level at the same size (bench/RESULTS.md).
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "zipCompressionLevel": 1}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as exr:
            exr.write(str(tmp))


def read_exr(path, size=None, channels=()) -> dict:
    """{channel name: (H, W) array}. The binding's arrays own their pixels, so they are kept as
    they are: a copy cost a fifth of the read (the loader's floor). size (height, width) and
    channels: what the file must hold, checked from its header before a pixel is decoded (a
    forged header may claim 10^10 pixels); InputError naming the file otherwise."""
    import OpenEXR

    if size is not None or channels:
        check_exr_header(path, size, channels)
    with _library_messages() as messages:
        try:
            with OpenEXR.File(str(path), separate_channels=True) as exr:
                return {name: ch.pixels for name, ch in exr.channels().items()}
        except Exception as exc:  # noqa: BLE001  (the decoder raises many kinds for damaged files)
            failure = exc
    said = "".join(messages).strip().splitlines()
    reason = ([line for line in said if "EXR_ERR" in line] or said or [str(failure)])[-1]
    raise InputError(f"cannot read the EXR ({reason.replace(str(path) + ': ', '')})", file=path) from None


_CAPTURE_LOCK = threading.Lock()


@contextlib.contextmanager
def _library_messages():
    """OpenEXR writes its own complaints about a damaged file to the process's stdout and stderr
    (its C library and its binding), beside the one line the user gets: catch them (file
    descriptors 1 and 2, one decode at a time) into the yielded list, to be folded into that line."""
    said = []
    with _CAPTURE_LOCK, tempfile.TemporaryFile("w+") as captured:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
        os.dup2(captured.fileno(), 1)
        os.dup2(captured.fileno(), 2)
        try:
            yield said
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, original in zip((1, 2), saved):
                os.dup2(original, fd)
                os.close(original)
            captured.seek(0)
            said.append(captured.read())


def check_exr_header(path, size=None, channels=()):
    """The EXR's header alone: its pixel size equals `size` (height, width), each channel is
    full resolution, and it holds `channels` (InputError naming the file otherwise)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), header_only=True) as exr:  # the header lives as long as the file
            header = exr.header()
            (x0, y0), (x1, y1) = (tuple(int(v) for v in corner) for corner in header["dataWindow"])
            found = {c.name: (c.xSampling, c.ySampling) for c in header["channels"]}
    except Exception as exc:  # noqa: BLE001  (the decoder raises many kinds for damaged files)
        raise InputError(f"cannot read the EXR header ({exc})", file=path) from None
    shape = (y1 - y0 + 1, x1 - x0 + 1)
    if size is not None and shape != tuple(size):
        raise InputError(f"is {shape[1]}x{shape[0]} pixels; the output's resolution is {size[1]}x{size[0]}", file=path)
    subsampled = sorted(name for name, sampling in found.items() if sampling != (1, 1))
    missing = sorted(set(channels) - set(found))
    if subsampled or missing:
        raise InputError(f"channels {missing} missing (the passes meta.json lists)" if missing else
                         f"channels {subsampled} are subsampled; an output's are full resolution", file=path)


def open_image(path, size):
    """The PNG or JPEG at path opened (not decoded) after its header's size is checked against
    `size` (width, height): a forged header may claim 100000^2 pixels. InputError otherwise."""
    from PIL import Image

    try:
        image = Image.open(path)
    except (OSError, ValueError, Image.DecompressionBombError, SyntaxError) as exc:
        raise InputError(f"cannot read the image ({type(exc).__name__}: {exc})", file=path) from None
    if image.size != tuple(size):
        image.close()
        raise InputError(f"is {image.size[0]}x{image.size[1]} pixels; the output's resolution is "
                         f"{size[0]}x{size[1]}", file=path)
    return image


def decode_image(path, size, mode="RGB"):
    """(H, W, C) uint8 of the image at path, its size checked before decoding (open_image)."""
    image = open_image(path, size)
    try:
        with image:
            return np.asarray(image.convert(mode))
    except (OSError, ValueError, SyntaxError) as exc:  # truncated or corrupt after the header
        raise InputError(f"cannot decode the image ({type(exc).__name__}: {exc})", file=path) from None


def srgb_oetf(linear):
    """IEC 61966-2-1's sRGB encoding, in float64 as colour-science's cctf_encoding("sRGB")
    computes it (tests/test_render.py checks them equal). Written here because importing colour
    imports matplotlib through colour.plotting: most of a preview's start-up (bench/RESULTS.md)."""
    linear = np.asarray(linear, np.float64)
    return np.where(linear <= 0.0031308, linear * 12.92, 1.055 * np.power(np.maximum(linear, 0.0), 1 / 2.4) - 0.055)


def encode_srgb8(rgb_linear, exposure=0.0):
    """Linear Rec.709 -> sRGB-encoded uint8, exposure in stops."""
    scaled = np.clip(rgb_linear * (2.0 ** exposure), 0.0, 1.0)
    return np.round(np.clip(srgb_oetf(scaled), 0, 1) * 255).astype(np.uint8)


def write_png(path, image_u8, compress_level=1):
    """Lossless; zlib level 1 costs a few % in size and saves most of the encoding time."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(image_u8).save(tmp, format="PNG", compress_level=compress_level)


PALETTE_WINDOW = 8  # ids this close (numbered together: parts of a room, objects side by side) stay apart
PALETTE_SIZE = 255  # distinct colours for ids 1..255; id 0 (nothing) is black
NEIGHBOUR_DELTA_E = 18.0  # ΔE2000 the palette keeps between ids within PALETTE_WINDOW while it can
_PALETTE = None


def palette_colours(count):
    """Stable colours for ids 0..count-1: 0 is black, ids 1..PALETTE_SIZE each their own colour,
    and past that the colours repeat: id i > 0 has the colour of id 1 + (i - 1) % PALETTE_SIZE.
    The same table serves the instance previews and the viewer."""
    return id_palette(np.arange(count))


def _palette():
    """(PALETTE_SIZE + 1, 3) uint8, built once: from a 16-level sRGB grid (Lab lightness > 25),
    each id takes, among the colours at least NEIGHBOUR_DELTA_E (CIEDE2000, colour-science) from
    the PALETTE_WINDOW ids before it, the one farthest from every id before it. Neighbouring ids
    never look alike and no two ids of a sequence share a colour (the previous 216-colour table
    repeated every 9 ids: the demo's floor and human were both #ff0000)."""
    global _PALETTE
    if _PALETTE is not None:
        return _PALETTE

    import colour

    levels = np.linspace(0.0, 1.0, 16)
    candidates = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    lab = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(candidates))
    candidates, lab = candidates[lab[:, 0] > 25], lab[lab[:, 0] > 25]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # colour-science's domain-range notes
        chosen = [int(np.argmin(np.abs(candidates - (1.0, 0.0, 0.0)).sum(1)))]  # id 1: red
        to_each = [colour.delta_E(lab, lab[chosen[0]], method="CIE 2000")]
        to_all = to_each[0].copy()
        for _ in range(PALETTE_SIZE - 1):
            to_window = np.min(to_each[-PALETTE_WINDOW:], axis=0)
            apart = to_window >= NEIGHBOUR_DELTA_E
            k = int(np.argmax(np.where(apart, to_all, -1.0) if apart.any() else to_window))
            chosen.append(k)
            to_each.append(colour.delta_E(lab, lab[k], method="CIE 2000"))
            to_all = np.minimum(to_all, to_each[-1])
    rgb = np.zeros((PALETTE_SIZE + 1, 3), np.uint8)
    rgb[1:] = (candidates[chosen] * 255 + 0.5).astype(np.uint8)
    _PALETTE = rgb
    return rgb


def id_palette(ids):
    """(H, W) ids -> (H, W, 3) uint8 colours (palette_colours' rule); the cost follows the
    pixels, never the ids' values."""
    ids = np.asarray(ids).astype(np.int64)
    wrapped = np.where(ids > 0, 1 + (ids - 1) % PALETTE_SIZE, 0)
    return _palette()[wrapped]


_TURBO_LUT = None


def depth_preview(depth, depth_range=None):
    """Turbo colour map (near = red) over depth_range (near, far) metres, the same for a whole
    sequence (sequence_depth_range) so a distance keeps its colour; without one, the frame's
    1st–99th percentiles. Black where nothing is hit."""
    lut = _turbo_lut()
    finite = np.isfinite(depth)
    out = np.zeros(depth.shape + (3,), np.uint8)
    if finite.any():
        values = depth[finite]
        lo, hi = depth_range if depth_range is not None else np.percentile(values[::7], [1, 99])
        index = np.clip((values - lo) * (255.0 / max(hi - lo, 1e-6)), 0, 255).astype(np.uint8)
        out[finite] = lut[index]
    return out


def _turbo_lut():
    global _TURBO_LUT
    if _TURBO_LUT is None:
        from matplotlib import colormaps

        _TURBO_LUT = (colormaps["turbo"](np.linspace(1, 0, 256))[:, :3] * 255).astype(np.uint8)
    return _TURBO_LUT


def write_depth_legend(path, depth_range):
    """The depth previews' colour scale with its metres, as a PNG beside them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, Normalize

    fig, ax = plt.subplots(figsize=(4.0, 0.8), dpi=100)
    fig.subplots_adjust(bottom=0.55, top=0.9, left=0.05, right=0.95)
    mappable = plt.cm.ScalarMappable(Normalize(*depth_range), ListedColormap(_turbo_lut() / 255.0))
    fig.colorbar(mappable, cax=ax, orientation="horizontal").set_label("depth (m)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


_HUE_LUT = None


def flow_scale(flow):
    """The magnitude (pixels) flow_preview saturates at: the frame's 99th percentile (None without flow)."""
    ok = np.isfinite(flow[..., 0])
    if not ok.any():
        return None
    return max(float(np.percentile(np.hypot(flow[ok, 0], flow[ok, 1])[::7], 99)), 1e-3)


def flow_colours(fx, fy, scale):
    """(N, 3) uint8 colour-wheel colours of flow vectors: hue = direction, saturation = magnitude / scale."""
    global _HUE_LUT
    if _HUE_LUT is None:  # 360 fully saturated hues, from matplotlib's HSV conversion
        from matplotlib.colors import hsv_to_rgb

        _HUE_LUT = hsv_to_rgb(np.stack([np.arange(360) / 360.0, np.ones(360), np.ones(360)], -1)).astype(np.float32)
    mag = np.hypot(fx, fy)
    hue = ((np.arctan2(-fy, -fx) / (2 * np.pi) + 0.5) * 360).astype(np.int32) % 360
    sat = np.clip(mag / scale, 0, 1)[:, None]
    return ((1 - sat + sat * _HUE_LUT[hue]) * 255).astype(np.uint8)


def flow_preview(flow):
    """The usual flow colour wheel: hue = direction, saturation = magnitude (scaled to the
    frame's 99th percentile, flow_scale); black where flow is invalid."""
    h, w = flow.shape[:2]
    out = np.zeros((h, w, 3), np.uint8)
    scale = flow_scale(flow)
    if scale is not None:
        ok = np.isfinite(flow[..., 0])
        out[ok] = flow_colours(flow[ok, 0], flow[ok, 1], scale)
    return out


def flow_wheel(size=96):
    """(size, size, 3) uint8: the colour wheel flow_preview uses, radius = its full magnitude."""
    c = (np.arange(size) - (size - 1) / 2) / ((size - 1) / 2)
    fx, fy = np.meshgrid(c, c)
    out = np.full((size, size, 3), 255, np.uint8)
    inside = np.hypot(fx, fy) <= 1
    out[inside] = flow_colours(fx[inside], fy[inside], 1.0)
    return out


def depth_colours(count=64):
    """The depth previews' colour map sampled at `count` even steps from near to far (hex)."""
    lut = _turbo_lut()
    return ["#%02x%02x%02x" % tuple(int(c) for c in lut[int(round(i * 255 / (count - 1)))]) for i in range(count)]


def rle_json(mask):
    """(H, W) bool -> COCO RLE as JSON ({"size": [h, w], "counts": str}), via pycocotools."""
    from pycocotools import mask as mask_utils

    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(x) for x in rle["size"]], "counts": rle["counts"].decode("ascii")}


def rle_run_lengths(counts):
    """COCO's compressed RLE string -> its run lengths (the format pycocotools' rleFrString
    reads: 6-bit groups from '0', a continuation bit, runs after the second stored as deltas),
    decoded here in Python: pycocotools' C decoder trusts the string and the size, so a record
    from a downloaded output is checked before it reaches it. ValueError on a malformed string."""
    runs, p, n = [], 0, len(counts)
    while p < n:
        value, shift, more = 0, 0, True
        while more:
            if p >= n:
                raise ValueError("the counts string ends inside a number")
            c = ord(counts[p]) - 48
            if not 0 <= c < 64:
                raise ValueError(f"character {counts[p]!r} is not of COCO's RLE alphabet")
            value |= (c & 0x1F) << shift
            more = bool(c & 0x20)
            p += 1
            shift += 5
            if not more and c & 0x10:
                value |= -1 << shift
            if shift > 60:
                raise ValueError("a run length of more than 60 bits")
        if len(runs) > 2:
            value += runs[-2]
        runs.append(value)
    return runs


def decode_rle(record, height, width, where):
    """(height, width) bool of one COCO RLE record read from a file, after checking that its
    size is the frame's and its runs cover exactly height x width pixels (InputError naming
    `where` otherwise: pycocotools would read or write past its buffer)."""
    from pycocotools import mask as mask_utils

    size, counts = (record.get("size"), record.get("counts")) if isinstance(record, dict) else (None, None)
    if not isinstance(counts, str) or not isinstance(size, list) or [int(x) if isinstance(x, int) else None
                                                                     for x in size] != [height, width]:
        raise InputError(f"an RLE mask must be {{size: [{height}, {width}] (the frame's), counts: str}}", file=where)
    try:
        runs = rle_run_lengths(counts)
    except ValueError as exc:
        raise InputError(f"a corrupt RLE mask ({exc})", file=where) from None
    if any(r < 0 for r in runs) or sum(runs) != height * width:
        raise InputError(f"an RLE mask whose runs cover {sum(runs)} pixels, not the frame's {height * width}",
                         file=where)
    with warnings.catch_warnings():  # pycocotools' own numpy-2 copy-keyword warning, not ours
        warnings.simplefilter("ignore", DeprecationWarning)
        return mask_utils.decode({"size": [height, width], "counts": counts.encode("ascii")}).astype(bool)


def write_amodal(path, frame, masks, shape):
    """Amodal masks of one frame as COCO RLE (pycocotools), one JSON file:
    {"frame", "height", "width", "masks": {instance id: {"size": [h, w], "counts": str}}}."""
    encoded = {str(iid): rle_json(m) for iid, m in sorted(masks.items())}
    write_json(path, {"frame": int(frame), "height": int(shape[0]), "width": int(shape[1]), "masks": encoded})


def contact_overlay(rgb_u8, contact, part=None):
    """RGB dimmed, contact pixels painted by the touched instance's colour."""
    base = (rgb_u8.astype(np.float32) * 0.5).astype(np.uint8) if rgb_u8 is not None else \
        np.where((part > 0)[..., None], 90, 20).astype(np.uint8) * np.ones(3, np.uint8)
    mask = contact > 0
    out = base.copy()
    out[mask] = (0.3 * base[mask] + 0.7 * np.array([255, 40, 40])).astype(np.uint8)
    return out


def write_mp4(path, frames_u8, fps):
    """H.264 in yuv420p needs even sizes: odd ones are padded by one edge row/column."""
    import imageio.v2 as imageio

    def even(frame):
        h, w = frame.shape[:2]
        return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if (h % 2 or w % 2) else frame

    frames_u8 = [even(f) for f in frames_u8]
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(str(tmp), format="FFMPEG", fps=fps, codec="libx264",
                                    quality=8, macro_block_size=1, pixelformat="yuv420p")
        for frame in frames_u8:
            writer.append_data(frame)
        writer.close()
