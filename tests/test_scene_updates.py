"""Per-frame scene state on its way to Mitsuba: the static/dynamic split, instance transforms,
emitter geometry, camera files, off-centre principal points, and the inputs that used to load
wrong (glTF extensions, degenerate meshes, skins, URDF text, SMPL+H motion at 120 fps)."""
import json
import logging

import numpy as np
import pytest
import trimesh

from tests.conftest import box_obj, pixel_centre_rays, write_yaml

W, H = 64, 48


def _flat_scene_hits(assembler, t, camera):
    """Second method: one flat Mitsuba scene of the frame's world-space triangles, per-pixel
    first hit and owning instance (what the split scenes must reproduce exactly)."""
    from scenes.engines.mitsuba_runtime import init_mitsuba, make_mesh

    mi = init_mitsuba()
    state = assembler.frame(t)
    scene, owners = {"type": "scene"}, {}
    for inst, part, vertices in assembler.world_parts(t):
        key = f"k{len(owners)}"
        scene[key] = make_mesh(mi, key, vertices, part.faces)
        owners[key] = inst.id
    scene["human"] = make_mesh(mi, "human", state.body.vertices, assembler.body_model.faces)
    owners["human"] = assembler.sequence.human.id
    scene = mi.load_dict(scene)
    _, _, cos_z = camera.pixel_rays()
    si = scene.ray_intersect(pixel_centre_rays(mi, camera))
    ids = np.array([owners.get(s.id(), 0) if s is not None else 0 for s in si.shape], np.uint32)
    depth = np.where(np.asarray(si.is_valid()), np.asarray(si.t) * cos_z, np.inf)
    return ids.reshape(camera.height, camera.width), depth.reshape(camera.height, camera.width)


def test_split_scenes_equal_one_flat_scene_on_moving_frames(demo_assembler):
    """Static scene built once + dynamic scene moved by instance transforms == a flat scene
    rebuilt from world-space vertices, on frames where the bottle, door and body move."""
    from render import cast_ground_truth
    from render import fixed_camera
    from scenes.engines.ray_scenes import RayScenes

    scenes = RayScenes(demo_assembler)
    camera = fixed_camera(demo_assembler, 96, 72)
    for t in (0, 17, 33, 39):
        scenes.set_frame(t)
        gt = cast_ground_truth(scenes, camera)
        ids, depth = _flat_scene_hits(demo_assembler, t, camera)
        agree = gt.instance == ids
        assert agree.mean() > 0.999, t  # ties on shared edges may go either way
        finite = np.isfinite(depth) & agree
        np.testing.assert_allclose(gt.depth[finite], depth[finite], rtol=1e-4, atol=1e-4)
        assert (gt.instance == demo_assembler.instance("bottle").id).any() or t == 0


def test_area_lights_have_an_instance_a_class_and_depth(demo_assembler):
    from render import cast_ground_truth
    from scenes.classes import class_id
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scenes.engines.ray_scenes import RayScenes

    lights = [i for i in demo_assembler.instances if i.class_name == "light"]
    assert len(lights) == 2 and all(i.emission == (12.0, 12.0, 12.0) for i in lights)
    labels = demo_assembler.sequence.labels()["instances"]
    assert {labels[str(i.id)]["class"] for i in lights} == {"light"}
    light = lights[0]
    centre = light.world_from_object[:3, 3]
    camera = PinholeCamera(intrinsics_from_fov(W, H, 40), look_at(centre - [0, 0, 1.0], centre, up=(0, 1, 0)), W, H)
    scenes = RayScenes(demo_assembler)
    scenes.set_frame(0)
    gt = cast_ground_truth(scenes, camera)
    centre_px = gt.instance[H // 2, W // 2]
    assert centre_px == light.id and gt.semantic[H // 2, W // 2] == class_id("light")
    assert gt.depth[H // 2, W // 2] == pytest.approx(1.0, abs=1e-4)


def test_export_includes_the_lights(demo_assembler, tmp_path):
    from render.export.gltf import export_frame

    out = export_frame(demo_assembler, 0, tmp_path / "scene.glb")
    names = set(trimesh.load(out, force="scene").graph.nodes_geometry)
    assert {"light_0", "light_1"} <= names


def test_off_centre_principal_point_renders_where_ground_truth_says(tmp_path):
    """RGB silhouette of a dark box under a bright constant light == the GT mask, with a
    principal point 20 px right and 19 px up of centre (Mitsuba's offsets, signs measured)."""
    from render import FrameRenderer, RenderSettings
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from camera.pinhole import PinholeCamera, look_at

    box_obj(tmp_path / "box.obj", (0.3, 0.3, 0.3), (3, 0.5, 0.3))
    path = write_yaml(tmp_path / "s.yaml", {"name": "pp", "frames": 1, "static": [
        {"name": "box", "class": "other", "mesh": "box.obj", "material": {"base_color": [0.05, 0.05, 0.05]}}]})
    assembler = SceneAssembler(load_sequence(path))
    w, h = 160, 120
    K = np.array([[150.0, 0, 100.3], [0, 150.0, 40.7], [0, 0, 1]])
    camera = PinholeCamera(K, look_at([0, 0, 0], [1, 0, 0]), w, h)
    renderer = FrameRenderer(assembler, RenderSettings(width=w, height=h, spp=8, rfilter="box", progress=False,
                                                       passes=("rgb", "instance")))
    rgb, gt = renderer.render(0, camera)
    dark, mask = rgb.mean(-1) < 0.5, gt.instance > 0
    assert mask.sum() > 200
    iou = (dark & mask).sum() / (dark | mask).sum()
    assert iou > 0.95


def _camera_file(path, w, h, K=None, world_to_camera=None):
    from camera.pinhole import intrinsics_from_fov, look_at

    K = intrinsics_from_fov(w, h, 70) if K is None else K
    m = look_at([-2.5, -2.5, 1.6], [0.3, 0.3, 0.9]) if world_to_camera is None else world_to_camera
    path.write_text(json.dumps({"convention": "opencv", "width": w, "height": h,
                                "frames": [{"frame": 0, "K": np.asarray(K).tolist(),
                                            "world_to_camera": np.asarray(m).tolist()}]}))
    return path


def test_camera_file_size_wins_unless_a_resolution_is_given(demo_manifest, tmp_path):
    from render import RenderSettings, render_sequence
    from render import read_exr

    cam = _camera_file(tmp_path / "cam.json", 40, 30)
    settings = RenderSettings(width=640, height=480, spp=1, progress=False, passes=("depth", "instance"),
                              explicit_resolution=False, video=False)
    render_sequence(demo_manifest, tmp_path / "a", settings, frames=[3], camera_file=cam, annotate=False)
    assert read_exr(tmp_path / "a" / "exr" / "000003.exr")["depth.Z"].shape == (30, 40)
    # an explicit size rescales the camera: the same view at twice the resolution
    from dataclasses import replace

    settings = replace(settings, explicit_resolution=True, width=80, height=60)  # the request is frozen
    render_sequence(demo_manifest, tmp_path / "b", settings, frames=[3], camera_file=cam, annotate=False)
    small = read_exr(tmp_path / "a" / "exr" / "000003.exr")["instance"]
    big = read_exr(tmp_path / "b" / "exr" / "000003.exr")["instance"]
    assert big.shape == (60, 80)
    assert (big[1::2, 1::2] == small).mean() > 0.9


@pytest.mark.parametrize("mutate, field", [
    (lambda K, m: (K * np.nan, m), "K"),
    (lambda K, m: (np.zeros((3, 3)), m), "K"),
    (lambda K, m: (K, m * 2.0), "world_to_camera"),
    (lambda K, m: (K, np.vstack([m[:3], [0, 0, 1, 1]])), "world_to_camera"),
])
def test_bad_camera_files_fail_before_any_work(demo_manifest, tmp_path, mutate, field):
    from render import RenderSettings, render_sequence
    from scenes.errors import InputError
    from camera.pinhole import intrinsics_from_fov, look_at

    K, m = mutate(intrinsics_from_fov(40, 30, 70), look_at([-2.5, -2.5, 1.6], [0.3, 0.3, 0.9]))
    cam = _camera_file(tmp_path / "cam.json", 40, 30, K, m)
    with pytest.raises(InputError, match=field) as info:
        render_sequence(demo_manifest, tmp_path / "out", RenderSettings(progress=False), camera_file=cam)
    assert "cam.json" in str(info.value)
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_zero_size_camera_file_is_an_input_error(tmp_path):
    from scenes.errors import InputError
    from camera.pinhole import load_cameras

    with pytest.raises(InputError, match="width"):
        load_cameras(_camera_file(tmp_path / "c.json", 0, 30))


def _gltf_with(tmp_path, mesh, extensions_required=()):
    path = tmp_path / "m.glb"
    mesh.export(path)
    if extensions_required:  # rewrite the JSON chunk with the extension declared required
        import struct

        data = path.read_bytes()
        length = struct.unpack("<I", data[12:16])[0]
        doc = json.loads(data[20:20 + length])
        doc["extensionsRequired"] = list(extensions_required)
        doc["extensionsUsed"] = list(extensions_required)
        chunk = json.dumps(doc).encode()
        chunk += b" " * (-len(chunk) % 4)
        rest = data[20 + length:]
        body = struct.pack("<II", len(chunk), 0x4E4F534A) + chunk + rest
        path.write_bytes(data[:8] + struct.pack("<I", 12 + len(body)) + body)
    return path


def test_unsupported_required_gltf_extension_is_refused(tmp_path):
    from scenes.errors import InputError
    from scenes.importers.meshes import load_mesh_parts

    path = _gltf_with(tmp_path, trimesh.creation.box(), ["EXT_meshopt_compression"])
    with pytest.raises(InputError, match="EXT_meshopt_compression") as info:
        load_mesh_parts(path)
    assert "m.glb" in str(info.value)


def test_degenerate_mesh_is_refused_naming_the_node(tmp_path):
    from scenes.errors import InputError
    from scenes.importers.meshes import load_mesh_parts

    mesh = trimesh.Trimesh(np.zeros((8, 3)), trimesh.creation.box().faces, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(mesh, node_name="flat_node", geom_name="flat")
    with pytest.raises(InputError, match="degenerate") as info:
        load_mesh_parts(_gltf_with(tmp_path, scene))
    assert "flat_node" in str(info.value)


def test_urdf_that_is_not_xml_is_one_clear_line(tmp_path):
    from scenes.importers.articulated import ArticulatedModel
    from scenes.errors import InputError

    path = tmp_path / "bad.urdf"
    path.write_text("this is not xml")
    with pytest.raises(InputError, match=r"not valid XML \(line 1, column 1") as info:
        ArticulatedModel(path)
    assert "\n" not in str(info.value) and "bad.urdf" in str(info.value)


def test_resampling_is_slerp_and_linear_against_analytic_motion():
    """A joint turning at a constant rate about a fixed axis and a linear translation,
    recorded at 120 fps: at 30 fps every 4th sample, and between samples the analytic pose."""
    from scipy.spatial.transform import Rotation

    from scenes.sequence.motion import resample

    t = np.arange(121) / 120.0
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    angle = 2.5 * t  # rad, under pi between neighbours: slerp is exact
    params = {"global_orient": axis * angle[:, None], "body_pose": np.tile(axis * angle[:, None], 21),
              "transl": np.stack([t, 2 * t, -t], 1), "betas": np.zeros(10)}
    out = resample(params, 120.0, 30.0)
    assert len(out["transl"]) == 31
    np.testing.assert_allclose(out["global_orient"], params["global_orient"][::4], atol=1e-9)
    np.testing.assert_allclose(out["transl"], params["transl"][::4], atol=1e-12)
    odd = resample(params, 120.0, 50.0)  # samples between the recorded frames
    times = np.arange(len(odd["transl"])) / 50.0
    expected = Rotation.from_rotvec(axis * (2.5 * times)[:, None]).as_rotvec()
    np.testing.assert_allclose(odd["global_orient"], expected, atol=1e-9)
    np.testing.assert_allclose(odd["transl"], np.stack([times, 2 * times, -times], 1), atol=1e-12)


def _contact_table(tmp_path):
    """A table top and a leg in ONE mesh; the leg's top face (z 0.74) is hidden 1 cm inside the
    top (z 0.70..0.75): an internal face that is not the object's surface."""
    top = trimesh.creation.box([1.0, 1.0, 0.05], trimesh.transformations.translation_matrix([0, 0, 0.725]))
    leg = trimesh.creation.box([0.06, 0.06, 0.74], trimesh.transformations.translation_matrix([0.44, 0.44, 0.37]))
    table = trimesh.util.concatenate([top, leg])
    table.export(tmp_path / "table.obj")
    path = write_yaml(tmp_path / "t.yaml", {"name": "t", "frames": 1, "static": [
        {"name": "table", "class": "table", "mesh": "table.obj"}]})
    return path, top, leg, table


def test_contact_is_decided_per_object_not_per_piece(tmp_path):
    """Random body points and normals around the hidden leg top: labels equal a brute-force B.6
    on the whole object (trimesh closest point over every face, inside = inside any piece),
    including points that the leg piece alone would call touching."""
    from annotate.contact import ContactAnnotator
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    path, top, leg, table = _contact_table(tmp_path)
    annotator = ContactAnnotator(SceneAssembler(load_sequence(path)))
    rng = np.random.default_rng(3)
    points = np.array([0.44, 0.44, 0.72]) + rng.uniform(-0.09, 0.09, (12000, 3)) * [1, 1, 0.5]
    normals = rng.normal(size=(12000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    result = annotator.label(points, normals, 0)

    closest, dist, _ = trimesh.proximity.closest_point(table, points)
    inside = top.contains(points) | leg.contains(points)
    cos = np.einsum("ij,ij->i", normals, closest - points) / np.maximum(dist, 1e-12)
    truth = inside | ((dist <= 0.02) & (cos > np.cos(np.radians(60))))
    leg_closest, leg_dist, _ = trimesh.proximity.closest_point(leg, points)
    leg_cos = np.einsum("ij,ij->i", normals, leg_closest - points) / np.maximum(leg_dist, 1e-12)
    per_piece_only = ~truth & (leg_dist <= 0.02) & (leg_cos > np.cos(np.radians(60)))
    assert per_piece_only.sum() > 20  # the case the per-piece rule got wrong is exercised
    clear = np.abs(dist - 0.02) > 1e-5  # points on the band's edge may round either way
    assert (result.contact[clear] == truth[clear]).all()
    np.testing.assert_allclose(np.abs(result.signed_distance[truth & clear]), dist[truth & clear], atol=1e-5)


def test_instanced_and_flat_path_tracing_scenes_render_alike(demo_assembler):
    """The two layouts of the RGB scene (render/pathtrace/scene.py) see the same geometry: same
    seed, same paths, so the images agree up to float noise in the instance transforms."""
    from render import MitsubaScene
    from render import render_rgb
    from render import fixed_camera

    cam = fixed_camera(demo_assembler, 48, 36)
    images = []
    for instanced in (False, True):
        scene = MitsubaScene(demo_assembler, width=48, height=36, rfilter="box", camera=cam, instanced=instanced)
        assert scene.static_instanced is instanced
        for t in (5, 25):  # moved once: the update path of each layout
            scene.set_frame(demo_assembler.frame(t), cam)
        images.append(render_rgb(scene, 16, 3))
        del scene
    flat, instanced = images
    assert np.abs(flat - instanced).mean() < 0.01 * flat.mean()
    assert np.percentile(np.abs(flat - instanced), 95) < 0.02 * flat.mean()
