"""Train-ready outputs (#22) on a real TRUMANS segment in its textured room: the frame index
against the EXR and contact.npz, the loader against the files it reads."""
import multiprocessing

import numpy as np
import pytest

from tests.conftest import FIXTURES

pytestmark = pytest.mark.skipif(not FIXTURES.is_dir(), reason=f"real fixtures not found at {FIXTURES}")
TRUMANS = FIXTURES / "trumans"
SEGMENT = TRUMANS / "2023-02-12@22-16-01_smplx_results.pkl"
W, H = 64, 48
FRAMES = range(1200, 1206)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """The segment imported into the room (scene 75: the val split), frames 1200-1205 rendered
    from a fixed camera with contact, keypoints, SMPL-X, amodal masks and actions."""
    from render import RenderSettings, fixed_camera, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.converters.trumans import import_trumans
    from scenes.io_utils import write_json
    from scenes.pinhole import cameras_json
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
        pose = data["pose_cam"][i][None]
        transl = (data["trans_cam"][i] + data["cam_ext"][i][:3, 3])[None]
        joints = model.joints(pose[:, :3], pose[:, 3:66], pose[:, 75:120], pose[:, 120:165], transl,
                              betas=data["shape"][i], jaw_pose=pose[:, 66:69], leye_pose=pose[:, 69:72],
                              reye_pose=pose[:, 72:75], expression=data["expression"][i][None])[0].astype(np.float64)
        uvw = joints @ data["cam_int"][i].T
        np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], data["gtkps"][i][:, :2], atol=0.5)
        inside = ((data["gtkps"][i][:22, :2] >= 0) & (data["gtkps"][i][:22, :2] <= [W, H])).all(1)
        assert inside.sum() >= MIN_JOINTS_INSIDE
        # the box BEDLAM's trainer crops: centred on the inside joints, max side / 200 x 1.2
        pts = data["gtkps"][i][:22, :2][inside]
        np.testing.assert_allclose(data["center"][i], (pts.min(0) + pts.max(0)) / 2)
        assert data["scale"][i] == pytest.approx((pts.max(0) - pts.min(0)).max() / 200 * 1.2)
    crop = tmp_path / "hmr" / data["crop_imgname"][0]
    from PIL import Image

    assert Image.open(crop).size == (32, 32)
