"""Motion blur that Mitsuba 3.9.1 lacks (its shutter sets a ray time no shape reads): the frame
is rendered at K sub-frame times spread over the open shutter, the scene moved to each (poses
interpolated: scenes/subframe.py), and the K images averaged with equal weights (a box
shutter). The K renders share the frame's spp; with a denoiser, it sees the average of the
noisy images and of their guides, and directly visible emitters stay in the image it sees (an
emitter image rendered apart would be sharp)."""
import numpy as np

from scenes.errors import InputError

from .rgb import SEED_BITS

SUBFRAME_SEED_STRIDE = 0x2545F491  # each sub-frame's samples apart from the others'


def subframe_offsets(shutter, samples):
    """Sub-frame times relative to the frame's instant, in frames: the midpoints of K equal
    slices of the open shutter, so K equal weights integrate a box of exactly `shutter` frames
    (samples at both ends would blur K/(K-1) times too far); K odd puts one at the instant."""
    return [float(shutter * ((k + 0.5) / samples - 0.5)) for k in range(samples)]


def subframe_times(t, shutter, samples, frame_count):
    """Absolute sub-frame times of frame t, clamped to the sequence (its ends repeat)."""
    return [min(max(t + o, 0.0), frame_count - 1.0) for o in subframe_offsets(shutter, samples)]


def split_spp(spp, samples):
    """The frame's spp over its sub-frames: as even as can be, the extra ones to the middle."""
    spp, samples = int(spp), int(samples)
    if spp < samples:
        raise InputError(f"motion blur with {samples} sub-frames needs at least {samples} spp (have {spp})",
                         field="--spp")
    counts = [spp // samples] * samples
    order = sorted(range(samples), key=lambda k: abs(k - samples // 2))
    for k in order[:spp % samples]:
        counts[k] += 1
    return counts


def subframe_seed(seed, k):
    return (int(seed) + k * SUBFRAME_SEED_STRIDE) & SEED_BITS


def average(images):
    """Equal-weight mean, summed in a fixed order (the same bits for the same images)."""
    total = np.zeros_like(images[0], np.float64)
    for image in images:
        total += image
    return (total / len(images)).astype(np.float32)
