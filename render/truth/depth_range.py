"""One colour scale for a sequence's depth previews, so a distance keeps its colour."""
import numpy as np

from camera.pinhole import resized

DEPTH_RANGE_CAMERAS = 8     # cameras of a sequence sampled for its depth previews' scale
DEPTH_RANGE_RAYS = (32, 24)  # rays per sampled camera


def sequence_depth_range(ray_scenes, cameras):
    """(0, far) metres for a sequence's depth previews: far is the largest 99th percentile of
    planar depth over a few of its cameras, cast at low resolution against the static scene (a
    room's far walls). A function of the sequence and its cameras only, so every process and
    chunk colours a distance alike."""
    frames = sorted(cameras)
    picked = frames[:: max(1, len(frames) // DEPTH_RANGE_CAMERAS)][:DEPTH_RANGE_CAMERAS]
    far = 0.0
    for t in picked:
        camera = resized(cameras[t], *DEPTH_RANGE_RAYS)
        origin, dirs, cos_z = camera.pixel_rays()
        hit = ray_scenes.first_hit_static(np.broadcast_to(origin, dirs.shape), dirs, 1e4)
        depth = hit[np.isfinite(hit)] * cos_z[np.isfinite(hit)]
        if len(depth):
            far = max(far, float(np.percentile(depth, 99)))
    far = float(np.ceil(far * 10) / 10) if far > 0 else 10.0  # tenths of a metre: a readable legend
    return (0.0, far)
