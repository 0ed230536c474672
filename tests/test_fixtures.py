"""Integration tests on real inputs no one here wrote (../shared/fixtures). Skipped, with a
message, only where that folder is absent (a user's clone); CI always has it."""
import numpy as np
import pytest
import trimesh

from tests.conftest import CodeInPickle, FIXTURES, needs, write_yaml

TRUMANS = FIXTURES / "trumans"
SEGMENT = TRUMANS / "2023-02-12@22-16-01_smplx_results.pkl"
CABINET = FIXTURES / "partnet-mobility" / "40147" / "mobility.urdf"
pytestmark = needs(TRUMANS / "room.glb", TRUMANS / "test.glb", SEGMENT, CABINET, TRUMANS / "objects",
                   FIXTURES / "amass" / "amass_sample.npz")


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    from scenes.importers.trumans import import_trumans

    out = tmp_path_factory.mktemp("trumans")
    paths = import_trumans(SEGMENT, out, "standin", scene_mesh=TRUMANS / "room.glb", scene_id=75)
    return paths[0]


def test_import_segment_converts_to_z_up_and_tags_split(imported):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    seq = load_sequence(imported)
    assert seq.frames == 2660 and seq.manifest.split == "val" and seq.fps == 30
    assembler = SceneAssembler(seq)
    pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
    lo, hi = pts.min(0), pts.max(0)
    assert hi[2] - lo[2] < 4.5 and lo[2] > -0.5           # the room's height is along z now
    assert -4.5 < lo[1] < -3.9 and 3.7 < hi[1] < 4.3       # y-up z in [-4.0, 4.2] became y = −z
    for t in (0, 1300, 2659):
        joints = assembler.body(t).joints
        assert joints[15, 2] > joints[0, 2] > joints[7, 2]  # upright in z: head > pelvis > ankle
    labels = seq.labels()["instances"]
    names = {v["name"] for v in labels.values()}
    assert "scene/sofa_032.002" in names and len(names) == 13  # 12 glTF nodes + the human


def test_import_refuses_code_in_pickles(tmp_path):
    import pickle

    from scenes.errors import InputError
    from scenes.importers.trumans import import_trumans

    bad = tmp_path / "x_smplx_results.pkl"
    bad.write_bytes(pickle.dumps({"global_orient": CodeInPickle()}))
    with pytest.raises(InputError, match="refusing"):
        import_trumans(tmp_path, tmp_path / "out", "standin")


def test_room_glb_renders_textured(imported, tmp_path):
    from render import FrameRenderer, RenderSettings
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at

    assembler = SceneAssembler(load_sequence(imported))
    textured = [p for inst in assembler.instances for p in inst.parts if p.material.texture is not None]
    assert len(textured) >= 8 and all(p.uv is not None for p in textured)
    renderer = FrameRenderer(assembler, RenderSettings(width=96, height=72, spp=8, progress=False,
                                                       passes=("rgb", "instance")))
    cam = PinholeCamera(intrinsics_from_fov(96, 72, 80), look_at([0.0, -3.5, 1.6], [0.0, 0.5, 0.6]), 96, 72)
    rgb, gt = renderer.render(0, cam)
    assert len(np.unique(gt.instance)) >= 5
    assert np.isfinite(rgb).all() and rgb.mean() > 0.02
    # Texture detail: colour varies within a single instance.
    biggest = np.bincount(gt.instance.ravel())[1:].argmax() + 1
    assert rgb[gt.instance == biggest].std(axis=0).max() > 0.01


def test_room_glb_path_traces_every_piece_the_ground_truth_has(imported):
    """The room's pieces share textures, so its static parts are merged by material across
    instances: every pixel-centre ray must meet the same surface at the same distance in the RGB
    scene as in the ground truth (a merge that took them all from the first instance left most
    of the room out of the RGB)."""
    from render import FrameRenderer, RenderSettings
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from tests.conftest import assert_path_traced_geometry_is_the_ground_truths

    assembler = SceneAssembler(load_sequence(imported))
    renderer = FrameRenderer(assembler, RenderSettings(width=96, height=72, spp=1, progress=False, denoise="none",
                                                       passes=("rgb", "distance", "instance", "semantic")))
    cam = PinholeCamera(intrinsics_from_fov(96, 72, 80), look_at([0.0, -3.5, 1.6], [0.0, 0.5, 0.6]), 96, 72)
    _, gt = renderer.render(0, cam)
    assert len(np.unique(gt.instance)) >= 5
    assert_path_traced_geometry_is_the_ground_truths(renderer.rgb_scene, cam, gt)


def _trimesh_contact(mesh, points, normals, threshold, angle_deg):
    """Independent reference: trimesh's exact closest points and signed distance."""
    closest, dist, _ = trimesh.proximity.closest_point(mesh, points)
    inside = mesh.contains(points)
    vec = closest - points
    cos = np.einsum("ij,ij->i", normals, vec) / np.maximum(np.linalg.norm(vec, axis=1), 1e-12)
    return inside | ((dist <= threshold) & (cos > np.cos(np.radians(angle_deg))))


@pytest.mark.parametrize("name", ["table", "sofa", "basin", "bed"])
def test_contact_agrees_with_trimesh_on_watertight_objects(name, tmp_path):
    from annotate.contact import ContactAnnotator, ContactConfig
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    mesh = trimesh.load(TRUMANS / "objects" / f"{name}.obj", force="mesh")
    path = write_yaml(tmp_path / "s.yaml", {"name": name, "frames": 1, "static": [
        {"name": name, "class": "other", "mesh": str(TRUMANS / "objects" / f"{name}.obj")}]})
    annotator = ContactAnnotator(SceneAssembler(load_sequence(path)), ContactConfig(distance_threshold=0.02))
    rng = np.random.default_rng(0)
    surface, face = trimesh.sample.sample_surface(mesh, 3000, seed=1)
    offsets = rng.uniform(-0.04, 0.04, (3000, 1)) * mesh.face_normals[face]
    points = surface + offsets + rng.normal(scale=0.003, size=(3000, 3))
    normals = rng.normal(size=(3000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    ours = annotator.label(points, normals, 0).contact
    reference = _trimesh_contact(mesh, points, normals, 0.02, 60.0)
    assert (ours == reference).mean() > 0.995


def test_partnet_cabinet_loads_and_articulates(tmp_path):
    from scenes.assembler import SceneAssembler
    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    np.savez(tmp_path / "joints.npz", joint_0=np.array([0.0, 1.2]), joint_1=np.array([0.0, 0.3]))
    spec = {"name": "cab", "frames": 2, "articulated": [
        {"name": "cabinet", "class": "cabinet", "urdf": str(CABINET), "joints": "joints.npz", "scale": 0.6,
         "up": "y"}]}
    assembler = SceneAssembler(load_sequence(write_yaml(tmp_path / "s.yaml", spec)))
    cab = assembler.instance("cabinet")
    assert len(cab.parts) > 10 and any(p.material.texture is not None for p in cab.parts)
    moved = [np.abs(cab.part_transforms(1)[i] - cab.part_transforms(0)[i]).max() > 1e-6 for i in range(len(cab.parts))]
    assert any(moved) and not all(moved)  # door and drawer move, the body does not
    pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
    assert 0.5 < pts[:, 2].max() - pts[:, 2].min() < 2.0  # scaled to metres, standing along z
    np.savez(tmp_path / "joints.npz", joint_0=np.array([0.0, 2.0]), joint_1=np.array([0.0, 0.3]))
    with pytest.raises(InputError, match=r"joint_0.*frame 1"):
        load_sequence(tmp_path / "s.yaml")


@pytest.mark.parametrize("chair", ["office_chair.obj", "kitchen_chair_1.obj"])
def test_augmented_carried_chair_keeps_the_hand_contacts(demo_manifest, tmp_path, chair):
    """B.5 on real chair geometry: the chair rides with the right hand resting on its seat; at
    scales 0.8 and 1.3, >= 90 % of the original hand-contact vertices stay in contact in a
    re-annotation of the augmented sequence, and every event frame keeps the 3-vertex rule."""
    from annotate.augment.pipeline import augment_sequence
    from tests.carried_chair import write_carried_chair

    sequence = write_carried_chair(demo_manifest, TRUMANS / "objects" / chair, tmp_path / "seq", frames=8, start=30)
    for scale in (0.8, 1.3):
        _, report = augment_sequence(sequence, "chair", tmp_path / f"aug_{scale}", scale=scale)
        kept = report["contact_kept"]
        assert kept["events"] and kept["events"][0]["hand_contact_vertices_before"] > 8 * 50
        assert kept["kept_fraction"] >= 0.9, (scale, kept)
        assert all(e["frames_meeting_rule"] == e["event_frames"] for e in kept["events"])


def _draco_manifest(tmp_path, exclude=("CC_Base_Body",)):
    return write_yaml(tmp_path / "kitchen.yaml", {"name": "kitchen", "frames": 1, "static": [
        {"name": "scene", "class": "other", "mesh": str(TRUMANS / "test.glb"), "expand": True,
         "exclude": list(exclude)}]})


def test_draco_scene_loads_real_geometry_into_the_ground_truth(tmp_path):
    """The Draco-compressed TRUMANS scene: every node decodes to real geometry (not zeros) and
    a camera inside it sees the room in depth and ids."""
    from render import cast_ground_truth
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scenes.engines.ray_scenes import RayScenes

    seq = load_sequence(_draco_manifest(tmp_path))
    assert len(seq.instances) == 15  # 16 meshes, the skinned character excluded
    for inst in seq.instances:
        assert np.ptp(inst.parts[0].vertices, axis=0).max() > 0.01, inst.name
    assembler = SceneAssembler(seq)
    pts = np.vstack([v for _, _, v in assembler.world_parts(0)])
    centre = (pts.min(0) + pts.max(0)) / 2
    camera = PinholeCamera(intrinsics_from_fov(64, 48, 90), look_at(centre + [0, 0, 0.2], pts.min(0) * [1, 1, 0]), 64, 48)
    scenes = RayScenes(assembler)
    scenes.set_frame(0)
    gt = cast_ground_truth(scenes, camera)
    assert gt.alpha.mean() > 0.5 and len(np.unique(gt.instance[gt.instance > 0])) >= 2


def test_draco_without_a_decoder_is_an_input_error(tmp_path, monkeypatch):
    import sys

    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    monkeypatch.setitem(sys.modules, "DracoPy", None)  # import DracoPy now raises ImportError
    with pytest.raises(InputError, match="DracoPy") as info:
        load_sequence(_draco_manifest(tmp_path))
    assert "test.glb" in str(info.value)


def test_skinned_node_warns_unless_excluded(tmp_path, caplog):
    import logging

    from scenes.sequence.manifest import load_sequence

    with caplog.at_level(logging.WARNING):
        seq = load_sequence(_draco_manifest(tmp_path, exclude=()))
    assert len(seq.instances) == 16 and "CC_Base_Body" in caplog.text and "bind pose" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        load_sequence(_draco_manifest(tmp_path))
    assert "bind pose" not in caplog.text


def _amass_manifest(tmp_path, standin_path, **human):
    return write_yaml(tmp_path / "amass.yaml", {"name": "amass", "frames": 100, "fps": 30, "human": {
        "model": str(standin_path), "motion": str(FIXTURES / "amass" / "amass_sample.npz"), **human}})


def test_amass_smplh_motion_is_mapped_and_resampled_to_the_sequence_fps(tmp_path, standin_path, caplog):
    """SMPL+H (156 values, 120 fps) on a 30-fps sequence: body and hands map onto SMPL-X, jaw
    and eyes are zero, frame k is the file's frame 4k, its betas are refused with a warning."""
    import logging

    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    raw = np.load(FIXTURES / "amass" / "amass_sample.npz")
    with caplog.at_level(logging.WARNING):
        seq = load_sequence(_amass_manifest(tmp_path, standin_path))
    assert "SMPL+H" in caplog.text and "human.betas" in caplog.text
    p = seq.human.params
    np.testing.assert_allclose(p["global_orient"], raw["poses"][0:400:4, 0:3], atol=1e-9)
    np.testing.assert_allclose(p["body_pose"], raw["poses"][0:400:4, 3:66], atol=1e-9)
    np.testing.assert_allclose(p["right_hand_pose"], raw["poses"][0:400:4, 111:156], atol=1e-9)
    np.testing.assert_allclose(p["transl"], raw["trans"][0:400:4], atol=1e-12)
    assert not p["jaw_pose"].any() and not p["betas"].any()
    joints = SceneAssembler(seq).body_joints([0, 50, 99])
    assert (joints[:, 15, 2] > joints[:, 0, 2]).all() and (joints[:, 0, 2] > joints[:, 7, 2]).all()  # z-up


def test_amass_at_another_fps_without_resampling_is_refused(tmp_path, standin_path):
    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    with pytest.raises(InputError, match="120 fps") as info:
        load_sequence(_amass_manifest(tmp_path, standin_path, resample=False))
    assert "mocap_framerate" in str(info.value)


def test_manifest_betas_replace_the_smplh_ones(tmp_path, standin_path, caplog):
    """... and the log says so, not that they are unused; the 120 -> 30 fps resampling is
    reported at the default level (warnings)."""
    import logging

    from scenes.sequence.manifest import load_sequence

    with caplog.at_level(logging.WARNING):
        seq = load_sequence(_amass_manifest(tmp_path, standin_path, betas=[0.5] + [0.0] * 9))
    assert seq.human.params["betas"][0] == 0.5
    assert "not used" not in caplog.text and "resampled from 120 to 30 fps" in caplog.text


@pytest.mark.parametrize("frame_start, frames, field", [(90, 100, "human.frame_start"), (0, 200, "frames")])
def test_too_short_motion_blames_what_overruns_it(tmp_path, standin_path, frame_start, frames, field):
    """AMASS at 120 fps holds 125 frames at 30 fps: a start too late is the start's fault."""
    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    manifest = _amass_manifest(tmp_path, standin_path, frame_start=frame_start)
    data = __import__("yaml").safe_load(manifest.read_text())
    data["frames"] = frames
    write_yaml(manifest, data)
    with pytest.raises(InputError) as info:
        load_sequence(manifest)
    message = str(info.value)
    assert info.value.field == field and "amass.yaml" in message and "125 frames" in message and "\n" not in message


def test_open_partnet_parts_are_one_note_line_per_instance(tmp_path, caplog):
    """The PartNet cabinet's many open parts: one line naming the instance with a count, once
    per process and sequence (not every part's name on one line); an info note, not a warning
    (the winding-number inside test is robust to holes: nothing for a user to do, #30)."""
    import logging

    from annotate.contact import ContactAnnotator
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    np.savez(tmp_path / "joints.npz", joint_0=np.zeros(1), joint_1=np.zeros(1))
    spec = {"name": "cab", "frames": 1, "articulated": [
        {"name": "cabinet", "class": "cabinet", "urdf": str(CABINET), "joints": "joints.npz", "scale": 0.6, "up": "y"}]}
    assembler = SceneAssembler(load_sequence(write_yaml(tmp_path / "s.yaml", spec)))
    with caplog.at_level(logging.INFO, logger="annotate.contact"):
        first = ContactAnnotator(assembler)
        ContactAnnotator(assembler)
    records = [r for r in caplog.records if "watertight" in r.getMessage()]
    lines = [r.getMessage() for r in records]
    assert len(first.non_watertight) > 20 and len(lines) == 1 and records[0].levelno == logging.INFO
    assert lines[0].startswith(f"cabinet: {len(first.non_watertight)} of {len(assembler.instance('cabinet').parts)} part(s)")


def test_exclude_patterns_that_match_nothing_or_everything(tmp_path, caplog):
    """On the Draco kitchen: a pattern matching no node is a warning naming it (a typo would
    otherwise silently keep the character); one leaving no node is an error saying so."""
    import logging

    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    with caplog.at_level(logging.WARNING):
        seq = load_sequence(_draco_manifest(tmp_path, exclude=("CC_Base_Body", "CC_Base_Bdoy*")))
    assert len(seq.instances) == 15 and "'CC_Base_Bdoy*' matches none" in caplog.text
    assert "'CC_Base_Body' matches" not in caplog.text
    with pytest.raises(InputError, match="leaves none of its 16 node") as info:
        load_sequence(_draco_manifest(tmp_path, exclude=("*",)))
    assert "test.glb" in str(info.value) and "no triangles" not in str(info.value)


def test_augment_reports_what_ik_could_not_do_and_strict_fails_on_it(demo_manifest, tmp_path, capsys, caplog):
    """The real kitchen chair carried in the right hand. At 0.8 the wrist reaches its target
    (where the arm alone cannot, the spine joins the chain). At 0.4 the other hand cannot stay where it was: a warning names the joint and the
    frames, the report lists it, and --strict exits 1. The kept contact is the fraction of the
    original contact vertices, printed beside the 3-vertex rule."""
    import json
    import logging

    from render.cli import main
    from tests.carried_chair import write_carried_chair

    sequence = write_carried_chair(demo_manifest, TRUMANS / "objects" / "kitchen_chair_1.obj", tmp_path / "seq",
                                   frames=8, start=30)
    assert main(["augment", str(sequence), "--object", "chair", "--scale", "0.8", "--strict",
                 "--out", str(tmp_path / "reach")]) == 0
    report = json.loads((tmp_path / "reach" / "augment_report.json").read_text())
    assert report["unreached"] == [] and report["contact_kept"]["kept_fraction"] >= 0.95
    assert "% of the original hand-contact vertices" in capsys.readouterr().out
    with caplog.at_level(logging.WARNING):
        status = main(["augment", str(sequence), "--object", "chair", "--scale", "0.4", "--strict",
                       "--out", str(tmp_path / "far")])
    assert status == 1 and "--strict" in capsys.readouterr().err
    report = json.loads((tmp_path / "far" / "augment_report.json").read_text())
    assert [(m["joint"], m["role"]) for m in report["unreached"]] == [("left_wrist", "held")]
    assert report["unreached"][0]["frames"] == list(range(8)) and report["unreached"][0]["max_distance_m"] > 0.01
    assert "left_wrist moved off its original position" in caplog.text and "(0-7)" in caplog.text
