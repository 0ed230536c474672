"""The sequence format: loading, and bad input that must fail clearly (file/field/frame)."""
import numpy as np
import pytest

from scenes.errors import InputError
from scenes.io_utils import atomic_path
from scenes.sequence.manifest import load_sequence
from scenes.sequence.motion import save_motion
from tests.conftest import box_obj, write_yaml, zero_motion

FRAMES = 5


@pytest.fixture
def seq_dir(tmp_path, standin_path):
    box_obj(tmp_path / "box.obj", (0.2, 0.2, 0.2))
    np.save(tmp_path / "poses.npy", np.tile(np.eye(4), (FRAMES, 1, 1)))
    save_motion(tmp_path / "motion.npz", zero_motion(FRAMES))
    (tmp_path / "model.npz").symlink_to(standin_path)
    return tmp_path


def manifest(**changes):
    base = {"name": "t", "frames": FRAMES,
            "static": [{"name": "floor", "class": "floor", "mesh": "box.obj"}],
            "rigid": [{"name": "cup", "class": "cup", "mesh": "box.obj", "poses": "poses.npy"}],
            "human": {"model": "model.npz", "motion": "motion.npz"}}
    base.update(changes)
    return base


def test_valid_manifest_loads_with_stable_ids(seq_dir):
    seq = load_sequence(write_yaml(seq_dir / "s.yaml", manifest()))
    labels = seq.labels()
    assert labels["instances"] == {"1": {"name": "floor", "class": "floor"}, "2": {"name": "cup", "class": "cup"},
                                   "3": {"name": "human", "class": "human"}}
    assert labels["classes"]["0"] == "background" and labels["classes"]["21"] == "human"


def test_json_manifest_is_accepted(seq_dir):
    import json

    path = seq_dir / "s.json"
    path.write_text(json.dumps(manifest()))
    assert load_sequence(path).frames == FRAMES


@pytest.mark.parametrize("change, message", [
    ({"static": [{"name": "x", "class": "spaceship", "mesh": "box.obj"}]}, "unknown class 'spaceship'"),
    ({"static": [{"name": "x", "class": "floor", "mesh": "nope.obj"}]}, "nope.obj.*not found"),
    ({"frames": 7, "rigid": []}, r"motion.npz.*has 5 frames.*6"),
    ({"rigid": [{"name": "cup", "class": "cup", "mesh": "box.obj", "poses": "poses.npy", "colour": 1}]},
     r"rigid\[0\]\.colour"),
])
def test_bad_manifest_names_what_and_where(seq_dir, change, message):
    with pytest.raises(InputError, match=message):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest(**change)))


def test_pose_frame_count_mismatch_names_the_file(seq_dir):
    np.save(seq_dir / "poses.npy", np.tile(np.eye(4), (FRAMES + 2, 1, 1)))
    with pytest.raises(InputError, match=r"poses.npy.*has 7 frames"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest()))


def test_wrong_pose_shape_is_rejected(seq_dir):
    np.save(seq_dir / "poses.npy", np.zeros((FRAMES, 3, 3)))
    with pytest.raises(InputError, match=r"shape \(5, 3, 3\)"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest()))


def test_nan_in_motion_names_field_and_frame(seq_dir):
    motion = zero_motion(FRAMES)
    motion["body_pose"][3, 7] = np.nan
    save_motion(seq_dir / "motion.npz", motion)
    with pytest.raises(InputError, match=r"body_pose.*frame 3.*NaN"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest()))


def test_wrong_motion_width_is_rejected(seq_dir):
    motion = zero_motion(FRAMES, body_pose=np.zeros((FRAMES, 60)))
    save_motion(seq_dir / "motion.npz", motion)
    with pytest.raises(InputError, match=r"body_pose.*\(5, 60\)"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest()))


def test_mesh_with_zero_faces_is_rejected(seq_dir):
    (seq_dir / "empty.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="empty.obj"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest(static=[{"name": "e", "class": "other",
                                                                        "mesh": "empty.obj"}])))


def test_corrupt_glb_is_rejected(seq_dir):
    (seq_dir / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(InputError, match="bad.glb"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest(static=[{"name": "e", "class": "other",
                                                                        "mesh": "bad.glb"}])))


def test_urdf_joint_out_of_limits_names_joint_and_frame(seq_dir, demo_manifest):
    urdf = demo_manifest.parent / "assets" / "cabinet" / "cabinet.urdf"
    values = np.zeros(FRAMES); values[2] = 2.5
    np.savez(seq_dir / "joints.npz", door_hinge=values)
    spec = [{"name": "cab", "class": "cabinet", "urdf": str(urdf), "joints": "joints.npz"}]
    with pytest.raises(InputError, match=r"joints.npz.*door_hinge.*frame 2.*limits"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest(articulated=spec)))


def test_duplicate_instance_names_are_rejected(seq_dir):
    with pytest.raises(InputError, match="used twice"):
        load_sequence(write_yaml(seq_dir / "s.yaml", manifest(rigid=[
            {"name": "floor", "class": "cup", "mesh": "box.obj", "poses": "poses.npy"}])))


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_pose_track_encodings_agree(tmp_path):
    from scipy.spatial.transform import Rotation

    from scenes.sequence.pose_tracks import load_pose_track

    rot = Rotation.from_euler("xyz", np.random.default_rng(0).normal(size=(4, 3)))
    loc = np.random.default_rng(1).normal(size=(4, 3))
    mats = np.tile(np.eye(4), (4, 1, 1)); mats[:, :3, :3] = rot.as_matrix(); mats[:, :3, 3] = loc
    np.save(tmp_path / "m.npy", mats)
    q = rot.as_quat()  # xyzw
    np.save(tmp_path / "q.npy", np.concatenate([loc, q[:, [3, 0, 1, 2]]], 1))
    np.savez(tmp_path / "e.npz", location=loc, rotation_euler_xyz=rot.as_euler("xyz"))
    for name in ("q.npy", "e.npz"):
        np.testing.assert_allclose(load_pose_track(tmp_path / name), mats, atol=1e-9)
