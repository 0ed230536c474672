"""Motion augmentation (B.5): smoothness bounds (property tests), identity at scale 1, IK."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from annotate.augment import offsets as off
from annotate.augment.ik import effector_positions, solve_ccd
from scenes.body.smplx_layout import JOINT_INDEX

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@settings(max_examples=200, deadline=None)
@given(trajectory=arrays(np.float64, (60, 3), elements=finite), offset=arrays(np.float64, 3, elements=finite),
       contact=st.integers(0, 59), window=st.integers(1, 40))
def test_single_offset_respects_a4(trajectory, offset, contact, window):
    v = off.decayed_offset(offset, 60, contact, window)
    moved = trajectory + v
    step = np.linalg.norm(np.diff(moved, axis=0), axis=1)
    assert (step <= off.a4_bound(trajectory, np.linalg.norm(offset), window) + 1e-9).all()


@settings(max_examples=200, deadline=None)
@given(trajectory=arrays(np.float64, (60, 3), elements=finite), v1=arrays(np.float64, 3, elements=finite),
       v2=arrays(np.float64, 3, elements=finite), t1=st.integers(0, 59), t2=st.integers(0, 59),
       window=st.integers(2, 40))
def test_blended_offsets_respect_a13(trajectory, v1, v2, t1, t2, window):
    blended = off.blend([off.decayed_offset(v1, 60, t1, window), off.decayed_offset(v2, 60, t2, window)])
    step = np.linalg.norm(np.diff(trajectory + blended, axis=0), axis=1)
    bound = off.a13_bound(trajectory, np.linalg.norm(v1), np.linalg.norm(v2), window)
    assert (step <= bound + 1e-9).all()


def test_blend_is_the_norm_weighted_mean():
    a = np.array([[3.0, 0, 0]]); b = np.array([[0, 1.0, 0]])
    np.testing.assert_allclose(off.blend([a, b]), [[9 / 4, 1 / 4, 0]])
    np.testing.assert_allclose(off.blend([a, np.zeros((1, 3))]), a)


def test_ik_brings_the_wrist_within_a_centimetre(body_model):
    frames = 4
    rng = np.random.default_rng(0)
    params = {"global_orient": np.zeros((frames, 3)), "body_pose": rng.normal(size=(frames, 63)) * 0.1,
              "left_hand_pose": np.zeros((frames, 45)), "right_hand_pose": np.zeros((frames, 45)),
              "transl": np.zeros((frames, 3)), "betas": np.zeros(10)}
    wrist = JOINT_INDEX["right_wrist"]
    before = effector_positions(body_model, params)
    goal = before[:, wrist] + np.array([0.06, 0.08, -0.05])
    body_pose = solve_ccd(body_model, params, {"right_wrist": goal}, iterations=30, use_spine=False)
    after = effector_positions(body_model, params, body_pose)
    assert np.linalg.norm(after[:, wrist] - goal, axis=1).max() < 0.01
    # Joints off the right arm's chain stay where they were.
    left = JOINT_INDEX["left_wrist"]
    np.testing.assert_allclose(after[:, left], before[:, left], atol=1e-6)


def test_a_target_beyond_the_arm_is_reached_with_the_spine(body_model):
    """A wrist target past the arm's reach: the arm alone stops centimetres short; with the
    spine in the chain for those frames it gets there, the other hand held where it was."""
    frames = 3
    rng = np.random.default_rng(1)
    params = {"global_orient": np.zeros((frames, 3)), "body_pose": rng.normal(size=(frames, 63)) * 0.05,
              "left_hand_pose": np.zeros((frames, 45)), "right_hand_pose": np.zeros((frames, 45)),
              "transl": np.zeros((frames, 3)), "betas": np.zeros(10)}
    wrist, shoulder, left = (JOINT_INDEX[n] for n in ("right_wrist", "right_shoulder", "left_wrist"))
    before = effector_positions(body_model, params)
    reach = np.linalg.norm(before[:, wrist] - before[:, shoulder], axis=1).max()
    outward = before[:, wrist] - before[:, shoulder]
    goal = before[:, shoulder] + outward / np.linalg.norm(outward, axis=1, keepdims=True) * (reach + 0.12)
    arm_only = effector_positions(body_model, params, solve_ccd(body_model, params, {"right_wrist": goal},
                                                                use_spine=False))
    assert np.linalg.norm(arm_only[:, wrist] - goal, axis=1).min() > 0.05  # out of the arm's reach
    spine = effector_positions(body_model, params, solve_ccd(body_model, params, {"right_wrist": goal}))
    assert np.linalg.norm(spine[:, wrist] - goal, axis=1).max() < 0.002
    # Both arms stretched sideways: the left one cannot stay where it was; that is reported.
    from annotate.augment.pipeline import unreached_joints

    missed = unreached_joints({"right_wrist": goal}, before, spine)
    assert [(m["joint"], m["role"]) for m in missed] == [("left_wrist", "held")]
    arm_missed = unreached_joints({"right_wrist": goal}, before, arm_only)
    assert [(m["joint"], m["role"], m["frames"]) for m in arm_missed] == [("right_wrist", "target", [0, 1, 2])]
    assert arm_missed[0]["max_distance_m"] > 0.05


def test_ik_keeps_the_hands_world_orientation(body_model):
    """Hand vertices skinned by the wrist and fingers alone move by one translation (the wrist's
    offset) when the IK keeps the wrist's world rotation; without it they turn with the arm."""
    from scenes.body.smplx_layout import HAND_JOINT_SETS

    frames = 3
    rng = np.random.default_rng(1)
    params = {"global_orient": np.zeros((frames, 3)), "body_pose": rng.normal(size=(frames, 63)) * 0.1,
              "left_hand_pose": np.zeros((frames, 45)), "right_hand_pose": rng.normal(size=(frames, 45)) * 0.1,
              "transl": np.zeros((frames, 3)), "betas": np.zeros(10)}
    wrist = JOINT_INDEX["right_wrist"]
    goal = effector_positions(body_model, params)[:, wrist] + np.array([0.05, -0.07, 0.06])
    rigid = body_model.weights[:, list(HAND_JOINT_SETS["right"])].sum(1) > 0.9999

    def hand_motion(keep):
        pose = solve_ccd(body_model, params, {"right_wrist": goal}, keep_orientation=keep)
        kwargs = {k: params[k] for k in ("global_orient", "left_hand_pose", "right_hand_pose", "transl", "betas")}
        before = body_model.forward(body_pose=params["body_pose"], **kwargs).vertices[:, rigid]
        after = body_model.forward(body_pose=pose, **kwargs).vertices[:, rigid]
        moved = after - before
        return np.abs(moved - moved.mean(1, keepdims=True)).max()

    assert rigid.sum() > 100
    assert hand_motion(True) < 1e-3          # a translation (pose correctives bend it < 1 mm)
    assert hand_motion(False) > 1e-2         # the chain alone turns the hand


@pytest.fixture(scope="module")
def augmented(demo_manifest, tmp_path_factory):
    from annotate.augment.pipeline import augment_sequence

    out = tmp_path_factory.mktemp("aug")
    return augment_sequence(demo_manifest, "bottle", out / "scaled", scale=1.3), out


def test_scale_one_returns_the_original_motion_exactly(demo_manifest, tmp_path):
    from annotate.augment.pipeline import augment_sequence

    manifest, report = augment_sequence(demo_manifest, "bottle", tmp_path, scale=1.0)
    original = np.load(demo_manifest.parent / "assets" / "motion.npz")
    new = np.load(tmp_path / "motion_augmented.npz")
    for key in original.files:
        np.testing.assert_array_equal(new[key], original[key])
    assert all(e["offset_norm_max_m"] == 0 for e in report["events"])


def test_scaled_bottle_moves_the_hand_and_renders(augmented, demo_assembler):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    (manifest, report), out = augmented
    assert report["events"], "the demo's right hand holds the bottle"
    for event in report["events"]:
        if event["offset_norm_max_m"] > 0.005:
            assert event["distance_after_ik_m"]["max"] < 0.01 < event["distance_before_ik_m"]["max"]
    for step in report["steps"].values():
        assert len(step["step_m"]) == len(step["bound_m"]) == demo_assembler.frames - 1
        assert step["within_bound_fraction"] > 0.9 and step["max_excess_m"] < 0.01
    assert (manifest.parent / "augment_steps.png").is_file()
    new = SceneAssembler(load_sequence(manifest))
    old_bottle = demo_assembler.instance("bottle")
    new_bottle = new.instance("bottle")
    from scenes.conventions import transform_points

    def extent(inst):  # in object space, z-up (node transforms applied)
        return np.ptp(np.vstack([transform_points(p.node_transform, p.vertices) for p in inst.parts]), axis=0)

    np.testing.assert_allclose(extent(new_bottle), 1.3 * extent(old_bottle), rtol=1e-6)
    assert new.frames == demo_assembler.frames
