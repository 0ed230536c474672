"""The embedded demo: a furnished room, a stand-in SMPL-X body and a scripted interaction,
generated deterministically as a normal sequence (manifest + assets) under DIR/sequence/.

Story (default 120 frames at 30 fps): walk to the table, reach for the bottle and lift it,
turn to the cabinet and open its door with the left hand.
"""
from pathlib import Path

import numpy as np
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from scenes.body.appearance import clothes_texture
from scenes.body.body_model import BodyModel
from scenes.body.smplx_layout import JOINT_INDEX, PART_NAMES
from scenes.body.standin_model import write_standin
from scenes.conventions import Y_UP_TO_Z_UP, transform_points
from scenes.io_utils import atomic_path, write_text
from scenes.sequence.motion import save_motion
from scenes.sequence.pose_tracks import save_pose_track
from scenes.sky import write_sky_exr

ROOM = 6.0          # square room side, metres
WALL_HEIGHT = 2.6
ACTIONS = ["walk", "reach", "lift bottle", "open cabinet"]


def _box(extents, center):
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def _union(*meshes):
    return trimesh.util.concatenate(meshes)


def _write_mesh(path, mesh):
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=path.suffix[1:])


def _rot(axis, angles):
    """Per-frame rotations about one axis; angles (T,) radians."""
    return Rotation.from_euler(axis, np.asarray(angles, np.float64).reshape(-1, 1))


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _body_pose(frames, walk, reach_r, open_l):
    """Axis-angle body_pose (T, 63) for the scripted phases (each weight in [0, 1] per frame)."""
    t = np.arange(frames)
    pose = np.zeros((frames, 21, 3))

    def set_joint(name, rotations):
        pose[:, JOINT_INDEX[name] - 1] = rotations.as_rotvec()

    phase = 2 * np.pi * t / 30.0
    swing = 0.45 * walk * np.sin(phase)
    set_joint("left_hip", _rot("x", -swing))
    set_joint("right_hip", _rot("x", swing))
    set_joint("left_knee", _rot("x", 0.6 * walk * np.clip(np.sin(phase + 1.2), 0, None) + 0.05))
    set_joint("right_knee", _rot("x", 0.6 * walk * np.clip(-np.sin(phase + 1.2), 0, None) + 0.05))
    lower = 1.25  # arms down from the T-pose
    arm_swing = 0.3 * walk * np.sin(phase)
    set_joint("left_shoulder", _rot("x", -(arm_swing + 1.1 * open_l)) *
              _rot("z", -lower * (1 - 0.3 * open_l)))
    set_joint("right_shoulder", _rot("x", -(-arm_swing + 1.2 * reach_r)) *
              _rot("z", lower * (1 - 0.35 * reach_r)))
    set_joint("left_elbow", _rot("y", 0.3 + 0.2 * open_l))
    set_joint("right_elbow", _rot("y", -0.3 - 0.5 * reach_r))
    return pose.reshape(frames, 63)


def _motion(frames):
    """SMPL-X parameters (model frame: y-up, facing +z) and per-phase weights."""
    t = np.arange(frames) / max(frames - 1, 1)
    walk = 1.0 - _smoothstep((t - 0.28) / 0.06)
    reach_r = _smoothstep((t - 0.32) / 0.12)
    open_l = _smoothstep((t - 0.66) / 0.12)
    # World path (x, y) on the floor: from near the door side to in front of the table.
    start, stop = np.array([-1.6, -1.2]), np.array([0.1, -0.1])
    progress = _smoothstep(t / 0.32)
    xy = start + (stop - start)[None] * progress[:, None]
    heading = np.arctan2(*(stop - start)[::-1])          # world yaw of the walk direction
    turn = _smoothstep((t - 0.58) / 0.1) * (np.pi / 2)   # then face the cabinet on the left
    yaw = heading + turn
    # Model frame: facing +z; world = Y_UP_TO_Z_UP · model, so model (x, z) = world (x, -y) and
    # a model yaw ψ about +y faces world direction (sin ψ, -cos ψ).
    psi = yaw + np.pi / 2
    global_orient = _rot("y", psi).as_rotvec()
    transl = np.stack([xy[:, 0], np.full(frames, 1.32), -xy[:, 1]], axis=1)
    transl[:, 1] += 0.015 * walk * np.abs(np.sin(2 * np.pi * np.arange(frames) / 30.0))
    body_pose = _body_pose(frames, walk, reach_r, open_l)
    hand = np.zeros((frames, 45))
    hand[:, 2::3] = 0.35 * reach_r[:, None]  # close the fingers a little around the bottle
    params = {
        "global_orient": global_orient, "body_pose": body_pose, "transl": transl,
        "left_hand_pose": np.zeros((frames, 45)), "right_hand_pose": hand,
        "jaw_pose": np.zeros((frames, 3)), "leye_pose": np.zeros((frames, 3)),
        "reye_pose": np.zeros((frames, 3)), "expression": np.zeros((frames, 10)),
        "betas": np.zeros(10),
    }
    labels = np.stack([walk > 0.5, (reach_r > 0.05) & (reach_r < 0.95), reach_r > 0.95, open_l > 0.05], 1)
    return params, labels, yaw


def write_demo_sequence(out_dir, frames: int = 120) -> Path:
    """Write the demo sequence under out_dir; returns the manifest path."""
    out = Path(out_dir)
    assets = out / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    model_path = write_standin(assets / "SMPLX_NEUTRAL.npz")
    params, labels, yaw = _motion(frames)
    save_motion(assets / "motion.npz", params)
    with atomic_path(assets / "actions.npy") as tmp, open(tmp, "wb") as fh:
        np.save(fh, labels)

    # Where the right hand is when it closes on the bottle decides where bottle and table stand.
    model = BodyModel.load(model_path)
    # A person in clothes: skin, shirt, trousers, shoes painted on the stand-in's UV layout.
    from PIL import Image

    texture, _ = clothes_texture(model, seed=0)
    with atomic_path(assets / "body_texture.png") as tmp:
        Image.fromarray(texture).save(tmp, format="PNG")

    write_sky_exr(assets / "sky.exr")  # for `variation.lighting.envmaps` (not used by default)
    body = model.forward(params["global_orient"], params["body_pose"], params["left_hand_pose"],
                         params["right_hand_pose"], params["transl"], with_normals=False)
    hand_world = transform_points(Y_UP_TO_Z_UP, body.joints[:, JOINT_INDEX["right_middle1"]])
    grasp = int(np.argmax(labels[:, 2]))
    bottle_height = 0.24
    grip_offset = _grip_offset(model, transform_points(Y_UP_TO_Z_UP, body.vertices[grasp]), hand_world[grasp])
    bottle_base = hand_world[grasp] + grip_offset - [0, 0, bottle_height * 0.55]
    bottle = trimesh.creation.cylinder(radius=0.035, height=bottle_height, sections=24)
    bottle.apply_translation([0, 0, bottle_height / 2])
    _write_mesh(assets / "bottle.obj", bottle)
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, :3, 3] = bottle_base
    # Once grasped, the bottle moves rigidly with the hand (a frame built on three hand joints).
    hand_frames = _hand_frames(transform_points(Y_UP_TO_Z_UP, body.joints))
    held = hand_frames[grasp:] @ np.linalg.inv(hand_frames[grasp]) @ poses[grasp]
    poses[grasp:] = held
    save_pose_track(assets / "bottle_poses.npy", poses)

    table_top = float(bottle_base[2])
    table_center = np.array([bottle_base[0], bottle_base[1] + 0.25])
    table = _union(_box([1.2, 0.7, 0.04], [0, 0, table_top - 0.02]),
                   *[_box([0.05, 0.05, table_top - 0.04], [sx * 0.55, sy * 0.3, (table_top - 0.04) / 2])
                     for sx in (-1, 1) for sy in (-1, 1)])
    table.apply_translation([table_center[0], table_center[1], 0])
    _write_mesh(assets / "table.obj", table)
    chair = _union(_box([0.45, 0.45, 0.05], [0, 0, 0.45]), _box([0.45, 0.05, 0.5], [0, 0.2, 0.72]),
                   *[_box([0.04, 0.04, 0.45], [sx * 0.2, sy * 0.2, 0.225]) for sx in (-1, 1) for sy in (-1, 1)])
    _write_mesh(assets / "chair.obj", chair)
    sofa = _union(_box([1.8, 0.8, 0.42], [0, 0, 0.21]), _box([1.8, 0.2, 0.45], [0, 0.3, 0.62]),
                  _box([0.2, 0.8, 0.25], [-0.8, 0, 0.545]), _box([0.2, 0.8, 0.25], [0.8, 0, 0.545]))
    _write_mesh(assets / "sofa.obj", sofa)
    half = ROOM / 2
    _write_mesh(assets / "floor.obj", _box([ROOM, ROOM, 0.1], [0, 0, -0.05]))
    _write_mesh(assets / "ceiling.obj", _box([ROOM, ROOM, 0.1], [0, 0, WALL_HEIGHT + 0.05]))
    walls = _union(_box([ROOM, 0.1, WALL_HEIGHT], [0, half + 0.05, WALL_HEIGHT / 2]),
                   _box([ROOM, 0.1, WALL_HEIGHT], [0, -half - 0.05, WALL_HEIGHT / 2]),
                   _box([0.1, ROOM, WALL_HEIGHT], [half + 0.05, 0, WALL_HEIGHT / 2]),
                   _box([0.1, ROOM, WALL_HEIGHT], [-half - 0.05, 0, WALL_HEIGHT / 2]))
    _write_mesh(assets / "walls.obj", walls)
    _write_checker(assets / "floor_texture.png")

    # The cabinet stands where the body faces after its turn, within reach of the left hand.
    final_xy = np.array([0.1, -0.1])
    facing = np.array([np.cos(yaw[-1]), np.sin(yaw[-1])])
    cabinet_xy = final_xy + 0.75 * facing
    cabinet_yaw = float(np.arctan2(-facing[1], -facing[0]))  # its door faces the body
    _write_cabinet(assets / "cabinet", frames)
    cabinet_pose = trimesh.transformations.rotation_matrix(cabinet_yaw - np.pi / 2, [0, 0, 1])
    cabinet_pose[:2, 3] = cabinet_xy

    manifest = {
        "format": "hsi-render/sequence-1", "name": "demo", "fps": 30, "frames": frames,
        "split": "none",
        "static": [
            {"name": "floor", "class": "floor", "mesh": "assets/floor.obj",
             "material": {"texture": "assets/floor_texture.png", "roughness": 0.7}},
            {"name": "walls", "class": "wall", "mesh": "assets/walls.obj",
             "material": {"base_color": [0.75, 0.72, 0.66], "roughness": 0.9}},
            {"name": "ceiling", "class": "ceiling", "mesh": "assets/ceiling.obj",
             "material": {"base_color": [0.8, 0.8, 0.8]}},
            {"name": "table", "class": "table", "mesh": "assets/table.obj",
             "material": {"base_color": [0.45, 0.28, 0.15], "roughness": 0.5}},
            {"name": "chair_1", "class": "rigid_chair", "mesh": "assets/chair.obj",
             "transform": _pose(table_center + [-0.9, 0.0], -np.pi / 2),
             "material": {"base_color": [0.2, 0.3, 0.5]}},
            {"name": "chair_2", "class": "rigid_chair", "mesh": "assets/chair.obj",
             "transform": _pose(table_center + [0.9, 0.0], np.pi / 2),
             "material": {"base_color": [0.2, 0.3, 0.5]}},
            {"name": "sofa", "class": "sofa", "mesh": "assets/sofa.obj",
             "transform": _pose([-1.0, 2.3], 0.0), "material": {"base_color": [0.5, 0.12, 0.12], "roughness": 0.8}},
        ],
        "rigid": [{"name": "bottle", "class": "bottle", "mesh": "assets/bottle.obj",
                   "poses": "assets/bottle_poses.npy",
                   "material": {"base_color": [0.1, 0.5, 0.2], "roughness": 0.2}}],
        "articulated": [{"name": "cabinet", "class": "cabinet", "urdf": "assets/cabinet/cabinet.urdf",
                         "joints": "assets/cabinet/joints.npz", "base_pose": cabinet_pose.tolist()}],
        "human": {"name": "human", "model": "assets/SMPLX_NEUTRAL.npz", "motion": "assets/motion.npz",
                  "motion_format": "smplx", "model_to_world": Y_UP_TO_Z_UP.tolist(),
                  "texture": "assets/body_texture.png"},
        "actions": {"names": ACTIONS, "labels": "assets/actions.npy"},
        "lights": [
            {"type": "area", "center": [-0.8, -0.6, WALL_HEIGHT - 0.01], "size": [0.8, 0.8], "radiance": 12.0},
            {"type": "area", "center": [1.0, 1.0, WALL_HEIGHT - 0.01], "size": [0.8, 0.8], "radiance": 12.0},
            {"type": "constant", "radiance": 0.05},
        ],
    }
    manifest_path = out / "sequence.yaml"
    write_text(manifest_path, yaml.safe_dump(manifest, sort_keys=False))
    return manifest_path


def _hand_frames(joints):
    """(T, 4, 4) right-hand frames from the wrist, middle and pinky knuckles."""
    wrist, middle, pinky = (joints[:, JOINT_INDEX[n]] for n in ("right_wrist", "right_middle1", "right_pinky1"))
    x = middle - wrist
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z = np.cross(x, pinky - wrist)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    out = np.tile(np.eye(4), (len(joints), 1, 1))
    out[:, :3, :3] = np.stack([x, y, z], axis=2)
    out[:, :3, 3] = wrist
    return out


def _grip_offset(model, vertices, hand, radius=0.035, distance=0.05):
    """Horizontal offset from the hand joint to the bottle's axis: of 16 directions, the one whose
    cylinder holds the fewest right-hand vertices (the palm side, with the fingers around it)."""
    hand_verts = vertices[model.vertex_part == PART_NAMES.index("right_hand") + 1]
    best, best_count = None, None
    for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        offset = distance * np.array([np.cos(angle), np.sin(angle), 0.0])
        axis = hand + offset
        count = int((np.linalg.norm((hand_verts - axis)[:, :2], axis=1) < radius).sum())
        if best_count is None or count < best_count:
            best, best_count = offset, count
    return best


def _pose(xy, yaw):
    m = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    m[:2, 3] = xy
    return m.tolist()


def _write_checker(path, size=256, squares=8):
    from PIL import Image

    idx = (np.arange(size) * squares // size)
    board = (idx[:, None] + idx[None, :]) % 2
    rgb = np.where(board[..., None] == 1, [200, 190, 170], [120, 100, 80]).astype(np.uint8)
    with atomic_path(path) as tmp:
        Image.fromarray(rgb).save(tmp, format="PNG")


def _write_cabinet(folder: Path, frames: int):
    """A cabinet (open-front carcass + door on a revolute hinge) as URDF + OBJ parts, and its
    door angle per frame. Object frame: z up, door on the -y face, hinge at x = -w/2."""
    folder.mkdir(parents=True, exist_ok=True)
    w, d, h, t = 0.6, 0.45, 0.9, 0.02
    carcass = _union(_box([w, d, t], [0, 0, t / 2]), _box([w, d, t], [0, 0, h - t / 2]),
                     _box([t, d, h], [-w / 2 + t / 2, 0, h / 2]), _box([t, d, h], [w / 2 - t / 2, 0, h / 2]),
                     _box([w, t, h], [0, d / 2 - t / 2, h / 2]), _box([w - 2 * t, d - 2 * t, t], [0, 0, h / 2]))
    door = _union(_box([w, t, h], [w / 2, -t / 2, h / 2]), _box([0.03, 0.03, 0.12], [w - 0.06, -t - 0.015, h / 2]))
    _write_mesh(folder / "body.obj", carcass)
    _write_mesh(folder / "door.obj", door)
    urdf = f"""<?xml version="1.0"?>
<robot name="demo_cabinet">
  <link name="base"/>
  <link name="body"><visual><geometry><mesh filename="body.obj"/></geometry></visual></link>
  <link name="door"><visual><geometry><mesh filename="door.obj"/></geometry></visual></link>
  <joint name="fixed_body" type="fixed"><parent link="base"/><child link="body"/></joint>
  <joint name="door_hinge" type="revolute">
    <parent link="body"/><child link="door"/>
    <origin xyz="{-w / 2} {-d / 2} 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="1.9" effort="1" velocity="1"/>
  </joint>
</robot>
"""
    write_text(folder / "cabinet.urdf", urdf)
    t = np.arange(frames) / max(frames - 1, 1)
    angle = 1.4 * _smoothstep((t - 0.72) / 0.22)
    with atomic_path(folder / "joints.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, door_hinge=angle)
