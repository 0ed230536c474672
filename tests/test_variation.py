"""Dataset diversity (#14): seeded variation, body texture, environment maps, UV orientation."""
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from render import FrameRenderer, RenderSettings, render_sequence
from render import read_exr
from scenes.assembler import SceneAssembler
from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
from scenes.sequence.manifest import load_sequence
from tests.conftest import write_yaml

W, H = 64, 48
VARIATION = {
    "camera": {"focal_mm": [18, 35], "principal_jitter_px": 2.0, "height": [1.2, 1.6], "radius": [1.6, 2.4],
               "resolutions": [[64, 48], [80, 60]]},
    "lighting": {"envmaps": {"files": ["assets/sky.exr"], "rotation_deg": [0, 360], "strength": [0.5, 2.0]},
                 "lights": {"intensity_scale": [0.5, 1.5], "kelvin": [2700, 6500], "on_probability": 0.8}},
    "materials": [{"classes": ["table", "sofa"], "hue_deg": [-30, 30], "chroma_scale": [0.7, 1.3],
                   "lightness_scale": [0.8, 1.2], "roughness": [0.3, 0.9]}],
}


@pytest.fixture(scope="module")
def varied_manifest(demo_manifest, tmp_path_factory):
    data = yaml.safe_load(demo_manifest.read_text())
    data["variation"] = VARIATION
    path = demo_manifest.parent / "varied.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _render(manifest, out, seed):
    settings = RenderSettings(width=W, height=H, spp=1, seed=seed, progress=False, video=False,
                              passes=("depth", "normal", "instance", "albedo"))
    meta = render_sequence(manifest, out, settings, frames=[12], annotate=False)
    return meta, read_exr(out / "exr" / "000012.exr")


def test_same_seed_same_draw_and_ground_truth_other_seed_differs(varied_manifest, tmp_path):
    meta_a, exr_a = _render(varied_manifest, tmp_path / "a", 1)
    meta_b, exr_b = _render(varied_manifest, tmp_path / "b", 1)
    meta_c, _ = _render(varied_manifest, tmp_path / "c", 2)
    assert meta_a["variation_drawn"] == meta_b["variation_drawn"]
    for name in ("depth.Z", "normal.X", "instance", "albedo.R"):
        np.testing.assert_array_equal(exr_a[name], exr_b[name], err_msg=name)
    assert meta_c["variation_drawn"] != meta_a["variation_drawn"]
    assert json.loads((tmp_path / "a" / "meta.json").read_text())["variation_drawn"] == meta_a["variation_drawn"]
    for drawn in (meta_a["variation_drawn"], meta_c["variation_drawn"]):
        cam = drawn["camera"]
        assert 18 <= cam["focal_mm"] <= 35 and 1.2 <= cam["height_m"] <= 1.6 and 1.6 <= cam["radius_m"] <= 2.4
        assert np.allclose(cam["fov_x_deg"], np.degrees(2 * np.arctan(36 / (2 * cam["focal_mm"]))))
        assert all(abs(v) <= 2.0 for v in cam["principal_offset_px"]) and cam["resolution"] in ([64, 48], [80, 60])
        env = drawn["lighting"]["envmap"]
        assert 0 <= env["rotation_deg"] <= 360 and 0.5 <= env["strength"] <= 2.0
        for light in drawn["lighting"]["lights"]:
            assert 0.5 <= light["scale"] <= 1.5 and 2700 <= light["kelvin"] <= 6500
        for entry in drawn["materials"].values():
            assert -30 <= entry["hue_deg"] <= 30 and 0.3 <= entry["roughness"] <= 0.9
        assert set(drawn["materials"]) == {"table", "sofa"}
    # the drawn camera is what was rendered: resolution and principal point in camera.json
    cams = json.loads((tmp_path / "a" / "camera.json").read_text())
    assert [cams["width"], cams["height"]] == meta_a["variation_drawn"]["camera"]["resolution"]
    K = np.array(cams["frames"][0]["K"])
    dx, dy = meta_a["variation_drawn"]["camera"]["principal_offset_px"]
    np.testing.assert_allclose(K[:2, 2], [cams["width"] / 2 - 0.5 + dx, cams["height"] / 2 - 0.5 + dy], atol=1e-9)


def test_vary_returns_a_new_sequence_and_leaves_the_loaded_one(varied_manifest):
    """Variation works on the scene side: vary() gives a new Sequence with the draw applied
    (materials jittered from the class colour, area-light emission and the lights scaled, the
    drawn environment map first), the loaded one is unchanged, and varying it again gives the
    same result (nothing was edited in place)."""
    from scenes.default_materials import effective_material
    from scenes.sequence.variation import jitter_color, vary

    loaded = load_sequence(varied_manifest)
    before = {i.name: ([p.material for p in i.parts], i.emission) for i in loaded.instances}
    lights_before = [light.model_copy() for light in loaded.manifest.lights]
    varied, drawn = vary(loaded, loaded.manifest.variation, seed=1)
    again, drawn_again = vary(loaded, loaded.manifest.variation, seed=1)
    assert varied is not loaded and drawn == drawn_again and varied.variation_drawn == drawn
    assert loaded.variation_drawn is None and loaded.manifest.lights == lights_before
    for inst in loaded.instances:
        assert [p.material for p in inst.parts] == before[inst.name][0] and inst.emission == before[inst.name][1]
    by_name = {i.name: i for i in varied.instances}
    for name, entry in drawn["materials"].items():
        original = next(i for i in loaded.instances if i.name == name)
        _, colour = effective_material(original.parts[0].material, original.class_name)
        expected = jitter_color(colour, entry["hue_deg"], entry["chroma_scale"], entry["lightness_scale"])
        material = by_name[name].parts[0].material
        assert material.given and tuple(material.base_color) == expected
        assert material.roughness == entry["roughness"]
        assert tuple(again.instances[varied.instances.index(by_name[name])].parts[0].material.base_color) == expected
    gains = {d["light"]: d for d in drawn["lighting"]["lights"]}
    for inst in loaded.instances:
        if inst.emission is not None:
            d = gains[inst.name]
            gain = d["scale"] * np.asarray(d["tint"]) if d["on"] else np.zeros(3)
            np.testing.assert_array_equal(by_name[inst.name].emission, np.asarray(inst.emission) * gain)
    envmap = drawn["lighting"]["envmap"]
    if envmap is not None:
        first = varied.manifest.lights[0]
        assert first.type == "envmap" and first.rotation_deg == envmap["rotation_deg"]
        assert Path(first.filename) == Path(envmap["file"]).resolve()
        assert not any(light.type == "constant" for light in varied.manifest.lights)


def test_kelvin_and_colour_jitter_follow_colour_science():
    from scenes.sequence.variation import jitter_color, kelvin_to_rgb

    warm, cool = kelvin_to_rgb(2700), kelvin_to_rgb(9000)
    assert warm[0] > warm[2] and cool[2] > cool[0]  # warm light is red-heavy, cool light blue-heavy
    np.testing.assert_allclose(warm @ [0.2126, 0.7152, 0.0722], 1.0)
    np.testing.assert_allclose(jitter_color((0.4, 0.25, 0.14), 0, 1, 1), (0.4, 0.25, 0.14), atol=1e-4)
    assert jitter_color((0.4, 0.25, 0.14), 180, 1, 1)[2] > 0.14  # opposite hue: blue-ish


def _cube_scene(tmp_path, sky_kwargs, rotation):
    from scenes.sky import write_sky_exr

    write_sky_exr(tmp_path / "sky.exr", **sky_kwargs)
    trimesh.creation.box(extents=[1, 1, 1]).export(tmp_path / "cube.obj")
    data = {"name": "cube", "frames": 1, "static": [{"name": "cube", "class": "other", "mesh": "cube.obj",
                                                       "material": {"base_color": [0.7, 0.7, 0.7], "roughness": 1.0}}],
            "variation": {"lighting": {"envmaps": {"files": ["sky.exr"], "rotation_deg": [rotation, rotation]}}}}
    return write_yaml(tmp_path / f"cube_{rotation}.yaml", data)


def test_rotating_the_environment_map_by_90_degrees_rotates_the_lighting(tmp_path):
    """A sun at azimuth 0° (towards +x) lights the cube's +x face; rotated by 90° about the
    up axis it lights the +y face as brightly."""
    from render import load_varied

    sky = {"sun_azimuth_deg": 0.0, "sun_elevation_deg": 20.0, "sun_radiance": 2000.0, "sun_radius_deg": 5.0}
    cam = PinholeCamera(intrinsics_from_fov(W, H, 50), look_at([3.0, 3.0, 2.5], [0, 0, 0]), W, H)
    faces = {}
    for rotation in (0.0, 90.0):
        assembler, settings, _ = load_varied(_cube_scene(tmp_path, sky, rotation), RenderSettings(
            width=W, height=H, spp=64, passes=("rgb", "normal"), progress=False))
        rgb, gt = FrameRenderer(assembler, settings).render(0, cam)
        world_n = gt.normal.reshape(-1, 3) @ cam.world_to_camera[:3, :3]
        lum = rgb.reshape(-1, 3).mean(1)
        faces[rotation] = {axis: float(lum[world_n[:, k] > 0.99].mean()) for k, axis in enumerate("xy")}
    assert faces[0.0]["x"] > 3 * faces[0.0]["y"]  # before: the sun is on +x
    assert faces[90.0]["y"] > 3 * faces[90.0]["x"]  # after: on +y
    np.testing.assert_allclose(faces[90.0]["y"], faces[0.0]["x"], rtol=0.05)


def test_textured_plane_shows_its_texels_where_expected(tmp_path):
    """A quad with a 2x2 texture (red, green / blue, white); the albedo pass (exact, per pixel)
    must show red top-left, green top-right, blue bottom-left, white bottom-right."""
    from PIL import Image

    texels = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)  # row 0 = top
    image = Image.fromarray(texels).resize((64, 64), Image.NEAREST)
    # quad in the y-z plane at x = 3, facing -x; u along +y... seen from the origin looking +x
    # with z up, image-right is world -y: so u grows towards -y, v towards +z
    vertices = np.array([[3, 1, -1], [3, -1, -1], [3, -1, 1], [3, 1, 1]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    mesh = trimesh.Trimesh(vertices, [[0, 1, 2], [0, 2, 3]], process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv, image=image))
    mesh.export(tmp_path / "quad.obj")
    path = write_yaml(tmp_path / "q.yaml", {"name": "quad", "frames": 1,
                                            "static": [{"name": "quad", "class": "other", "mesh": "quad.obj"}]})
    assembler = SceneAssembler(load_sequence(path))
    cam = PinholeCamera(intrinsics_from_fov(W, H, 30), look_at([0, 0, 0], [1, 0, 0]), W, H)
    _, gt = FrameRenderer(assembler, RenderSettings(width=W, height=H, spp=1, passes=("albedo", "instance"),
                                                    progress=False)).render(0, cam)
    srgb = np.round(255 * np.clip(gt.albedo, 0, 1) ** (1 / 2.2))
    q = {"top_left": srgb[H // 4, W // 2 - 8], "top_right": srgb[H // 4, W // 2 + 8],
         "bottom_left": srgb[3 * H // 4, W // 2 - 8], "bottom_right": srgb[3 * H // 4, W // 2 + 8]}
    assert np.argmax(q["top_left"]) == 0 and q["top_left"][0] > 200 and q["top_left"][1] < 60
    assert np.argmax(q["top_right"]) == 1 and q["top_right"][0] < 60
    assert np.argmax(q["bottom_left"]) == 2 and q["bottom_left"][0] < 60
    assert (q["bottom_right"] > 200).all()


def test_body_texture_lands_on_the_right_parts(demo_assembler):
    """The demo's generated clothes: the shirt's colour on torso pixels, the trousers' on the
    thighs (albedo pass, exact per pixel; parts from the `part` channel)."""
    from render import fixed_camera
    from scenes.body.appearance import palette_draw
    from scenes.body.smplx_layout import PART_NAMES

    colours = palette_draw(0)
    cam = fixed_camera(demo_assembler, 160, 120)
    _, gt = FrameRenderer(demo_assembler, RenderSettings(width=160, height=120, spp=1, progress=False,
                                                         passes=("albedo", "part", "instance"))).render(10, cam)
    for part, garment in (("torso", "shirt"), ("left_thigh", "trousers"), ("right_thigh", "trousers")):
        pixels = gt.part == PART_NAMES.index(part) + 1
        assert pixels.sum() > 10, part
        median = np.median(gt.albedo[pixels], axis=0)
        np.testing.assert_allclose(median, colours[garment], atol=0.03, err_msg=part)


def test_a_uv_layout_of_another_model_is_refused(tmp_path, demo_manifest):
    from scenes.errors import InputError

    obj = tmp_path / "wrong_uv.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    data = yaml.safe_load(demo_manifest.read_text())
    data["human"]["uv"] = str(obj)
    path = demo_manifest.parent / "wrong_uv.yaml"
    path.write_text(yaml.safe_dump(data))
    from render import fixed_camera

    assembler = SceneAssembler(load_sequence(path))
    with pytest.raises(InputError, match="UV layout has 1 faces"):
        FrameRenderer(assembler, RenderSettings(width=W, height=H, spp=1, passes=("rgb",), progress=False)).render(
            0, fixed_camera(assembler, W, H))


# ---- multi-view ------------------------------------------------------------------------------

def _write_camera_file(path, cam):
    from scenes.io_utils import write_json
    from camera.pinhole import cameras_json

    write_json(path, cameras_json({0: cam}))
    return path.name


@pytest.fixture(scope="module")
def multiview(demo_manifest, tmp_path_factory):
    """The demo, frames 14-16: the adaptive view, the planner's next-best distinct path, a
    fixed rig camera and a stereo partner of the adaptive view; the scene update counted."""
    from render import MitsubaScene, fixed_camera

    root = tmp_path_factory.mktemp("views")
    data = yaml.safe_load(demo_manifest.read_text())
    assembler = SceneAssembler(load_sequence(demo_manifest))
    rig = _write_camera_file(demo_manifest.parent / "rig.json", fixed_camera(assembler, W, H))
    data["views"] = [{"name": "main"}, {"name": "alt", "type": "alternative", "min_separation_deg": 60},
                     {"name": "rig", "type": "fixed", "camera": rig},
                     {"name": "main_right", "type": "stereo", "of": "main", "baseline": 0.1}]
    path = demo_manifest.parent / "views.yaml"
    path.write_text(yaml.safe_dump(data))
    calls = []
    original = MitsubaScene.set_frame
    MitsubaScene.set_frame = lambda self, *a, **k: (calls.append(1), original(self, *a, **k))[1]
    try:
        meta = render_sequence(path, root / "out", RenderSettings(width=W, height=H, spp=2, progress=False,
                                                                  video=False, passes=("rgb", "depth", "instance")),
                               frames=[14, 15, 16])
    finally:
        MitsubaScene.set_frame = original
    return root / "out", meta, len(calls)


def _camera(view_dir, frame):
    cams = json.loads((view_dir / "camera.json").read_text())
    entry = next(c for c in cams["frames"] if c["frame"] == frame)
    return PinholeCamera(np.array(entry["K"]), np.array(entry["world_to_camera"]), cams["width"], cams["height"])


def _backproject(cam, depth):
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    K = cam.K
    x = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1).reshape(-1, 3)
    return x @ cam.camera_to_world[:3, :3].T + cam.camera_to_world[:3, 3]


def test_views_render_from_one_update_per_frame(multiview):
    out, meta, updates = multiview
    assert updates == 3  # three frames, four views: one path-tracing scene update per frame
    for name in ("main", "alt", "rig", "main_right"):
        assert (out / "views" / name / "exr" / "000015.exr").is_file(), name
        assert (out / "views" / name / "annotations" / "keypoints.npz").is_file(), name
    assert (out / "annotations" / "contact.npz").is_file() and not (out / "annotations" / "keypoints.npz").exists()
    assert set(meta["timings"]["rgb_per_view_mean_s"]) == {"main", "alt", "rig", "main_right"}
    from render import check_output

    seq_dirs, problems = check_output(out)
    assert len(seq_dirs) == 4 and problems == []
    plan = json.loads((out / "camera_plan.json").read_text())
    main_angles = np.array(plan["proposal_angles"])[plan["chosen"]]
    alt_angles = np.array(plan["proposal_angles"])[plan["alternatives"]["paths"][0]["chosen"]]
    from camera.dp import wrap

    assert (np.abs(wrap(main_angles - alt_angles)) >= np.radians(60) - 1e-9).all()


def test_two_views_agree_on_world_points(multiview):
    out = multiview[0]
    a, b = out / "views" / "main", out / "views" / "rig"
    cam_a, cam_b = _camera(a, 15), _camera(b, 15)
    exr_a, exr_b = read_exr(a / "exr" / "000015.exr"), read_exr(b / "exr" / "000015.exr")
    ok = np.isfinite(exr_a["depth.Z"]).ravel()
    points = _backproject(cam_a, exr_a["depth.Z"])[ok]
    uv, z = cam_b.project(points)
    px = np.round(uv).astype(int)
    inside = (z > 0) & (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
    seen = inside.copy()
    seen[inside] = np.abs(exr_b["depth.Z"][px[inside, 1], px[inside, 0]] - z[inside]) < 0.03 * z[inside]  # B sees it
    assert seen.sum() > 200
    # away from id edges in B: the four pixels around the projection agree
    x0 = np.clip(np.floor(uv[:, 0]).astype(int), 0, W - 2)
    y0 = np.clip(np.floor(uv[:, 1]).astype(int), 0, H - 2)
    ids = exr_b["instance"]
    block = np.stack([ids[y0, x0], ids[y0, x0 + 1], ids[y0 + 1, x0], ids[y0 + 1, x0 + 1]], 1)
    interior = seen & (block == block[:, :1]).all(axis=1)
    assert interior.sum() > 100
    ids_a = exr_a["instance"].ravel()[ok][interior]
    assert (ids_a == block[interior, 0]).all()


def test_stereo_disparity_is_baseline_times_focal_over_depth(tmp_path):
    plane = trimesh.Trimesh([[3, -10, -10], [3, 10, -10], [3, 10, 10], [3, -10, 10]], [[0, 1, 2], [0, 2, 3]])
    plane.export(tmp_path / "wall.obj")
    left = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0.3], [1, 0.2, 0.1]), W, H)
    rig = _write_camera_file(tmp_path / "left.json", left)
    path = write_yaml(tmp_path / "s.yaml", {"name": "stereo", "frames": 1,
                                            "static": [{"name": "wall", "class": "wall", "mesh": "wall.obj"}],
                                            "views": [{"name": "left", "type": "fixed", "camera": rig},
                                                      {"name": "right", "type": "stereo", "of": "left", "baseline": 0.2}]})
    render_sequence(path, tmp_path / "out", RenderSettings(width=W, height=H, spp=1, progress=False, video=False,
                                                           passes=("depth", "instance")))
    cam_l, cam_r = _camera(tmp_path / "out" / "views" / "left", 0), _camera(tmp_path / "out" / "views" / "right", 0)
    depth_r = read_exr(tmp_path / "out" / "views" / "right" / "exr" / "000000.exr")["depth.Z"]
    points = _backproject(cam_r, depth_r)
    uv_l, z_l = cam_l.project(points)
    u_r = np.tile(np.arange(W), H)
    disparity = uv_l[:, 0] - u_r
    np.testing.assert_allclose(disparity, 0.2 * cam_l.K[0, 0] / depth_r.ravel(), atol=1e-3)
    np.testing.assert_allclose(uv_l[:, 1], np.repeat(np.arange(H), W), atol=1e-3)  # rectified: same rows
    np.testing.assert_allclose(z_l, depth_r.ravel(), rtol=1e-5)


def test_distinct_paths_are_the_best_separated_ones():
    from camera.dp import brute_force, distinct_paths, objective, wrap

    rng = np.random.default_rng(3)
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    captures = rng.integers(0, 4, (4, 6)).astype(float)
    valid = np.ones((4, 6), bool)
    (first, v1), (second, v2) = distinct_paths(angles, captures, valid, 2, np.radians(100))
    best, value = brute_force(angles, captures, valid)
    assert np.isclose(v1, value)
    import itertools

    candidates = [p for p in itertools.product(range(6), repeat=4)
                  if (np.abs(wrap(angles[list(p)] - angles[first])) >= np.radians(100) - 1e-9).all()]
    best_separated = min(objective(p, angles, captures, 1.0, 0.5) for p in candidates)
    assert np.isclose(v2, best_separated)


def test_texture_swap_draws_from_the_folder_and_shows_in_the_albedo(demo_manifest, tmp_path):
    from PIL import Image

    from render import fixed_camera, load_varied

    folder = demo_manifest.parent / "swap_textures"
    folder.mkdir(exist_ok=True)
    for name, colour in (("blue.png", (20, 40, 230)), ("yellow.png", (230, 210, 20))):
        Image.new("RGB", (8, 8), colour).save(folder / name)
    data = yaml.safe_load(demo_manifest.read_text())
    data["variation"] = {"materials": [{"instances": ["floor"], "textures": "swap_textures"}]}
    path = demo_manifest.parent / "swap.yaml"
    path.write_text(yaml.safe_dump(data))
    assembler, settings, drawn = load_varied(path, RenderSettings(width=W, height=H, spp=1, seed=5, progress=False,
                                                                  passes=("albedo", "instance")))
    picked = Path(drawn["materials"]["floor"]["texture"])
    assert picked.parent == folder and picked.name in ("blue.png", "yellow.png")
    cam = fixed_camera(assembler, W, H)
    _, gt = FrameRenderer(assembler, settings).render(3, cam)
    floor = gt.instance == assembler.instance("floor").id
    expected = np.asarray(Image.open(picked).convert("RGB"), np.float64)[0, 0] / 255.0
    linear = np.where(expected <= 0.04045, expected / 12.92, ((expected + 0.055) / 1.055) ** 2.4)  # sRGB decode
    np.testing.assert_allclose(np.median(gt.albedo[floor], axis=0), linear, atol=0.02)


def test_the_request_stays_as_asked_and_the_plan_says_what_was_resolved(demo_manifest, tmp_path):
    """RenderSettings is the frozen request; prepare_sequence resolves a RenderPlan from it
    (the variation's camera draw here) without touching it, and meta.json records the plan."""
    import dataclasses
    import json

    import yaml

    from render import RenderSettings, prepare_sequence
    from render.pipeline.settings import RenderPlan

    variation = tmp_path / "variation.yaml"
    variation.write_text(yaml.safe_dump({"camera": {"resolutions": [[40, 30]], "fov_deg": [50, 50]}}))
    request = RenderSettings(width=32, height=24, spp=1, passes=("depth",), progress=False, video=False,
                             variation=str(variation))
    with pytest.raises(dataclasses.FrozenInstanceError):
        request.spp = 4
    prepared, _ = prepare_sequence(demo_manifest, tmp_path / "out", request, frames=range(2), annotate=False)
    plan = prepared.plan
    assert isinstance(plan, RenderPlan) and plan.request is request
    assert (request.width, request.height, request.fov_x) == (32, 24, 60.0)
    assert (plan.width, plan.height, plan.fov_x) == (40, 30, 50.0) and plan.seed == request.seed
    with pytest.raises(TypeError, match="resolves only"):
        plan.resolved(seed=3)
    camera = json.loads((tmp_path / "out" / "camera.json").read_text())
    assert (camera["width"], camera["height"]) == (40, 30)
