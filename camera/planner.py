"""The adaptive camera of TRUMANS B.7: ring proposals per keyframe, hand visibility by ray
casting, a per-keyframe threshold, exact Viterbi, and a spline between keyframes."""
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from camera.pinhole import intrinsics_from_fov
from scenes import exact_math
from scenes.body.smplx_layout import HAND_JOINT_SETS
from scenes.conventions import transform_points
from scenes.engines.geometry_queries import MeshQuery
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT

from .config import PlannerConfig
from .dp import distinct_paths, viterbi
from .human_frame import human_frames, ring_positions
from .trajectory import cameras_along, interpolate_angles, keyframe_indices


@dataclass
class PlanResult:
    cameras: list
    plan: dict
    theta: np.ndarray
    radius: np.ndarray
    origin: np.ndarray
    facing: np.ndarray
    timings: dict = field(default_factory=dict)
    alternatives: list = field(default_factory=list)  # camera lists of the next-best distinct paths


def _dynamic_trees(assembler):
    """Per dynamic part: (instance, part index, BVH in part space) for closest points."""
    return [(inst, p, MeshQuery(part.vertices, part.faces))
            for inst in assembler.instances if inst.dynamic for p, part in enumerate(inst.parts)]


def hand_object_distances(assembler, frame, joints, trees=None):
    """Min distance of each hand's joints to the dynamic objects' surfaces: {"left": d, "right": d}."""
    trees = _dynamic_trees(assembler) if trees is None else trees
    out = {}
    for side, idx in HAND_JOINT_SETS.items():
        pts = joints[list(idx)]
        best = np.inf
        for inst, p, mesh in trees:
            world = inst.part_transforms(frame)[p]
            scale = np.cbrt(abs(exact_math.determinant_3x3(world[:3, :3])))
            local = transform_points(exact_math.inverse_affine(world), pts)
            lo, hi = mesh.bounds
            gap = np.linalg.norm(np.maximum(0, np.maximum(lo - local, local - hi)), axis=1).min() * scale
            if gap >= min(best, 1e3):
                continue  # its bounding box is already farther than the best surface
            reach = gap / scale + float(np.linalg.norm(hi - lo)) + 1e-3  # the surface is within this
            _, dist, _, _ = mesh.query(local, reach)
            best = min(best, float(dist.min()) * scale)
        out[side] = best
    return out


def active_hand(distances, threshold):
    """The hand nearest a dynamic object; the right hand when both are farther than threshold."""
    if min(distances.values()) > threshold:
        return "right"
    return min(distances, key=distances.get)


def visibility_counts(assembler, scenes, cfg, keyframes, joints_k, origin_k, facing_k, angles, hands,
                      body_vertices=None):
    """Visible-joint counts (K, N) and proposal validity (K, N) and radii (K, N)."""
    k_count, n = len(keyframes), len(angles)
    K = intrinsics_from_fov(cfg.width, cfg.height_px, cfg.fov_x)
    # Validity: pull each proposal in along its ring ray until it clears static geometry.
    centre = origin_k.copy()
    centre[:, 2] += cfg.camera_height
    ring = ring_positions(origin_k, facing_k, angles, cfg.radius, cfg.camera_height)  # (K, N, 3)
    out_dirs = ((ring - centre[:, None]) / cfg.radius).reshape(-1, 3)
    t_block = scenes.first_hit_static(np.repeat(centre, n, axis=0), out_dirs, np.full(k_count * n, cfg.radius))
    radius = np.where(np.isfinite(t_block), t_block - cfg.wall_margin, cfg.radius).reshape(k_count, n)
    valid = radius >= cfg.min_radius
    radius = np.clip(radius, cfg.min_radius, cfg.radius)
    eyes = ring_positions(origin_k, facing_k, angles, radius, cfg.camera_height)  # (K, N, 3)
    # Rays camera -> hand joint, for all keyframes: static part in one call.
    targets = np.stack([joints_k[k][list(HAND_JOINT_SETS[hands[k]])] for k in range(k_count)])  # (K, J, 3)
    j_count = targets.shape[1]
    o = np.repeat(eyes[:, :, None], j_count, axis=2)                   # (K, N, J, 3)
    vec = targets[:, None] - o
    length = np.linalg.norm(vec, axis=-1)
    d = vec / length[..., None]
    max_t = length + cfg.visible_distance
    t_static = scenes.first_hit_static(o.reshape(-1, 3), d.reshape(-1, 3), max_t.ravel()).reshape(o.shape[:3])
    t_dynamic = np.empty_like(t_static)
    t0 = time.perf_counter()
    for k, frame in enumerate(keyframes):
        scenes.set_frame(frame, None if body_vertices is None else body_vertices[k])
        t_dynamic[k] = scenes.first_hit_dynamic(o[k].reshape(-1, 3), d[k].reshape(-1, 3),
                                                max_t[k].ravel()).reshape(n, j_count)
    dynamic_s = time.perf_counter() - t0
    t_hit = np.minimum(t_static, t_dynamic)
    # A ray that reaches the joint unobstructed (joint outside every mesh) sees it.
    t_hit = np.where(np.isfinite(t_hit), t_hit, length)
    hit = o + d * t_hit[..., None]
    near = np.linalg.norm(hit - targets[:, None], axis=-1) < cfg.visible_distance
    # Project every hit into its own proposal camera at once (optical axis horizontal, towards
    # the body's vertical axis: the rows of look_at's rotation, vectorised).
    forward = np.zeros_like(eyes)
    forward[..., :2] = origin_k[:, None, :2] - eyes[..., :2]
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(forward, right)
    rel = hit - eyes[:, :, None]
    cam = np.stack([np.einsum("knjc,knc->knj", rel, axis) for axis in (right, down, forward)], axis=-1)
    z = cam[..., 2]
    u = K[0, 0] * cam[..., 0] / np.where(z > 0, z, 1) + K[0, 2]
    v = K[1, 1] * cam[..., 1] / np.where(z > 0, z, 1) + K[1, 2]
    inside = (z > 0) & (u >= -0.5) & (u <= cfg.width - 0.5) & (v >= -0.5) & (v <= cfg.height_px - 0.5)
    counts = (near & inside).sum(axis=2)
    rays = o.size // 3 * 2 + k_count * n
    return counts, valid, radius, {"dynamic_update_and_cast_s": dynamic_s, "rays": int(rays)}


def thresholds_for(counts, valid, joint_count, fraction):
    """Base threshold ceil(fraction·J), lowered per keyframe to the best valid proposal's count
    so that one proposal captures the interaction (none when no joint is visible at all)."""
    base = int(np.ceil(fraction * joint_count))
    best = np.where(valid, counts, 0).max(axis=1)
    thresholds = np.minimum(base, best)
    thresholds = np.where(best == 0, base, thresholds)
    captures = valid & (counts >= thresholds[:, None]) & (counts > 0)
    return thresholds, captures


def plan_sequence(assembler, cfg: PlannerConfig | None = None, variant=DEFAULT_VARIANT, scenes=None,
                  alternatives=0, min_separation_deg=45.0) -> PlanResult:
    """B.7's camera; with `alternatives`, also the next-best distinct trajectories (PlanResult.
    alternatives: one camera list each), at least `min_separation_deg` from the earlier ones at
    every keyframe."""
    cfg = cfg or PlannerConfig()
    timings = {}
    t0 = time.perf_counter()
    frames = assembler.frames
    joints = assembler.followed.body_joints()  # B.7 follows one person; the others occlude, as scene content
    keyframes = keyframe_indices(frames, cfg.keyframe_interval)
    key_bodies = [s.vertices for s in assembler.surfaces(keyframes)]  # the human as rendered occludes
    timings["body_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    origin, facing = human_frames(joints, cfg.facing_sigma)
    angles = np.linspace(0.0, 2 * np.pi, cfg.proposals, endpoint=False)  # 0 = in front of the body
    trees = _dynamic_trees(assembler)
    hands = [active_hand(hand_object_distances(assembler, int(f), joints[f], trees), cfg.active_hand_distance)
             for f in keyframes]
    timings["active_hand_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    scenes = scenes or assembler.ray_scenes(variant)
    timings["scene_build_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    counts, valid, radius_kn, ray_stats = visibility_counts(
        assembler, scenes, cfg, keyframes, joints[keyframes], origin[keyframes], facing[keyframes], angles, hands,
        key_bodies)
    timings["visibility_s"] = time.perf_counter() - t0
    timings.update(ray_stats)
    joint_count = len(HAND_JOINT_SETS["right"])
    thresholds, captures = thresholds_for(counts, valid, joint_count, cfg.visible_fraction)
    t0 = time.perf_counter()
    # distinct_paths' first path is viterbi's: one DP either way
    paths = distinct_paths(angles, captures, valid, alternatives + 1, np.radians(min_separation_deg),
                           cfg.coverage_weight, cfg.rotation_weight) if alternatives else \
        [viterbi(angles, captures, valid, cfg.coverage_weight, cfg.rotation_weight)]
    chosen, value = paths[0]
    timings["dp_s"] = time.perf_counter() - t0
    theta = interpolate_angles(keyframes, angles[chosen], frames)
    radius = np.interp(np.arange(frames), keyframes, radius_kn[np.arange(len(keyframes)), chosen])
    K = intrinsics_from_fov(cfg.width, cfg.height_px, cfg.fov_x)
    cameras = cameras_along(origin, facing, theta, radius, cfg.camera_height, K, cfg.width, cfg.height_px)
    alternative_cameras, alternative_plans = [], []
    if alternatives:
        for path, path_value in paths[1:]:
            t_alt = interpolate_angles(keyframes, angles[path], frames)
            r_alt = np.interp(np.arange(frames), keyframes, radius_kn[np.arange(len(keyframes)), path])
            alternative_cameras.append(cameras_along(origin, facing, t_alt, r_alt, cfg.camera_height, K,
                                                     cfg.width, cfg.height_px))
            alternative_plans.append({"chosen": path.tolist(), "value": path_value})
    plan = {
        "keyframes": keyframes.tolist(), "proposal_angles": angles.tolist(),
        "visible_counts": counts.tolist(), "valid": valid.tolist(), "active_hand": hands,
        "thresholds": thresholds.tolist(), "captures": captures.tolist(), "chosen": chosen.tolist(),
        "objective": {"coverage_weight": cfg.coverage_weight, "rotation_weight": cfg.rotation_weight,
                      "value": value},
        "proposal_radius": radius_kn.tolist(), "config": asdict(cfg),
        "hand_joints": {s: list(v) for s, v in HAND_JOINT_SETS.items()},
    }
    if alternatives:
        plan["alternatives"] = {"min_separation_deg": min_separation_deg, "paths": alternative_plans}
    return PlanResult(cameras, plan, theta, radius, origin, facing, timings, alternative_cameras)
