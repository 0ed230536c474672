"""A small generated sky-like HDR environment map (equirectangular EXR) for the demo and tests:
a horizon-to-zenith blue gradient, a grey ground, and a sun disc. No licensed assets.

Direction convention (what render/pathtrace/lights.py's envmap transform gives in the z-up world):
column u in [0, 1) looks towards azimuth phi = 90° - 360°·u (phi from +x towards +y), row v in
[0, 1] from the zenith (v = 0) to the nadir."""
from pathlib import Path

import numpy as np

from scenes.io_utils import atomic_path


def sky_image(width=128, height=64, sun_azimuth_deg=30.0, sun_elevation_deg=35.0, sun_radiance=400.0,
              sun_radius_deg=4.0):
    """(height, width, 3) float32 linear RGB radiance."""
    v = (np.arange(height) + 0.5) / height
    u = (np.arange(width) + 0.5) / width
    elevation = np.radians(90.0 - 180.0 * v)[:, None] * np.ones((1, width))
    azimuth = np.radians(90.0 - 360.0 * u)[None, :] * np.ones((height, 1))
    up = np.clip(np.sin(elevation), 0, 1)[..., None]
    sky = (1 - up) * np.array([0.9, 0.95, 1.0]) + up * np.array([0.25, 0.45, 0.9])
    ground = np.array([0.25, 0.23, 0.2])
    image = np.where(elevation[..., None] > 0, sky, ground) * 1.0
    d = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], -1)
    a, e = np.radians(sun_azimuth_deg), np.radians(sun_elevation_deg)
    sun = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    image[(d @ sun) > np.cos(np.radians(sun_radius_deg))] = np.array([1.0, 0.95, 0.85]) * sun_radiance
    return image.astype(np.float32)


def write_sky_exr(path, **kwargs) -> Path:
    import OpenEXR

    image = sky_image(**kwargs)
    channels = {"R": image[..., 0].copy(), "G": image[..., 1].copy(), "B": image[..., 2].copy()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = Path(path)
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as exr:
            exr.write(str(tmp))
    return path
