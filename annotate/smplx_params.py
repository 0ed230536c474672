"""SMPL-X parameters re-expressed in the world frame and in each frame's camera frame.

The body model rotates about the pelvis rest joint J0: v = R (v_rest − J0) + J0 + transl. A rigid
map x -> A x + b of the output is the same body with R' = A R and
transl' = A (J0 + transl) + b − J0, which is what mesh-estimation training expects.
"""
import numpy as np
from scipy.spatial.transform import Rotation

from scenes import exact_math


def rigid_reparameterise(global_orient, transl, pelvis_rest, A, b):
    """global_orient (T, 3) axis-angle, transl (T, 3), A (T, 3, 3) or (3, 3), b (T, 3) or (3,)."""
    R = Rotation.from_rotvec(global_orient).as_matrix()
    A = np.broadcast_to(A, R.shape)
    b = np.broadcast_to(b, transl.shape)
    new_R = exact_math.matmul(A, R)
    new_t = exact_math.matrix_vector(A, pelvis_rest + transl) + b - pelvis_rest
    return Rotation.from_matrix(new_R).as_rotvec(), new_t


def world_params(person, frames):
    """A person's (scenes.people.Person) SMPL-X parameters in the z-up world frame: what its
    smplx_world.npz holds (no camera)."""
    return _world(person, frames)[0]


def _world(person, frames):
    """Hand poses are written as the full 45-d axis-angle the model applies (PCA expanded, the
    hand mean added), so that the files hold `use_pca: False, flat_hand_mean: True` whatever
    the motion file used: what smplx.create(..., use_pca=False, flat_hand_mean=True) takes."""
    human = person.human
    model = person.body_model
    p = {k: (v if k == "betas" else v[frames]) for k, v in human.params.items()}
    for side in ("left", "right"):
        key = f"{side}_hand_pose"
        if key in p:
            p[key] = model.hand_pose_to_full(side, p[key], human.use_pca, human.flat_hand_mean)
    pelvis = model.rest_joints(p["betas"])[0].astype(np.float64)
    M = human.model_to_world
    go_w, tr_w = rigid_reparameterise(p["global_orient"], p["transl"], pelvis, M[:3, :3], M[:3, 3])
    shared = {k: v for k, v in p.items() if k not in ("global_orient", "transl")}
    shared.update(use_pca=np.bool_(False), flat_hand_mean=np.bool_(True),
                  gender=np.array(human.gender))
    world = {**shared, "global_orient": go_w, "transl": tr_w, "frames": np.asarray(frames)}
    return world, pelvis, shared


def world_and_camera_params(person, cameras, frames):
    world, pelvis, shared = _world(person, frames)
    go_w, tr_w = world["global_orient"], world["transl"]
    W = np.stack([cameras[t].world_to_camera for t in frames])
    go_c, tr_c = rigid_reparameterise(go_w, tr_w, pelvis, W[:, :3, :3], W[:, :3, 3])
    camera = {**shared, "global_orient": go_c, "transl": tr_c, "frames": np.asarray(frames),
              "K": np.stack([cameras[t].K for t in frames]), "world_to_camera": W}
    return world, camera
