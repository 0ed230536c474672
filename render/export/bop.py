"""`hsi-render export-bop DATASET --out DIR`: the objects of a rendered dataset in the BOP
layout (thodan/bop_toolkit docs/bop_datasets_format.md), for 6D object pose training:

  models/obj_<id>.ply       each object's mesh in millimetres (ASCII PLY with vertex normals),
                            origin at its 3D box centre; models/models_info.json: diameter (the
                            largest vertex distance), min_x/y/z, size_x/y/z (mm)
  <split>_pbr/<scene>/      one BOP scene per sequence folder (scene ids in sorted folder order):
    rgb/<im>.png            the render's own RGB; depth/<im>.png uint16, depth in mm =
                            value x depth_scale (DEPTH_SCALE; 0: no surface or beyond the range)
    mask/<im>_<k>.png       the object's whole silhouette (the amodal mask); mask_visib/ its
                            visible pixels (the pixel-centre `instance` channel, so two objects'
                            visible masks never overlap)
    scene_camera.json       cam_K, depth_scale, cam_R_w2c, cam_t_w2c (mm)
    scene_gt.json           per image: [{obj_id, cam_R_m2c, cam_t_m2c (mm)}]
    scene_gt_info.json      bbox_obj, bbox_visib (x, y, w, h), px_count_all/valid/visib, visib_fract
  Image ids are the rendered frame numbers.

scene_gt_info follows bop_toolkit's scripts/calc_gt_info.py: px_count_all and bbox_obj count
the object's whole silhouette, also where the frame cuts it (the toolkit renders on a canvas
three times the image's size, the image in its middle; so does WholeSilhouettes here, by
pixel-centre rays against the object alone), visib_fract = px_count_visib / px_count_all, a box
is [x_min, y_min, x_max - x_min, y_max - y_min] of the pixels (misc.calc_2d_bbox), and both
boxes are [-1, -1, -1, -1] when no pixel is visible. One departure, on purpose (README): the
visible pixels are the exact instance channel's, not the toolkit's depth test with its 15 mm
tolerance.

Exported: the rigid and static object instances (not the human, the room's floor, walls and
ceiling, lights, nor articulated objects, whose shape changes) in frames that hold their amodal
mask: rigid objects always have one under the `amodal` pass; static ones when `--amodal NAMES`
asked for them. Identical meshes share one obj_id. BOP's axes are OpenCV's camera axes; the
world is hsi-render's z-up world (cam_*_w2c).
"""
import hashlib
import json
from pathlib import Path

import numpy as np

from camera.pinhole import PinholeCamera
from scenes import exact_math
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT, init_mitsuba, make_mesh, set_mesh_vertices
from scenes.errors import InputError
from scenes.io_utils import atomic_path, confined, write_json
from scenes.sequence.manifest import load_sequence

from ..output.dataset import RenderedSequence
from ..output.layout import rendered_folders
from ..output.writers import open_image, write_png

DEPTH_SCALE = 1.0  # mm per depth PNG unit: 1 mm steps up to 65.5 m
NOT_OBJECTS = ("human", "floor", "wall", "ceiling", "light")


class _Models:
    """obj_ids by geometry, and models/ written once per id."""

    def __init__(self, out_dir):
        self.dir = Path(out_dir) / "models"
        self.ids, self.info, self.centres = {}, {}, {}

    def obj_id(self, vertices, faces):
        key = hashlib.blake2b(np.ascontiguousarray(vertices).tobytes() + np.ascontiguousarray(faces).tobytes(),
                              digest_size=16).hexdigest()
        if key not in self.ids:
            obj_id = len(self.ids) + 1
            self.ids[key] = obj_id
            self.centres[obj_id] = (vertices.min(0) + vertices.max(0)) / 2
            self._write(obj_id, (vertices - self.centres[obj_id]) * 1000.0, faces)
        return self.ids[key]

    def _write(self, obj_id, vertices_mm, faces):
        import trimesh
        from scipy.spatial import ConvexHull, distance

        mesh = trimesh.Trimesh(vertices_mm, faces, process=False)
        with atomic_path(self.dir / f"obj_{obj_id:06d}.ply") as tmp:
            Path(tmp).write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="ascii", vertex_normal=True))
        hull = vertices_mm[ConvexHull(vertices_mm).vertices] if len(vertices_mm) > 3 else vertices_mm
        lo, hi = vertices_mm.min(0), vertices_mm.max(0)
        self.info[str(obj_id)] = {"diameter": float(distance.pdist(hull).max()), "min_x": float(lo[0]),
                                  "min_y": float(lo[1]), "min_z": float(lo[2]), "size_x": float(hi[0] - lo[0]),
                                  "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2])}

    def finish(self):
        write_json(self.dir / "models_info.json", self.info)


def _box(xs, ys):
    """bop_toolkit's misc.calc_2d_bbox: [x, y, w, h] with w = x_max - x_min (pixel indices)."""
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


class WholeSilhouettes:
    """Each object's silhouette on bop_toolkit's canvas (3W x 3H, the image at offset (W, H)):
    the pixels of it outside the image, by pixel-centre rays against the object alone (one
    Mitsuba scene per object, its vertices moved per frame). Inside the image the render's own
    amodal mask stands, so the two agree there by construction."""

    def __init__(self, variant):
        self.mi = init_mitsuba(variant)
        self._scenes = {}

    def outside(self, inst, t, camera):
        """(xs, ys) of the silhouette's pixels outside the image, in image pixel coordinates."""
        vertices, faces = inst.object_mesh(t)
        wfo = inst.world_from_object if inst.world_from_object.ndim == 2 else inst.world_from_object[t]
        world = exact_math.transform_points(wfo, vertices)
        uv, z = camera.project(world)
        w, h = camera.width, camera.height
        if (z > 0).all() and (uv >= -0.5).all() and (uv[:, 0] < w - 0.5).all() and (uv[:, 1] < h - 0.5).all():
            return np.zeros(0, int), np.zeros(0, int)  # every vertex projects inside: nothing is cut
        K = camera.K.copy()
        K[0, 2] += w
        K[1, 2] += h
        canvas = PinholeCamera(K, camera.world_to_camera, 3 * w, 3 * h)
        hit = self._cast(inst, world, faces, canvas).reshape(3 * h, 3 * w)
        hit[h:2 * h, w:2 * w] = False
        ys, xs = np.nonzero(hit)
        return xs - w, ys - h

    def _cast(self, inst, world, faces, camera):
        mi = self.mi
        if inst.id not in self._scenes:
            scene = mi.load_dict({"type": "scene", "alone": make_mesh(mi, "alone", world, faces)})
            self._scenes[inst.id] = (scene, mi.traverse(scene))
        scene, params = self._scenes[inst.id]
        key = next(k[: -len(".vertex_positions")] for k in params.keys() if k.endswith("vertex_positions"))
        set_mesh_vertices(mi, params, key, world)
        params.update()
        origin, directions, _ = camera.pixel_rays()
        n = len(directions)
        ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.full(n, c, np.float32)) for c in origin)),
                       mi.Vector3f(*(mi.Float(np.ascontiguousarray(directions[:, k])) for k in range(3))))
        return np.asarray(scene.ray_test(ray), bool)


def _scene(seq, scene_dir, models, silhouettes):
    """One sequence folder as one BOP scene; returns the number of object annotations."""
    seq.refuse_distortion("BOP's")
    manifest = seq.meta.get("manifest")
    if not manifest or not Path(manifest).is_file():
        raise InputError("the sequence manifest this render came from is gone (meta.json `manifest`): BOP needs "
                         "the object meshes", file=seq.files.meta_json, field="manifest")
    sequence = load_sequence(manifest)
    objects = {i.id: i for i in sequence.instances
               if i.kind in ("rigid", "static") and i.class_name not in NOT_OBJECTS and i.emission is None}
    obj_ids = {}
    cameras, gts, infos = {}, {}, {}
    annotations = 0
    for t in seq.frames:
        frame = seq.frame(t)
        amodal = frame.amodal or {}
        present = [iid for iid in sorted(amodal) if iid in objects and amodal[iid].any()]
        K, w2c = seq.cameras[t]
        cameras[str(t)] = {"cam_K": K.ravel().tolist(), "depth_scale": DEPTH_SCALE,
                           "cam_R_w2c": w2c[:3, :3].ravel().tolist(), "cam_t_w2c": (w2c[:3, 3] * 1000).tolist()}
        ids, depth = frame.channel("instance"), frame.channel("depth")
        camera = PinholeCamera(K, w2c, ids.shape[1], ids.shape[0])
        depth_png = np.where(np.isfinite(depth), np.round(depth * 1000.0 / DEPTH_SCALE), 0)
        depth_png = np.where(depth_png > 65535, 0, depth_png).astype(np.uint16)
        stem = f"{t:06d}"
        write_png(scene_dir / "depth" / f"{stem}.png", depth_png)
        if seq.files.rgb(t).is_file() or seq.files.rgb(t).is_symlink():
            source = seq.readable(seq.files.rgb(t))
            open_image(source, ids.shape[::-1]).close()  # a forged header is not passed on to BOP's readers
            with atomic_path(scene_dir / "rgb" / f"{stem}.png") as tmp:
                Path(tmp).write_bytes(source.read_bytes())
        gts[str(t)], infos[str(t)] = [], []
        for k, iid in enumerate(present):
            inst = objects[iid]
            if iid not in obj_ids:
                obj_ids[iid] = models.obj_id(*inst.object_mesh())
            obj_id = obj_ids[iid]
            wfo = inst.world_from_object if inst.world_from_object.ndim == 2 else inst.world_from_object[t]
            centre = np.eye(4)
            centre[:3, 3] = models.centres[obj_id]
            m2c = w2c @ wfo @ centre
            gts[str(t)].append({"obj_id": obj_id, "cam_R_m2c": m2c[:3, :3].ravel().tolist(),
                                "cam_t_m2c": (m2c[:3, 3] * 1000).tolist()})
            whole, visible = amodal[iid], ids == iid
            infos[str(t)].append(_gt_info(whole, visible, depth_png, silhouettes.outside(inst, t, camera)))
            write_png(scene_dir / "mask" / f"{stem}_{k:06d}.png", whole.astype(np.uint8) * 255)
            write_png(scene_dir / "mask_visib" / f"{stem}_{k:06d}.png", visible.astype(np.uint8) * 255)
            annotations += 1
    write_json(scene_dir / "scene_camera.json", cameras)
    write_json(scene_dir / "scene_gt.json", gts)
    write_json(scene_dir / "scene_gt_info.json", infos)
    return annotations


def _gt_info(whole, visible, depth_png, outside):
    """One object's scene_gt_info entry (bop_toolkit's calc_gt_info definitions): whole (H, W)
    its amodal mask in the image, visible its visible pixels, outside its silhouette's pixels
    beyond the image (xs, ys)."""
    ys, xs = np.nonzero(whole)
    all_xs, all_ys = np.concatenate([xs, outside[0]]), np.concatenate([ys, outside[1]])
    count_all, count_visib = len(all_xs), int(visible.sum())
    seen = count_visib > 0
    vy, vx = np.nonzero(visible)
    return {"bbox_obj": _box(all_xs, all_ys) if seen else [-1, -1, -1, -1],
            "bbox_visib": _box(vx, vy) if seen else [-1, -1, -1, -1],
            "px_count_all": count_all, "px_count_valid": int((whole & (depth_png > 0)).sum()),
            "px_count_visib": count_visib, "visib_fract": count_visib / count_all if count_all else 0.0}


def export_bop(root, out_dir):
    """Write the BOP dataset; returns {scene folder: object annotations}."""
    root, out_dir = Path(root), Path(out_dir)
    folders = rendered_folders(root)
    models = _Models(out_dir)
    silhouettes = None
    written = {}
    for scene_id, folder in enumerate(folders):
        seq = RenderedSequence(folder)
        if "amodal" not in seq.meta.get("passes", []) or "instance" not in seq.meta["passes"]:
            raise InputError("BOP needs the amodal and instance passes (mask/, px_count_all): render with "
                             "--passes ...,instance,amodal", file=seq.files.meta_json, field="passes")
        scene_dir = confined(out_dir, f"{seq.meta.get('split', 'none')}_pbr", f"{scene_id:06d}", what="split",
                             file=seq.files.meta_json, field="split")
        silhouettes = silhouettes or WholeSilhouettes(seq.meta.get("variant") or DEFAULT_VARIANT)
        written[scene_dir] = _scene(seq, scene_dir, models, silhouettes)
    if not models.ids:
        raise InputError("no object to export: no rigid object (or static one asked for with --amodal) appears "
                         "in an amodal mask", file=root)
    models.finish()
    write_json(out_dir / "scenes.json", {f"{p.parent.name}/{p.name}": str(f.relative_to(root))
                                         for p, f in zip(written, folders)})
    return written


def read_scene_gt(scene_dir):
    """scene_gt.json and scene_gt_info.json of a BOP scene, keyed by image id (int)."""
    gt = json.loads((Path(scene_dir) / "scene_gt.json").read_text())
    info = json.loads((Path(scene_dir) / "scene_gt_info.json").read_text())
    return {int(k): v for k, v in gt.items()}, {int(k): v for k, v in info.items()}
