"""The per-pixel data the viewer's hover readout shows, one script per frame
(probe/<frame>.js), read from the frame's own EXR at render resolution: planar depth and flow
as the EXR's float32 (exact), instance / semantic / part / contact / body person ids exact
(the narrowest unsigned type that holds the frame's largest), normals and linear RGB as float16
(shown to 3 decimals). Each field is zlib-compressed and base64-encoded inside a JS call (file://
pages may load scripts, not fetch), and the page inflates it with the browser's own
DecompressionStream when it first needs that frame."""
import base64
import json
import zlib

import numpy as np

# readout field -> (the Frame's channel group, dtype; None: ids, the narrowest that fits)
FIELDS = {"depth": ("depth", "<f4"), "instance": ("instance", None), "semantic": ("semantic", None),
          "part": ("part", None), "contact": ("contact", None), "body_person": ("body_person", None),
          "flow": ("flow_fw", "<f4"), "normal": ("normal", "<f2"), "rgb": ("rgb_linear", "<f2")}
CALLBACK = "HSI_PROBE"  # the page's function each probe script calls with (frame, data)


def _id_dtype(values):
    top = int(values.max(initial=0))
    return "<u1" if top < 2 ** 8 else "<u2" if top < 2 ** 16 else "<u4"


def probe_data(frame):
    """{width, height, fields: {name: [dtype, channels, base64 zlib bytes]}} of a frame (row-major)."""
    fields, height, width = {}, None, None
    for name, (group, dtype) in FIELDS.items():
        values = frame.channel(group)
        if values is None:
            continue
        height, width = values.shape[:2]
        dtype = dtype or _id_dtype(values)
        data = np.ascontiguousarray(values.astype(dtype))
        channels = 1 if values.ndim == 2 else values.shape[2]
        fields[name] = [dtype[1:], channels, base64.b64encode(zlib.compress(data.tobytes(), 6)).decode("ascii")]
    return {"width": width, "height": height, "fields": fields}


def probe_script(t, frame):
    """The JS file of frame t: one call of the page's HSI_PROBE (JSON inside: no code from the data)."""
    return f"window.{CALLBACK} && window.{CALLBACK}({int(t)}, {json.dumps(probe_data(frame), separators=(',', ':'))});\n"
