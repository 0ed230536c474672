"""`hsi-render view DIR`: a static site for a render, demo, multi-view or batch output. It opens
from file:// (data ride in <script> files, which file:// pages may load, unlike fetch) or
through --serve; the page's scripts and styles ship in the package (render/view/static/: no
CDN, no build step).

Every channel image is encoded once here, at the site's size, in WebP or PNG; the pages load
them lazily (the current frame and a few ahead)."""
import html as html_lib
import json
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scenes.errors import InputError
from scenes.io_utils import atomic_path

from ..output.dataset import RenderedSequence
from ..output.layout import SITE_DIR, BatchFiles, SiteFiles, index_path, rendered_folders
from ..output import writers
from . import images
from .dataset_rows import dataset_rows
from .probe import probe_script
from .sequence_data import instance_names, sequence_data, visible_boxes

log = logging.getLogger("hsi-render.view")
STATIC = Path(__file__).resolve().parent / "static"
FORMATS = ("webp", "png")


def _write_text(path, text):
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _script(variable, data):
    """A JS file that sets window.<variable> (JSON inside: no code from the data)."""
    return f"window.{variable} = {json.dumps(data, separators=(',', ':'), allow_nan=False)};\n"


def sequence_key(folder, root):
    """A folder's name on the site: its path below the output, '/' -> '__' ('main' for the output itself)."""
    rel = Path(folder).resolve().relative_to(Path(root).resolve())
    return "__".join(rel.parts) or "main"


def _finite_range(value):
    return (isinstance(value, (list, tuple)) and len(value) == 2 and
            all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in value) and
            value[0] < value[1])


def site_size(render_size, max_width):
    w, h = render_size
    if max_width is None or w <= max_width:
        return int(w), int(h)
    return int(max_width), max(1, int(round(h * max_width / w)))


def build_site(root, out=None, max_width=640, fmt="webp", quality=85, workers=4, progress=True, readout=True):
    """Write the site; -> its index.html. readout: write each frame's per-pixel data for the
    hover readout (render/view/probe.py; about the size of the frame's EXR)."""
    root = Path(root)
    if fmt not in FORMATS:
        raise InputError(f"unknown image format '{fmt}' (choose from {', '.join(FORMATS)})", field="--format")
    folders = rendered_folders(root)
    site = SiteFiles(out if out is not None else root / SITE_DIR)
    _refuse_links(site.root, root)
    _copy_assets(site)
    keys, built = {}, {}
    for folder in folders:
        key = sequence_key(folder, root)
        keys[str(folder)] = key
        built[str(folder)] = _build_sequence(RenderedSequence(folder), key, site, max_width, fmt, quality, workers,
                                             progress, readout)
    rows = dataset_rows(root, folders, keys, index_path(root), BatchFiles(root).failures, built)
    _write_text(site.dataset_js, _script("HSI_DATASET", {"root": str(root), "sequences": rows}))
    _write_text(site.index_html, _page("dataset.html", title=f"hsi-render: {root.name}", depth=""))
    return site.index_html


def _refuse_links(site_root, dataset_root):
    """No write may go through a link: the site folder (inside a downloaded dataset by default)
    is refused when it, a folder above it, or anything in it is a link (a download may ship
    `site/` or `site/assets` pointing elsewhere); new files are written by rename, which
    replaces a path and never follows it."""
    site_root, dataset_root = Path(site_root), Path(dataset_root)
    inside = [p for p in site_root.parents if dataset_root in (p, *p.parents) and p != dataset_root]
    for path in [site_root, *inside]:  # the folders a download controls (a chosen --out's parents are the user's)
        if path.is_symlink():
            raise InputError("the site folder is or lies under a link: write the site elsewhere with --out",
                             file=path, field="--out")
    if site_root.is_dir():
        for folder, dirs, files in os.walk(site_root):  # never follows links
            for name in dirs + files:
                if (Path(folder) / name).is_symlink():
                    raise InputError("the site folder holds a link (never written through): remove it, or write "
                                     "the site elsewhere with --out", file=Path(folder) / name, field="--out")
    elif site_root.exists():
        raise InputError("is not a folder", file=site_root, field="--out")


def _copy_assets(site):
    site.assets.mkdir(parents=True, exist_ok=True)
    for path in sorted(STATIC.iterdir()):  # the pages' scripts and styles (the templates stay here)
        if path.suffix in (".js", ".css"):
            with atomic_path(site.assets / path.name) as tmp:  # a rename: never through a link
                tmp.write_bytes(path.read_bytes())
    with atomic_path(site.flow_wheel) as tmp:  # the flow channel's legend: the previews' own colours
        tmp.write_bytes(images.encode(writers.flow_wheel(), "png", 100))


def _page(template, title, depth):
    """An HTML page from a template; depth: the path back to the site's root ('../../' for a sequence)."""
    html = (STATIC / template).read_text(encoding="utf-8")

    return html.replace("{{title}}", html_lib.escape(title)).replace("{{root}}", depth)


def _build_sequence(seq, key, site, max_width, fmt, quality, workers, progress, readout=True):
    """The sequence's page and images; -> (the instance ids visible in its frames, its missing
    outputs' lines)."""
    frames = seq.frames
    if not frames:
        raise InputError("no frames rendered in this folder", file=seq.files.exr_dir)
    render_size = tuple(seq.meta.get("resolution") or seq.frame(frames[0]).channel("instance").shape[::-1])
    size = site_size(render_size, max_width)
    channels = images.available(seq.frame(frames[0]))
    depth_range = seq.meta.get("depth_preview_range_m")
    if depth_range is not None and not _finite_range(depth_range):
        raise InputError(f"depth_preview_range_m {depth_range!r} is not two finite numbers, near < far",
                         file=seq.files.meta_json, field="depth_preview_range_m")
    if depth_range is None and "depth" in channels:  # one scale for the sequence, from its own frames
        samples = np.concatenate([seq.frame(t).channel("depth")[::7, ::7].ravel() for t in frames[::max(1, len(frames) // 8)]])
        samples = samples[np.isfinite(samples)]
        depth_range = (0.0, float(np.percentile(samples, 99))) if len(samples) else (0.0, 1.0)

    names = instance_names(seq)

    def encode_frame(t):
        """The frame's channel images (and readout data) written; -> its boxes (the overlay)
        and its flow colour scale, from the same decode."""
        frame = seq.frame(t)
        if readout:
            with atomic_path(site.probe(key, t)) as tmp:
                tmp.write_text(probe_script(t, frame), encoding="ascii")
        for name in channels:
            if name == "rgb" and frame.rgb is None:
                continue  # its PNG is missing: the page marks the frame (render/view/missing.py)
            image = images.channel_image(frame, name, depth_range)
            if image is None:
                continue
            data = images.encode(images.resized(image, size, name), fmt, quality,
                                 lossless=name in images.LOSSLESS_CHANNELS)
            path = site.image(key, name, t, fmt)
            with atomic_path(path) as tmp:
                tmp.write_bytes(data)
        flow = frame.channel("flow_fw") if "flow" in channels else None
        return visible_boxes(frame, names), None if flow is None else writers.flow_scale(flow)

    with ThreadPoolExecutor(max_workers=workers) as pool:  # zlib, libwebp and OpenEXR release the GIL
        encoded = dict(zip(frames, tqdm(pool.map(encode_frame, frames), total=len(frames), desc=f"view {key}",
                                        unit="frame", disable=not progress)))
    boxes = {t: b for t, (b, _) in encoded.items()}
    if seq.files.depth_legend.is_file():
        with atomic_path(site.legend(key)) as tmp:
            tmp.write_bytes(seq.readable(seq.files.depth_legend).read_bytes())
    data = sequence_data(seq, frames, channels, size, fmt, depth_range, boxes)
    data["readout"] = bool(readout)
    for t, (_, scale) in encoded.items():
        data["overlays"][str(t)]["flow_scale"] = scale
    for line in data["missing"]:
        log.warning("%s: %s", seq.root, line)
    data["legend"] = site.legend(key).name if seq.files.depth_legend.is_file() else None
    data["key"] = key
    _write_text(site.sequence_js(key), _script("HSI_SEQUENCE", data))
    _write_text(site.sequence_html(key), _page("sequence.html", title=f"{seq.name} ({key})", depth="../../"))
    middle = frames[len(frames) // 2]
    thumb = "rgb" if "rgb" in channels and middle not in data["missing_frames"].get("rgb", []) else channels[0]
    return {"seen": {box[0] for frame_boxes in boxes.values() for box in frame_boxes}, "missing": data["missing"],
            "thumbnail": site.image(key, thumb, middle, fmt).relative_to(site.root).as_posix(),
            "frame_rows": frame_rows(seq, data)}


def frame_rows(seq, data):
    """Per frame what the dataset page's query matches: visible classes, touched classes,
    actions, the first person's hand visibility (mean of both hands)."""
    classes = {int(k): v["class"] for k, v in seq.labels["instances"].items()}
    touched, acting = {}, {}
    for row in data["timeline"]["contact"]:
        for t in row["frames"]:
            touched.setdefault(t, set()).add(classes.get(row["id"], "unknown"))
    for row in data["timeline"]["actions"]:
        for t in row["frames"]:
            acting.setdefault(t, []).append(row["name"])
    out = []
    for t in data["frames"]:
        o = data["overlays"][str(t)]
        hands = [v for v in (o["people"][0]["hands"] if o.get("people") else []) if v is not None]
        out.append({"frame": t, "classes": sorted({classes.get(b[0], "unknown") for b in o["boxes"]}),
                    "contact": sorted(touched.get(t, ())), "actions": acting.get(t, []),
                    "hands": round(float(np.mean(hands)), 3) if hands else None})
    return out
