"""The one owner of hsi-render's output layout: pass names, EXR channel sets, and the paths of
every output, for writing and reading alike (the frame writer, check, export-coco, record
merging, batch markers, and loaders). The names themselves are scenes/output_names.py's table
(annotate/ and camera/ write some of these files too); nothing else spells one.

A rendered sequence folder (single-view render, one batch sequence, or one view of a
multi-view render: DIR/views/<view>/):

    camera.json labels.json meta.json preview.mp4
    exr/<frame>.exr            every channel of the frame (CHANNELS)
    rgb/<frame>.png            sRGB 8-bit
    camera/<frame>.jpg         the sensor + ISP image (camera_effects.sensor; .png without JPEG)
    preview/<kind>/<frame>.png depth, instance, contact, flow (PREVIEWS); preview/depth_legend.png
    amodal/<frame>.json        COCO RLE amodal masks (amodal pass)
    instances/<frame>.npz      per-frame instance records, merged into annotations/instances.npz
    annotations/               annotate's files (annotate/export.py) and instances.npz
    camera_plan_visibility.json
    .done/                     batch: one marker per finished unit

A batch output holds one such folder per sequence, and batch.log, summary.json, failures.json.
"""
import logging
from pathlib import Path

from scenes import output_names as names
from scenes.errors import InputError
from scenes.output_names import DONE_DIR, INDEX_FILE, SITE_DIR, VIEWS_DIR  # noqa: F401  (re-exported for readers)

log = logging.getLogger("hsi-render.outputs")

# ---- passes ------------------------------------------------------------------------------

GT_PASSES = ("depth", "distance", "normal", "instance", "semantic", "contact", "part", "alpha", "albedo")
MOTION_PASSES = ("flow", "scene_flow", "body_correspondence", "amodal")  # render/truth/motion.py
RGB_EXTRAS = ("noisy", "guides")  # the raw estimate and the denoiser's guides, on request
ALL_PASSES = ("rgb",) + GT_PASSES + MOTION_PASSES + RGB_EXTRAS
DEFAULT_PASSES = ("rgb", "depth", "normal", "instance", "semantic", "contact", "part", "alpha")

# ---- EXR channels ------------------------------------------------------------------------

CHANNELS = {  # channel name -> (GroundTruth field or "rgb", component)
    "R": ("rgb", 0), "G": ("rgb", 1), "B": ("rgb", 2), "A": ("alpha", None),
    "depth.Z": ("depth", None), "distance.Z": ("distance", None),
    "normal.X": ("normal", 0), "normal.Y": ("normal", 1), "normal.Z": ("normal", 2),
    "instance": ("instance", None), "semantic": ("semantic", None),
    "contact": ("contact", None), "part": ("part", None),
    "albedo.R": ("albedo", 0), "albedo.G": ("albedo", 1), "albedo.B": ("albedo", 2),
    "noisy.R": ("noisy", 0), "noisy.G": ("noisy", 1), "noisy.B": ("noisy", 2),
    "guide_albedo.R": ("guide_albedo", 0), "guide_albedo.G": ("guide_albedo", 1), "guide_albedo.B": ("guide_albedo", 2),
    "guide_normal.X": ("guide_normal", 0), "guide_normal.Y": ("guide_normal", 1), "guide_normal.Z": ("guide_normal", 2),
    "flow_fw.X": ("flow_fw", 0), "flow_fw.Y": ("flow_fw", 1), "flow_bw.X": ("flow_bw", 0), "flow_bw.Y": ("flow_bw", 1),
    "flow_fw_valid": ("flow_fw_valid", None), "flow_bw_valid": ("flow_bw_valid", None),
    "scene_flow.X": ("scene_flow", 0), "scene_flow.Y": ("scene_flow", 1), "scene_flow.Z": ("scene_flow", 2),
    "body_vertex": ("body_vertex", None), "body_person": ("body_person", None),
    "body_uv.U": ("body_uv", 0), "body_uv.V": ("body_uv", 1),
}
PASS_OF = {"guide_albedo": "guides", "guide_normal": "guides",  # channel source -> the pass that asks for it
           "flow_fw": "flow", "flow_bw": "flow", "flow_fw_valid": "flow", "flow_bw_valid": "flow",
           "body_vertex": "body_correspondence", "body_person": "body_correspondence", "body_uv": "body_correspondence"}
ID_CHANNELS = ("instance", "semantic", "contact", "part", "flow_fw_valid", "flow_bw_valid", "body_vertex",
               "body_person")
# --half: these become half floats (depth/distance stay float32: metres at 1e-3 relative would
# be millimetres at 5 m; ids stay uint32)
HALF_SOURCES = ("rgb", "normal", "flow_fw", "flow_bw", "scene_flow", "albedo", "noisy", "guide_albedo",
                "guide_normal", "body_uv")
DENOISER_SOURCES = ("noisy", "guide_albedo", "guide_normal")  # exist only where a denoiser ran


def channels_for(passes, denoised=True):
    """{channel name: (source, component)} a frame of these passes holds, in file order. The
    alpha channel comes with RGB too; the denoiser's channels only where one ran."""
    out = {}
    for name, (source, comp) in CHANNELS.items():
        wanted = PASS_OF.get(source, source) in passes or (source == "alpha" and "rgb" in passes)
        if wanted and (denoised or source not in DENOISER_SOURCES):
            out[name] = (source, comp)
    return out


# ---- previews ----------------------------------------------------------------------------

PREVIEWS = ("depth", "instance", "contact", "flow")  # each the pass of the same name: preview/<pass>/


def previews_for(passes):
    return [kind for kind in PREVIEWS if kind in passes]


# ---- folders and files -------------------------------------------------------------------

def _under_root(*parts):
    """A property: that path under the object's root folder."""
    return property(lambda self: self.root.joinpath(*parts))


def frame_stem(t):
    return f"{int(t):06d}"


class SequenceFiles:
    """The files of one rendered sequence folder (see the module docstring)."""

    def __init__(self, root):
        self.root = Path(root)

    camera_json = _under_root(names.CAMERA_JSON)
    labels_json = _under_root(names.LABELS_JSON)
    meta_json = _under_root(names.META_JSON)
    video = _under_root(names.VIDEO)
    depth_legend = _under_root(names.PREVIEW_DIR, names.DEPTH_LEGEND)
    exr_dir = _under_root(names.EXR_DIR)
    annotations = _under_root(names.ANNOTATIONS_DIR)
    contact = _under_root(names.ANNOTATIONS_DIR, names.ANNOTATION_FILES["contact"])
    keypoints = _under_root(names.ANNOTATIONS_DIR, names.ANNOTATION_FILES["keypoints"])
    instances = _under_root(names.ANNOTATIONS_DIR, names.ANNOTATION_FILES["instances"])
    visibility = _under_root(names.CAMERA_PLAN_VISIBILITY)
    camera_plan = _under_root(names.CAMERA_PLAN)  # camera/outputs.py writes it
    plots = _under_root(names.PLOTS_DIR)
    done = _under_root(names.DONE_DIR)

    def annotation(self, key):
        """annotations/<file> of an annotation key (output_names.ANNOTATION_FILES)."""
        if key not in names.ANNOTATION_FILES:
            raise KeyError(f"no annotation '{key}' (known: {', '.join(names.ANNOTATION_FILES)})")
        return self.annotations / names.ANNOTATION_FILES[key]

    def exr(self, t):
        """exr/<frame>.exr: every channel of frame t."""
        return self.exr_dir / f"{frame_stem(t)}.exr"

    def rgb(self, t):
        """rgb/<frame>.png: frame t in sRGB, 8 bits."""
        return self.root / names.RGB_DIR / f"{frame_stem(t)}.png"

    def camera_image(self, t, jpeg=True):
        """camera/<frame>.jpg (or .png without JPEG): the sensor + ISP image of frame t."""
        return self.root / names.CAMERA_IMAGE_DIR / f"{frame_stem(t)}.{'jpg' if jpeg else 'png'}"

    def preview(self, kind, t):
        """preview/<kind>/<frame>.png: the depth, instance, contact or flow preview of frame t."""
        return self.root / names.PREVIEW_DIR / kind / f"{frame_stem(t)}.png"

    def amodal(self, t):
        """amodal/<frame>.json: frame t's COCO RLE amodal masks."""
        return self.root / names.AMODAL_DIR / f"{frame_stem(t)}.json"

    def record(self, t):
        """instances/<frame>.npz: frame t's per-instance record (merged into annotations/)."""
        return self.root / names.RECORDS_DIR / f"{frame_stem(t)}.npz"

    def records(self):
        """The per-frame instance records on disk, in frame order."""
        return sorted((self.root / names.RECORDS_DIR).glob("[0-9]*.npz"))

    def exr_frames(self):
        """[(frame, EXR path)] of the frames on disk, in order."""
        return [(int(p.stem), p) for p in sorted(self.exr_dir.glob("[0-9]*.exr"))]

    def pngs(self, passes, t):
        """The PNGs frame t of these passes has."""
        return ([self.rgb(t)] if "rgb" in passes else []) + [self.preview(kind, t) for kind in previews_for(passes)]

    def chunk_marker(self, start, stop):
        """The batch marker of the finished chunk of frames [start, stop)."""
        return self.done / f"chunk_{start:06d}_{stop:06d}.json"

    def chunk_markers(self):
        """The batch's chunk markers on disk, in order."""
        return sorted(self.done.glob("chunk_*.json"))

    prepare_marker = _under_root(names.DONE_DIR, names.PREPARE_MARKER)


class BatchFiles:
    """A batch output's own files, beside its sequence folders."""

    def __init__(self, root):
        self.root = Path(root)

    log = _under_root(names.BATCH_LOG)
    summary = _under_root(names.SUMMARY_JSON)
    failures = _under_root(names.FAILURES_JSON)
    lock = _under_root(names.BATCH_LOCK)  # one batch per folder (flock)


class SiteFiles:
    """`hsi-render view`'s static site (render/view/): a dataset page, a page per sequence
    folder with its channel images and per-frame readout data (probe/), and the pages' own
    scripts, styles and flow legend."""

    def __init__(self, root):
        self.root = Path(root)

    index_html = _under_root(names.SITE_INDEX)
    dataset_js = _under_root(names.SITE_DATASET_JS)
    assets = _under_root(names.SITE_ASSETS)

    def sequence_dir(self, key):
        return self.root / names.SITE_SEQUENCES / key

    def sequence_html(self, key):
        return self.sequence_dir(key) / names.SITE_INDEX

    def sequence_js(self, key):
        return self.sequence_dir(key) / names.SITE_SEQUENCE_JS

    def image(self, key, channel, t, ext):
        return self.sequence_dir(key) / channel / f"{frame_stem(t)}.{ext}"

    def legend(self, key):
        return self.sequence_dir(key) / names.DEPTH_LEGEND

    def probe(self, key, t):
        """seq/<key>/probe/<frame>.js: frame t's per-pixel data for the hover readout."""
        return self.sequence_dir(key) / names.SITE_PROBE_DIR / f"{frame_stem(t)}.js"

    flow_wheel = _under_root(names.SITE_ASSETS, names.SITE_FLOW_WHEEL)


def index_path(out_dir):
    return Path(out_dir) / INDEX_FILE


def view_root(out_dir, view, multi_view):
    """The sequence folder of a view: the render's own folder, or DIR/views/<view>/."""
    return Path(out_dir) / VIEWS_DIR / view if multi_view else Path(out_dir)


def annotation_folders(folder):
    """Where a sequence folder's annotations are, in order: its own annotations/, then, for one
    view of a multi-view render, the render's scene-level annotations/ (contact, actions, ...)."""
    folder = Path(folder)
    own = SequenceFiles(folder).annotations
    if folder.parent.name == VIEWS_DIR:
        return [own, SequenceFiles(folder.parent.parent).annotations]
    return [own]


def plan_files(folder):
    """Where a sequence folder's camera plan may be: its own, then (a view of a multi-view
    render) the render's, planned once for its adaptive views."""
    folder = Path(folder)
    own = SequenceFiles(folder).camera_plan
    return [own, SequenceFiles(folder.parent.parent).camera_plan] if folder.parent.name == VIEWS_DIR else [own]


def rendered_folders(root):
    """The rendered sequence folders under root (each with camera.json, meta.json and exr/: a
    render, a view of a multi-view render, a batch's sequences), in order; InputError when
    there is none, the one message every reader of outputs gives. A sequence folder that is a
    link (a download may ship one pointing anywhere) is never followed: left out with one
    warning, or the one error when nothing else is here."""
    root = Path(root)
    links = []
    found = [p for p in sequence_folders(root, links) if _rendered(SequenceFiles(p))] if root.is_dir() else []
    named = ", ".join(str(p) for p in sorted(links)[:3]) + (" ..." if len(links) > 3 else "")
    if not found and links:
        raise InputError(f"its sequence folders are links ({named}), which are never followed", file=root)
    if not found:
        raise InputError("no rendered sequence here (a render, demo or batch output: folders with "
                         f"{names.CAMERA_JSON}, {names.META_JSON} and {names.EXR_DIR}/)", file=root)
    if links:
        log.warning("%d linked sequence folder(s) left out, never followed: %s", len(links), named)
    return found


def _rendered(files):
    return files.camera_json.is_file() and files.meta_json.is_file() and files.exr_dir.is_dir()


def sequence_folders(out_dir, links=None):
    """The rendered sequence folders under an output: the views of a multi-view render, the
    folder itself, or a batch's sequences (those with a camera.json or batch markers). Folders
    that are links are left out (appended to `links` when given)."""
    out_dir = Path(out_dir)
    links = [] if links is None else links
    views = out_dir / VIEWS_DIR
    if views.is_symlink():
        links.append(views)
        return []
    if views.is_dir():
        return sorted(p for p in _not_links(views.iterdir(), links) if SequenceFiles(p).camera_json.is_file())
    if SequenceFiles(out_dir).camera_json.is_file():
        return [out_dir]
    return sorted(p for p in _not_links(out_dir.iterdir(), links)
                  if p.is_dir() and (SequenceFiles(p).done.is_dir() or SequenceFiles(p).camera_json.is_file()))


def _not_links(paths, links):
    kept = []
    for p in paths:
        (links if p.is_symlink() else kept).append(p)
    return kept
