"""Pinhole cameras in OpenCV's convention (x right, y down, z forward; pixel centres at integers).

Shared by camera/ (which plans them) and render/ (which renders through them).
"""
import functools
from dataclasses import dataclass

import numpy as np


@dataclass
class PinholeCamera:
    """K (3, 3); world_to_camera (4, 4), OpenCV axes, world z-up metres."""
    K: np.ndarray
    world_to_camera: np.ndarray
    width: int
    height: int

    @property
    def camera_to_world(self):
        return np.linalg.inv(self.world_to_camera)

    @property
    def center(self):
        return self.camera_to_world[:3, 3]

    def pixel_rays(self):
        """Rays through every pixel centre, row-major: origin (3,), directions (H*W, 3) unit
        float32, and cos_z (H*W,) — the camera-z component of each direction (depth = t·cos_z)."""
        d_cam = _camera_directions(self.K.tobytes(), self.width, self.height)
        d_world = d_cam @ self.camera_to_world[:3, :3].T.astype(np.float32)
        return self.center, d_world, d_cam[:, 2]

    def project(self, points):
        """points (N, 3) world -> pixel coordinates (N, 2) and camera depth z (N,)."""
        cam = points @ self.world_to_camera[:3, :3].T + self.world_to_camera[:3, 3]
        uvw = cam @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]

    def to_json(self, frame):
        return {"frame": int(frame), "K": self.K.tolist(), "world_to_camera": self.world_to_camera.tolist()}


@functools.lru_cache(maxsize=8)
def _camera_directions(k_bytes, width, height):
    """Unit camera-space directions through each pixel centre; fixed per intrinsics, so cached."""
    K = np.frombuffer(k_bytes, np.float64).reshape(3, 3)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    d_cam = pix @ np.linalg.inv(K).T
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    d_cam = d_cam.astype(np.float32)  # what the ray caster takes; halves the per-frame rotation
    d_cam.setflags(write=False)
    return d_cam


def intrinsics_from_fov(width, height, fov_x_deg):
    """Square pixels, centred principal point ((W-1)/2, (H-1)/2)."""
    fx = (width / 2) / np.tan(np.radians(fov_x_deg) / 2)
    return np.array([[fx, 0, (width - 1) / 2], [0, fx, (height - 1) / 2], [0, 0, 1.0]])


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """world_to_camera (4, 4) in OpenCV axes for a camera at eye looking at target."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = -r @ eye
    return m


def load_cameras(path):
    """camera.json -> (list[PinholeCamera], frames list)."""
    import json

    from .errors import InputError

    try:
        data = json.loads(open(path).read())
        w, h = int(data["width"]), int(data["height"])
        if data.get("convention", "opencv") != "opencv":
            raise InputError("only the 'opencv' convention is accepted", file=path, field="convention")
        cams = [PinholeCamera(np.asarray(f["K"], np.float64), np.asarray(f["world_to_camera"], np.float64), w, h)
                for f in data["frames"]]
        frames = [int(f["frame"]) for f in data["frames"]]
    except FileNotFoundError:
        raise InputError("camera file not found", file=path) from None
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"malformed camera file ({exc})", file=path) from None
    return cams, frames


def cameras_json(cameras: dict) -> dict:
    """{frame: PinholeCamera} -> camera.json content (all cameras share one image size)."""
    first = next(iter(cameras.values()))
    return {"convention": "opencv", "width": first.width, "height": first.height,
            "frames": [cam.to_json(t) for t, cam in sorted(cameras.items())]}


def cameras_for_frames(path, frames) -> dict:
    """camera.json -> {frame: PinholeCamera} for `frames`: a file with one camera is a fixed
    camera for all of them; otherwise every frame must be listed."""
    from .errors import InputError

    cams, cam_frames = load_cameras(path)
    if len(cams) == 1:
        return {t: cams[0] for t in frames}
    by_frame = dict(zip(cam_frames, cams))
    missing = [t for t in frames if t not in by_frame]
    if missing:
        raise InputError("camera file lacks frames", file=path, frame=missing[0])
    return {t: by_frame[t] for t in frames}
