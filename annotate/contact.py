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

from scenes import exact_math
from scenes.conventions import transform_points

from scenes.engines.geometry_queries import MeshQuery, is_watertight

log = logging.getLogger(__name__)

DEFAULT_CLASSES = None  # None = every instance: dynamic objects, furniture, floor and walls
NEVER_TOUCHED = {"light"}  # emitter rectangles on the ceiling: left out unless named in `classes`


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


_WARNED_NON_WATERTIGHT = set()  # (sequence, instance) already warned about in this process


@dataclass
class _Target:
    instance_id: int
    name: str
    part_index: int
    query: MeshQuery
    instance: object = field(repr=False)
    # The inside test's mesh: the piece's welded component where welding joins it to others (a
    # box whose faces share no vertices, as OBJ exports split them at seams, is six open pieces
    # that enclose nothing alone); None: the piece itself.
    inside_query: MeshQuery | None = None


class ContactAnnotator:
    def __init__(self, assembler, config: ContactConfig | None = None, instance_ids=None):
        """instance_ids: only these instances are contact targets (default: by config.classes)."""
        self.assembler = assembler
        self.config = config or ContactConfig()
        self.targets = []
        self.non_watertight = []  # "instance[part]" of every part that is not watertight
        for inst in assembler.instances:
            if self.config.classes is not None and inst.class_name not in self.config.classes:
                continue
            if self.config.classes is None and inst.class_name in NEVER_TOUCHED:
                continue
            if instance_ids is not None and inst.id not in instance_ids:
                continue
            for p, part in enumerate(inst.parts):
                if not is_watertight(part.vertices, part.faces):
                    self.non_watertight.append(f"{inst.name}[{p}]")
                # One BVH per connected piece: tight boxes cull far pieces (a room's four walls,
                # a table's legs), and the inside test of a piece never spans the empty space
                # between pieces.
                welded_queries = {}
                for (verts, faces), (welded_key, welded) in _components(part.vertices, part.faces):
                    inside_query = None
                    if welded is not None:
                        if welded_key not in welded_queries:
                            welded_queries[welded_key] = MeshQuery(*welded, self.config.device)
                        inside_query = welded_queries[welded_key]
                    self.targets.append(_Target(inst.id, inst.name, p, MeshQuery(verts, faces, self.config.device),
                                                inst, inside_query))
        self._by_instance = {}
        for target in self.targets:
            self._by_instance.setdefault(target.instance_id, []).append(target)
        self._warn_non_watertight()

    def _warn_non_watertight(self):
        """One line per instance with a count (a PartNet cabinet has 220 open parts), once per
        process and sequence."""
        counts = {}
        for inst in self.assembler.instances:
            bad = sum(1 for name in self.non_watertight if name.rsplit("[", 1)[0] == inst.name)
            if bad:
                counts[inst.name] = (bad, len(inst.parts))
        sequence = str(getattr(self.assembler.sequence, "path", ""))
        for name, (bad, total) in counts.items():
            if (sequence, name) in _WARNED_NON_WATERTIGHT:
                continue
            _WARNED_NON_WATERTIGHT.add((sequence, name))
            # info, not a warning: the winding-number inside test is robust to holes, nothing to act on
            log.info("%s: %d of %d part(s) not watertight (inside tests use winding numbers, robust to holes)",
                        name, bad, total)

    def frame(self, t, person=None) -> ContactFrame:
        """B.6 contact of a person's body vertices at frame t (person: a scenes.people.Person,
        default the only one): the scene's objects, and every other person as an object
        (vertex to nearest vertex within the same distance threshold), labelled with its id."""
        people = self.assembler.people
        if person is None:
            if len(people) != 1:
                raise ValueError("several people: name the person whose contact to label")
            person = people[0]
        body = person.body(t)
        result = self.label(body.vertices, body.normals, t)
        others = [p for p in people if p.id != person.id]
        return self.people_contact(body.vertices, [(p.id, self._tree(p, t)) for p in others], result)

    def _tree(self, person, t):
        """(vertices, KD-tree) of a person at frame t, built once per frame for every other person's query."""
        from scipy.spatial import cKDTree

        cache = self.__dict__.setdefault("_trees", {})
        if not cache or next(iter(cache))[0] != t:
            cache.clear()
        if (t, person.id) not in cache:
            vertices = person.body(t).vertices
            cache[t, person.id] = (vertices, cKDTree(vertices))
        return cache[t, person.id]

    def people_contact(self, vertices, others, result) -> ContactFrame:
        """Merge person–person contact into a frame's labels: a vertex within the threshold of
        another person's nearest vertex touches that person where it is nearer than the object
        it touches. others: [(instance id, ((V, 3) vertices, their scipy cKDTree))]."""
        band = self.config.distance_threshold
        contact, instance, signed = result.contact.copy(), result.instance.copy(), result.signed_distance.copy()
        touched_at = np.where(contact, signed, np.inf)
        for other_id, (other, tree) in others:
            lo, hi = other.min(0) - band, other.max(0) + band
            near = np.flatnonzero(np.all((vertices >= lo) & (vertices <= hi), axis=1))
            if not len(near):
                continue
            gap, _ = tree.query(vertices[near], distance_upper_bound=band)
            hit = np.isfinite(gap)
            gap = gap.astype(np.float32)
            signed[near[hit]] = np.minimum(signed[near[hit]], gap[hit])
            take = hit & (gap < touched_at[near])
            instance[near[take]] = other_id
            contact[near[take]] = True
            touched_at[near[take]] = gap[take]
        return ContactFrame(contact, instance, signed)

    def label(self, vertices, normals, t) -> ContactFrame:
        """B.6 per object: the closest point and the inside test span all pieces of an instance,
        so an internal face (a leg's top hidden in a table top) is never "the surface"."""
        cfg = self.config
        n = len(vertices)
        best_sd = np.full(n, np.inf, np.float32)
        best_inst = np.full(n, -1, np.int32)
        contact_sd = np.full(n, np.inf, np.float32)  # signed distance to the touched instance
        cos_limit = np.cos(np.radians(cfg.angle_threshold_deg))
        band = cfg.distance_threshold
        body_lo, body_hi = vertices.min(0) - band, vertices.max(0) + band
        for inst_id, pieces in self._by_instance.items():
            transforms = pieces[0].instance.part_transforms(t)  # once per instance, not per piece
            dist = np.full(n, np.inf)
            closest = np.zeros((n, 3))
            inside = np.zeros(n, bool)
            # Culling by box + band is exact for the contact decision: a culled piece is farther
            # than the band, so it can be neither the touched surface nor contain the vertex.
            for target in pieces:
                world = transforms[target.part_index]
                idx = self._near_piece(target, world, vertices, band, body_lo, body_hi)
                if idx is None:
                    continue
                self._query_piece(target, world, vertices, idx, dist, closest, inside, band, None)
            self._inside_welded(pieces, transforms, vertices, body_lo, body_hi, inside)
            hit = np.flatnonzero(np.isfinite(dist) | inside)
            if len(hit) == 0:
                continue
            deep = hit[inside[hit] & (dist[hit] > band)]
            if len(deep):  # exact depth: a culled piece may still hold the nearest surface
                for target in pieces:
                    self._query_piece(target, transforms[target.part_index], vertices, deep, dist, closest,
                                      inside, band, dist[deep])
            sd = np.where(inside[hit], -dist[hit], dist[hit]).astype(np.float32)
            to_surface = closest[hit] - vertices[hit]
            length = np.linalg.norm(to_surface, axis=1)
            cos_angle = np.einsum("ij,ij->i", normals[hit], to_surface) / np.maximum(length, 1e-12)
            touching = inside[hit] | ((sd <= band) & (cos_angle > cos_limit))
            best_sd[hit] = np.minimum(best_sd[hit], sd)
            # The touched instance: the nearest (deepest) of the objects in contact.
            take = touching & (sd < contact_sd[hit])
            best_inst[hit[take]] = inst_id
            contact_sd[hit[take]] = sd[take]
        return ContactFrame(best_inst >= 0, best_inst, best_sd)

    @staticmethod
    def _near_piece(target, world, vertices, band, body_lo, body_hi):
        """Indices of the vertices inside the piece's world box grown by the band (None: none)."""
        lo, hi = target.query.bounds
        world_lo, world_hi = _world_box(world, lo, hi)
        if np.any(world_lo > body_hi) or np.any(world_hi < body_lo):
            return None  # nowhere near the body
        idx = np.flatnonzero(np.all((vertices >= world_lo - band) & (vertices <= world_hi + band), axis=1))
        return idx if len(idx) else None

    @staticmethod
    def _inside_welded(pieces, transforms, vertices, body_lo, body_hi, inside):
        """The inside test of pieces that welding joins into one component, over that component
        (generalised winding number), for every vertex in its box: also those deeper than the
        band from each open piece, whose exact depth the caller then finds."""
        done = set()
        for target in pieces:
            query = target.inside_query
            if query is None or id(query) in done:
                continue
            done.add(id(query))
            world = transforms[target.part_index]
            lo, hi = query.bounds
            world_lo, world_hi = _world_box(world, lo, hi)
            if np.any(world_lo > body_hi) or np.any(world_hi < body_lo):
                continue
            idx = np.flatnonzero(np.all((vertices >= world_lo) & (vertices <= world_hi), axis=1))
            if len(idx) == 0:
                continue
            local = transform_points(exact_math.inverse_affine(world), vertices[idx])
            _, _, sign, face = query.query(local, float(np.linalg.norm(hi - lo)) + 1e-6)
            inside[idx] |= (face >= 0) & (sign < 0)

    @staticmethod
    def _query_piece(target, world, vertices, idx, dist, closest, inside, band, max_dist):
        """Merge one piece's closest points into the instance's running minimum (world units)."""
        scale = np.cbrt(abs(exact_math.determinant_3x3(world[:3, :3])))
        local = transform_points(exact_math.inverse_affine(world), vertices[idx])
        lo, hi = target.query.bounds
        if max_dist is None:  # any point in the grown box has its closest point within its diagonal
            limit = float(np.linalg.norm(hi - lo + 2 * band / scale)) + 1e-6
        else:
            limit = float(np.max(max_dist)) / scale + 1e-6
            if not np.isfinite(limit):  # found inside with no piece within the band: the piece's size bounds it
                limit = float(np.linalg.norm(hi - lo) + np.max(np.abs(local - (lo + hi) / 2))) * 2 + 1e-6
        c, d, sign, face = target.query.query(local, limit)
        found = face >= 0
        d_world = np.where(found, d * scale, np.inf)
        if target.inside_query is None:  # else the welded component's test (_inside_welded)
            inside[idx] |= found & (sign < 0)
        better = d_world < dist[idx]
        dist[idx[better]] = d_world[better]
        closest[idx[better]] = transform_points(world, c[better])

def _world_box(world, lo, hi):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pts = transform_points(world, corners)
    return pts.min(0), pts.max(0)


def _components(vertices, faces):
    """Each connected piece of a mesh as ((vertices, faces), (key, welded)): `welded` is the
    (vertices, faces) of the component it belongs to once coincident vertices are welded, when
    that joins it to other pieces (else None); pieces of one welded component share its key."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if len(faces) <= 1:
        return [((np.asarray(vertices), np.asarray(faces)), (0, None))]
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(faces))
    welded = mesh.copy()
    welded.merge_vertices(merge_tex=True, merge_norm=True)  # keeps the face order
    welded_labels = trimesh.graph.connected_component_labels(welded.face_adjacency, node_count=len(faces))
    pieces_per_weld = {w: len(set(labels[welded_labels == w])) for w in np.unique(welded_labels)}
    out = []
    for label in np.unique(labels):
        piece = mesh.submesh([np.flatnonzero(labels == label)], append=True)
        w = welded_labels[np.flatnonzero(labels == label)[0]]
        joined = None
        if pieces_per_weld[w] > 1:
            component = welded.submesh([np.flatnonzero(welded_labels == w)], append=True)
            joined = (np.asarray(component.vertices), np.asarray(component.faces))
        out.append(((np.asarray(piece.vertices), np.asarray(piece.faces)), (int(w), joined)))
    return out
