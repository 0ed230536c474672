"""Denoising the path-traced RGB, in linear HDR, before the PNG is encoded.

Backends: Intel Open Image Denoise through `pyoidn` (OIDN 2.x; CPU, and CUDA when present:
the maintained binding with numpy in/out and no build step), or Mitsuba's OptiX denoiser on
`cuda_*` variants. Guides (albedo, shading normal) come from Mitsuba's `aov` integrator through
the *same film* as the beauty, so they are averaged over each pixel's samples with the same box
filter. Pixel-centre ground truth would be aliased at edges, and the denoiser would keep the
jaggies. The film is a box filter by default (--film): a gaussian one correlates the noise across
pixels, and OIDN then barely denoises (bench/RESULTS.md).

A denoised frame is rendered in two parts (`Denoiser.render`). Directly visible emitters (area
lights, the environment behind windows) are left out of the image the network sees and added
after denoising from render/pathtrace/emission.py. At a few spp the edge of a bright light is pure
coverage noise (one sample of eight on a 12-unit emitter moves a pixel by 1.5), which the network
smears into a halo (its share of the error: bench/RESULTS.md).
The guides use the beauty's own samples (same seed and spp, so the same pixel positions), so
their edges match the beauty's partial coverage exactly; the normals are left as averaged.
"""
import importlib.metadata as md
import time
from dataclasses import dataclass

import numpy as np

from scenes.errors import InputError

from .emission import directly_visible_emission
from .hidden_emission import hidden_direct_emission_integrator
from .rgb import emitter_seed, render_rgb

DENOISERS = ("oidn", "optix", "none")
GUIDE_SPP_MAX = 16  # guides at the beauty's spp up to this (their own samples are cheap next to the beauty's)
SPECTRAL_EMISSION_SPP = 36  # spectral variants: directly visible emitters over the whole frame, 6x6 strata
QUALITIES = ("high", "balanced", "fast")  # OIDN's: faster, more error (figures: bench/RESULTS.md)
CLEAN_AUX = True    # the guides are box-filtered aov renders of the beauty's samples: no prefiltering
PREFILTER_GUIDES = False  # denoise the guides first (OIDN's prefiltering); bench `denoise_table` measures it (#43)
BORDER = 16         # mirror padding for OIDN (pixels a side), cropped after


@dataclass
class Guides:
    albedo: np.ndarray        # (H, W, 3) float32, linear, in [0, 1]
    normal: np.ndarray        # (H, W, 3) float32, world-space shading normals averaged per pixel (unit inside
    #                           a surface, shorter where a pixel's samples disagree)


@dataclass
class DenoisedFrame:
    rgb: np.ndarray           # (H, W, 3) float32 linear: denoised image + directly visible emitters
    noisy: np.ndarray         # the raw estimate of the same sum
    guides: Guides


def check_denoiser(kind, variant, quality="high"):
    """A denoiser that cannot run with this variant or installation is one clear error."""
    if kind not in DENOISERS:
        raise InputError(f"unknown denoiser '{kind}'; choose from {', '.join(DENOISERS)}", field="--denoise")
    if quality not in QUALITIES:
        raise InputError(f"unknown denoiser quality '{quality}'; choose from {', '.join(QUALITIES)}",
                         field="--denoise-quality")
    if kind == "optix" and not variant.startswith("cuda"):
        raise InputError(f"the OptiX denoiser needs a cuda_* variant (have {variant}); use --denoise oidn, which runs "
                         "on the CPU", field="--denoise")
    if kind == "oidn":
        try:
            import pyoidn  # noqa: F401
        except ImportError:
            raise InputError("--denoise oidn needs the pyoidn package: `pip install pyoidn` (./hsi installs it), "
                             "or --denoise none", field="--denoise") from None


class Denoiser:
    """The RGB denoiser of a render (OIDN, OptiX or none): samples noisy frames with their
    guides, denoises them, and describes itself for meta.json."""
    def __init__(self, kind, variant, quality="high"):
        check_denoiser(kind, variant, quality)
        self.kind = kind
        self.variant = variant
        self.quality = quality
        self._aov = None
        self._optix = None
        self._integrators = {}
        self.last_denoise_s = 0.0
        self.last_emission = None  # the last emitter image's seconds, casts, rays, emitter pixels

    @classmethod
    def of(cls, settings):
        """The denoiser path-tracing settings ask for (PathTracing: denoise, variant, quality)."""
        return cls(settings.denoise, settings.variant, settings.denoise_quality)

    def describe(self, emitters_apart=True):
        """What meta.json records: denoiser, version, device, quality, guides. emitters_apart:
        False where motion blur or a thin lens keeps the emitters in the denoised image."""
        if self.kind == "none":
            return {"denoiser": "none"}
        version = md.version("pyoidn") if self.kind == "oidn" else md.version("mitsuba")
        device = "cuda" if self.variant.startswith("cuda") else "cpu"
        quality = self.quality if self.kind == "oidn" else "default"  # Mitsuba's OptiX denoiser has no setting
        return {"denoiser": self.kind, "version": version, "device": device, "quality": quality,
                "guides": f"aov albedo + sh_normal on the beauty's samples (up to {GUIDE_SPP_MAX} spp), through "
                          "the RGB's own film",
                "emitters": "directly visible emitters rendered apart (stratified, not denoised) and added after denoising"
                if emitters_apart else "directly visible emitters in the denoised image (motion blur / depth of field "
                                       "blur them too)"}

    def _path(self, mi, max_depth, hide_emitters):
        """A path integrator, loaded once per setting (load_dict in a loop leaks). hide_emitters:
        without what camera rays see emitted, but with everything else, the light surfaces'
        own reflections included (render/pathtrace/hidden_emission.py; Mitsuba's `hide_emitters`
        drops those)."""
        key = (int(max_depth), bool(hide_emitters))
        if key not in self._integrators:
            if hide_emitters:
                self._integrators[key] = hidden_direct_emission_integrator(mi, key[0])
            else:
                self._integrators[key] = mi.load_dict({"type": "path", "max_depth": key[0]})
        return self._integrators[key]

    def render(self, rgb_scene, spp, seed, view=0, emitters=None) -> DenoisedFrame:
        """Beauty without directly visible emitters (denoised) + those emitters (stratified, not
        denoised: render/pathtrace/emission.py; `emitters`: its pixel-centre mask, when the caller has one)."""
        hidden = render_rgb(rgb_scene, spp, seed, view, self._path(rgb_scene.mi, rgb_scene.max_depth, True))
        t0 = time.perf_counter()
        guides = self.guides(rgb_scene, seed, view, spp=min(int(spp), GUIDE_SPP_MAX))
        denoised = self(hidden, guides, rgb_scene, view)
        emitted = self.emitted(rgb_scene, seed, view, emitters, surroundings=hidden)
        self.last_denoise_s = time.perf_counter() - t0  # what denoising adds to a plain render
        return DenoisedFrame(denoised + emitted, hidden + emitted, guides)

    def sample(self, rgb_scene, spp, seed, view=0):
        """(noisy beauty with its emitters, guides), not denoised: one of the sub-renders motion
        blur averages, or a depth-of-field frame (an emitter image rendered apart would be sharp)."""
        noisy = render_rgb(rgb_scene, spp, seed, view)
        return noisy, self.guides(rgb_scene, seed, view, spp=min(int(spp), GUIDE_SPP_MAX))

    def denoise_whole(self, noisy, guides, rgb_scene, view=0) -> DenoisedFrame:
        """Denoise a beauty that keeps its directly visible emitters."""
        t0 = time.perf_counter()
        out = self(noisy, guides, rgb_scene, view)
        self.last_denoise_s = time.perf_counter() - t0
        return DenoisedFrame(out, noisy, guides)

    def emitted(self, rgb_scene, seed, view=0, emitters=None, surroundings=None):
        """The directly visible emitters alone: sampled where they are on RGB variants with a box
        film; spectral variants (whose emitters return spectra) and other films render them with
        a depth-1 path tracer."""
        mi = rgb_scene.mi
        seed = emitter_seed(seed)
        # The stratified emitter image is box-filtered per pixel: under another film it would not
        # line up with the beauty's edges, so those render the emitters through the film itself.
        if mi.variant().endswith("_rgb") and getattr(rgb_scene, "rfilter", "box") == "box":
            t0 = time.perf_counter()
            stats = {}
            image = directly_visible_emission(rgb_scene, view, seed, emitters, surroundings, stats)
            self.last_emission = {"seconds": time.perf_counter() - t0, **stats}
            return image
        # depth 1: what a camera ray sees emitted, nothing else
        return render_rgb(rgb_scene, SPECTRAL_EMISSION_SPP, seed, view, self._path(mi, 1, False))

    def guides(self, rgb_scene, seed, view=0, spp=GUIDE_SPP_MAX) -> Guides:
        """The denoiser's guides (albedo, camera-space normals) of a view of the scene."""
        mi = rgb_scene.mi
        if self._aov is None:
            self._aov = mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"})
        image = np.asarray(mi.render(rgb_scene.scene, sensor=rgb_scene.sensor_of(view, spp), integrator=self._aov,
                                     spp=int(spp), seed=int(seed)), np.float32)
        # The normals stay as averaged (shorter where a pixel's samples disagree, OIDN's
        # convention): renormalised, an edge pixel's partial coverage was lost (3 % more error).
        return Guides(np.clip(image[..., :3], 0.0, 1.0), np.ascontiguousarray(image[..., 3:6]))

    def __call__(self, rgb, guides: Guides, rgb_scene=None, view=0):
        if self.kind == "none":
            return rgb
        if self.kind == "oidn":
            import pyoidn

            # Mirror-pad so the network sees context at the image border: unpadded, the outer
            # rows of a flat-lit plane came out 9-45 % off at 4 spp (inside: < 1 %).
            pad = ((BORDER, BORDER), (BORDER, BORDER), (0, 0))
            padded = [np.ascontiguousarray(np.pad(a, pad, mode="reflect"), np.float32)
                      for a in (rgb, guides.albedo, guides.normal)]
            if PREFILTER_GUIDES:
                padded[1] = np.ascontiguousarray(np.clip(pyoidn.denoise(padded[1], quality=self.quality), 0, 1))
                padded[2] = np.ascontiguousarray(pyoidn.denoise(padded[2], quality=self.quality))
            out = pyoidn.denoise(padded[0], albedo=padded[1], normal=padded[2], hdr=True, quality=self.quality,
                                 clean_aux=CLEAN_AUX)
            return np.ascontiguousarray(out[BORDER:-BORDER, BORDER:-BORDER])
        return self._denoise_optix(rgb, guides, rgb_scene, view)

    def _denoise_optix(self, rgb, guides, rgb_scene, view=0):
        mi = rgb_scene.mi
        h, w = rgb.shape[:2]
        if self._optix is None:
            self._optix = mi.OptixDenoiser(input_size=[w, h], albedo=True, normals=True, temporal=False)
        to_sensor = rgb_scene.world_to_sensor(view)  # OptiX wants camera-space normals
        out = self._optix(mi.TensorXf(np.ascontiguousarray(rgb, np.float32)),
                          albedo=mi.TensorXf(guides.albedo), normals=mi.TensorXf(guides.normal), to_sensor=to_sensor)
        return np.asarray(out, np.float32)[..., :3]
