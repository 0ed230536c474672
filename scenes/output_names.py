"""Every file and folder name of hsi-render's outputs, in one table at the floor that every
writer (annotate/, camera/, render/) and reader shares. Nothing else spells one of these names
(tests/test_structure.py scans every package for them); render/output/layout.py builds the
paths from them. Formats of other tools (BOP, TRUMANS' release, BEDLAM's labels) keep their own
names in their exporters.
"""

# ---- a rendered sequence folder --------------------------------------------------------------
CAMERA_JSON = "camera.json"
LABELS_JSON = "labels.json"
META_JSON = "meta.json"
VIDEO = "preview.mp4"
EXR_DIR = "exr"
RGB_DIR = "rgb"
CAMERA_IMAGE_DIR = "camera"            # the sensor + ISP image
PREVIEW_DIR = "preview"                # preview/<kind>/<frame>.png
DEPTH_LEGEND = "depth_legend.png"      # under preview/ (and on the viewer's pages)
AMODAL_DIR = "amodal"
RECORDS_DIR = "instances"              # per-frame instance records
VIEWS_DIR = "views"                    # a multi-view render: views/<view>/
DONE_DIR = ".done"                     # batch: one marker per finished unit
PREPARE_MARKER = "prepare.json"
PLOTS_DIR = "plots"

# ---- camera/ -----------------------------------------------------------------------------------
CAMERA_PLAN = "camera_plan.json"
CAMERA_PLAN_VISIBILITY = "camera_plan_visibility.json"
CAMERA_PLOTS = {"theta": "camera_theta.png", "map": "camera_map.png", "visibility": "camera_visibility.png"}

# ---- annotate/ (under annotations/) --------------------------------------------------------------
ANNOTATIONS_DIR = "annotations"
ANNOTATION_FILES = {  # readers ask for an annotation by its key (RenderedSequence.annotation)
    "contact": "contact.npz", "keypoints": "keypoints.npz", "smplx_world": "smplx_world.npz",
    "smplx_camera": "smplx_camera.npz", "actions": "actions.npz", "object_poses": "object_poses.npz",
    "instances": "instances.npz",
}
PEOPLE_DIR = "people"                  # annotations/people/<name>/: each person after the first
PERSON_ANNOTATIONS = ("contact", "keypoints", "smplx_world", "smplx_camera")  # a file per person


def person_parts(index, name):
    """Where person `index` (named `name`) has its own annotation files, under annotations/:
    the first person where a one-person sequence has them, every other in people/<name>/."""
    return () if index == 0 else (PEOPLE_DIR, name)


PENETRATION_JSON = "penetration.json"
PENETRATION_PLOTS = "penetration"      # plots/penetration_{curve,bars}.png
ANNOTATE_META = "annotate_meta.json"

# ---- a batch output --------------------------------------------------------------------------
BATCH_LOG = "batch.log"
SUMMARY_JSON = "summary.json"
FAILURES_JSON = "failures.json"
BATCH_LOCK = ".hsi-batch.lock"

# ---- dataset-level files ---------------------------------------------------------------------
INDEX_FILE = "index.parquet"           # `hsi-render index`
SITE_DIR = "site"                      # `hsi-render view`'s default folder
SITE_INDEX = "index.html"
SITE_DATASET_JS = "dataset.js"
SITE_SEQUENCE_JS = "sequence.js"
SITE_ASSETS = "assets"
SITE_SEQUENCES = "seq"
SITE_PROBE_DIR = "probe"               # seq/<key>/probe/<frame>.js: the hover readout's per-pixel data
SITE_FLOW_WHEEL = "flow_wheel.png"     # under assets/: the flow channel's legend


def all_names():
    """Every name above (for the structure test's scan)."""
    out = set()
    for key, value in globals().items():
        if key.isupper():
            out |= set(value.values()) if isinstance(value, dict) else {value}
    return out
