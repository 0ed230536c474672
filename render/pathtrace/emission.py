"""Directly visible emission (area lights, the environment) sampled only where it is.

A denoised frame leaves directly visible emitters out of the image the network sees: at a few
spp a bright light's edge is pure coverage noise, which the network spreads into a halo. This
pass adds them back. Camera rays go through stratified positions inside each pixel (the box
film's footprint), and the first hit is evaluated with Mitsuba's own emitter, as the path tracer
does at depth 0: area lights are one-sided, and a miss sees the environment.

Which pixels get rays starts from the pixel centres: the frame's ground truth, or one ray each.
Pixels inside an emitter get one ray, and INTERIOR_SPP or more where the emitter's radiance
varies across their neighbours (the sun's disc in an environment map). Pixels whose 3x3
neighbourhood mixes emitter and non-emitter centres are probed with EDGE_STRATA[0] jittered
strata; every probed pixel next to an emitter then gets the strata its contrast needs
(strata_needed: the fewest whose coverage error stays within REFINE_TOLERANCE of the pixel,
against the denoiser's raw beauty behind it), and the unprobed neighbours of partly covered
pixels are probed in turn, round after round: pixel centres alone missed the thin wedge of a
light's corner seen at a grazing angle (tested). Only an emitter
that no pixel centre sees at all is missed. Figures per scene: bench `emission`.

RGB variants only; spectral ones render the emitters with Mitsuba's depth-1 path tracer instead
(render/pathtrace/denoise.py).
"""
import numpy as np
from scipy.ndimage import binary_dilation, maximum_filter, minimum_filter, uniform_filter

from scenes.classes import class_id

EDGE_SPP = 64      # 8x8 jittered strata: an edge pixel without a contrast estimate (coverage to ~1/16)
BRIGHT_EDGE_SPP = 256  # 16x16 where 8x8's error would exceed REFINE_TOLERANCE of the pixel (a lamp, the sky)
EDGE_STRATA = (16, EDGE_SPP, BRIGHT_EDGE_SPP)  # the first probes an edge pixel; its contrast picks (strata_needed)
REFINE_TOLERANCE = 0.08  # of the pixel, for coverage_error's ~2-sigma bound: ~4 % RMS on an edge pixel
INTERIOR_SPP = 4   # 2x2 inside an environment map or textured light (one sample inside uniform ones)
MAX_EDGE_ROUNDS = 32  # each round follows an edge one pixel further (a light takes a few)
LAST_ROUND_PIXELS = 32  # after the second round, so few left: one last cast for them and two rings around


def _stratified(xs, ys, strata, rng):
    """Jittered n x n positions inside each pixel (x, y) -> film x, film y, pixel by pixel."""
    n = int(round(np.sqrt(strata)))
    cells = (np.arange(n * n) % n, np.arange(n * n) // n)
    jitter = rng.random((2, xs.size, n * n), np.float32)
    fx = xs[:, None] + (cells[0][None, :] + jitter[0]) / n
    fy = ys[:, None] + (cells[1][None, :] + jitter[1]) / n
    return fx.ravel(), fy.ravel()


class _Emitters:
    """What a camera ray can see emitted in a path-tracing scene, read once per scene: each area
    light's shape, front normal and (uniform) radiance, and the environment. Evaluating these
    directly keeps every cast one small kernel: `si.emitter(scene)` and a full surface
    interaction are calls dispatched over every shape of the scene, which Dr.Jit traces anew on
    each cast, whatever its ray count (bench/RESULTS.md)."""

    def __init__(self, rgb_scene):
        import drjit as dr

        mi = rgb_scene.mi
        self.environment = rgb_scene.scene.environment()
        self.lights = []  # (shape pointer, world front normal, radiance rgb)
        self.uniform = True
        varying = int(mi.EmitterFlags.SpatiallyVarying)
        front = dr.zeros(mi.SurfaceInteraction3f)
        front.wi = mi.Vector3f(0.0, 0.0, 1.0)  # straight into the light's front face (local frame)
        for shape in rgb_scene.scene.shapes():
            if not shape.is_emitter():
                continue
            emitter = shape.emitter()
            if int(emitter.flags()) & varying:
                self.uniform = False  # a textured light: only a full interaction evaluates it
                return
            matrix = np.array(mi.traverse(shape)["to_world"].matrix, np.float64).reshape(4, 4)
            normal = np.linalg.inv(matrix[:3, :3]).T @ np.array([0.0, 0.0, 1.0])
            radiance = np.asarray(emitter.eval(front), np.float64).reshape(-1)[:3]
            self.lights.append((mi.ShapePtr(shape), normal / np.sqrt(normal @ normal), radiance))


def _emitters_of(rgb_scene):
    table = getattr(rgb_scene, "_emission_table", None)
    if table is None:
        table = rgb_scene._emission_table = _Emitters(rgb_scene)
    return table


def _emission_at(rgb_scene, view, film_x, film_y):
    """Radiance emitted towards the camera at the first hit of the rays through film positions
    (pixels), and whether that hit is an emitter: R, G, B (N,) float32 each, (N,) bool. One kernel, evaluated
    once (every output together), whose inputs are Dr.Jit-owned arrays and opaque values: the
    same compiled kernel serves every cast of every frame."""
    import drjit as dr

    mi = rgb_scene.mi
    table = _emitters_of(rgb_scene)
    # Dr.Jit-owned copies: a mapped numpy buffer would put its address into the kernel's IR.
    position = mi.Point2f(dr.copy(mi.Float(np.asarray(film_x, np.float32) / rgb_scene.width)),
                          dr.copy(mi.Float(np.asarray(film_y, np.float32) / rgb_scene.height)))
    ray, ray_weight = rgb_scene.sensor_of(view).sample_ray(0.0, 0.5, position, mi.Point2f(0.5, 0.5))
    if not table.uniform:
        si = rgb_scene.scene.ray_intersect(ray)
        emitter = si.emitter(rgb_scene.scene)
        is_emitter = emitter != None  # noqa: E711  (a Dr.Jit pointer mask)
        radiance = emitter.eval(si, is_emitter) * ray_weight
    else:
        pi = rgb_scene.scene.ray_intersect_preliminary(ray, coherent=True)
        hit = pi.is_valid()
        radiance = mi.Color3f(0.0)
        is_emitter = mi.Bool(False)
        if table.environment is not None:
            si = dr.zeros(mi.SurfaceInteraction3f, dr.width(position))
            si.wi = -ray.d
            radiance = dr.select(hit, radiance, table.environment.eval(si, ~hit))
            is_emitter = ~hit
        for shape, normal, value in table.lights:
            on = hit & (pi.shape == shape)
            facing = ray.d.x * dr.opaque(mi.Float, normal[0]) + ray.d.y * dr.opaque(mi.Float, normal[1]) + \
                ray.d.z * dr.opaque(mi.Float, normal[2])
            emitted = mi.Color3f(*(dr.opaque(mi.Float, float(c)) for c in value))
            radiance = dr.select(on & (facing < 0), emitted, radiance)  # area lights are one-sided
            is_emitter |= on
        radiance = radiance * ray_weight
    dr.eval(radiance, is_emitter)
    return [np.asarray(radiance[c]) for c in range(3)], np.asarray(is_emitter, bool)


def emitter_pixels(gt) -> np.ndarray:
    """(H, W) bool from a frame's ground truth: pixel centres on an area light or the background
    (which shows the environment, if there is one)."""
    return (gt.instance == 0) | (gt.semantic == class_id("light"))


def coverage_error(strata):
    """About how far an n-strata estimate of a straight edge's coverage is off: the edge crosses
    ~sqrt(n) strata, each off by up to 1/n."""
    return 0.5 / np.sqrt(strata)


def strata_needed(contrast, pixel, options=None):
    """The fewest of `options` (EDGE_STRATA) whose coverage error leaves |light − behind| · error
    within REFINE_TOLERANCE of the pixel (+0.1, so black pixels need no exactness beyond the
    eye's); the most of them where none does."""
    options = EDGE_STRATA if options is None else options
    needed = np.full(np.shape(contrast), options[-1], np.int32)
    for n in options[::-1]:
        needed = np.where(contrast * coverage_error(n) <= REFINE_TOLERANCE * (pixel + 0.1), n, needed)
    return needed


def directly_visible_emission(rgb_scene, view, seed, emitters=None, surroundings=None, stats=None) -> np.ndarray:
    """(H, W, 3) float32 linear radiance of the emitters seen directly, box-filtered per pixel.
    emitters: the pixel centres that see one (emitter_pixels of the frame's ground truth, which
    has cast those rays already); without it, one ray per pixel centre finds them.
    surroundings: the frame without its visible emitters (the denoiser's raw beauty): with it,
    each edge pixel gets the strata its contrast needs (strata_needed); without it, EDGE_SPP and
    then BRIGHT_EDGE_SPP wherever an emitter was seen. stats: a dict that gets the casts and rays
    spent."""
    w, h = rgb_scene.width, rgb_scene.height
    stats = {} if stats is None else stats
    stats.update(casts=0, rays=0)
    if emitters is None:
        ys, xs = np.mgrid[0:h, 0:w]
        _, centre_is_emitter = _emission_at(rgb_scene, view, xs.ravel() + 0.5, ys.ravel() + 0.5)
        emitters = centre_is_emitter.reshape(h, w)
        stats.update(casts=1, rays=w * h)
    stats["emitter_pixel_fraction"] = float(emitters.mean())
    image = _EmitterImage(rgb_scene, view, seed, stats)
    if emitters.any():
        edge = (binary_dilation(emitters, NEIGHBOURHOOD) & binary_dilation(~emitters, NEIGHBOURHOOD)).ravel()
        image.interior(emitters.ravel() & ~edge)
        image.edges(edge, None if surroundings is None else
                    uniform_filter(np.asarray(surroundings, np.float64).mean(-1), 3).ravel())
    return image.radiance.reshape(h, w, 3).astype(np.float32)


NEIGHBOURHOOD = np.ones((3, 3), bool)


class _EmitterImage:
    """The emitter image being sampled: per pixel its radiance so far, the fraction of its
    samples that hit an emitter, and how many samples are behind that estimate."""

    def __init__(self, rgb_scene, view, seed, stats):
        self.rgb_scene, self.view, self.stats = rgb_scene, view, stats
        self.h, self.w = rgb_scene.height, rgb_scene.width
        n = self.h * self.w
        self.rng = np.random.default_rng(int(seed))
        self.radiance = np.zeros((n, 3), np.float64)
        self.coverage = np.zeros(n)              # fraction of a pixel's samples that hit an emitter
        self.strata_of = np.zeros(n, np.int32)   # samples behind each pixel's estimate (0: none)

    def cast(self, batch):
        """One kernel for every (pixel mask, strata) of the batch."""
        batch = [(mask, n) for mask, n in batch if mask.any()]
        if not batch:  # nothing to sample (e.g. no pixel inside an emitter): no cast
            return
        self.stats["rays"] += _sample_pixels(self.rgb_scene, self.view, batch, self.rng, self.radiance,
                                             self.coverage, self.strata_of)
        self.stats["casts"] += 1
        self.stats.setdefault("pixels_per_cast", []).append({int(n): int(mask.sum()) for mask, n in batch})

    def interior(self, interior):
        """One sample a pixel inside an emitter, then INTERIOR_SPP or more where the emitter
        varies across neighbours (a textured light, the sun's disc in an environment map)."""
        self.cast([(interior, 1)])
        if not _textured_emitters(self.rgb_scene):
            return
        luminance = np.where(interior, self.radiance.mean(1), np.nan).reshape(self.h, self.w)
        lo, hi = (f(np.nan_to_num(luminance, nan=v), size=3) for f, v in
                  ((minimum_filter, np.inf), (maximum_filter, -np.inf)))
        # a pixel whose neighbours see other radiance may hold an edge of it (the sun's disc)
        needed = np.where(interior, strata_needed((hi - lo).ravel(), np.nan_to_num(luminance).ravel(),
                                                  (1, INTERIOR_SPP) + EDGE_STRATA), 1)
        if (needed > 1).any():
            self.cast([(needed == n, n) for n in (INTERIOR_SPP,) + EDGE_STRATA])

    def edges(self, edge, behind):
        """Every pixel of the band is probed with EDGE_STRATA[0]. A probe can miss a sliver of
        an emitter (or of what is behind it) thinner than its strata, so every probed pixel next
        to an emitter, partly covered or not, then gets the strata its contrast needs against
        `behind` (the surroundings' luminance; None: the most strata); and the unprobed
        neighbours of partly covered pixels are probed in turn (the edge is followed), until
        nothing is left to refine."""
        probe = EDGE_STRATA[0]
        batch = [(edge, probe)]
        for round_index in range(MAX_EDGE_ROUNDS):
            self.cast(batch)
            follow, refine, needed = self._next_round(behind)
            if not (follow.any() or refine.any()):
                break
            if round_index >= 1 and (follow | refine).sum() <= LAST_ROUND_PIXELS:
                # Stop early: a few pixels are left (a corner's tail). One last cast gives them, and
                # the ring of neighbours the next rounds would reach, the most strata, instead of a
                # round (and a cast's fixed cost) per pixel of the tail.
                tail = (follow | refine).reshape(self.h, self.w)
                ring = binary_dilation(binary_dilation(tail, NEIGHBOURHOOD), NEIGHBOURHOOD).ravel()
                self.cast([(tail.ravel() | (ring & (self.strata_of < probe)), BRIGHT_EDGE_SPP)])
                break
            batch = [((follow & (n == probe)) | (refine & (needed == n)), n) for n in EDGE_STRATA]

    def _next_round(self, behind):
        """(pixels to probe next, pixels to refine, the strata each needs)."""
        coverage, strata_of, probe = self.coverage, self.strata_of, EDGE_STRATA[0]
        partial = (coverage > 0) & (coverage < 1)
        # A thin sliver of a light (a corner seen at a grazing angle) covers pixels whose
        # centres, and whose neighbours' centres, all miss it; one round goes one pixel further.
        follow = binary_dilation(partial.reshape(self.h, self.w), NEIGHBOURHOOD).ravel() & (strata_of < probe)
        probed = strata_of >= probe
        emitted = self.radiance.mean(1)
        own_light = np.where(coverage > 0, emitted / np.maximum(coverage, 1e-12), 0.0)  # the emitter's radiance
        light = np.where(coverage > 0, own_light, maximum_filter(own_light.reshape(self.h, self.w), size=3).ravel())
        if behind is not None:
            pixel = emitted + (1 - coverage) * behind
            needed = np.where(probed & (light > 0), strata_needed(np.abs(light - behind), pixel), 0)
        else:
            needed = np.where(probed & (light > 0), BRIGHT_EDGE_SPP, 0)
        refine = needed > strata_of
        return follow & ~refine, refine, needed


def _textured_emitters(rgb_scene):
    """Whether an emitter's radiance varies over it (an environment map, a textured light): then
    a pixel inside one gets INTERIOR_SPP samples, else one does."""
    mi = rgb_scene.mi
    varying = int(mi.EmitterFlags.SpatiallyVarying)
    return any(int(e.flags()) & varying for e in rgb_scene.scene.emitters())


def _sample_pixels(rgb_scene, view, batch, rng, radiance, coverage, strata_of):
    """Emission and emitter coverage of the pixels of each (flat mask, strata) in `batch`, in one
    ray cast, written over what those pixels had (flat per-pixel arrays, updated in place).
    Samples are laid out pixel by pixel, so each pixel's mean is a reshape and a sum."""
    film_x, film_y, groups = [], [], []
    for mask, n in batch:
        index = np.flatnonzero(mask)
        ys, xs = np.divmod(index, rgb_scene.width)
        fx, fy = _stratified(xs, ys, n, rng)
        film_x.append(fx)
        film_y.append(fy)
        groups.append((index, n))
        strata_of[index] = n
    values, hit = _emission_at(rgb_scene, view, np.concatenate(film_x), np.concatenate(film_y))
    start = 0
    for index, n in groups:
        stop = start + len(index) * n
        for c in range(3):
            radiance[index, c] = values[c][start:stop].reshape(len(index), n).mean(axis=1, dtype=np.float64)
        coverage[index] = hit[start:stop].reshape(len(index), n).mean(axis=1)
        start = stop
    return start
