"""A dataset take (scenes/importers/hsi_datasets/) as what a sequence is made of: the person's
parameters at the sequence's frames, its transform to the world, and its objects' and scene's
meshes with their per-frame world poses. Plain records: scenes/sequence/manifest.py makes the
instances and the person of them."""
import logging
from dataclasses import dataclass, field

import numpy as np

from scenes import exact_math
from scenes.errors import InputError
from scenes.importers.hsi_datasets import read_take
from scenes.importers.meshes import load_mesh_parts
from scenes.sequence.motion import windowed

log = logging.getLogger(__name__)

FLOOR_STRIDE = 5  # frames whose body is posed to find the lowest point of a take with no floor
SCALE_TOLERANCE = 1e-6  # relative: one scale over the take (datasets store rotations in float32)


@dataclass
class TakeInSequence:
    take: object                 # the DatasetTake
    params: dict                 # at the sequence's frames
    model_to_world: np.ndarray   # the manifest's model_to_world after the dataset's own
    objects: list = field(default_factory=list)  # TakeMesh, poses (T, 4, 4)
    scenes: list = field(default_factory=list)   # TakeMesh, poses (4, 4)


@dataclass
class TakeMesh:
    name: str
    class_name: str
    parts: list
    poses: np.ndarray            # world from the mesh file's space: (T, 4, 4) moving, (4, 4) static
    mesh: object                 # the file (what an augmented manifest names)
    up: str = "z"
    scale: object = 1.0          # the uniform scale taken out of the poses (a float, or (T,) per frame)
    object_from_part: np.ndarray | None = None  # (P, 4, 4), or (T, P, 4, 4) with a per-frame scale


def poses_at(poses, times):
    """(T', 4, 4) rigid poses (with a uniform scale) at fractional frame times: rotations by
    slerp, translations and scales linearly; a recorded frame keeps its pose bit for bit."""
    from scipy.spatial.transform import Rotation, Slerp

    total = len(poses)
    times = np.asarray(times, np.float64)
    lo = np.minimum(np.floor(times).astype(int), total - 1)
    hi = np.minimum(lo + 1, total - 1)
    alpha = times - lo
    if np.all(alpha < 1e-12):
        return poses[lo].copy()
    scale = np.cbrt(np.linalg.det(poses[:, :3, :3]))
    rotations = Rotation.from_matrix(poses[:, :3, :3] / scale[:, None, None])
    out = np.tile(np.eye(4), (len(times), 1, 1))
    slerp = Slerp(np.arange(total, dtype=np.float64), rotations) if total > 1 else None
    rot = slerp(np.clip(times, 0, total - 1)).as_matrix() if slerp is not None else np.repeat(
        rotations.as_matrix(), len(times), 0)
    s = scale[lo] * (1 - alpha) + scale[hi] * alpha
    out[:, :3, :3] = rot * s[:, None, None]
    out[:, :3, 3] = poses[lo, :3, 3] * (1 - alpha)[:, None] + poses[hi, :3, 3] * alpha[:, None]
    exact = alpha < 1e-12
    out[exact] = poses[lo[exact]]
    return out


def _scale_into_parts(parts, poses):
    """(parts, rigid poses, scale): a placement s R v + t (OMOMO) as a rigid track over the mesh
    scaled once (a constant s, as OMOMO's objects have) or per frame (object_from_part (T, P, 4,
    4)), so every reader of a rigid track (exports, B.5) gets a rotation and a translation."""
    import dataclasses

    nodes = np.stack([p.node_transform for p in parts])
    scale = np.cbrt(np.linalg.det(poses[:, :3, :3]))
    if np.abs(scale - 1).max() < SCALE_TOLERANCE:
        return parts, nodes, poses, 1.0
    rigid = poses.copy()
    rigid[:, :3, :3] /= scale[:, None, None]
    if np.ptp(scale) <= SCALE_TOLERANCE * scale[0]:
        s = float(scale[0])
        scaled = [dataclasses.replace(p, vertices=p.vertices * s, node_transform=_scaled_node(p.node_transform, s))
                  for p in parts]
        return scaled, np.stack([p.node_transform for p in scaled]), rigid, s
    per_frame = np.stack([exact_math.matmul(np.diag([s, s, s, 1.0]), nodes) for s in scale])  # (T, P, 4, 4)
    return parts, per_frame, rigid, scale


def _scaled_node(node, s):
    """A part's node transform with its translation scaled: s (N v + n) = N (s v) + s n."""
    out = np.array(node, np.float64)
    out[:3, 3] *= s
    return out


def _lowest_point(params, take, model_path, to_world):
    """The lowest body vertex over a stride of the take's frames, in the world (no floor stored)."""
    from scenes.body.body_model import BodyModel
    from scenes.conventions import transform_points

    model = BodyModel.load(model_path)
    if take.v_template is not None:
        model = model.with_template(take.v_template)
    frames = np.arange(0, len(params["transl"]), FLOOR_STRIDE)
    p = {k: (v if k == "betas" else v[frames]) for k, v in params.items()}
    out = model.forward(p["global_orient"], p["body_pose"], p["left_hand_pose"], p["right_hand_pose"], p["transl"],
                        betas=p["betas"], jaw_pose=p.get("jaw_pose"), leye_pose=p.get("leye_pose"),
                        reye_pose=p.get("reye_pose"), expression=p.get("expression"), use_pca=take.use_pca,
                        flat_hand_mean=take.flat_hand_mean, with_normals=False)
    return float(transform_points(to_world, out.vertices)[..., 2].min())


def take_in_sequence(spec, where, root, manifest, manifest_path, model_path) -> TakeInSequence:
    """The manifest person `spec` (motion_format a dataset) read as its dataset stores it."""
    given = lambda value: None if value is None else root / value  # noqa: E731
    motion = root / spec.motion
    if not motion.exists():
        raise InputError(f"{spec.motion_format} file or folder not found", file=motion, field=f"{where}.motion")
    take = read_take(spec.motion_format, motion, spec.sequence, given(spec.dataset_root), given(spec.dataset_scene),
                     spec.rotations)
    params, times = windowed(take.params, take.fps, motion, spec.frame_start, manifest.frames, manifest.fps,
                             spec.resample, take.use_pca, manifest=manifest_path)
    if take.smplh_betas and spec.betas is None and np.any(params.get("betas", 0) != 0):
        log.warning("%s: SMPL+H body; its betas are SMPL+H shape coefficients, not SMPL-X's, so they are not used "
                    "(mean shape). Give SMPL-X betas with `%s.betas`.", motion, where)
    if take.smplh_betas:
        params["betas"] = np.zeros(10)
    manifest_to_world = np.eye(4) if spec.model_to_world is None else np.asarray(spec.model_to_world, np.float64)
    to_world = exact_math.matmul(manifest_to_world, take.model_to_world)
    if take.place_on_floor:
        lift = np.eye(4)
        lift[2, 3] = -_lowest_point(params, take, model_path, to_world)
        to_world = exact_math.matmul(lift, to_world)
        manifest_to_world = exact_math.matmul(lift, manifest_to_world)
    out = TakeInSequence(take, params, to_world)
    if spec.objects:
        for obj in take.objects:
            poses = exact_math.matmul(to_world, poses_at(obj.poses, times))
            parts, object_from_part, poses, scale = _scale_into_parts(load_mesh_parts(obj.mesh, obj.up), poses)
            out.objects.append(TakeMesh(obj.name, obj.class_name, parts, poses, obj.mesh, obj.up, scale,
                                        object_from_part))
    for k, scene in enumerate(take.scenes):
        world = exact_math.matmul(manifest_to_world, scene.transform)
        out.scenes.append(TakeMesh(f"{take.dataset}_scene" + (f"_{k}" if k else ""), "other",
                                   load_mesh_parts(scene.mesh), world, scene.mesh))
    return out
