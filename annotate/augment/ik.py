"""Cyclic-coordinate-descent IK on the SMPL-X kinematic chain (as TRUMANS uses), vectorised
over frames. Only the chains ending in targeted joints move; everything else keeps its pose."""
import numpy as np
from scipy.spatial.transform import Rotation

from scenes.body.smplx_layout import JOINT_INDEX, NUM_JOINTS, PARENTS

# The joints CCD may rotate to move each end effector, nearest first.
CHAINS = {
    "left_wrist": ("left_elbow", "left_shoulder", "left_collar"),
    "right_wrist": ("right_elbow", "right_shoulder", "right_collar"),
    "left_ankle": ("left_knee", "left_hip"),
    "right_ankle": ("right_knee", "right_hip"),
}


def full_rotations(model, params):
    full = model._full_pose(params["global_orient"], params["body_pose"], params["left_hand_pose"],
                            params["right_hand_pose"], params.get("jaw_pose"), params.get("leye_pose"),
                            params.get("reye_pose"), params.get("use_pca", False), params.get("flat_hand_mean", True))
    frames = len(full)
    return Rotation.from_rotvec(full.reshape(-1, 3).astype(np.float64)).as_matrix().reshape(frames, NUM_JOINTS, 3, 3)


def forward_kinematics(model, rot, joints_rest, transl):
    """World rotations (T, J, 3, 3) and joint positions (T, J, 3) in the model frame."""
    transforms, pos = model.chain_transforms(rot, joints_rest)
    return transforms[..., :3], pos + transl[:, None]


def _rotation_between(a, b):
    """(T, 3, 3) rotations taking directions a to b (T, 3)."""
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=1)
    cos = np.einsum("ij,ij->i", a, b)
    angle = np.arctan2(sin, cos)
    axis = axis / np.maximum(sin, 1e-12)[:, None]
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()


# Where the arm alone cannot reach (a target moved beyond the arm's span), the spine joins the
# chain for those frames; the other hand then holds its original position through its own arm.
SPINE = ("spine3", "spine2", "spine1")
HOLDS = {"left_wrist": "right_wrist", "right_wrist": "left_wrist"}


def solve_ccd(model, params, targets, weights=None, iterations=300, max_step=0.5, keep_orientation=True,
              tolerance=5e-4, use_spine=True):
    """params: SMPL-X parameters (model frame); targets {effector joint name: (T, 3) model-frame
    positions}; weights {name: (T,) in [0, 1]} blends each target with the current position.
    keep_orientation: afterwards, re-solve each effector's local rotation so that its world
    rotation is the original one (a hand keeps facing the surface it holds; rotating the chain
    alone turned hands by 7-53 degrees and lost their contact). Sweeps stop once every
    effector is within `tolerance` (m) of its (weighted) target, or after `iterations`: CCD
    converges slowly on a bent arm, and a fixed 20 sweeps left 1.6 cm, enough to lose contact.
    use_spine: frames the arm chains leave farther than `tolerance` are solved again with the
    spine in the wrists' chains (the other wrist held where it was).
    Returns a new body_pose (T, 63).
    Joints off the targeted chains (and their effectors) are untouched."""
    rot = full_rotations(model, params)
    frames = rot.shape[0]
    joints_rest = np.broadcast_to(model.rest_joints(params.get("betas")).astype(np.float64), (frames, NUM_JOINTS, 3)).copy()
    transl = np.asarray(params["transl"], np.float64)
    original_world, start = forward_kinematics(model, rot, joints_rest, transl)
    goals, masks = {}, {}
    for effector, goal in targets.items():  # the weighted target each effector is driven to
        w = np.ones(frames) if weights is None or effector not in weights else np.asarray(weights[effector], float)
        e = JOINT_INDEX[effector]
        goals[effector] = start[:, e] + w[:, None] * (np.asarray(goal, np.float64) - start[:, e])
        masks[effector] = w  # a frame of weight 0 keeps its pose exactly
    _sweeps(model, rot, joints_rest, transl, goals, {e: CHAINS[e] for e in goals}, masks, iterations, max_step,
            tolerance)
    if use_spine:
        _, pos = forward_kinematics(model, rot, joints_rest, transl)
        missed = {e: np.linalg.norm(pos[:, JOINT_INDEX[e]] - g, axis=1) > tolerance for e, g in goals.items()
                  if e in HOLDS}
        stretch = np.any([m for m in missed.values()], axis=0) if missed else np.zeros(frames, bool)
        if stretch.any():
            masks = {e: stretch * masks[e] for e in goals}
            spine_chains = {e: (CHAINS[e] + SPINE if e in missed else CHAINS[e]) for e in goals}
            spine_goals = dict(goals)
            for e in missed:
                other = HOLDS[e]
                if other not in spine_goals:  # the untargeted hand stays where it was
                    spine_goals[other] = start[:, JOINT_INDEX[other]]
                    spine_chains[other] = CHAINS[other]
                    masks[other] = stretch.astype(float)
            _sweeps(model, rot, joints_rest, transl, spine_goals, spine_chains, masks, iterations, max_step,
                    tolerance)
            targets = {**targets, **{e: g for e, g in spine_goals.items() if e not in targets}}
    if keep_orientation:
        world_rot, _ = forward_kinematics(model, rot, joints_rest, transl)
        for effector in targets:
            e = JOINT_INDEX[effector]
            parent = world_rot[:, PARENTS[e]]
            rot[:, e] = np.swapaxes(parent, 1, 2) @ original_world[:, e]
    return Rotation.from_matrix(rot[:, 1:22].reshape(-1, 3, 3)).as_rotvec().reshape(frames, 63)


def _sweeps(model, rot, joints_rest, transl, goals, chains, masks, iterations, max_step, tolerance):
    """CCD sweeps (rot is updated in place): each effector's chain, nearest joint first, turned
    towards its goal; masks (T,) scale each effector's steps (0: that frame keeps its pose)."""
    for _ in range(iterations):
        _, pos = forward_kinematics(model, rot, joints_rest, transl)
        if max((np.linalg.norm(pos[:, JOINT_INDEX[e]] - g, axis=1) * (masks[e] > 0)).max()
               for e, g in goals.items()) < tolerance:
            break
        for effector, goal in goals.items():
            e = JOINT_INDEX[effector]
            for joint_name in chains[effector]:
                j = JOINT_INDEX[joint_name]
                world_rot, pos = forward_kinematics(model, rot, joints_rest, transl)
                delta = _rotation_between(pos[:, e] - pos[:, j], goal - pos[:, j])
                step = Rotation.from_matrix(delta).as_rotvec()
                norm = np.linalg.norm(step, axis=1, keepdims=True)
                step = step * np.minimum(1.0, max_step / np.maximum(norm, 1e-12))  # damped
                step = step * masks[effector][:, None]
                delta = Rotation.from_rotvec(step).as_matrix()
                parent = world_rot[:, PARENTS[j]]
                # Local rotation so that the joint's world rotation becomes delta · G_j.
                rot[:, j] = np.swapaxes(parent, 1, 2) @ delta @ world_rot[:, j]


def effector_positions(model, params, body_pose=None):
    """(T, 55, 3) model-frame joints for params (with an optional replacement body_pose)."""
    p = dict(params)
    if body_pose is not None:
        p["body_pose"] = body_pose
    return model.joints(p["global_orient"], p["body_pose"], p["left_hand_pose"], p["right_hand_pose"], p["transl"],
                        betas=p.get("betas"), jaw_pose=p.get("jaw_pose"), leye_pose=p.get("leye_pose"),
                        reye_pose=p.get("reye_pose"), expression=p.get("expression"))
