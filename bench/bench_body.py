import time

import numpy as np

from bench.common import machine, scratch_dir


def run(frames=1000):
    from pathlib import Path

    from scenes.body.body_model import BodyModel
    from scenes.body.standin_model import write_standin

    model = BodyModel.load(write_standin(scratch_dir() / "SMPLX_NEUTRAL.npz"))
    rng = np.random.default_rng(0)
    args = dict(global_orient=rng.normal(size=(frames, 3)) * 0.3, body_pose=rng.normal(size=(frames, 63)) * 0.3,
                left_hand_pose=rng.normal(size=(frames, 45)) * 0.3, right_hand_pose=rng.normal(size=(frames, 45)) * 0.3,
                transl=rng.normal(size=(frames, 3)), expression=rng.normal(size=(frames, 10)), betas=rng.normal(size=10))
    model.forward(**{k: (v[:64] if k != "betas" else v) for k, v in args.items()})  # warm-up
    t0 = time.perf_counter()
    model.forward(**args, with_normals=False)
    verts_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.forward(**args, with_normals=True)
    normals_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.joints(**args)
    joints_s = time.perf_counter() - t0
    return {"benchmark": "body_model", "frames": frames, "vertices": model.num_vertices,
            "fps_vertices_joints": frames / verts_s, "fps_with_normals": frames / normals_s,
            "fps_joints_only": frames / joints_s, "target_fps": 500, **machine()}
