"""Ground truth with each camera effect on, against independent truth: OpenCV's calibration of a
rendered checkerboard, OpenCV-undistorted rays cast by trimesh (demo and the real Draco TRUMANS
kitchen), cv2.projectPoints of the joints, and the effect-free render's own bits where an
effect must leave the ground truth alone."""
import json

import numpy as np
import pytest
import trimesh

cv2 = pytest.importorskip("cv2")

from render import FrameRenderer, RenderSettings, read_exr, render_sequence  # noqa: E402
from scenes.assembler import SceneAssembler  # noqa: E402
from camera.lens import Distortion  # noqa: E402
from camera.pinhole import PinholeCamera, intrinsics_from_fov, load_cameras, look_at  # noqa: E402
from scenes.sequence.manifest import load_sequence  # noqa: E402
from scenes.sequence.manifest_schema import CameraEffectsSpec  # noqa: E402
from tests.conftest import FIXTURES, needs, write_yaml  # noqa: E402
from tests.test_camera_effects import _opencv_project, opencv_pixel_rays  # noqa: E402

W, H = 64, 48
FRAMES = (10, 13)  # rendered; frame 11 is checked
BASELINE_FRAMES = (9, 14)  # its camera.json gives the effect renders their cameras, neighbours included
EFFECTS = {
    "motion_blur": {"motion_blur": {"shutter": 0.5, "samples": 7}},
    "depth_of_field": {"depth_of_field": {"f_number": 1.4, "focus": "hand"}},
    "distortion": {"distortion": {"model": "opencv", "coeffs": [-0.25, 0.06, 0.001, -0.001, 0.0]}},
    "sensor": {"sensor": {"iso": 800, "jpeg_quality": 80, "vignetting": 0.5}},
    "shake": {"shake": {"rotation_deg": 0.8, "translation_cm": 2.0}},
}
CAMERA_FREE = ("motion_blur", "depth_of_field", "sensor")  # the ground truth must not change at all


def _settings(effects=None, passes=("rgb", "depth", "instance", "flow")):
    return RenderSettings(width=W, height=H, spp=7, passes=passes, progress=False, video=False,
                          camera_effects=None if effects is None else CameraEffectsSpec.model_validate(effects))


@pytest.fixture(scope="module")
def baseline(demo_manifest, tmp_path_factory):
    out = tmp_path_factory.mktemp("no_effects")
    render_sequence(demo_manifest, out, _settings(), frames=range(*BASELINE_FRAMES))
    return out


def _world_mesh(assembler, t):
    """The frame's geometry as one trimesh, with each face's instance id."""
    meshes, ids = [], []
    for inst, part, vertices in assembler.world_parts(t):
        meshes.append(trimesh.Trimesh(vertices, part.faces, process=False))
        ids.append(np.full(len(part.faces), inst.id))
    if assembler.sequence.human is not None:
        meshes.append(trimesh.Trimesh(assembler.body(t).vertices, assembler.body_model.faces, process=False))
        ids.append(np.full(len(assembler.body_model.faces), assembler.sequence.human.id))
    return trimesh.util.concatenate(meshes), np.concatenate(ids)


def _independent_cast(assembler, t, camera, embree=False, stride=1):
    """(flat pixel indices, their instance ids, their planar depth) through cv2.undistortPoints
    rays, cast by trimesh (pure numpy, or its Embree binding for big scenes), every stride-th pixel."""
    mesh, face_ids = _world_mesh(assembler, t)
    origin, dirs = opencv_pixel_rays(camera)
    pixels = np.arange(0, len(dirs), stride)
    dirs = dirs[pixels]
    caster = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh) if embree else \
        trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    tri, ray, loc = caster.intersects_id(np.repeat(origin[None], len(dirs), 0), dirs, multiple_hits=False,
                                         return_locations=True)
    ids = np.zeros(len(dirs), np.int64)
    depth = np.full(len(dirs), np.inf)
    ids[ray] = face_ids[tri]
    depth[ray] = (loc - origin) @ camera.world_to_camera[2, :3]
    return pixels, ids, depth


def _camera(out, t):
    cams, frames = load_cameras(out / "camera.json")
    return dict(zip(frames, cams))[t]


@pytest.mark.no_fixtures
@pytest.mark.parametrize("effect", list(EFFECTS))
def test_ground_truth_is_exact_with_each_effect_on(effect, demo_manifest, demo_assembler, baseline, tmp_path):
    out = tmp_path / effect
    meta = render_sequence(demo_manifest, out, _settings(EFFECTS[effect]), frames=range(*FRAMES),
                           camera_file=baseline / "camera.json")
    assert effect in meta["camera_effects"]
    t = 11
    camera = _camera(out, t)
    gt = read_exr(out / "exr" / f"{t:06d}.exr")
    pixels, ids, depth = _independent_cast(demo_assembler, t, camera, stride=9)
    instance = gt["instance"].astype(np.int64).ravel()[pixels]
    agree = instance == ids
    assert agree.mean() > 0.99  # the rest: pixel centres within float32 of an edge
    hit = agree & np.isfinite(depth)
    np.testing.assert_allclose(gt["depth.Z"].ravel()[pixels][hit], depth[hit], rtol=2e-4)
    if effect in CAMERA_FREE:  # sharp pinhole ground truth at the frame's instant: the same bits
        before = read_exr(baseline / "exr" / f"{t:06d}.exr")
        for channel in ("depth.Z", "instance", "flow_fw.X", "flow_fw.Y", "flow_bw_valid"):
            np.testing.assert_array_equal(gt[channel], before[channel], err_msg=channel)
        assert _camera(out, t).world_to_camera.tolist() == _camera(baseline, t).world_to_camera.tolist()
    if effect == "sensor":
        from PIL import Image

        jpeg = Image.open(out / "camera" / f"{t:06d}.jpg")
        assert jpeg.format == "JPEG" and jpeg.size == (W, H)
        rgb = np.asarray(Image.open(out / "rgb" / f"{t:06d}.png"), float)
        assert abs(np.asarray(jpeg, float).mean() - rgb.mean()) < 0.25 * rgb.mean()  # same exposure, noisier
    if effect == "distortion":
        _check_distorted_annotations(out, demo_assembler, camera, t, gt)


def _check_distorted_annotations(out, assembler, camera, t, gt):
    """Keypoints are cv2.projectPoints of the joints; flow of static pixels lands where
    OpenCV projects their 3-D point into the next frame's camera."""
    kp = np.load(out / "annotations" / "keypoints.npz")
    row = int(np.flatnonzero(kp["frames"] == t)[0])
    joints = assembler.body_joints([t])[0].astype(np.float64)
    np.testing.assert_allclose(kp["joints_2d"][row], _opencv_project(joints, camera), atol=1e-3)
    nxt = _camera(out, t + 1)
    depth = gt["depth.Z"]
    static = np.isin(gt["instance"], [i.id for i in assembler.instances if not i.dynamic]) & np.isfinite(depth)
    origin, dirs = opencv_pixel_rays(camera)
    cos_z = dirs @ camera.world_to_camera[2, :3]
    points = origin + dirs * (depth.ravel() / cos_z)[:, None]
    expected = _opencv_project(points[static.ravel()], nxt)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    flow = np.stack([gt["flow_fw.X"], gt["flow_fw.Y"]], -1)
    assert static.sum() > 1000
    np.testing.assert_allclose(flow[static], expected - np.stack([u[static], v[static]], 1), atol=2e-2)
    from render.export.hmr import export_hmr
    from scenes.errors import InputError

    with pytest.raises(InputError, match="distortion"):
        export_hmr(out, out.parent / "hmr")


@pytest.mark.no_fixtures
def test_shaken_cameras_are_the_planned_path_jittered_by_the_asked_amount(demo_manifest, tmp_path):
    """camera.json holds the shaken path: against the unshaken one, the per-axis RMS rotation
    and translation are the asked amplitudes (within 10 %), and nothing else changed."""
    from scipy.spatial.transform import Rotation

    runs = {}
    for name, effects in (("still", None), ("shaken", {"shake": {"rotation_deg": 0.5, "translation_cm": 1.5}})):
        render_sequence(demo_manifest, tmp_path / name, RenderSettings(
            width=32, height=24, passes=("depth",), progress=False, video=False,
            camera_effects=None if effects is None else CameraEffectsSpec.model_validate(effects)), annotate=False)
        runs[name] = {c["frame"]: np.array(c["world_to_camera"]) for c in
                      json.loads((tmp_path / name / "camera.json").read_text())["frames"]}
    jitter = [runs["still"][t] @ np.linalg.inv(runs["shaken"][t]) for t in sorted(runs["still"])]
    angles = np.degrees(Rotation.from_matrix([j[:3, :3] for j in jitter]).as_rotvec())
    shifts = np.array([j[:3, 3] for j in jitter]) * 100
    np.testing.assert_allclose(np.sqrt(np.mean(angles ** 2, axis=0)), 0.5, rtol=0.1)
    # the translation in camera axes: R_jitter t (the rotation about the centre adds no shift)
    assert np.all(np.abs(np.sqrt(np.mean(shifts ** 2, axis=0)) - 1.5) <= 0.15 + 0.05)


# ---- a rendered checkerboard, calibrated by OpenCV ---------------------------------------

BOARD_INNER, SQUARE = (8, 6), 0.04


def _board_scene(tmp_path):
    """A checkerboard (BOARD_INNER inner corners, SQUARE metres) in the world's z = 0 plane
    with a white margin, under a constant sky."""
    cols, rows = BOARD_INNER[0] + 1, BOARD_INNER[1] + 1
    quads = {"dark": [], "light": []}
    for i in range(-1, cols + 1):
        for j in range(-1, rows + 1):
            margin = i < 0 or j < 0 or i >= cols or j >= rows
            colour = "light" if margin or (i + j) % 2 else "dark"
            x0, y0 = i * SQUARE, j * SQUARE
            quads[colour].append([[x0, y0, 0], [x0 + SQUARE, y0, 0], [x0 + SQUARE, y0 + SQUARE, 0],
                                  [x0, y0 + SQUARE, 0]])
    statics = []
    for name, grey in (("dark", 0.03), ("light", 0.9)):
        v = np.array(quads[name], float).reshape(-1, 3)
        f = np.concatenate([[[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]] for k in range(len(quads[name]))])
        trimesh.Trimesh(v, f, process=False).export(tmp_path / f"{name}.obj")
        statics.append({"name": name, "class": "other", "mesh": f"{name}.obj", "material": {"base_color": [grey] * 3}})
    path = write_yaml(tmp_path / "board.yaml", {"name": "board", "frames": 1, "static": statics,
                                                "lights": [{"type": "constant", "radiance": 1.0}]})
    return SceneAssembler(load_sequence(path))


@pytest.mark.no_fixtures
def test_checkerboard_calibration_recovers_the_lens(tmp_path):
    """Rendered views (>= 10) of a checkerboard through a distorted lens: OpenCV's corner finder and
    calibrateCamera give back K within 0.5 px, k1 and k2 within 5 %, at RMS <= 0.2 px."""
    from render.output.writers import encode_srgb8

    w, h = 640, 480
    K = np.array([[480.0, 0.0, 322.4], [0.0, 480.0, 236.8], [0.0, 0.0, 1.0]])
    lens = Distortion("opencv", (-0.3, 0.11, 0.0, 0.0, 0.0))
    assembler = _board_scene(tmp_path)
    centre = np.array([BOARD_INNER[0] + 1, BOARD_INNER[1] + 1, 0.0]) * SQUARE / 2
    renderer = FrameRenderer(assembler, RenderSettings(width=w, height=h, spp=16, passes=("rgb",), denoise="none",
                                                       max_depth=2, progress=False))
    rng = np.random.default_rng(4)
    object_points, image_points = [], []
    grid = np.zeros((BOARD_INNER[0] * BOARD_INNER[1], 3), np.float32)
    grid[:, :2] = (np.mgrid[0:BOARD_INNER[0], 0:BOARD_INNER[1]].T.reshape(-1, 2) + 1) * SQUARE
    for k in range(16):
        # around the board, tilted up to ~35 degrees, close enough that it reaches the image's
        # corners (where k2 shows) in some views; views where it leaves the image are skipped
        azimuth, tilt, dist = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 0.6), rng.uniform(0.32, 0.42)
        eye = centre + dist * np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        aim = centre + rng.uniform(-0.05, 0.05, 3) * [1, 1, 0]
        camera = PinholeCamera(K, look_at(eye, aim, up=(np.cos(azimuth + 1.0), np.sin(azimuth + 1.0), 0.0)), w, h, lens)
        rgb, _ = renderer.render(0, camera)
        grey = encode_srgb8(rgb).mean(axis=2).astype(np.uint8)
        found, corners = cv2.findChessboardCorners(grey, BOARD_INNER)
        if not found:
            continue
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
        object_points.append(grid)
        image_points.append(corners)
    assert len(image_points) >= 10, f"the board was found in {len(image_points)} views"
    rms, K_fit, dist, _, _ = cv2.calibrateCamera(object_points, image_points, (w, h), None, None,
                                                 flags=cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    assert rms <= 0.2, rms
    np.testing.assert_allclose(K_fit[[0, 1, 0, 1], [0, 1, 2, 2]], K[[0, 1, 0, 1], [0, 1, 2, 2]], atol=0.5)
    np.testing.assert_allclose(dist.ravel()[:2], lens.coeffs[:2], rtol=0.05)


# ---- a real scene: the Draco-compressed TRUMANS kitchen ----------------------------------

@needs(FIXTURES / "trumans" / "test.glb")
@pytest.mark.parametrize("lens", [Distortion("opencv", (-0.22, 0.05, 0.002, -0.001, -0.004)),
                                  Distortion("fisheye", (0.08, -0.02, 0.004, -0.001))], ids=lambda d: d.model)
def test_distorted_ids_in_the_trumans_kitchen_equal_an_opencv_ray_cast(tmp_path, lens):
    from render import cast_ground_truth

    path = write_yaml(tmp_path / "kitchen.yaml", {"name": "kitchen", "frames": 1, "static": [
        {"name": "scene", "class": "other", "mesh": str(FIXTURES / "trumans" / "test.glb"), "expand": True,
         "exclude": ["CC_Base_Body"]}]})
    assembler = SceneAssembler(load_sequence(path))
    pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
    centre = (pts.min(0) + pts.max(0)) / 2
    w, h = 96, 72
    camera = PinholeCamera(intrinsics_from_fov(w, h, 100), look_at(centre + [0, 0, 0.2], pts.min(0) * [1, 1, 0]),
                           w, h, lens)
    rays = assembler.ray_scenes()
    rays.set_frame(0)
    gt = cast_ground_truth(rays, camera)
    pixels, ids, depth = _independent_cast(assembler, 0, camera, embree=True)
    agree = gt.instance.astype(np.int64).ravel() == ids
    assert len(np.unique(ids[ids > 0])) >= 3 and agree.mean() > 0.995
    hit = agree & np.isfinite(depth)
    np.testing.assert_allclose(gt.depth.ravel()[hit], depth[hit], rtol=2e-4)
    pinhole = PinholeCamera(camera.K, camera.world_to_camera, w, h)
    assert (cast_ground_truth(rays, pinhole).instance != gt.instance).mean() > 0.05  # the lens does matter


@pytest.mark.no_fixtures
def test_a_stereo_pair_shares_its_shutter_lens_and_shake(demo_manifest, demo_assembler, tmp_path):
    """Multi-view with every camera effect: the right camera of a stereo pair is its shaken left
    camera moved by the baseline, with the same lens model; both views' ground truth matches an
    independent cast; the denoiser keeps the emitters in the blurred image (meta.json says so)."""
    from tests.test_camera_effects import _demo_copy

    manifest = _demo_copy(demo_manifest, tmp_path, views=[{"name": "left"},
                                                         {"name": "right", "type": "stereo", "of": "left",
                                                          "baseline": 0.12}])
    effects = {**EFFECTS["motion_blur"], **EFFECTS["distortion"], **EFFECTS["shake"],
               "depth_of_field": {"f_number": 2.0, "focus": 2.5}}
    out = tmp_path / "out"
    meta = render_sequence(manifest, out, _settings(effects, passes=("rgb", "depth", "instance")), frames=[11],
                           annotate=False)
    assert "in the denoised image" in meta["denoise"]["emitters"]
    left, right = _camera(out / "views" / "left", 11), _camera(out / "views" / "right", 11)
    assert left.distortion == right.distortion is not None and left.lens == right.lens
    np.testing.assert_array_equal(right.world_to_camera[:3, :3], left.world_to_camera[:3, :3])
    np.testing.assert_allclose(right.world_to_camera[:3, 3], left.world_to_camera[:3, 3] - [0.12, 0, 0], atol=1e-12)
    for view, camera in (("left", left), ("right", right)):
        gt = read_exr(out / "views" / view / "exr" / "000011.exr")
        pixels, ids, _ = _independent_cast(demo_assembler, 11, camera, stride=9)
        assert (gt["instance"].astype(np.int64).ravel()[pixels] == ids).mean() > 0.99
        assert np.isfinite(gt["R"]).all() and gt["R"].mean() > 0
