"""What a render is asked for, and what it was resolved to.

RenderSettings is the request: one flat, frozen record the CLI and callers fill in. RenderPlan
is what prepare_sequence resolves from it for one sequence (resolution from a camera file, the
variation's camera draw, the camera effects of manifest + file + flags + draw, the --spp auto
pilot's spp and quality) and records in meta.json; the frame stages read the plan, each its own
group (path_tracing, output) and nothing more. `plan.spp` is always the spp rendered;
`plan.request.spp` what was asked."""
from dataclasses import dataclass, fields, replace

from camera.config import PlannerConfig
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


@dataclass(frozen=True)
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
        """The request taken as it is (no sequence resolved it): RenderPlan.of(self)'s."""
        return RenderPlan.of(self).path_tracing


# What a plan resolves per sequence; the other fields are the request's as asked.
RESOLVED = ("width", "height", "fov_x", "camera_height", "camera_radius", "principal_offset", "spp",
            "denoise_quality", "camera_effects", "passes")


@dataclass(frozen=True)
class RenderPlan:
    """A request resolved for one sequence (module docstring). Built by RenderPlan.of(request)
    and refined only by the resolution steps of render/pipeline (cameras.settings_for_camera_file,
    with_camera_draw, sequence.load_varied's effects and the spp pilot), each from the request."""
    request: RenderSettings
    width: int
    height: int
    fov_x: float
    camera_height: float
    camera_radius: float
    principal_offset: tuple
    spp: int
    denoise_quality: str
    camera_effects: object      # CameraEffectsSpec or None: every source merged
    passes: tuple

    @classmethod
    def of(cls, settings):
        """The plan of a request before any resolution (a plan is returned as it is)."""
        if isinstance(settings, RenderPlan):
            return settings
        return cls(settings, **{name: getattr(settings, name) for name in RESOLVED})

    def resolved(self, **changes):
        """This plan with resolved values (names in RESOLVED only)."""
        unknown = set(changes) - set(RESOLVED)
        if unknown:
            raise TypeError(f"a plan resolves only {RESOLVED}, not {sorted(unknown)}")
        return replace(self, **changes)

    def __getattr__(self, name):  # the request's own fields (seed, variant, ...), as asked
        if name in _REQUEST_FIELDS:
            return getattr(self.request, name)
        raise AttributeError(name)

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


_REQUEST_FIELDS = {f.name for f in fields(RenderSettings)} - set(RESOLVED)


def film_meta(rfilter):
    """meta.json's `film`: the reconstruction filter and its footprint."""
    return {"rfilter": rfilter, "pixel_format": "rgb", "sample_border": False,
            **({"stddev_px": 0.5, "radius_px": 2.0} if rfilter == "gaussian" else {"radius_px": 0.5})}


def parse_passes(text):
    """'rgb,depth,...' -> a tuple of pass names, each checked against ALL_PASSES (InputError
    naming --passes)."""
    passes = tuple(p.strip() for p in text.split(",") if p.strip())
    if not passes:
        raise InputError(f"no pass named in '{text}'; choose from {', '.join(ALL_PASSES)}", field="--passes")
    unknown = [p for p in passes if p not in ALL_PASSES]
    if unknown:
        raise InputError(f"unknown pass(es) {unknown}; choose from {', '.join(ALL_PASSES)}", field="--passes")
    return passes


def with_camera_draw(plan, drawn):
    """A variation's camera draw (scenes/sequence/variation.py) resolved into the plan: field
    of view, resolution, B.7 height/radius, principal point."""
    plan = RenderPlan.of(plan)
    cam = (drawn or {}).get("camera")
    if not cam:
        return plan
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
    return plan.resolved(**changes)
