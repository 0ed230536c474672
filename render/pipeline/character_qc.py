"""What meta.json says of a sequence's rigged character (scenes/character/): which file drove
every frame, its bone convention and fit, and two checks of the retargeting — the mapped joints'
world positions against the SMPL-X body's (mean, max, every frame) and the silhouette IoU of the
character against the SMPL-X body from the render's own cameras (at up to QC_FRAMES frames,
pixel-centre rays)."""
import numpy as np

from scenes.engines.mitsuba_runtime import make_mesh

QC_FRAMES = 8


def character_records(assembler, cameras, frames):
    """The meta.json `character` block: the one person's record (one person), or {name: record}
    of each person with a character (several); None when nobody has one."""
    records = {p.name: character_record(p, cameras, frames) for p in assembler.people if p.character is not None}
    if not records:
        return None
    return next(iter(records.values())) if len(assembler.people) == 1 else records


def character_record(person, cameras, frames):
    """One person's record. cameras: {frame: camera} of the first view; frames: those rendered."""
    driver = person.character
    everything = range(person.frames)
    joints = person.body_joints(everything)
    rig = person.character_joints(everything)
    mapped = sorted(driver.bone_map)
    error = np.linalg.norm(rig[:, [driver.bone_map[j] for j in mapped]] - joints[:, mapped], axis=2)
    sample = [frames[i] for i in np.unique(np.linspace(0, len(frames) - 1, min(QC_FRAMES, len(frames))).astype(int))] \
        if frames else []
    ious = [_silhouette_iou(person, cameras[t], t) for t in sample if t in cameras]
    return {**driver.record(), "frames": "all",
            "qc": {"joint_error_m": {"mean": float(error.mean()), "max": float(error.max())},
                   "silhouette_iou": {"frames": sample, "per_frame": [round(v, 4) for v in ious],
                                      "mean": float(np.mean(ious)) if ious else None},
                   "note": "joint error: the character's mapped joints against the SMPL-X joints, world, every "
                           "frame (0 with fit: skeleton); silhouette IoU: the character's pixels against the "
                           "SMPL-X body's, pixel-centre rays from the render's camera"}}


def _silhouette_iou(person, camera, t):
    import mitsuba as mi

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
