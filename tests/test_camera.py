"""The B.7 camera: DP vs brute force, thresholds, wrap-around, spline, occlusion, active hand."""
import copy

import numpy as np
import pytest
import trimesh
import yaml

from camera.dp import brute_force, objective, viterbi, wrap
from camera.human_frame import human_frames, ring_positions
from camera.planner import (PlannerConfig, active_hand, hand_object_distances, plan_sequence,
                            thresholds_for)
from camera.trajectory import interpolate_angles, keyframe_indices
from scenes.assembler import SceneAssembler
from scenes.conventions import transform_points
from scenes.sequence.manifest import load_sequence
from scenes.body.smplx_layout import HAND_JOINT_SETS


@pytest.mark.parametrize("seed", range(12))
def test_viterbi_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    k, n = rng.integers(2, 5), rng.integers(2, 6)
    angles = np.sort(rng.uniform(-np.pi, np.pi, n))
    captures = rng.random((k, n)) < 0.5
    valid = rng.random((k, n)) < 0.8
    cw, rw = rng.uniform(0.1, 2), rng.uniform(0.1, 2)
    _, best = brute_force(angles, captures, valid, cw, rw)
    chosen, value = viterbi(angles, captures, valid, cw, rw)
    assert value == pytest.approx(best, abs=1e-9)
    assert value == pytest.approx(objective(chosen, angles, captures, cw, rw))
    has_valid = valid.any(axis=1)
    assert valid[np.arange(k), chosen][has_valid].all()


def test_all_invisible_keyframes_keep_the_camera_still():
    counts = np.zeros((4, 6), int)
    valid = np.ones((4, 6), bool)
    thresholds, captures = thresholds_for(counts, valid, 16, 0.75)
    assert not captures.any() and (thresholds == 12).all()
    chosen, value = viterbi(np.linspace(0, 2 * np.pi, 6, endpoint=False), captures, valid)
    assert len(set(chosen)) == 1 and value == 0.0


def test_threshold_is_lowered_so_one_proposal_captures():
    counts = np.array([[3, 5, 2], [16, 14, 0], [0, 0, 0]])
    valid = np.array([[True, True, True], [True, True, True], [True, True, True]])
    thresholds, captures = thresholds_for(counts, valid, 16, 0.75)
    assert thresholds.tolist() == [5, 12, 12]
    assert captures.tolist() == [[False, True, False], [True, True, False], [False, False, False]]


def test_rotation_cost_wraps_at_pi():
    angles = np.array([np.pi - 0.05, -np.pi + 0.05, 0.0])
    captures = np.array([[True, False, False], [False, True, False]])
    chosen, value = viterbi(angles, captures, np.ones((2, 3), bool), coverage_weight=1.0, rotation_weight=1.0)
    assert chosen.tolist() == [0, 1]
    assert value == pytest.approx(0.1 - 2.0)
    assert wrap(angles[1] - angles[0]) == pytest.approx(0.1)


def test_spline_passes_through_keyframes_without_jumping_at_pi():
    keys = keyframe_indices(100, 30)
    assert keys.tolist() == [0, 30, 60, 90, 99]
    angles = np.array([3.0, -3.1, 2.9, -3.0, 3.1])
    theta = interpolate_angles(keys, angles, 100)
    np.testing.assert_allclose(wrap(theta[keys] - angles), 0, atol=1e-12)
    assert np.abs(np.diff(theta)).max() < 0.05


def test_short_sequence_has_first_and_last_keyframe():
    assert keyframe_indices(20, 30).tolist() == [0, 19]
    assert keyframe_indices(1, 30).tolist() == [0]
    assert interpolate_angles(np.array([0]), np.array([1.0]), 1).tolist() == [1.0]


def test_active_hand_rule_at_the_threshold():
    assert active_hand({"left": 0.19, "right": 0.5}, 0.20) == "left"
    assert active_hand({"left": 0.21, "right": 0.30}, 0.20) == "right"
    assert active_hand({"left": 0.21, "right": 0.25}, 0.20) == "right"
    assert active_hand({"left": 0.05, "right": 0.01}, 0.20) == "right"


def test_hand_object_distance_matches_trimesh_closest_point(demo_assembler):
    for frame in (0, 25):
        joints = demo_assembler.body(frame).joints
        got = hand_object_distances(demo_assembler, frame, joints)
        for side, idx in HAND_JOINT_SETS.items():
            pts = joints[list(idx)]
            best = np.inf
            for inst in demo_assembler.instances:
                if not inst.dynamic:
                    continue
                for part, m in zip(inst.parts, inst.part_transforms(frame)):
                    mesh = trimesh.Trimesh(transform_points(m, part.vertices), part.faces, process=False)
                    best = min(best, trimesh.proximity.closest_point(mesh, pts)[1].min())
            assert got[side] == pytest.approx(best, abs=1e-5)


def test_plan_on_demo_is_consistent(demo_assembler):
    result = plan_sequence(demo_assembler, PlannerConfig(width=64, height_px=48, keyframe_interval=15))
    plan = result.plan
    assert plan["keyframes"] == [0, 15, 30, 39]
    for key in ("proposal_angles", "visible_counts", "valid", "active_hand", "thresholds", "captures",
                "chosen", "objective"):
        assert key in plan
    counts = np.array(plan["visible_counts"])
    assert counts.shape == (4, 20) and counts.max() > 0
    assert len(result.cameras) == demo_assembler.frames
    # Cameras sit 1.4 m above the floor, looking horizontally.
    for cam in result.cameras[::7]:
        assert cam.center[2] == pytest.approx(1.4)
        forward = cam.camera_to_world[:3, 2]
        assert abs(forward[2]) < 1e-9


def test_plan_for_sequence_shorter_than_keyframe_interval(demo_assembler):
    result = plan_sequence(demo_assembler, PlannerConfig(width=64, height_px=48, keyframe_interval=50))
    assert result.plan["keyframes"] == [0, 39]


def test_wall_between_proposal_and_hand_hides_the_hand(demo_manifest, tmp_path):
    """A wall lower than the camera, across the line from one proposal to the hand: the ring ray
    (at camera height) passes above it, so that proposal stays valid but sees no joint."""
    base = SceneAssembler(load_sequence(demo_manifest))
    cfg = PlannerConfig(width=64, height_px=48, keyframe_interval=100)
    joints = base.body_joints()
    origin, facing = human_frames(joints, cfg.facing_sigma)
    angles = np.linspace(0.0, 2 * np.pi, cfg.proposals, endpoint=False)
    before = np.array(plan_sequence(base, cfg).plan["visible_counts"])
    target = int(np.argmax(before[0]))
    eye = ring_positions(origin[:1], facing[:1], angles, cfg.radius, cfg.camera_height)[0, target]
    hand = joints[0, list(HAND_JOINT_SETS["right"])].mean(0)
    mid = eye + 0.4 * (hand - eye)
    direction = (hand - eye)[:2] / np.linalg.norm((hand - eye)[:2])
    wall = trimesh.creation.box(extents=[0.05, 1.4, 1.3])
    wall.apply_transform(trimesh.transformations.rotation_matrix(np.arctan2(direction[1], direction[0]), [0, 0, 1]))
    wall.apply_translation([mid[0], mid[1], 0.65])
    assert mid[2] < 1.3 < cfg.camera_height
    manifest = yaml.safe_load(demo_manifest.read_text())
    assets = demo_manifest.parent
    wall.export(tmp_path / "wall.obj")
    from scenes.sequence.manifest import absolute_paths

    scene = copy.deepcopy(manifest)
    absolute_paths(scene, assets)
    scene["static"].append({"name": "occluder", "class": "wall", "mesh": "wall.obj"})
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scene))
    walled = SceneAssembler(load_sequence(tmp_path / "s.yaml"))
    plan = plan_sequence(walled, cfg).plan
    after = np.array(plan["visible_counts"])
    assert before[0, target] > 0
    assert plan["valid"][0][target]
    assert after[0, target] == 0


def test_vectorised_cameras_equal_look_at():
    from camera.trajectory import cameras_along
    from camera.pinhole import intrinsics_from_fov, look_at

    rng = np.random.default_rng(0)
    origin = np.c_[rng.normal(size=(5, 2)), np.zeros(5)]
    facing, theta, radius = rng.uniform(-3, 3, 5), rng.uniform(-3, 3, 5), rng.uniform(1, 2, 5)
    cams = cameras_along(origin, facing, theta, radius, 1.4, intrinsics_from_fov(64, 48, 60), 64, 48)
    for t, cam in enumerate(cams):
        a = facing[t] + theta[t]
        eye = origin[t] + [radius[t] * np.cos(a), radius[t] * np.sin(a), 1.4]
        np.testing.assert_allclose(cam.world_to_camera, look_at(eye, [origin[t, 0], origin[t, 1], 1.4]), atol=1e-12)
