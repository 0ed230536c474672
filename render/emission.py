"""Directly visible emission (area lights, the environment) sampled only where it is.

A denoised frame leaves directly visible emitters out of the image the network sees: at a few
spp a bright light's edge is pure coverage noise, which the network spreads into a halo. This
pass adds them back. Camera rays go through stratified positions inside each pixel (the box
film's footprint), and the first hit is evaluated with Mitsuba's own emitter, as the path tracer
does at depth 0: area lights are one-sided, and a miss sees the environment.

Which pixels get rays comes from the pixel centres: the frame's ground truth, or one ray each
(0.31 M rays, 0.055 s at 640×480). A pixel whose 3×3 neighbourhood mixes emitter and
non-emitter centres gets EDGE_SPP samples, a pixel inside an emitter INTERIOR_SPP. Every other
pixel gets none: no pixel centre within one pixel of it sees an emitter, so only an emitter
thinner than a pixel could be missed there. On the demo at 640×480 that is 41 k samples, 0.03 s
a frame, where a full-frame render at 36 spp casts 11 M rays in 0.5 s on 2 cores.

RGB variants only; spectral ones render the emitters with Mitsuba's depth-1 path tracer instead
(render/denoise.py).
"""
import numpy as np
from scipy.ndimage import binary_dilation

EDGE_SPP = 64      # 8x8 jittered strata: coverage of an edge to ~1/64 of the emitter's radiance
INTERIOR_SPP = 4   # 2x2: inside a light one sample would do; the environment has texture


def _stratified(xs, ys, strata, rng):
    """Jittered n x n positions inside each pixel (x, y) -> (pixel index, film x, film y)."""
    n = int(round(np.sqrt(strata)))
    cells = (np.arange(n * n) % n, np.arange(n * n) // n)
    jitter = rng.random((2, xs.size, n * n))
    fx = xs[:, None] + (cells[0][None, :] + jitter[0]) / n
    fy = ys[:, None] + (cells[1][None, :] + jitter[1]) / n
    pixel = np.repeat(np.arange(xs.size), n * n)
    return pixel, fx.ravel(), fy.ravel()


def _emission_at(rgb_scene, view, film_x, film_y):
    """Radiance emitted towards the camera at the first hit of the rays through film positions
    (pixels), and whether that hit is an emitter: (N, 3) float64, (N,) bool."""
    import drjit as dr

    mi = rgb_scene.mi
    # Dr.Jit-owned copies: a mapped numpy buffer would put its address into the kernel's IR.
    position = mi.Point2f(dr.copy(mi.Float(np.asarray(film_x, np.float32) / rgb_scene.width)),
                          dr.copy(mi.Float(np.asarray(film_y, np.float32) / rgb_scene.height)))
    ray, ray_weight = rgb_scene.sensor_of(view).sample_ray(0.0, 0.5, position, mi.Point2f(0.5, 0.5))
    si = rgb_scene.scene.ray_intersect(ray)
    emitter = si.emitter(rgb_scene.scene)
    is_emitter = emitter != None  # noqa: E711  (a Dr.Jit pointer mask)
    radiance = emitter.eval(si, is_emitter) * ray_weight
    return (np.stack([np.asarray(radiance[c], np.float64) for c in range(3)], axis=1),
            np.asarray(is_emitter, bool))


def emitter_pixels(gt) -> np.ndarray:
    """(H, W) bool from a frame's ground truth: pixel centres on an area light or the background
    (which shows the environment, if there is one)."""
    from scenes.classes import class_id

    return (gt.instance == 0) | (gt.semantic == class_id("light"))


def directly_visible_emission(rgb_scene, view, seed, emitters=None) -> np.ndarray:
    """(H, W, 3) float32 linear radiance of the emitters seen directly, box-filtered per pixel.
    emitters: the pixel centres that see one (emitter_pixels of the frame's ground truth, which
    has cast those rays already); without it, one ray per pixel centre finds them."""
    w, h = rgb_scene.width, rgb_scene.height
    if emitters is None:
        ys, xs = np.mgrid[0:h, 0:w]
        _, centre_is_emitter = _emission_at(rgb_scene, view, xs.ravel() + 0.5, ys.ravel() + 0.5)
        emitters = centre_is_emitter.reshape(h, w)
    out = np.zeros((h * w, 3), np.float64)
    if emitters.any():
        neighbourhood = np.ones((3, 3), bool)
        edge = binary_dilation(emitters, neighbourhood) & binary_dilation(~emitters, neighbourhood)
        rng = np.random.default_rng(int(seed))
        flat, film_x, film_y, weights = [], [], [], []
        for mask, strata in ((edge, EDGE_SPP), (emitters & ~edge, INTERIOR_SPP)):
            ys, xs = np.nonzero(mask)
            if xs.size:
                pixel, fx, fy = _stratified(xs, ys, strata, rng)
                flat.append((ys * w + xs)[pixel])
                film_x.append(fx)
                film_y.append(fy)
                weights.append(np.full(pixel.size, 1.0 / strata))
        flat, weights = np.concatenate(flat), np.concatenate(weights)
        radiance, _ = _emission_at(rgb_scene, view, np.concatenate(film_x), np.concatenate(film_y))
        for c in range(3):
            out[:, c] = np.bincount(flat, weights=radiance[:, c] * weights, minlength=h * w)
    return out.reshape(h, w, 3).astype(np.float32)
