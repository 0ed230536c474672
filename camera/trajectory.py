"""From keyframe choices to a camera per frame: cubic spline of the unwrapped angles."""
import numpy as np
from scipy.interpolate import CubicSpline

from scenes.pinhole import PinholeCamera, look_at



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
    """One PinholeCamera per frame, optical axis horizontal towards the human's vertical axis."""
    world_angle = facing + theta
    eyes = origin + np.stack([radius * np.cos(world_angle), radius * np.sin(world_angle),
                              np.full(len(theta), height)], axis=1)
    cams = []
    for t in range(len(theta)):
        target = np.array([origin[t, 0], origin[t, 1], eyes[t, 2]])
        cams.append(PinholeCamera(K, look_at(eyes[t], target), width, height_px))
    return cams
