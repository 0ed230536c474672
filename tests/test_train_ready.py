"""Train-ready outputs (#22) on a real TRUMANS segment in its textured room: the frame index
against the EXR and contact.npz, the loader against the files it reads."""
import multiprocessing

import numpy as np
import pytest

from tests.conftest import FIXTURES, needs

TRUMANS = FIXTURES / "trumans"
SEGMENT = TRUMANS / "2023-02-12@22-16-01_smplx_results.pkl"
pytestmark = needs(TRUMANS / "room.glb", SEGMENT, TRUMANS / "objects" / "kitchen_chair_1.obj",
                   TRUMANS / "objects" / "sofa.obj")
W, H = 64, 48
FRAMES = range(1200, 1206)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """The segment imported into the room (scene 75: the val split), frames 1200-1205 rendered
    from a fixed camera with contact, keypoints, SMPL-X, amodal masks and actions."""
    from render import RenderSettings, fixed_camera, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.importers.trumans import import_trumans
    from scenes.io_utils import write_json
    from camera.pinhole import cameras_json
    from scenes.sequence.manifest import load_sequence

    root = tmp_path_factory.mktemp("train_ready")
    manifest = import_trumans(SEGMENT, root / "seq", "standin", scene_mesh=TRUMANS / "room.glb", scene_id=75)[0]
    assembler = SceneAssembler(load_sequence(manifest))
    camera = root / "camera.json"
    write_json(camera, cameras_json({0: fixed_camera(assembler, W, H)}))
    settings = RenderSettings(width=W, height=H, spp=1, denoise="none", progress=False, video=False,
                              passes=("rgb", "depth", "normal", "instance", "semantic", "contact", "part", "alpha",
                                      "amodal"))
    out = root / "out"
    render_sequence(manifest, out, settings, frames=FRAMES, camera_file=camera, assembler=assembler)
    return out, assembler


def test_index_counts_are_the_exr_and_contact_files(rendered):
    from render import build_index, read_exr, read_index

    out, assembler = rendered
    path, count = build_index(out, progress=False)
    rows = read_index(out)
    assert path.name == "index.parquet" and count == len(FRAMES) == len(rows)
    with np.load(out / "annotations" / "contact.npz") as contact:
        contact_frames = list(contact["frames"])
        touched = contact["contact_instance"]
    with np.load(out / "annotations" / "keypoints.npz") as kp:
        visibility = kp["visibility"]
    vertex_part = assembler.body_model.vertex_part  # from the model, not from the file
    from scenes.body.smplx_layout import HAND_JOINT_SETS, PART_NAMES

    labels = assembler.sequence.labels()["instances"]
    for row in rows:
        t = row["frame"]
        assert row["split"] == "val" and row["sequence"] == assembler.sequence.name
        ids = read_exr(out / "exr" / f"{t:06d}.exr")["instance"]
        expected = {int(i): int((ids == i).sum()) for i in np.unique(ids) if i > 0}
        assert dict(zip(row["visible_instances"], row["visible_pixels"])) == expected
        assert row["visible_classes"] == [labels[str(i)]["class"] for i in row["visible_instances"]]
        k = contact_frames.index(t)
        pairs = {}
        for v in np.flatnonzero(touched[k] >= 0):
            key = (PART_NAMES[vertex_part[v] - 1], int(touched[k][v]))
            pairs[key] = pairs.get(key, 0) + 1
        assert {(p["part"], p["instance"]): p["vertices"] for p in row["contact_pairs"]} == pairs
        assert row["contact_instances"] == sorted({i for _, i in pairs})
        for side, joints in HAND_JOINT_SETS.items():
            assert row[f"hand_visible_{side}"] == pytest.approx(np.mean(visibility[k][list(joints)] == 2))
    assert any(row["contact_pairs"] for row in rows)  # the segment touches something in these frames


def _sample(args):
    dataset, i = args
    item = dataset[i]
    return item["frame"], item["instance"], item["depth"]


def test_loader_reads_what_the_files_hold_and_selects_through_the_index(rendered):
    from render import build_index, open_dataset, read_exr

    out, assembler = rendered
    build_index(out, progress=False)
    ds = open_dataset(out)
    assert len(ds) == len(FRAMES)
    with np.load(out / "annotations" / "keypoints.npz") as kp, \
            np.load(out / "annotations" / "smplx_camera.npz") as smplx:
        for i in (0, len(ds) - 1):
            item = ds[i]
            t = int(item["frame"])
            exr = read_exr(out / "exr" / f"{t:06d}.exr")
            np.testing.assert_array_equal(item["depth"], exr["depth.Z"])
            np.testing.assert_array_equal(item["instance"], exr["instance"])
            np.testing.assert_array_equal(item["normal"][..., 2], exr["normal.Z"])
            row = list(kp["frames"]).index(t)
            np.testing.assert_array_equal(item["keypoints_2d"], kp["joints_2d"][row])
            np.testing.assert_array_equal(item["smplx"]["body_pose"], smplx["body_pose"][row])
            np.testing.assert_array_equal(item["K"], smplx["K"][row])
            np.testing.assert_array_equal(item["world_to_camera"], smplx["world_to_camera"][row])
            assert item["rgb"].shape == (H, W, 3) and item["rgb"].dtype == np.uint8
    amodal = open_dataset(out, fields=("amodal", "instance"))[0]
    human = next(int(k) for k, v in assembler.sequence.labels()["instances"].items() if v["class"] == "human")
    assert human in amodal["amodal"] and (amodal["amodal"][human] >= (amodal["instance"] == human)).all()
    # map-style across processes, as a DataLoader's workers use it: the same values
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        parallel = pool.map(_sample, [(ds, i) for i in range(len(ds))])
    for i, (t, ids, depth) in enumerate(parallel):
        np.testing.assert_array_equal(ids, ds[i]["instance"])
        np.testing.assert_array_equal(depth, ds[i]["depth"])
    # select through the index: the same frames as filtering its rows by hand
    from render import read_index

    rows = read_index(out)
    want = [r["frame"] for r in rows if r["split"] == "val" and r["contact_instances"]]
    picked = ds.select(split="val", where=lambda r: bool(r["contact_instances"]))
    assert [int(picked[i]["frame"]) for i in range(len(picked))] == want and want
    assert len(ds.select(split="train")) == 0


def _batchable(value, where):
    """PyTorch's default_collate rules without torch: str, numbers, and numpy arrays or scalars
    of a numeric or bool dtype (its np_str_obj_array_pattern refuses [SaUO]), dicts of them."""
    if isinstance(value, dict):
        for k, v in value.items():
            _batchable(v, f"{where}.{k}")
    elif isinstance(value, (np.ndarray, np.generic)):
        assert value.dtype.kind not in "SaUO", f"{where}: {value.dtype} (default_collate refuses it)"
    else:
        assert isinstance(value, (str, int, float, bool)), f"{where}: {type(value).__name__}"


def test_every_default_field_batches_with_a_default_collate(rendered):
    """The README's `DataLoader(ds, num_workers=8)`: every default field of two frames batches
    (the SMPL-X gender came as a 0-d <U7 array, which default_collate refuses): checked by its
    rules, and by torch's own default_collate where torch is installed."""
    from render import open_dataset

    out, _ = rendered
    ds = open_dataset(out)
    samples = [ds[0], ds[1]]
    assert isinstance(samples[0]["smplx"]["gender"], str)
    for sample in samples:
        _batchable(sample, "ds[i]")
        for key in ("instance", "semantic", "part", "contact"):
            if key in sample:  # ids as int64 (torch's uint32 has no arithmetic nor cross_entropy)
                assert sample[key].dtype == np.int64, key
        for key, value in sample.items():
            assert not isinstance(value, np.ndarray) or value.flags.writeable, key  # torch warns on read-only
    try:
        from torch.utils.data import default_collate
    except ImportError:
        return
    batch = default_collate(samples)
    assert batch["smplx"]["gender"] == [samples[0]["smplx"]["gender"]] * 2


def bedlam_reprojection(model, data, i):
    """(55, 2) pixels of row i of a BEDLAM label file: SMPL-X posed from pose_cam, shape and
    trans_cam + cam_ext's translation (as BEDLAM's trainer forms it), projected with cam_int."""
    pose = data["pose_cam"][i][None]
    transl = (data["trans_cam"][i] + data["cam_ext"][i][:3, 3])[None]
    joints = model.joints(pose[:, :3], pose[:, 3:66], pose[:, 75:120], pose[:, 120:165], transl,
                          betas=data["shape"][i], jaw_pose=pose[:, 66:69], leye_pose=pose[:, 69:72],
                          reye_pose=pose[:, 72:75], expression=data["expression"][i][None])[0].astype(np.float64)
    uvw = joints @ data["cam_int"][i].T
    return uvw[:, :2] / uvw[:, 2:]


def test_hmr_labels_repose_onto_their_keypoints(rendered, tmp_path):
    """BEDLAM's labels: SMPL-X posed from pose_cam, shape and trans_cam (+ cam_ext's
    translation, as its trainer forms it) and projected with cam_int lands on gtkps."""
    from render import export_hmr
    from render.export.hmr import MIN_JOINTS_INSIDE

    out, assembler = rendered
    written = export_hmr(out, tmp_path / "hmr", crop=32)
    (path, count), = written.items()
    assert path.parent.name == "val" and count > 0
    with np.load(path) as labels:
        data = {k: labels[k] for k in labels.files}
    assert data["pose_cam"].shape == (count, 165) and data["gtkps"].shape == (count, 55, 3)
    assert set(data["gender"]) <= {"m", "f", "n"} and all((out / name).is_file() for name in data["imgname"])
    model = assembler.body_model
    for i in range(count):
        np.testing.assert_allclose(bedlam_reprojection(model, data, i), data["gtkps"][i][:, :2], atol=0.5)
        inside = ((data["gtkps"][i][:22, :2] >= 0) & (data["gtkps"][i][:22, :2] <= [W, H])).all(1)
        assert inside.sum() >= MIN_JOINTS_INSIDE
        # the box BEDLAM's trainer crops: centred on the inside joints, max side / 200 x 1.2
        pts = data["gtkps"][i][:22, :2][inside]
        np.testing.assert_allclose(data["center"][i], (pts.min(0) + pts.max(0)) / 2)
        assert data["scale"][i] == pytest.approx((pts.max(0) - pts.min(0)).max() / 200 * 1.2)
    crop = tmp_path / "hmr" / data["crop_imgname"][0]
    from PIL import Image

    assert Image.open(crop).size == (32, 32)


def test_hmr_person_rule_is_bedlams_label_writer(rendered, tmp_path):
    """A person is kept where at least 8 of its 22 body joints lie inside [0, W] x [0, H]
    (BEDLAM's df_full_body_smplx_bedlam2.py; no occlusion rule), whatever their visibility;
    the flags move the thresholds. Checked against keypoints.npz frame by frame."""
    from render import export_hmr
    from render.export.hmr import MIN_JOINTS_INSIDE, MIN_JOINTS_VISIBLE

    assert (MIN_JOINTS_INSIDE, MIN_JOINTS_VISIBLE) == (8, 0)
    out, _ = rendered
    with np.load(out / "annotations" / "keypoints.npz") as kp:
        uv, vis, frames = kp["joints_2d"][:, :22].astype(np.float64), kp["visibility"][:, :22], list(kp["frames"])
    inside = ((uv >= 0) & (uv <= [W, H])).all(-1).sum(1)
    visible = (vis == 2).sum(1)
    for n_inside, n_visible in ((8, 0), (12, 0), (22, 0), (8, 12)):
        expected = [int(t) for t, a, b in zip(frames, inside, visible) if a >= n_inside and b >= n_visible]
        try:
            written = export_hmr(out, tmp_path / f"hmr_{n_inside}_{n_visible}", min_joints_inside=n_inside,
                                 min_joints_visible=n_visible)
        except Exception as exc:  # nothing to export is its own error
            assert not expected and "no frame to export" in str(exc)
            continue
        (path, _), = written.items()
        with np.load(path) as labels:
            assert [int(t) for t in labels["frame"]] == expected, (n_inside, n_visible)


def _rasterise(vertices, faces, K, width, height):
    """(H, W) bool: pixel centres (integer coordinates, OpenCV) inside a projected triangle,
    either winding (a second method to Mitsuba's rays: plain 2D point-in-triangle tests)."""
    uvw = vertices @ K.T
    uv = uvw[:, :2] / uvw[:, 2:]
    tri = uv[faces]
    lo, hi = np.ceil(tri.min(1)).astype(int), np.floor(tri.max(1)).astype(int)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [width - 1, height - 1])
    keep = (uvw[faces][:, :, 2] > 0).all(1) & (lo <= hi).all(1)  # triangles that hold a pixel centre
    mask = np.zeros((height, width), bool)
    for (a, b, c), (x0, y0), (x1, y1) in zip(tri[keep], lo[keep], hi[keep]):
        ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        p = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
        d = [(q[0] - p[:, 0]) * (r[1] - p[:, 1]) - (q[1] - p[:, 1]) * (r[0] - p[:, 0])
             for q, r in ((a, b), (b, c), (c, a))]
        inside = ((d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)) | ((d[0] <= 0) & (d[1] <= 0) & (d[2] <= 0))
        mask[ys.ravel()[inside], xs.ravel()[inside]] = True
    return mask


def test_bop_models_posed_by_their_ground_truth_match_the_masks(demo_manifest, tmp_path):
    """A real TRUMANS kitchen chair carried through the demo: each BOP model (PLY, mm) posed
    with cam_R_m2c, cam_t_m2c and rasterised covers its mask/ (IoU >= 0.99); scene_gt_info by
    bop_toolkit's calc_gt_info formulas, checked on objects the frame cuts: px_count_all and
    bbox_obj over the whole silhouette on its 3W x 3H canvas (rasterised here, a second method),
    visib_fract = px_count_visib / px_count_all, boxes [x, y, x_max - x_min, y_max - y_min];
    visible masks of two objects never overlap."""
    import json

    import trimesh
    from PIL import Image

    from render import RenderSettings, export_bop, fixed_camera, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.io_utils import write_json
    from camera.pinhole import cameras_json, intrinsics_from_fov, look_at, PinholeCamera
    from scenes.sequence.manifest import load_sequence
    from tests.carried_chair import write_carried_chair

    manifest = write_carried_chair(demo_manifest, TRUMANS / "objects" / "kitchen_chair_1.obj", tmp_path / "seq",
                                   frames=4, start=30)
    assembler = SceneAssembler(load_sequence(manifest))
    chair = assembler.instance("chair").world_from_object[0][:3, 3]
    camera = tmp_path / "camera.json"
    write_json(camera, cameras_json({0: PinholeCamera(intrinsics_from_fov(W, H, 60), look_at(chair + [-1.6, -1.6, 0.8],
                                                                                               chair), W, H)}))
    out = tmp_path / "out"
    render_sequence(manifest, out, RenderSettings(width=W, height=H, spp=1, denoise="none", progress=False,
                                                  video=False, passes=("rgb", "depth", "instance", "amodal")),
                    camera_file=camera, annotate=False)
    written = export_bop(out, tmp_path / "bop")
    (scene, annotations), = written.items()
    assert annotations >= 4
    info = json.loads((tmp_path / "bop" / "models" / "models_info.json").read_text())
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt_info = json.loads((scene / "scene_gt_info.json").read_text())
    cams = json.loads((scene / "scene_camera.json").read_text())
    cut = 0
    for image, objects in gt.items():
        K = np.array(cams[image]["cam_K"]).reshape(3, 3)
        K_canvas = K + [[0, 0, W], [0, 0, H], [0, 0, 0]]
        visible_union = np.zeros((H, W), int)
        for k, (obj, meta) in enumerate(zip(objects, gt_info[image])):
            model = trimesh.load(tmp_path / "bop" / "models" / f"obj_{obj['obj_id']:06d}.ply", process=False)
            assert model.vertex_normals.shape == model.vertices.shape
            lo = model.vertices.min(0)
            assert np.allclose(lo, [info[str(obj["obj_id"])][f"min_{a}"] for a in "xyz"])
            R, t = np.array(obj["cam_R_m2c"]).reshape(3, 3), np.array(obj["cam_t_m2c"])
            posed = model.vertices @ R.T + t  # mm, camera frame
            raster = _rasterise(posed, np.asarray(model.faces), K, W, H)
            mask = np.asarray(Image.open(scene / "mask" / f"{int(image):06d}_{k:06d}.png")) > 0
            visib = np.asarray(Image.open(scene / "mask_visib" / f"{int(image):06d}_{k:06d}.png")) > 0
            iou = (raster & mask).sum() / max((raster | mask).sum(), 1)
            assert iou >= 0.99, (image, obj["obj_id"], iou)
            canvas = _rasterise(posed, np.asarray(model.faces), K_canvas, 3 * W, 3 * H)
            assert (canvas[H:2 * H, W:2 * W] == raster).all()
            assert abs(meta["px_count_all"] - canvas.sum()) <= max(2, 0.01 * canvas.sum()), (image, meta)
            ys, xs = np.nonzero(canvas)
            box = [xs.min() - W, ys.min() - H, xs.max() - xs.min(), ys.max() - ys.min()]
            assert np.abs(np.array(meta["bbox_obj"]) - box).max() <= 1, (meta["bbox_obj"], box)
            vy, vx = np.nonzero(visib)
            assert meta["bbox_visib"] == [vx.min(), vy.min(), vx.max() - vx.min(), vy.max() - vy.min()]
            assert meta["px_count_visib"] == visib.sum() and meta["px_count_all"] >= mask.sum()
            assert meta["visib_fract"] == pytest.approx(visib.sum() / meta["px_count_all"])
            cut += meta["px_count_all"] > mask.sum()
            assert not (visib & ~mask).any()
            visible_union += visib
        assert visible_union.max() <= 1
    assert cut > 0  # the frame's edge cuts an object somewhere: the case calc_gt_info counts apart
    depth = np.asarray(Image.open(scene / "depth" / f"{int(next(iter(gt))):06d}.png"))
    assert depth.dtype == np.uint16 and depth.max() > 0


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    """The real TRUMANS segment beside a watertight TRUMANS sofa, a TRUMANS kitchen chair
    sliding beside it, 50 frames rendered (ground truth only) and exported as a release."""
    import yaml

    from render import RenderSettings, export_trumans, fixed_camera, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.importers.trumans import import_trumans
    from scenes.io_utils import write_json
    from camera.pinhole import cameras_json
    from scenes.sequence.manifest import load_sequence

    root = tmp_path_factory.mktemp("release")
    manifest = import_trumans(SEGMENT, root / "seq", "standin", scene_mesh=TRUMANS / "objects" / "sofa.obj",
                              scene_id=12)[0]
    data = yaml.safe_load(manifest.read_text())
    frames = data["frames"]
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, :3, 3] = np.stack([1.2 + 0.001 * np.arange(frames), np.full(frames, 0.0), np.full(frames, -0.8)], 1)
    poses[:, :3, :3] = [[[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
                        for a in 0.002 * np.arange(frames)]  # y-up track: a turn about the vertical
    np.save(manifest.parent / "chair.npy", poses)
    data["rigid"] = [{"name": "kitchen_chair", "class": "rigid_chair", "up": "y", "poses": "chair.npy",
                      "mesh": str(TRUMANS / "objects" / "kitchen_chair_1.obj")}]
    manifest.write_text(yaml.safe_dump(data))
    assembler = SceneAssembler(load_sequence(manifest))
    camera = root / "camera.json"
    write_json(camera, cameras_json({0: fixed_camera(assembler, 32, 24)}))
    out = root / "render"
    render_sequence(manifest, out, RenderSettings(width=32, height=24, progress=False, video=False,
                                                  passes=("depth", "instance")),
                    frames=range(1200, 1250), camera_file=camera, assembler=assembler)
    report = export_trumans(out, root / "Data_release", progress=False)
    return root / "Data_release", assembler, report


def test_release_imports_back_into_the_sequence(release, tmp_path):
    """import-trumans of the export gives back the motion (joints within 1e-5 m) and the
    chair's poses (within 1e-6)."""
    from scenes.assembler import SceneAssembler
    from scenes.importers.trumans import import_trumans
    from scenes.sequence.manifest import load_sequence

    data_release, original, report = release
    (name, segment), = report["segments"].items()
    assert segment["frames"] == 50 and not segment["body_differs"]
    back = SceneAssembler(load_sequence(import_trumans(data_release, tmp_path / "back", "standin")[0]))
    assert back.frames == 50
    for t in (0, 17, 49):
        np.testing.assert_allclose(back.body(t).joints, original.body(1200 + t).joints, atol=1e-5)
    chair_back, chair = back.instance("kitchen_chair"), original.instance("kitchen_chair")
    np.testing.assert_allclose(chair_back.world_from_object, chair.world_from_object[1200:1250], atol=1e-6)
    scene = np.load(data_release / "scene_list.npy")
    assert list(scene) == sorted(scene) and np.load(data_release / "scene_flag.npy").max() < len(scene)


def test_release_occupancy_is_the_inside_test(release):
    """Scene/<name>.npy against trimesh's inside test of the (watertight) sofa, y-up, at
    voxel centres in and around it."""
    import trimesh

    from scenes.conventions import Y_UP_TO_Z_UP

    data_release, original, _ = release
    (scene_file,) = sorted((data_release / "Scene").iterdir())
    grid = np.load(scene_file)
    assert grid.shape == (300, 100, 400) and grid.dtype == bool and grid.any()
    static = [(part, vertices) for inst, part, vertices in original.world_parts(0) if not inst.dynamic]
    offsets = np.cumsum([0] + [len(v) for _, v in static[:-1]])
    world = np.vstack([v for _, v in static])
    faces = np.vstack([part.faces + o for (part, _), o in zip(static, offsets)])
    # the sequence's z-up world turned to the release's y-up one
    mesh_y = trimesh.Trimesh(world @ np.linalg.inv(Y_UP_TO_Z_UP)[:3, :3].T, faces, process=True)
    assert mesh_y.is_watertight  # so trimesh's ray-parity inside test is exact
    rng = np.random.default_rng(3)
    lo, hi = mesh_y.bounds
    size = np.array([6.0, 2.0, 8.0]) / np.array(grid.shape)
    index = np.floor((rng.uniform(lo - 0.05, hi + 0.05, (3000, 3)) - [-3.0, 0.0, -4.0]) / size).astype(int)
    index = np.clip(index, 0, np.array(grid.shape) - 1)
    centres = [-3.0, 0.0, -4.0] + (index + 0.5) * size
    np.testing.assert_array_equal(grid[tuple(index.T)], mesh_y.contains(centres))


def test_a_window_read_with_the_trainers_rules(release):
    """A 16-frame window at step 3 as TrumansDataset.__getitem__ forms it: canonicalised and
    normalised joints in [-1, 1], the chair's points placed row-vector style (<= 9000, padded),
    a scene flag into the sorted Scene/ listing, (16, 10) action labels."""
    import os
    import pickle

    from render.export.trumans import canonical_window
    from scenes.conventions import Y_UP_TO_Z_UP

    data_release, original, _ = release
    load = lambda name: np.load(data_release / f"{name}.npy", allow_pickle=False)  # noqa: E731
    starts, joints, orient = load("idx_start"), load("human_joints"), load("human_orient")
    assert list(starts) == list(range(50 - 45)) and joints.shape == (50, 24, 3)
    norm = np.load(data_release / "norm.npy", allow_pickle=True).item()["(16, 3)"]
    flags, mats = load("object_flag"), load("object_mat")
    assert flags.shape == (50, 35) and mats.shape == (50, 5, 4, 4)
    objects = [np.load(data_release / "Object_chairs" / "Object" / f) for f in
               sorted(os.listdir(data_release / "Object_chairs" / "Object"))]
    for idx in starts:
        window = canonical_window(joints, orient, idx)
        normalised = -1 + 2 * (window - norm[0]) / (norm[1] - norm[0])
        assert normalised.shape == (16, 24, 3) and normalised.min() >= -1 - 1e-6 and normalised.max() <= 1 + 1e-6
        points = np.concatenate([objects[k] @ mats[idx][slot][:3, :3] + mats[idx][slot][:3, 3]
                                 for k, slot in enumerate(flags[idx]) if slot >= 0])
        assert len(points) <= 9000
        padded = np.pad(points, ((0, 9000 - len(points)), (0, 0)))
        assert padded.shape == (9000, 3)
        # the placed points lie on the chair where the sequence has it (back in its z-up world)
        chair_world = np.vstack([v for inst, _, v in original.world_parts(1200 + idx) if inst.name == "kitchen_chair"])
        points_z = points @ Y_UP_TO_Z_UP[:3, :3].T
        assert (points_z.min(0) >= chair_world.min(0) - 1e-4).all() and (points_z.max(0) <= chair_world.max(0) + 1e-4).all()
    assert load("scene_flag")[starts[0]] < len(os.listdir(data_release / "Scene"))
    assert load("action_label")[starts[0]: starts[0] + 48: 3].shape == (16, 10)
    with open(data_release / "smplx_result" / f"{load('seg_name')[0]}_smplx_results.pkl", "rb") as fh:
        params = pickle.load(fh)
    np.testing.assert_array_equal(params["global_orient"], orient[load("seg_name") == load("seg_name")[0]])


def test_release_append_adds_an_augmented_copy_and_recomputes_the_windows(release, tmp_path):
    """--append: a second segment (named as `augment` names its copies) joins the release as
    `<segment>_augment1`; idx_start and norm.npy cover both; a clash is refused."""
    import shutil

    import yaml

    from render import RenderSettings, export_trumans, render_sequence
    from render.export.trumans import canonical_window
    from scenes.errors import InputError

    data_release, original, report = release
    copy = tmp_path / "Data_release"
    shutil.copytree(data_release, copy)
    (base,) = report["segments"]
    manifest = original.sequence.path
    data = yaml.safe_load(manifest.read_text())
    data["name"] = f"{data['name']}_aug_kitchen_chair"
    augmented = manifest.parent / "augmented.yaml"
    augmented.write_text(yaml.safe_dump(data))
    out = tmp_path / "render"
    render_sequence(augmented, out, RenderSettings(width=32, height=24, progress=False, video=False,
                                                   passes=("depth", "instance")),
                    frames=range(1300, 1350), camera_file=data_release.parent / "camera.json")
    export_trumans(out, copy, append=True, progress=False)
    seg = np.load(copy / "seg_name.npy")
    assert list(dict.fromkeys(seg)) == [base, f"{base}_augment1"] and len(seg) == 100
    starts = np.load(copy / "idx_start.npy")
    assert list(starts) == list(range(5)) + list(range(50, 55))
    joints, orient = np.load(copy / "human_joints.npy"), np.load(copy / "human_orient.npy")
    lo, hi = np.load(copy / "norm.npy", allow_pickle=True).item()["(16, 3)"]
    windows = np.stack([canonical_window(joints, orient, s) for s in starts]).reshape(-1, 3)
    np.testing.assert_allclose([lo, hi], [windows.min(0), windows.max(0)], rtol=1e-6, atol=1e-6)
    flags = np.load(copy / "object_flag.npy")
    assert (flags[:, list(np.load(copy / "object_list.npy")).index("kitchen_chair")] == 0).all()
    with pytest.raises(InputError, match="already"):
        export_trumans(out, copy, append=True, progress=False)


def test_demo_actions_gender_and_pickles_in_the_release(demo_manifest, tmp_path):
    """The demo's four actions ("walk", "reach", "lift bottle", "open cabinet"): "lift bottle"
    sets the "bottle" column by the word rule (before: all zeros), every action's spans are in
    Actions/<seg>.txt under its own name, an --action-map entry overrides; the pickles say the
    body's gender (neutral, not "male") and name only numpy globals that numpy 1.23 has."""
    import pickletools

    from render import RenderSettings, export_trumans, render_sequence
    from render.export.trumans import trumans_label
    from scenes.importers.trumans import TRUMANS_ACTIONS
    from scenes.sequence.manifest import load_sequence

    assert trumans_label("lift bottle") == TRUMANS_ACTIONS.index("bottle")
    assert trumans_label("lie down on the sofa") == TRUMANS_ACTIONS.index("lie down")
    assert trumans_label("walk") is None and trumans_label("walk", {"walk": "squat"}) == TRUMANS_ACTIONS.index("squat")
    out = tmp_path / "render"
    render_sequence(demo_manifest, out, RenderSettings(width=32, height=24, progress=False, video=False,
                                                       passes=("depth",)))
    sequence = load_sequence(demo_manifest)
    names, labels = sequence.action_names, np.asarray(sequence.action_labels)
    report = export_trumans(out, tmp_path / "release", progress=False, action_map={"open cabinet": "book"})
    (seg, entry), = report["segments"].items()
    assert entry["action_labels"] == {"walk": None, "reach": None, "lift bottle": "bottle", "open cabinet": "book"}
    action_label = np.load(tmp_path / "release" / "action_label.npy")
    for name, column in (("lift bottle", "bottle"), ("open cabinet", "book")):
        expected = labels[:, names.index(name)]
        assert expected.any()
        np.testing.assert_array_equal(action_label[:, TRUMANS_ACTIONS.index(column)], expected)
    lines = (tmp_path / "release" / "Actions" / f"{seg}.txt").read_text().splitlines()
    for k, name in enumerate(names):  # every action's runs, by its own name
        on = np.flatnonzero(np.diff(np.concatenate([[0], labels[:, k] > 0, [0]])))
        assert sorted(l for l in lines if l.endswith("\t" + name)) == \
            sorted(f"{a}\t{b - 1}\t{name}" for a, b in zip(on[::2], on[1::2])), name
    pickles = list((tmp_path / "release").rglob("*.pkl"))
    assert pickles
    for path in pickles + [tmp_path / "release" / "norm.npy"] + list((tmp_path / "release").rglob("Object_pose/*.npy")):
        raw = path.read_bytes()
        raw = raw[raw.index(b"\x80"):] if path.suffix == ".npy" else raw  # past the .npy header
        stack, memo, globals_named = [], {}, set()
        for op, arg, _ in pickletools.genops(raw):
            if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE"):
                stack.append(arg)
            elif op.name == "MEMOIZE":
                memo[len(memo)] = stack[-1] if stack else None
            elif op.name in ("BINGET", "LONG_BINGET", "GET"):
                stack.append(memo.get(arg))
            elif op.name == "STACK_GLOBAL":
                globals_named.add(f"{stack[-2]}.{stack[-1]}")
            elif op.name == "GLOBAL":
                globals_named.add(arg.replace(" ", "."))
        assert globals_named <= {"numpy.array", "numpy.ndarray"}, (path, globals_named)
    with open(next((tmp_path / "release" / "smplx_result").glob("*.pkl")), "rb") as fh:
        import pickle

        params = pickle.load(fh)
    assert params["gender"] == sequence.manifest.human.gender == "neutral"
    assert isinstance(params["global_orient"], np.ndarray) and params["global_orient"].flags.writeable
