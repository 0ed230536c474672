"""Pinhole cameras in OpenCV's convention (x right, y down, z forward; pixel centres at integers).

Shared by camera/ (which plans them) and render/ (which renders through them).
"""
import dataclasses
import functools
import json
from dataclasses import dataclass

import numpy as np

from camera.lens import Distortion, ThinLens
from scenes import exact_math
from scenes.errors import InputError


@dataclass
class PinholeCamera:
    """K (3, 3); world_to_camera (4, 4), OpenCV axes, world z-up metres; distortion: OpenCV's
    lens model (camera/lens.py) between the normalised image plane and K, or None."""
    K: np.ndarray
    world_to_camera: np.ndarray
    width: int
    height: int
    distortion: Distortion | None = None
    lens: ThinLens | None = None    # depth of field; None: a pinhole (ground truth always is one)

    @property
    def intrinsics_key(self):
        """What fixes the pixel -> camera-ray mapping (caches key on it)."""
        return (self.K.tobytes(), self.width, self.height, self.distortion)

    def moved(self, world_to_camera):
        """The same camera model at another pose."""
        return dataclasses.replace(self, world_to_camera=world_to_camera)

    def with_K(self, K):
        """The same camera with another K."""
        return dataclasses.replace(self, K=K)

    @property
    def camera_to_world(self):
        return exact_math.inverse_rigid(self.world_to_camera)  # checked rigid (check_camera)

    @property
    def center(self):
        return self.camera_to_world[:3, 3]

    def camera_directions(self):
        """(H*W, 3) float32 unit camera-space directions through the pixel centres, row-major;
        read-only and cached per intrinsics."""
        return _camera_directions(self.K.tobytes(), self.width, self.height, self.distortion)

    def pixel_rays(self):
        """Rays through every pixel centre, row-major: origin (3,), directions (H*W, 3) unit
        float32, and cos_z (H*W,) — the camera-z component of each direction (depth = t·cos_z)."""
        d_cam = self.camera_directions()
        d_world = exact_math.transform_vectors(self.camera_to_world.astype(np.float32), d_cam)
        return self.center, d_world, d_cam[:, 2]

    def project(self, points):
        """points (N, 3) world -> pixel coordinates (N, 2) and camera depth z (N,) (through the
        lens distortion, as cv2.projectPoints)."""
        cam = exact_math.transform_points(self.world_to_camera, points)
        if self.distortion is None:
            uvw = exact_math.rows_times(cam, self.K.T)
            return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]
        xd, yd = self.distortion.distort(cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2])
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1), cam[:, 2]

    def to_json(self, frame):
        """camera.json's entry of this camera at `frame` (OpenCV's names)."""
        out = {"frame": int(frame), "K": self.K.tolist(), "world_to_camera": self.world_to_camera.tolist()}
        if self.distortion is not None:  # OpenCV's names: cv2 reads dist_coeffs as it is
            out.update(distortion_model=self.distortion.model, dist_coeffs=list(self.distortion.coeffs))
        if self.lens is not None:
            out.update(self.lens.to_json())
        return out


@functools.lru_cache(maxsize=8)
def _camera_directions(k_bytes, width, height, distortion=None):
    """Unit camera-space directions through each pixel centre; fixed per intrinsics, so cached."""
    K = np.frombuffer(k_bytes, np.float64).reshape(3, 3)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    d_cam = exact_math.rows_times(pix, exact_math.inverse_3x3(K).T)
    if distortion is not None:  # the distorted pixel's ray: the same undistortion as the RGB sensor's
        x, y = distortion.undistort(d_cam[:, 0], d_cam[:, 1])
        d_cam = np.stack([x, y, np.ones_like(x)], axis=1)
    d_cam /= exact_math.norm(d_cam)[:, None]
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
    z /= exact_math.norm(z)
    x = np.cross(z, up)
    if exact_math.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= exact_math.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = -exact_math.matrix_vector(r, eye)
    return m


def check_lens(camera, file=None, frame=None, field="dist_coeffs"):
    """A distortion model must give a ray for every pixel of the image."""
    if camera.distortion is None:
        return
    pixel = camera.distortion.unrepresentable_pixel(camera.K, camera.width, camera.height)
    if pixel is not None:
        raise InputError(f"the {camera.distortion.model} distortion folds back inside the image: no ray reaches "
                         f"pixel {pixel} (coefficients fitted to a narrower field of view?)", file=file, field=field,
                         frame=frame)


MAX_FOCAL_PX = 1e7  # past any lens (a camera.json from elsewhere claimed fx = 1e300)


def check_camera(K, world_to_camera, width, height, file=None, frame=None):
    """Everything a renderer needs of a camera, checked before any work starts."""
    def fail(msg, field):
        raise InputError(msg, file=file, field=field, frame=frame)

    if not (isinstance(width, int) and isinstance(height, int)) or width <= 0 or height <= 0:
        fail(f"image size must be positive integers, got {width}x{height}", "width")
    if K.shape != (3, 3) or not np.isfinite(K).all():
        fail("K must be a finite 3x3 matrix", "K")
    if not (0 < K[0, 0] < MAX_FOCAL_PX and 0 < K[1, 1] < MAX_FOCAL_PX) or np.abs(K[:2, 2]).max() > MAX_FOCAL_PX or \
            np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
        fail(f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with 0 < fx, fy < {MAX_FOCAL_PX:g} px", "K")
    if world_to_camera.shape != (4, 4) or not np.isfinite(world_to_camera).all():
        fail("world_to_camera must be a finite 4x4 matrix", "world_to_camera")
    R = world_to_camera[:3, :3]
    if np.any(np.abs(world_to_camera[3] - [0, 0, 0, 1]) > 1e-9) or \
            np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        fail("world_to_camera must be a rigid transform (rotation + translation, bottom row 0 0 0 1)",
             "world_to_camera")


def load_cameras(path):
    """camera.json -> (list[PinholeCamera], frames list), every camera checked."""
    try:
        data = json.loads(open(path).read())
        if not isinstance(data, dict):
            raise InputError("camera file must hold a JSON object", file=path)
        w, h = data["width"], data["height"]
        if data.get("convention", "opencv") != "opencv":
            raise InputError("only the 'opencv' convention is accepted", file=path, field="convention")
        if not isinstance(data["frames"], list) or not data["frames"]:
            raise InputError("camera file lists no frames", file=path, field="frames")
        cams, frames = [], []
        for i, f in enumerate(data["frames"]):
            K = np.asarray(f["K"], np.float64)
            m = np.asarray(f["world_to_camera"], np.float64)
            frame = int(f.get("frame", i))
            check_camera(K, m, w, h, file=path, frame=frame)
            cams.append(PinholeCamera(K, m, w, h, _distortion_of(f, path, frame), _lens_of(f, path, frame)))
            if i == 0 or cams[-1].intrinsics_key != cams[-2].intrinsics_key:
                check_lens(cams[-1], path, frame)
            frames.append(frame)
    except FileNotFoundError:
        raise InputError("camera file not found", file=path) from None
    except (KeyError, ValueError, TypeError, UnicodeDecodeError, IsADirectoryError) as exc:
        raise InputError(f"malformed camera file ({type(exc).__name__}: {exc})", file=path) from None
    return cams, frames


def _distortion_of(entry, path, frame):
    """A camera.json frame's `distortion_model` + `dist_coeffs` (OpenCV's names), or None."""
    if "dist_coeffs" not in entry and "distortion_model" not in entry:
        return None
    try:
        return Distortion(str(entry.get("distortion_model", "opencv")), tuple(entry["dist_coeffs"]))
    except (ValueError, TypeError, KeyError) as exc:
        raise InputError(f"bad lens distortion ({exc})", file=path, field="dist_coeffs", frame=frame) from None


def _lens_of(entry, path, frame):
    try:
        lens = ThinLens.from_json(entry)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"bad thin-lens values ({exc})", file=path, field="focus_distance_m", frame=frame) from None
    if lens is not None and not (lens.aperture_radius >= 0 and lens.focus_distance > 0):
        raise InputError("aperture_radius_m must be >= 0 and focus_distance_m > 0", file=path,
                         field="focus_distance_m", frame=frame)
    return lens


def resized(camera: "PinholeCamera", width, height) -> "PinholeCamera":
    """The same camera on another image size: same field of view, K scaled about pixel edges."""
    if (width, height) == (camera.width, camera.height):
        return camera
    sx, sy = width / camera.width, height / camera.height
    K = camera.K.copy()
    K[0, 0] *= sx
    K[0, 1] *= sx
    K[1, 1] *= sy
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return dataclasses.replace(camera, K=K, width=width, height=height)


def camera_file_resolution(path):
    """(width, height) a camera.json declares (checked)."""
    cams, _ = load_cameras(path)
    return cams[0].width, cams[0].height


def cameras_json(cameras: dict) -> dict:
    """{frame: PinholeCamera} -> camera.json content (all cameras share one image size)."""
    first = next(iter(cameras.values()))
    return {"convention": "opencv", "width": first.width, "height": first.height,
            "frames": [cam.to_json(t) for t, cam in sorted(cameras.items())]}


def cameras_for_frames(path, frames, resolution=None) -> dict:
    """camera.json -> {frame: PinholeCamera} for `frames`: a file with one camera is a fixed
    camera for all of them; otherwise every frame must be listed. resolution (W, H): resize."""
    cams, cam_frames = load_cameras(path)
    if resolution is not None:
        cams = [resized(c, *resolution) for c in cams]
    if len(cams) == 1:
        return {t: cams[0] for t in frames}
    by_frame = dict(zip(cam_frames, cams))
    missing = [t for t in frames if t not in by_frame]
    if missing:
        raise InputError("camera file lacks frames", file=path, frame=missing[0])
    return {t: by_frame[t] for t in frames}
