"""Per-frame, per-instance annotations measured on the rendered frame (annotations/instances.npz,
schema in the README; written per frame and merged by render/output/records.py). Boxes are xyxy in OpenCV pixel coordinates (pixel centres at integers, so a box spans
[x_min - 0.5, x_max + 0.5]); NaN when the instance has no pixel. Amodal figures are -1 / NaN for
instances without an amodal mask (static ones not asked for)."""
import numpy as np

from scenes import exact_math
from scenes.body.smplx_layout import PART_NAMES

from .motion import OCCLUSION_SLACK_ABS, OCCLUSION_SLACK_REL

BOX_CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float64)


def _box(mask):
    if not mask.any():
        return np.full(4, np.nan, np.float32)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return np.array([cols[0] - 0.5, rows[0] - 0.5, cols[-1] + 0.5, rows[-1] + 0.5], np.float32)


def _corners(lo, hi, to_camera):
    """8 corners of the box [lo, hi] (object space) in the camera frame."""
    pts = lo + BOX_CORNERS * (hi - lo)
    return exact_math.transform_points(to_camera, pts).astype(np.float32)


class InstanceRecorder:
    """Computes one frame's record; object-space extents of static and rigid instances once."""

    def __init__(self, assembler, rays, amodal_static=()):
        self.assembler = assembler
        # instances whose amodal mask is computed: every dynamic one, the human, static on request
        self.people = assembler.people
        self.amodal_ids = {i.id for i in assembler.instances if i.dynamic} | set(amodal_static) | {
            p.id for p in self.people}
        self.rays = rays
        self.instances = list(assembler.instances)
        self.ids = np.array([i.id for i in self.instances] + [p.id for p in self.people], np.int32)
        self.names = np.array([i.name for i in self.instances] + [p.name for p in self.people])
        self._extents = {}
        self.part_rows = [(inst, p) for inst in self.instances if inst.kind == "articulated"
                          for p in range(len(inst.parts))]
        self._part_extents = [(inst.parts[p].vertices.min(0), inst.parts[p].vertices.max(0))
                              for inst, p in self.part_rows]
        leaf_of = {(int(i), int(p)): lf for lf, (i, p) in enumerate(zip(rays.leaf_instance, rays.leaf_part))}
        self.part_leaf = [leaf_of[(inst.id, p)] for inst, p in self.part_rows]  # what hits report
        self.part_leaves = set(self.part_leaf)
        self.hand_vertices = []  # per person, per hand: crowd-surface vertices (a character's: hand-weighted)
        crowd = assembler.human_surface
        for k in range(len(self.people)):
            mine = crowd.vertex_person == k
            self.hand_vertices.append([np.flatnonzero(mine & (crowd.vertex_part == PART_NAMES.index(side) + 1))
                                       for side in ("left_hand", "right_hand")])

    def _object_extent(self, inst, t):
        if inst.kind != "articulated" and inst.id in self._extents:
            return self._extents[inst.id]
        ofp = inst.object_from_part if inst.object_from_part.ndim == 3 else inst.object_from_part[t]
        pts = np.vstack([exact_math.transform_points(ofp[p], part.vertices) for p, part in enumerate(inst.parts)])
        extent = (pts.min(0), pts.max(0))
        if inst.kind != "articulated":
            self._extents[inst.id] = extent
        return extent

    def frame(self, t, camera, gt, amodal, vertex_contact=None, amodal_parts=None):
        """The record of frame t: per instance (and the people, last) pixels, boxes and poses;
        per articulated part the same; per person and hand its visibility and contact."""
        record = {"frame": np.int32(t), "instance_ids": self.ids, "instance_names": self.names,
                  **self._pixels(gt, amodal), **self._poses(t, camera.world_to_camera)}
        if self.part_rows:
            record.update(self._parts(t, camera.world_to_camera, gt, amodal_parts))
        if self.hand_vertices:
            record.update(self._hands(t, camera, vertex_contact))
        return record

    def _pixels(self, gt, amodal):
        """Visible and amodal pixel counts, their fraction and 2D boxes."""
        n = len(self.ids)
        visible = np.bincount(gt.instance.ravel(), minlength=int(self.ids.max(initial=0)) + 1)[self.ids]
        amodal_px = np.full(n, -1, np.int64)
        box_vis = np.full((n, 4), np.nan, np.float32)
        box_amodal = np.full((n, 4), np.nan, np.float32)
        for k, iid in enumerate(self.ids):
            if visible[k]:
                box_vis[k] = _box(gt.instance == iid)
            if amodal is not None and int(iid) in amodal:
                amodal_px[k] = int(amodal[int(iid)].sum())
                box_amodal[k] = _box(amodal[int(iid)])
            elif amodal is not None and int(iid) in self.amodal_ids:  # computed, nowhere in view
                amodal_px[k] = 0
        with np.errstate(invalid="ignore", divide="ignore"):
            fraction = np.where(amodal_px > 0, visible / np.maximum(amodal_px, 1), np.nan).astype(np.float32)
        return {"visible_pixels": visible.astype(np.int32), "amodal_pixels": amodal_px.astype(np.int32),
                "visible_fraction": fraction, "bbox_visible": box_vis, "bbox_amodal": box_amodal}

    def _poses(self, t, w2c):
        """Object-to-camera transforms and 3D boxes (object space) with their camera corners."""
        n = len(self.ids)
        to_camera = np.tile(np.eye(4), (n, 1, 1))
        extent = np.zeros((n, 2, 3))
        corners = np.full((n, 8, 3), np.nan, np.float32)
        for k, inst in enumerate(self.instances):
            wfo = inst.world_from_object if inst.world_from_object.ndim == 2 else inst.world_from_object[t]
            to_camera[k] = exact_math.matmul(w2c, wfo)
            lo, hi = self._object_extent(inst, t)
            extent[k] = (lo, hi)
            corners[k] = _corners(lo, hi, to_camera[k])
        crowd, surface = self.assembler.human_surface, self.assembler.surface(t)
        for k, person in enumerate(self.people):  # a body's frame: the world axes at its pelvis
            row = len(self.instances) + k
            body = person.body(t)
            mine = surface.vertices[crowd.person_vertices[k]]
            pelvis = np.eye(4)
            pelvis[:3, 3] = body.joints[0]
            to_camera[row] = exact_math.matmul(w2c, pelvis)
            lo, hi = mine.min(0) - body.joints[0], mine.max(0) - body.joints[0]
            extent[row] = (lo, hi)
            corners[row] = _corners(lo, hi, to_camera[row])
        return {"object_to_camera": to_camera.astype(np.float32), "box3d_extent": extent.astype(np.float32),
                "box3d_corners_camera": corners}

    def _parts(self, t, w2c, gt, amodal_parts):
        """Per articulated part: pose, 3D box corners, visible pixels from the pixel-centre
        hits' leaves, amodal pixels from the peeling, and both 2D boxes."""
        part_to_camera, part_corners = [], []
        for (inst, p), (lo, hi) in zip(self.part_rows, self._part_extents):
            m = exact_math.matmul(w2c, inst.part_transforms(t)[p])
            part_to_camera.append(m)
            part_corners.append(_corners(lo, hi, m))
        h, w = gt.instance.shape
        leaves = gt.hits.leaf
        part_visible, part_amodal = [], []
        part_box_vis = np.full((len(self.part_rows), 4), np.nan, np.float32)
        part_box_amodal = np.full((len(self.part_rows), 4), np.nan, np.float32)
        for k, lf in enumerate(self.part_leaf):
            seen = (leaves == lf).reshape(h, w)
            part_visible.append(int(seen.sum()))
            if seen.any():
                part_box_vis[k] = _box(seen)
            pixels = (amodal_parts or {}).get(lf)
            part_amodal.append(0 if pixels is None else len(pixels))
            if pixels is not None and len(pixels):
                full = np.zeros(h * w, bool)
                full[pixels] = True
                part_box_amodal[k] = _box(full.reshape(h, w))
        return {"part_instance": np.array([inst.id for inst, _ in self.part_rows], np.int32),
                "part_index": np.array([p for _, p in self.part_rows], np.int32),
                "part_to_camera": np.array(part_to_camera, np.float32),
                "part_box3d_corners_camera": np.array(part_corners, np.float32),
                "part_visible_pixels": np.array(part_visible, np.int32),
                "part_amodal_pixels": np.array(part_amodal, np.int32),
                "part_bbox_visible": part_box_vis, "part_bbox_amodal": part_box_amodal}

    def _hands(self, t, camera, vertex_contact):
        """Per person (rows, person order; hand_person: their instance ids) and hand (left,
        right): fraction of its vertices seen (inside the image, nothing nearer along the ray
        from the camera), and the instance it touches (-1 none). vertex_contact: per crowd-
        surface vertex."""
        vertices = self.assembler.surface(t).vertices.astype(np.float64)
        fraction = np.zeros((len(self.people), 2), np.float32)
        touched = np.full((len(self.people), 2), -1, np.int32)
        self.rays.set_frame(t)
        for k, hands in enumerate(self.hand_vertices):
            for side, ids in enumerate(hands):
                pts = vertices[ids]
                pix, z = camera.project(pts)
                inside = (z > 0) & (pix[:, 0] >= -0.5) & (pix[:, 0] < camera.width - 0.5) & \
                    (pix[:, 1] >= -0.5) & (pix[:, 1] < camera.height - 0.5)
                seen = np.zeros(len(ids), bool)
                if inside.any():
                    vec = pts[inside] - camera.center
                    length = np.linalg.norm(vec, axis=1)
                    max_t = length - (OCCLUSION_SLACK_REL * length + OCCLUSION_SLACK_ABS)
                    first = self.rays.first_hit(np.broadcast_to(camera.center, vec.shape), vec / length[:, None],
                                                np.maximum(max_t, 0.0))
                    seen[inside] = ~np.isfinite(first)
                fraction[k, side] = seen.mean() if len(ids) else 0.0
                if vertex_contact is not None:
                    c = vertex_contact[ids]
                    c = c[c > 0]
                    if len(c):
                        touched[k, side] = int(np.bincount(c).argmax())
        return {"hand_person": np.array([p.id for p in self.people], np.int32),
                "hand_visible_fraction": fraction, "hand_contact_instance": touched}
