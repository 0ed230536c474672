"""The TRUMANS released layout (concatenated arrays), built here in the documented format."""
import numpy as np
import pytest
import trimesh

from scenes.errors import InputError
from scenes.sequence.manifest import load_sequence
from scenes.sequence.pose_tracks import load_pose_track
from scenes.importers.trumans import import_trumans, split_for
from tests.conftest import CodeInPickle


def write_release(root, object_name="bottle_01", segment_name="seg_a"):
    """A release in the documented layout with a chosen object and first-segment name."""
    root.mkdir(parents=True, exist_ok=True)
    return _write_release(root, object_name=object_name, segment_name=segment_name)


def _write_release(root, frames=(4, 3), object_name="bottle_01", segment_name="seg_a"):
    total = sum(frames)
    rng = np.random.default_rng(0)
    np.save(root / "human_pose.npy", rng.normal(size=(total, 63)) * 0.1)
    np.save(root / "human_orient.npy", np.zeros((total, 3)))
    np.save(root / "human_transl.npy", rng.normal(size=(total, 3)))
    np.save(root / "left_hand_pose.npy", np.zeros((total, 45)))
    np.save(root / "right_hand_pose.npy", np.zeros((total, 45)))
    names = np.array([segment_name] * frames[0] + ["seg_b"] * frames[1])
    np.save(root / "seg_name.npy", names)
    np.save(root / "frame_id.npy", np.concatenate([np.arange(f)[::-1] for f in frames]))  # out of order
    np.save(root / "scene_flag.npy", np.array([0] * frames[0] + [1] * frames[1]))
    np.save(root / "scene_list.npy", np.array(["scene_005", "scene_095"]))
    np.save(root / "action_label.npy", np.zeros((total, 10), bool))
    (root / "Object_all" / "Object_pose").mkdir(parents=True)
    (root / "Object_all" / "Object_mesh").mkdir(parents=True)
    trimesh.creation.box(extents=[0.1, 0.2, 0.1]).export(root / "Object_all" / "Object_mesh" / "bottle_01.obj")
    track = {object_name: {"location": np.tile([1.0, 2.0, 3.0], (frames[0], 1)),
                           "rotation": np.zeros((frames[0], 3))}}
    arr = np.empty((), dtype=object)
    arr[()] = track
    if "/" not in segment_name and segment_name not in (".", ".."):
        np.save(root / "Object_all" / "Object_pose" / f"{segment_name}.npy", arr, allow_pickle=True)
    return names


def test_release_layout_imports_each_segment_with_split_and_z_up(tmp_path):
    root = tmp_path / "trumans"
    root.mkdir()
    _write_release(root)
    paths = import_trumans(root, tmp_path / "out", "standin")
    assert [p.parent.name for p in paths] == ["seg_a", "seg_b"]
    a, b = (load_sequence(p) for p in paths)
    assert (a.frames, a.manifest.split, a.manifest.scene_id) == (4, "train", 5)
    assert (b.frames, b.manifest.split) == (3, "test")
    # Frames were sorted by frame_id: the stored rows were reversed.
    transl = np.load(root / "human_transl.npy")[:4][::-1]
    np.testing.assert_allclose(a.human.params["transl"], transl)
    # Object poses: y-up location (1, 2, 3) -> z-up (1, -3, 2).
    poses = load_pose_track(paths[0].parent / "pose_bottle_01.npy")
    np.testing.assert_allclose(poses[0, :3, 3], [1.0, -3.0, 2.0])
    assert a.instances[0].class_name == "bottle"


def test_release_with_bad_row_count_names_the_array(tmp_path):
    root = tmp_path / "trumans"
    root.mkdir()
    _write_release(root)
    np.save(root / "human_transl.npy", np.zeros((5, 3)))
    with pytest.raises(InputError, match="human_transl.npy.*5 rows"):
        import_trumans(root, tmp_path / "out", "standin")


def test_object_pose_pickles_with_code_are_refused(tmp_path):
    root = tmp_path / "trumans"
    root.mkdir()
    _write_release(root)

    arr = np.empty((), dtype=object)
    arr[()] = {"bottle_01": CodeInPickle()}
    np.save(root / "Object_all" / "Object_pose" / "seg_a.npy", arr, allow_pickle=True)
    with pytest.raises(InputError, match="seg_a.npy.*refusing"):
        import_trumans(root, tmp_path / "out", "standin")


def test_split_table_is_b2_and_configurable():
    assert [split_for(i) for i in (1, 70, 71, 80, 85, 91, 100, None)] == \
        ["train", "train", "val", "val", "none", "test", "test", "none"]
    assert split_for(85, {"val": (81, 90)}) == "val"


def test_a_release_of_a_sequence_without_rigid_objects_still_has_the_folders_the_trainer_lists(tmp_path):
    """The demo without its bottle: export-trumans writes Object_chairs/Object/ (TrumansDataset
    lists it at start-up: FileNotFoundError without it) and the Object_all folders, empty, and
    object_flag has no object."""
    import os

    import yaml

    from render import RenderSettings, export_trumans, render_sequence
    from scenes.demo import write_demo_sequence

    manifest = write_demo_sequence(tmp_path / "demo", frames=4)
    data = yaml.safe_load(manifest.read_text())
    data["rigid"] = []
    manifest.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    render_sequence(manifest, out, RenderSettings(width=32, height=24, spp=1, denoise="none", progress=False,
                                                  video=False, passes=("depth", "instance")))
    release = tmp_path / "release"
    export_trumans(out, release, progress=False)
    assert os.listdir(release / "Object_chairs" / "Object") == []  # what TrumansDataset does first
    assert (release / "Object_all" / "Object_mesh").is_dir() and (release / "Object_all" / "Object_pose").is_dir()
    assert (np.load(release / "object_flag.npy") == -1).all()
