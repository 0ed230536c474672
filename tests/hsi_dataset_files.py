"""Files of the human–object datasets written here in each dataset's own layout (keys, shapes,
dtypes, nesting as its loader reads them: ../shared/reference/hsi_datasets.md); no sample can be
had. Each writer returns a Written: the manifest's person entry, and the truth the tests check
against, computed from the arrays written (never from the project's readers): per source frame
the SMPL-X parameters, the dataset's transform to the z-up world, and each object's world
vertices by the dataset's own placement formula.
"""
import json
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

FRAMES = 12
OPENCV_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


@dataclass
class Written:
    person: dict                 # the manifest's human entry (motion, motion_format, sequence, ...)
    fps: float                   # the file's own frame rate
    params: dict                 # SMPL-X parameters per source frame (hands as stored: PCA or axis-angle)
    to_world: np.ndarray         # the dataset's frame -> the z-up world (before any floor lift)
    objects: dict = field(default_factory=dict)  # name -> (mesh vertices (V, 3), (T, 4, 4) placement in the dataset's frame)
    use_pca: bool = False
    flat_hand_mean: bool = True
    v_template: np.ndarray | None = None
    smplh: bool = False
    on_floor: bool = False       # the take is set on the floor by its lowest body point
    scene: Path | None = None


def _pose(rng, frames=FRAMES, hand_width=45):
    t = np.linspace(0, 1, frames)[:, None]
    body = 0.15 * np.sin(2 * np.pi * t + rng.uniform(0, 2 * np.pi, 63)) * rng.uniform(0.3, 1.0, 63)
    return {"global_orient": np.column_stack([np.full(frames, 0.05), 0.4 * t[:, 0], np.zeros(frames)]),
            "body_pose": body, "transl": np.column_stack([0.3 * t[:, 0], np.zeros(frames), np.full(frames, 0.9)]),
            "left_hand_pose": 0.2 * rng.standard_normal((frames, hand_width)),
            "right_hand_pose": 0.2 * rng.standard_normal((frames, hand_width))}


def _box_mesh(path, size=(0.4, 0.3, 0.5)):
    mesh = trimesh.creation.box(size)
    mesh.apply_translation([0.05, -0.02, 0.1])  # not centred: the placement's translation shows
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return np.asarray(trimesh.load(path, force="mesh", process=False).vertices, np.float64)


def _track(rng, frames=FRAMES, height=0.0):
    """(T, 3, 3) rotations and (T, 3) translations of a carried object."""
    t = np.linspace(0, 1, frames)
    rot = Rotation.from_euler("zyx", np.column_stack([0.8 * t, 0.3 * np.sin(3 * t), 0.1 * t])).as_matrix()
    trans = np.column_stack([0.2 + 0.4 * t, 0.5 + 0.1 * t, height + 0.6 * np.sin(np.pi * t)])
    return rot, trans


def _at_wrist(model, p, rot, scale=None, use_pca=False, flat_hand_mean=True):
    """Translations that put the box's centre on the right wrist (joint 21) on every frame: the
    hand holds it, so B.6 contact has something to find."""
    from tests.independent_smplx import smplx_joints

    if model is None:
        return None
    wrist = smplx_joints(model, p, range(len(rot)), use_pca, flat_hand_mean)[:, 21]
    centre = np.array([0.05, -0.02, 0.1]) * (np.ones((len(rot), 1)) if scale is None else np.asarray(scale).reshape(-1, 1))
    return wrist - np.einsum("tij,tj->ti", rot, centre)


def _rigid(rot, trans, scale=None):
    poses = np.tile(np.eye(4), (len(rot), 1, 1))
    poses[:, :3, :3] = rot * (1.0 if scale is None else np.asarray(scale).reshape(-1, 1, 1))
    poses[:, :3, 3] = trans
    return poses


def write_omomo(root, model=None, seed=0):
    """root/train_diffusion_manip_seq_joints24.p (joblib) with two sequences, and
    root/captured_objects/<object>_cleaned_simplified.obj."""
    import joblib

    rng = np.random.default_rng(seed)
    root = Path(root)
    data, truth = {}, None
    for index, name in enumerate(["sub3_largebox_003", "sub7_woodchair_012"]):
        p = _pose(rng)
        rot, trans = _track(rng)
        # OMOMO's objects keep one scale; the reader also takes one per frame (the first sequence)
        scale = 1.0 + 0.05 * np.arange(FRAMES) if index == 0 else np.full(FRAMES, 1.1)
        held = _at_wrist(model, {"global_orient": p["global_orient"], "body_pose": p["body_pose"],
                                 "transl": p["transl"]}, rot.astype(np.float32).astype(np.float64), scale)
        trans = trans if held is None else held
        data[index] = {"seq_name": name, "trans": p["transl"], "root_orient": p["global_orient"],
                       "pose_body": p["body_pose"], "betas": 0.3 * rng.standard_normal((1, 16)),
                       "gender": "male", "obj_rot": rot.astype(np.float32), "obj_trans": trans[:, :, None],
                       "obj_scale": scale, "obj_com_pos": trans}
        vertices = _box_mesh(root / "captured_objects" / f"{name.split('_')[1]}_cleaned_simplified.obj")
        if index == 1:
            truth = Written({"motion": str(root / "train_diffusion_manip_seq_joints24.p"), "motion_format": "omomo",
                             "sequence": name}, 30.0,
                            {"global_orient": p["global_orient"], "body_pose": p["body_pose"], "transl": p["transl"],
                             "betas": data[index]["betas"][0]}, np.eye(4),
                            {"woodchair": (vertices, _rigid(rot.astype(np.float32).astype(np.float64), trans, scale))})
    joblib.dump(data, root / "train_diffusion_manip_seq_joints24.p")
    return truth


def write_grab(root, standin_path, seed=1):
    """root/grab/s1/cubesmall_lift_1.npz (pickled dicts), root/tools/subject_meshes/male/s1.ply
    (the personalised template), root/tools/object_meshes/contact_meshes/{cubesmall,table}.ply."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    frames = 4 * FRAMES  # 120 fps
    p = _pose(rng, frames, hand_width=24)
    template = np.load(standin_path)["v_template"].astype(np.float64)
    vtemp = template * 1.05 + [0.0, 0.01, 0.0]  # a subject's own shape, not reachable by betas
    faces = np.load(standin_path)["f"]
    subject = root / "tools" / "subject_meshes" / "male" / "s1.ply"
    subject.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vtemp, faces, process=False).export(subject)
    vtemp = np.asarray(trimesh.load(subject, force="mesh", process=False).vertices, np.float64)
    meshes = root / "tools" / "object_meshes" / "contact_meshes"
    cube = _box_mesh(meshes / "cubesmall.ply", (0.1, 0.1, 0.1))
    table = _box_mesh(meshes / "table.ply", (1.0, 0.6, 0.05))
    rot, trans = _track(rng, frames)
    from tests.independent_smplx import smplx_joints

    wrist = smplx_joints(standin_path, p, range(frames), True, False, vtemp)[:, 21]
    trans = wrist - np.einsum("tij,j->ti", rot, [0.05, -0.02, 0.1])  # the hand holds the cube
    orient = Rotation.from_matrix(rot).as_rotvec()
    table_orient = np.zeros((frames, 3))
    table_trans = np.tile([0.5, 0.5, 0.7], (frames, 1))
    zeros = np.zeros((frames, 3))
    body = {"params": {**{k: p[k] for k in ("global_orient", "body_pose", "transl", "left_hand_pose",
                                           "right_hand_pose")},
                       "jaw_pose": zeros, "leye_pose": zeros, "reye_pose": zeros,
                       "fullpose": np.zeros((frames, 165))},
            "vtemp": "tools/subject_meshes/male/s1.ply"}
    path = root / "grab" / "s1" / "cubesmall_lift_1.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, sbj_id="s1", obj_name="cubesmall", gender="male", motion_intent="lift", framerate=120.0,
             n_frames=frames, n_comps=24, body=body,
             object={"params": {"global_orient": orient, "transl": trans},
                     "object_mesh": "tools/object_meshes/contact_meshes/cubesmall.ply"},
             table={"params": {"global_orient": table_orient, "transl": table_trans},
                    "table_mesh": "tools/object_meshes/contact_meshes/table.ply"},
             contact={"body": np.zeros((frames, 10475), np.int8), "object": np.zeros((frames, 8), np.int8)})
    objects = {"cubesmall": (cube, _rigid(Rotation.from_rotvec(orient).as_matrix(), trans)),
               "table": (table, _rigid(np.tile(np.eye(3), (frames, 1, 1)), table_trans))}
    return Written({"motion": str(path), "motion_format": "grab"}, 120.0,
                   {k: p[k] for k in ("global_orient", "body_pose", "transl", "left_hand_pose", "right_hand_pose")},
                   np.eye(4), objects, use_pca=True, flat_hand_mean=False, v_template=vtemp)


def _smplh_poses(p):
    return np.concatenate([p["global_orient"], p["body_pose"], p["left_hand_pose"], p["right_hand_pose"]], 1)


def write_behave(root, packed=False, model=None, seed=2):
    """root/sequences/Date03_Sub04_boxmedium_lift/ (per-frame pickles, or the packed npz) and
    root/objects/boxmedium/boxmedium.obj; bodies and objects in camera 1's OpenCV frame."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    p = _pose(rng)
    # in the camera's frame: the person 2.5 m in front, standing along -y (y is down)
    cam = OPENCV_TO_Z_UP[:3, :3].T
    p["global_orient"] = (Rotation.from_matrix(cam) * Rotation.from_rotvec(p["global_orient"])).as_rotvec()
    p["transl"] = p["transl"] @ cam.T + [0.0, 0.3, 2.5]
    rot, trans = _track(rng)
    rot = np.einsum("ij,tjk->tik", cam, rot)
    trans = trans @ cam.T + [0.0, 0.3, 2.5]
    held = _at_wrist(model, p, rot)
    trans = trans if held is None else held
    orient = Rotation.from_matrix(rot).as_rotvec()
    seq = root / "sequences" / "Date03_Sub04_boxmedium_lift"
    seq.mkdir(parents=True, exist_ok=True)
    poses = _smplh_poses(p)
    betas = 0.5 * rng.standard_normal(10)
    if packed:
        times = np.arange(FRAMES) / 30.0
        np.savez(seq / "smpl_fit_all.npz", poses=poses, betas=np.tile(betas, (FRAMES, 1)), trans=p["transl"],
                 frame_times=times)
        np.savez(seq / "object_fit_all.npz", angles=orient, trans=trans, frame_times=times)
    else:
        for k in range(FRAMES):
            frame = seq / f"t{k:04d}.000"
            (frame / "person" / "fit02").mkdir(parents=True, exist_ok=True)
            (frame / "boxmedium" / "fit01").mkdir(parents=True, exist_ok=True)
            with open(frame / "person" / "fit02" / "person_fit.pkl", "wb") as fh:
                pickle.dump({"pose": poses[k], "betas": betas, "trans": p["transl"][k]}, fh)
            with open(frame / "boxmedium" / "fit01" / "boxmedium_fit.pkl", "wb") as fh:
                pickle.dump({"angle": orient[k], "trans": trans[k]}, fh)
    vertices = _box_mesh(root / "objects" / "boxmedium" / "boxmedium.obj")
    return Written({"motion": str(seq), "motion_format": "behave"}, 30.0,
                   {k: p[k] for k in ("global_orient", "body_pose", "transl", "left_hand_pose", "right_hand_pose")},
                   OPENCV_TO_Z_UP, {"boxmedium": (vertices, _rigid(Rotation.from_rotvec(orient).as_matrix(), trans))},
                   smplh=True, on_floor=True)


def _prox_fits(folder, p, rng, fit_name="000.pkl"):
    betas = 0.4 * rng.standard_normal((1, 10))
    for k in range(FRAMES):
        frame = folder / f"s001_frame_{k + 1:05d}__00.00.{k:02d}.000"
        frame.mkdir(parents=True, exist_ok=True)
        fit = {key: p[key][k:k + 1].astype(np.float32) for key in ("global_orient", "body_pose", "transl",
                                                                  "left_hand_pose", "right_hand_pose")}
        fit.update(jaw_pose=np.zeros((1, 3), np.float32), leye_pose=np.zeros((1, 3), np.float32),
                   reye_pose=np.zeros((1, 3), np.float32), expression=np.zeros((1, 10), np.float32),
                   betas=betas.astype(np.float32), camera_rotation=np.eye(3)[None], camera_translation=np.zeros((1, 3)))
        with open(frame / fit_name, "wb") as fh:
            pickle.dump(fit, fh)
    return betas[0].astype(np.float32).astype(np.float64)


def _as_stored(p, keys=("global_orient", "body_pose", "transl", "left_hand_pose", "right_hand_pose")):
    return {k: p[k].astype(np.float32).astype(np.float64) for k in keys}


def write_prox(root, seed=3):
    """root/PROXD/N3OpenArea_00157_01/results/<frame>/000.pkl, root/cam2world/N3OpenArea.json,
    root/scenes/N3OpenArea.ply."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    p = _pose(rng, hand_width=12)
    cam2world = np.eye(4)
    cam2world[:3, :3] = Rotation.from_euler("xyz", [-100, 5, 30], degrees=True).as_matrix()
    cam2world[:3, 3] = [1.0, -2.0, 1.5]
    recording = root / "PROXD" / "N3OpenArea_00157_01"
    betas = _prox_fits(recording / "results", p, rng)
    (root / "cam2world").mkdir(parents=True, exist_ok=True)
    (root / "cam2world" / "N3OpenArea.json").write_text(json.dumps(cam2world.tolist()))
    scan = root / "scenes" / "N3OpenArea.ply"
    scan.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box([6, 6, 0.1], trimesh.transformations.translation_matrix([0, 0, -0.05])).export(scan)
    return Written({"motion": str(recording), "motion_format": "prox"}, 30.0, {**_as_stored(p), "betas": betas},
                   cam2world, use_pca=True, flat_hand_mean=False, scene=scan)


def write_intercap(root, calibrated=True, model=None, seed=4):
    """root/Res/01/08_suitcase/Seg_0/<frame>/000.pkl, res.pkl (per-frame dicts), calibration.json;
    root/objects/08_suitcase.ply."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    p = _pose(rng, hand_width=12)
    segment = root / "Res" / "01" / "08_suitcase" / "Seg_0"
    betas = _prox_fits(segment, p, rng)
    rot, trans = _track(rng)
    held = _at_wrist(model, {**_as_stored(p), "betas": betas}, rot, use_pca=True, flat_hand_mean=False)
    trans = trans if held is None else held
    orient = Rotation.from_matrix(rot).as_rotvec()
    with open(segment / "res.pkl", "wb") as fh:
        pickle.dump([{"ob_pose": orient[k], "ob_trans": trans[k], "obj_name": "08_suitcase"} for k in range(FRAMES)], fh)
    to_world = OPENCV_TO_Z_UP.copy()
    if calibrated:
        to_world = np.eye(4)
        to_world[:3, :3] = Rotation.from_euler("x", -95, degrees=True).as_matrix()
        to_world[:3, 3] = [0.2, 0.1, 1.3]
        (segment / "calibration.json").write_text(json.dumps({"R": to_world[:3, :3].tolist(), "T": to_world[:3, 3].tolist()}))
    vertices = _box_mesh(root / "objects" / "08_suitcase.ply")
    return Written({"motion": str(segment), "motion_format": "intercap"}, 30.0, {**_as_stored(p), "betas": betas},
                   to_world, {"08_suitcase": (vertices, _rigid(Rotation.from_rotvec(orient).as_matrix(), trans))},
                   use_pca=True, flat_hand_mean=False, on_floor=not calibrated)


def write_circle(root, seed=5):
    """root/subj1/a_to_b_1.npz (AMASS layout, Y up, 120 fps) and root/subj1/scene.glb."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    frames = 4 * FRAMES
    p = _pose(rng, frames)
    y_up = Y_UP_TO_Z_UP[:3, :3].T
    p["global_orient"] = (Rotation.from_matrix(y_up) * Rotation.from_rotvec(p["global_orient"])).as_rotvec()
    p["transl"] = p["transl"] @ y_up.T
    poses = np.concatenate([p["global_orient"], p["body_pose"], np.zeros((frames, 9)), p["left_hand_pose"],
                            p["right_hand_pose"]], 1)
    folder = root / "subj1"
    folder.mkdir(parents=True, exist_ok=True)
    betas = 0.3 * rng.standard_normal(16)
    np.savez(folder / "a_to_b_1.npz", poses=poses, trans=p["transl"], betas=betas, gender="female",
             mocap_framerate=120.0, surface_model_type="smplx")
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box([5, 0.1, 5]), node_name="floor",
                       transform=trimesh.transformations.translation_matrix([0, -0.05, 0]))
    scene.export(folder / "scene.glb")
    return Written({"motion": str(folder / "a_to_b_1.npz"), "motion_format": "circle"}, 120.0,
                   {**{k: p[k] for k in ("global_orient", "body_pose", "transl", "left_hand_pose", "right_hand_pose")},
                    "betas": betas}, Y_UP_TO_Z_UP, scene=folder / "scene.glb")


def write_hoim3(root, transposed=False, seed=6):
    """root/smplx/subject01_bench.npz, root/object/subject01_bench.npz (object_R maybe stored
    transposed, as one upload did), root/object_mesh/bench.obj. The bench (long along x) turns
    a quarter about z and rocks about its long axis, resting on the floor on every frame; read
    transposed, it would rock about its short axis and sink through the floor."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    p = _pose(rng)
    for folder in ("smplx", "object"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    betas = 0.2 * rng.standard_normal(10)
    np.savez(root / "smplx" / "subject01_bench.npz", betas=betas, **p)
    vertices = _box_mesh(root / "object_mesh" / "bench.obj", (1.2, 0.3, 0.4))
    t = np.linspace(0, 1, FRAMES)
    rot = (Rotation.from_euler("z", (np.pi / 2 + 0.2 * t)[:, None]) * Rotation.from_euler("x", (0.5 * t)[:, None])).as_matrix()
    trans = np.column_stack([1.0 + 0.2 * t, 0.5 * t, np.zeros(FRAMES)])
    trans[:, 2] = -np.einsum("tij,vj->tvi", rot, vertices)[..., 2].min(axis=1)  # resting on the floor
    stored = np.swapaxes(rot, 1, 2) if transposed else rot
    np.savez(root / "object" / "subject01_bench.npz", object_R=stored, object_T=trans, object_name="bench")
    return Written({"motion": str(root / "smplx" / "subject01_bench.npz"), "motion_format": "hoim3"}, 30.0,
                   {**p, "betas": betas}, np.eye(4), {"bench": (vertices, _rigid(rot, trans))})
