"""Geometry-only Mitsuba scenes for exact rays (ground truth, camera planning, keypoints).

Mitsuba 3.9.1 rebuilds the BVH of every shape and every shapegroup on any `params.update()`
(measured: ~0.2 µs per static triangle even when only an instance transform changed), so one
scene holding the room cannot follow what moves. Two scenes instead:
  * static: every static part merged into one mesh, built once and never updated;
  * dynamic: the body, and per rigid/articulated instance one mesh for each set of parts that
    move together, each in a shapegroup placed by its instance transform; an update rebuilds
    only these few BVHs.
A ray's answer is the nearer of its two hits, so it is exactly what one scene would give.

Few shapes, on purpose: Dr.Jit traces a call on a shape pointer for every Shape registered in
the process, not just the scene's, so a hundred part meshes here made the path tracer's kernel
of another scene 20x slower (measured: 0.3 s -> 7 s per 160x120 frame). Which part a triangle
belongs to is a table lookup (face -> leaf) instead.

Leaf: what a hit reports, one per part (static parts first, then moving parts, then the body),
with its instance and class id.
"""
import numpy as np

from scenes.conventions import transform_points
from scenes.engines.mitsuba_runtime import (concatenate_meshes, init_mitsuba, make_mesh, scalar_transform,
                                            set_mesh_vertices, transform_param)


class RayScenes:
    BODY_KEY = "human"

    def __init__(self, assembler, variant="llvm_ad_rgb"):
        from scenes.classes import class_id
        from scenes.errors import InputError

        self.mi = mi = init_mitsuba(variant)
        if "scalar" in mi.variant():
            raise InputError("scalar variants cast one ray at a time (minutes per frame); use "
                             "llvm_ad_rgb (CPU) or cuda_ad_rgb (GPU)", field="--variant")
        self.assembler = assembler
        frame0 = assembler.frame(0)
        leaf_instance, leaf_class = [], []  # per leaf
        static_parts, static_face_leaf = [], []
        for inst in assembler.instances:
            if not inst.dynamic:
                for p, part in enumerate(inst.parts):
                    static_face_leaf.append(np.full(len(part.faces), len(leaf_instance), np.int32))
                    leaf_instance.append(inst.id)
                    leaf_class.append(inst.class_id)
                    static_parts.append((transform_points(frame0.part_transforms[inst.id][p], part.vertices),
                                         part.faces))
        self.static_count = len(leaf_instance)
        self._groups = []  # (key, instance, [part indices]): moving meshes in the dynamic scene
        dynamic, dynamic_parts, dynamic_face_leaf = {"type": "scene"}, [], []
        for inst in assembler.instances:
            if not inst.dynamic:
                continue
            for members in inst.motion_groups():  # one mesh per set of parts moving together
                key = f"i{inst.id}_g{members[0]}"
                self._groups.append((key, inst, members))
                for p in members:
                    dynamic_face_leaf.append(np.full(len(inst.parts[p].faces), len(leaf_instance), np.int32))
                    leaf_instance.append(inst.id)
                    leaf_class.append(inst.class_id)
                v, f, _ = concatenate_meshes([(inst.parts[p].vertices, inst.parts[p].faces) for p in members])
                dynamic[f"{key}_group"] = {"type": "shapegroup", key: make_mesh(mi, key, v, f)}  # in the link's frame
                dynamic[f"{key}_inst"] = {"type": "instance", "shapegroup": {"type": "ref", "id": f"{key}_group"},
                                          "to_world": scalar_transform(mi, frame0.part_transforms[inst.id][members[0]])}
                dynamic_parts.append((v, f))
        self.has_body = assembler.body_model is not None
        self.body_leaf = -1
        if self.has_body:
            self.body_leaf = len(leaf_instance)
            leaf_instance.append(assembler.sequence.human.id)
            leaf_class.append(class_id("human"))
        self.leaf_instance = np.array(leaf_instance or [0], np.uint32)
        self.leaf_class = np.array(leaf_class or [0], np.uint32)

        # Static: one mesh; the face -> leaf table lives on the device only.
        static_v, static_f, _ = concatenate_meshes(static_parts)
        self.static = None
        if static_parts:
            self.static = mi.load_dict({"type": "scene", "static": make_mesh(mi, "static", static_v, static_f)})
        if self.has_body:
            body = frame0.body
            # In a group too: a group's BVH is rebuilt at Embree's medium quality, ~4x faster than
            # the top level's high-quality build of a plain mesh (body: ~5 ms against ~17 ms).
            dynamic[f"{self.BODY_KEY}_group"] = {"type": "shapegroup", self.BODY_KEY: make_mesh(
                mi, self.BODY_KEY, body.vertices, assembler.body_model.faces)}
            dynamic[f"{self.BODY_KEY}_inst"] = {"type": "instance",
                                                "shapegroup": {"type": "ref", "id": f"{self.BODY_KEY}_group"}}
        self.dynamic = mi.load_dict(dynamic) if len(dynamic) > 1 else None
        self.dynamic_params = mi.traverse(self.dynamic) if self.dynamic is not None else None
        self.dynamic_triangles = sum(len(f) for _, f in dynamic_parts) + (
            len(assembler.body_model.faces) if self.has_body else 0)
        self._build_device_tables(static_v, static_f, static_face_leaf, dynamic_parts, dynamic_face_leaf)
        self._frame_buffers = None
        self._directions = {}  # intrinsics -> camera-space pixel directions on the device

    # -- per-frame state ------------------------------------------------------------------------
    def set_frame(self, t, body_vertices=None, part_transforms=None):
        """Move the dynamic scene to frame t. body_vertices / part_transforms ({instance id:
        (P, 4, 4)}): pass them when already computed."""
        mi = self.mi
        transforms = dict(part_transforms or {})
        vertices = None
        if self.dynamic is not None:
            params = self.dynamic_params
            for key, inst, members in self._groups:
                if inst.id not in transforms:  # per instance, not per part: one FK for all parts
                    transforms[inst.id] = inst.part_transforms(t)
                params[f"{key}_inst.to_world"] = transform_param(mi, transforms[inst.id][members[0]])
            if self.has_body:
                vertices = self.assembler.body(t).vertices if body_vertices is None else body_vertices
                set_mesh_vertices(mi, params, f"{self.BODY_KEY}_group.{self.BODY_KEY}", vertices)
            params.update()
        self._set_frame_buffers(transforms, vertices)

    def _set_frame_buffers(self, transforms, body_vertices):
        """Per-frame inputs of the normal kernel, in Dr.Jit-owned memory (a mapped numpy buffer's
        alignment varies per frame, and it is part of the kernel's IR: each change recompiles)."""
        import drjit as dr

        mi = self.mi
        mats = [np.linalg.inv(transforms[inst.id][members[0]][:3, :3]).T for _, inst, members in self._groups]
        normal_matrices = dr.copy(mi.Float(np.ascontiguousarray(np.array(mats or [np.eye(3)]), np.float32).ravel()))
        body = dr.copy(mi.Float(np.ascontiguousarray(body_vertices, np.float32).ravel())) \
            if body_vertices is not None else mi.Float(0.0)
        dr.eval(normal_matrices, body)
        self._frame_buffers = (normal_matrices, body)

    # -- queries used by camera/ and annotate/ (numpy in, numpy out) ---------------------------
    def _cast(self, scene, origins, dirs, max_t):
        mi = self.mi
        if scene is None or len(dirs) == 0:
            return np.full(len(dirs), np.inf)
        o = mi.Point3f(*(mi.Float(np.ascontiguousarray(origins[:, k], np.float32)) for k in range(3)))
        d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3)))
        ray = mi.Ray3f(o, d, mi.Float(np.ascontiguousarray(max_t, np.float32)))
        pi = scene.ray_intersect_preliminary(ray)
        t = np.asarray(pi.t, np.float64)
        return np.where(np.asarray(pi.is_valid()), t, np.inf)

    def first_hit_static(self, origins, dirs, max_t):
        """Distances (R,) to the first static hit (+inf if none within max_t)."""
        return self._cast(self.static, origins, dirs, max_t)

    def first_hit_dynamic(self, origins, dirs, max_t):
        """Same, on the dynamic scene at the frame of the last set_frame()."""
        return self._cast(self.dynamic, origins, dirs, max_t)

    def first_hit(self, origins, dirs, max_t):
        return np.minimum(self.first_hit_static(origins, dirs, max_t), self.first_hit_dynamic(origins, dirs, max_t))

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
        self._body_faces = mi.UInt32(np.ascontiguousarray(self.assembler.body_model.faces, np.uint32).ravel()) \
            if self.has_body else mi.UInt32(0)
        # Dr.Jit registry id of each instance shape -> its group (-1: the body), one gather.
        table = {}
        if self.dynamic is not None:
            shapes = {s.id(): s for s in self.dynamic.shapes()}
            for g, (key, _, _) in enumerate(self._groups):
                table[int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shapes[f"{key}_inst"]))[0])] = g
            if self.has_body:
                table[int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shapes[f"{self.BODY_KEY}_inst"]))[0])] = -1
        lookup = np.full(max(table, default=0) + 1, -2, np.int32)
        for registry_id, g in table.items():
            lookup[registry_id] = g
        self._registry_group = mi.Int32(lookup)

    def ids(self, leaf):
        """(instance, class) ids of hits (Dr.Jit UInt32; 0 on misses) from their leaves."""
        import drjit as dr

        mi = self.mi
        lookup = mi.UInt32(leaf + 1)
        return tuple(dr.gather(mi.UInt32, table, lookup) for table in self._leaf_tables)

    def camera_directions(self, camera):
        """Camera-space unit directions through each pixel centre, as three Dr.Jit arrays made
        once per intrinsics: a freshly mapped numpy buffer changes the kernel's IR (its
        alignment varies), and each change recompiles the kernel (~200 ms)."""
        import drjit as dr

        key = (camera.K.tobytes(), camera.width, camera.height)
        if key not in self._directions:
            dirs = camera.camera_directions()
            arrays = [self.mi.Float(np.array(dirs[:, k], np.float32)) for k in range(3)]
            dr.eval(*arrays)
            self._directions = {key: arrays}  # one camera model at a time (fixed per sequence)
        return self._directions[key]

    def intersect(self, ray):
        """-> (use_dynamic, valid, t, leaf (Int32, -1 on misses), prim_index (within the body
        for body hits), barycentrics (u, v), geometric normal (world, unit)): Dr.Jit values, for
        the caller to evaluate in one kernel. No call dispatches on shapes."""
        import drjit as dr

        mi = self.mi
        inf = mi.Float(np.inf)
        normal_matrices, body_vertices = self._frame_buffers
        pi_s = self.static.ray_intersect_preliminary(ray, coherent=True) if self.static is not None else None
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


def _face_normal(mi, vertices, faces, face, active):
    import drjit as dr

    corners = []
    for k in range(3):
        index = dr.gather(mi.UInt32, faces, face * 3 + k, active)
        corners.append(mi.Vector3f(*(dr.gather(mi.Float, vertices, index * 3 + c, active) for c in range(3))))
    return dr.normalize(dr.cross(corners[1] - corners[0], corners[2] - corners[0]))
