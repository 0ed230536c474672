"""The sequence manifest's schema (YAML or JSON), validated with pydantic.

Paths are relative to the manifest's folder. Units: metres; world z-up; fps frames per second.
"""
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from scenes.importers.hsi_datasets import DATASET_FORMATS
from scenes.io_utils import safe_name

Matrix4 = list[list[float]]
FORMAT = "hsi-render/sequence-1"


class _Strict(BaseModel):
    # No NaN or inf anywhere in a manifest, effects, variation or views file: every number is finite.
    # A field's docstring (the string under it) is its description in the JSON Schema and the docs.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)


LAMP_INTENSITY = 8.0  # W/sr per 3D-FRONT lamp: the demo's 0.8 m x 0.8 m ceiling light of radiance 12
MAX_PEOPLE = 64  # people in one sequence, listed or drawn (BEDLAM renders up to ten)


class MaterialSpec(_Strict):
    """Overrides what the mesh file says; base_color is linear RGB in [0, 1]."""
    base_color: tuple[float, float, float] | None = None
    """linear RGB in [0, 1]"""
    texture: str | None = None
    """base-colour image (sRGB); xatlas UVs when the mesh has none"""
    roughness: float | None = Field(None, ge=0, le=1)
    metallic: float | None = Field(None, ge=0, le=1)


class _Named(_Strict):
    """An instance's `name` becomes file names (export-trumans' Object_mesh/<name>.obj, ...) and
    labels: the project's one safe-name rule, at load time (and again where a path is made)."""
    name: str

    @field_validator("name")
    @classmethod
    def _name_is_a_file_name(cls, value):
        return safe_name(value, what="instance name")


class StaticSpec(_Named):
    mesh: str
    """OBJ, PLY, GLB or glTF (Draco too)"""
    # Class of the instance; with `expand`, the default for nodes no entry of `node_classes` matches.
    class_: str = Field("other", alias="class")
    """a semantic class (scenes/classes.py)"""
    transform: Matrix4 | None = None
    """world-from-object 4x4, row-major"""
    expand: bool = False
    """one instance per glTF node (node names kept)"""
    node_classes: dict[str, str] = {}
    """fnmatch pattern on node name -> class"""
    exclude: list[str] = []
    """fnmatch patterns on node names to leave out (e.g. skins)"""
    up: Literal["z", "y"] = "z"
    """the mesh file's up axis; y-up files are converted"""
    material: MaterialSpec | None = None
    """overrides the file's material"""
    face_normals: bool = True
    """flat shading: safe for hard edges on shared vertices"""


class RigidSpec(_Named):
    mesh: str
    """OBJ, PLY, GLB or glTF"""
    class_: str = Field(alias="class")
    """a semantic class"""
    poses: str
    """see scenes/pose_tracks.py for the accepted encodings"""
    up: Literal["z", "y"] = "z"
    material: MaterialSpec | None = None
    face_normals: bool = True


class ArticulatedSpec(_Named):
    urdf: str
    """the URDF file (PartNet-Mobility's mobility.urdf)"""
    class_: str = Field(alias="class")
    """a semantic class"""
    joints: str | None = None
    """npz: one (T,) array per URDF joint name"""
    base_pose: Matrix4 | str | None = None
    """a fixed 4x4, or a pose-track file"""
    scale: float = 1.0
    """PartNet-Mobility is in normalised units, not metres"""
    up: Literal["z", "y"] = "z"


class CharacterSpec(_Strict):
    """A rigged glTF/GLB character the SMPL-X motion drives (scenes/character/): which skin when
    the file has several, an explicit `bones:` map (SMPL-X joint -> bone name) over what its
    joint names say, and the fit of its skeleton to the SMPL-X body's (`none`: its own bone
    lengths)."""
    file: str
    """the rigged glTF/GLB"""
    skin: int | str | None = None
    """which skin (index, or a node it skins) when the file has several"""
    bones: dict[str, str] | None = None
    """SMPL-X joint -> bone name, over what the names say"""
    fit: Literal["skeleton", "none"] = "skeleton"
    """skeleton: joints placed on the SMPL-X body's; none: the rig's own bone lengths"""


class HumanSpec(_Named):
    name: str = "human"
    """the person's instance name"""
    model: str
    """SMPLX_{NEUTRAL,MALE,FEMALE}.npz / .pkl"""
    gender: Literal["neutral", "male", "female"] = "neutral"
    """which model file's gender the motion is for"""
    motion: str
    """AMASS-style npz, hsi-render npz, TRUMANS pkl, or a dataset's file/folder"""
    motion_format: Literal["auto", "amass", "smplx", "trumans", *DATASET_FORMATS] = "auto"
    """the motion file's format; auto detects amass, smplx and trumans"""
    # a dataset's take (scenes/importers/hsi_datasets/): which one in a many-sequence file, the
    # dataset's root (meshes, scans, calibration; default: found from `motion` by its layout),
    # its static scene (CIRCLE's GLB, PROX's scan), whether its objects come along, HOI-M3's rotations
    sequence: str | int | None = None
    """a dataset file's take (OMOMO's index or seq_name)"""
    dataset_root: str | None = None
    """the dataset's root folder (its objects and scenes)"""
    dataset_scene: str | None = None
    """a dataset's scene name or file, where the take does not say"""
    objects: bool = True
    """add the dataset take's objects"""
    rotations: Literal["auto", "as_stored", "transposed"] = "auto"
    """how a dataset stores object rotations (HOI-M3)"""
    template: str | None = None
    """a mesh whose vertices replace the model's v_template (GRAB's vtemp)"""
    frame_start: int = Field(0, ge=0)
    """first frame of the motion file used"""
    use_pca: bool = False
    """hand poses as PCA coefficients"""
    flat_hand_mean: bool = True
    """smplx's flat_hand_mean (AMASS and TRUMANS: true)"""
    model_to_world: Matrix4 | None = None
    """applied after the body model (e.g. y-up -> z-up)"""
    betas: list[float] | None = None
    """SMPL-X shape; overrides the motion file's (e.g. for SMPL+H data)"""
    resample: bool = True
    """a motion file at another fps is resampled to the manifest's"""
    texture: str | None = None
    """albedo image on the model's UV layout (sRGB)"""
    normal_map: str | None = None
    """tangent-space normal map, same layout"""
    roughness_map: str | None = None
    """grey image, same layout"""
    uv: str | None = None
    """OBJ with the UV layout (e.g. SMPL-X's smplx_uv.obj); else the model's vt/ft"""
    character: CharacterSpec | str | None = None  # a str never stays: _character_file makes it a spec
    """a rigged glTF the motion drives; labels stay the SMPL-X body's"""

    @field_validator("character", mode="before")
    @classmethod
    def _character_file(cls, value):
        return {"file": value} if isinstance(value, str) else value  # `character: FILE.glb` for short


class Front3dSceneSpec(_Strict):
    """A 3D-FRONT house as the scene, read unchanged (scenes/importers/front3d.py): the house
    JSON, the 3D-FUTURE-model and 3D-FRONT-texture folders, and the rooms by their instanceid
    (every room when left out)."""
    front3d: str
    """the house JSON"""
    models: str
    """the 3D-FUTURE-model folder"""
    textures: str
    """the 3D-FRONT-texture folder"""
    rooms: list[str] | None = Field(None, min_length=1)
    """room instanceids (every room when left out)"""
    lamp_intensity: float = Field(LAMP_INTENSITY, ge=0, le=1e6)
    """W/sr of each lamp's point light"""


class CameraSpec(_Strict):
    """Which person B.7's planner follows (`follow: NAME`); the others are scene content for
    its visibility. Default: the person whose hand comes nearest a dynamic object, else the
    first listed (scenes/people.py)."""
    follow: str | None = None
    """the name of a listed person"""


class ActionsSpec(_Strict):
    names: list[str]
    """the action names, one per label column"""
    labels: str
    """npy (T, A) multi-hot"""


class LightSpec(_Strict):
    type: Literal["area", "constant", "envmap", "point"]
    """area (a rectangle facing down), constant, envmap or point"""
    center: tuple[float, float, float] | None = None
    """area and point: where (m)"""
    size: tuple[float, float] | None = None
    """area: width, depth (m), facing down"""
    radiance: float | tuple[float, float, float] = 1.0
    """W m^-2 sr^-1 (area, constant)"""
    intensity: float | tuple[float, float, float] = 1.0
    """W sr^-1 (point)"""
    filename: str | None = None
    """envmap"""
    rotation_deg: float = 0.0
    """envmap: about the world's up axis"""


Range = tuple[float, float]


class _Ranges(_Strict):
    @field_validator("*", mode="after")
    @classmethod
    def _low_before_high(cls, value):
        if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value) \
                and value[0] > value[1]:
            raise ValueError(f"range [{value[0]}, {value[1]}] has its low end above its high end")
        return value


class EnvmapVariation(_Ranges):
    """HDR environment maps (.exr/.hdr files or folders of them), one drawn per sequence."""
    files: list[str]
    """.exr/.hdr files or folders"""
    rotation_deg: Range = (0.0, 360.0)
    """about the world's up axis"""
    strength: Range = (1.0, 1.0)
    probability: float = Field(1.0, ge=0, le=1)
    """else the manifest's own lights stay"""


class LightVariation(_Ranges):
    """The manifest's area and point lights (constant ones too)."""
    intensity_scale: Range = (1.0, 1.0)
    kelvin: Range | None = None
    """colour temperature, converted with colour-science"""
    on_probability: float = Field(1.0, ge=0, le=1)


class MaterialVariation(_Ranges):
    """Jitter for the parts of the named classes / instances (none named: every object)."""
    classes: list[str] = []
    instances: list[str] = []
    hue_deg: Range = (0.0, 0.0)
    """CIE LCh(ab) hue shift"""
    chroma_scale: Range = (1.0, 1.0)
    lightness_scale: Range = (1.0, 1.0)
    roughness: Range | None = None
    metallic: Range | None = None
    textures: str | None = None
    """folder of images: a textured part gets one of them"""


class CharacterVariation(_Ranges):
    """A character per sequence, drawn from `files` (rigged glTF/GLB), with its clothing's colours
    jittered in CIE LCh(ab) as scene materials are."""
    files: list[str] = Field(min_length=1)
    """rigged glTFs, one drawn per sequence"""
    fit: Literal["skeleton", "none"] = "skeleton"
    hue_deg: Range = (0.0, 0.0)
    chroma_scale: Range = (1.0, 1.0)
    lightness_scale: Range = (1.0, 1.0)


class PeopleVariation(_Ranges):
    """Extra people drawn per sequence (BEDLAM-style): `count` of them, each with a motion
    drawn from `motions` (files or folders of motion files), a character from `characters`
    (none: the SMPL-X body) and a model from `models` (none: the first person's), placed at a
    floor position and heading where, on every frame, its lowest point is within
    `feet_tolerance_m` of the floor and no vertex is deeper than `max_penetration_m` inside
    the scene or another person; `tries` placements per person before one warning
    (scenes/sequence/placement.py)."""
    count: tuple[int, int] = (1, 1)
    """how many people to draw: [low, high]"""
    motions: str | list[str]
    """motion files or folders of them"""
    motion_format: Literal["auto", "amass", "smplx", "trumans"] = "auto"
    characters: list[str] = []
    """rigged glTFs, one drawn per person (none: the SMPL-X body)"""
    models: list[str] = []
    """body model files (none: the first person's)"""
    feet_tolerance_m: float = Field(0.05, ge=0)
    """the lowest vertex within this of the floor, every frame"""
    max_penetration_m: float = Field(0.02, ge=0)
    """no vertex deeper than this inside the scene or another person"""
    tries: int = Field(200, ge=1, le=100000)
    """placements per person before one warning naming the motion"""
    floor: list[str] = ["floor", "*floor*"]
    """classes or instance names (fnmatch, any case) the feet stand on"""
    up: Literal["auto", "z", "y"] = "auto"
    """the motions' up axis (auto: TRUMANS .pkl y-up, else z-up)"""

    @field_validator("count")
    @classmethod
    def _count(cls, value):
        if not 0 <= value[0] <= value[1] <= MAX_PEOPLE:
            raise ValueError(f"count must be 0 <= low <= high <= {MAX_PEOPLE}, got {list(value)}")
        return value


class SceneVariation(_Strict):
    """A 3D-FRONT room drawn per sequence: a house from `houses` (files or folders of house
    JSONs), then one of its rooms whose instanceid or type matches `rooms` (fnmatch; none
    given: any room with a floor). It replaces the manifest's `scene:`."""
    houses: list[str] = Field(min_length=1)
    """3D-FRONT house JSONs or folders of them"""
    models: str
    """the 3D-FUTURE-model folder"""
    textures: str
    """the 3D-FRONT-texture folder"""
    rooms: list[str] = []
    """fnmatch patterns on room instanceid or type (none: any room with a floor)"""
    lamp_intensity: float = Field(LAMP_INTENSITY, ge=0, le=1e6)


class CameraVariation(_Ranges):
    focal_mm: Range | None = None
    """with sensor_width_mm; or fov_deg (horizontal)"""
    sensor_width_mm: float = Field(36.0, gt=0)
    fov_deg: Range | None = None
    principal_jitter_px: float = Field(0.0, ge=0)
    resolutions: list[tuple[int, int]] = []
    height: Range | None = None
    """B.7 camera height (m), default 1.4"""
    radius: Range | None = None
    """B.7 ring radius (m), default 2.0"""


class MotionBlurSpec(_Strict):
    """A shutter open for `shutter` of the frame interval (0.5 = 180 degrees), centred on the
    frame's instant, sampled at `samples` sub-frame times (odd: one is the instant)."""
    shutter: float = Field(0.5, gt=0, le=1)
    samples: int = Field(7, ge=3, le=63)

    @field_validator("samples")
    @classmethod
    def _odd(cls, value):
        if value % 2 == 0:
            raise ValueError(f"samples must be odd (one sub-frame on the frame's instant), got {value}")
        return value


class DepthOfFieldSpec(_Strict):
    """A thin lens: its aperture by f-number (with the sensor width that gives the focal length
    in metres from K) or radius; focus a planar distance (m), infinity, or hand | body | <instance name>."""
    f_number: float | None = Field(None, ge=0.5, le=1000)
    """f/0.5: faster than any lens made"""
    aperture_radius_m: float | None = Field(None, ge=0, le=1)
    sensor_width_mm: float = Field(36.0, gt=0, le=1000)
    focus: float | str = "hand"

    @field_validator("aperture_radius_m")
    @classmethod
    def _one_aperture(cls, value, info):
        if value is not None and info.data.get("f_number") is not None:
            raise ValueError("give f_number or aperture_radius_m, not both")
        return value


class DistortionSpec(_Strict):
    """OpenCV's lens models and coefficient order (camera/lens.py)."""
    model: Literal["opencv", "fisheye"] = "opencv"
    coeffs: list[float]


class SensorSpec(_Strict):
    """The camera image beside the linear one (render/output/isp.py): electrons = radiance x
    photon_scale x exposure, Poisson shot noise, gain = iso / 100 (DN per electron), Gaussian
    read noise (electrons), white balance, vignetting, tone curve, JPEG."""
    photon_scale: float = Field(4000.0, gt=0)
    """electrons per unit linear radiance at the full exposure"""
    iso: float = Field(100.0, gt=0, le=1e7)
    read_noise: float = Field(2.0, ge=0)
    """electrons RMS"""
    full_well: float = Field(20000.0, gt=0)
    """DN that map to white (1.0) before the tone curve"""
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @field_validator("white_balance")
    @classmethod
    def _gains(cls, value):
        if not all(g > 0 for g in value):
            raise ValueError(f"white_balance gains must be positive, got {list(value)}")
        return value
    vignetting: float = Field(0.0, ge=0, le=1)
    """0: none; 1: the full cos^4 fall-off"""
    tone: Literal["srgb", "filmic"] = "srgb"
    jpeg_quality: int | None = Field(90, ge=1, le=100)
    """None: a PNG"""


class ShakeSpec(_Strict):
    """Hand-held jitter on top of the planned path: RMS rotation (degrees, per axis) and
    translation (cm, per axis), band-limited to band_hz."""
    # bounded: a hand shakes by degrees and centimetres (1e300 reached the SVD as inf)
    rotation_deg: float = Field(0.3, ge=0, le=30)
    translation_cm: float = Field(0.5, ge=0, le=100)
    band_hz: tuple[float, float] = (0.5, 4.0)

    @field_validator("band_hz")
    @classmethod
    def _band(cls, value):
        if not 0 < value[0] < value[1] <= 1000:
            raise ValueError(f"band_hz must be 0 < low < high <= 1000, got {list(value)}")
        return value


class CameraEffectsSpec(_Strict):
    """Real-camera effects, each off unless given (render/pipeline/effects.py)."""
    motion_blur: MotionBlurSpec | None = None
    depth_of_field: DepthOfFieldSpec | None = None
    distortion: DistortionSpec | None = None
    sensor: SensorSpec | None = None
    shake: ShakeSpec | None = None


# A variation's drawn camera-effect value -> (effect, field) it sets (render/pipeline/effects.py)
DRAWN_EFFECT_FIELDS = {"shutter": ("motion_blur", "shutter"), "f_number": ("depth_of_field", "f_number"),
                       "focus_m": ("depth_of_field", "focus"), "iso": ("sensor", "iso"),
                       "read_noise": ("sensor", "read_noise"), "jpeg_quality": ("sensor", "jpeg_quality"),
                       "shake_rotation_deg": ("shake", "rotation_deg"),
                       "shake_translation_cm": ("shake", "translation_cm")}
_EFFECT_SPECS = {"motion_blur": MotionBlurSpec, "depth_of_field": DepthOfFieldSpec, "sensor": SensorSpec,
                 "shake": ShakeSpec}


class EffectsVariation(_Ranges):
    """Ranges drawn per sequence for the camera effects; a drawn effect is switched on (with
    the manifest's other values for it, or the defaults). Both ends of each range must be
    values its effect allows, so no seed draws an invalid one."""
    shutter: Range | None = None
    f_number: Range | None = None
    focus_m: Range | None = None
    k1: Range | None = None
    k2: Range | None = None
    p1: Range | None = None
    p2: Range | None = None
    k3: Range | None = None
    iso: Range | None = None
    read_noise: Range | None = None
    jpeg_quality: Range | None = None
    shake_rotation_deg: Range | None = None
    shake_translation_cm: Range | None = None

    @model_validator(mode="after")
    def _ends_allowed(self):
        for key, (effect, field) in DRAWN_EFFECT_FIELDS.items():
            for value in getattr(self, key) or ():
                drawn = int(round(value)) if field == "jpeg_quality" else value
                try:
                    _EFFECT_SPECS[effect].model_validate({field: drawn})
                except ValidationError as exc:
                    reason = exc.errors()[0]["msg"]
                    raise ValueError(f"{key}: {value:g} is not a value {effect}.{field} takes ({reason})") from None
        return self


class LightingVariation(_Strict):
    envmaps: EnvmapVariation | None = None
    lights: LightVariation | None = None


class VariationSpec(_Strict):
    """Seeded appearance, lighting and camera variation: drawn from (sequence name, --seed)
    only and recorded in meta.json (scenes/sequence/variation.py)."""
    lighting: LightingVariation | None = None
    materials: list[MaterialVariation] = []
    camera: CameraVariation | None = None
    camera_effects: EffectsVariation | None = None
    characters: CharacterVariation | None = None
    people: PeopleVariation | None = None
    scenes: SceneVariation | None = None


class ViewSpec(_Strict):
    """One camera of a multi-view render (outputs under DIR/views/<name>/)."""
    name: str
    """the view's folder name (DIR/views/<name>/)"""
    type: Literal["adaptive", "alternative", "fixed", "stereo"] = "adaptive"
    """adaptive (B.7), alternative, fixed or stereo"""
    rank: int = Field(1, ge=1)
    """alternative: 1 = the planner's next-best distinct path"""
    min_separation_deg: float = Field(45.0, gt=0, le=180)
    camera: str | None = None
    """fixed: a camera.json (one camera, or one per frame)"""
    of: str | None = None
    """stereo: the view it pairs with (its left camera)"""
    baseline: float = Field(0.12, gt=0)
    """stereo: metres along that camera's +x (image right)"""

    @field_validator("name")
    @classmethod
    def _name_is_a_file_name(cls, value):
        return safe_name(value, what="view name")


class SequenceManifest(_Strict):
    format: Literal["hsi-render/sequence-1"] = FORMAT
    """the manifest format and version"""
    name: str
    """the sequence's name: a safe file name (it names output folders)"""
    fps: float = Field(30.0, gt=0)
    """frames per second of every per-frame track (motion files at another rate are resampled)"""
    frames: int = Field(gt=0)
    """the sequence's length: every per-frame array must have exactly this many frames"""
    split: Literal["train", "val", "test", "none"] = "none"
    """the dataset split (import-trumans sets it, TRUMANS B.2); batch --split filters on it"""
    scene_id: int | None = None
    """an optional scene number, kept in the outputs"""
    static: list[StaticSpec] = []
    """meshes that never move (the room, furniture), held once in object space"""
    scene: Front3dSceneSpec | None = None
    """a 3D-FRONT house (its instances after `static`'s)"""
    rigid: list[RigidSpec] = []
    """objects moved by a per-frame 6-D pose track"""
    articulated: list[ArticulatedSpec] = []
    """URDF objects with per-frame joint values"""
    human: HumanSpec | None = None
    """the one-person form of `humans`"""
    humans: list[HumanSpec] = Field([], max_length=MAX_PEOPLE)
    """several people, each an instance (class human)"""
    camera: CameraSpec | None = None
    """which person the B.7 camera follows"""
    actions: ActionsSpec | None = None
    """per-frame action labels"""
    lights: list[LightSpec] = []
    """lights in physical units; none given: a constant environment of radiance 1"""
    variation: VariationSpec | None = None
    """seeded appearance, lighting, camera, people and scene variation (or --variation FILE)"""
    views: list[ViewSpec] = []
    """several cameras from one scene build (or --views FILE)"""
    camera_effects: CameraEffectsSpec | None = None
    """real-camera effects, each off unless given (or --effects FILE)"""

    @model_validator(mode="after")
    def _one_form_of_people(self):
        if self.human is not None and self.humans:
            raise ValueError("give `human` (one person) or `humans` (a list), not both")
        return self

    @property
    def people(self) -> list:
        """The people's specs, in order: `humans`, or `human` as a list of one."""
        return list(self.humans) if self.humans else ([self.human] if self.human is not None else [])

    @field_validator("name")
    @classmethod
    def _name_is_a_file_name(cls, value):
        # The name becomes output folder names (batch: DIR/<name>/): one safe-name rule.

        return safe_name(value, what="sequence name")
