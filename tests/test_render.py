"""Ground-truth passes against analytic scenes; EXR layout; camera.json consistency."""
import json

import numpy as np
import pytest
import trimesh

from render import FrameRenderer, RenderSettings, fixed_camera, render_sequence
from render import read_exr
from scenes.assembler import SceneAssembler
from scenes.sequence.manifest import load_sequence
from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
from tests.conftest import pixel_centre_rays, write_yaml

W, H = 96, 72


def _static_scene(tmp_path, mesh, name="thing", cls="other"):
    mesh.export(tmp_path / f"{name}.obj")
    path = write_yaml(tmp_path / "s.yaml", {"name": "analytic", "frames": 1,
                                            "static": [{"name": name, "class": cls, "mesh": f"{name}.obj"}]})
    return SceneAssembler(load_sequence(path))


def _renderer(assembler, passes=("depth", "distance", "normal", "instance", "semantic")):
    return FrameRenderer(assembler, RenderSettings(width=W, height=H, spp=4, passes=passes, progress=False))


def test_plane_depth_is_exact_and_distance_is_depth_over_cos(tmp_path):
    plane = trimesh.Trimesh([[3, -10, -10], [3, 10, -10], [3, 10, 10], [3, -10, 10]], [[0, 1, 2], [0, 2, 3]])
    assembler = _static_scene(tmp_path, plane, "wall", "wall")
    cam = PinholeCamera(intrinsics_from_fov(W, H, 70), look_at([0, 0, 0], [1, 0, 0]), W, H)
    renderer = _renderer(assembler)
    _, gt = renderer.render(0, cam)
    np.testing.assert_array_less(np.abs(gt.depth - 3.0) / 3.0, 1e-4)
    _, dirs, cos_z = cam.pixel_rays()
    np.testing.assert_allclose(gt.distance.ravel(), gt.depth.ravel() / cos_z, rtol=1e-5)
    # The wall faces the camera: normal (−x world) is −z in camera axes.
    np.testing.assert_allclose(gt.normal.reshape(-1, 3), np.tile([0, 0, -1.0], (W * H, 1)), atol=1e-5)
    assert (gt.instance == 1).all() and (gt.semantic == 23).all()


def _plane_meshed_along_pixel_rays(tmp_path, cam, normal, point):
    """An OBJ of the plane (normal, point) meshed with a vertex on every other pixel-centre ray
    of `cam`, so the rays between them meet shared edges exactly (a row of pixels is one plane
    through the centre), and the plane's depth at every pixel."""
    origin, dirs, cos_z = cam.pixel_rays()
    t = ((point - origin) @ normal) / (dirs.astype(np.float64) @ normal)
    grid = (origin + t[:, None] * dirs).reshape(cam.height, cam.width, 3)[::2, ::2]
    rows, cols = grid.shape[:2]
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    # every digit kept: the vertices must stay on the rays (trimesh's default is 8)
    trimesh.Trimesh(grid.reshape(-1, 3), faces, process=False).export(tmp_path / "meshed.obj", digits=17)
    return (t * cos_z).reshape(cam.height, cam.width)


def test_a_ray_on_an_edge_two_triangles_share_meets_them_not_what_lies_behind(tmp_path):
    """A tilted plane meshed along the pixel-centre rays, so nearly every ray meets an edge or a
    vertex, in front of a wall: every pixel's depth, id and normal are the plane's (Embree's
    non-robust test let 448 of 6,417 rays through to the wall, 3.5 m too deep)."""
    cam = PinholeCamera(intrinsics_from_fov(W, H, 50), look_at([0, 0, 1.0], [3, 0.4, 1.2]), W, H)
    normal = np.array([-1.0, 0.25, 0.15]) / np.linalg.norm([-1.0, 0.25, 0.15])
    depth = _plane_meshed_along_pixel_rays(tmp_path, cam, normal, np.array([2.5, 0.0, 1.0]))
    trimesh.Trimesh([[6, -9, -9], [6, 9, -9], [6, 9, 9], [6, -9, 9]], [[0, 1, 2], [0, 2, 3]]).export(tmp_path / "wall.obj")
    path = write_yaml(tmp_path / "s.yaml", {"name": "edges", "frames": 1, "static": [
        {"name": "meshed", "class": "other", "mesh": "meshed.obj"}, {"name": "wall", "class": "wall", "mesh": "wall.obj"}]})
    assembler = SceneAssembler(load_sequence(path))
    _, gt = _renderer(assembler).render(0, cam)
    inside = np.zeros((H, W), bool)
    inside[1:H - 2, 1:W - 2] = True  # the mesh's own border is a silhouette: either side is right there
    np.testing.assert_allclose(gt.depth[inside], depth[inside], rtol=1e-6, atol=1e-6)
    assert (gt.instance[inside] == assembler.instance("meshed").id).all()
    facing = normal @ cam.world_to_camera[:3, :3].T
    np.testing.assert_allclose(gt.normal[inside], np.broadcast_to(-facing if facing[2] > 0 else facing,
                                                                  (inside.sum(), 3)), atol=1e-4)


def test_box_mask_equals_its_analytic_projection(tmp_path):
    box = trimesh.creation.box(extents=[0.8, 0.5, 0.6])
    box.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0, 0, 1]))
    box.apply_translation([2.5, 0.2, 0.1])
    assembler = _static_scene(tmp_path, box, "box", "table")
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, -0.5, 0.9], [2.5, 0.2, 0.1]), W, H)
    _, gt = _renderer(assembler).render(0, cam)
    # Silhouette of a convex box = convex hull of its projected corners (all in front of the camera).
    from matplotlib.path import Path as MplPath
    from scipy.spatial import ConvexHull

    uv, z = cam.project(box.vertices)
    assert (z > 0).all()
    hull = uv[ConvexHull(uv).vertices]
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    centres = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    inside = MplPath(hull).contains_points(centres).reshape(H, W)
    # Distance of each pixel centre to the hull's edges, to skip ambiguous pixels.
    dist = np.full(len(centres), np.inf)
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        ab = b - a
        s = np.clip(((centres - a) @ ab) / (ab @ ab), 0, 1)
        dist = np.minimum(dist, np.linalg.norm(centres - (a + s[:, None] * ab), axis=1))
    clear = dist.reshape(H, W) > 1e-3
    assert inside.sum() > 300
    np.testing.assert_array_equal((gt.instance == 1)[clear], inside[clear])


def test_ground_truth_is_bit_identical_across_runs(demo_assembler):
    renderer = FrameRenderer(demo_assembler, RenderSettings(width=W, height=H, spp=2, progress=False,
                                                            passes=("depth", "normal", "instance", "part")))
    cam = fixed_camera(demo_assembler, W, H)
    _, a = renderer.render(12, cam)
    renderer.render(30, cam)
    _, b = renderer.render(12, cam)
    for field in ("depth", "normal", "instance", "part"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.fixture(scope="module")
def rendered_demo(demo_manifest, tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    settings = RenderSettings(width=W, height=H, spp=4, progress=False)
    render_sequence(demo_manifest, out, settings, frames=range(0, 40, 13))
    return out


def test_exr_has_documented_channels_types_and_size(rendered_demo):
    import OpenEXR

    with OpenEXR.File(str(rendered_demo / "exr" / "000013.exr"), separate_channels=True) as exr:
        channels = exr.channels()
        names = set(channels)
        assert {"R", "G", "B", "A", "depth.Z", "normal.X", "normal.Y", "normal.Z", "instance", "semantic",
                "contact", "part"} <= names
        for name in ("instance", "semantic", "contact", "part"):
            assert channels[name].pixels.dtype == np.uint32
        assert channels["depth.Z"].pixels.dtype == np.float32
        assert channels["R"].pixels.shape == (H, W)


def test_body_vertices_project_onto_human_pixels(rendered_demo, demo_assembler):
    cams = json.loads((rendered_demo / "camera.json").read_text())
    labels = json.loads((rendered_demo / "labels.json").read_text())
    human_id = int([k for k, v in labels["instances"].items() if v["class"] == "human"][0])
    assert cams["convention"] == "opencv" and cams["width"] == W
    frame = next(f for f in cams["frames"] if f["frame"] == 26)
    channels = read_exr(rendered_demo / "exr" / "000026.exr")
    K, w2c = np.array(frame["K"]), np.array(frame["world_to_camera"])
    verts = demo_assembler.body(26).vertices.astype(np.float64)
    cam_pts = verts @ w2c[:3, :3].T + w2c[:3, 3]
    uv = cam_pts @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    pix = np.round(uv).astype(int)
    ok = (pix[:, 0] >= 0) & (pix[:, 0] < W) & (pix[:, 1] >= 0) & (pix[:, 1] < H)
    depth = channels["depth.Z"][pix[ok, 1], pix[ok, 0]]
    # Unoccluded: the rendered surface at that pixel is the vertex itself (within 2 cm).
    visible = np.abs(depth - cam_pts[ok, 2]) < 0.02
    assert visible.sum() > 200
    ids = channels["instance"][pix[ok, 1], pix[ok, 0]][visible]
    assert (ids == human_id).mean() > 0.97


def test_outputs_and_previews_exist(rendered_demo):
    for rel in ("rgb/000000.png", "preview/depth/000000.png", "preview/instance/000013.png",
                "preview/contact/000026.png", "preview.mp4", "meta.json", "camera_plan.json",
                "plots/camera_theta.png", "annotations/contact.npz"):
        assert (rendered_demo / rel).is_file(), rel
    meta = json.loads((rendered_demo / "meta.json").read_text())
    assert meta["variant"] == "llvm_ad_rgb" and meta["resolution"] == [W, H]
    rgb = read_exr(rendered_demo / "exr" / "000000.exr")
    assert np.isfinite(rgb["R"]).all() and rgb["R"].mean() > 0.01


def test_contact_channel_shows_touched_instances(rendered_demo):
    labels = json.loads((rendered_demo / "labels.json").read_text())
    ids = set()
    for f in ("000000", "000013", "000026", "000039"):
        ids |= set(np.unique(read_exr(rendered_demo / "exr" / f"{f}.exr")["contact"]).tolist())
    assert {str(i) for i in ids - {0}} <= set(labels["instances"])
    assert len(ids - {0}) >= 1  # the feet touch the floor


def test_libllvm_problems_stop_with_a_clear_message(monkeypatch):
    from scenes.engines import mitsuba_runtime

    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1")
    with pytest.raises(mitsuba_runtime.BackendError, match="libllvm19"):
        mitsuba_runtime.ensure_libllvm()
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH")
    monkeypatch.setattr(mitsuba_runtime, "_LLVM_GLOBS", ("/nonexistent/libLLVM*.so",))
    with pytest.raises(mitsuba_runtime.BackendError, match="apt-get install libllvm19"):
        mitsuba_runtime.ensure_libllvm()


def test_body_normals_equal_mitsubas_shading_normals(demo_assembler):
    """Our interpolated body normals against Mitsuba's own shading frame (a second method)."""
    import drjit as dr

    renderer = FrameRenderer(demo_assembler, RenderSettings(width=W, height=H, spp=2, progress=False,
                                                            passes=("normal", "instance")))
    cam = fixed_camera(demo_assembler, W, H)
    _, gt = renderer.render(20, cam)
    from render import MitsubaScene

    shading = MitsubaScene(demo_assembler, width=W, height=H, camera=cam)  # carries vertex normals
    shading.set_frame(demo_assembler.frame(20), cam)
    mi = shading.mi
    _, dirs, _ = cam.pixel_rays()
    si = shading.scene.ray_intersect(pixel_centre_rays(mi, cam), mi.RayFlags.All, coherent=True)
    n = np.stack([np.asarray(si.sh_frame.n.x), np.asarray(si.sh_frame.n.y), np.asarray(si.sh_frame.n.z)], 1)
    n_cam = n @ cam.world_to_camera[:3, :3].T
    d_cam = dirs @ cam.world_to_camera[:3, :3].T
    n_cam[np.sum(n_cam * d_cam, axis=1) > 0] *= -1
    body = (gt.instance == demo_assembler.sequence.human.id).ravel()
    assert body.sum() > 50
    np.testing.assert_allclose(gt.normal.reshape(-1, 3)[body], n_cam[body], atol=2e-4)
    dr.eval()


def test_the_path_traced_scene_holds_the_ground_truths_geometry(demo_assembler):
    """Every pixel-centre ray meets the same surface at the same distance in the RGB scene as in
    the ground truth. The demo's two chairs share a material, so their static parts are merged
    into one mesh (an earlier merge took both from the first chair: the second was missing from
    the RGB and present in the ground truth)."""
    from render import merged_parts
    from tests.conftest import assert_path_traced_geometry_is_the_ground_truths

    assert any(len({m.id for m, _ in members}) > 1 for _, _, members, _, _ in merged_parts(demo_assembler.instances))
    renderer = FrameRenderer(demo_assembler, RenderSettings(width=W, height=H, spp=1, progress=False,
                                                            passes=("rgb", "distance", "instance"), denoise="none"))
    cam = fixed_camera(demo_assembler, W, H)
    for t in (0, demo_assembler.frames - 1):
        _, gt = renderer.render(t, cam)
        chair_2 = gt.instance == demo_assembler.instance("chair_2").id
        assert chair_2.sum() > 20
        assert_path_traced_geometry_is_the_ground_truths(renderer.rgb_scene, cam, gt)


def test_albedo_is_the_diffuse_reflectance(tmp_path):
    """A plane of known reflectance (a manifest material) seen head-on: albedo equals it."""
    plane = trimesh.Trimesh([[3, -10, -10], [3, 10, -10], [3, 10, 10], [3, -10, 10]], [[0, 1, 2], [0, 2, 3]])
    plane.export(tmp_path / "wall.obj")
    path = write_yaml(tmp_path / "s.yaml", {"name": "albedo", "frames": 1, "static": [
        {"name": "wall", "class": "wall", "mesh": "wall.obj", "material": {"base_color": [0.2, 0.4, 0.6],
                                                                          "roughness": 1.0}}]})
    assembler = SceneAssembler(load_sequence(path))
    cam = PinholeCamera(intrinsics_from_fov(W, H, 70), look_at([0, 0, 0], [1, 0, 0]), W, H)
    _, gt = _renderer(assembler, passes=("albedo", "instance")).render(0, cam)
    np.testing.assert_allclose(gt.albedo.reshape(-1, 3), np.tile([0.2, 0.4, 0.6], (W * H, 1)), atol=1e-6)


def test_depth_previews_share_one_scale_with_a_legend(rendered_demo):
    """A distance keeps its colour across the sequence: every frame's preview is the depth
    channel through the one range meta.json records (not each frame's own percentiles)."""
    from PIL import Image

    from render import depth_preview

    meta = json.loads((rendered_demo / "meta.json").read_text())
    near, far = meta["depth_preview_range_m"]
    assert near == 0.0 and 2.0 < far < 12.0  # the demo room seen from inside
    assert (rendered_demo / "preview" / "depth_legend.png").is_file()
    own = []
    for frame in ("000000", "000026"):
        depth = read_exr(rendered_demo / "exr" / f"{frame}.exr")["depth.Z"]
        png = np.asarray(Image.open(rendered_demo / "preview" / "depth" / f"{frame}.png"))
        np.testing.assert_array_equal(png, depth_preview(depth, (near, far)))
        own.append(depth_preview(depth))
    assert not np.array_equal(own[0], depth_preview(read_exr(rendered_demo / "exr" / "000000.exr")["depth.Z"],
                                                    (near, far)))  # per-frame scaling would differ


def test_instance_palette_tells_neighbouring_ids_apart():
    """Ids numbered together (the parts of a room, objects side by side) get colours far apart:
    any two ids within 8 of each other differ by at least ΔE2000 15 (the old hash palette: 4.5,
    near-identical); ids 1..PALETTE_SIZE all differ (ΔE2000 >= 5: none repeats every 9 ids as
    the 216-colour table did); past that the stated rule (id i > 0 as id 1 + (i-1) % size);
    0 stays black; the table is stable and its cost follows the pixels, not the ids' values."""
    import warnings

    import colour

    from render import palette_colours
    from render.output.writers import PALETTE_SIZE, id_palette

    colours = palette_colours(PALETTE_SIZE + 1)
    assert (colours[0] == 0).all() and np.array_equal(palette_colours(20), colours[:20])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lab = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(colours[1:] / 255.0))
        near = min(colour.delta_E(lab[i], lab[i + k], method="CIE 2000") for k in range(1, 9)
                   for i in range(PALETTE_SIZE - k))
        every = colour.delta_E(lab[:, None], lab[None], method="CIE 2000")
    np.fill_diagonal(every, np.inf)
    assert near >= 15 and every.min() >= 5
    big = np.array([[PALETTE_SIZE + 1, 2 * PALETTE_SIZE + 3, 2**32 - 1]], np.int64)
    np.testing.assert_array_equal(id_palette(big)[0], colours[[1, 3, 1 + (2**32 - 2) % PALETTE_SIZE]])


def test_demo_ids_have_distinct_colours(demo_manifest):
    """Every instance id and every semantic class of the demo has its own preview colour
    (before: floor and human #ff0000, walls and light_0 #0000ff; human and table one green)."""
    from render.output.writers import id_palette
    from scenes.sequence.manifest import load_sequence

    labels = load_sequence(demo_manifest).labels()
    for table in (labels["instances"], labels["classes"]):
        ids = np.array(sorted(int(i) for i in table))
        colours = {tuple(c) for c in id_palette(ids)}
        assert len(colours) == len(ids), table


def test_srgb_encoding_is_colour_sciences():
    """encode_srgb8's own sRGB formula gives colour-science's cctf_encoding bit for bit (float64)
    and byte for byte (uint8), on a dense ramp and random linear values."""
    import colour

    from render.output.writers import encode_srgb8, srgb_oetf

    x = np.concatenate([np.linspace(0, 1, 200_001), np.random.default_rng(0).uniform(0, 1, 100_000),
                        [0.0031308, np.nextafter(0.0031308, 1), 1.0]])
    np.testing.assert_array_equal(srgb_oetf(x), colour.cctf_encoding(x, function="sRGB"))
    image = x[:300_000].reshape(1000, 100, 3).astype(np.float32)
    expected = np.round(np.clip(colour.cctf_encoding(np.clip(image, 0, 1), function="sRGB"), 0, 1) * 255)
    np.testing.assert_array_equal(encode_srgb8(image), expected.astype(np.uint8))
