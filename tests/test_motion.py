"""Motion and occlusion ground truth (render/truth/motion.py) against independent truth: analytic
plane intersections, reprojection of depth by the camera motion, a second ray caster (trimesh)
for the body, and pycocotools for the amodal masks."""
import json

import numpy as np
import pytest
import trimesh

from render import BACKGROUND, OCCLUDED, OUTSIDE, VISIBLE
from render import FrameRenderer, RenderSettings, fixed_camera
from scenes.assembler import SceneAssembler
from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
from scenes.sequence.manifest import load_sequence
from tests.conftest import write_yaml

W, H = 96, 72
MOTION = ("depth", "instance", "flow", "scene_flow", "amodal")


def _quad(path, size=1.0):
    """A square in the object's y-z plane, facing -x (towards a camera on -x)."""
    s = size / 2
    trimesh.Trimesh([[0, -s, -s], [0, s, -s], [0, s, s], [0, -s, s]], [[0, 2, 1], [0, 3, 2]]).export(path)
    return path.name


def _pose(x, y, z, angle_z=0.0):
    m = trimesh.transformations.rotation_matrix(angle_z, [0, 0, 1])
    m[:3, 3] = [x, y, z]
    return m


def _rigid_scene(tmp_path, objects, frames, static=()):
    """objects: {name: [(4, 4) per frame]} quads; static: [(name, (4, 4))] quads."""
    rigid = []
    for name, poses in objects.items():
        np.save(tmp_path / f"{name}.npy", np.array(poses))
        rigid.append({"name": name, "class": "other", "mesh": _quad(tmp_path / f"{name}.obj"), "poses": f"{name}.npy"})
    statics = []
    for name, pose in static:
        mesh = trimesh.load(tmp_path / _quad(tmp_path / f"{name}.obj"), force="mesh")
        mesh.apply_scale(20.0)
        mesh.apply_transform(pose)
        mesh.export(tmp_path / f"{name}.obj")
        statics.append({"name": name, "class": "wall", "mesh": f"{name}.obj"})
    path = write_yaml(tmp_path / "s.yaml", {"name": "motion", "frames": frames, "rigid": rigid, "static": statics})
    return SceneAssembler(load_sequence(path))


def _renderer(assembler, cameras, passes=MOTION, **kw):
    renderer = FrameRenderer(assembler, RenderSettings(width=W, height=H, spp=1, passes=passes, progress=False, **kw))
    renderer.set_cameras(cameras)
    return renderer


def _pixel_rays(cam):
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d_cam = np.stack([(u - cam.K[0, 2]) / cam.K[0, 0], (v - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(u, float)], -1)
    return cam.center, d_cam.reshape(-1, 3) @ cam.camera_to_world[:3, :3].T


def _plane_hit(origin, dirs, pose):
    """Analytic intersection with the quad's plane (x = 0 in object space) -> world points."""
    n = pose[:3, :3] @ [1.0, 0, 0]
    s = ((pose[:3, 3] - origin) @ n) / (dirs @ n)
    return origin + s[:, None] * dirs


def test_rigid_flow_and_scene_flow_equal_the_analytic_motion(tmp_path):
    poses = [_pose(3, 0, 0, 0.1), _pose(3.1, 0.15, 0.05, 0.3)]
    assembler = _rigid_scene(tmp_path, {"mover": poses}, 2, static=[("back", _pose(9, 0, 0))])
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    _, gt = _renderer(assembler, {0: cam, 1: cam}).render(0, cam)
    mover = assembler.instance("mover").id
    origin, dirs = _pixel_rays(cam)
    p0 = _plane_hit(origin, dirs, poses[0])
    p1 = (poses[1] @ np.linalg.inv(poses[0]) @ np.c_[p0, np.ones(len(p0))].T).T[:, :3]
    uv1, _ = cam.project(p1)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    expected = uv1 - np.stack([u.ravel(), v.ravel()], 1)
    on = (gt.instance == mover).ravel()
    # skip the quad's border pixels, where a ray may graze the edge
    inner = on & (np.abs((np.linalg.inv(poses[0]) @ np.c_[p0, np.ones(len(p0))].T)[1:3].T).max(1) < 0.49)
    assert inner.sum() > 200
    np.testing.assert_allclose(gt.flow_fw.reshape(-1, 2)[inner], expected[inner], atol=1e-3)
    assert (gt.flow_fw_valid.ravel()[inner] == VISIBLE).all()
    R = cam.world_to_camera[:3, :3]
    np.testing.assert_allclose(gt.scene_flow.reshape(-1, 3)[inner], ((p1 - p0) @ R.T)[inner], atol=1e-5)
    back = (gt.instance == assembler.instance("back").id).ravel()
    np.testing.assert_allclose(gt.flow_fw.reshape(-1, 2)[back & (gt.flow_fw_valid.ravel() == VISIBLE)], 0, atol=1e-3)
    # frame 0 has no t-1: the backward direction is invalid (NaN), not zero
    assert np.isnan(gt.flow_bw).all() and (gt.flow_bw_valid == BACKGROUND).all()


def test_static_scene_flow_is_depth_reprojected_by_the_camera_motion(tmp_path, demo_assembler):
    cam0 = fixed_camera(demo_assembler, W, H)
    move = trimesh.transformations.rotation_matrix(0.05, [0, 0, 1], point=cam0.center)
    move[:3, 3] += [0.1, -0.05, 0.03]
    cam1 = PinholeCamera(cam0.K, cam0.world_to_camera @ np.linalg.inv(move), W, H)
    _, gt = _renderer(demo_assembler, {4: cam0, 5: cam1, 6: cam1}, passes=("depth", "instance", "flow")).render(5, cam1)
    # frame 5 -> 4: backward flow of frame 5; static pixels only (the body moves)
    static_ids = [i.id for i in demo_assembler.instances if not i.dynamic]
    ok = np.isin(gt.instance, static_ids) & np.isfinite(gt.depth)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    K = cam1.K
    x_cam = np.stack([(u - K[0, 2]) / K[0, 0] * gt.depth, (v - K[1, 2]) / K[1, 1] * gt.depth, gt.depth], -1)[ok]
    world = x_cam @ cam1.camera_to_world[:3, :3].T + cam1.camera_to_world[:3, 3]
    uv0, _ = cam0.project(world)
    expected = uv0 - np.stack([u[ok], v[ok]], 1)
    assert ok.sum() > 2000
    np.testing.assert_allclose(gt.flow_bw[ok], expected, atol=1e-3)


def test_body_flow_is_the_projection_of_its_barycentric_point(demo_assembler):
    t = 20
    cam = fixed_camera(demo_assembler, W, H)
    _, gt = _renderer(demo_assembler, {t: cam, t + 1: cam, t - 1: cam},
                      passes=("depth", "instance", "flow", "body_correspondence")).render(t, cam)
    human = demo_assembler.sequence.human.id
    pix = np.flatnonzero((gt.instance == human).ravel())[::7]
    assert len(pix) > 30
    faces = demo_assembler.body_model.faces
    mesh = trimesh.Trimesh(demo_assembler.body(t).vertices, faces, process=False)
    origin, dirs = _pixel_rays(cam)
    tri, ray, loc = trimesh.ray.ray_triangle.RayMeshIntersector(mesh).intersects_id(
        np.repeat(origin[None], len(pix), 0), dirs[pix] / np.linalg.norm(dirs[pix], axis=1, keepdims=True),
        multiple_hits=True, return_locations=True)
    nearest = {}
    for f, r, p in zip(tri, ray, loc):
        d = np.linalg.norm(p - origin)
        if r not in nearest or d < nearest[r][0]:
            nearest[r] = (d, f, p)
    rows = sorted(nearest)
    f = np.array([nearest[r][1] for r in rows])
    points = np.array([nearest[r][2] for r in rows])
    bary = trimesh.triangles.points_to_barycentric(mesh.vertices[faces[f]], points)
    moved = np.einsum("nk,nkc->nc", bary, demo_assembler.body(t + 1).vertices[faces[f]])
    uv1, _ = cam.project(moved)
    p = pix[rows]
    expected = uv1 - np.stack([p % W, p // W], 1)
    np.testing.assert_allclose(gt.flow_fw.reshape(-1, 2)[p], expected, atol=1e-3)
    # correspondence: the nearest corner of the same triangle
    corner = faces[f, np.argmax(bary, axis=1)]
    np.testing.assert_array_equal(gt.body_vertex.ravel()[p], corner + 1)
    assert np.isfinite(gt.body_uv.reshape(-1, 2)[p]).all()
    assert (gt.body_vertex[gt.instance != human] == 0).all()


def test_occluded_and_outside_are_flagged(tmp_path):
    still = [_pose(4, 0, 0)] * 2
    cover = [_pose(3, 1.6, 0), _pose(3, 0, 0)]     # slides in front of `still`
    leaving = [_pose(3, 0, -0.9), _pose(3, 0, -30)]  # drops out of the image
    assembler = _rigid_scene(tmp_path, {"still": still, "cover": cover, "leaving": leaving}, 2)
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    _, gt = _renderer(assembler, {0: cam, 1: cam}).render(0, cam)
    ids = {n: assembler.instance(n).id for n in ("still", "cover", "leaving")}
    on_still = gt.instance == ids["still"]
    # `cover` (1 m at 3 m) hides the middle of `still` (1 m at 4 m) at t+1
    hidden = on_still & (gt.flow_fw_valid == OCCLUDED)
    assert hidden.sum() > 0.5 * on_still.sum()
    assert (gt.flow_fw_valid[gt.instance == ids["leaving"]] == OUTSIDE).all()
    assert (gt.flow_fw_valid[gt.instance == 0] == BACKGROUND).all()
    assert np.isnan(gt.flow_fw[gt.instance == 0]).all()


def test_amodal_masks_contain_the_visible_ones_and_measure_a_half_covered_plane(tmp_path):
    back = [_pose(4, 0, 0)] * 1
    front = [_pose(3, 0, 0.5)] * 1      # its lower edge (z = 0 at 3 m) covers the upper half of `back`
    assembler = _rigid_scene(tmp_path, {"back": back, "front": front}, 1)
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    renderer = _renderer(assembler, {0: cam}, passes=("depth", "instance", "amodal"))
    _, gt = renderer.render(0, cam)
    ids = {n: assembler.instance(n).id for n in ("back", "front")}
    for iid in ids.values():
        visible = gt.instance == iid
        assert (gt.amodal[iid] >= visible).all()
    np.testing.assert_array_equal(gt.amodal[ids["front"]], gt.instance == ids["front"])  # unoccluded: equal
    record = gt.instance_record
    k = list(record["instance_ids"]).index(ids["back"])
    amodal = gt.amodal[ids["back"]]
    row = amodal.any(axis=1).sum() and amodal.sum() / amodal.any(axis=1).sum()  # pixels in one row of it
    assert abs(record["visible_fraction"][k] - 0.5) <= row / amodal.sum()
    assert record["amodal_pixels"][k] == amodal.sum() and record["visible_pixels"][k] == (gt.instance == ids["back"]).sum()
    # boxes: xyxy with pixel centres at integers
    rows, cols = np.flatnonzero(amodal.any(1)), np.flatnonzero(amodal.any(0))
    np.testing.assert_allclose(record["bbox_amodal"][k], [cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5])
    # the RLE written for it decodes to the same mask (pycocotools)
    from pycocotools import mask as mask_utils

    from render import write_amodal
    import json

    write_amodal(tmp_path / "a.json", 0, gt.amodal, (H, W))
    rle = json.loads((tmp_path / "a.json").read_text())["masks"][str(ids["back"])]
    np.testing.assert_array_equal(mask_utils.decode({"size": rle["size"], "counts": rle["counts"].encode()}), amodal)


def test_forward_then_backward_flow_returns_to_the_start(tmp_path):
    poses = [_pose(3, 0, 0, 0.1), _pose(3.05, 0.08, 0.02, 0.2), _pose(3.1, 0.1, 0.03, 0.25)]
    assembler = _rigid_scene(tmp_path, {"mover": poses}, 3, static=[("back", _pose(9, 0, 0))])
    cam0 = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    cam1 = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, -0.1, 0.05], [1, 0, 0]), W, H)
    cams = {0: cam0, 1: cam1, 2: cam1}
    renderer = _renderer(assembler, cams, passes=("depth", "instance", "flow"))
    _, gt0 = renderer.render(0, cam0)
    _, gt1 = renderer.render(1, cam1)
    from scipy.ndimage import map_coordinates

    ok = (gt0.flow_fw_valid == VISIBLE)
    v, u = np.nonzero(ok)
    q = np.stack([u, v], 1) + gt0.flow_fw[ok]
    # all four pixels around q: seen at t+1 and on the same surface as the start pixel
    x0, y0 = np.floor(q[:, 0]).astype(int), np.floor(q[:, 1]).astype(int)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < W) & (y0 + 1 < H)
    same = inside.copy()
    for dx in (0, 1):
        for dy in (0, 1):
            xs, ys = np.clip(x0 + dx, 0, W - 1), np.clip(y0 + dy, 0, H - 1)
            same &= (gt1.flow_bw_valid[ys, xs] == VISIBLE) & (gt1.instance[ys, xs] == gt0.instance[ok])
    # bilinear interpolation of the backward field inside one surface (flow there is smooth)
    back = np.stack([map_coordinates(gt1.flow_bw[..., c], [q[:, 1], q[:, 0]], order=1) for c in (0, 1)], 1)
    interior = same & np.all(np.isfinite(back), axis=1)
    assert interior.sum() > 1000
    np.testing.assert_allclose((q + back)[interior], np.stack([u, v], 1)[interior], atol=0.02)
    # the last frame has no t+1
    _, gt2 = renderer.render(2, cam1)
    assert np.isnan(gt2.flow_fw).all() and (gt2.flow_fw_valid == BACKGROUND).all()


def test_half_floats_keep_depth_and_ids_exact(tmp_path):
    from render import exr_channels

    poses = [_pose(3, 0, 0)] * 2
    assembler = _rigid_scene(tmp_path, {"mover": poses}, 2)
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    passes = ("depth", "normal", "instance", "flow")
    _, gt = _renderer(assembler, {0: cam, 1: cam}, passes=passes).render(0, cam)
    full, half = exr_channels(None, gt, passes), exr_channels(None, gt, passes, half=True)
    assert half["flow_fw.X"].dtype == np.float16 and half["normal.X"].dtype == np.float16
    assert half["depth.Z"].dtype == np.float32 and half["instance"].dtype == np.uint32
    np.testing.assert_array_equal(half["depth.Z"], full["depth.Z"])


def test_flow_without_the_neighbouring_camera_is_an_input_error(tmp_path):
    from scenes.errors import InputError

    assembler = _rigid_scene(tmp_path, {"mover": [_pose(3, 0, 0)] * 3}, 3)
    cam = PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)
    with pytest.raises(InputError, match="camera of frame 2"):
        _renderer(assembler, {1: cam, 0: cam}, passes=("depth", "flow")).render(1, cam)
    with pytest.raises(InputError, match="no instance named 'nope'"):
        _renderer(assembler, {0: cam}, passes=("amodal",), amodal_instances=("nope",))


@pytest.fixture(scope="module")
def rendered_motion(demo_manifest, tmp_path_factory):
    """The demo, frames 18-22, every motion pass, through the CLI."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("motion") / "render"
    passes = "rgb,depth,instance,semantic,contact,part,alpha,flow,scene_flow,body_correspondence,amodal"
    result = subprocess.run([sys.executable, "-m", "render.cli", "render", str(demo_manifest), "--out", str(out),
                             "--frames", "18:23", "--res", "96x72", "--spp", "1", "--passes", passes, "--quiet",
                             "--amodal", "floor"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return out


def test_render_writes_motion_channels_masks_and_instance_records(rendered_motion, demo_assembler):
    from render import read_exr

    exr = read_exr(rendered_motion / "exr" / "000020.exr")
    for name in ("flow_fw.X", "flow_fw.Y", "flow_bw.X", "flow_bw_valid", "scene_flow.Z", "body_vertex", "body_uv.U"):
        assert name in exr, name
    assert exr["flow_fw_valid"].dtype == np.uint32 and set(np.unique(exr["flow_fw_valid"])) <= {0, 1, 2, 3}
    assert (rendered_motion / "preview" / "flow" / "000020.png").is_file()
    data = np.load(rendered_motion / "annotations" / "instances.npz")
    assert list(data["frames"]) == [18, 19, 20, 21, 22]
    human = demo_assembler.sequence.human.id
    k = list(data["instance_ids"]).index(human)
    assert (data["amodal_pixels"][:, k] >= data["visible_pixels"][:, k]).all()
    floor = list(data["instance_ids"]).index(demo_assembler.instance("floor").id)
    assert (data["amodal_pixels"][:, floor] >= data["visible_pixels"][:, floor]).all()  # asked for with --amodal
    walls = list(data["instance_ids"]).index(demo_assembler.instance("walls").id)
    assert (data["amodal_pixels"][:, walls] == -1).all()  # static, not asked for
    # object_to_camera of a rigid object = world_to_camera @ its pose
    import json

    cams = {c["frame"]: np.array(c["world_to_camera"])
            for c in json.loads((rendered_motion / "camera.json").read_text())["frames"]}
    bottle = demo_assembler.instance("bottle")
    b = list(data["instance_ids"]).index(bottle.id)
    np.testing.assert_allclose(data["object_to_camera"][2, b], cams[20] @ bottle.world_from_object[20], atol=1e-4)
    # articulated parts: visible <= amodal, and the parts' visible pixels add up to the cabinet's
    cabinet = demo_assembler.instance("cabinet")
    c = list(data["instance_ids"]).index(cabinet.id)
    assert (data["part_visible_pixels"] <= data["part_amodal_pixels"]).all()
    mine = data["part_instance"] == cabinet.id
    np.testing.assert_array_equal(data["part_visible_pixels"][:, mine].sum(1), data["visible_pixels"][:, c])
    assert data["hand_visible_fraction"].shape == (5, 1, 2)  # frames, people, hands
    assert data["hand_person"].tolist() == [demo_assembler.sequence.human.id]
    assert ((data["hand_visible_fraction"] >= 0) & (data["hand_visible_fraction"] <= 1)).all()
    assert (rendered_motion / "camera_plan_visibility.json").is_file()


def test_export_coco_opens_with_pycocotools(rendered_motion, tmp_path, demo_assembler):
    import subprocess
    import sys

    from pycocotools.coco import COCO

    from render import read_exr

    out = tmp_path / "coco.json"
    result = subprocess.run([sys.executable, "-m", "render.cli", "export-coco", str(rendered_motion), "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    coco = COCO(str(out))
    assert len(coco.getImgIds()) == 5
    image = coco.loadImgs(coco.getImgIds())[2]
    meta = json.loads((rendered_motion / "meta.json").read_text())
    assert image["sequence"] == meta["sequence"] != rendered_motion.name  # the sequence's name, as the index says
    ids = read_exr(rendered_motion / "exr" / f"{image['frame']:06d}.exr")["instance"]
    anns = coco.loadAnns(coco.getAnnIds(imgIds=[image["id"]]))
    assert anns and {a["instance_id"] for a in anns} == set(np.unique(ids[ids > 0]).tolist())
    for ann in anns:
        np.testing.assert_array_equal(coco.annToMask(ann), ids == ann["instance_id"])
    human = [a for a in anns if a["instance_id"] == demo_assembler.sequence.human.id]
    assert human and len(human[0]["keypoints"]) == 51 and "amodal_segmentation" in human[0]
    assert coco.loadCats(human[0]["category_id"])[0]["name"] == "human"
    # keypoints: SMPL-X wrists in COCO pixel coordinates (OpenCV + 0.5)
    kp = np.load(rendered_motion / "annotations" / "keypoints.npz")
    i = list(kp["frames"]).index(image["frame"])
    from scenes.body.smplx_layout import JOINT_INDEX

    j = JOINT_INDEX["left_wrist"]
    if kp["visibility"][i, j] > 0:
        np.testing.assert_allclose(human[0]["keypoints"][27:29], kp["joints_2d"][i, j] + 0.5, atol=1e-4)
