"""Path-traced RGB through a scene's sensor, and every sampler seed the renderer derives.

Each image gets its own seed, a function of what it shows only (sequence, frame, --seed), so
any schedule (one process, a batch's chunks, a Ray cluster) renders a frame with the same samples.
"""
import zlib

import numpy as np

SEED_BITS = 0x7FFFFFFF           # Mitsuba's seeds are 32-bit; kept non-negative
FRAME_SEED_STRIDE = 0x9E3779B1   # 2^32 / golden ratio: --seed values land far apart in seed space
EMITTER_SEED_SALT = 0x5A5A5A5    # the emitter image's samples are not the beauty's
PILOT_SEED_STRIDE = 1_000_003    # a prime: the spp pilot's seeds follow --seed, apart from any frame's
PILOT_REFERENCE_SEEDS = (7001, 7002)  # + the pilot's seed: two independent references
PILOT_CANDIDATE_SEED = 7100           # + the pilot's seed + spp: each candidate its own samples


def frame_seed(sequence_name: str, frame: int, base_seed: int = 0) -> int:
    """Sampler seed of a frame's beauty from (sequence, frame, --seed) only."""
    return (zlib.crc32(f"{sequence_name}:{frame}".encode()) + base_seed * FRAME_SEED_STRIDE) & SEED_BITS


def emitter_seed(seed: int) -> int:
    """The emitter image's seed for a beauty rendered with `seed`."""
    return (int(seed) ^ EMITTER_SEED_SALT) & SEED_BITS


def pilot_seed(base_seed: int) -> int:
    return int(base_seed) * PILOT_SEED_STRIDE


def render_rgb(rgb_scene, spp, seed, view=0, integrator=None) -> np.ndarray:
    """(H, W, 3) float32 linear Rec.709 radiance, path traced (through the sensor of `view`;
    integrator: another than the scene's own)."""
    mi = rgb_scene.mi
    image = mi.render(rgb_scene.scene, sensor=rgb_scene.sensor_of(view, spp), spp=int(spp), seed=int(seed),
                      integrator=integrator)
    return np.asarray(image, np.float32)[..., :3]
