"""Real-camera effects (render/pipeline/effects.py) against independent truth: OpenCV's own
projection, undistortion and calibration; the thin-lens circle of confusion; the blur ramp of a
known velocity; the Poisson-Gaussian noise model; libjpeg's quantisation tables; the shake's
spectrum. Ground truth with each effect on is checked in test_camera_effects_truth.py."""
import io

import numpy as np
import pytest
import trimesh

cv2 = pytest.importorskip("cv2")

from render import FrameRenderer, RenderSettings  # noqa: E402
from scenes.assembler import SceneAssembler  # noqa: E402
from camera.lens import Distortion, ThinLens  # noqa: E402
from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at  # noqa: E402
from scenes.sequence.manifest import load_sequence  # noqa: E402
from scenes.sequence.manifest_schema import CameraEffectsSpec, SensorSpec, ShakeSpec  # noqa: E402
from tests.conftest import write_yaml  # noqa: E402

LENSES = [Distortion("opencv", (-0.28, 0.09, 0.0012, -0.0008)),
          Distortion("opencv", (-0.2, 0.05, 0.001, -0.002, -0.005)),
          Distortion("opencv", (-0.25, 0.07, 0.001, -0.002, -0.004, 0.01, 0.002, 0.0005)),
          Distortion("fisheye", (0.05, -0.01, 0.002, -0.0003))]


def _opencv_project(points, camera):
    rvec, _ = cv2.Rodrigues(camera.world_to_camera[:3, :3])
    tvec = camera.world_to_camera[:3, 3]
    d = camera.distortion
    if d is not None and d.model == "fisheye":
        uv, _ = cv2.fisheye.projectPoints(points[:, None].astype(np.float64), rvec, tvec, camera.K, d.opencv_coeffs)
    else:
        uv, _ = cv2.projectPoints(points.astype(np.float64), rvec, tvec, camera.K,
                                  None if d is None else d.opencv_coeffs)
    return uv.reshape(-1, 2)


def opencv_pixel_rays(camera):
    """Unit world directions through every pixel centre by cv2.undistortPoints (iterated to
    convergence), row-major: the independent pixel -> ray mapping."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel()], 1)[:, None]
    d = camera.distortion
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    if d is None:
        xy = cv2.undistortPoints(pix, camera.K, None)
    elif d.model == "fisheye":
        xy = cv2.fisheye.undistortPoints(pix, camera.K, d.opencv_coeffs, criteria=criteria)
    else:
        xy = cv2.undistortPoints(pix, camera.K, d.opencv_coeffs, criteria=criteria)
    xy = xy.reshape(-1, 2)
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    return camera.center, d_cam @ camera.camera_to_world[:3, :3].T


@pytest.mark.parametrize("lens", LENSES, ids=lambda d: f"{d.model}{len(d.coeffs)}")
def test_projection_and_pixel_rays_are_opencvs(lens):
    K = np.array([[420.0, 0.0, 331.2], [0.0, 420.0, 236.7], [0.0, 0.0, 1.0]])
    cam = PinholeCamera(K, look_at([0.2, -3.0, 1.1], [0.0, 0.0, 1.0]), 640, 480, lens)
    points = np.random.default_rng(1).uniform([-1.2, -0.6, 0.2], [1.2, 0.6, 1.8], (500, 3))
    np.testing.assert_allclose(cam.project(points)[0], _opencv_project(points, cam), atol=1e-6)
    _, rays = opencv_pixel_rays(cam)
    _, mine, _ = cam.pixel_rays()
    assert np.abs(mine - rays).max() < 2e-6  # float32 directions


def test_a_lens_that_folds_inside_the_image_is_refused():
    from render.pipeline.effects import with_lens
    from scenes.errors import InputError

    K = np.array([[420.0, 0.0, 331.2], [0.0, 420.0, 236.7], [0.0, 0.0, 1.0]])
    folding = Distortion("opencv", (-0.3, 0.1, 0.001, -0.002, -0.02))  # r_d peaks at 0.9; the corners need 0.97
    assert folding.unrepresentable_pixel(K, 640, 480) is not None
    assert all(lens.unrepresentable_pixel(K, 640, 480) is None for lens in LENSES)
    effects = CameraEffectsSpec.model_validate({"distortion": {"coeffs": list(folding.coeffs)}})
    with pytest.raises(InputError, match="folds back"):
        with_lens({0: PinholeCamera(K, np.eye(4), 640, 480)}, effects, None)


def test_camera_json_carries_opencvs_names(tmp_path):
    from camera.pinhole import cameras_json, load_cameras

    cam = PinholeCamera(intrinsics_from_fov(64, 48, 60), look_at([0, -2, 1], [0, 0, 1]), 64, 48, LENSES[1],
                        ThinLens(0.01, 1.5))
    import json

    entry = cameras_json({3: cam})["frames"][0]
    assert entry["distortion_model"] == "opencv" and entry["dist_coeffs"] == list(LENSES[1].coeffs)
    (tmp_path / "c.json").write_text(json.dumps(cameras_json({3: cam})))
    back = load_cameras(tmp_path / "c.json")[0][0]
    assert back.distortion == LENSES[1] and back.lens == ThinLens(0.01, 1.5)


# ---- analytic scenes under a constant sky: radiance = albedo x sky, nothing else ------------

def _quad(path, corners):
    trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]], process=False).export(path)
    return path.name


def _flat_lit_scene(tmp_path, statics, rigid=(), frames=1, name="analytic"):
    """statics: [(name, corners (4, 3), grey)]; rigid: [(name, corners, grey, poses (T, 4, 4))]."""
    entries = [{"name": n, "class": "wall", "mesh": _quad(tmp_path / f"{n}.obj", c),
                "material": {"base_color": [g, g, g]}} for n, c, g in statics]
    moving = []
    for n, c, g, poses in rigid:
        np.save(tmp_path / f"{n}.npy", np.asarray(poses))
        moving.append({"name": n, "class": "other", "mesh": _quad(tmp_path / f"{n}.obj", c), "poses": f"{n}.npy",
                       "material": {"base_color": [g, g, g]}})
    path = write_yaml(tmp_path / "s.yaml", {"name": name, "frames": frames, "static": entries, "rigid": moving,
                                            "lights": [{"type": "constant", "radiance": 1.0}]})
    return SceneAssembler(load_sequence(path))


def _rgb(assembler, camera, spp, t=0, effects=None, seed=0, size=None):
    w, h = size or (camera.width, camera.height)
    renderer = FrameRenderer(assembler, RenderSettings(width=w, height=h, spp=spp, passes=("rgb",), denoise="none",
                                                       seed=seed, max_depth=2, progress=False,
                                                       camera_effects=effects))
    rgb, _ = renderer.render(t, camera)
    return rgb.mean(axis=2)


def _wall(x, half=3.0):
    """A square in the plane x = const, facing -x (the camera sits at the origin looking +x)."""
    return np.array([[x, -half, -half], [x, -half, half], [x, half, half], [x, half, -half]], float)


def _edge_scene(tmp_path, depth):
    """A wall at planar depth `depth`, dark where world y < 0 and light where y > 0."""
    dark = np.array([[depth, -3, -3], [depth, -3, 3], [depth, 0, 3], [depth, 0, -3]], float)
    light = np.array([[depth, 0, -3], [depth, 0, 3], [depth, 3, 3], [depth, 3, -3]], float)
    return _flat_lit_scene(tmp_path, [("dark", dark, 0.05), ("light", light, 0.85)])


def _looking_along_x(w, h, fov=40.0):
    """From the origin along +x (image right is world -y, image down world -z)."""
    m = look_at([0, 0, 0], [1, 0, 0])
    return PinholeCamera(intrinsics_from_fov(w, h, fov), m, w, h)


def _column_profile(image):
    p = image[image.shape[0] // 4: 3 * image.shape[0] // 4].mean(axis=0)
    lo, hi = np.median(p[:5]), np.median(p[-5:])
    return (p - lo) / (hi - lo)


def _disk_step(x, radius):
    """Fraction of a uniform disk of `radius` centred at x that lies on x' > 0 (the light side)."""
    s = np.clip(x / radius, -1, 1)
    return 0.5 + (s * np.sqrt(1 - s * s) + np.arcsin(s)) / np.pi


def _fit_disk_blur(profile):
    """(edge position, blur diameter) of a step blurred by a disk and a 1-px box (the pixel)."""
    from scipy.optimize import least_squares

    x = np.arange(len(profile), dtype=float)
    sub = (np.arange(16) + 0.5) / 16 - 0.5

    def model(p):
        edge, radius = p
        return np.mean([_disk_step(x + d - edge, max(radius, 1e-3)) for d in sub], axis=0)

    fit = least_squares(lambda p: model(p) - profile, [len(profile) / 2, 3.0])
    return fit.x[0], 2 * fit.x[1]


@pytest.mark.parametrize("focus", [2.0, 1.0, 4.0, float("inf")])  # at infinity: blurred as focused at 1 m
def test_out_of_focus_edge_blurs_by_the_thin_lens_circle_of_confusion(tmp_path, focus):
    depth, radius, w, h = 2.0, 0.05, 160, 48
    assembler = _edge_scene(tmp_path, depth)
    cam = _looking_along_x(w, h)
    K = cam.K.copy()
    K[0, 2] += 17.3  # a real K's principal point, off the centre: the lens is centred on it
    K[1, 2] -= 4.6
    lens = ThinLens(radius, focus)
    cam = PinholeCamera(K, cam.world_to_camera, w, h, None, lens)
    renderer = FrameRenderer(assembler, RenderSettings(width=w, height=h, spp=256, passes=("rgb", "instance"),
                                                       denoise="none", max_depth=2, progress=False))
    rgb, gt = renderer.render(0, cam)
    profile = _column_profile(rgb.mean(axis=2))
    flipped = profile[0] > profile[-1]
    if flipped:
        profile = profile[::-1]
    expected = lens.blur_diameter_px(depth, cam.K[0, 0])
    edge_gt = np.flatnonzero(np.diff(gt.instance[h // 2].astype(np.int64)))[0] + 0.5  # between these pixels
    if flipped:
        edge_gt = w - 1 - edge_gt
    if focus == depth:  # in focus: one partly covered pixel between dark and light, where the pinhole has it
        partial = np.flatnonzero((profile > 0.03) & (profile < 0.97))
        assert len(partial) <= 1
        assert abs((partial[0] if len(partial) else np.flatnonzero(profile > 0.5)[0] - 0.5) - edge_gt) <= 1.0
        return
    edge, diameter = _fit_disk_blur(profile)
    assert abs(edge - edge_gt) <= 0.5  # blurred about the pinhole's edge
    assert expected > 4
    assert abs(diameter - expected) <= 0.1 * expected, (diameter, expected)


def test_edge_ramp_of_a_moving_plate_is_velocity_times_shutter(tmp_path):
    """A dark plate sliding along world +y at v m/frame in front of a light wall: the blurred
    edge is a pixel-filtered step edge swept uniformly over its travel while the shutter is open
    (the continuous box profile); a fit of that model gives the travel back, to compare with
    v x shutter x f / z. With K = 7 sub-frames at both shutter ends the fit would give 7/6 of
    it (0.8 px too long); at the K slices' midpoints it is the asked travel."""
    from scipy.optimize import least_squares

    w, h, v, z, shutter, samples = 160, 40, 0.06, 2.0, 0.8, 7
    poses = np.stack([np.eye(4)] * 5)
    poses[:, 1, 3] = v * np.arange(5)
    plate = np.array([[z, -0.6, -2.0], [z, -0.6, 2.0], [z, 0.2, 2.0], [z, 0.2, -2.0]], float)
    assembler = _flat_lit_scene(tmp_path, [("wall", _wall(4.0), 0.85)], [("plate", plate, 0.05, poses)], frames=5)
    cam = _looking_along_x(w, h)
    effects = CameraEffectsSpec.model_validate({"motion_blur": {"shutter": shutter, "samples": samples}})
    image = _rgb(assembler, cam, spp=samples * 32, t=2, effects=effects)
    sharp_x = cam.project(np.array([[z, 0.2 + 2 * v, 0.0]]))[0][0, 0]
    window = np.arange(int(sharp_x) - 14, int(sharp_x) + 15)  # the plate's edge at y = 0.2 only
    profile = image[5:-5, window].mean(axis=0)
    profile = (profile - np.median(profile[:4])) / (np.median(profile[-4:]) - np.median(profile[:4]))
    sweep = (np.arange(2000) + 0.5) / 2000 - 0.5  # the edge's positions over the open shutter, uniform

    def model(p):
        edge, travel = p
        centre = window.astype(float)  # pixel x covers [x - 0.5, x + 0.5]
        pos = edge + travel * sweep
        covered = np.clip(centre[:, None] + 0.5 - pos[None], 0.0, 1.0)  # light beyond the edge
        return covered.mean(axis=1)

    fit = least_squares(lambda p: model(p) - profile, [sharp_x, 3.0])
    measured = abs(fit.x[1])
    expected = v * shutter * cam.K[0, 0] / z
    assert expected > 4
    assert abs(fit.x[0] - sharp_x) < 0.3  # centred on the frame's instant
    assert abs(measured - expected) <= 0.3, (measured, expected)


def test_open_shutter_on_a_static_scene_is_the_sharp_frame_within_noise(tmp_path):
    w, h = 96, 64
    assembler = _edge_scene(tmp_path, 2.0)
    cam = _looking_along_x(w, h)
    effects = CameraEffectsSpec.model_validate({"motion_blur": {"shutter": 1.0, "samples": 7}})
    sharp = _rgb(assembler, cam, spp=14, seed=1)
    sharp_again = _rgb(assembler, cam, spp=14, seed=2)
    blurred = _rgb(assembler, cam, spp=14, seed=1, effects=effects)
    noise = np.abs(sharp - sharp_again).mean()
    assert np.abs(blurred - sharp).mean() <= 1.5 * noise
    assert abs(blurred.mean() - sharp.mean()) <= 0.01 * sharp.mean()


def test_spp_split_and_subframe_times():
    from render.pathtrace.motion_blur import split_spp, subframe_offsets, subframe_times
    from scenes.errors import InputError

    assert split_spp(8, 7) == [1, 1, 1, 2, 1, 1, 1] and sum(split_spp(23, 7)) == 23
    assert subframe_offsets(0.5, 7)[3] == 0.0 and subframe_offsets(0.5, 7)[0] == pytest.approx(-0.25 * 6 / 7)
    assert subframe_offsets(0.6, 3) == pytest.approx([-0.2, 0.0, 0.2])  # midpoints of three 0.2-frame slices
    assert subframe_times(0, 0.6, 3, 10) == pytest.approx([0.0, 0.0, 0.2])
    with pytest.raises(InputError, match="at least 7 spp"):
        split_spp(4, 7)


def test_subframe_pose_follows_a_hinge_arc():
    """Screw interpolation of a link turning about a hinge keeps its points on the arc (a
    vertex lerp would cut the chord)."""
    from scipy.spatial.transform import Rotation

    from scenes.subframe import screw_interpolate

    pivot = np.array([0.3, -0.2, 0.5])

    def about_hinge(angle):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_rotvec([0, 0, angle]).as_matrix()
        m[:3, 3] = pivot - m[:3, :3] @ pivot
        return m

    mid = screw_interpolate(about_hinge(0.0), about_hinge(1.2), 0.5)
    np.testing.assert_allclose(mid, about_hinge(0.6), atol=1e-12)


# ---- sensor + ISP ----------------------------------------------------------------------

def test_grey_card_noise_fits_the_poisson_gaussian_model():
    """A flat grey card in 24 exposure steps: per step, the raw DN's variance against its mean
    is a line of slope gain and intercept (gain x read noise)^2."""
    from render.output.isp import raw_dn

    spec = SensorSpec(photon_scale=3000.0, iso=400.0, read_noise=6.0)
    levels = np.geomspace(0.002, 1.0, 24)
    card = np.repeat(levels[:, None, None], 40_000, axis=1)[..., None].repeat(3, axis=2).reshape(24, 40_000, 3)
    dn = raw_dn(card, spec, seed=11)
    means, variances = dn.mean(axis=(1, 2)), dn.var(axis=(1, 2))
    slope, intercept = np.polyfit(means, variances, 1)
    gain = spec.iso / 100
    assert abs(slope - gain) <= 0.05 * gain
    assert abs(intercept - (gain * spec.read_noise) ** 2) <= 0.05 * (gain * spec.read_noise) ** 2


def _libjpeg_luma_table(quality):
    base = np.array([16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
                     14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
                     92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99])
    scale = 5000 // quality if quality < 50 else 200 - 2 * quality  # libjpeg's integer arithmetic
    return np.clip((base * scale + 50) // 100, 1, 255)


@pytest.mark.parametrize("quality", [35, 75, 95])
def test_jpeg_decodes_at_the_asked_quality(quality):
    from PIL import Image

    from render.output.isp import camera_image, encode

    image = camera_image(np.full((48, 64, 3), 0.3, np.float32), SensorSpec(jpeg_quality=quality), seed=3)
    decoded = Image.open(io.BytesIO(encode(image, quality)))
    assert decoded.format == "JPEG" and decoded.size == (64, 48)
    luma = np.array(decoded.quantization[0])
    zigzag_free = np.sort(luma) == np.sort(_libjpeg_luma_table(quality))  # PIL lists the table in zig-zag order
    assert zigzag_free.all()


def test_vignetting_is_cos4_and_the_tone_curve_is_srgb():
    from render.output.isp import tone, vignetting

    cam = PinholeCamera(intrinsics_from_fov(64, 48, 90), np.eye(4), 64, 48)
    falloff = vignetting(cam, 1.0)
    cos = cam.camera_directions()[:, 2].reshape(48, 64)
    np.testing.assert_allclose(falloff, cos.astype(np.float64) ** 4, rtol=1e-6)
    assert falloff[24, 32] > 0.99 and falloff[0, 0] < 0.35
    import colour

    x = np.linspace(0, 1, 1000)
    expected = np.round(colour.cctf_encoding(x, function="sRGB") * 255)
    assert np.abs(tone(x, "srgb").astype(int) - expected).max() <= 1


# ---- hand-held shake --------------------------------------------------------------------

def test_shake_spectrum_lies_in_its_band_and_its_rms_is_the_amplitude():
    from camera.shake import Shake

    fps, frames = 30.0, 900
    spec = ShakeSpec(rotation_deg=0.4, translation_cm=0.8, band_hz=(1.0, 3.0))
    rot, trans = Shake(spec, fps, frames, seed=5, name="seq:main").offsets(np.arange(frames))
    freqs = np.fft.rfftfreq(frames, 1 / fps)
    window = np.hanning(frames)
    for axis in range(3):
        for signal, amplitude in ((np.degrees(rot[:, axis]), 0.4), (trans[:, axis] * 100, 0.8)):
            assert abs(np.sqrt(np.mean(signal ** 2)) - amplitude) <= 0.1 * amplitude
            power = np.abs(np.fft.rfft(signal * window)) ** 2
            in_band = (freqs >= 1.0 - 3 * fps / frames) & (freqs <= 3.0 + 3 * fps / frames)
            assert power[in_band].sum() >= 0.98 * power.sum()


# ---- where effects come from: the manifest, --effects, flags, a variation's draw ----------

def _demo_copy(demo_manifest, tmp_path, **extra):
    import shutil

    import yaml

    folder = tmp_path / "sequence"
    shutil.copytree(demo_manifest.parent, folder)
    data = yaml.safe_load((folder / demo_manifest.name).read_text())
    data.update(extra)
    return write_yaml(folder / demo_manifest.name, data)


def test_a_variation_draws_the_effects_and_every_record_says_so(demo_manifest, tmp_path):
    import json

    from render import render_sequence

    ranges = {"shutter": [0.3, 0.6], "f_number": [1.4, 4.0], "k1": [-0.2, -0.1], "iso": [200, 800],
              "shake_rotation_deg": [0.2, 0.4]}
    manifest = _demo_copy(demo_manifest, tmp_path, variation={"camera_effects": ranges},
                          camera_effects={"depth_of_field": {"focus": "body"}})
    draws = []
    for run, seed in (("a", 1), ("b", 1), ("c", 2)):
        out = tmp_path / run
        meta = render_sequence(manifest, out, RenderSettings(width=32, height=24, passes=("depth",), seed=seed,
                                                             progress=False, video=False), frames=range(2),
                               annotate=False)
        drawn = meta["variation_drawn"]["camera_effects"]
        draws.append(drawn)
        for key, (lo, hi) in ranges.items():
            assert lo <= drawn[key] <= hi
        effects = meta["camera_effects"]
        assert effects["motion_blur"]["shutter"] == drawn["shutter"]
        assert effects["depth_of_field"] == {**effects["depth_of_field"], "f_number": drawn["f_number"], "focus": "body"}
        assert effects["distortion"]["coeffs"][0] == drawn["k1"] and effects["sensor"]["iso"] == drawn["iso"]
        camera = json.loads((out / "camera.json").read_text())
        assert camera["camera_effects"]["shake"]["rotation_deg"] == drawn["shake_rotation_deg"]
        assert camera["frames"][0]["dist_coeffs"][0] == drawn["k1"] and camera["frames"][0]["focus_distance_m"] > 0
    assert draws[0] == draws[1] and draws[0] != draws[2]


def test_flags_set_effects_over_the_manifest(demo_manifest, tmp_path):
    import json

    from render.cli import main
    from render.pipeline.effects import PELVIS

    manifest = _demo_copy(demo_manifest, tmp_path, camera_effects={"depth_of_field": {"f_number": 8.0,
                                                                                      "focus": 3.0}})
    out = tmp_path / "out"
    assert main(["render", str(manifest), "--out", str(out), "--res", "32x24", "--passes", "depth", "--frames", "0:2",
                 "--distortion", "fisheye:0.05,0,0,0", "--focus", "body", "--quiet"]) == 0
    camera = json.loads((out / "camera.json").read_text())
    assert camera["camera_effects"]["depth_of_field"]["f_number"] == 8.0  # kept from the manifest
    cams = {c["frame"]: c for c in camera["frames"]}
    assembler = SceneAssembler(load_sequence(manifest))
    pelvis = assembler.body_joints([1])[0][PELVIS].astype(np.float64)
    w2c = np.array(cams[1]["world_to_camera"])
    assert cams[1]["distortion_model"] == "fisheye" and cams[1]["dist_coeffs"] == [0.05, 0, 0, 0]
    assert abs(cams[1]["focus_distance_m"] - (w2c[2, :3] @ pelvis + w2c[2, 3])) < 1e-6
    focal_m = cams[1]["K"][0][0] * 0.036 / 32
    assert abs(cams[1]["aperture_radius_m"] - focal_m / 16) < 1e-12


def test_the_lens_sensor_without_a_lens_is_mitsubas_perspective_sensor(tmp_path):
    """Same K (off-centre principal point), same pose: the Python sensor's rays through any film
    position are the perspective sensor's, and both report the same camera transform."""
    import dataclasses

    import drjit as dr

    from render.pathtrace.scene import MitsubaScene

    assembler = _edge_scene(tmp_path, 2.0)
    K = intrinsics_from_fov(96, 64, 55)
    K[0, 2] += 6.2
    K[1, 2] -= 3.1
    pinhole = PinholeCamera(K, look_at([0.1, 0.2, 0.3], [2.0, -0.4, 0.1]), 96, 64)
    lensed = dataclasses.replace(pinhole, lens=ThinLens(0.0, 1.0))
    scenes = [MitsubaScene(assembler, width=96, height=64, camera=c) for c in (pinhole, lensed)]
    rays = []
    for scene, cam in zip(scenes, (pinhole, lensed)):
        scene.set_frame(assembler.frame(0), cam)
        mi = scene.mi
        rng = np.random.default_rng(0)
        pos = mi.Point2f(*(mi.Float(rng.uniform(0, 1, 200).astype(np.float32)) for _ in range(2)))
        ray, _ = scene.sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        dr.eval(ray.d)
        rays.append(np.asarray(ray.d))
        rays.append(np.asarray(scene.world_to_sensor().matrix, np.float64).reshape(-1)[:16])
    assert scenes[1].lens and not scenes[0].lens
    np.testing.assert_allclose(rays[2], rays[0], atol=2e-6)
    np.testing.assert_allclose(rays[3], rays[1], atol=1e-5)


def test_an_effects_file_goes_over_the_manifest_and_names_its_bad_fields(tmp_path):
    from render.pipeline.effects import resolve
    from scenes.errors import InputError

    manifest = CameraEffectsSpec.model_validate({"motion_blur": {"shutter": 0.3}, "sensor": {"iso": 200}})
    good = write_yaml(tmp_path / "fx.yaml", {"camera_effects": {"motion_blur": {"samples": 9}}})
    flags = CameraEffectsSpec.model_validate({"sensor": {"iso": 1600}})
    effects = resolve(manifest, good, flags, {"camera_effects": {"k1": -0.1}})
    assert (effects.motion_blur.shutter, effects.motion_blur.samples) == (0.3, 9)  # file over manifest, field by field
    assert effects.sensor.iso == 1600 and effects.distortion.coeffs[0] == -0.1  # flags, then the draw
    bad = write_yaml(tmp_path / "bad.yaml", {"camera_effects": {"motion_blur": {"samples": 4}}})
    with pytest.raises(InputError) as err:
        resolve(None, bad)
    assert "bad.yaml" in str(err.value) and "camera_effects.motion_blur.samples" in str(err.value)
    assert resolve(None) is None
    radius = CameraEffectsSpec.model_validate({"depth_of_field": {"aperture_radius_m": 0.01}})
    over = resolve(CameraEffectsSpec.model_validate({"depth_of_field": {"f_number": 2.0, "focus": 3.0}}), None, radius)
    assert over.depth_of_field.f_number is None and over.depth_of_field.aperture_radius_m == 0.01
    assert over.depth_of_field.focus == 3.0


def test_a_pinhole_with_fx_not_fy_and_skew_renders_rgb_through_the_lens_sensor(tmp_path):
    """Mitsuba's perspective sensor takes only square pixels without skew; such a K (as a
    calibration gives) renders through the lens sensor, and its RGB agrees with the pixel-centre
    ground truth: every pixel away from the edge has the grey of the wall the instance channel
    names (before: refused for RGB)."""
    from scipy.ndimage import binary_erosion

    assembler = _edge_scene(tmp_path, 2.0)
    K = intrinsics_from_fov(64, 48, 50)
    K[1, 1] *= 1.15
    K[0, 1] = 4.0
    camera = PinholeCamera(K, look_at([0, 0, 0], [1, 0.05, 0.02]), 64, 48)
    renderer = FrameRenderer(assembler, RenderSettings(width=64, height=48, spp=16, passes=("rgb", "instance"),
                                                       denoise="none", max_depth=2, progress=False))
    rgb, gt = renderer.render(0, camera)
    assert renderer.rgb_scene.lens
    grey = rgb.mean(axis=2)
    dark, light = (assembler.instance(n).id for n in ("dark", "light"))
    for iid, lo, hi in ((dark, 0.0, 0.25), (light, 0.6, 1.5)):
        core = binary_erosion(gt.instance == iid, iterations=1)
        assert core.sum() > 200
        assert ((grey[core] > lo) & (grey[core] < hi)).all(), iid
