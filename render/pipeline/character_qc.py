"""What meta.json says of a sequence's rigged character (scenes/character/): which file drove
every frame, its bone convention and fit, and checks of the retargeting that fail on a broken
rig — the mapped joints' world positions against the SMPL-X body's (every frame), the
character's lowest foot point against the body's (up to SOLE_FRAMES frames), the largest rest
correction, the faces that turn over at the rest pose, and the silhouette IoU of the character
against the SMPL-X body from the render's own cameras (up to QC_FRAMES frames, pixel-centre
rays). `problems` lists what is past its bound; `hsi-render check` reports them."""
import numpy as np

from scenes import exact_math
from scenes.body.smplx_layout import JOINT_INDEX, JOINT_NAMES, PART_NAMES
from scenes.character.skinning import dominant_joint, skin_vertices
from scenes.character.unfold import face_normals, turned_over
from scenes.engines.mitsuba_runtime import init_mitsuba, make_mesh

QC_FRAMES = 8
SOLE_FRAMES = 64
# Past these a character is reported broken (README, "Characters"): the fixtures' figures with room.
SOLE_ERROR_BOUND_M = 0.025
TRUNK_CORRECTION_BOUND_DEG = 20
CORRECTION_BOUND_DEG = 40
TRUNK = ("pelvis", "spine1", "spine2", "spine3", "neck", "head", "left_hip", "right_hip", "left_knee", "right_knee")


def character_records(assembler, cameras, frames, variant):
    """The meta.json `character` block: the one person's record (one person), or {name: record}
    of each person with a character (several); None when nobody has one."""
    records = {p.name: character_record(p, cameras, frames, variant)
               for p in assembler.people if p.character is not None}
    if not records:
        return None
    return next(iter(records.values())) if len(assembler.people) == 1 else records


def character_record(person, cameras, frames, variant):
    """One person's record. cameras: {frame: camera} of the first view; frames: those rendered;
    variant: the render's Mitsuba variant (a --camera render has set none before this)."""
    driver = person.character
    everything = range(person.frames)
    joints = person.body_joints(everything)
    rig = person.character_joints(everything)
    mapped = sorted(driver.bone_map)
    error = np.linalg.norm(rig[:, [driver.bone_map[j] for j in mapped]] - joints[:, mapped], axis=2)
    sample = [frames[i] for i in np.unique(np.linspace(0, len(frames) - 1, min(QC_FRAMES, len(frames))).astype(int))] \
        if frames else []
    mi = init_mitsuba(variant)
    ious = [_silhouette_iou(mi, person, cameras[t], t) for t in sample if t in cameras]
    sole = _sole_error(person, driver)
    corrections = {JOINT_NAMES[j]: _angle_deg(driver.retarget.corrections[k]) for j, k in driver.bone_map.items()}
    worst = max(corrections, key=corrections.get)
    trunk = max((corrections[n] for n in TRUNK if n in corrections), default=0.0)
    flipped = _flipped_at_rest(driver)
    problems = []
    if sole is not None and sole["max_abs"] > SOLE_ERROR_BOUND_M:
        problems.append(f"the character's soles are {sole['max_abs'] * 100:.1f} cm from the body's "
                        f"(bound {SOLE_ERROR_BOUND_M * 100:g} cm)")
    if trunk > TRUNK_CORRECTION_BOUND_DEG or corrections[worst] > CORRECTION_BOUND_DEG:
        problems.append(f"a rest correction of {corrections[worst]:.0f} degrees at '{worst}' ({trunk:.0f} on the "
                        f"trunk and legs; bounds {TRUNK_CORRECTION_BOUND_DEG} there, {CORRECTION_BOUND_DEG} "
                        "elsewhere): check the bone map")
    if flipped["all"]:  # the rest pose's folds are unfolded (scenes/character/unfold.py): none is left on a sound rig
        problems.append(f"{flipped['all']} face(s), {flipped['share']:.1%} of the character's ({flipped['groin']} at the "
                        "pelvis and thighs), turn over at the rest pose: check the bone map")
    return {**driver.record(), "frames": "all",
            "qc": {"joint_error_m": {"mean": float(error.mean()), "max": float(error.max())},
                   "sole_error_m": sole,
                   "largest_rest_correction": {"bone": worst, "degrees": round(corrections[worst], 2),
                                               "trunk_degrees": round(trunk, 2)},
                   "flipped_faces_at_rest": flipped,
                   "silhouette_iou": {"frames": sample, "per_frame": [round(v, 4) for v in ious],
                                      "mean": float(np.mean(ious)) if ious else None},
                   "problems": problems,
                   "note": "joint error: the character's mapped joints against the SMPL-X joints, world, every "
                           "frame (with fit: skeleton, only the feet's sole lift); sole error: the character's "
                           "lowest foot point less the body's along the world's up; largest rest correction: a "
                           "bone's turn from the aligned bind pose to SMPL-X's T-pose; flipped faces: turned over "
                           "at the rest pose against the bind pose, after the rest pose's folds are unfolded "
                           "(groin: the pelvis's and thighs'; largest unfold: the most a vertex was moved to "
                           "unfold them); silhouette "
                           "IoU: the character's pixels against the SMPL-X body's, pixel-centre rays from the "
                           "render's own camera"}}


def _angle_deg(rotation):
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1))))


def _sole_error(person, driver):
    """{max_abs, mean, frames}: the character's lowest foot point less the SMPL-X body's along
    the world's up, at up to SOLE_FRAMES frames spread over the sequence; None for a rig with no
    feet mapped."""
    retarget = driver.retarget
    if not retarget.feet:
        return None
    frames = np.unique(np.linspace(0, person.frames - 1, min(SOLE_FRAMES, person.frames)).astype(int))
    feet = np.isin(person.body_model.vertex_part, [PART_NAMES.index(f"{side}_foot") + 1 for side in ("left", "right")])
    body_low = np.array([b.vertices[feet, 2].min() for b in person.bodies(frames)])
    character_low = np.array([min(v[retarget.foot_vertices(mesh, side), 2].min(initial=np.inf)
                                  for v, mesh in zip(vertices, driver.meshes) for side in ("left", "right"))
                              for vertices, _ in person.posed_character(frames)])
    error = character_low - body_low
    return {"max_abs": float(np.abs(error).max()), "mean": float(error.mean()), "frames": int(len(frames))}


def _flipped_at_rest(driver):
    """{all, share, groin, largest_unfold_m}: faces whose normal turns over between the aligned
    bind pose and SMPL-X's rest pose (share: of all the character's faces), and the largest move
    the unfold made to the rest pose's vertices."""
    retarget = driver.retarget
    matrices, _ = retarget.rest_pose()
    groin = [driver.bone_map[JOINT_INDEX[n]] for n in ("pelvis", "left_hip", "right_hip")  # hips: the thigh bones
             if JOINT_INDEX[n] in driver.bone_map]
    total = in_groin = faces = 0
    largest_unfold = 0.0
    for mesh, posed in zip(driver.meshes, retarget.skinned(matrices)):
        plain = skin_vertices(mesh, matrices)[0]  # the rig's own bind vertices
        largest_unfold = max(largest_unfold, float(np.linalg.norm(posed[0] - plain, axis=1).max()))
        faces += len(mesh.faces)
        f = mesh.faces
        bind_normals = face_normals(exact_math.matrix_vector(retarget.to_body, mesh.vertices.astype(np.float64)), f)
        flipped = turned_over(bind_normals, posed[0], f)
        total += int(flipped.sum())
        in_groin += int((flipped & np.isin(dominant_joint(mesh)[f], groin).all(1)).sum())
    return {"all": total, "share": round(total / max(faces, 1), 5), "groin": in_groin,
            "largest_unfold_m": round(largest_unfold, 6)}


def _silhouette_iou(mi, person, camera, t):
    origin, dirs, _ = camera.pixel_rays()
    rays = mi.Ray3f(mi.Point3f(*(mi.Float(np.full(len(dirs), c, np.float32)) for c in origin)),
                    mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3))))
    masks = []
    for vertices, faces in ((person.body(t).vertices, person.body_model.faces),
                            (person.surface(t).vertices, person.surface_model.faces)):
        scene = mi.load_dict({"type": "scene", "human": make_mesh(mi, "human", vertices, faces)})
        masks.append(np.asarray(scene.ray_intersect_preliminary(rays).is_valid()))
    union = (masks[0] | masks[1]).sum()
    return float((masks[0] & masks[1]).sum() / union) if union else 1.0
