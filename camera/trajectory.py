"""From keyframe choices to a camera per frame: cubic spline of the unwrapped angles."""
import numpy as np
from scipy.interpolate import CubicSpline

from camera.pinhole import PinholeCamera



def keyframe_indices(frames, interval):
    """0, interval, 2·interval, … and the last frame."""
    keys = list(range(0, frames, interval))
    if keys[-1] != frames - 1:
        keys.append(frames - 1)
    return np.array(keys)


def interpolate_angles(keyframes, angles, frames):
    """Cubic spline through the unwrapped keyframe angles (no jump at ±π) -> (frames,)."""
    unwrapped = np.unwrap(angles)
    if len(keyframes) == 1:
        return np.full(frames, unwrapped[0])
    if len(keyframes) == 2:
        return np.interp(np.arange(frames), keyframes, unwrapped)
    return CubicSpline(keyframes, unwrapped, bc_type="natural")(np.arange(frames))


def cameras_along(origin, facing, theta, radius, height, K, width, height_px):
    """One PinholeCamera per frame, optical axis horizontal towards the human's vertical axis
    (look_at's construction, vectorised over frames)."""
    world_angle = facing + theta
    eyes = origin + np.stack([radius * np.cos(world_angle), radius * np.sin(world_angle),
                              np.full(len(theta), height)], axis=1)
    forward = np.stack([-np.cos(world_angle), -np.sin(world_angle), np.zeros(len(theta))], axis=1)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    down = np.cross(forward, right)
    world_to_camera = np.tile(np.eye(4), (len(theta), 1, 1))
    world_to_camera[:, :3, :3] = np.stack([right, down, forward], axis=1)
    world_to_camera[:, :3, 3] = -np.einsum("tij,tj->ti", world_to_camera[:, :3, :3], eyes)
    return [PinholeCamera(K, m, width, height_px) for m in world_to_camera]
