"""`hsi-render export-rerun DIR --out FILE.rrd`: a rendered sequence as a Rerun recording, for
3-D inspection (`rerun FILE.rrd`). Per frame, on the timelines `frame` (the frame number) and
`time` (seconds at the sequence's fps):

  world/camera                 the camera's pose (Transform3D, camera to world) and Pinhole (K
                               in Rerun's image space, whose pixel centres are at +0.5: OpenCV's
                               K with the principal point moved by half a pixel; axes x right,
                               y down, z forward)
  world/camera/rgb             the sRGB image; world/camera/depth planar depth, metres
  world/camera/instance|semantic|part   segmentation images, each under its annotation
                               context (ids -> names and colours: the label table, the class
                               table, the body parts), so hovering shows the label
  world/camera/keypoints/<person>       the 55 SMPL-X joints in pixels (Rerun's +0.5 convention;
                               visible in the person's colour, occluded in grey), class 0 of the
                               keypoints' context: SMPL-X's joint names and kinematic-tree
                               connections
  world/people/<person>/body   the posed SMPL-X body (Mesh3D, the labels' body: its faces and
                               colour logged once, static; its vertices and normals per frame)
  world/people/<person>/contact the body vertices in contact (Points3D, coloured by the
                               touched instance)
  world/objects/<name>         every instance's mesh (static ones once, as static data;
                               moving ones per frame)

World: z-up metres, as the render's. Images, depth and ids are the render's own files (PNG and
EXR); the geometry is posed from the sequence's manifest (meta.json `manifest`, with its drawn
people). The recording opens on a blueprint: the camera's RGB (with keypoints) and its
segmentation side by side, the 3-D world in a second tab."""
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import JOINT_NAMES, PARENTS, PART_NAMES
from scenes.errors import InputError
from scenes.io_utils import atomic_path

from ..output import writers
from ..output.dataset import RenderedSequence
from ..output.layout import rendered_folders

SEGMENTATIONS = ("instance", "semantic", "part")
OCCLUDED_GREY = [150, 150, 150]  # an occluded keypoint's colour (a visible one has its person's)
RERUN_PIXEL_CENTRE = 0.5         # Rerun's image space: pixel (u, v) covers [u, u + 1); OpenCV's centre is at u


def rerun_intrinsics(K):
    """OpenCV's K (pixel centres at integers) in Rerun's image space (centres at +0.5)."""
    K = np.array(K, np.float64)
    K[0, 2] += RERUN_PIXEL_CENTRE
    K[1, 2] += RERUN_PIXEL_CENTRE
    return K


def _blueprint():
    import rerun.blueprint as rrb

    camera = rrb.Horizontal(
        rrb.Spatial2DView(name="RGB + keypoints", origin="world/camera",
                          contents=["world/camera/rgb", "world/camera/keypoints/**"]),
        rrb.Spatial2DView(name="segmentation", origin="world/camera",
                          contents=["world/camera/instance", "world/camera/keypoints/**"]),
        name="camera")
    return rrb.Blueprint(rrb.Tabs(camera, rrb.Spatial3DView(name="world", origin="world"), active_tab=0),
                         collapse_panels=False)
TIMELINE, CLOCK = "frame", "time"


def _hex_rgb(i):
    return [int(c) for c in writers.id_palette(np.array([i]))[0]]


def _contexts(rr, seq):
    """{channel: AnnotationContext}: the ids of instance, semantic and part, and the keypoints'."""
    instances = {int(k): v for k, v in seq.labels["instances"].items()}
    classes = {int(k): v for k, v in seq.labels.get("classes", {}).items()}
    out = {
        "instance": rr.AnnotationContext([rr.AnnotationInfo(id=i, label=f"{v['name']} ({v['class']})", color=_hex_rgb(i))
                                          for i, v in sorted(instances.items())]),
        "semantic": rr.AnnotationContext([rr.AnnotationInfo(id=i, label=str(name), color=_hex_rgb(i))
                                          for i, name in sorted(classes.items())]),
        "part": rr.AnnotationContext([rr.AnnotationInfo(id=k + 1, label=name, color=_hex_rgb(k + 1))
                                      for k, name in enumerate(PART_NAMES)]),
    }
    skeleton = rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="SMPL-X"),
        keypoint_annotations=[rr.AnnotationInfo(id=j, label=name) for j, name in enumerate(JOINT_NAMES)],
        keypoint_connections=[(int(j), int(p)) for j, p in enumerate(PARENTS) if p >= 0])
    out["keypoints"] = rr.AnnotationContext([skeleton])
    return out


def export_rerun(root, out_file, progress=True):
    """Write the recording of the one sequence folder under root; -> {frames, entities}."""
    import rerun as rr
    from tqdm import tqdm

    from scenes.assembler import SceneAssembler

    folders = rendered_folders(root)
    if len(folders) != 1:
        raise InputError(f"{len(folders)} sequence folders here: point export-rerun at one of them", file=root)
    seq = RenderedSequence(folders[0])
    seq.cameras  # every file checked before the recording starts: a refusal is its one line, no progress bar
    for k in range(len(seq.people)):
        seq.annotation("keypoints", k), seq.annotation("contact", k)
    sequence = seq.source_sequence()
    assembler = SceneAssembler(sequence) if sequence is not None else None
    out_file = Path(out_file)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fps = float(seq.meta.get("fps", 30.0))
    rec = rr.RecordingStream("hsi-render", recording_id=f"hsi-render/{seq.name}")
    entities = set()
    with atomic_path(out_file) as tmp:
        rec.save(str(tmp), default_blueprint=_blueprint())

        def log(path, item, static=False):
            entities.add(path)
            rec.log(path, item, static=static)

        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for name, context in _contexts(rr, seq).items():
            log(f"world/camera/{name}", context, static=True)
        names = {i.id: i for i in (assembler.instances if assembler else [])}
        for iid, person in (zip([p for p, _ in seq.people], assembler.people) if assembler else []):
            # the faces once: they were 60 of the recording's 181 decoded MB when logged per frame
            log(f"world/people/{person.name}/body", rr.Mesh3D.from_fields(
                triangle_indices=person.body_model.faces, albedo_factor=_hex_rgb(iid)), static=True)
        for inst in names.values():
            if not inst.dynamic:
                vertices, faces = _world_mesh(inst, 0)
                log(f"world/objects/{inst.name}", rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces,
                                                          albedo_factor=_hex_rgb(inst.id)), static=True)
        for t in tqdm(seq.frames, desc="export-rerun", unit="frame", disable=not progress):
            rec.set_time(TIMELINE, sequence=int(t))
            rec.set_time(CLOCK, duration=float(t) / fps)
            frame = seq.frame(t)
            K, w2c = seq.cameras[t]
            c2w = np.linalg.inv(w2c)
            height, width = frame.size
            log("world/camera", rr.Transform3D(translation=c2w[:3, 3], mat3x3=c2w[:3, :3]))
            log("world/camera", rr.Pinhole(image_from_camera=rerun_intrinsics(K), width=width, height=height,
                                           camera_xyz=rr.ViewCoordinates.RDF))
            if frame.rgb is not None:
                log("world/camera/rgb", rr.Image(frame.rgb))
            depth = frame.channel("depth")
            if depth is not None:
                log("world/camera/depth", rr.DepthImage(np.where(np.isfinite(depth), depth, 0).astype(np.float32),
                                                        meter=1.0))
            for name in SEGMENTATIONS:
                ids = frame.channel(name)
                if ids is not None:
                    log(f"world/camera/{name}", rr.SegmentationImage(ids.astype(np.uint16 if ids.max(initial=0) < 65536
                                                                                 else np.uint32)))
            for k, (iid, person) in enumerate(seq.people):
                row = seq.row_of("keypoints", t, k)
                if row is not None:
                    kp = seq.annotation("keypoints", k)
                    visibility = kp["visibility"][row]
                    shown = visibility > 0
                    colours = np.where((visibility[shown] == 2)[:, None], _hex_rgb(iid), OCCLUDED_GREY)
                    log(f"world/camera/keypoints/{person}", rr.Points2D(
                        kp["joints_2d"][row][shown] + RERUN_PIXEL_CENTRE, class_ids=0,
                        keypoint_ids=np.flatnonzero(shown), colors=colours.astype(np.uint8), radii=-2.0))
                if assembler is not None:
                    _log_person(rr, log, seq, assembler.people[k], k, t, iid)
            for inst in names.values():
                if inst.dynamic:
                    vertices, faces = _world_mesh(inst, t)
                    log(f"world/objects/{inst.name}", rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces,
                                                              albedo_factor=_hex_rgb(inst.id)))
        rec.flush()
        rec.disconnect()
    return {"frames": len(seq.frames), "entities": sorted(entities), "file": str(out_file)}


def _log_person(rr, log, seq, person, k, t, iid):
    body = person.body(t)
    log(f"world/people/{person.name}/body", rr.Mesh3D.from_fields(vertex_positions=body.vertices,
                                                                  vertex_normals=body.normals))
    row = seq.row_of("contact", t, k)
    if row is not None:
        touched = seq.annotation("contact", k)["contact_instance"][row]
        where = np.flatnonzero(touched >= 0)
        log(f"world/people/{person.name}/contact", rr.Points3D(
            body.vertices[where], colors=writers.id_palette(touched[where]), radii=0.005))


def _world_mesh(inst, t):
    """An instance's parts at frame t as one world mesh."""
    from scenes.conventions import transform_points
    from scenes.engines.mitsuba_runtime import concatenate_meshes

    vertices, faces, _ = concatenate_meshes([(transform_points(m, part.vertices), part.faces)
                                             for part, m in zip(inst.parts, inst.part_transforms(t))])
    return vertices, faces
