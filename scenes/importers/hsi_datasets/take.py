"""One take of a human–object dataset as the sequence loader takes it: the SMPL-X parameters
(the project's names), their frame rate, the dataset's transform to the z-up world, the moving
objects (mesh + world-from-mesh per frame) and the static scene that comes with it.

Every reader (one module per dataset) builds a DatasetTake from files read through the
project's restricted readers only, and checks every array it uses here (shape, numbers,
finite), one line naming the file and key."""
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import exact_math
from scenes.errors import InputError, check_finite, check_shape
from scenes.io_utils import inside


@dataclass
class TakeObject:
    name: str                   # the dataset's object name (kept in labels.json)
    class_name: str             # the project's class (scenes/classes.py)
    mesh: Path
    poses: np.ndarray           # (T, 4, 4) world from the mesh's own space, at the take's frame rate
    up: str = "z"               # the mesh file's up axis as the dataset stores it (its poses act on it as stored)


@dataclass
class TakeScene:
    mesh: Path
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))  # world from the scene file


@dataclass
class DatasetTake:
    dataset: str
    name: str                   # the take (a sequence name, a folder)
    params: dict                # SMPL-X parameters (scenes/sequence/motion.py names), per frame
    fps: float
    model_to_world: np.ndarray  # (4, 4): the dataset's frame to the z-up world
    objects: list = field(default_factory=list)
    scenes: list = field(default_factory=list)
    v_template: np.ndarray | None = None  # GRAB: the subject's personalised template (V, 3)
    v_template_path: Path | None = None   # the mesh file it was read from
    use_pca: bool = False
    flat_hand_mean: bool = True
    gender: str = "neutral"
    smplh_betas: bool = False   # the body is SMPL+H: its betas are not SMPL-X's (not used)
    place_on_floor: bool = False  # a camera frame with no floor: the body's lowest point is set on z = 0
    notes: dict = field(default_factory=dict)  # what the reader decided (HOI-M3's rotation layout), for meta


def array(data, key, path, shape, kind="f"):
    """data[key] as float64 (or int64 for kind "i") of this shape (None: any length), finite:
    one line naming the file and key otherwise."""
    if not isinstance(data, dict) or key not in data:
        raise InputError("missing key", file=path, field=key)
    value = data[key]
    try:
        value = np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(f"is not an array ({type(value).__name__})", file=path, field=key) from None
    if value.dtype.kind not in ("fiub" if kind == "f" else "iub"):
        raise InputError(f"holds {value.dtype} values, expected numbers", file=path, field=key)
    check_shape(value, shape, file=path, field=key)
    return check_finite(value.astype(np.float64 if kind == "f" else np.int64), file=path, field=key)


def mapping(data, key, path):
    if not isinstance(data, dict) or key not in data:
        raise InputError("missing key", file=path, field=key)
    if not isinstance(data[key], dict):
        raise InputError(f"must be a mapping, got {type(data[key]).__name__}", file=path, field=key)
    return data[key]


def text(data, key, path, default=None):
    value = data.get(key, default) if isinstance(data, dict) else default
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("latin1")
    if value is None:
        raise InputError("missing key", file=path, field=key)
    if not isinstance(value, str):
        raise InputError(f"must be text, got {type(value).__name__}", file=path, field=key)
    return value


def same_length(path, **arrays):
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        first = next(iter(lengths))
        other = next(k for k, n in lengths.items() if n != lengths[first])
        raise InputError(f"has {lengths[other]} frames but {first} has {lengths[first]}", file=path, field=other)


def rigid_poses(rotations, translations, scale=None):
    """(T, 4, 4) from rotation matrices (T, 3, 3), translations (T, 3) and scales (T,) or None:
    v_world = s R v + t."""
    poses = np.tile(np.eye(4), (len(rotations), 1, 1))
    s = np.ones(len(rotations)) if scale is None else np.asarray(scale, np.float64).reshape(-1)
    poses[:, :3, :3] = rotations * s[:, None, None]
    poses[:, :3, 3] = translations
    return poses


def axis_angle_poses(rotvecs, translations):
    from scipy.spatial.transform import Rotation

    return rigid_poses(Rotation.from_rotvec(rotvecs).as_matrix(), translations)


def rotation_check(rotations, path, key):
    """(T, 3, 3) rotation matrices, each orthonormal with determinant +1 (to 1e-3)."""
    gram = np.einsum("tij,tkj->tik", rotations, rotations)
    bad = np.abs(gram - np.eye(3)).max(axis=(1, 2)) > 1e-3
    det = np.linalg.det(rotations)
    bad |= np.abs(det - 1) > 1e-3
    if bad.any():
        raise InputError("is not a rotation matrix (orthonormal, determinant +1)", file=path, field=key,
                         frame=int(np.flatnonzero(bad)[0]))
    return rotations


def compose(*matrices):
    out = np.eye(4)
    for m in matrices:
        out = exact_math.matmul(out, np.asarray(m, np.float64))
    return out


def existing(path, field_name, what="file"):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found", file=path, field=field_name)
    return path


def listed(folder, paths):
    """`paths` found by listing `folder` (frame folders, sequence files), each checked to stay
    inside it: a link out of a downloaded dataset is refused, not followed."""
    for path in paths:
        inside(folder, path, file=path)
    return paths


def betas_of(data, key, path):
    """One shape vector (B,): a (B,) array, or (1, B) / (T, B) rows that are all the same."""
    if not isinstance(data, dict) or key not in data:
        raise InputError("missing key", file=path, field=key)
    ndim = np.ndim(data[key])
    if ndim not in (1, 2):
        raise InputError(f"has shape {np.shape(data[key])}, expected (B,) or (1, B)", file=path, field=key)
    value = array(data, key, path, (None,) * ndim)
    if ndim == 2:
        if len(value) == 0 or np.abs(value - value[:1]).max() > 0:
            raise InputError(f"has {len(value)} different shape rows; one body shape per take is read", file=path,
                             field=key)
        value = value[0]
    return value


def mesh_vertices(path, field_name):
    """(V, 3) vertices of a mesh file as stored (trimesh, no processing): a personalised template."""
    import trimesh

    path = existing(path, field_name, "mesh")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for corrupt files
        raise InputError(f"cannot read mesh ({type(exc).__name__}: {exc})", file=path, field=field_name) from None
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not len(vertices) or not np.isfinite(vertices).all():
        raise InputError("holds no finite vertices", file=path, field=field_name)
    return vertices


def relative_file(root, relative, path, field_name):
    """A path the dataset stores relative to its root (GRAB: 'tools/object_meshes/...'): each
    component a safe name, inside root."""
    from scenes.io_utils import confined

    if not isinstance(relative, str) or not relative:
        raise InputError(f"must be a relative path, got {relative!r:.60}", file=path, field=field_name)
    parts = [p for p in relative.replace("\\", "/").split("/") if p not in ("", ".")]
    return confined(root, *parts, what="path component", file=path, field=field_name)
