"""Fuzzing every reader of files from elsewhere with hostile files built here: a small real render
tampered with (forged JSON, npz and npy headers, EXR headers and channels, PNG headers, links,
names), model pickles by opcode and forged sparse matrices, and a TRUMANS release built from the
real segment then broken array by array. Each reader runs in its own subprocess under a memory
limit and a time bound, and for each the test asserts: exit status 2 and one line on stderr naming
the file (`check` reports the file in its problem list instead), no signal, no file written outside
its output folder, nothing half-written (no temporary left, no output file at all)."""
import io
import json
import os
import pickle
import shutil
import struct
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import FIXTURES, CodeInPickle, needs, write_yaml
from tests.py2_pickle import dumps_python2

ROOT = Path(__file__).resolve().parents[1]
MEMORY_LIMIT = 3 * 2 ** 30   # address space per reader: a forged size that is allocated fails under it
TIME_LIMIT = 120             # seconds per reader: a reader that loops on a forged id is killed, and fails
SEGMENT = FIXTURES / "trumans" / "2023-02-12@22-16-01_smplx_results.pkl"

OPEN_DATASET = """
import sys
from render import open_dataset
from render.output.dataset import FIELDS
from scenes.errors import InputError
try:
    ds = open_dataset(sys.argv[1], fields=FIELDS)
    for i in range(len(ds)):
        ds[i]
    if (ds.root / "index.parquet").exists():
        ds.select(frame=30)
except InputError as exc:
    print(f"open_dataset: error: {exc}", file=sys.stderr)
    sys.exit(2)
"""


def _argv(reader, target, out):
    """The reader's command line (render.cli's arguments, or the open_dataset script's)."""
    if reader == "open_dataset":
        return ["-c", OPEN_DATASET, target]
    cli = [reader, target]
    if reader in ("index", "check"):
        return cli + (["--quiet"] if reader == "index" else [])
    if reader == "view":
        return cli + ["--out", out, "--quiet", "--format", "png"]
    if reader == "export-coco":
        return cli + ["--out", out / "coco.json"]
    return cli + ["--out", out] + (["--quiet"] if reader == "export-trumans" else [])


def _files(folder):
    return {p for p in Path(folder).rglob("*") if p.is_file() or p.is_symlink()}


def _assert_refused(reader, result, needle):
    """What every reader owes a hostile file: exit 2 and one line naming it (see the module
    docstring), no signal, within its time."""
    where = f"{reader}: {result.returncode}\n{result.stdout[-600:]}\n{result.stderr[-1500:]}"
    assert not result.timed_out, f"still running after {TIME_LIMIT} s: " + where
    assert result.returncode >= 0, f"killed by signal {-result.returncode}: " + where
    err = [line for line in result.stderr.splitlines() if line.strip()]
    if reader == "check":  # its report lists the problem, naming the file
        assert result.returncode in (1, 2) and "Traceback" not in result.stderr, where
        assert needle in result.stdout + result.stderr, where
    else:
        assert result.returncode == 2, where
        assert len(err) == 1 and "Traceback" not in err[0], where
        assert all(n in err[0] for n in (needle if isinstance(needle, tuple) else (needle,))), where


class Case:
    """A folder of hostile files, the readers to run on them, and the file each must name. The
    readers run in the case's folder (a pickle that ran `touch ran` would leave its file there);
    together they must write nothing in it: no output, no temporary, nothing outside (an
    escaping name resolves inside it, where the output folders are)."""

    def __init__(self, folder, runs, needle):
        self.folder, self.runs, self.needle = folder, runs, needle

    def run(self, runner, pool):
        self.before = _files(self.folder)
        self.pending = [(reader, pool.submit(runner.run, argv, self.folder, self.folder.parent / "logs"))
                        for reader, argv in self.runs]

    def check(self):
        for reader, result in self.pending:
            _assert_refused(reader, result.result(), self.needle)
        written = sorted(_files(self.folder) - self.before)
        assert not written, f"{', '.join(r for r, _ in self.runs)} wrote {written}"


def _output_case(folder, readers, needle):
    target = folder / "downloaded"
    return Case(folder, [(r, _argv(r, target, folder / "runs" / r)) for r in readers], needle)


# ---- a small real render, tampered with -----------------------------------------------------------

@pytest.fixture(scope="module")
def small_render(demo_manifest, tmp_path_factory):
    """Two demo frames with RGB, depth, instance, part and amodal masks, and the annotations."""
    from render import RenderSettings, render_sequence

    out = tmp_path_factory.mktemp("untrusted") / "out"
    render_sequence(demo_manifest, out, RenderSettings(width=32, height=24, spp=1, progress=False, video=False,
                                                       passes=("rgb", "depth", "instance", "part", "amodal")),
                    frames=range(30, 32))
    return out


def _edit_json(path, change):
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _forged_npy_header(shape, descr="<f8"):
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": descr, "fortran_order": False, "shape": shape})
    return header.getvalue()


def _replace_npz_member(path, member, payload):
    kept = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            kept[info.filename] = archive.read(info)
    kept[f"{member}.npy"] = payload
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in kept.items():
            archive.writestr(name, data)


def _npy_bytes(array):
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _object_member(path, member):
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    _replace_npz_member(path, member, buffer.getvalue())


def _exr_edit(path, change):
    from render import read_exr, write_exr

    channels = read_exr(path)
    write_exr(path, change(dict(channels)))


def _exr_forged_window(path, width, height):
    """The EXR's dataWindow attribute rewritten in place to claim width x height pixels."""
    data = bytearray(path.read_bytes())
    at = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    data[at:at + 16] = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    path.write_bytes(bytes(data))


def _png_forged_size(path, width, height):
    """The PNG's IHDR rewritten to claim width x height (its CRC fixed, so only the size lies)."""
    import zlib

    data = bytearray(path.read_bytes())
    at = data.index(b"IHDR")
    data[at + 4:at + 12] = struct.pack(">II", width, height)
    data[at + 17:at + 21] = struct.pack(">I", zlib.crc32(bytes(data[at:at + 17])))
    path.write_bytes(bytes(data))


def _link(path, target="/etc/passwd"):
    path.unlink()
    path.symlink_to(target)


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _amodal_size(path):
    _edit_json(path, lambda d: d["masks"].__setitem__(next(iter(d["masks"])),
                                                      {**next(iter(d["masks"].values())), "size": [300000, 300000]}))


def _forged_sparse_model(out):
    """meta.json's manifest -> a copy of its sequence whose model is a .pkl with a J_regressor
    whose indices point past its rows (scipy's C code would read and write outside its buffers)."""
    import scipy.sparse
    import yaml

    meta = json.loads((out / "meta.json").read_text())
    source = Path(meta["manifest"]).parent
    copy = out.parent / "sequence_from_elsewhere"
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("SMPLX_*.npz"))
    data = yaml.safe_load((copy / "sequence.yaml").read_text())
    raw = {k: v for k, v in np.load(source / data["human"]["model"]).items()}
    regressor = scipy.sparse.csc_matrix(raw["J_regressor"])
    regressor.indices = regressor.indices.copy()
    regressor.indices[-1] = 10 ** 6
    raw["J_regressor"] = regressor
    (copy / "SMPLX_NEUTRAL.pkl").write_bytes(dumps_python2(raw))  # as the released .pkl files are
    data["human"]["model"] = "SMPLX_NEUTRAL.pkl"
    write_yaml(copy / "sequence.yaml", data)
    _edit_json(out / "meta.json", lambda d: d.__setitem__("manifest", str(copy / "sequence.yaml")))


def _drawn_person(out, motion=None):
    """meta.json's variation draw -> an extra person (its readers re-create it): a malformed
    entry, or one whose motion is a pickle that would run code."""
    def add(meta):
        meta["variation_drawn"] = {"people": ["a person"] if motion is None else [
            {"name": "person_1", "motion": str(motion(out)), "motion_format": "auto",
             "model": str(Path(meta["manifest"]).parent / "assets" / "SMPLX_NEUTRAL.npz"), "character": None,
             "model_to_world": np.eye(4).tolist()}]}
    _edit_json(out / "meta.json", add)


def _escaping_person(out):
    """labels.json with a second person whose name would leave the annotations folder."""
    _edit_json(out / "labels.json", lambda d: d["instances"].__setitem__("99", {"name": "../../escaped", "class": "human"}))


def _escaping_drawn_person(out):
    _drawn_person(out, _code_motion)
    _edit_json(out / "meta.json", lambda d: d["variation_drawn"]["people"][0].__setitem__("name", "../../escaped"))


def _code_motion(out):
    path = out.parent / "motion_evil.pkl"
    path.write_bytes(pickle.dumps({"global_orient": CodeInPickle()}, protocol=2))
    return path


EVERY_READER = ("view", "index", "check", "export-bop", "export-hmr", "export-coco", "open_dataset")
FRAME_READERS = ("view", "index", "check", "export-bop", "export-coco", "open_dataset")

def _linked_sequence(o):
    """A batch root whose one sequence folder is a link to a render elsewhere."""
    outside = o.parent / "elsewhere"
    shutil.move(str(o), str(outside))
    o.mkdir()
    (o / "seq_a").symlink_to(outside, target_is_directory=True)


def _edit_npz(path, key, make):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays[key] = make(arrays[key])
    np.savez(path, **arrays)


def _edit_camera(o, change):
    _edit_json(o / "camera.json", lambda d: change(d["frames"][0]))


def _drawn_nan_person(d):
    d["variation_drawn"] = {**(d.get("variation_drawn") or {}), "people": [
        {"name": "person_1", "motion": "m.npz", "model": "m.npz", "model_to_world": [[float("nan")] * 4] * 4}]}


# case -> (tamper(out), the file the line names, readers that open it)
OUTPUT_CASES = {
    "keypoints.npz joints_2d of 54 joints": (lambda o: _edit_npz(o / "annotations" / "keypoints.npz", "joints_2d",
                                                                 lambda a: a[:, :54]), "keypoints.npz",
                                             ("view", "export-hmr", "export-coco", "export-rerun", "open_dataset")),
    "contact.npz contact_instance of another width": (lambda o: _edit_npz(o / "annotations" / "contact.npz",
                                                                          "contact_instance", lambda a: a[:, :7]),
                                                      "contact.npz", ("view", "index", "export-rerun")),
    "camera.json an all-zero K": (lambda o: _edit_camera(o, lambda f: f.__setitem__("K", [[0] * 3] * 3)),
                                  "camera.json", ("index", "check", "export-bop", "export-rerun", "open_dataset")),
    "camera.json fx 1e300": (lambda o: _edit_camera(o, lambda f: f["K"][0].__setitem__(0, 1e300)),
                             "camera.json", ("index", "check", "export-bop", "export-rerun", "open_dataset")),
    "camera.json a singular world_to_camera": (lambda o: _edit_camera(o, lambda f: f.__setitem__(
        "world_to_camera", [[0] * 4] * 3 + [[0, 0, 0, 1]])), "camera.json",
        ("index", "check", "export-bop", "export-rerun", "open_dataset")),
    "meta.json a NaN depth range": (lambda o: _edit_json(o / "meta.json", lambda d: d.__setitem__(
        "depth_preview_range_m", [0.0, float("nan")])), "meta.json", ("view",)),
    "meta.json a drawn person's NaN model_to_world": (lambda o: _edit_json(o / "meta.json", _drawn_nan_person),
                                                      "meta.json", ("view", "export-rerun")),
    "labels.json 65 people": (lambda o: _edit_json(o / "labels.json", lambda d: d["instances"].update(
        {str(1000 + k): {"name": f"p{k}", "class": "human"} for k in range(65)})), "labels.json",
        ("view", "export-rerun", "export-hmr", "open_dataset")),
    "meta.json spp many": (lambda o: _edit_json(o / "meta.json", lambda d: d.__setitem__("spp", "many")),
                           "meta.json", ("index",)),
    "camera_plan.json not JSON": (lambda o: (o / "camera_plan.json").write_text("{not json"), "camera_plan.json",
                                  ("view",)),
    "camera_plan.json a chosen index past its proposals": (lambda o: _edit_json(
        o / "camera_plan.json", lambda d: d["chosen"].__setitem__(0, 10 ** 6)), "camera_plan.json", ("view",)),
    "a batch root whose sequence folder is a link": (_linked_sequence, "never followed",
                                                     EVERY_READER + ("export-trumans", "export-rerun")),
    "meta.json a list": (lambda o: (o / "meta.json").write_text("[1, 2]"), "meta.json", EVERY_READER),
    "meta.json resolution [0, 0]": (lambda o: _edit_json(o / "meta.json", lambda d: d.__setitem__("resolution", [0, 0])),
                                    "meta.json", ("view", "index", "export-bop", "export-coco", "open_dataset")),
    "meta.json fps NaN": (lambda o: _edit_json(o / "meta.json", lambda d: d.__setitem__("fps", float("nan"))),
                          "meta.json", ("view", "export-hmr", "open_dataset")),
    "camera.json without frames": (lambda o: _edit_json(o / "camera.json", lambda d: d.pop("frames")),
                                   "camera.json", ("view", "index", "check", "export-bop", "export-hmr", "open_dataset")),
    "camera.json infinite K": (lambda o: _edit_json(o / "camera.json",
                                                    lambda d: d["frames"][0]["K"][0].__setitem__(0, float("inf"))),
                               "camera.json", ("index", "check", "export-bop", "open_dataset")),
    "labels.json id abc": (lambda o: _edit_json(o / "labels.json", lambda d: d["instances"].__setitem__("abc", {})),
                           "labels.json", ("view", "index", "export-coco")),
    "contact.npz truncated": (lambda o: _truncate(o / "annotations" / "contact.npz"), "contact.npz",
                              ("view", "index")),
    "keypoints.npz object array": (lambda o: _object_member(o / "annotations" / "keypoints.npz", "joints_2d"),
                                   "keypoints.npz", ("view", "export-hmr", "export-coco", "open_dataset")),
    "keypoints.npz 1 TiB header": (lambda o: _replace_npz_member(o / "annotations" / "keypoints.npz", "visibility",
                                                                 _forged_npy_header((2 ** 37,)) + b"\0" * 64),
                                   "keypoints.npz", ("view", "export-hmr", "export-coco", "open_dataset")),
    "keypoints.npz one row short": (lambda o: _replace_npz_member(o / "annotations" / "keypoints.npz", "joints_2d",
                                                                  _npy_bytes(np.zeros((1, 55, 2), np.float32))),
                                    "keypoints.npz", ("view", "export-hmr", "export-coco", "open_dataset")),
    "EXR without instance": (lambda o: _exr_edit(o / "exr" / "000030.exr",
                                                 lambda c: {k: v for k, v in c.items() if k != "instance"}),
                             "000030.exr", FRAME_READERS),
    "EXR of another size": (lambda o: _exr_edit(o / "exr" / "000031.exr",
                                                lambda c: {k: v[:12, :16].copy() for k, v in c.items()}),
                            "000031.exr", FRAME_READERS),
    "EXR claiming 100000x100000": (lambda o: _exr_forged_window(o / "exr" / "000030.exr", 100000, 100000),
                                   "000030.exr", FRAME_READERS),
    "EXR truncated": (lambda o: _truncate(o / "exr" / "000031.exr"), "000031.exr", FRAME_READERS),
    "PNG claiming 100000x100000": (lambda o: _png_forged_size(o / "rgb" / "000030.png", 100000, 100000),
                                   "000030.png", ("view", "check", "export-bop", "open_dataset")),
    "rgb PNG a link": (lambda o: _link(o / "rgb" / "000031.png"), "000031.png",
                       ("view", "check", "export-bop", "open_dataset")),
    "amodal size 300000": (lambda o: _amodal_size(o / "amodal" / "000030.json"), "000030.json",
                           ("view", "export-bop", "export-coco", "open_dataset")),
    "split ../../escaped": (lambda o: _edit_json(o / "meta.json", lambda d: d.__setitem__("split", "../../escaped")),
                            "meta.json", ("export-hmr", "export-bop")),
    "index.parquet garbage": (lambda o: (o / "index.parquet").write_bytes(b"PAR1" + os.urandom(300) + b"PAR1"),
                              "index.parquet", ("view", "open_dataset")),
    "failures.json garbage": (lambda o: (o / "failures.json").write_text('[{"unit": 3}, "x"]'), "failures.json",
                              ("view", "check")),
    "manifest -> forged sparse model": (_forged_sparse_model, "SMPLX_NEUTRAL.pkl", ("view", "export-trumans")),
    "drawn person not a mapping": (_drawn_person, "meta.json", ("export-trumans",)),
    "drawn person's motion runs code": (lambda o: _drawn_person(o, _code_motion), "motion_evil.pkl",
                                        ("export-trumans",)),
    "drawn person named ../../escaped": (_escaping_drawn_person, "meta.json", ("export-trumans",)),
    "person named ../../escaped": (_escaping_person, "labels.json",
                                   ("view", "index", "export-hmr", "export-coco", "open_dataset")),
}


def _build_output_case(name, small_render, folder):
    tamper, needle, readers = OUTPUT_CASES[name]
    shutil.copytree(small_render, folder / "downloaded", symlinks=True)
    tamper(folder / "downloaded")
    return _output_case(folder, readers, needle)


# ---- TRUMANS data from elsewhere: the real segment, then a release built from it, broken -----------

def _segment_arrays():
    from scenes.importers.safe_pickle import load_numpy_pickle

    return load_numpy_pickle(SEGMENT)


def _write_release(root, seg):
    frames = len(seg["global_orient"])
    arrays = {"human_pose": seg["body_pose"].reshape(frames, -1)[:, :63], "human_orient": seg["global_orient"],
              "human_transl": seg["transl"], "left_hand_pose": seg["left_hand_pose"],
              "right_hand_pose": seg["right_hand_pose"], "seg_name": np.array(["2023-02-12@22-16-01"] * frames),
              "frame_id": np.arange(frames), "scene_flag": np.zeros(frames, np.int64),
              "scene_list": np.array(["scene_005"]), "action_label": np.zeros((frames, 10), bool)}
    root.mkdir(parents=True)
    for key, value in arrays.items():
        np.save(root / f"{key}.npy", np.asarray(value))
    return arrays


def _array_case(key, make):
    return lambda root, arrays: np.save(root / f"{key}.npy", make(arrays[key]), allow_pickle=True)


def _raw_case(key, make):
    return lambda root, arrays: (root / f"{key}.npy").write_bytes(make(root / f"{key}.npy"))


def _object_track(root, frames):
    (root / "Object_all" / "Object_pose").mkdir(parents=True)
    (root / "Object_all" / "Object_mesh").mkdir(parents=True)
    track = {"chair": {"location": np.zeros((frames, 3)), "rotation": np.zeros((frames, 3))}}
    np.save(root / "Object_all" / "Object_pose" / "2023-02-12@22-16-01.npy", track, allow_pickle=True)


def _linked_object_mesh(root, arrays):
    _object_track(root, len(arrays["seg_name"]))
    outside = root.parent / "outside.obj"
    outside.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (root / "Object_all" / "Object_mesh" / "chair.obj").symlink_to(outside)


def _short_object_pose(root, arrays):
    _object_track(root, len(arrays["seg_name"]) - 1)  # one row short: refused after motion.npz is written
    (root / "Object_all" / "Object_mesh" / "chair.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")


def _empty_release(root, arrays):
    for key, value in arrays.items():
        np.save(root / f"{key}.npy", value[:0] if key != "scene_list" else value)


RELEASE_CASES = {
    "seg_name a link": (lambda root, a: _link(root / "seg_name.npy"), "seg_name.npy"),
    "human_pose random bytes": (_raw_case("human_pose", lambda p: os.urandom(4000)), "human_pose.npy"),
    "human_pose truncated": (_raw_case("human_pose", lambda p: p.read_bytes()[: p.stat().st_size // 2]),
                             "human_pose.npy"),
    "human_pose 1 TiB header": (_raw_case("human_pose", lambda p: _forged_npy_header((2 ** 37,)) + b"\0" * 64),
                                "human_pose.npy"),
    "human_pose object array": (_array_case("human_pose", lambda v: v.astype(object)), "human_pose.npy"),
    "human_pose strings": (_array_case("human_pose", lambda v: v.astype(str)), "human_pose.npy"),
    "human_pose complex": (_array_case("human_pose", lambda v: v.astype(np.complex128)), "human_pose.npy"),
    "human_pose 60 wide": (_array_case("human_pose", lambda v: v[:, :60]), "human_pose.npy"),
    "human_transl NaN": (_array_case("human_transl", lambda v: np.where(np.arange(len(v))[:, None] == 3, np.nan, v)),
                         "human_transl.npy"),
    "human_orient (N, 3, 3)": (_array_case("human_orient", lambda v: np.tile(np.eye(3), (len(v), 1, 1))),
                               "human_orient.npy"),
    "scene_flag out of range": (_array_case("scene_flag", lambda v: v + 5), "scene_flag.npy"),
    "scene_flag negative": (_array_case("scene_flag", lambda v: v - 1), "scene_flag.npy"),
    "scene_flag strings": (_array_case("scene_flag", lambda v: v.astype(str)), "scene_flag.npy"),
    "scene_flag NaN": (_array_case("scene_flag", lambda v: np.full(len(v), np.nan)), "scene_flag.npy"),
    "seg_name 2-D": (_array_case("seg_name", lambda v: np.stack([v, v], 1)), "seg_name.npy"),
    "frame_id floats": (_array_case("frame_id", lambda v: v + 0.5), "frame_id.npy"),
    "action_label 3 wide": (_array_case("action_label", lambda v: v[:, :3]), "action_label.npy"),
    "an empty release": (_empty_release, "seg_name.npy"),
    "scene_list naming an absolute path": (lambda root, a: np.save(root / "scene_list.npy",
                                                                   np.array([str(root.parent / "outside")])),
                                           "scene_list.npy"),
    "Object_mesh a link out of the release": (_linked_object_mesh, "Object_mesh"),
    "an object pose of other rows (after the motion is written)": (_short_object_pose, "Object_pose"),
}

SEGMENT_PICKLES = {  # built object by object, or opcode by opcode where no Python object pickles so
    "an empty dict": pickle.dumps({}, protocol=2),
    "a list": pickle.dumps([1, 2, 3], protocol=2),
    "a string": pickle.dumps("hello", protocol=2),
    "code": pickle.dumps({"global_orient": CodeInPickle()}, protocol=2),
    "os.system by opcode": b"cos\nsystem\n(S'touch ran'\ntR.",
    "posix.system by opcode": b"\x80\x02cposix\nsystem\nX\x08\x00\x00\x00touch ran\x85R.",
    "eval by opcode": b"c__builtin__\neval\n(S'open(\"ran\", \"w\")'\ntR.",
    "subprocess by opcode": b"csubprocess\ncall\n((S'touch'\nS'ran'\nltR.",
    "attributes set on an allowed class": b"\x80\x02cnumpy\nndarray\nN}S'tofile'\nS'x'\ns\x86b.",
    "_reconstruct of 10^12 elements": b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n"
                                      b"\x8a\x06\x00\x10\xa5\xd4\xe8\x00\x85U\x01b\x87R.",
    "BINBYTES8 declaring 1 TiB": b"\x80\x04\x8e" + struct.pack("<Q", 2 ** 40) + b"abc.",
    "BINUNICODE8 declaring 1 TiB": b"\x80\x04\x8d" + struct.pack("<Q", 2 ** 40) + b"abc.",
    "FRAME declaring 1 TiB": b"\x80\x04\x95" + struct.pack("<Q", 2 ** 40) + b"N.",
    "lists nested 10^5 deep": b"\x80\x02" + b"]" * 100_000 + b"a" * 99_999 + b".",
    "a 3.35 GiB uninitialised ndarray": b"\x80\x02cnumpy\nndarray\nJ" + struct.pack("<i", 450_000_000) +
                                        b"\x85\x85R.",
    "truncated": None,
    "(N, 3, 3) orientations": None,
    "a sparse global_orient": None,
}


def _import_case(folder, source, needle):
    return Case(folder, [("import-trumans", ["import-trumans", source, "--out", folder / "runs" / "import",
                                             "--model", "standin"])], needle)


def _build_release_case(name, folder):
    break_it, needle = RELEASE_CASES[name]
    arrays = _write_release(folder / "release", _segment_arrays())
    break_it(folder / "release", arrays)
    return _import_case(folder, folder / "release", needle)


def _build_pickle_case(name, folder):
    pkl = folder / "seg" / SEGMENT.name
    pkl.parent.mkdir(parents=True)
    if name == "truncated":
        pkl.write_bytes(SEGMENT.read_bytes()[: SEGMENT.stat().st_size // 3])
    elif name == "(N, 3, 3) orientations":
        data = _segment_arrays()
        data["global_orient"] = np.tile(np.eye(3), (len(data["global_orient"]), 1, 1))
        pkl.write_bytes(pickle.dumps(data, protocol=2))
    elif name == "a sparse global_orient":
        import scipy.sparse

        data = _segment_arrays()
        data["global_orient"] = scipy.sparse.csr_matrix(data["global_orient"])
        pkl.write_bytes(pickle.dumps(data, protocol=4))
    else:
        pkl.write_bytes(SEGMENT_PICKLES[name])
    return _import_case(folder, pkl, SEGMENT.name)


# ---- body model files from a mirror -------------------------------------------------------------

def _sparse_regressor(raw, forge):
    import scipy.sparse

    regressor = scipy.sparse.csc_matrix(raw["J_regressor"])
    forge(regressor)
    return dumps_python2({**raw, "J_regressor": regressor})


def _forged_indptr(m):
    m.indptr = m.indptr.copy()
    m.indptr[5] = m.indptr[6] + 3


def _forged_shape(m):
    m._shape = (2 ** 20, 2 ** 20)


MODEL_CASES = {  # name -> (model file name, its bytes from the stand-in's arrays)
    "J_regressor indices past the rows": ("SMPLX_NEUTRAL.pkl", lambda raw: _sparse_regressor(
        raw, lambda m: m.indices.__setitem__(-1, 10 ** 6))),
    "J_regressor indptr not monotone": ("SMPLX_NEUTRAL.pkl", lambda raw: _sparse_regressor(raw, _forged_indptr)),
    "J_regressor 2^20 x 2^20": ("SMPLX_NEUTRAL.pkl", lambda raw: _sparse_regressor(raw, _forged_shape)),
    "a model pickle calling os.system": ("SMPLX_NEUTRAL.pkl", lambda raw: b"cos\nsystem\n(S'touch ran'\ntR."),
    "v_template declaring 1 TiB": ("SMPLX_NEUTRAL.npz", lambda raw: _npz_bytes(
        {**raw, "v_template": None}, forged={"v_template": _forged_npy_header((2 ** 37,)) + b"\0" * 64})),
    "a truncated npz": ("SMPLX_NEUTRAL.npz", lambda raw: _npz_bytes(raw)[:2 ** 16]),
}


def _npz_bytes(arrays, forged=None):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for key, value in arrays.items():
            if value is not None:
                member = io.BytesIO()
                np.save(member, value)
                archive.writestr(f"{key}.npy", member.getvalue())
        for key, payload in (forged or {}).items():
            archive.writestr(f"{key}.npy", payload)
    return buffer.getvalue()


def _build_model_case(name, demo_manifest, folder):
    """The demo sequence with its model replaced (`hsi-render export` poses it: the lightest
    command that loads a model)."""
    import yaml

    file_name, make = MODEL_CASES[name]
    sequence = folder / "sequence"
    shutil.copytree(demo_manifest.parent, sequence, ignore=shutil.ignore_patterns("SMPLX_*.npz"))
    data = yaml.safe_load((sequence / "sequence.yaml").read_text())
    raw = {k: v for k, v in np.load(demo_manifest.parent / data["human"]["model"]).items()}
    (sequence / file_name).write_bytes(make(raw))
    data["human"]["model"] = file_name
    write_yaml(sequence / "sequence.yaml", data)
    return Case(folder, [("export", ["export", sequence / "sequence.yaml", "--frame", "3",
                                     "--out", folder / "runs" / "posed.glb"])], file_name)


# ---- rigged characters from elsewhere (human.character: a glTF/GLB) ---------------------------------

def _primitive(doc):
    return doc.meshes[0].primitives[0]


def _forge_stride(doc, stride, uint8=False):
    doc.bufferViews[doc.accessors[_primitive(doc).attributes.POSITION].bufferView].byteStride = stride
    if uint8:  # uint8 positions walked back through process memory: exit 0 and a different file each run
        doc.accessors[_primitive(doc).attributes.POSITION].componentType = 5121


def _append_accessor(doc, values, kind):
    """Append float32 `values` as a new accessor of type `kind`; -> its index."""
    import pygltflib

    blob = bytearray(doc.binary_blob())
    offset = len(blob)
    blob += np.asarray(values, np.float32).tobytes()
    doc.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=offset, byteLength=len(blob) - offset))
    doc.accessors.append(pygltflib.Accessor(bufferView=len(doc.bufferViews) - 1, componentType=5126,
                                            count=len(values), type=kind))
    doc.buffers[0].byteLength = len(blob)
    doc.set_binary_blob(bytes(blob))
    return len(doc.accessors) - 1


def _forge_uv(doc, value, rows=None):
    count = doc.accessors[_primitive(doc).attributes.POSITION].count
    _primitive(doc).attributes.TEXCOORD_0 = _append_accessor(doc, np.full((rows or count, 2), value), "VEC2")


def _forge_scaled(doc, accessor, factor, first_only=False):
    """A new accessor holding the accessor's values times factor (its first row only); -> its index."""
    acc = doc.accessors[accessor]
    view = doc.bufferViews[acc.bufferView]
    width = {"VEC3": 3, "MAT4": 16}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    values = np.frombuffer(doc.binary_blob()[start:start + acc.count * width * 4], np.float32).reshape(acc.count, width)
    values = values.copy()
    values[:1 if first_only else None] *= factor
    return _append_accessor(doc, values, acc.type)


def _forge_positions(doc):
    _primitive(doc).attributes.POSITION = _forge_scaled(doc, _primitive(doc).attributes.POSITION, 1e37)


def _forge_bind(doc):
    doc.skins[0].inverseBindMatrices = _forge_scaled(doc, doc.skins[0].inverseBindMatrices, 1e30, True)


def _forge_material(doc, factor):
    import pygltflib

    doc.materials.append(pygltflib.Material(name="cloth", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=factor)))
    _primitive(doc).material = len(doc.materials) - 1


def _forge_float_indices(doc):
    doc.accessors[_primitive(doc).indices].componentType = 5126


def _forge_no_triangles(doc):
    doc.accessors[_primitive(doc).indices].count = 0


def _forge_missing_skin(doc):
    import pygltflib

    doc.nodes.append(pygltflib.Node(name="stray", mesh=0, skin=7))
    doc.scenes[0].nodes.append(len(doc.nodes) - 1)


def _forge_plain_nodes(doc, count):
    import pygltflib

    doc.nodes += [pygltflib.Node(name=f"n{k}") for k in range(count)]


def _forge_joint_chain(doc, count):
    import pygltflib

    first = len(doc.nodes)
    for k in range(count):
        doc.nodes.append(pygltflib.Node(name=f"chain{k}", children=[first + k + 1] if k + 1 < count else []))
    doc.skins[0].joints = doc.skins[0].joints + list(range(first, first + count))


CHARACTER_CASES = {  # name -> (forge(doc), needle in the one line; the file's name is checked too)
    "negative byteStride": (lambda doc: _forge_stride(doc, -12), "byteStride"),
    "negative byteStride, uint8 positions": (lambda doc: _forge_stride(doc, -3, uint8=True), "byteStride"),
    "byteStride under its element": (lambda doc: _forge_stride(doc, 8), "byteStride"),
    "float32 indices": (_forge_float_indices, "indices"),
    "a primitive with no triangles": (_forge_no_triangles, "no triangles"),
    "TEXCOORD_0 shorter than POSITION": (lambda doc: _forge_uv(doc, 0.5, rows=3), "TEXCOORD_0"),
    "NaN texture coordinates": (lambda doc: _forge_uv(doc, np.nan), "texture coordinates"),
    "3e38 texture coordinates": (lambda doc: _forge_uv(doc, 3e38), "texture coordinates"),
    "positions x 1e37": (_forge_positions, "positions"),
    "an inverse bind matrix x 1e30": (_forge_bind, "inverseBindMatrices"),
    "a NaN baseColorFactor": (lambda doc: _forge_material(doc, [0.125, 1.0, 1.0, 1.0]), "baseColorFactor"),
    "a mesh node naming a missing skin": (_forge_missing_skin, "skin 7"),
    "an unknown required extension": (lambda doc: setattr(doc, "extensionsRequired", ["EXT_from_the_future"]),
                                      "EXT_from_the_future"),
    "30,000 chained joints": (lambda doc: _forge_joint_chain(doc, 30_000), "joints"),
    "200,000 plain nodes": (lambda doc: _forge_plain_nodes(doc, 200_000), "nodes"),
}


def _build_character_case(name, demo_manifest, folder):
    """The demo with a forged rig as its character: `export` (and, for the strides that read
    outside the buffer, `render`) must refuse it in one line naming the file."""
    import pygltflib
    import yaml

    from scenes.body.smplx_layout import JOINT_INDEX
    from scenes.body.standin_model import rest_joints
    from scenes.character.bone_maps import MIXAMO
    from tests.rig_builder import write_rig

    forge, needle = CHARACTER_CASES[name]
    sequence = folder / "sequence"
    shutil.copytree(demo_manifest.parent, sequence)
    rig = write_rig(sequence / "forged_rig.glb", rest_joints().astype(np.float64),
                    {JOINT_INDEX[j]: b for j, b in MIXAMO.items()})
    doc = pygltflib.GLTF2().load(str(rig))
    forge(doc)
    doc.save_binary(str(rig))
    if "NaN" in name:  # pygltflib writes no NaN; a file from elsewhere may (Python's JSON reads it)
        rig.write_bytes(rig.read_bytes().replace(b"0.125", b"NaN  ", 1))
    data = yaml.safe_load((sequence / "sequence.yaml").read_text())
    data["human"]["character"] = "forged_rig.glb"
    write_yaml(sequence / "sequence.yaml", data)
    runs = [("export", ["export", sequence / "sequence.yaml", "--frame", "3", "--out", folder / "runs" / "posed.glb"])]
    if "byteStride" in name:
        runs.append(("render", ["render", sequence / "sequence.yaml", "--out", folder / "runs" / "render", "--frames",
                                "3:4", "--res", "32x24", "--spp", "1", "--quiet"]))
    return Case(folder, runs, (rig.name, needle))


# ---- 3D-FRONT houses from elsewhere (scene.front3d: a house JSON) ---------------------------------

def _first_child(doc):
    return doc["scene"]["room"][0]["children"][0]


def _many_children(doc, count):
    doc["scene"]["room"][0]["children"] = [{"ref": "x"}] * count


def _set(target, key, value):
    target[key] = value


HOUSE_CASES = {  # name -> (edit(doc), needle in the one line, whether `rooms` reads that far)
    "a jid of ../../x": (lambda doc: _set(doc["furniture"][0], "jid", "../../x"), "furniture[0].jid", False),
    "a texture jid of ../../etc": (lambda doc: _set(doc["material"][1], "jid", "../../etc"), "material[1].jid", False),
    "a room id with a slash": (lambda doc: _set(doc["scene"]["room"][0], "instanceid", "../up"), "room id", False),
    "xyz not a multiple of 3": (lambda doc: doc["mesh"][0]["xyz"].pop(), "mesh[0].xyz", True),
    "a face index out of range": (lambda doc: _set(doc["mesh"][1], "faces", [0, 1, 99]), "mesh[1].faces[2]", True),
    "a NaN position": (lambda doc: _set(_first_child(doc), "pos", [0.0, float("nan"), 0.0]),
                       "scene.room[0].children[0].pos[1]", True),
    "a text in a rotation": (lambda doc: _set(_first_child(doc), "rot", ["w", 0, 0, 1]),
                             "scene.room[0].children[0].rot[0]", True),
    "a zero scale": (lambda doc: _set(_first_child(doc), "scale", [1, 0, 1]), "scene.room[0].children[0].scale", True),
    "a million children": (lambda doc: _many_children(doc, 1_000_000), "100,000", True),
    "furniture that is not a list": (lambda doc: _set(doc, "furniture", {"uid": "1"}), "furniture", True),
}


def _build_house_case(name, demo_manifest, folder):
    """The demo's person in a forged house: `export` (it loads the scene) and, where the forgery
    is in what it reads, `rooms` must refuse it in one line naming the house and the field."""
    from tests.test_front3d import house_manifest

    edit, needle, rooms_reads_it = HOUSE_CASES[name]
    manifest = house_manifest(demo_manifest, folder, edit=edit)
    house = folder / "download" / "house.json"
    runs = [("export", ["export", manifest, "--frame", "3", "--out", folder / "runs" / "posed.glb"])]
    if rooms_reads_it:
        runs.append(("rooms", ["rooms", house]))
    return Case(folder, runs, (house.name, needle))


# ---- human–object datasets from elsewhere (human.motion_format: omomo, grab, ...) -------------------

def _rewrite_joblib(path, change):
    import joblib

    data = _plain_joblib(path)
    change(data)
    joblib.dump(data, path)


def _plain_joblib(path):
    from scenes.importers.safe_pickle import load_numpy_pickle

    return load_numpy_pickle(path, joblib=True)


def _first_omomo(data):
    return data[1]


def _rewrite_npz(path, change):
    from scenes.importers.safe_arrays import load_npz

    data = load_npz(path, objects=True)
    change(data)
    np.savez(path, **data)


def _rewrite_pickle(path, change):
    from scenes.importers.safe_pickle import load_numpy_pickle

    data = load_numpy_pickle(path)
    change(data)
    path.write_bytes(pickle.dumps(data))


def _first_frame(folder, *parts):
    frame = sorted(p for p in folder.iterdir() if p.is_dir())[0]
    return frame.joinpath(*parts)


DATASET_CASES = {  # name -> (dataset writer key, forge(root, motion path), needle in the one line)
    "omomo: a missing obj_rot": ("omomo", lambda root, m: _rewrite_joblib(m, lambda d: d[1].pop("obj_rot")), "obj_rot"),
    "omomo: obj_rot not a rotation": ("omomo", lambda root, m: _rewrite_joblib(
        m, lambda d: d[1].__setitem__("obj_rot", d[1]["obj_rot"] * 3)), "obj_rot"),
    "omomo: code in the joblib file": ("omomo", lambda root, m: m.write_bytes(pickle.dumps({0: CodeInPickle()})),
                                       "not a numpy-only pickle"),
    "omomo: an object name that escapes": ("omomo", lambda root, m: (_rewrite_joblib(
        m, lambda d: d[1].__setitem__("seq_name", "sub7_../../x_012")), {"sequence": 1})[1], "seq_name"),
    "grab: a missing body.vtemp": ("grab", lambda root, m: _rewrite_npz(m, lambda d: d["body"].pop("vtemp")),
                                   "body.vtemp"),
    "grab: a vtemp path out of the root": ("grab", lambda root, m: _rewrite_npz(
        m, lambda d: d["body"].__setitem__("vtemp", "../../../etc/passwd")), "body.vtemp"),
    "grab: a body_pose of 62 values": ("grab", lambda root, m: _rewrite_npz(
        m, lambda d: d["body"]["params"].__setitem__("body_pose", d["body"]["params"]["body_pose"][:, :62])),
        "body_pose"),
    "behave: a fit without pose": ("behave", lambda root, m: _rewrite_pickle(
        _first_frame(m, "person", "fit02", "person_fit.pkl"), lambda d: d.pop("pose")), "pose"),
    "behave: a NaN object translation": ("behave", lambda root, m: _rewrite_pickle(
        _first_frame(m, "boxmedium", "fit01", "boxmedium_fit.pkl"),
        lambda d: d.__setitem__("trans", np.array([0.0, np.nan, 0.0]))), "trans"),
    "intercap: a track of other length": ("intercap", lambda root, m: _rewrite_pickle(
        m / "res.pkl", lambda d: d.pop()), "ob_pose"),
    "prox: a cam2world that is no rigid motion": ("prox", lambda root, m: (root / "cam2world" / "N3OpenArea.json")
                                                   .write_text(json.dumps((2 * np.eye(4)).tolist())), "cam2world"),
    "prox: a fit without body_pose": ("prox", lambda root, m: _rewrite_pickle(
        _first_frame(m / "results", "000.pkl"), lambda d: d.pop("body_pose")), "body_pose"),
    "circle: no frame rate": ("circle", lambda root, m: _rewrite_npz(m, lambda d: d.pop("mocap_framerate")),
                              "mocap_framerate"),
    "hoim3: object_R of another shape": ("hoim3", lambda root, m: _rewrite_npz(
        root / "object" / m.name, lambda d: d.__setitem__("object_R", d["object_R"][:, :2])), "object_R"),
    "hoim3: no object_name": ("hoim3", lambda root, m: _rewrite_npz(root / "object" / m.name,
                                                                     lambda d: d.pop("object_name")), "object_name"),
}


def _build_dataset_case(name, demo_manifest, folder):
    """A dataset's take forged one key at a time: `export` (it loads the take) refuses it in one
    line naming the file and the key."""
    from tests.test_hsi_datasets import WRITERS, write_manifest

    key, forge, needle = DATASET_CASES[name]
    model = demo_manifest.parent / "assets" / "SMPLX_NEUTRAL.npz"
    written = WRITERS[key](folder / "data", model)
    motion = Path(written.person["motion"])
    chosen = forge(folder / "data", motion)
    if isinstance(chosen, dict):  # a forge may choose the take by index
        written.person.update(chosen)
    manifest = write_manifest(folder, written, model, frames=3)
    return Case(folder, [("export", ["export", manifest, "--frame", "1", "--out", folder / "runs" / "posed.glb"])],
                needle)


GROUPS = {"output": OUTPUT_CASES, "release": RELEASE_CASES, "segment pickle": SEGMENT_PICKLES, "model": MODEL_CASES,
          "character": CHARACTER_CASES, "house": HOUSE_CASES, "dataset": DATASET_CASES}
ALL_CASES = [f"{group}: {name}" for group, cases in GROUPS.items() for name in sorted(cases)]


def _needs_segment(key):
    """Cases built from the real TRUMANS segment (skipped, and not built, without the fixtures)."""
    group, name = key.split(": ", 1)
    return group == "release" or key in ("segment pickle: truncated", "segment pickle: (N, 3, 3) orientations",
                                         "segment pickle: a sparse global_orient")


@pytest.fixture(scope="module")
def runner():
    from tests.fork_runner import ForkRunner

    forks = ForkRunner(MEMORY_LIMIT, TIME_LIMIT)
    yield forks
    forks.close()


@pytest.fixture(scope="module")
def cases(small_render, demo_manifest, runner, tmp_path_factory):
    """Every case built, then every reader run, two at a time (the machine's two cores)."""
    built = {}
    for key in ALL_CASES:
        if _needs_segment(key) and not SEGMENT.is_file():
            continue
        group, name = key.split(": ", 1)
        folder = tmp_path_factory.mktemp("case") / "case"
        folder.mkdir()
        built[key] = (_build_output_case(name, small_render, folder) if group == "output" else
                      _build_release_case(name, folder) if group == "release" else
                      _build_pickle_case(name, folder) if group == "segment pickle" else
                      _build_character_case(name, demo_manifest, folder) if group == "character" else
                      _build_house_case(name, demo_manifest, folder) if group == "house" else
                      _build_dataset_case(name, demo_manifest, folder) if group == "dataset" else
                      _build_model_case(name, demo_manifest, folder))
    with ThreadPoolExecutor(2) as pool:
        for case in built.values():
            case.run(runner, pool)
        for case in built.values():
            for _, result in case.pending:
                result.exception()  # wait for all before any is checked
    return built


# A case that needs no fixture reads none: the fixture-free run (tests/test_fixture_free.py)
# leaves it to the main run, which builds every case once.
@pytest.mark.parametrize("case", [pytest.param(key, marks=needs(SEGMENT) if _needs_segment(key) else
                                               pytest.mark.no_fixtures) for key in ALL_CASES])
def test_a_hostile_file_is_refused_by_every_reader_in_one_line(cases, case):
    cases[case].check()


@needs(SEGMENT)
def test_the_real_segment_and_its_release_still_import(runner, tmp_path):
    """The same reader accepts the untampered files (the fuzz's cases fail for their tampering)."""
    _write_release(tmp_path / "release", _segment_arrays())
    for source in (tmp_path / "release", SEGMENT):
        result = runner.run(["import-trumans", source, "--out", tmp_path / source.name, "--model", "standin"],
                            tmp_path, tmp_path / "logs")
        assert result.returncode == 0, result.stderr[-800:]
        assert list((tmp_path / source.name).glob("*/sequence.yaml"))


# ---- a downloaded output that ships links where `view` writes or serves ------------------------------

@pytest.mark.parametrize("link", ["site", "site/assets", "site/seq"])
def test_view_never_writes_through_a_link_the_download_ships(small_render, runner, tmp_path, link):
    """`view DIR` writes its site inside the dataset: where the download holds site/ (or a folder
    in it) as a link to a folder outside, view refuses in one line and the outside is unchanged."""
    downloaded = tmp_path / "downloaded"
    shutil.copytree(small_render, downloaded, symlinks=True)
    victim = tmp_path / "outside"
    victim.mkdir()
    (victim / "viewer.js").write_text("the victim's own file")
    where = downloaded / link
    where.parent.mkdir(parents=True, exist_ok=True)
    where.symlink_to(victim, target_is_directory=True)
    result = runner.run(["view", downloaded, "--quiet", "--format", "png"], tmp_path, tmp_path / "logs")
    _assert_refused("view", result, "link")
    assert sorted(p.name for p in victim.iterdir()) == ["viewer.js"]
    assert (victim / "viewer.js").read_text() == "the victim's own file"


def test_serve_answers_only_regular_files_inside_the_site(small_render, tmp_path, monkeypatch):
    """A site holding links (leak.txt -> /etc/passwd, root -> /): 404 for both and for a folder
    without index.html (no listing), 200 for the page; 40 idle connections (past the bound) do
    not stop it answering once they time out, and print no traceback."""
    import socket
    import threading
    import time
    import urllib.error
    import urllib.request

    from render.view import serve as serving
    from render.view.site import build_site

    site = build_site(small_render, out=tmp_path / "site", progress=False, fmt="png").parent
    (site / "leak.txt").symlink_to("/etc/passwd")
    (site / "root").symlink_to("/", target_is_directory=True)
    monkeypatch.setattr(serving._SiteHandler, "timeout", 1)
    server = serving.bind(site, 0)
    port = server.server_address[1]
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()

    def status(path):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=5) as reply:
                return reply.status
        except urllib.error.HTTPError as exc:
            return exc.code
    try:
        assert status("/index.html") == 200 and status("/") == 200
        assert status("/leak.txt") == 404 and status("/root/") == 404 and status("/root/etc/passwd") == 404
        assert status("/seq/") == 404  # a folder without its page: no listing
        idle = [socket.create_connection(("127.0.0.1", port)) for _ in range(40)]
        time.sleep(2.5)  # past the idle timeout: their slots are free again
        assert status("/index.html") == 200
        for sock in idle:
            sock.close()
    finally:
        server.shutdown()
        server.server_close()


def test_a_linked_sequence_folder_beside_real_ones_is_left_out_with_one_warning(small_render, runner, tmp_path):
    """A batch root with one real sequence folder and one linked to a render outside: `index`
    indexes the real one only (it once wrote the outside render's rows into the root's
    index.parquet), saying once that it left the link out."""
    from render.output.dataset import read_index

    root = tmp_path / "batch"
    root.mkdir()
    shutil.copytree(small_render, root / "seq_a", symlinks=True)
    shutil.copytree(small_render, tmp_path / "elsewhere", symlinks=True)
    (root / "seq_b").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    result = runner.run(["index", root, "--quiet"], tmp_path, tmp_path / "logs")
    assert result.returncode == 0, result.stderr[-800:]
    warnings = [line for line in result.stderr.splitlines() if "never followed" in line]
    assert len(warnings) == 1 and "seq_b" in warnings[0], result.stderr
    assert {row["folder"] for row in read_index(root)} == {"seq_a"}
