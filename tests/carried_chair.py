"""A real TRUMANS chair carried by the stand-in body: the right hand rests on the seat and the
chair rides rigidly with the wrist, so hand contact holds in every frame. Used by the augment
tests and bench (B.5 on real object geometry)."""
import numpy as np
import trimesh
import yaml

from scenes.conventions import Y_UP_TO_Z_UP


def seat_point(mesh_zup):
    """The middle of the seat's top: the highest upward-facing surface point within 8 cm of the
    axis through the centroid of the chair's lower 60 % (seat and legs, not the backrest), and
    below that height (not a crossbar: the highest; not the backrest: below)."""
    height = mesh_zup.bounds[0, 2] + 0.6 * np.ptp(mesh_zup.bounds[:, 2])
    vertices = np.asarray(mesh_zup.vertices)
    axis = vertices[vertices[:, 2] < height, :2].mean(0)
    up = mesh_zup.face_normals[:, 2] > 0.95
    centres = mesh_zup.triangles_center[up]
    near = np.linalg.norm(centres[:, :2] - axis, axis=1) < 0.08
    low = centres[:, 2] < height
    centres = centres[near & low]
    return centres[np.argmax(centres[:, 2])]


def write_carried_chair(demo_manifest, chair_obj, out_dir, frames=24, start=40):
    """A copy of the demo sequence (its body model and motion) with `chair_obj` (y-up OBJ)
    carried in the right hand from frame `start` on; returns the manifest path."""
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from scenes.body.smplx_layout import JOINT_INDEX, PART_NAMES

    data = yaml.safe_load(demo_manifest.read_text())
    root = demo_manifest.parent
    sequence = load_sequence(demo_manifest)
    assembler = SceneAssembler(sequence)
    model = assembler.body_model
    hand = model.vertex_part == PART_NAMES.index("right_hand") + 1
    wrist = JOINT_INDEX["right_wrist"]
    chair = trimesh.load(chair_obj, force="mesh", process=False)
    chair.apply_transform(Y_UP_TO_Z_UP)
    seat = seat_point(chair)
    body0 = assembler.body(start)
    palm = body0.vertices[hand]
    below = palm[np.argsort(palm[:, 2])[:20]].mean(0)  # the hand's underside
    place = np.eye(4)
    place[:3, 3] = below - seat - [0, 0, 0.004]  # seat 4 mm under the lowest hand points
    # Carried: the chair keeps its pose relative to the wrist's frame.
    rotations, positions = _wrist_frames(assembler, range(start, start + frames), wrist)
    ref = np.eye(4)
    ref[:3, :3], ref[:3, 3] = rotations[0], positions[0]
    poses = []
    for r, p in zip(rotations, positions):
        w = np.eye(4)
        w[:3, :3], w[:3, 3] = r, p
        poses.append(w @ np.linalg.inv(ref) @ place)  # the loader applies the y-up fix (`up: y`)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.save(out_dir / "chair_poses.npy", np.stack(poses))
    from scenes.sequence.manifest import absolute_paths

    absolute_paths(data, root)
    data["rigid"] = [{"name": "chair", "class": "rigid_chair", "mesh": str(chair_obj), "up": "y",
                      "poses": str(out_dir / "chair_poses.npy")}]
    data["articulated"] = []
    data.pop("actions", None)
    data["frames"] = frames
    data["human"]["frame_start"] = start
    path = out_dir / "sequence.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _wrist_frames(assembler, frames, wrist):
    """World rotation and position of the wrist joint per frame (from the body model's chain)."""
    from annotate.augment.ik import forward_kinematics, full_rotations

    human = assembler.sequence.human
    frames = list(frames)
    params = {k: (v if k == "betas" else v[frames]) for k, v in human.params.items()}
    params.update(use_pca=human.use_pca, flat_hand_mean=human.flat_hand_mean)
    model = assembler.body_model
    rot = full_rotations(model, params)
    rest = np.broadcast_to(model.rest_joints(params.get("betas")), (len(frames),) + model.rest_joints(params.get("betas")).shape).copy()
    world_rot, pos = forward_kinematics(model, rot, rest, np.asarray(params["transl"], np.float64))
    m = human.model_to_world
    return m[:3, :3] @ world_rot[:, wrist], pos[:, wrist] @ m[:3, :3].T + m[:3, 3]
