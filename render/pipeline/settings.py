"""What a render is asked for: RenderSettings, one flat record the CLI and callers fill in,
grouped by the concern that reads each field; each stage takes its own group (path_tracing,
truth, output) and nothing more."""
from dataclasses import dataclass, replace

from camera.planner import PlannerConfig
from scenes.errors import InputError
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT

from ..output.layout import ALL_PASSES, DEFAULT_PASSES

DEFAULT_FOV_X = PlannerConfig.fov_x
# The film's reconstruction filter (Mitsuba's `rfilter`), the same for raw and denoised frames.
# box: each pixel averages the samples inside it, the footprint the pixel-centre ground truth and
# the emitter image use, and uncorrelated noise for the denoiser; gaussian: Mitsuba's default
# (stddev 0.5 px, radius 2 px), softer edges, noise correlated across pixels (OIDN then barely
# denoises: bench/RESULTS.md).
FILMS = ("box", "gaussian")


@dataclass(frozen=True)
class PathTracing:
    """What render/pathtrace/ reads: the RGB image's settings."""
    variant: str
    width: int
    height: int
    spp: int
    max_depth: int
    seed: int
    threads: int | None
    rfilter: str
    denoise: str
    denoise_quality: str


@dataclass(frozen=True)
class Output:
    """What render/output/ reads: how frames are encoded."""
    passes: tuple
    half: bool
    exposure: float
    sensor: object = None   # camera_effects.sensor (SensorSpec): the camera image beside the linear one


@dataclass
class RenderSettings:
    # the image and its camera
    width: int = 640
    height: int = 480
    explicit_resolution: bool = True  # False: a --camera file's own size wins over width/height
    fov_x: float = DEFAULT_FOV_X
    camera_height: float = PlannerConfig.camera_height  # B.7 ring height (m) and radius (m) for the planner
    camera_radius: float = PlannerConfig.radius
    principal_offset: tuple = (0.0, 0.0)  # pixels added to the planner's principal point
    views: str | None = None          # a views YAML (else the manifest's `views:`); see render/pipeline/cameras.py
    # path tracing
    spp: int = 8                      # denoised (the default); with denoise="none" the CLI uses 64
    max_depth: int = 8
    seed: int = 0
    variant: str = DEFAULT_VARIANT
    threads: int | None = None
    rfilter: str = "box"              # the film's reconstruction filter, both modes (--film); see FILMS
    denoise: str = "oidn"             # oidn | optix (cuda_* variants) | none; see render/pathtrace/denoise.py
    denoise_quality: str = "high"     # OIDN's high | balanced | fast
    target_error: float | None = None  # --spp auto: relative-MSE target of a per-sequence pilot (spp_pilot.py)
    # ground truth
    passes: tuple = DEFAULT_PASSES
    amodal_instances: tuple = ()      # static instances (names) that get amodal masks too
    # scene
    variation: str | None = None      # a variation YAML for every sequence (else the manifest's block)
    # real-camera effects (render/pipeline/effects.py): the CLI flags' (a CameraEffectsSpec), over
    # the manifest's and an --effects file's; resolved per sequence by load_varied
    camera_effects: object = None
    effects_file: str | None = None
    # output
    exposure: float = 0.0
    half: bool = False                # half floats for RGB, normals, flow (depth float32, ids uint32)
    video: bool = True
    progress: bool = True

    @property
    def path_tracing(self) -> PathTracing:
        return PathTracing(self.variant, self.width, self.height, self.spp, self.max_depth, self.seed, self.threads,
                           self.rfilter, self.denoise if "rgb" in self.passes else "none", self.denoise_quality)

    @property
    def output(self) -> Output:
        effects = self.camera_effects
        return Output(tuple(self.passes), self.half, self.exposure, None if effects is None else effects.sensor)

    @property
    def denoised(self):
        return self.path_tracing.denoise != "none"


def film_meta(rfilter):
    """meta.json's `film`: the reconstruction filter and its footprint."""
    return {"rfilter": rfilter, "pixel_format": "rgb", "sample_border": False,
            **({"stddev_px": 0.5, "radius_px": 2.0} if rfilter == "gaussian" else {"radius_px": 0.5})}


def parse_passes(text):
    passes = tuple(p.strip() for p in text.split(",") if p.strip())
    if not passes:
        raise InputError(f"no pass named in '{text}'; choose from {', '.join(ALL_PASSES)}", field="--passes")
    unknown = [p for p in passes if p not in ALL_PASSES]
    if unknown:
        raise InputError(f"unknown pass(es) {unknown}; choose from {', '.join(ALL_PASSES)}", field="--passes")
    return passes


def with_camera_draw(settings, drawn):
    """A variation's camera draw (scenes/sequence/variation.py) applied to the settings: field
    of view, resolution, B.7 height/radius, principal point."""
    cam = (drawn or {}).get("camera")
    if not cam:
        return settings
    changes = {}
    if "resolution" in cam:
        changes.update(width=cam["resolution"][0], height=cam["resolution"][1])
    if "fov_x_deg" in cam:
        changes["fov_x"] = cam["fov_x_deg"]
    if "height_m" in cam:
        changes["camera_height"] = cam["height_m"]
    if "radius_m" in cam:
        changes["camera_radius"] = cam["radius_m"]
    if "principal_offset_px" in cam:
        changes["principal_offset"] = tuple(cam["principal_offset_px"])
    return replace(settings, **changes)
