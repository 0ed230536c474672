"""Hand-held shake on top of the planned (B.7) path: band-limited rotation and translation
jitter in the camera's own axes, seeded.

Each of the six axes is a sum of sinusoids whose frequencies are drawn inside the band, so the
jitter has no power outside it and is defined at any time (motion blur's sub-frames read it
between frames); each axis is scaled so that its RMS over the sequence's frames is the asked
amplitude. camera.json holds the shaken cameras, so every ground-truth pass agrees with the
RGB by construction.
"""
import zlib

import numpy as np
from scipy.spatial.transform import Rotation

from scenes import exact_math

COMPONENTS = 24  # sinusoids per axis: enough for a noise-like, non-periodic signal over minutes


class Shake:
    def __init__(self, spec, fps, frame_count, seed, name=""):
        rng = np.random.default_rng([zlib.crc32(f"shake:{name}".encode()), int(seed)])
        lo, hi = spec.band_hz
        self.freqs = rng.uniform(lo, hi, (6, COMPONENTS))
        self.phases = rng.uniform(0, 2 * np.pi, (6, COMPONENTS))
        self.fps = float(fps)
        amplitude = np.array([np.radians(spec.rotation_deg)] * 3 + [spec.translation_cm / 100.0] * 3)
        raw = self._raw(np.arange(frame_count, dtype=np.float64))
        rms = np.sqrt(np.mean(raw ** 2, axis=1))
        self.scale = np.where(rms > 0, amplitude / np.where(rms > 0, rms, 1.0), 0.0)

    def _raw(self, frames):
        seconds = np.asarray(frames, np.float64) / self.fps
        return np.cos(2 * np.pi * self.freqs[:, :, None] * seconds[None, None] + self.phases[:, :, None]).sum(1)

    def offsets(self, frames):
        """(N, 3) rotation vectors (radians) and (N, 3) translations (m), camera axes, at
        (fractional) frame times."""
        values = self._raw(frames) * self.scale[:, None]
        return values[:3].T, values[3:].T

    def jitter(self, time):
        """(4, 4) camera-from-shaken-camera at a (fractional) frame time."""
        rot, trans = self.offsets([time])
        m = np.eye(4)
        m[:3, :3] = Rotation.from_rotvec(rot[0]).as_matrix()
        m[:3, 3] = trans[0]
        return m


def shaken(cameras, shake):
    """{frame: camera} -> the same cameras shaken about their own centres and axes."""
    out = {}
    for t, cam in cameras.items():
        c2w = exact_math.matmul(cam.camera_to_world, shake.jitter(t))
        out[t] = cam.moved(exact_math.inverse_rigid(c2w))
    return out
