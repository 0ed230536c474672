"""The human coordinate system the camera lives in (B.7).

Origin: the pelvis joint projected on the floor (z = 0). x-axis: the facing direction, the
horizontal perpendicular of the hip axis (left hip − right hip) turned by −90° about z. Both are
smoothed with a Gaussian over time (sigma in frames) so body sway does not shake the camera;
the facing angle is unwrapped first so smoothing never averages across ±π.
"""
import numpy as np
from scipy.ndimage import gaussian_filter1d

from scenes.body.smplx_layout import JOINT_INDEX


def human_frames(joints, sigma_frames=15.0):
    """joints (T, 55, 3) world -> origin (T, 3) on the floor, facing angle (T,) radians."""
    left = joints[:, JOINT_INDEX["left_hip"]] - joints[:, JOINT_INDEX["right_hip"]]
    facing = np.arctan2(-left[:, 0], left[:, 1])  # forward = left rotated by −90° about +z
    facing = np.unwrap(facing)
    origin = joints[:, JOINT_INDEX["pelvis"]].astype(np.float64).copy()
    origin[:, 2] = 0.0
    if sigma_frames > 0 and len(joints) > 1:
        facing = gaussian_filter1d(facing, sigma_frames, mode="nearest")
        origin[:, :2] = gaussian_filter1d(origin[:, :2], sigma_frames, axis=0, mode="nearest")
    return origin, facing


def ring_positions(origin, facing, angles, radius, height):
    """Camera centres on the ring: origin (..., 3), facing (...,), angles θ (N,), radius scalar or
    (..., N) -> (..., N, 3). θ is measured from the facing direction, counter-clockwise."""
    world_angle = facing[..., None] + angles
    radius = np.broadcast_to(radius, world_angle.shape)
    pos = np.empty(world_angle.shape + (3,))
    pos[..., 0] = origin[..., None, 0] + radius * np.cos(world_angle)
    pos[..., 1] = origin[..., None, 1] + radius * np.sin(world_angle)
    pos[..., 2] = origin[..., None, 2] + height
    return pos
