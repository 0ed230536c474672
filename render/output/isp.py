"""The camera image beside the linear one: a sensor and a small ISP on the rendered radiance.

    electrons = Poisson(radiance x 2^exposure x photon_scale x vignetting)
    DN        = gain x (electrons + Normal(0, read_noise)),   gain = iso / 100
    image     = tone(white_balance x DN / full_well) -> 8 bits -> JPEG (or PNG)

so the raw DN's variance is gain x mean + (gain x read_noise)^2 (Poisson-Gaussian). Above
POISSON_GAUSSIAN_FROM electrons, shot and read noise are drawn as one Gaussian of their summed
variance (the same mean and variance; a Poisson draw costs 3x more). Seeded per frame like the
sampler, in fixed row bands, so the bits do not depend on the thread count.
"""
import functools
import io
import os

import numpy as np

POISSON_GAUSSIAN_FROM = 50.0  # electrons; beyond, Poisson(l) ~ Normal(l, l) to 1 % in its tails
CAMERA_SEED_SALT = 0x1F3D5B79
_SRGB_LUT_SIZE = 4096


def camera_seed(frame_seed, view=0):
    return (int(frame_seed) ^ CAMERA_SEED_SALT) + 7919 * int(view)


def vignetting(camera, strength):
    """(H, W) fall-off: 1 - strength x (1 - cos^4 of each pixel ray's angle to the axis)."""
    d = camera.camera_directions()[:, 2].reshape(camera.height, camera.width).astype(np.float64)
    return 1.0 - strength * (1.0 - d ** 4)


BANDS = 4  # rows processed as bands, each with its own generator: the same bits on any number of threads


def _band_rows(height):
    edges = np.linspace(0, height, BANDS + 1).astype(int)
    return list(zip(edges[:-1], edges[1:]))


def _raw_band(radiance, spec, exposure, rng, falloff):
    mean = np.clip(np.asarray(radiance, np.float32), 0.0, None) * np.float32(spec.photon_scale * 2.0 ** exposure)
    if falloff is not None:
        mean = mean * falloff[..., None].astype(np.float32)
    read2 = np.float32(spec.read_noise ** 2)
    # shot + read noise in one Gaussian draw (their sum's mean and variance); dim pixels get a
    # true Poisson draw and their own read noise
    electrons = mean + np.sqrt(mean + read2) * rng.standard_normal(mean.shape, dtype=np.float32)
    dim = mean < POISSON_GAUSSIAN_FROM
    if dim.any():
        electrons[dim] = rng.poisson(mean[dim]) + np.float32(spec.read_noise) * rng.standard_normal(
            int(dim.sum()), dtype=np.float32)
    return electrons * np.float32(spec.iso / 100.0)


def _bands(function, radiance, seed, falloff, *args):
    """function(band radiance, *args, rng, band falloff) per row band, on threads (numpy's
    generators and ufuncs release the GIL); bands and their generators are fixed by the seed."""
    from concurrent.futures import ThreadPoolExecutor

    rows = _band_rows(radiance.shape[0])
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(BANDS)]
    with ThreadPoolExecutor(max_workers=min(BANDS, os.cpu_count() or 1)) as pool:
        parts = pool.map(lambda k: function(radiance[rows[k][0]:rows[k][1]], *args, rngs[k],
                                            None if falloff is None else falloff[rows[k][0]:rows[k][1]]),
                         range(BANDS))
        return np.concatenate(list(parts), axis=0)


def raw_dn(radiance, spec, exposure=0.0, seed=0, falloff=None):
    """(H, W, 3) linear radiance -> (H, W, 3) float32 raw DN of the noisy sensor."""
    return _bands(lambda r, rng, f: _raw_band(r, spec, exposure, rng, f), np.asarray(radiance), seed, falloff)


def tone(linear, curve):
    """[0, 1] linear -> [0, 1] display as uint8: sRGB's curve, or a filmic shoulder (Narkowicz's
    fit of ACES) followed by it. A lookup table: cheaper than the power function per pixel."""
    index = np.clip(linear * (_SRGB_LUT_SIZE - 1) + 0.5, 0, _SRGB_LUT_SIZE - 1).astype(np.int32)
    return _tone_table(curve)[index]


@functools.lru_cache(maxsize=None)
def _tone_table(curve):
    x = np.linspace(0.0, 1.0, _SRGB_LUT_SIZE)
    if curve == "filmic":
        x4 = x * 4.0  # the shoulder maps 4x overexposure to near white
        x = np.clip(x4 * (2.51 * x4 + 0.03) / (x4 * (2.43 * x4 + 0.59) + 0.14), 0.0, 1.0)
    lut = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(np.clip(lut, 0, 1) * 255).astype(np.uint8)


def camera_image(radiance, spec, exposure=0.0, seed=0, falloff=None):
    """(H, W, 3) uint8: the sensor's image after white balance and the tone curve."""
    balance = np.asarray(spec.white_balance, np.float32) / np.float32(spec.full_well)

    def band(r, rng, f):
        return tone(np.clip(_raw_band(r, spec, exposure, rng, f) * balance, 0.0, 1.0), spec.tone)

    return _bands(band, np.asarray(radiance), seed, falloff)


def encode(image_u8, jpeg_quality):
    """JPEG bytes at that quality (libjpeg's standard tables), or PNG bytes for None."""
    from PIL import Image

    buffer = io.BytesIO()
    if jpeg_quality is None:
        Image.fromarray(image_u8).save(buffer, format="PNG", compress_level=1)
    else:
        Image.fromarray(image_u8).save(buffer, format="JPEG", quality=int(jpeg_quality))  # 4:2:0, as cameras do
    return buffer.getvalue()
