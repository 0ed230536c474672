"""Per-vertex human–scene contact (TRUMANS B.6).

A body vertex is in contact with an object iff
  (i)  it lies inside the object's mesh (generalised winding number), or
  (ii) it is outside, within `distance_threshold` of the surface, and the angle between its
       vertex normal and the vector to the closest surface point is under `angle_threshold_deg`.
Default threshold 2 cm: the SMPL-X fits of TRUMANS are accurate to about 1 cm (B.6: MSE at
convergence 5e-5..1e-4), so a 2 cm band catches real touches without labelling near-misses.
Objects are culled by their bounding boxes grown by the band, so the cost follows the few
objects near the body; only points inside a box are queried.
"""
import logging
from dataclasses import dataclass, field

import numpy as np

from scenes.conventions import transform_points

from scenes.geometry_queries import MeshQuery, is_watertight

log = logging.getLogger(__name__)

DEFAULT_CLASSES = None  # None = every instance: dynamic objects, furniture, floor and walls


@dataclass
class ContactConfig:
    distance_threshold: float = 0.02     # m
    angle_threshold_deg: float = 60.0
    classes: tuple | None = DEFAULT_CLASSES   # restrict to these semantic classes
    device: str = "cpu"


@dataclass
class ContactFrame:
    """Per body vertex (V,): contact bool, instance int32 (−1 none), signed_distance float32
    (negative inside; +inf beyond the band of every nearby object)."""
    contact: np.ndarray
    instance: np.ndarray
    signed_distance: np.ndarray


@dataclass
class _Target:
    instance_id: int
    name: str
    part_index: int
    query: MeshQuery
    instance: object = field(repr=False)


class ContactAnnotator:
    def __init__(self, assembler, config: ContactConfig | None = None):
        self.assembler = assembler
        self.config = config or ContactConfig()
        self.targets = []
        self.non_watertight = []
        for inst in assembler.instances:
            if self.config.classes is not None and inst.class_name not in self.config.classes:
                continue
            for p, part in enumerate(inst.parts):
                if not is_watertight(part.vertices, part.faces):
                    self.non_watertight.append(f"{inst.name}[{p}]")
                # One BVH per connected piece: tight boxes cull far pieces (a room's four walls,
                # a table's legs), and the inside test of a piece never spans the empty space
                # between pieces.
                for verts, faces in _components(part.vertices, part.faces):
                    self.targets.append(_Target(inst.id, inst.name, p, MeshQuery(verts, faces, self.config.device),
                                                inst))
        if self.non_watertight:
            log.warning("non-watertight meshes (inside tests use winding numbers, robust to holes): %s",
                        ", ".join(self.non_watertight))

    def frame(self, t) -> ContactFrame:
        body = self.assembler.body(t)
        return self.label(body.vertices, body.normals, t)

    def label(self, vertices, normals, t) -> ContactFrame:
        cfg = self.config
        n = len(vertices)
        best_sd = np.full(n, np.inf, np.float32)
        best_inst = np.full(n, -1, np.int32)
        contact_sd = np.full(n, np.inf, np.float32)  # signed distance to the touched instance
        cos_limit = np.cos(np.radians(cfg.angle_threshold_deg))
        band = cfg.distance_threshold
        body_lo, body_hi = vertices.min(0) - band, vertices.max(0) + band
        transforms = {}  # per instance, not per piece: a mesh splits into many pieces
        for target in self.targets:
            if target.instance_id not in transforms:
                transforms[target.instance_id] = target.instance.part_transforms(t)
            world = transforms[target.instance_id][target.part_index]
            lo, hi = target.query.bounds
            world_lo, world_hi = _world_box(world, lo, hi)
            if np.any(world_lo > body_hi) or np.any(world_hi < body_lo):
                continue  # nowhere near the body
            candidates = np.flatnonzero(np.all((vertices >= world_lo - band) & (vertices <= world_hi + band), axis=1))
            if len(candidates) == 0:
                continue
            scale = np.cbrt(abs(np.linalg.det(world[:3, :3])))
            local = transform_points(np.linalg.inv(world), vertices[candidates])
            grow = band / scale
            near = np.all((local >= lo - grow) & (local <= hi + grow), axis=1)
            idx = candidates[near]
            local = local[near]
            if len(idx) == 0:
                continue
            # Any point inside the grown box has its closest surface point within the box diagonal.
            max_dist = float(np.linalg.norm(hi - lo + 2 * grow))
            closest, dist, sign, _ = target.query.query(local, max_dist)
            sd = (np.where(sign < 0, -dist, dist) * scale).astype(np.float32)
            to_surface = transform_points(world, closest) - vertices[idx]
            length = np.linalg.norm(to_surface, axis=1)
            cos_angle = np.einsum("ij,ij->i", normals[idx], to_surface) / np.maximum(length, 1e-12)
            touching = (sd < 0) | ((sd <= band) & (cos_angle > cos_limit))
            best_sd[idx] = np.minimum(best_sd[idx], sd)
            # The touched instance: the nearest (deepest) of the objects in contact.
            take = touching & (sd < contact_sd[idx])
            best_inst[idx[take]] = target.instance_id
            contact_sd[idx[take]] = sd[take]
        return ContactFrame(best_inst >= 0, best_inst, best_sd)


def _world_box(world, lo, hi):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pts = transform_points(world, corners)
    return pts.min(0), pts.max(0)


def _components(vertices, faces):
    """(vertices, faces) of each connected piece of a mesh."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pieces = mesh.split(only_watertight=False) if len(faces) > 1 else [mesh]
    return [(np.asarray(m.vertices), np.asarray(m.faces)) for m in pieces] or [(vertices, faces)]
