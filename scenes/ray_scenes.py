"""Geometry-only Mitsuba scenes for exact rays (ground truth, camera planning, keypoints).

Mitsuba 3.9.1 rebuilds the BVH of every shape and every shapegroup on any `params.update()`
(measured: ~0.2 µs per static triangle even when only an instance transform changed), so one
scene holding the room cannot follow what moves. Two scenes instead:
  * static: every static part, built once and never updated;
  * dynamic: the body (a mesh rewritten per frame) and each rigid/articulated part in its own
    shapegroup, placed by its instance transform; an update rebuilds only these few BVHs.
A ray's answer is the nearer of its two hits, so it is exactly what one scene would give.

Leaf index: every ray hit is reported as an index into `leaves` (static shapes first, then the
moving parts, then the body), which carries the instance, part and class of that triangle set.
"""
from dataclasses import dataclass

import numpy as np

from .conventions import transform_points
from .mitsuba_runtime import init_mitsuba, make_mesh, set_mesh_vertices


@dataclass
class Leaf:
    key: str
    instance_id: int
    class_id: int
    part_index: int      # -1 for the body
    dynamic: bool


def matrix_param(mi, matrix):
    """A 4x4 numpy matrix as the Transform4f type the active variant's parameters take. JIT
    values are made opaque: a literal would be baked into every kernel that reads it, so each
    new frame's transform would recompile the 307k-ray kernels (measured: 150-250 ms a frame)."""
    m = np.asarray(matrix, np.float64).tolist()
    if "scalar" in mi.variant():
        return mi.ScalarTransform4f(m)
    import drjit as dr

    transform = mi.Transform4f(m)
    dr.make_opaque(transform)
    return transform


class RayScenes:
    """bsdf(inst, part) -> mi.Properties or None: attach materials (needed for the albedo pass)."""

    BODY_KEY = "human"

    def __init__(self, assembler, variant="llvm_ad_rgb", bsdf=None):
        self.mi = mi = init_mitsuba(variant)
        self.assembler = assembler
        frame0 = assembler.frame(0)
        static, dynamic = {"type": "scene"}, {"type": "scene"}
        self.leaves: list[Leaf] = []
        self._moving = []  # (leaf index, instance, part index)
        static_leaves, moving_leaves = [], []
        for inst in assembler.instances:
            mats = frame0.part_transforms[inst.id]
            for p, part in enumerate(inst.parts):
                key = f"i{inst.id}_p{p}"
                props = bsdf(inst, part) if bsdf is not None else None
                if inst.dynamic:
                    # Object-space mesh in a group of its own: moving it is an instance transform.
                    mesh = make_mesh(mi, key, part.vertices, part.faces, uv=_mitsuba_uv(part), props=props)
                    dynamic[f"{key}_group"] = {"type": "shapegroup", key: mesh}
                    dynamic[f"{key}_inst"] = {"type": "instance", "to_world": matrix_param_scalar(mi, mats[p]),
                                              "shapegroup": {"type": "ref", "id": f"{key}_group"}}
                    moving_leaves.append((Leaf(key, inst.id, inst.class_id, p, True), inst, p))
                else:
                    static[key] = make_mesh(mi, key, transform_points(mats[p], part.vertices), part.faces,
                                            uv=_mitsuba_uv(part), props=props)
                    static_leaves.append(Leaf(key, inst.id, inst.class_id, p, False))
        self.has_body = assembler.body_model is not None
        if self.has_body:
            from .classes import class_id

            body = frame0.body
            props = bsdf(None, None) if bsdf is not None else None
            # In a group too: a group's BVH is rebuilt at Embree's medium quality, ~4x faster than
            # the top level's high-quality build of a plain mesh (body: ~5 ms against ~17 ms).
            dynamic[f"{self.BODY_KEY}_group"] = {"type": "shapegroup", self.BODY_KEY: make_mesh(
                mi, self.BODY_KEY, body.vertices, assembler.body_model.faces, props=props)}
            dynamic[f"{self.BODY_KEY}_inst"] = {"type": "instance",
                                                "shapegroup": {"type": "ref", "id": f"{self.BODY_KEY}_group"}}
        self.static = mi.load_dict(static) if len(static) > 1 else None
        self.dynamic = mi.load_dict(dynamic) if len(dynamic) > 1 else None
        self.dynamic_params = mi.traverse(self.dynamic) if self.dynamic is not None else None
        # Static leaves in the order of static.shapes(), which is Embree's geometry id order.
        by_key = {leaf.key: leaf for leaf in static_leaves}
        self.leaves = [by_key[s.id()] for s in self.static.shapes()] if self.static is not None else []
        self.static_count = len(self.leaves)
        for leaf, inst, p in moving_leaves:
            self._moving.append((len(self.leaves), inst, p))
            self.leaves.append(leaf)
        self.body_leaf = -1
        if self.has_body:
            self.body_leaf = len(self.leaves)
            self.leaves.append(Leaf(self.BODY_KEY, self.assembler.sequence.human.id, class_id("human"), -1, True))
        self._instance_ptrs = []
        if self.dynamic is not None:
            shapes = {s.id(): s for s in self.dynamic.shapes()}
            self._instance_ptrs = [(i, shapes[f"{self.leaves[i].key}_inst"]) for i, _, _ in self._moving]
            if self.has_body:
                self._instance_ptrs.append((self.body_leaf, shapes[f"{self.BODY_KEY}_inst"]))
        self.dynamic_triangles = sum(len(inst.parts[p].faces) for _, inst, p in self._moving) + (
            len(assembler.body_model.faces) if self.has_body else 0)
        self.leaf_instance = np.array([lf.instance_id for lf in self.leaves] or [0], np.uint32)
        self.leaf_class = np.array([lf.class_id for lf in self.leaves] or [0], np.uint32)
        self.current_frame = None

    def set_frame(self, t, body_vertices=None, part_transforms=None):
        """Move the dynamic scene to frame t. body_vertices / part_transforms ({instance id:
        (P, 4, 4)}): pass them when already computed."""
        if self.dynamic is None:
            self.current_frame = t
            return
        mi, params = self.mi, self.dynamic_params
        transforms = dict(part_transforms or {})
        for leaf_index, inst, p in self._moving:
            if inst.id not in transforms:  # per instance, not per part: one FK for all parts
                transforms[inst.id] = inst.part_transforms(t)
            params[f"{self.leaves[leaf_index].key}_inst.to_world"] = matrix_param(mi, transforms[inst.id][p])
        if self.has_body:
            vertices = self.assembler.body(t).vertices if body_vertices is None else body_vertices
            set_mesh_vertices(mi, params, f"{self.BODY_KEY}_group.{self.BODY_KEY}", vertices)
        params.update()
        self.current_frame = t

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
    def intersect(self, ray, flags=None):
        """-> (pi_static, pi_dynamic, use_dynamic, valid, t, leaf (Int32, -1 on misses),
        prim_index, prim_uv); the caller evaluates what it needs in one kernel."""
        import drjit as dr

        mi = self.mi
        inf = mi.Float(np.inf)
        pi_s = self.static.ray_intersect_preliminary(ray, coherent=True) if self.static is not None else None
        pi_d = self.dynamic.ray_intersect_preliminary(ray, coherent=True) if self.dynamic is not None else None
        t_s = dr.select(pi_s.is_valid(), pi_s.t, inf) if pi_s is not None else inf
        t_d = dr.select(pi_d.is_valid(), pi_d.t, inf) if pi_d is not None else inf
        use_d = t_d < t_s
        valid = (t_d < inf) | (t_s < inf)
        t = dr.minimum(t_s, t_d)
        leaf = mi.Int32(-1)
        prim = mi.UInt32(0)
        u, v = mi.Float(0), mi.Float(0)
        if pi_s is not None:
            hit_s = valid & ~use_d
            leaf = dr.select(hit_s, mi.Int32(pi_s.shape_index), leaf)
            prim = dr.select(hit_s, pi_s.prim_index, prim)
            u, v = dr.select(hit_s, pi_s.prim_uv.x, u), dr.select(hit_s, pi_s.prim_uv.y, v)
        if pi_d is not None:
            hit_d = valid & use_d
            for leaf_index, ptr in self._instance_ptrs:
                leaf = dr.select(hit_d & (pi_d.instance == mi.ShapePtr(ptr)), leaf_index, leaf)
            prim = dr.select(hit_d, pi_d.prim_index, prim)
            u, v = dr.select(hit_d, pi_d.prim_uv.x, u), dr.select(hit_d, pi_d.prim_uv.y, v)
        return pi_s, pi_d, use_d, valid, t, leaf, prim, (u, v)


def matrix_param_scalar(mi, matrix):
    """Scene-description transforms are always scalar."""
    return mi.ScalarTransform4f(np.asarray(matrix, np.float64).tolist())


def _mitsuba_uv(part):
    """Mitsuba's texture v runs down the image; OBJ/glTF-loaded UVs here run up."""
    return None if part.uv is None else np.stack([part.uv[:, 0], 1.0 - part.uv[:, 1]], 1)
