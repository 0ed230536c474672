"""2D keypoints: the 55 SMPL-X joints projected with each frame's camera, with visibility from a
ray cast (the same rule as the camera planner: visible iff the first hit along the ray from the
camera lies within `visible_distance` of the joint)."""
import numpy as np

OUTSIDE, OCCLUDED, VISIBLE = 0, 1, 2


def project_keypoints(ray_scenes, person, cameras, frames, visible_distance=0.10):
    """A person's (scenes.people.Person) keypoints -> dict: frames (T,), joints_2d (T, 55, 2)
    pixels (OpenCV), depth (T, 55) camera z (m), visibility (T, 55) int8 (0 outside the image,
    1 occluded, 2 visible). Everything in the scene occludes, the other people too."""
    count = len(frames)
    uv = np.zeros((count, 55, 2), np.float32)
    depth = np.zeros((count, 55), np.float32)
    vis = np.zeros((count, 55), np.int8)
    for i, t in enumerate(frames):
        cam = cameras[t]
        joints = person.body(t).joints.astype(np.float64)
        pix, z = cam.project(joints)
        uv[i], depth[i] = pix, z
        inside = (z > 0) & (pix[:, 0] >= -0.5) & (pix[:, 0] <= cam.width - 0.5) & \
            (pix[:, 1] >= -0.5) & (pix[:, 1] <= cam.height - 0.5)
        origin = np.broadcast_to(cam.center, joints.shape)
        vec = joints - origin
        length = np.linalg.norm(vec, axis=1)
        d = vec / length[:, None]
        max_t = length + visible_distance
        ray_scenes.set_frame(t)
        hit_t = ray_scenes.first_hit(origin, d, max_t)
        hit_t = np.where(np.isfinite(hit_t), hit_t, length)
        seen = np.abs(hit_t - length) < visible_distance
        vis[i] = np.where(~inside, OUTSIDE, np.where(seen, VISIBLE, OCCLUDED))
    return {"frames": np.asarray(frames, np.int32), "joints_2d": uv, "depth": depth, "visibility": vis}
