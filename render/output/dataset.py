"""Reading a rendered dataset back: `open_dataset(DIR)` -> sequences -> frames, through the
layout (layout.py) alone.

A RenderedDataset is a map-style dataset: `len(ds)`, `ds[i]` -> {name: numpy array}, picklable
(it holds paths only; each process opens what it reads), so PyTorch's DataLoader takes it with
any number of workers and without this module importing torch. Frames are lazy: a Frame decodes
its EXR on the first channel asked for (the EXR is zlib-compressed, so it is decoded, not
mapped), and a sequence's annotation arrays are read once per process, the first time a frame
asks for them. `select(...)` filters frames through index.parquet (`hsi-render index`).
"""
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from camera.pinhole import check_camera
from scenes.errors import InputError
from scenes.importers.safe_arrays import load_npz
from scenes.io_utils import readable_inside, safe_name
from scenes.output_names import ANNOTATION_FILES, PERSON_ANNOTATIONS, person_parts
from scenes.sequence.manifest_schema import MAX_PEOPLE  # one bound for manifests and renders

from .layout import CHANNELS, VIEWS_DIR, SequenceFiles, annotation_folders, channels_for, index_path, rendered_folders
from .writers import decode_image, decode_rle, read_exr

# what ds[i] returns by default (those the frame has): fixed shapes per sequence, so PyTorch's
# default collate batches them
DEFAULT_FIELDS = ("rgb", "depth", "normal", "instance", "semantic", "part", "contact", "alpha", "flow_fw",
                  "flow_bw", "keypoints_2d", "keypoints_visibility", "smplx", "K", "world_to_camera",
                  "people_ids", "people_keypoints_2d", "people_keypoints_visibility")
# keypoints_2d / keypoints_visibility / smplx: the first person's; people_*: every person's, a
# person axis first (labels.json ids in people_ids), NaN / 0 where a person has no row
FIELDS = DEFAULT_FIELDS + ("amodal",)
MAX_SIDE = 65536  # pixels per side of a frame: what meta.json may claim  # amodal: {instance id: (H, W) bool}, as many as the frame has


def _channel_groups():
    """field -> EXR channels (stacked on the last axis when several), from the layout's table;
    the float RGB is `rgb_linear` (`rgb` is the sRGB PNG)."""
    groups = {}
    for name, (source, _) in CHANNELS.items():
        groups.setdefault("rgb_linear" if source == "rgb" else source, []).append(name)
    return groups


_CHANNEL_GROUPS = _channel_groups()


class RenderedSequence:
    """One rendered sequence folder: its meta, labels, cameras and annotations."""

    def __init__(self, root):
        self.files = SequenceFiles(root)
        self.root = self.files.root
        # the folder its files must lie in (links followed by none): a view's render holds its
        # scene-level annotations
        self.confine = self.root.parent.parent if self.root.parent.name == VIEWS_DIR else self.root

    def __getstate__(self):  # paths only: each process reads for itself
        return {"files": self.files, "root": self.root, "confine": self.confine}

    def readable(self, path):
        """`path` checked to be a regular file of this output, no link on the way (InputError)."""
        return readable_inside(self.confine, path)

    @cached_property
    def meta(self):
        """meta.json: a mapping (checked), with its fps and resolution valid where present."""
        path = self.files.meta_json
        meta = _read_mapping(self.readable(path))
        fps = meta.get("fps", 30.0)
        if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not np.isfinite(fps) or fps <= 0:
            raise InputError(f"fps must be a positive number, got {fps!r}", file=path, field="fps")
        resolution = meta.get("resolution", [1, 1])
        if not (isinstance(resolution, list) and len(resolution) == 2 and
                all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_SIDE for v in resolution)):
            raise InputError(f"resolution must be [width, height] of integers 1..{MAX_SIDE}, got {resolution!r}",
                             file=path, field="resolution")
        passes = meta.get("passes", [])
        if not (isinstance(passes, list) and all(isinstance(p, str) for p in passes)):
            raise InputError(f"passes must be a list of pass names, got {passes!r}", file=path, field="passes")
        return meta

    @cached_property
    def exr_channels(self):
        """The channels every frame's EXR holds by meta.json's passes (checked before decoding)."""
        denoised = (self.meta.get("denoise") or {}).get("denoiser", "none") != "none" \
            if isinstance(self.meta.get("denoise"), dict) else False
        return tuple(channels_for(self.meta.get("passes", []), denoised))

    @cached_property
    def labels(self):
        """labels.json: {"instances": {id: {name, class}}, ...}, ids checked to be integers."""
        path = self.files.labels_json
        labels = _read_mapping(self.readable(path))
        instances = labels.get("instances")
        if not isinstance(instances, dict) or not all(
                str(k).isdigit() and isinstance(v, dict) and isinstance(v.get("name"), str)
                and isinstance(v.get("class"), str) for k, v in instances.items()):
            raise InputError("`instances` must map integer ids to {name, class}", file=path, field="instances")
        return labels

    @property
    def name(self):
        return self.meta.get("sequence") or self.root.name

    @cached_property
    def frames(self):
        """The frames on disk (their EXR), in order."""
        return [t for t, _ in self.files.exr_frames()]

    @cached_property
    def camera_file(self):
        """camera.json's content, read once: a mapping with a `frames` list (checked)."""
        content = _read_mapping(self.readable(self.files.camera_json))
        if not isinstance(content.get("frames"), list):
            raise InputError("no `frames` list", file=self.files.camera_json, field="frames")
        return content

    @cached_property
    def cameras(self):
        """{frame: (K (3, 3), world_to_camera (4, 4))} from camera.json, each a camera's
        (camera.pinhole.check_camera: finite, fx and fy of a lens, a rigid pose; InputError naming
        the frame otherwise)."""
        out, path = {}, self.files.camera_json
        for entry in self.camera_file["frames"]:
            try:
                t = int(entry["frame"])
                K, w2c = np.asarray(entry["K"], np.float64), np.asarray(entry["world_to_camera"], np.float64)
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"a frame entry without a valid frame, K and world_to_camera ({exc})",
                                 file=path, field="frames") from None
            check_camera(K, w2c, self.camera_file.get("width"), self.camera_file.get("height"), file=path, frame=t)
            out[t] = (K, w2c)
        return out

    @cached_property
    def distortion(self):
        """The lens distortion camera.json records ({model, coeffs}), or None: a pinhole."""
        for c in self.camera_file["frames"]:
            if "dist_coeffs" in c:
                return {"model": c.get("distortion_model", "opencv"), "coeffs": c["dist_coeffs"]}
        return None

    def refuse_distortion(self, fmt):
        """Formats whose camera is a pinhole K cannot carry a distorted render."""
        if self.distortion is not None:
            raise InputError(f"{fmt} cameras are pinhole K without distortion coefficients; this render has "
                             f"{self.distortion['model']} lens distortion (render without it to export)",
                             file=self.files.camera_json, field="dist_coeffs")

    def source_sequence(self):
        """The Sequence this render came from (meta.json `manifest`), with the people its
        variation drew (`variation_drawn.people`) added; None when the manifest is gone."""
        import dataclasses

        from scenes.sequence.manifest import load_sequence
        from scenes.sequence.variation import drawn_people, scene_spec

        manifest = self.meta.get("manifest")
        if not isinstance(manifest, str) or not Path(manifest).is_file():
            return None
        drawn = self.meta.get("variation_drawn")
        scene = drawn.get("scene") if isinstance(drawn, dict) else None
        sequence = load_sequence(manifest, scene=None if scene is None else scene_spec(scene))
        people = drawn.get("people") if isinstance(drawn, dict) else None
        if people:
            if not isinstance(people, list) or not all(isinstance(p, dict) for p in people):
                raise InputError("must be a list of drawn people", file=self.files.meta_json,
                                 field="variation_drawn.people")
            for k, person in enumerate(people):  # a name becomes folder and segment names
                safe_name(person.get("name"), what="person name", file=self.files.meta_json,
                          field=f"variation_drawn.people[{k}].name")
                matrix = person.get("model_to_world")
                try:
                    finite = np.isfinite(np.asarray(matrix, np.float64)).all() and np.shape(matrix) == (4, 4)
                except (TypeError, ValueError):
                    finite = False
                if not finite:  # NaN once reached the viewer's strict JSON as a traceback
                    raise InputError("must be a finite 4x4 matrix", file=self.files.meta_json,
                                     field=f"variation_drawn.people[{k}].model_to_world")
            try:
                extra = drawn_people(sequence, people)
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"a drawn person is malformed ({type(exc).__name__}: {exc})",
                                 file=self.files.meta_json, field="variation_drawn.people") from None
            sequence = dataclasses.replace(sequence, humans=sequence.humans + extra)
        return sequence

    @cached_property
    def people(self):
        """[(instance id, name)] of the people, in the sequence's order (meta.json `people`,
        else the labels' human instances by id)."""
        # a person's name becomes its annotation folder: one path component, checked here for every reader
        humans = {int(k): safe_name(v["name"], what="person name", file=self.files.labels_json, field="instances")
                  for k, v in self.labels["instances"].items() if v["class"] == "human"}
        if len(humans) > MAX_PEOPLE:  # a render holds at most what a manifest may (10^5 ran for minutes)
            raise InputError(f"{len(humans)} people (a render holds at most {MAX_PEOPLE})", file=self.files.labels_json,
                             field="instances")
        record = self.meta.get("people")
        if isinstance(record, dict) and isinstance(record.get("ids"), list) and \
                sorted(record["ids"]) == sorted(humans) and all(isinstance(i, int) for i in record["ids"]):
            return [(i, humans[i]) for i in record["ids"]]
        return sorted(humans.items())

    def annotation(self, name, person=0):
        """{key: array} of an annotation by its key (scenes/output_names.ANNOTATION_FILES: contact,
        keypoints, smplx_world, ...; None when absent), read once per process; per-person keys
        of person `person` (index into `people`) from its folder. A view of a multi-view render
        finds the scene-level ones (contact, actions) in the render's."""
        cache = self.__dict__.setdefault("_annotations", {})
        key = (name, person if name in PERSON_ANNOTATIONS else 0)
        if key not in cache:
            parts = person_parts(person, self.people[person][1]) if name in PERSON_ANNOTATIONS and person else ()
            file_name = ANNOTATION_FILES[name]
            path = next((p for p in (d.joinpath(*parts, file_name) for d in annotation_folders(self.root))
                         if p.is_file()), None)
            if path is not None:
                cache[key] = _checked_rows(name, _Annotation(load_npz(self.readable(path)), path))
            else:
                cache[key] = None
        return cache[key]

    def row_of(self, name, t, person=0):
        """The row of frame t in annotations/<name>.npz (None without one)."""
        data = self.annotation(name, person)
        if data is None or "frames" not in data:
            return None
        rows = self.__dict__.setdefault("_rows", {})
        if (name, person) not in rows:
            rows[name, person] = {int(f): i for i, f in enumerate(data["frames"])}
        return rows[name, person].get(int(t))

    def frame(self, t):
        """Frame t of this sequence folder (a Frame, its files decoded on first use)."""
        return Frame(self, int(t))


@dataclass
class Frame:
    """Frame t of a sequence; every field is read when first asked for."""
    sequence: RenderedSequence
    t: int

    @cached_property
    def exr(self):
        path = self.sequence.readable(self.sequence.files.exr(self.t))
        return read_exr(path, self.size, self.sequence.exr_channels)

    def channel(self, field):
        """(H, W) or (H, W, C) array of a channel group of the frame's EXR (depth, normal,
        instance, ...), or None when the frame lacks it."""
        names = _CHANNEL_GROUPS[field]
        if not all(n in self.exr for n in names):
            return None
        arrays = [self.exr[n] for n in names]
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, -1)

    @cached_property
    def rgb(self):
        """(H, W, 3) uint8 sRGB from rgb/<frame>.png (None without RGB), decoded once, its size
        checked first."""
        path = self.sequence.files.rgb(self.t)
        if not path.is_file() and not path.is_symlink():
            return None
        height, width = self.size
        return decode_image(self.sequence.readable(path), (width, height))

    @property
    def amodal(self):
        """{instance id: (H, W) bool} amodal masks (None without the amodal pass)."""
        path = self.sequence.files.amodal(self.t)
        if not path.is_file():
            return None
        data = _read_json(self.sequence.readable(path))
        masks = data.get("masks") if isinstance(data, dict) else None
        if not isinstance(masks, dict):
            raise InputError("no `masks` mapping", file=path)
        height, width = self.size
        out = {}
        for key, record in masks.items():
            if not str(key).isdigit():
                raise InputError(f"mask key {key!r} is not an instance id", file=path)
            out[int(key)] = decode_rle(record, height, width, path)
        return out

    @property
    def size(self):
        """(height, width) of the frame, by meta.json's resolution (checked when read)."""
        if "resolution" not in self.sequence.meta:
            raise InputError("no resolution", file=self.sequence.files.meta_json, field="resolution")
        width, height = self.sequence.meta["resolution"]
        return height, width

    def _keypoints(self, key, person=0):
        row = self.sequence.row_of("keypoints", self.t, person)
        return None if row is None else self.sequence.annotation("keypoints", person)[key][row]

    def _people_keypoints(self, key):
        """(P, 55, ...) of every person (NaN / 0 where a person has no row), or None without people."""
        rows = [self._keypoints(key, k) for k in range(len(self.sequence.people))]
        known = next((r for r in rows if r is not None), None)
        if known is None:
            return None
        blank = np.full_like(known, np.nan) if known.dtype.kind == "f" else np.zeros_like(known)
        return np.stack([blank if r is None else r for r in rows])

    @property
    def smplx(self):
        """The first person's SMPL-X parameters in this frame's camera frame (smplx_camera.npz), or None."""
        return self.person_smplx(0)

    def person_smplx(self, person):
        """Person `person`'s (index into sequence.people) SMPL-X parameters in the camera frame, or None."""
        row = self.sequence.row_of("smplx_camera", self.t, person)
        if row is None:
            return None
        data = self.sequence.annotation("smplx_camera", person)
        return {k: _collatable(v if k == "betas" or v.ndim == 0 else v[row]) for k, v in data.items()
                if k not in ("frames", "K", "world_to_camera")}

    def get(self, field):
        """One field of the frame by its loader name (a channel group, keypoints_2d, K, smplx,
        ...), or None."""
        if field in _CHANNEL_GROUPS:
            return self.channel(field)
        if field == "keypoints_2d":
            return self._keypoints("joints_2d")
        if field == "keypoints_visibility":
            return self._keypoints("visibility")
        if field == "people_ids":
            return np.array([i for i, _ in self.sequence.people], np.int32) if self.sequence.people else None
        if field == "people_keypoints_2d":
            return self._people_keypoints("joints_2d")
        if field == "people_keypoints_visibility":
            return self._people_keypoints("visibility")
        if field in ("K", "world_to_camera"):
            camera = self.sequence.cameras.get(self.t)
            return None if camera is None else camera[0 if field == "K" else 1]
        return getattr(self, field)


def _collatable(value):
    """What a default collate batches: text as str (PyTorch's default_collate refuses numpy's
    string arrays, e.g. the 0-d `<U7` gender), numbers as numpy arrays or scalars."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "US" and value.ndim == 0:
        return str(value)
    return value


class RenderedDataset:
    """Every rendered frame under an output folder (a render, its views, or a batch)."""

    def __init__(self, root, fields=DEFAULT_FIELDS, frames=None):
        """fields: what ds[i] returns (those a frame lacks are left out); frames: [(sequence
        folder, frame)] to hold (select() passes them), else all on disk."""
        self.root = Path(root)
        self.fields = tuple(fields)
        unknown = [f for f in self.fields if f not in FIELDS and f not in _CHANNEL_GROUPS]
        if unknown:
            raise InputError(f"unknown field(s) {unknown}; choose from {', '.join(FIELDS + tuple(_CHANNEL_GROUPS))}",
                             field="fields")
        folders = rendered_folders(self.root)
        self.sequences = [RenderedSequence(p) for p in folders]
        by_root = {s.root: s for s in self.sequences}
        if frames is None:
            self._items = [(s, t) for s in self.sequences for t in s.frames]
        else:
            self._items = [(by_root[Path(r)], int(t)) for r, t in frames]

    def __len__(self):
        return len(self._items)

    def frame(self, i) -> Frame:
        """The i-th frame of the dataset (a Frame, its files decoded on first use)."""
        sequence, t = self._items[i]
        return sequence.frame(t)

    def __getitem__(self, i):
        frame = self.frame(i)
        sample = {"sequence": frame.sequence.name, "frame": np.int64(frame.t)}
        for field in self.fields:
            value = frame.get(field)
            if value is not None:
                sample[field] = _trainable(value)
        return sample

    def select(self, where=None, **equals):
        """The frames whose index row passes: `equals` (column == value, or value in a list or
        set), then `where` (a function of the row dict). Needs index.parquet."""
        kept, known = [], {s.root for s in self.sequences}
        for row in read_index(self.root):
            if not isinstance(row.get("folder"), str) or self.root / row["folder"] not in known or \
                    not isinstance(row.get("frame"), int):
                raise InputError(f"a row names folder {row.get('folder')!r}, frame {row.get('frame')!r}: no rendered "
                                 f"frame of this dataset (an index of another folder?)", file=index_path(self.root))
            if all((row[k] in v) if isinstance(v, (list, tuple, set)) else row[k] == v for k, v in equals.items()) \
                    and (where is None or where(row)):
                kept.append((self.root / row["folder"], row["frame"]))
        return RenderedDataset(self.root, self.fields, kept)


def _trainable(value):
    """A sample's value as a trainer takes it: ids (uint16/32/64) as int64 — torch has no
    uint32 arithmetic, comparison or cross_entropy (2.4–2.13) and older torch no uint32 at
    all —, and every array writable (torch.from_numpy warns on a read-only one, every run)."""
    if isinstance(value, dict):
        return {k: _trainable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "u" and value.dtype.itemsize > 1:
            return value.astype(np.int64)
        if not value.flags.writeable:
            return value.copy()
    return value


def open_dataset(root, fields=DEFAULT_FIELDS):
    """A rendered output as a RenderedDataset (see the module docstring)."""
    return RenderedDataset(root, fields)


def read_index(root):
    """The rows of root/index.parquet (`hsi-render index`) as dicts."""
    path = index_path(root)
    if not path.is_file():
        raise InputError("no index.parquet here: run `hsi-render index` on this folder first", file=path)
    return read_index_file(path)


def read_index_file(path, columns=None):
    """The rows of an index.parquet (those columns), a corrupt or foreign file one InputError."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(readable_inside(Path(path).parent, path), columns=columns)
    except (pa.ArrowException, OSError, ValueError) as exc:  # ArrowInvalid, a missing column, not parquet
        raise InputError(f"cannot read the index ({type(exc).__name__}: {exc})", file=path) from None
    if not {"folder", "frame"} <= set(table.column_names) and columns is None:
        raise InputError("is not an hsi-render index (no folder and frame columns)", file=path)
    return table.to_pylist()


def read_failures(path):
    """A batch's failures.json: [{unit: {name, kind, ...}, error}], each entry checked (one
    InputError naming the file otherwise)."""
    entries = _read_json(readable_inside(Path(path).parent, path))

    def valid(entry):
        unit = entry.get("unit") if isinstance(entry, dict) else None
        return isinstance(unit, dict) and isinstance(unit.get("name"), str) and unit.get("kind") in ("prepare", "chunk") \
            and all(isinstance(unit.get(k, 0), int) for k in ("start", "stop")) \
            and isinstance(entry.get("error", ""), str)
    if not isinstance(entries, list) or not all(valid(e) for e in entries):
        raise InputError("must be a list of {unit: {name, kind}, error} entries", file=path)
    return [{**e, "error": e.get("error", "unknown error")} for e in entries]


_SMPLX_PER_FRAME = ("global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "jaw_pose", "leye_pose",
                    "reye_pose", "expression", "transl")
# an annotation's per-frame arrays: one row per entry of its `frames`
PER_FRAME_ARRAYS = {"contact": ("contact", "contact_instance", "signed_distance"),
                    "keypoints": ("joints_2d", "depth", "visibility"),
                    "smplx_world": _SMPLX_PER_FRAME, "smplx_camera": _SMPLX_PER_FRAME + ("K", "world_to_camera")}


# each row's shape: a tuple, or the name of the array whose rows it must match
ROW_SHAPES = {"keypoints": {"joints_2d": (55, 2), "depth": (55,), "visibility": (55,)},
              "contact": {"contact_instance": "contact", "signed_distance": "contact"}}


def _checked_rows(name, data):
    """The annotation with `frames` integers and each per-frame array one row per frame (a
    forged row count would index past an array in a reader)."""
    if name not in PER_FRAME_ARRAYS:
        return data
    frames = data["frames"]
    if frames.ndim != 1 or frames.dtype.kind not in "iu":
        raise InputError(f"`frames` has shape {frames.shape} ({frames.dtype}), expected one integer per row",
                         file=data.path, field="frames")
    for key in PER_FRAME_ARRAYS[name]:
        if key in data and (data[key].ndim == 0 or len(data[key]) != len(frames)):
            raise InputError(f"has {data[key].shape[:1]} rows, `frames` {len(frames)}", file=data.path, field=key)
    for key, trailing in ROW_SHAPES.get(name, {}).items():  # a row's own width (readers index into it)
        if key in data:
            want = data[trailing].shape[1:] if isinstance(trailing, str) else trailing
            if data[key].shape[1:] != tuple(want):
                raise InputError(f"rows of shape {data[key].shape[1:]}, expected {tuple(want)}", file=data.path,
                                 field=key)
    return data


class _Annotation(dict):
    """An annotation's arrays; a missing one is InputError naming the file, not a KeyError."""

    def __init__(self, arrays, path):
        super().__init__(arrays)
        self.path = path

    def __missing__(self, key):
        raise InputError(f"has no '{key}' array", file=self.path, field=key)


def _read_mapping(path):
    """A JSON file that must hold an object (a list or a number is a one-line error)."""
    data = _read_json(path)
    if not isinstance(data, dict):
        raise InputError(f"holds a JSON {type(data).__name__}, not an object", file=path)
    return data


def _read_json(path):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError("missing", file=path) from None
    except (OSError, ValueError, RecursionError) as exc:
        raise InputError(f"cannot read the JSON ({type(exc).__name__}: {exc})", file=path) from None
