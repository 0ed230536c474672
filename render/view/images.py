"""Each channel of a frame as the image the viewer shows: RGB, depth (one colour scale per
sequence), normals, instance / semantic / part (the palette the label table lists), contact,
flow, amodal — encoded once, at the site's size."""
import io

import numpy as np

from ..output import writers

CHANNELS = ("rgb", "depth", "normal", "instance", "semantic", "part", "contact", "flow", "amodal")


def available(frame):
    """The channels a frame has (its EXR's channel groups, its PNG, its amodal masks)."""
    out = []
    for name in CHANNELS:
        if name == "rgb":  # the sequence's pass, so a frame whose PNG is missing is marked, not dropped
            ok = "rgb" in (frame.sequence.meta.get("passes") or []) or frame.sequence.files.rgb(frame.t).is_file()
        elif name == "flow":
            ok = frame.channel("flow_fw") is not None
        elif name == "amodal":
            ok = frame.sequence.files.amodal(frame.t).is_file()
        else:
            ok = frame.channel(name) is not None
        if ok:
            out.append(name)
    return out


def channel_image(frame, name, depth_range):
    """(H, W, 3) uint8 of one channel of a frame (render resolution)."""
    if name == "rgb":
        return frame.rgb
    if name == "depth":
        return writers.depth_preview(frame.channel("depth"), depth_range)
    if name == "normal":  # camera axes in [-1, 1] -> [0, 255]; black where nothing was hit
        n = frame.channel("normal")
        return np.where(np.isfinite(n) & (np.abs(n).sum(-1, keepdims=True) > 0), (n * 0.5 + 0.5) * 255, 0).astype(np.uint8)
    if name in ("instance", "semantic", "part"):
        return writers.id_palette(frame.channel(name).astype(np.int64))
    if name == "contact":
        contact = frame.channel("contact").astype(np.int64)
        base = frame.rgb if frame.rgb is not None else writers.id_palette(frame.channel("instance").astype(np.int64))
        out = (base.astype(np.float32) * 0.45).astype(np.uint8)
        touched = contact > 0
        out[touched] = writers.id_palette(contact)[touched]  # the touched instance's colour
        return out
    if name == "flow":
        return writers.flow_preview(frame.channel("flow_fw"))
    if name == "amodal":  # each instance's whole silhouette, hidden parts at half strength
        instance = frame.channel("instance").astype(np.int64)
        out = np.zeros(instance.shape + (3,), np.float32)
        for iid, mask in sorted((frame.amodal or {}).items()):
            colour = writers.id_palette(iid).astype(np.float32)
            hidden = mask & (instance != iid)
            out[mask & ~hidden] = colour
            out[hidden] = np.maximum(out[hidden], colour * 0.5)
        return out.astype(np.uint8)
    raise KeyError(name)


ID_CHANNELS = ("instance", "semantic", "part", "amodal")  # colours that name an id: never blended
# colours that name an id, encoded losslessly in every format (WebP at quality 85 left 66 % of
# instance pixels their id's colour): the contact channel's touched pixels too
LOSSLESS_CHANNELS = ID_CHANNELS + ("contact",)


def resized(image, size, channel="rgb"):
    """To (W, H): box-filtered, or nearest for id channels (a blend would be no label's colour)."""
    from PIL import Image

    if (image.shape[1], image.shape[0]) == tuple(size):
        return image
    method = Image.Resampling.NEAREST if channel in ID_CHANNELS else Image.Resampling.BOX
    return np.asarray(Image.fromarray(image).resize(tuple(size), method))


def encode(image, fmt, quality, lossless=False):
    """Bytes of the image as WebP (lossy at `quality`, or lossless for quality 100 or
    `lossless`) or PNG."""
    from PIL import Image

    buffer = io.BytesIO()
    if fmt == "webp":
        Image.fromarray(image).save(buffer, format="WEBP", quality=int(quality), lossless=lossless or quality >= 100,
                                    method=2)
    else:
        Image.fromarray(image).save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()
