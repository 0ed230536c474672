"""Extra people placed in a scene (`variation.people`, BEDLAM-style): each draws a motion (and a
model, and a character), then a floor position and heading where, on every frame of the
sequence, its lowest vertex is within the stated tolerance of the floor under it and no vertex
lies deeper than the stated depth inside the scene's objects or another person.

Inside and depth come from the project's own signed-distance queries
(scenes/engines/geometry_queries.MeshQuery: generalised winding numbers, exact closest points).
A placement is tried on a stride of frames first (most bad places fail there) and accepted only
after every frame passes. Everything is drawn from the variation's generator, in a fixed order,
so a seed gives the same placement bit for bit.
"""
import fnmatch
import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes import exact_math
from scenes.conventions import Y_UP_TO_Z_UP, transform_points
from scenes.engines.geometry_queries import MeshQuery
from scenes.errors import InputError
from scenes.io_utils import check_stop
from scenes.sequence.motion import load_motion

log = logging.getLogger(__name__)

MOTION_SUFFIXES = (".npz", ".pkl")
FIELD = "variation.people"
COARSE_STRIDE = 8  # frames checked first, before every frame
# Inside, for placement, already at a winding number of 1/4 (either sign): scene objects are often
# open shells (a cabinet without its back face gives 1/2 inside it), and a placement errs on the
# safe side.
INSIDE_WINDING = 0.25
ENCLOSURE_SLACK = 0.1  # m: a mesh spanning the floor's extent to within this is the room's enclosure


@dataclass
class _Obstacle:
    instance: object | None  # None: a static part, queried in the world frame
    part: int
    query: MeshQuery
    flipped: MeshQuery | None  # the same faces wound the other way (see _inside); None: an enclosure

    def world(self, t):
        return np.eye(4) if self.instance is None else self.instance.part_transforms(t)[self.part]


def draw_people(spec, sequence, rng, root):
    """-> [{name, motion, motion_format, model, character, model_to_world, tries, ...}] of the
    people placed (a draw that finds no place in `spec.tries` is left out with one warning)."""
    def load_model(path):
        stat = Path(path).stat()
        return _cached_model(str(path), stat.st_mtime_ns, stat.st_size)

    def make_person(entry, human=None):
        from scenes.people import Person

        human = human or drawn_human(entry, sequence, 0, np.asarray(entry["base"]))
        return Person(human, sequence.frames, load_model)

    motions = _motion_files(spec.motions, root)
    models = [_existing(root, m, f"{FIELD}.models[{i}]") for i, m in enumerate(spec.models)] or \
        [h.model_path for h in sequence.humans[:1]]
    if not models:
        raise InputError("the sequence has no human to take a body model from: give variation.people.models",
                         field=f"{FIELD}.models")
    characters = [_existing(root, c, f"{FIELD}.characters[{i}]") for i, c in enumerate(spec.characters)]
    world = _PlacementWorld(sequence, spec)
    others = []  # (T, V, 3) vertices and faces of everyone placed so far
    for human in sequence.humans:
        person = make_person(None, human=human)
        others.append((world.track(person), person.body_model.faces))
    count = int(rng.integers(spec.count[0], spec.count[1] + 1))
    taken = {i.name for i in sequence.instances} | {h.name for h in sequence.humans}
    placed = []
    for k in range(count):
        motion = motions[int(rng.integers(len(motions)))]
        model = models[int(rng.integers(len(models)))]
        character = characters[int(rng.integers(len(characters)))] if characters else None
        name = _free_name(taken, k)
        base = Y_UP_TO_Z_UP if _motion_is_y_up(motion, spec) else np.eye(4)
        entry = {"name": name, "motion": str(motion), "motion_format": spec.motion_format, "model": str(model),
                 "character": None if character is None else str(character), "base": base.tolist()}
        person = make_person(entry)
        vertices = world.track(person)  # (T, V, 3) in the motion's own world (z-up)
        found = None
        for attempt in range(spec.tries):
            check_stop()  # a stop signal holds through placement, as between frames
            x, y = (float(rng.uniform(lo, hi)) for lo, hi in zip(*world.floor_xy))
            heading = float(rng.uniform(0.0, 2 * np.pi))
            move = world.placement(vertices, x, y, heading)
            if move is not None and world.fits(transform_points(move, vertices), person.body_model.faces, others):
                found = (move, attempt + 1)
                break
        if found is None:
            upright = float(np.median(np.ptp(vertices[:, :, 2], axis=1)))  # a standing body is ~1.2 m or more tall in z
            hint = (f"; its body is {upright:.2f} m tall in z: is the motion y-up? set {FIELD}.up: y"
                    if upright < 0.6 and not _motion_is_y_up(motion, spec) else "")
            log.warning("variation.people: no place found for %s in %d tries (feet within %g m of the floor, "
                        "penetration under %g m): left out%s", motion.name, spec.tries, spec.feet_tolerance_m,
                        spec.max_penetration_m, hint)
            continue
        move, tries = found
        taken.add(name)
        others.append((transform_points(move, vertices), person.body_model.faces))
        entry.pop("base")
        placed.append({**entry, "model_to_world": exact_math.matmul(move, base).tolist(), "tries": tries,
                       "position_m": [x, y], "heading_deg": float(np.degrees(heading))})
    return placed


@functools.lru_cache(maxsize=4)
def _cached_model(path, mtime_ns, size):
    """A body model file loaded once per process while it is unchanged: a batch draws people
    for every sequence from the same few models."""
    from scenes.body.body_model import BodyModel

    return BodyModel.load(path)


@functools.lru_cache(maxsize=16)
def _cached_motion(path, stamp, motion_format, frames, fps, manifest):
    """A drawn person's motion, loaded once per process while the file is unchanged: the draw
    tries it, and the varied sequence then uses it (the arrays are read, never written)."""
    return load_motion(Path(path), motion_format, 0, frames, fps=fps, manifest=Path(manifest))


def _motion_files(entries, root):
    entries = [entries] if isinstance(entries, str) else list(entries)
    found = []
    for i, entry in enumerate(entries):
        path = Path(entry) if Path(entry).is_absolute() else root / entry
        if path.is_dir():
            found += sorted(p for p in path.iterdir() if p.suffix.lower() in MOTION_SUFFIXES and p.is_file())
        elif path.is_file():
            found.append(path)
        else:
            raise InputError("motion file or folder not found", file=path, field=f"{FIELD}.motions")
    if not found:
        where = entries[0] if len(entries) == 1 else ", ".join(entries)
        raise InputError(f"no motion file ({'/'.join(MOTION_SUFFIXES)}) found in {where}", field=f"{FIELD}.motions")
    return found


def _existing(root, entry, field):
    path = Path(entry) if Path(entry).is_absolute() else root / entry
    if not path.is_file():
        raise InputError("file not found", file=path, field=field)
    return path


def _free_name(taken, k):
    n = k + 1
    while f"person_{n}" in taken:
        n += 1
    return f"person_{n}"


def _motion_is_y_up(path, spec):
    """TRUMANS segments (.pkl) are y-up; AMASS and hsi-render motions z-up (`up` overrides)."""
    if spec.up != "auto":
        return spec.up == "y"
    return path.suffix == ".pkl"


def drawn_human(entry, sequence, human_id, model_to_world=None):
    """A drawn person (a draw_people entry) as a manifest Human of this sequence."""
    from scenes.sequence.manifest import Human

    motion = Path(entry["motion"])
    stat = motion.stat() if motion.is_file() else None
    params = dict(_cached_motion(str(motion), None if stat is None else (stat.st_mtime_ns, stat.st_size),
                                 entry["motion_format"], sequence.frames, sequence.fps, str(sequence.path)))
    character = None if entry["character"] is None else {"file": Path(entry["character"]), "skin": None,
                                                         "bones": None, "fit": "skeleton"}
    to_world = np.asarray(entry["model_to_world"] if model_to_world is None else model_to_world, np.float64)
    return Human(human_id, entry["name"], Path(entry["model"]), params, False, True, to_world, {}, character,
                 field=f"{FIELD} ({entry['name']})", motion_path=motion)


LEVEL_NORMAL_Z = 0.95   # a triangle this level (|n_z|) counts as floor when no instance is named so
# the floor: level triangles up to this above the lowest sizeable level (a slab's underside and
# top, a rug; a sofa's seat is higher), of which floor_height takes the highest under a point
LEVEL_BAND_M = 0.3
LEVEL_MIN_AREA_M2 = 0.5


def _lowest_level(triangle_sets):
    """(triangles (N, 3, 3), their area, the band's top height) of the level triangles (wound
    either way: scans are) from the lowest level holding LEVEL_MIN_AREA_M2 to LEVEL_BAND_M above
    it, or ()."""
    if not triangle_sets:
        return ()
    tris = np.concatenate(triangle_sets).astype(np.float64)
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2
    level = (area > 0) & (np.abs(cross[:, 2]) >= LEVEL_NORMAL_Z * 2 * np.maximum(area, 1e-30))
    heights = tris[:, :, 2].mean(1)
    for h in np.sort(np.unique(np.round(heights[level], 3))):
        if area[level & (np.abs(heights - h) <= 0.005)].sum() >= LEVEL_MIN_AREA_M2:
            band = level & (heights >= h - 0.005) & (heights <= h + LEVEL_BAND_M)
            return tris[band], float(area[band].sum()), float(heights[band].max())
    return ()


class _PlacementWorld:
    """The scene as placement sees it: the floor (its meshes, for the height under a point),
    and every other object as obstacles with their signed-distance queries."""

    def __init__(self, sequence, spec):
        self.spec = spec
        self.frames = sequence.frames
        floors, parts, extents = [], [], []
        for inst in sequence.instances:
            if inst.emission is not None:  # an area light's rectangle is no obstacle (a lamp's body is)
                continue
            is_floor = any(fnmatch.fnmatch(inst.class_name.lower(), p.lower()) or
                           fnmatch.fnmatch(inst.name.lower(), p.lower()) for p in spec.floor)
            own = []
            for p, part in enumerate(inst.parts):
                if is_floor:
                    own.append(transform_points(inst.part_transforms(0)[p], part.vertices)[part.faces])
                elif len(part.faces):
                    parts.append((inst, p, part))
            if own:
                floors += own
                corners = np.concatenate(own).reshape(-1, 3)[:, :2]
                extents.append((corners.min(0), corners.max(0)))
        self._person_queries = {}  # (placed person, frame) -> its body's queries
        if not floors:
            # A floor in a node named otherwise (a kitchen's `Plane`): the lowest level of
            # upward-facing surfaces, never a plane beyond the scene's floor (people walked off it).
            floors = _lowest_level([transform_points(inst.part_transforms(0)[p], part.vertices)[part.faces]
                                    for inst, p, part in parts])
            if not floors:
                raise InputError(f"no instance matches floor {list(spec.floor)} and the scene has no level "
                                 f"surface to stand people on: name the floor's class or instance there",
                                 file=sequence.path, field=f"{FIELD}.floor")
            log.warning("%s.floor: no instance matches %s; people stand on the scene's lowest level surfaces "
                        "(%.1f m2 at z = %.2f m): name the floor's class or instance there to choose it",
                        FIELD, list(spec.floor), floors[1], floors[2])
            floors = [floors[0]]
            corners = floors[0].reshape(-1, 3)[:, :2]
            extents = [(corners.min(0), corners.max(0))]
        import trimesh

        corners = np.concatenate(floors).reshape(-1, 3)
        self.floor_mesh = trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3), process=False)
        self.floor_xy = (corners[:, :2].min(0), corners[:, :2].max(0))
        self.obstacles = []
        for inst, p, part in parts:
            static = not inst.dynamic  # in the world: node transforms may scale unevenly
            vertices = transform_points(inst.part_transforms(0)[p], part.vertices) if static else part.vertices
            world = vertices if static else transform_points(inst.part_transforms(0)[p], part.vertices)
            # walls around a floor enclose the free space (wound inwards): inside them is outside.
            # Per floor: a house's rooms each have their own floor and walls.
            lo, hi = world[:, :2].min(0), world[:, :2].max(0)
            enclosure = any(bool(np.all(lo <= f_lo + ENCLOSURE_SLACK) and np.all(hi >= f_hi - ENCLOSURE_SLACK))
                            for f_lo, f_hi in extents)
            self.obstacles.append(_Obstacle(None if static else inst, p, MeshQuery(vertices, part.faces),
                                            None if enclosure else MeshQuery(vertices, part.faces[:, ::-1])))

    def track(self, person):
        """(T, V, 3) float64 world vertices of a person over the whole sequence."""
        return np.stack([b.vertices for b in person.bodies(range(self.frames))]).astype(np.float64)

    def floor_height(self, xy):
        """(N,) floor height under each (x, y) — the highest floor surface a ray cast down from
        above the scene meets (trimesh's ray caster) — NaN where there is no floor."""
        xy = np.asarray(xy, np.float64)
        origins = np.column_stack([xy, np.full(len(xy), self.floor_mesh.bounds[1, 2] + 1.0)])
        down = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        hits, rays, _ = self.floor_mesh.ray.intersects_location(origins, down, multiple_hits=True)
        out = np.full(len(xy), -np.inf)
        np.maximum.at(out, rays, hits[:, 2])
        return np.where(np.isfinite(out), out, np.nan)

    def placement(self, vertices, x, y, heading):
        """The rigid move (rotation about z, then translation) putting the motion's first
        pelvis-floor point at (x, y) with its lowest point on the floor, or None when the
        floor is missing under it or the feet leave the floor on some frame."""
        start = vertices[0].mean(0)
        c, s = np.cos(heading), np.sin(heading)
        rot = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        to_origin, to_place = np.eye(4), np.eye(4)
        to_origin[:2, 3] = -start[:2]
        to_place[:2, 3] = (x, y)
        move = exact_math.matmul(to_place, exact_math.matmul(rot, to_origin))
        centres = transform_points(move, vertices.mean(1))                     # (T, 3): where each frame stands
        lowest = vertices[:, :, 2].min(1)                                      # (T,) heights are unchanged
        floor = self.floor_height(centres[:, :2])
        if np.isnan(floor).any():
            return None
        lift = float(np.median(floor - lowest))
        if np.abs(lowest + lift - floor).max() > self.spec.feet_tolerance_m:
            return None
        move[2, 3] = lift
        return move

    def fits(self, placed, faces, others):
        """No vertex of `placed` (T, V, 3; its faces) deeper than the limit inside an obstacle or
        another person (others: [(T, V, 3), faces]), nor theirs inside it, on any frame (a
        stride of frames first)."""
        order = list(range(0, self.frames, COARSE_STRIDE)) + \
            [t for t in range(self.frames) if t % COARSE_STRIDE]
        for t in order:
            if self.scene_depth(placed[t], t) > self.spec.max_penetration_m:
                return False
            for k, (other, other_faces) in enumerate(others):
                if person_depth((placed[t], faces), (other[t], other_faces), self._queries_of(k, t, other, other_faces)) \
                        > self.spec.max_penetration_m:
                    return False
        return True

    def _queries_of(self, k, t, other, faces):
        """A placed person's body at frame t as (query, flipped query), built once for every try
        of every later person (lazily: only where bodies come near)."""
        def build():
            key = (k, t)
            if key not in self._person_queries:
                self._person_queries[key] = (MeshQuery(other[t], faces), MeshQuery(other[t], faces[:, ::-1]))
            return self._person_queries[key]
        return build

    def scene_depth(self, vertices, t):
        """The deepest any vertex lies inside an obstacle at frame t (0 when none is inside)."""
        deepest = 0.0
        lo_body, hi_body = vertices.min(0), vertices.max(0)
        for ob in self.obstacles:
            world = ob.world(t)
            lo, hi = ob.query.bounds
            corners = transform_points(world, np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                                                        for c in (lo[2], hi[2])]))
            w_lo, w_hi = corners.min(0), corners.max(0)
            if np.any(w_lo > hi_body) or np.any(w_hi < lo_body):
                continue
            idx = np.flatnonzero(np.all((vertices >= w_lo) & (vertices <= w_hi), axis=1))
            if not len(idx):
                continue
            local = transform_points(exact_math.inverse_affine(world), vertices[idx])
            scale = np.cbrt(abs(exact_math.determinant_3x3(world[:3, :3])))
            dist, inside = _inside(ob.query, ob.flipped, local, float(np.linalg.norm(hi - lo)) + 1e-6)
            if inside.any():
                deepest = max(deepest, float(dist[inside].max() * scale))
        return deepest


def person_depth(a, b, b_queries=None):
    """The deepest a vertex of body `a` (vertices, faces) lies inside body `b`, or of `b` inside
    `a` (0: none). b_queries(): b's (query, flipped query) when the caller keeps them."""
    lo, hi = np.maximum(a[0].min(0), b[0].min(0)), np.minimum(a[0].max(0), b[0].max(0))
    if np.any(lo > hi):
        return 0.0
    deepest = 0.0
    for (inner, _), (outer, faces), queries in ((a, b, b_queries), (b, a, None)):
        idx = np.flatnonzero(np.all((inner >= lo) & (inner <= hi), axis=1))
        if not len(idx):
            continue
        query, flipped = queries() if queries is not None else (MeshQuery(outer, faces), MeshQuery(outer, faces[:, ::-1]))
        dist, inside = _inside(query, flipped, inner[idx], float(np.linalg.norm(outer.max(0) - outer.min(0))) + 1e-6)
        if inside.any():
            deepest = max(deepest, float(dist[inside].max()))
    return deepest


def _inside(query, flipped, points, max_dist):
    """(closest distances, inside) of points: inside where the winding number's magnitude is
    above INSIDE_WINDING whichever way the faces are wound (scanned scene objects come wound
    either way, and an open shell's points are enclosed by half); an enclosure (flipped None:
    walls around the floor) only by its own winding."""
    _, dist, sign, face = query.query(points, max_dist, INSIDE_WINDING)
    inside = sign < 0
    if flipped is not None:
        inside |= flipped.query(points, max_dist, INSIDE_WINDING)[2] < 0
    return dist, (face >= 0) & inside
