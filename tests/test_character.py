"""Rigged characters driven by the SMPL-X motion (scenes/character/): the fixture rigs (Mixamo's
Soldier.glb, the Character Creator 4 rig in TRUMANS' test.glb), each naming convention on a
synthetic rig, retargeting against the SMPL-X joints on real motions (AMASS, the TRUMANS
segment), skinning against an independent glTF skinning, and bad rigs."""
import json
import struct

import numpy as np
import pytest

from scenes.body.smplx_layout import JOINT_INDEX, JOINT_NAMES, PARENTS
from scenes.character.bone_maps import CHARACTER_CREATOR, MIXAMO, UNREAL, VRM, VRM_1_THUMB, detect_bone_map
from scenes.character.gltf_skin import load_skin
from scenes.character.retarget import Retarget
from scenes.character.skinning import skin_vertices
from scenes.errors import InputError
from scenes.sequence.motion import load_motion
from tests.conftest import FIXTURES, fixture_file, needs
from tests.rig_builder import write_rig

SOLDIER = FIXTURES / "characters" / "Soldier.glb"
CC_RIG = FIXTURES / "trumans" / "test.glb"
ROOM = FIXTURES / "trumans" / "room.glb"     # a glTF with no skin
CHAIR = FIXTURES / "trumans" / "objects" / "kitchen_chair_1.obj"
FEET = {JOINT_INDEX[f"{side}_{j}"] for side in ("left", "right") for j in ("ankle", "foot")}
MOTIONS = {"amass": FIXTURES / "amass" / "amass_sample.npz",
           "trumans": FIXTURES / "trumans" / "2023-02-12@22-16-01_smplx_results.pkl"}


@pytest.fixture(scope="module")
def rest(body_model):
    return body_model.rest_joints(np.zeros(10)).astype(np.float64)


@pytest.fixture(scope="module", params=sorted(MOTIONS))
def motion(request, body_model):
    """(world rotations, joints, its name, its parameters) of a real motion on the stand-in body,
    30 fps (the AMASS one resampled: 125 frames; the TRUMANS segment every 4th frame)."""
    m = load_motion(fixture_file(MOTIONS[request.param]), fps=30)
    step = 1 if request.param == "amass" else 4
    params = {k: m[k][::step] for k in ("global_orient", "body_pose", "left_hand_pose", "right_hand_pose", "transl")}
    return (*body_model.joint_frames(**params, betas=np.zeros(10)), request.param, params)


@pytest.mark.parametrize("path, convention, mapped", [pytest.param(SOLDIER, "mixamo", 49, marks=needs(SOLDIER)),
                                                       pytest.param(CC_RIG, "character_creator", 55, marks=needs(CC_RIG))])
def test_the_fixture_rigs_conventions_are_detected(path, convention, mapped):
    skin = load_skin(path)
    bone_map, found = detect_bone_map(skin)
    assert found == convention and len(bone_map) == mapped
    assert skin.joint_names[bone_map[JOINT_INDEX["left_wrist"]]] in ("mixamorig:LeftHand", "CC_Base_L_Hand")


def _names(table, prefix=""):
    return {JOINT_INDEX[joint]: prefix + bone for joint, bone in table.items()}


@pytest.mark.parametrize("case", ["mixamo unprefixed", "mixamo numbered prefix", "character creator", "unreal",
                                  "vrm 0.x", "vrm 1.0"])
def test_each_convention_maps_every_bone_it_names(tmp_path, rest, case):
    """A synthetic rig named by each convention: every SMPL-X joint the table names maps to
    the bone of that name, and nothing else."""
    table = {"mixamo unprefixed": MIXAMO, "mixamo numbered prefix": MIXAMO, "character creator": CHARACTER_CREATOR,
             "unreal": UNREAL, "vrm 0.x": VRM, "vrm 1.0": {**VRM, **VRM_1_THUMB}}[case]
    names = _names(table, "mixamorig7:" if case == "mixamo numbered prefix" else "")
    if case.startswith("vrm"):  # VRM names bones in its extension; the nodes' own names are arbitrary
        order = sorted(names)
        bones = {table[JOINT_NAMES[j]]: order.index(j) for j in order}
        extensions = ({"VRM": {"humanoid": {"humanBones": [{"bone": b, "node": n} for b, n in bones.items()]}}}
                      if case == "vrm 0.x" else {"VRMC_vrm": {"humanoid": {"humanBones": {b: {"node": n}
                                                                                         for b, n in bones.items()}}}})
        names = {j: f"node_{j}" for j in names}
        path = write_rig(tmp_path / "rig.glb", rest, names, extensions=extensions)
    else:
        path = write_rig(tmp_path / "rig.glb", rest, names)
    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    assert {j: skin.joint_names[k] for j, k in bone_map.items()} == names


def test_an_explicit_bones_map_overrides_what_is_detected(tmp_path, rest):
    names = _names(MIXAMO)
    names[JOINT_INDEX["head"]] = "HeadTop_Custom"
    skin = load_skin(write_rig(tmp_path / "rig.glb", rest, names))
    with pytest.raises(InputError, match="lacks the bone for SMPL-X 'head'"):
        detect_bone_map(skin)
    bone_map, _ = detect_bone_map(skin, {"head": "HeadTop_Custom"})
    assert skin.joint_names[bone_map[JOINT_INDEX["head"]]] == "HeadTop_Custom"


def _bone_angles_deg(x, joints, bone_map):
    """Per mapped bone (joint and mapped parent), the largest angle over frames between the rig's
    bone and SMPL-X's."""
    out = {}
    for j, k in bone_map.items():
        if PARENTS[j] >= 0 and PARENTS[j] in bone_map:
            a, b = x[:, k] - x[:, bone_map[PARENTS[j]]], joints[:, j] - joints[:, PARENTS[j]]
            cos = np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
            out[JOINT_NAMES[j]] = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())
    return out


@pytest.mark.parametrize("path", [pytest.param(SOLDIER, marks=needs(SOLDIER)), pytest.param(CC_RIG, marks=needs(CC_RIG))],
                         ids=["mixamo", "character_creator"])
def test_retargeted_rig_follows_the_smplx_joints(path, rest, motion):
    """After the fit every mapped joint is on the SMPL-X joint (mean ≤ 1 cm, max ≤ 3 cm, wrists
    ≤ 5 mm) and every mapped bone points along SMPL-X's (≤ 3°); without the fit the bones still
    point along SMPL-X's, at the rig's own lengths."""
    world_rot, joints = motion[:2]
    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    _, x = Retarget(skin, bone_map, rest, "skeleton").pose(world_rot, joints)
    error = np.stack([np.linalg.norm(x[:, k] - joints[:, j], axis=1) for j, k in bone_map.items()])
    assert error.mean(1).max() <= 0.01 and error.max() <= 0.03
    for wrist in ("left_wrist", "right_wrist"):
        assert np.linalg.norm(x[:, bone_map[JOINT_INDEX[wrist]]] - joints[:, JOINT_INDEX[wrist]], axis=1).mean() <= 0.005
    assert max(_bone_angles_deg(x, joints, bone_map).values()) <= 3.0
    _, kept = Retarget(skin, bone_map, rest, "none").pose(world_rot, joints)
    assert max(_bone_angles_deg(kept, joints, bone_map).values()) <= 3.0
    assert np.linalg.norm(kept - x, axis=2).max() > 0.02  # its own proportions: not the fitted skeleton


def _glb_accessor(doc, blob, index):
    """An accessor decoded the plain way (struct offsets, numpy), independent of gltf_skin.py."""
    accessor = doc["accessors"][index]
    view = doc["bufferViews"][accessor["bufferView"]]
    dtype = {5126: "<f4", 5123: "<u2", 5121: "u1", 5125: "<u4"}[accessor["componentType"]]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[accessor["type"]]
    start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    stride = view.get("byteStride", np.dtype(dtype).itemsize * width)
    return np.stack([np.frombuffer(blob, dtype, width, start + i * stride) for i in range(accessor["count"])])


@needs(SOLDIER)
def test_skinning_equals_an_independent_gltf_skinning():
    """The Soldier's body under random joint world matrices G: sum of w x G x IBM x v computed
    from the file's bytes here equals skin_vertices within 1e-6 m."""
    data = SOLDIER.read_bytes()
    json_length = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20:20 + json_length])
    blob = data[20 + json_length + 8:]
    primitive = doc["meshes"][0]["primitives"][0]
    v = _glb_accessor(doc, blob, primitive["attributes"]["POSITION"]).astype(np.float64)
    j = _glb_accessor(doc, blob, primitive["attributes"]["JOINTS_0"]).astype(np.int64)
    w = _glb_accessor(doc, blob, primitive["attributes"]["WEIGHTS_0"]).astype(np.float64)
    w /= w.sum(1, keepdims=True)
    ibm = _glb_accessor(doc, blob, doc["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    world = np.tile(np.eye(4), (len(ibm), 1, 1))
    world[:, :3, :3] = Rotation.random(len(ibm), random_state=4).as_matrix() * 0.01
    world[:, :3, 3] = rng.normal(size=(len(ibm), 3))
    expected = np.einsum("vk,vkab,vb->va", w, (world @ ibm)[j], np.c_[v, np.ones(len(v))])[:, :3]
    skin = load_skin(SOLDIER)
    got = skin_vertices(skin.meshes[0], (world @ skin.inverse_bind)[None, :, :3])[0]
    assert np.abs(got - expected).max() <= 1e-6


@needs(SOLDIER)
def test_the_rest_pose_turns_an_a_pose_rig_into_the_t_pose(rest):
    """At SMPL-X's rest pose the fitted Soldier's arm bones point along SMPL-X's T-pose arms,
    whatever its bind pose (the rest correction)."""
    skin = load_skin(SOLDIER)
    bone_map, _ = detect_bone_map(skin)
    _, x = Retarget(skin, bone_map, rest, "none").pose(np.tile(np.eye(3), (1, 55, 1, 1)), rest[None])
    angles = _bone_angles_deg(x, rest[None], bone_map)
    assert angles["left_elbow"] <= 0.1 and angles["right_wrist"] <= 0.1


def _ancestors_and_self(parents, k):
    out = []
    while k >= 0:
        out.append(k)
        k = parents[k]
    return out


def _rebound_in_a_pose(skin, bone_map, degrees=45):
    """The same rig bound in A-pose: its arms lowered `degrees` at the shoulders by its own skin
    (its bind pose posed, then taken as the new bind), meshes and inverse bind matrices both; and
    (J,) which bones moved (the shoulders' and every bone under them)."""
    import dataclasses

    from scenes import exact_math
    from scenes.character.gltf_skin import CharacterSkin
    from scenes.character.retarget import _axis_angle

    bind = skin.bind
    position = bind[:, :3, 3]

    def at(name):
        return position[bone_map[JOINT_INDEX[name]]]
    up = at("head") - at("pelvis")
    up /= np.linalg.norm(up)
    forward = np.cross(up, at("left_shoulder") - at("right_shoulder"))
    forward /= np.linalg.norm(forward)
    moves = np.tile(np.eye(4), (len(bind), 1, 1))
    moved = np.zeros(len(bind), bool)
    for side in ("left", "right"):
        shoulder = bone_map[JOINT_INDEX[f"{side}_shoulder"]]
        arm = at(f"{side}_wrist") - position[shoulder]
        turn = min((_axis_angle(forward, s * np.radians(degrees)) for s in (1, -1)), key=lambda r: (r @ arm) @ up)
        move = np.eye(4)
        move[:3, :3], move[:3, 3] = turn, position[shoulder] - turn @ position[shoulder]
        under = np.array([shoulder in _ancestors_and_self(skin.parents, k) for k in range(len(bind))])
        moves[under], moved = move, moved | under
    meshes = [dataclasses.replace(mesh, vertices=skin_vertices(mesh, moves[None, :, :3])[0]) for mesh in skin.meshes]
    return CharacterSkin(skin.file, skin.joint_names, skin.parents, exact_math.inverse_affine(moves @ bind), meshes), moved


# An A-pose bind against the T-pose bind of the same rig, posed by the same motion: the bound
# stated in docs/characters.md (measured on the Soldier: 3.2 cm at most, 99 % within 1.1 cm).
A_POSE_MAX_M, A_POSE_P99_M = 0.04, 0.015


@needs(SOLDIER)
def test_an_a_pose_bind_poses_within_the_stated_bound_of_the_t_pose_bind(rest, motion, body_model):
    """The Soldier re-bound in A-pose and driven by a real motion against itself in T-pose: the
    posed meshes lie within A_POSE_MAX_M everywhere and A_POSE_P99_M for 99 % of the vertex
    positions, and what differs is at the shoulders (linear blend skinning's turn there and
    back again is not the identity): skin with no weight on an arm bone is the same to a
    millimetre."""
    skin = load_skin(SOLDIER)
    bone_map, _ = detect_bone_map(skin)
    a_posed, moved = _rebound_in_a_pose(skin, bone_map)
    posed = []
    for bound in (skin, a_posed):
        matrices, _ = Retarget(bound, bone_map, rest, body_feet=body_model.rest_feet(np.zeros(10))).pose(
            motion[0], motion[1])
        posed.append(np.concatenate([skin_vertices(mesh, matrices) for mesh in bound.meshes], 1))
    apart = np.linalg.norm(posed[0] - posed[1], axis=2)
    assert apart.max() <= A_POSE_MAX_M and np.percentile(apart, 99) <= A_POSE_P99_M, (apart.max(), np.percentile(apart, 99))
    touched = np.concatenate([(np.isin(mesh.joints, np.flatnonzero(moved)) & (mesh.weights > 0)).any(1)
                              for mesh in skin.meshes])
    assert apart[:, ~touched].max() <= 0.001  # skin on no arm bone: the same


@pytest.mark.parametrize("case, needle", [
    ("non-humanoid", "not a humanoid rig"), ("no weights", "a skin with no weights"), ("missing bone", "names bone"),
    ("no skin", "has no skin"), ("two skins", "choose one"),
])
def test_a_bad_rig_is_one_error_naming_the_file(tmp_path, rest, case, needle):
    if case == "no skin":
        path = fixture_file(ROOM)
    else:
        names = {j: f"bone{j}" for j in range(55)} if case == "non-humanoid" else _names(MIXAMO)
        path = write_rig(tmp_path / "rig.glb", rest, names, weights=case != "no weights",
                         skins=2 if case == "two skins" else 1)
    with pytest.raises(InputError, match=needle) as info:
        skin = load_skin(path)
        detect_bone_map(skin, {"head": "NoSuchBone"} if case == "missing bone" else None)
    assert path.name in str(info.value)


@needs(CC_RIG)
def test_every_twist_bone_stays_on_its_limb_and_takes_its_share_of_smplx_twist(rest, motion, body_model):
    """Each CC twist bone (forearm, upper arm, thigh, calf, neck) through the motion, a deep knee
    bend among its frames: its limb's bind direction, turned by the bone's Δ, is the posed limb
    (<= 1 degree: a twist bone only twists), and its twist about the limb is its stated share of
    SMPL-X's own twist of the next joint down the limb, split in SMPL-X's rest frame."""
    from scenes.character.retarget import twist_angle

    world_rot = motion[0]
    skin = load_skin(CC_RIG)
    bone_map, _ = detect_bone_map(skin)
    retarget = Retarget(skin, bone_map, rest)
    delta = retarget.rotations(world_rot)
    knee = JOINT_INDEX["left_knee"]
    bend = np.degrees(np.arccos(np.clip((np.trace(np.swapaxes(world_rot[:, JOINT_INDEX["left_hip"]], 1, 2) @
                                                  world_rot[:, knee], axis1=1, axis2=2) - 1) / 2, -1, 1)))
    index = {name: k for k, name in enumerate(skin.joint_names)}
    assert {"CC_Base_L_ThighTwist01", "CC_Base_L_ForearmTwist01", "CC_Base_L_UpperarmTwist01"} <= set(
        skin.joint_names[k] for k in retarget.twists)
    fractions = set()
    for k, (limb, child, axis, fraction) in retarget.twists.items():
        joint, child_joint = retarget.joint_of[limb], retarget.joint_of[child]
        limb_rot = world_rot[:, joint]
        posed_axis = limb_rot @ axis
        bind_axis = np.linalg.solve(retarget.rest_linear[k], axis)  # the limb's direction in the aligned bind pose
        turned = delta[:, k] @ retarget.stretches[k] @ bind_axis
        turned /= np.linalg.norm(turned, axis=1, keepdims=True)
        off_axis = np.degrees(np.arccos(np.clip((turned * posed_axis).sum(1), -1, 1)))
        assert off_axis.max() <= 1.0, (skin.joint_names[k], off_axis.max())
        smplx_twist = twist_angle(np.swapaxes(limb_rot, 1, 2) @ world_rot[:, child_joint], axis)
        own = twist_angle(np.swapaxes(limb_rot, 1, 2) @ delta[:, k] @ retarget.frames[k].T, axis)
        np.testing.assert_allclose(own, fraction * smplx_twist, atol=1e-5)
        fractions.add(round(fraction, 3))
    assert len(fractions) > 1
    if motion[2] == "trumans":
        assert bend.max() > 120  # the TRUMANS segment's crouch


def _rig_fixtures():
    return [pytest.param(SOLDIER, marks=needs(SOLDIER), id="mixamo"),
            pytest.param(CC_RIG, marks=needs(CC_RIG), id="character_creator")]


# The bound on a rest correction, stated in the README: a T-posed rig at SMPL-X's T-pose needs
# small turns on its trunk and legs (a spine curved unlike SMPL-X's: up to 17 degrees on the
# fixtures); hands, thumbs and feet keep their rig's own anatomy (wrists 35, thumbs 28).
TRUNK_CORRECTION_DEG = 20
ANY_CORRECTION_DEG = 40
TRUNK = ("pelvis", "spine1", "spine2", "spine3", "neck", "head", "left_hip", "right_hip", "left_knee", "right_knee")


def _correction_deg(matrix):
    return float(np.degrees(np.arccos(np.clip((np.trace(matrix) - 1) / 2, -1, 1))))


# The largest move the unfold (scenes/character/unfold.py) may make to keep every face on its
# side at the rest pose, stated in docs/characters.md: about a face across (the fixtures: 0.9 cm on
# the Soldier, whose faces are 1.2 cm across, 0.3 cm on the CC body).
UNFOLD_MOVE_BOUND_M = 0.015


@pytest.mark.parametrize("path", _rig_fixtures())
def test_rest_corrections_are_small_and_no_face_flips_at_the_rest_pose(path, rest, body_model):
    """Every mapped bone's rest correction within the stated bound (the pelvis's was 139 degrees
    on the CC rig, from a sum of its children's directions that nearly cancels); at SMPL-X's
    rest pose no face turns over against the bind pose (normals from the posed and bind
    vertices, computed here), where the rig's own bind vertices skinned the same way turn
    faces over (28 of the Soldier's, 43 of the CC body's): the unfold moves vertices by at most
    UNFOLD_MOVE_BOUND_M, and only near those faces."""
    from scenes.body.smplx_layout import JOINT_NAMES

    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    retarget = Retarget(skin, bone_map, rest, body_feet=body_model.rest_feet(np.zeros(10)))
    angles = {JOINT_NAMES[j]: _correction_deg(retarget.corrections[k]) for j, k in bone_map.items()}
    assert max(angles[name] for name in TRUNK) <= TRUNK_CORRECTION_DEG, angles
    assert max(angles.values()) <= ANY_CORRECTION_DEG, angles
    matrices, _ = retarget.pose(np.tile(np.eye(3), (1, 55, 1, 1)), rest[None])
    folded_before = 0
    for mesh, unfolded in zip(skin.meshes, retarget.vertices):
        bind = mesh.vertices.astype(np.float64) @ retarget.to_body.T
        posed, plain = skin_vertices(mesh, matrices, unfolded)[0], skin_vertices(mesh, matrices)[0]

        def turned(v):
            def normal(x):
                return np.cross(x[mesh.faces[:, 1]] - x[mesh.faces[:, 0]], x[mesh.faces[:, 2]] - x[mesh.faces[:, 0]])
            n_bind = normal(bind)
            return ((n_bind * normal(v)).sum(1) < 0) & (np.linalg.norm(n_bind, axis=1) > 1e-12)
        assert not turned(posed).any(), (mesh.name, np.flatnonzero(turned(posed)))
        folded = turned(plain)
        folded_before += int(folded.sum())
        move = np.linalg.norm(posed - plain, axis=1)
        assert move.max() <= UNFOLD_MOVE_BOUND_M, (mesh.name, move.max())
        if folded.any():  # what moved lies within a few rings of what had folded (seam copies as one)
            welded = np.unique(bind, axis=0, return_inverse=True)[1].ravel()
            faces = welded[mesh.faces]
            near = np.zeros(welded.max() + 1, bool)
            near[faces[folded].ravel()] = True
            for _ in range(12):
                near[faces[near[faces].any(1)].ravel()] = True
            assert not (move[~near[welded]] > 0).any(), mesh.name
    assert folded_before > 0  # the rig's own vertices fold: the unfold has something to do


@pytest.mark.parametrize("path", _rig_fixtures())
def test_the_unfolds_moves_are_carried_by_the_bones_through_a_motion(path, rest, motion, body_model):
    """Through a real motion the unfolded mesh stays within the rest pose's largest move of the
    rig's own vertices skinned the same way (the move lives in bind space and turns with its
    bones), and is that mesh exactly wherever nothing moved at rest."""
    world_rot, joints = motion[:2]
    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    retarget = Retarget(skin, bone_map, rest, body_feet=body_model.rest_feet(np.zeros(10)))
    rest_matrices, _ = retarget.pose(np.tile(np.eye(3), (1, 55, 1, 1)), rest[None])
    matrices, _ = retarget.pose(world_rot[::10], joints[::10])
    for mesh, unfolded in zip(skin.meshes, retarget.vertices):
        rest_move = np.linalg.norm(skin_vertices(mesh, rest_matrices, unfolded) - skin_vertices(mesh, rest_matrices),
                                   axis=2)[0]
        move = np.linalg.norm(skin_vertices(mesh, matrices, unfolded) - skin_vertices(mesh, matrices), axis=2)
        assert (move[:, rest_move == 0] == 0).all(), mesh.name
        assert move.max() <= 1.5 * rest_move.max() + 1e-9, (mesh.name, move.max(), rest_move.max())


@pytest.mark.parametrize("path", _rig_fixtures())
def test_a_fitted_bones_far_end_meets_its_childs_joint(path, rest, motion):
    """With fit: skeleton each bone with one mapped child is stretched to SMPL-X's length: its
    skinning transform takes the child's bind joint onto the child's placed joint on every
    frame of a real motion, where the child's own transform puts it (a rigid bone moved onto
    SMPL-X's joints overran or fell short of its child by the length difference, centimetres,
    and the skin between them folded)."""
    from scenes.character.retarget import FACE_LEAVES

    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    retarget = Retarget(skin, bone_map, rest)  # no body feet: no sole lift moves the ankles off SMPL-X's
    matrices, placed = retarget.pose(motion[0], motion[1])
    bind_joints = skin.bind[:, :3, 3]
    checked = 0
    for joint, bone in bone_map.items():
        children = [c for c in range(55) if PARENTS[c] == joint and c in bone_map and c not in FACE_LEAVES]
        if len(children) != 1:
            continue
        child = bone_map[children[0]]
        far_end = matrices[:, bone, :, :3] @ bind_joints[child] + matrices[:, bone, :, 3]
        np.testing.assert_allclose(far_end, placed[:, child], atol=1e-6, err_msg=JOINT_NAMES[joint])
        checked += 1
    assert checked >= 30


def _thick_soled(skin, retarget, extra):
    """The rig with its feet (every vertex on a foot bone) `extra` metres lower (a thick sole),
    in its bind space."""
    import copy

    thick = copy.deepcopy(skin)
    down = np.linalg.solve(retarget.to_body, -retarget.up)  # bind-space direction of SMPL-X's down
    down /= np.linalg.norm(retarget.to_body @ down)
    for mesh in thick.meshes:
        on_foot = retarget.foot_vertices(mesh, "left") | retarget.foot_vertices(mesh, "right")
        mesh.vertices = mesh.vertices.copy()
        mesh.vertices[on_foot] += (extra * down).astype(mesh.vertices.dtype)
    return thick


@pytest.mark.parametrize("path", _rig_fixtures())
@pytest.mark.parametrize("thick", [False, True], ids=["own sole", "sole 4 cm thicker"])
def test_the_characters_soles_stay_where_the_bodys_are_through_a_walk_and_a_crouch(path, thick, rest, motion,
                                                                                   body_model):
    """The character's lowest foot point against the SMPL-X body's on every frame of a walk
    (AMASS) and the TRUMANS crouch, on each rig fixture and on one whose soles are 4 cm thicker
    than its own (SMPL-X's sole is thinner than the Soldier's): within 2.5 cm, where the rig's
    own rigid foot sank 12 cm (the rest: skin weights that blend the foot with the calf)."""
    from scenes.body.smplx_layout import PART_NAMES

    world_rot, joints, name, params = motion
    up = np.array([0.0, 0.0, 1.0]) if name == "amass" else np.array([0.0, 1.0, 0.0])
    skin = load_skin(path)
    bone_map, _ = detect_bone_map(skin)
    feet = body_model.rest_feet(np.zeros(10))
    if thick:
        skin = _thick_soled(skin, Retarget(skin, bone_map, rest), 0.04)
    retarget = Retarget(skin, bone_map, rest, body_feet=feet, up_axis=up)
    low = np.minimum(*retarget.sole_heights(retarget.pose(world_rot, joints)[0]).values())
    body = body_model.forward(**params, betas=np.zeros(10), with_normals=False).vertices
    on_feet = np.isin(body_model.vertex_part, [PART_NAMES.index("left_foot") + 1, PART_NAMES.index("right_foot") + 1])
    body_low = (body[:, on_feet] @ up).min(1)
    assert np.abs(low - body_low).max() <= 0.025, (low - body_low).min()
    uncorrected = Retarget(skin, bone_map, rest, up_axis=up)
    sunk = np.minimum(*uncorrected.sole_heights(uncorrected.pose(world_rot, joints)[0]).values()) - body_low
    if thick:
        assert sunk.min() < -0.04  # the check fails without the correction


def _demo_with_character(demo_manifest, tmp_path, character, **extra):
    import shutil

    import yaml

    sequence = tmp_path / "sequence"
    shutil.copytree(demo_manifest.parent, sequence, ignore=shutil.ignore_patterns("SMPLX_*.npz"))
    data = yaml.safe_load((sequence / "sequence.yaml").read_text())
    data["human"]["model"] = str(demo_manifest.parent / data["human"]["model"])
    data["human"]["character"] = {"file": str(character), **extra}
    (sequence / "sequence.yaml").write_text(yaml.safe_dump(data))
    return sequence / "sequence.yaml"


def _cli(*args):
    """The CLI in a subprocess (the stage's one line on stderr, its exit status)."""
    import subprocess
    import sys
    from pathlib import Path

    return subprocess.run([sys.executable, "-m", "render.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=Path(__file__).resolve().parents[1])


@needs(CC_RIG)
def test_export_writes_the_posed_character_beside_the_smplx_body(demo_manifest, tmp_path):
    """`hsi-render export` poses the manifest's character (node `human`) beside the SMPL-X body
    of its labels (`human.smplx`), equal to the assembler's posed character; its fitted joints
    are the SMPL-X body's."""
    import trimesh

    from scenes.assembler import SceneAssembler
    from scenes.conventions import Y_UP_TO_Z_UP, transform_points
    from scenes.sequence.manifest import load_sequence

    manifest = _demo_with_character(demo_manifest, tmp_path, CC_RIG)
    result = _cli("export", manifest, "--frame", 30, "--out", tmp_path / "posed.glb")
    assert result.returncode == 0, result.stderr[-800:]
    scene = trimesh.load(tmp_path / "posed.glb", process=False)
    assert {"human", "human.smplx"} <= set(scene.geometry)
    assembler = SceneAssembler(load_sequence(manifest))
    (vertices, rig_joints), = assembler.posed_character([30])
    exported = transform_points(Y_UP_TO_Z_UP, scene.geometry["human"].vertices)
    assert np.abs(exported - vertices[0]).max() <= 1e-5
    joints = assembler.body(30).joints
    mapped = assembler.character.bone_map
    # every mapped joint on SMPL-X's but the feet's, lifted to keep the rig's soles at the body's
    assert max(np.linalg.norm(rig_joints[k] - joints[j]) for j, k in mapped.items() if j not in FEET) <= 1e-5


@pytest.mark.parametrize("case, needle", [
    ("non-humanoid", "not a humanoid rig"), ("no weights", "a skin with no weights"),
    ("missing bone", "names bone 'NoSuchBone'"), ("no skin", "has no skin"), ("two skins", "choose one with `human.character.skin:`"),
])
def test_a_bad_character_is_one_line_and_writes_nothing(demo_manifest, tmp_path, rest, case, needle):
    extra = {}
    if case == "no skin":
        rig = fixture_file(ROOM)
    else:
        names = {j: f"bone{j}" for j in range(55)} if case == "non-humanoid" else _names(MIXAMO)
        rig = write_rig(tmp_path / "rig.glb", rest, names, weights=case != "no weights",
                        skins=2 if case == "two skins" else 1)
        extra = {"bones": {"head": "NoSuchBone"}} if case == "missing bone" else {}
    manifest = _demo_with_character(demo_manifest, tmp_path, rig, **extra)
    result = _cli("export", manifest, "--frame", 3, "--out", tmp_path / "out" / "posed.glb")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and needle in lines[0] and rig.name in lines[0], result.stderr
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").rglob("*.glb"))


@pytest.fixture(scope="module")
def character_render(demo_manifest, tmp_path_factory):
    """The demo with the Character Creator rig of TRUMANS as its human: frame 30 at 160x120 with
    RGB and ground truth, and the same frame exported by `hsi-render export`."""
    from render import RenderSettings, render_sequence

    folder = tmp_path_factory.mktemp("character")
    manifest = _demo_with_character(demo_manifest, folder, CC_RIG)
    out = folder / "out"
    render_sequence(manifest, out, RenderSettings(width=160, height=120, spp=2, progress=False, video=False,
                                                  passes=("rgb", "depth", "instance", "part", "contact")),
                    frames=range(30, 31))
    result = _cli("export", manifest, "--frame", 30, "--out", folder / "posed.glb")
    assert result.returncode == 0, result.stderr[-800:]
    return manifest, out, folder / "posed.glb"


@needs(CC_RIG)
def test_character_ground_truth_equals_an_independent_cast_of_the_exported_character(character_render):
    """ids and depth of every pixel against trimesh/Embree rays through the exported posed
    character and scene (>= 99.99 % equal, depth within float32), and the part channel equal to
    the skin-weight rule (each vertex's largest-weight bone -> its SMPL-X part) at the hit's
    nearest corner."""
    import trimesh

    from camera.pinhole import load_cameras
    from render import read_exr
    from scenes.body.smplx_layout import JOINT_TO_PART
    from scenes.conventions import Y_UP_TO_Z_UP, transform_points
    from tests.test_camera_effects_truth import opencv_pixel_rays

    manifest, out, glb = character_render
    labels = json.loads((out / "labels.json").read_text())["instances"]
    id_of = {v["name"]: int(k) for k, v in labels.items()}
    scene = trimesh.load(glb, process=False)
    meshes, face_ids = [], []
    for name, geometry in scene.geometry.items():
        if name.endswith(".smplx"):
            continue  # the labels' body is not what is rendered
        world = transform_points(Y_UP_TO_Z_UP, geometry.vertices)
        meshes.append(trimesh.Trimesh(world, geometry.faces, process=False))
        face_ids.append(np.full(len(geometry.faces), id_of[name]))
    human_faces = np.concatenate(face_ids) == id_of["human"]
    mesh, face_ids = trimesh.util.concatenate(meshes), np.concatenate(face_ids)
    cams, frames = load_cameras(out / "camera.json")
    camera = dict(zip(frames, cams))[30]
    origin, dirs = opencv_pixel_rays(camera)
    tri, ray, loc = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh).intersects_id(
        np.repeat(origin[None], len(dirs), 0), dirs, multiple_hits=False, return_locations=True)
    ids = np.zeros(len(dirs), np.int64)
    depth = np.full(len(dirs), np.inf)
    ids[ray], depth[ray] = face_ids[tri], (loc - origin) @ camera.world_to_camera[2, :3]
    gt = read_exr(out / "exr" / "000030.exr")
    agree = gt["instance"].astype(np.int64).ravel() == ids
    assert agree.mean() >= 0.9999 and (ids == id_of["human"]).sum() > 500
    hit = agree & np.isfinite(depth)
    np.testing.assert_allclose(gt["depth.Z"].ravel()[hit], depth[hit], rtol=2e-4)
    # the part rule, from the file's weights: largest-weight bone -> nearest mapped ancestor -> part
    skin = load_skin(CC_RIG)
    bone_map, _ = detect_bone_map(skin)
    joint_of = {k: j for j, k in bone_map.items()}
    mesh0 = skin.meshes[0]
    dominant = mesh0.joints[np.arange(len(mesh0.joints)), mesh0.weights.argmax(1)]

    def part_of_bone(k):
        while k not in joint_of:
            k = skin.parents[k]
        return JOINT_TO_PART[joint_of[k]]

    vertex_part = np.array([part_of_bone(k) for k in dominant])
    on_human = np.flatnonzero(agree & (ids == id_of["human"]))
    local = np.searchsorted(ray, on_human)
    face = tri[local] - np.flatnonzero(human_faces)[0]
    corners = mesh.vertices[mesh.faces[tri[local]]]
    nearest = np.argmax(trimesh.triangles.points_to_barycentric(corners, loc[local]), axis=1)  # as the GT's
    expected = vertex_part[mesh0.faces[face, nearest]]
    got = gt["part"].ravel()[on_human]
    assert (got == expected).mean() >= 0.999


@needs(CC_RIG)
def test_character_renders_and_its_labels_stay_the_smplx_bodys(character_render, demo_manifest, tmp_path):
    """The RGB shows the character where the ground truth has the human; keypoints and the
    SMPL-X parameters are the body's: equal to a render of the same sequence without it."""
    from PIL import Image

    manifest, out, _ = character_render
    rgb = np.asarray(Image.open(out / "rgb" / "000030.png"), np.float64)
    from render import read_exr

    gt = read_exr(out / "exr" / "000030.exr")
    labels = json.loads((out / "labels.json").read_text())["instances"]
    human = next(int(k) for k, v in labels.items() if v["name"] == "human")
    assert (gt["instance"] == human).sum() > 500 and rgb[gt["instance"] == human].std() > 1
    from render import RenderSettings, render_sequence

    bare = tmp_path / "bare"
    render_sequence(demo_manifest, bare, RenderSettings(width=160, height=120, spp=1, progress=False, video=False,
                                                        passes=("depth",)), frames=range(30, 31),
                    camera_file=out / "camera.json")
    for name in ("smplx_world.npz", "smplx_camera.npz"):
        with np.load(out / "annotations" / name) as a, np.load(bare / "annotations" / name) as b:
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    with np.load(out / "annotations" / "keypoints.npz") as a, np.load(bare / "annotations" / "keypoints.npz") as b:
        np.testing.assert_array_equal(a["joints_2d"], b["joints_2d"])
    record = json.loads((out / "meta.json").read_text())["character"]  # which character, its fit, its QC
    assert record["file"] == str(CC_RIG) and record["convention"] == "character_creator" and record["fit"] == "skeleton"
    qc = record["qc"]
    assert qc["joint_error_m"]["max"] <= 0.03  # fitted: every mapped joint on SMPL-X's, the feet lifted to the soles
    assert 0.5 < qc["silhouette_iou"]["mean"] < 1.0  # the same person, in other clothes
    assert qc["sole_error_m"]["max_abs"] <= 0.025 and qc["flipped_faces_at_rest"]["all"] == 0
    assert 0 < qc["flipped_faces_at_rest"]["largest_unfold_m"] <= UNFOLD_MOVE_BOUND_M
    assert qc["largest_rest_correction"]["trunk_degrees"] <= 20 and qc["problems"] == []


@needs(CC_RIG)
def test_a_broken_character_is_reported_in_meta_json_and_by_check(demo_manifest, tmp_path):
    """The CC rig with its hips mapped to each other's bones (a wrong `bones:` map): meta.json's QC
    names the turned bone and `hsi-render check` reports it (exit 1), where the right map passes."""
    manifest = _demo_with_character(demo_manifest, tmp_path, CC_RIG,
                                    bones={"left_hip": "CC_Base_R_Thigh", "right_hip": "CC_Base_L_Thigh"})
    out = tmp_path / "out"
    result = _cli("render", manifest, "--out", out, "--frames", "30:31", "--res", "32x24", "--spp", 1,
                  "--passes", "depth", "--quiet")
    assert result.returncode == 0, result.stderr[-800:]
    qc = json.loads((out / "meta.json").read_text())["character"]["qc"]
    assert qc["largest_rest_correction"]["degrees"] > 40 and qc["problems"]
    assert qc["flipped_faces_at_rest"]["share"] > 0.01 and any("turn over" in p for p in qc["problems"]), qc
    checked = _cli("check", out)
    assert checked.returncode == 1 and "rest correction" in checked.stdout, checked.stdout
    # the same character from a --camera file (the QC once ran before any Mitsuba variant was set)
    fixed = _cli("render", manifest, "--out", tmp_path / "fixed", "--frames", "30:31", "--camera", out / "camera.json",
                 "--passes", "depth", "--quiet")
    assert fixed.returncode == 0, fixed.stderr[-800:]
    assert json.loads((tmp_path / "fixed" / "meta.json").read_text())["character"]["qc"]["silhouette_iou"]["mean"]


@needs(CC_RIG, CHAIR)
def test_the_fitted_characters_hand_stays_on_the_carried_chair_and_its_feet_on_the_floor(demo_manifest, tmp_path):
    """A real TRUMANS chair carried on the SMPL-X right hand (B.6 contact in every frame): the
    fitted CC character's right-hand vertices (largest weight on a hand bone) come within 1 cm
    of the chair's surface in >= 95 % of the frames and enter it by at most 2 cm; where the
    SMPL-X feet are on the floor, the character's are within 1 cm of it and at most 2 cm below.
    Distances by trimesh (independent of the project's own queries)."""
    import trimesh
    import yaml

    from scenes.assembler import SceneAssembler
    from scenes.body.smplx_layout import PART_NAMES
    from scenes.sequence.manifest import load_sequence
    from tests.carried_chair import write_carried_chair

    manifest = write_carried_chair(demo_manifest, CHAIR,
                                   tmp_path / "seq", frames=12, start=24)
    data = yaml.safe_load(manifest.read_text())
    data["human"]["character"] = str(CC_RIG)
    manifest.write_text(yaml.safe_dump(data))
    assembler = SceneAssembler(load_sequence(manifest))
    surface = assembler.human_surface
    hand = surface.vertex_part == PART_NAMES.index("right_hand") + 1
    feet = np.isin(surface.vertex_part, [PART_NAMES.index(f) + 1 for f in ("left_foot", "right_foot")])
    body_feet = np.isin(assembler.body_model.vertex_part, [PART_NAMES.index(f) + 1 for f in ("left_foot", "right_foot")])
    chair = assembler.instance("chair")
    floor_z = max(v[:, 2].max() for inst, _, v in assembler.world_parts(0) if inst.class_name == "floor")
    near, deepest, floor_checks = [], 0.0, []
    for t in range(assembler.frames):
        mesh = trimesh.Trimesh(*next((v, p.faces) for inst, p, v in assembler.world_parts(t) if inst is chair),
                               process=False)
        points = assembler.surface(t).vertices[hand].astype(np.float64)
        close = points[np.all((points > mesh.bounds[0] - 0.03) & (points < mesh.bounds[1] + 0.03), axis=1)]
        distance = trimesh.proximity.signed_distance(mesh, close) if len(close) else np.array([-np.inf])
        near.append(len(close) > 0 and np.abs(distance).min() <= 0.01)
        deepest = max(deepest, float(distance.max()))  # trimesh: positive inside
        if assembler.body(t).vertices[body_feet, 2].min() - floor_z <= 0.01:  # SMPL-X feet on the floor
            floor_checks.append(assembler.surface(t).vertices[feet, 2].min() - floor_z)
    assert np.mean(near) >= 0.95 and deepest <= 0.02, (near, deepest)
    assert floor_checks and all(-0.02 <= z <= 0.01 for z in floor_checks), floor_checks


@needs(SOLDIER, CC_RIG)
def test_variation_draws_a_character_per_sequence_and_tints_its_clothes(demo_manifest, tmp_path):
    """`variation.characters`: one of the files per sequence, by the seed (the same seed, the
    same draw), recorded in the draw; its clothing colours jittered in LCh as scene materials'."""
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.manifest_schema import VariationSpec
    from scenes.sequence.variation import vary
    from render.pathtrace.materials import tinted_image

    sequence = load_sequence(demo_manifest)
    spec = VariationSpec.model_validate({"characters": {"files": [str(SOLDIER), str(CC_RIG)], "hue_deg": [20, 40]}})
    draws = {seed: vary(sequence, spec, seed) for seed in range(8)}
    chosen = {seed: varied.human.character["file"] for seed, (varied, _) in draws.items()}
    assert set(map(str, chosen.values())) == {str(SOLDIER), str(CC_RIG)}
    again, drawn = vary(sequence, spec, 3)
    assert again.human.character["file"] == chosen[3] and drawn["character"]["file"] == str(chosen[3])
    assert 20 <= drawn["character"]["tint"]["hue_deg"] <= 40 and sequence.human.character is None
    red = np.full((2, 2, 3), (200, 40, 40), np.uint8)
    shifted = tinted_image(red, {"hue_deg": 120.0, "chroma_scale": 1.0, "lightness_scale": 1.0})
    assert shifted[0, 0, 1] > shifted[0, 0, 0]  # red turned towards green


@needs(SOLDIER)
def test_a_character_material_keeps_the_files_textures_and_factors():
    """The Soldier's body material: its base colour texture times the file's 0.8 factor (in
    linear), its normal map around the principled BSDF, its roughness factor."""
    import io

    from PIL import Image

    from render.pathtrace.materials import character_bsdf
    from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT, init_mitsuba

    mi = init_mitsuba(DEFAULT_VARIANT)
    material = load_skin(SOLDIER).meshes[0].material
    assert material.texture is not None and material.normal_texture is not None
    bsdf = character_bsdf(mi, material, has_uv=True)
    assert bsdf["type"] == "normalmap" and bsdf["bsdf"]["roughness"] == 1.0
    got = np.asarray(bsdf["bsdf"]["base_color"]["bitmap"], np.float64)
    raw = np.asarray(Image.open(io.BytesIO(material.texture)).convert("RGB"), np.float64)
    bright = raw > 128
    expected = np.where(raw / 255 > 0.04045, ((raw / 255 + 0.055) / 1.055) ** 2.4, raw / 255 / 12.92) * 0.8
    encoded = np.where(expected <= 0.0031308, expected * 12.92, 1.055 * expected ** (1 / 2.4) - 0.055) * 255
    assert np.abs(got[bright] - encoded[bright]).max() <= 1.0 and (got[bright] < raw[bright]).all()
    mi.load_dict(bsdf)  # a BSDF Mitsuba builds


def _alpha_tested_soldier(path):
    """The Soldier with its body's base colour texture given an alpha channel that is 0 where
    u mod 1 < 0.5 (glTF MASK, cutoff 0.5): half its body is hair-card-like holes."""
    import io

    import pygltflib
    from PIL import Image

    doc = pygltflib.GLTF2().load(str(SOLDIER))
    blob = bytearray(doc.binary_blob())
    material = doc.materials[0]
    image = doc.images[doc.textures[material.pbrMetallicRoughness.baseColorTexture.index].source]
    view = doc.bufferViews[image.bufferView]
    rgb = Image.open(io.BytesIO(bytes(blob[view.byteOffset:view.byteOffset + view.byteLength]))).convert("RGB")
    alpha = np.where(np.arange(rgb.width)[None, :] < rgb.width // 2, 0, 255).astype(np.uint8)
    rgba = np.dstack([np.asarray(rgb), np.repeat(alpha, rgb.height, 0)])
    png = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(png, format="PNG")
    while len(blob) % 4:
        blob.append(0)
    doc.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(png.getvalue())))
    blob += png.getvalue()
    image.bufferView, image.mimeType = len(doc.bufferViews) - 1, "image/png"
    material.alphaMode, material.alphaCutoff = "MASK", 0.5
    doc.buffers[0].byteLength = len(blob)
    doc.set_binary_blob(bytes(blob))
    doc.save_binary(str(path))
    return path


@needs(SOLDIER)
def test_alpha_tested_pieces_are_holes_in_the_ground_truth_and_the_rgb(demo_manifest, tmp_path):
    """A MASK material's transparent texels let the pixel-centre ray through, in the ground truth
    (ids and depth equal an independent trimesh cast that skips hits whose u mod 1 < 0.5), and
    the path tracer's mask BSDF holds exactly those texels."""
    import trimesh

    from camera.pinhole import load_cameras
    from render import RenderSettings, read_exr, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from tests.test_camera_effects_truth import opencv_pixel_rays

    manifest = _demo_with_character(demo_manifest, tmp_path, _alpha_tested_soldier(tmp_path / "masked.glb"))
    out = tmp_path / "out"
    render_sequence(manifest, out, RenderSettings(width=160, height=120, spp=2, progress=False, video=False,
                                                  passes=("rgb", "depth", "instance")), frames=range(30, 31))
    assembler = SceneAssembler(load_sequence(manifest))
    human = assembler.sequence.human.id
    meshes, face_ids = [], []
    for inst, part, vertices in assembler.world_parts(30):
        meshes.append(trimesh.Trimesh(vertices, part.faces, process=False))
        face_ids.append(np.full(len(part.faces), inst.id))
    skin = load_skin(tmp_path / "masked.glb")
    (posed, _), = assembler.posed_character([30])
    start = sum(len(m.faces) for m in meshes)
    for mesh, vertices in zip(skin.meshes, posed):
        meshes.append(trimesh.Trimesh(vertices, mesh.faces, process=False))
        face_ids.append(np.full(len(mesh.faces), human))
    mesh, face_ids = trimesh.util.concatenate(meshes), np.concatenate(face_ids)
    scene_vertices = sum(len(m.vertices) for m in meshes[:-len(skin.meshes)])
    uv = np.concatenate([np.zeros((scene_vertices, 2))] + [m.uv for m in skin.meshes])  # concatenate's order
    masked_faces = np.zeros(len(mesh.faces), bool)
    masked_faces[start:start + len(skin.meshes[0].faces)] = True  # the body mesh has the MASK material
    camera = dict(zip(*load_cameras(out / "camera.json")[::-1]))[30]
    origin, dirs = opencv_pixel_rays(camera)
    tri, ray, loc = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh).intersects_id(
        np.repeat(origin[None], len(dirs), 0), dirs, multiple_hits=True, return_locations=True)
    distance = np.linalg.norm(loc - origin, axis=1)
    corners = mesh.vertices[mesh.faces[tri]]
    weights = trimesh.triangles.points_to_barycentric(corners, loc)
    hit_u = np.einsum("nk,nk->n", weights, uv[mesh.faces[tri], 0])
    hole = masked_faces[tri] & (np.mod(hit_u, 1.0) < 0.5)
    ids = np.zeros(len(dirs), np.int64)
    depth = np.full(len(dirs), np.inf)
    best = np.full(len(dirs), np.inf)
    naive = np.zeros(len(dirs), np.int64)
    naive_best = np.full(len(dirs), np.inf)
    for i in np.argsort(distance):
        r = ray[i]
        if distance[i] < naive_best[r]:
            naive_best[r], naive[r] = distance[i], face_ids[tri[i]]
        if not hole[i] and distance[i] < best[r]:
            best[r], ids[r] = distance[i], face_ids[tri[i]]
            depth[r] = (loc[i] - origin) @ camera.world_to_camera[2, :3]
    gt = read_exr(out / "exr" / "000030.exr")
    through = (naive == human) & (ids != human)  # where the holes show what is behind
    assert through.sum() > 50
    agree = gt["instance"].astype(np.int64).ravel() == ids
    assert agree.mean() >= 0.995 and agree[through].mean() >= 0.95
    hit = agree & np.isfinite(depth)
    np.testing.assert_allclose(gt["depth.Z"].ravel()[hit], depth[hit], rtol=2e-4)
    from render.pathtrace.materials import character_bsdf
    from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT, init_mitsuba

    opaque = assembler.human_surface.opaque[0]  # the path tracer's mask is the same texels
    bsdf = character_bsdf(init_mitsuba(DEFAULT_VARIANT), skin.meshes[0].material, True, opaque=opaque)
    assert bsdf["type"] == "mask"
    np.testing.assert_array_equal(np.asarray(bsdf["opacity"]["bitmap"]).reshape(opaque.shape) > 0.5, opaque)
    assert not opaque[:, : opaque.shape[1] // 2].any() and opaque[:, opaque.shape[1] // 2:].all()


def _forge_rig(doc, case):
    if case == "zero rows declared":
        doc.accessors.append(pygltflib_accessor(count=10 ** 10))
        doc.meshes[0].primitives[0].attributes.TEXCOORD_0 = len(doc.accessors) - 1
    elif case == "accessor past the file":
        doc.meshes[0].primitives[0].attributes.POSITION = 999
    elif case == "joint past the nodes":
        doc.skins[0].joints[0] = 10 ** 6
    elif case == "skeleton cycle":
        leaf = next(i for i, n in enumerate(doc.nodes) if not n.children and n.mesh is None)
        root = next(i for i, n in enumerate(doc.nodes) if n.name == "Hips")
        doc.nodes[leaf].children.append(root)


def pygltflib_accessor(count):
    import pygltflib

    return pygltflib.Accessor(componentType=5126, count=count, type="VEC2")


@pytest.mark.parametrize("case, needle", [
    ("zero rows declared", "declares 10000000000 rows"), ("accessor past the file", "names accessor 999"),
    ("joint past the nodes", "distinct nodes"), ("skeleton cycle", "cycle"),
])
def test_a_forged_character_file_is_one_error_before_any_allocation(tmp_path, rest, case, needle):
    """A character from elsewhere: declared sizes checked before allocating, every index into
    the file's lists checked, a skeleton that is not a tree refused (its walks would not end)."""
    import pygltflib

    path = write_rig(tmp_path / "rig.glb", rest, _names(MIXAMO))
    doc = pygltflib.GLTF2().load(str(path))
    _forge_rig(doc, case)
    doc.save_binary(str(path))
    with pytest.raises(InputError, match=needle) as info:
        detect_bone_map(load_skin(path))
    assert path.name in str(info.value)


def test_an_embedded_texture_claiming_100000_squared_pixels_is_refused_before_decoding():
    """A texture inside a character whose PNG header claims 100000² pixels: one InputError from
    the material and from the alpha test, before PIL decodes (or refuses as a bomb) anything."""
    import io
    import struct
    import zlib

    from PIL import Image

    from render.pathtrace.materials import character_bsdf
    from scenes.character.gltf_skin import CharacterMaterial
    from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT, init_mitsuba
    from scenes.human_surface import alpha_opaque

    png = io.BytesIO()
    Image.new("RGBA", (4, 4)).save(png, format="PNG")
    data = bytearray(png.getvalue())
    at = data.index(b"IHDR")
    data[at + 4:at + 12] = struct.pack(">II", 100000, 100000)
    data[at + 17:at + 21] = struct.pack(">I", zlib.crc32(bytes(data[at:at + 17])))
    material = CharacterMaterial(name="forged", texture=bytes(data), alpha_mode="MASK")
    with pytest.raises(InputError, match="claims"):
        character_bsdf(init_mitsuba(DEFAULT_VARIANT), material, has_uv=True)
    with pytest.raises(InputError, match="claims"):
        alpha_opaque(material)
    data[at + 4:at + 12] = struct.pack(">II", 12000, 12000)  # under PIL's bomb limit, over the project's
    data[at + 17:at + 21] = struct.pack(">I", zlib.crc32(bytes(data[at:at + 17])))
    with pytest.raises(InputError, match="claims 12000x12000"):
        alpha_opaque(CharacterMaterial(name="forged", texture=bytes(data), alpha_mode="MASK"))


def test_a_gltf_with_a_data_uri_or_a_sidecar_bin_reads_as_its_glb(tmp_path, rest):
    """Exporters write .gltf files whose buffer is a data: URI or a .bin beside them: each reads
    as the GLB does (the same vertices, weights, bind); a buffer outside the .gltf's folder (or
    a link) is one line naming the file."""
    import os

    import pygltflib

    glb = write_rig(tmp_path / "rig.glb", rest, _names(MIXAMO))
    expected = load_skin(glb)
    for kind, buffer_format in (("data uri", pygltflib.BufferFormat.DATAURI),
                                ("sidecar", pygltflib.BufferFormat.BINFILE)):
        folder = tmp_path / kind.replace(" ", "_")
        folder.mkdir()
        doc = pygltflib.GLTF2().load(str(glb))
        doc.convert_buffers(buffer_format)
        if buffer_format == pygltflib.BufferFormat.BINFILE:
            doc.buffers[0].uri = "rig.bin"
            (folder / "rig.bin").write_bytes(pygltflib.GLTF2().load(str(glb)).binary_blob())
        doc.save_json(str(folder / "rig.gltf"))
        skin = load_skin(folder / "rig.gltf")
        assert skin.joint_names == expected.joint_names
        np.testing.assert_array_equal(skin.meshes[0].vertices, expected.meshes[0].vertices)
        np.testing.assert_array_equal(skin.inverse_bind, expected.inverse_bind)
    outside = tmp_path / "sidecar" / "rig.gltf"
    data = json.loads(outside.read_text())
    data["buffers"][0]["uri"] = "../outside.bin"
    (tmp_path / "outside.bin").write_bytes((tmp_path / "sidecar" / "rig.bin").read_bytes())
    outside.write_text(json.dumps(data))
    with pytest.raises(InputError, match="inside the .gltf's folder"):
        load_skin(outside)
    data["buffers"][0]["uri"] = "link.bin"
    os.symlink(tmp_path / "outside.bin", tmp_path / "sidecar" / "link.bin")
    outside.write_text(json.dumps(data))
    with pytest.raises(InputError, match="inside the .gltf's folder"):
        load_skin(outside)
