"""`hsi-render import-trumans`: TRUMANS data -> hsi-render sequence manifests (z-up).

Two inputs are understood:
  * the released layout under ROOT: concatenated per-frame arrays (`human_pose.npy (N, 63)`,
    `human_orient.npy`, `human_transl.npy`, `left_hand_pose.npy`, `right_hand_pose.npy`,
    `seg_name.npy`, `frame_id.npy`, `scene_flag.npy` into `scene_list.npy`, `action_label.npy
    (N, 10)`), `Object_all/Object_pose/<seg>.npy` (dict name -> location (T, 3) y-up, rotation
    (T, 3) xyz Euler), `Object_all/Object_mesh/<name>.obj`, `Scene/<scene>.obj`, `Actions/<seg>.txt`;
  * per-segment pickles `*_smplx_results.pkl` (as in the official visualiser), with an optional
    scene mesh (`--scene room.glb`).
TRUMANS is y-up (floor y = 0, the body faces +z at zero yaw); hsi-render is z-up. The body is
converted by `model_to_world = Y_UP_TO_Z_UP`, meshes by `up: y`, and object poses P_y by
C·P_y·C⁻¹ with C = Y_UP_TO_Z_UP. Splits follow B.2 (scenes 1–70 train, 71–80 val, 91–100 test).
"""
import contextlib
import io
import pickle
import re
from pathlib import Path

import numpy as np
import yaml

from scenes.body.standin_model import write_standin
from scenes.classes import OBJECT_CLASSES
from scenes.conventions import Y_UP_TO_Z_UP
from scenes.errors import InputError, check_finite
from scenes.importers.safe_arrays import load_npy
from scenes.importers.safe_pickle import NumpyOnlyUnpickler, load_numpy_pickle
from scenes.io_utils import atomic_path, inside, readable_inside, remove_written_folder, safe_name, write_text
from scenes.sequence.motion import checked_params, save_motion
from scenes.sequence.pose_tracks import save_pose_track

DEFAULT_SPLITS = {"train": (1, 70), "val": (71, 80), "test": (91, 100)}
TRUMANS_ACTIONS = ["lie down", "squat", "mouse", "keyboard", "laptop", "phone", "book", "bottle", "pen", "vase"]
FPS = 30


# each released array: its width per row (a tuple), or "text" / "integer" for one value per row
RELEASE_ARRAYS = {"human_pose": (63,), "human_orient": (3,), "human_transl": (3,), "left_hand_pose": (45,),
                  "right_hand_pose": (45,), "seg_name": "text", "frame_id": "integer", "scene_flag": "integer",
                  "scene_list": "text", "action_label": (len(TRUMANS_ACTIONS),)}
SEGMENT_KEYS = ("global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "jaw_pose", "expression", "transl",
                "betas")


def _release_array(root, key, kind):
    """One released array, read as data (no link, no pickle, its header checked before it is
    read) and checked to be what RELEASE_ARRAYS says: InputError naming the file otherwise."""
    path = root / f"{key}.npy"
    if not path.exists() and not path.is_symlink():
        raise InputError("missing TRUMANS array", file=path)
    arr = load_npy(readable_inside(root, path))
    if kind == "text":
        ok = arr.ndim == 1 and arr.dtype.kind in "US"
        want = "one text value per row"
    elif kind == "integer":
        ok = arr.ndim == 1 and arr.dtype.kind in "iu"
        want = "one integer per row"
    else:
        ok = arr.ndim == 2 and arr.shape[1:] == kind and arr.dtype.kind in "fiub"
        want = f"(N, {kind[0]}) numbers"
    if not ok:
        raise InputError(f"has shape {arr.shape} ({arr.dtype}), expected {want}", file=path)
    return check_finite(arr, file=path) if arr.dtype.kind == "f" else arr


def split_for(scene_id, splits=None):
    """The split (train/val/test) of a TRUMANS scene number, by the release's ranges or
    `splits`."""
    splits = splits or DEFAULT_SPLITS
    if scene_id is None:
        return "none"
    for name, (lo, hi) in splits.items():
        if lo <= scene_id <= hi:
            return name
    return "none"


def scene_number(name):
    """The TRUMANS scene number in a segment or scene name, or None."""
    match = re.search(r"(\d+)", str(name))
    return int(match.group(1)) if match else None


def load_object_npy(path):
    """An object-dtype .npy (a pickled dict) read with the numpy-only unpickler."""
    fmt = np.lib.format
    with open(path, "rb") as fh:
        try:
            version = fmt.read_magic(fh)
            (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(fh)
            data = NumpyOnlyUnpickler(io.BytesIO(fh.read()), encoding="latin1").load()
        except (pickle.UnpicklingError, EOFError, ValueError, KeyError, TypeError, IndexError,
                AttributeError, ImportError, OverflowError) as exc:  # what corrupt pickles raise
            raise InputError(f"not a numpy-only pickled .npy ({type(exc).__name__}: {exc})", file=path) from None
        except (MemoryError, RecursionError) as exc:  # a forged length or a nesting past any data
            raise InputError(f"not a numpy-only pickled .npy ({type(exc).__name__})", file=path) from None
    if isinstance(data, np.ndarray) and data.dtype == object and data.shape == ():
        data = data.item()
    if not isinstance(data, dict):
        raise InputError(f"holds a {type(data).__name__}, expected a dict name -> {{location, rotation}}", file=path)
    return data


def _convert_pose(location, rotation_xyz):
    from scipy.spatial.transform import Rotation

    poses = np.tile(np.eye(4), (len(location), 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("xyz", rotation_xyz).as_matrix()
    poses[:, :3, 3] = location
    return Y_UP_TO_Z_UP @ poses @ np.linalg.inv(Y_UP_TO_Z_UP)


def _model_entry(model, out_dir):
    if model == "standin":
        path = write_standin(out_dir / "SMPLX_MALE.npz")
        return path.name
    path = Path(model).resolve()
    if not path.is_file():
        raise InputError("SMPL-X model file not found (pass --model PATH or --model standin)", file=path)
    return str(path)


def _write_manifest(path, manifest):
    write_text(path, yaml.safe_dump(manifest, sort_keys=False))
    return path


def import_segment_pickle(pkl, out_dir, model, scene_mesh=None, scene_id=None, splits=None):
    """One `*_smplx_results.pkl` segment -> OUT/<segment>/sequence.yaml."""
    pkl = Path(pkl)
    data = load_numpy_pickle(pkl, sparse=False)
    if not isinstance(data, dict):
        raise InputError(f"holds a {type(data).__name__}, expected a dict of SMPL-X parameter arrays", file=pkl)
    name = safe_name(pkl.name.replace("_smplx_results.pkl", ""), what="segment name", file=pkl)
    seq_dir = inside(out_dir, Path(out_dir) / name, file=pkl)
    params = checked_params({k: data[k] for k in SEGMENT_KEYS if k in data}, pkl)
    frames = len(params["global_orient"])
    if frames == 0:
        raise InputError("holds no frames", file=pkl, field="global_orient")
    save_motion(seq_dir / "motion.npz", params)
    manifest = {
        "format": "hsi-render/sequence-1", "name": name, "fps": FPS, "frames": frames,
        "split": split_for(scene_id, splits), "scene_id": scene_id,
        "human": {"name": "human", "model": _model_entry(model, seq_dir), "gender": "male",
                  "motion": "motion.npz", "motion_format": "smplx", "flat_hand_mean": True,
                  "model_to_world": Y_UP_TO_Z_UP.tolist()},
    }
    if scene_mesh is not None:
        manifest["static"] = [{"name": "scene", "class": "other", "mesh": str(Path(scene_mesh).resolve()),
                               "expand": True}]
    return _write_manifest(seq_dir / "sequence.yaml", manifest)


def import_release(root, out_dir, model, segment=None, splits=None):
    """The released layout -> one manifest per segment. Returns the manifest paths."""
    root, out_dir = Path(root), Path(out_dir)
    arrays = {key: _release_array(root, key, kind) for key, kind in RELEASE_ARRAYS.items()
              if key != "action_label" or (root / f"{key}.npy").exists() or (root / f"{key}.npy").is_symlink()}
    seg_names = arrays["seg_name"].astype(str)
    total = len(seg_names)
    if total == 0:
        raise InputError("holds no frames: an empty release", file=root / "seg_name.npy", field="seg_name")
    for key, arr in arrays.items():
        if key != "scene_list" and len(arr) != total:
            raise InputError(f"has {len(arr)} rows, seg_name has {total}", file=root / f"{key}.npy", frame=min(len(arr), total))
    flags = arrays["scene_flag"]
    outside = np.flatnonzero((flags < 0) | (flags >= len(arrays["scene_list"])))
    if len(outside):
        raise InputError(f"flag {int(flags[outside[0]])} is not an index into scene_list.npy's "
                         f"{len(arrays['scene_list'])} scene(s)", file=root / "scene_flag.npy", frame=int(outside[0]))
    written = []
    with _removed_on_failure(out_dir):
        for seg in map(str, dict.fromkeys(seg_names)):
            if segment is not None and seg != segment:
                continue
            written.append(_import_release_segment(root, out_dir, model, splits, arrays, seg_names, seg))
    if segment is not None and not written:
        raise InputError(f"no segment named '{segment}'", file=root / "seg_name.npy", field="seg_name")
    return written


@contextlib.contextmanager
def _removed_on_failure(out_dir):
    """A refusal leaves nothing it wrote: the segment folders this import made are removed (the
    ones that were there before stay)."""
    out_dir = Path(out_dir)
    before = set(out_dir.iterdir()) if out_dir.is_dir() else set()
    try:
        yield
    except BaseException:
        if out_dir.is_dir():
            for made in set(out_dir.iterdir()) - before:
                if made.is_dir():
                    remove_written_folder(made)  # never through a link
                else:
                    made.unlink(missing_ok=True)
        raise


def _import_release_segment(root, out_dir, model, splits, arrays, seg_names, seg):
    """One segment of the release -> its folder and manifest (the manifest's path)."""
    rows = np.flatnonzero(seg_names == seg)
    rows = rows[np.argsort(arrays["frame_id"][rows], kind="stable")]
    scene_name = str(arrays["scene_list"][int(arrays["scene_flag"][rows[0]])])
    # a name becomes an instance name and a path: one component (an absolute path named a mesh
    # outside the release)
    safe_name(scene_name, what="scene name", file=root / "scene_list.npy", field="scene_list")
    scene_id = scene_number(scene_name)
    safe_name(seg, what="segment name", file=root / "seg_name.npy", field="seg_name")
    seq_dir = inside(out_dir, out_dir / seg, file=root / "seg_name.npy", field="seg_name")
    params = {"global_orient": arrays["human_orient"][rows], "body_pose": arrays["human_pose"][rows],
              "transl": arrays["human_transl"][rows], "left_hand_pose": arrays["left_hand_pose"][rows],
              "right_hand_pose": arrays["right_hand_pose"][rows], "betas": np.zeros(10)}
    save_motion(seq_dir / "motion.npz", params)
    frames = len(rows)
    manifest = {"format": "hsi-render/sequence-1", "name": seg, "fps": FPS, "frames": frames,
                "split": split_for(scene_id, splits), "scene_id": scene_id, "static": [], "rigid": []}
    scene_mesh = root / "Scene" / f"{scene_name}.obj"
    if not scene_mesh.is_file():  # hsi-render's export keeps meshes out of Scene/ (the trainer lists it)
        scene_mesh = root / "Scene_mesh" / f"{scene_name}.obj"
    if scene_mesh.is_file() or scene_mesh.is_symlink():
        readable_inside(root, scene_mesh)  # a link the release ships is never written into a manifest
        manifest["static"].append({"name": scene_name, "class": "other", "mesh": str(scene_mesh.resolve()),
                                   "up": "y"})
    pose_file = root / "Object_all" / "Object_pose" / f"{seg}.npy"
    if pose_file.is_file():
        for obj_name, track in load_object_npy(readable_inside(root, pose_file)).items():
            safe_name(obj_name, what="object name", file=pose_file)
            if not isinstance(track, dict) or not {"location", "rotation"} <= set(track):
                raise InputError("needs a dict with 'location' (T, 3) and 'rotation' (T, 3)", file=pose_file,
                                 field=obj_name)
            mesh = readable_inside(root, root / "Object_all" / "Object_mesh" / f"{obj_name}.obj")
            location, rotation = (np.asarray(track[k]) for k in ("location", "rotation"))
            for key, arr in (("location", location), ("rotation", rotation)):
                if arr.ndim != 2 or arr.shape[1] != 3 or arr.dtype.kind not in "fiu" or len(arr) != len(location):
                    raise InputError(f"{key} has shape {arr.shape}, expected ({len(location)}, 3) numbers",
                                     file=pose_file, field=f"{obj_name}.{key}")
                check_finite(arr.astype(np.float64), file=pose_file, field=f"{obj_name}.{key}")
            poses = _convert_pose(location.astype(np.float64), rotation.astype(np.float64))
            if len(poses) != frames:
                raise InputError(f"object '{obj_name}' has {len(poses)} frames, the motion {frames}",
                                 file=pose_file, field=obj_name)
            save_pose_track(inside(seq_dir, seq_dir / f"pose_{obj_name}.npy", file=pose_file, field=obj_name), poses)
            manifest["rigid"].append({"name": obj_name, "class": _guess_class(obj_name),
                                      "mesh": str(mesh.resolve()), "poses": f"pose_{obj_name}.npy", "up": "y"})
    if "action_label" in arrays:
        with atomic_path(seq_dir / "actions.npy") as tmp, open(tmp, "wb") as fh:
            np.save(fh, arrays["action_label"][rows].astype(bool))
        manifest["actions"] = {"names": TRUMANS_ACTIONS, "labels": "actions.npy"}
    manifest["human"] = {"name": "human", "model": _model_entry(model, seq_dir), "gender": "male",
                         "motion": "motion.npz", "motion_format": "smplx",
                         "model_to_world": Y_UP_TO_Z_UP.tolist()}
    return _write_manifest(seq_dir / "sequence.yaml", manifest)


def _guess_class(name):
    lowered = name.lower()
    for cls in OBJECT_CLASSES:
        if cls.split("_")[-1] in lowered:
            return cls
    return "other"


def import_trumans(root, out_dir, model, segment=None, scene_mesh=None, scene_id=None, splits=None):
    """TRUMANS data (a release folder or one segment's _smplx_results.pkl) -> sequence manifests
    under out_dir, one per segment; returns their paths."""
    root = Path(root)
    if not root.exists():
        raise InputError("TRUMANS root not found", file=root)
    if (root / "seg_name.npy").is_file():
        return import_release(root, out_dir, model, segment, splits)
    pickles = sorted(root.glob("*_smplx_results.pkl")) if root.is_dir() else [root]
    if segment is not None:
        pickles = [p for p in pickles if p.name.startswith(segment)]
    if not pickles:
        raise InputError("neither the released layout (seg_name.npy) nor *_smplx_results.pkl found", file=root)
    if scene_mesh is None and root.is_dir() and (root / "room.glb").is_file():
        scene_mesh = root / "room.glb"
    with _removed_on_failure(out_dir):
        return [import_segment_pickle(p, out_dir, model, scene_mesh, scene_id, splits) for p in pickles]
