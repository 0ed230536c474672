"""Geometry-only Mitsuba scenes for exact rays (ground truth, camera planning, keypoints).

Mitsuba 3.9.1 rebuilds the BVH of every shape and every shapegroup on any `params.update()`,
even when only an instance transform changed (bench/RESULTS.md, 'Figures behind design choices'), so one scene holding the room cannot
follow what moves. Two scenes instead:
  * static: every static part merged into one mesh, built once and never updated;
  * dynamic: the body, and per rigid/articulated instance one mesh for each set of parts that
    move together, each in a shapegroup placed by its instance transform; an update rebuilds
    only these few BVHs.
A ray's answer is the nearer of its two hits, so it is exactly what one scene would give.

Few shapes, on purpose: Dr.Jit traces a call on a shape pointer for every Shape registered in
the process, not just the scene's, so a hundred part meshes here made the path tracer's kernel
of another scene many times slower (bench/RESULTS.md). Which part a triangle belongs to is a
table lookup (face -> leaf) instead.

Motion ground truth needs the scene at t-1 and t+1 as well as at t: `keep_frames(3)` holds
that many dynamic scenes, each at its own frame, so rendering in order updates one of them per
frame (the next frame's), not three.

Leaf: what a hit reports, one per part (static parts first, then moving parts, then one per
person), with its instance and class id.
"""
import numpy as np

from scenes import exact_math
from scenes.classes import class_id
from scenes.conventions import transform_points
from scenes.engines.mitsuba_runtime import (DEFAULT_VARIANT, concatenate_meshes, init_mitsuba, make_mesh,
                                            scalar_transform, set_mesh_vertices, transform_param)
from scenes.errors import InputError
from scenes.io_utils import check_stop


class RayScenes:
    BODY_KEY = "human"

    def __init__(self, assembler, variant=DEFAULT_VARIANT):
        self.mi = mi = init_mitsuba(variant)
        if "scalar" in mi.variant():
            raise InputError("scalar variants cast one ray at a time (minutes per frame); use "
                             "llvm_ad_rgb (CPU) or cuda_ad_rgb (GPU)", field="--variant")
        self.assembler = assembler
        frame0 = assembler.frame(0)
        leaf_instance, leaf_class, leaf_part = [], [], []  # per leaf
        static_parts, static_face_leaf = [], []
        for inst in assembler.instances:
            if not inst.dynamic:
                for p, part in enumerate(inst.parts):
                    static_face_leaf.append(np.full(len(part.faces), len(leaf_instance), np.int32))
                    leaf_part.append(p)
                    leaf_instance.append(inst.id)
                    leaf_class.append(inst.class_id)
                    static_parts.append((transform_points(frame0.part_transforms[inst.id][p], part.vertices),
                                         part.faces))
        self.static_count = len(leaf_instance)
        self._groups = []  # (key, instance, [part indices]): moving meshes in the dynamic scene
        dynamic_parts, dynamic_face_leaf = [], []
        for inst in assembler.instances:
            if not inst.dynamic:
                continue
            for members in inst.motion_groups():  # one mesh per set of parts moving together
                key = f"i{inst.id}_g{members[0]}"
                self._groups.append((key, inst, members))
                for p in members:
                    dynamic_face_leaf.append(np.full(len(inst.parts[p].faces), len(leaf_instance), np.int32))
                    leaf_part.append(p)
                    leaf_instance.append(inst.id)
                    leaf_class.append(inst.class_id)
                v, f, _ = concatenate_meshes([(inst.parts[p].vertices, inst.parts[p].faces) for p in members])
                dynamic_parts.append((v, f))
        people = assembler.people
        self.has_body = bool(people)  # "body": the people as rendered (one crowd surface, human_surface)
        self.body_leaf = -1  # the first person's leaf; person k's is body_leaf + k (the last leaves)
        if self.has_body:
            self.body_leaf = len(leaf_instance)
            for person in people:
                leaf_instance.append(person.id)
                leaf_class.append(class_id("human"))
                leaf_part.append(0)
        self.people_count = len(people)
        self.leaf_instance = np.array(leaf_instance or [0], np.uint32)
        self.leaf_class = np.array(leaf_class or [0], np.uint32)
        self.leaf_part = np.array(leaf_part or [0], np.int32)  # part index within its instance

        # Static: one mesh; the face -> leaf table lives on the device only.
        static_v, static_f, _ = concatenate_meshes(static_parts)
        self.static = None
        if static_parts:
            self.static = mi.load_dict({"type": "scene", "static": make_mesh(mi, "static", static_v, static_f)})
        self._dynamic_parts = dynamic_parts
        self._registry = {}   # Dr.Jit registry id of an instance shape (any slot) -> group (-1: body)
        self._slots = []      # _DynamicSlot, most recently used last
        self._max_slots = 1
        self._slot = None     # the slot of the last set_frame()
        self.dynamic_triangles = sum(len(f) for _, f in dynamic_parts) + (
            len(assembler.human_surface.faces) if self.has_body else 0)
        self._build_device_tables(static_v, static_f, static_face_leaf, dynamic_parts, dynamic_face_leaf)
        if self._groups or self.has_body:
            self._slot = self._new_slot(0, frame0.part_transforms, frame0.surface.vertices if self.has_body else None)
        self._directions = {}  # intrinsics -> camera-space pixel directions on the device

    # -- per-frame state ------------------------------------------------------------------------
    @property
    def dynamic(self):
        """The dynamic mi.Scene at the frame of the last set_frame() (None without moving things)."""
        return None if self._slot is None else self._slot.scene

    @property
    def frame_index(self):
        return None if self._slot is None else self._slot.frame

    def body_buffer(self):
        """The body's vertices (V*3 Dr.Jit Float) at the frame of the last set_frame()."""
        return self._slot.buffers[1]

    @property
    def body_faces_device(self):
        return self._body_faces

    def on_body(self, leaf):
        """Whether hits (leaves, numpy or Dr.Jit) are on a person: the people's leaves are the last."""
        return (leaf >= self.body_leaf) if self.has_body else (leaf != leaf)

    def person_of_leaf(self, leaf):
        """Person index (numpy) of body-hit leaves."""
        return np.asarray(leaf) - self.body_leaf

    def keep_frames(self, count):
        """Hold up to `count` dynamic scenes, each at its own frame (motion passes: t-1, t, t+1)."""
        self._max_slots = max(self._max_slots, int(count))

    def set_frame(self, t, body_vertices=None, part_transforms=None):
        """Move the dynamic scene to frame t (free when a held scene is already there).
        body_vertices / part_transforms ({instance id: (P, 4, 4)}): pass them when computed."""
        check_stop()  # each frame's scene update is a unit of work (planner, ground truth, keypoints)
        if self._slot is None:
            return
        held = next((s for s in self._slots if s.frame == t), None)
        if held is None:
            if len(self._slots) < self._max_slots:
                held = self._new_slot(t, part_transforms, body_vertices)
            else:
                held = self._slots[0]  # least recently used
                held.move(self, t, part_transforms, body_vertices)
        self._slots.remove(held)
        self._slots.append(held)
        self._slot = held

    def _new_slot(self, t, part_transforms, body_vertices):
        import drjit as dr

        slot = _DynamicSlot(self, t, part_transforms, body_vertices)
        mi = self.mi
        shapes = {s.id(): s for s in slot.scene.shapes()}
        for g, (key, _, _) in enumerate(self._groups):
            self._registry[int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shapes[f"{key}_inst"]))[0])] = g
        if self.has_body:
            self._registry[int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shapes[f"{self.BODY_KEY}_inst"]))[0])] = -1
        lookup = np.full(max(self._registry, default=0) + 1, -2, np.int32)
        for registry_id, g in self._registry.items():
            lookup[registry_id] = g
        self._registry_group = mi.Int32(lookup)
        self._slots.append(slot)
        return slot

    # -- queries used by camera/ and annotate/ (numpy in, numpy out) ---------------------------
    def _cast(self, scenes, origins, dirs, max_t):
        """Nearest hit distance over `scenes` (one kernel), +inf where none within max_t."""
        import drjit as dr

        mi = self.mi
        scenes = [s for s in scenes if s is not None]
        if not scenes or len(dirs) == 0:
            return np.full(len(dirs), np.inf)
        o = mi.Point3f(*(mi.Float(np.ascontiguousarray(origins[:, k], np.float32)) for k in range(3)))
        d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3)))
        # Ray3f(o, d, x) would take x as the ray's *time*; maxt needs the copy-with-maxt form.
        ray = mi.Ray3f(mi.Ray3f(o, d), mi.Float(np.ascontiguousarray(np.broadcast_to(max_t, len(dirs)), np.float32)))
        t = mi.Float(np.inf)
        for scene in scenes:
            pi = scene.ray_intersect_preliminary(ray, coherent=True)
            t = dr.select(pi.is_valid(), dr.minimum(t, pi.t), t)
        return np.asarray(t, np.float64)

    def first_hit_static(self, origins, dirs, max_t):
        """Distances (R,) to the first static hit (+inf if none within max_t)."""
        return self._cast([self.static], origins, dirs, max_t)

    def first_hit_dynamic(self, origins, dirs, max_t):
        """Same, on the dynamic scene at the frame of the last set_frame()."""
        return self._cast([self.dynamic], origins, dirs, max_t)

    def first_hit(self, origins, dirs, max_t):
        """Same, on both scenes."""
        return self._cast([self.static, self.dynamic], origins, dirs, max_t)

    # -- the vectorised nearest hit of both scenes (Dr.Jit values, for one fused kernel) -------
    def _build_device_tables(self, static_v, static_f, static_face_leaf, dynamic_parts, dynamic_face_leaf):
        import drjit as dr

        mi = self.mi
        self._static_face_leaf = mi.Int32(np.concatenate(static_face_leaf) if static_face_leaf else [0])
        self._static_v = mi.Float(static_v.ravel()) if len(static_v) else mi.Float(0.0)
        self._static_f = mi.UInt32(static_f.ravel()) if len(static_f) else mi.UInt32(0)
        # leaf + 1 -> instance / class (entry 0: misses), gathered inside the kernel
        self._leaf_tables = (mi.UInt32(np.concatenate([[0], self.leaf_instance]).astype(np.uint32)),
                             mi.UInt32(np.concatenate([[0], self.leaf_class]).astype(np.uint32)))
        v, f, group_offsets = concatenate_meshes(dynamic_parts)
        self._dyn_v = mi.Float(v.ravel()) if len(v) else mi.Float(0.0)
        self._dyn_f = mi.UInt32(f.ravel()) if len(f) else mi.UInt32(0)
        self._dyn_face_offset = mi.UInt32(group_offsets if len(group_offsets) else [0])
        self._dyn_face_leaf = mi.Int32(np.concatenate(dynamic_face_leaf) if dynamic_face_leaf else [0])
        self._body_faces = mi.UInt32(np.ascontiguousarray(self.assembler.human_surface.faces, np.uint32).ravel()) \
            if self.has_body else mi.UInt32(0)
        self._registry_group = mi.Int32([-2])
        self._body_face_person = mi.Int32(np.asarray(self.assembler.human_surface.face_person, np.int32)) \
            if self.has_body and self.people_count > 1 else mi.Int32(0)

    def ids(self, leaf):
        """(instance, class) ids of hits (Dr.Jit UInt32; 0 on misses) from their leaves."""
        import drjit as dr

        mi = self.mi
        lookup = mi.UInt32(leaf + 1)
        return tuple(dr.gather(mi.UInt32, table, lookup) for table in self._leaf_tables)

    def camera_directions(self, camera):
        """Camera-space unit directions through each pixel centre, as three Dr.Jit arrays made
        once per intrinsics: a freshly mapped numpy buffer changes the kernel's IR (its
        alignment varies), and each change recompiles the kernel."""
        import drjit as dr

        key = camera.intrinsics_key
        if key not in self._directions:
            dirs = camera.camera_directions()
            arrays = [self.mi.Float(np.array(dirs[:, k], np.float32)) for k in range(3)]
            dr.eval(*arrays)
            self._directions = {key: arrays}  # one camera model at a time (fixed per sequence)
        return self._directions[key]

    def intersect(self, ray, static=True):
        """static=False: the dynamic scene alone. -> (use_dynamic, valid, t, leaf (Int32, -1 on misses), prim_index (within the body
        for body hits), barycentrics (u, v), geometric normal (world, unit)): Dr.Jit values, for
        the caller to evaluate in one kernel. No call dispatches on shapes."""
        import drjit as dr

        mi = self.mi
        inf = mi.Float(np.inf)
        normal_matrices, body_vertices = self._slot.buffers if self._slot is not None else (None, None)
        pi_s = self.static.ray_intersect_preliminary(ray, coherent=True) \
            if self.static is not None and static else None
        pi_d = self.dynamic.ray_intersect_preliminary(ray, coherent=True) if self.dynamic is not None else None
        t_s = dr.select(pi_s.is_valid(), pi_s.t, inf) if pi_s is not None else inf
        t_d = dr.select(pi_d.is_valid(), pi_d.t, inf) if pi_d is not None else inf
        use_d = t_d < t_s
        valid = (t_d < inf) | (t_s < inf)
        t = dr.minimum(t_s, t_d)
        leaf, prim = mi.Int32(-1), mi.UInt32(0)
        u, v = mi.Float(0), mi.Float(0)
        normal = mi.Vector3f(0.0)
        if pi_s is not None:
            hit_s = valid & ~use_d
            leaf = dr.select(hit_s, dr.gather(mi.Int32, self._static_face_leaf, pi_s.prim_index, hit_s), leaf)
            prim = dr.select(hit_s, pi_s.prim_index, prim)
            u, v = dr.select(hit_s, pi_s.prim_uv.x, u), dr.select(hit_s, pi_s.prim_uv.y, v)
            normal = dr.select(hit_s, _face_normal(mi, self._static_v, self._static_f, pi_s.prim_index, hit_s), normal)
        if pi_d is not None:
            hit_d = valid & use_d
            group = dr.gather(mi.Int32, self._registry_group, dr.reinterpret_array(mi.UInt32, pi_d.instance), hit_d)
            on_body = hit_d & (group == -1)
            on_part = hit_d & (group >= 0)
            g = mi.UInt32(dr.maximum(group, 0))
            face = dr.gather(mi.UInt32, self._dyn_face_offset, g, on_part) + pi_d.prim_index
            leaf = dr.select(on_part, dr.gather(mi.Int32, self._dyn_face_leaf, face, on_part), leaf)
            if self.people_count > 1:  # which person: a table lookup by the hit's triangle
                person = dr.gather(mi.Int32, self._body_face_person, pi_d.prim_index, on_body)
                leaf = dr.select(on_body, self.body_leaf + person, leaf)
            else:
                leaf = dr.select(on_body, self.body_leaf, leaf)
            prim = dr.select(hit_d, pi_d.prim_index, prim)
            u, v = dr.select(hit_d, pi_d.prim_uv.x, u), dr.select(hit_d, pi_d.prim_uv.y, v)
            if self._groups:
                n_part = _face_normal(mi, self._dyn_v, self._dyn_f, face, on_part)
                m = [dr.gather(mi.Float, normal_matrices, g * 9 + k, on_part) for k in range(9)]
                n_world = mi.Vector3f(m[0] * n_part.x + m[1] * n_part.y + m[2] * n_part.z,
                                      m[3] * n_part.x + m[4] * n_part.y + m[5] * n_part.z,
                                      m[6] * n_part.x + m[7] * n_part.y + m[8] * n_part.z)
                normal = dr.select(on_part, dr.normalize(n_world), normal)
            if self.has_body:
                normal = dr.select(on_body, _face_normal(mi, body_vertices, self._body_faces, pi_d.prim_index, on_body),
                                   normal)
        return use_d, valid, t, leaf, prim, (u, v), normal


class _DynamicSlot:
    """One dynamic mi.Scene (moving groups + body) and its per-frame kernel inputs, at `frame`."""

    def __init__(self, rays, t, part_transforms, body_vertices):
        mi = rays.mi
        transforms = _transforms(rays, t, part_transforms)
        scene = {"type": "scene"}
        for (key, inst, members), (v, f) in zip(rays._groups, rays._dynamic_parts):
            scene[f"{key}_group"] = {"type": "shapegroup", key: make_mesh(mi, key, v, f)}  # in the link's frame
            scene[f"{key}_inst"] = {"type": "instance", "shapegroup": {"type": "ref", "id": f"{key}_group"},
                                    "to_world": scalar_transform(mi, transforms[inst.id][members[0]])}
        vertices = None
        if rays.has_body:
            vertices = rays.assembler.surface(t).vertices if body_vertices is None else body_vertices
            # In a group too: a group's BVH is rebuilt at Embree's medium quality, faster than the
            # top level's high-quality build of a plain mesh (bench/RESULTS.md).
            scene[f"{rays.BODY_KEY}_group"] = {"type": "shapegroup", rays.BODY_KEY: make_mesh(
                mi, rays.BODY_KEY, vertices, rays.assembler.human_surface.faces)}
            scene[f"{rays.BODY_KEY}_inst"] = {"type": "instance",
                                              "shapegroup": {"type": "ref", "id": f"{rays.BODY_KEY}_group"}}
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self.frame = t
        self._set_buffers(rays, transforms, vertices)

    def move(self, rays, t, part_transforms, body_vertices):
        mi = rays.mi
        transforms = _transforms(rays, t, part_transforms)
        for key, inst, members in rays._groups:
            self.params[f"{key}_inst.to_world"] = transform_param(mi, transforms[inst.id][members[0]])
        vertices = None
        if rays.has_body:
            vertices = rays.assembler.surface(t).vertices if body_vertices is None else body_vertices
            set_mesh_vertices(mi, self.params, f"{rays.BODY_KEY}_group.{rays.BODY_KEY}", vertices)
        self.params.update()
        self.frame = t
        self._set_buffers(rays, transforms, vertices)

    def _set_buffers(self, rays, transforms, body_vertices):
        """Per-frame inputs of the normal kernel, in Dr.Jit-owned memory (a mapped numpy buffer's
        alignment varies per frame, and it is part of the kernel's IR: each change recompiles)."""
        import drjit as dr

        mi = rays.mi
        mats = [exact_math.inverse_3x3(transforms[inst.id][members[0]][:3, :3]).T for _, inst, members in rays._groups]
        normal_matrices = dr.copy(mi.Float(np.ascontiguousarray(np.array(mats or [np.eye(3)]), np.float32).ravel()))
        body = dr.copy(mi.Float(np.ascontiguousarray(body_vertices, np.float32).ravel())) \
            if body_vertices is not None else mi.Float(0.0)
        dr.eval(normal_matrices, body)
        self.buffers = (normal_matrices, body)


def _transforms(rays, t, part_transforms):
    """{instance id: (P, 4, 4)} at frame t for every moving instance (one FK per instance)."""
    transforms = dict(part_transforms or {})
    for _, inst, _ in rays._groups:
        if inst.id not in transforms:
            transforms[inst.id] = inst.part_transforms(t)
    return transforms


def _face_normal(mi, vertices, faces, face, active):
    import drjit as dr

    corners = []
    for k in range(3):
        index = dr.gather(mi.UInt32, faces, face * 3 + k, active)
        corners.append(mi.Vector3f(*(dr.gather(mi.Float, vertices, index * 3 + c, active) for c in range(3))))
    return dr.normalize(dr.cross(corners[1] - corners[0], corners[2] - corners[0]))
