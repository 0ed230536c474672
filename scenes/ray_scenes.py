"""Geometry-only Mitsuba scenes for visibility rays (camera planning, keypoint visibility): one
static scene traced for many frames in one call, and a small dynamic one (body + moving objects)
updated per frame, so a frame rebuilds only the moving triangles' BVH."""
import numpy as np

from .conventions import transform_points
from .mitsuba_runtime import init_mitsuba, make_mesh, set_mesh_vertices


class RayScenes:
    def __init__(self, assembler, variant="llvm_ad_rgb"):
        self.mi = mi = init_mitsuba(variant)
        self.assembler = assembler
        frame0 = assembler.frame(0)
        static, dynamic = {"type": "scene"}, {"type": "scene"}
        self._moving = []
        for inst in assembler.instances:
            mats = frame0.part_transforms[inst.id]
            for p, part in enumerate(inst.parts):
                key = f"i{inst.id}_p{p}"
                mesh = make_mesh(mi, key, transform_points(mats[p], part.vertices), part.faces)
                (dynamic if inst.dynamic else static)[key] = mesh
                if inst.dynamic:
                    self._moving.append((key, inst, p, part))
        self.has_body = assembler.body_model is not None
        if self.has_body:
            body = frame0.body
            dynamic["human"] = make_mesh(mi, "human", body.vertices, assembler.body_model.faces)
        self.static = mi.load_dict(static) if len(static) > 1 else None
        self.dynamic = mi.load_dict(dynamic) if len(dynamic) > 1 else None
        self.dynamic_params = mi.traverse(self.dynamic) if self.dynamic is not None else None
        self.dynamic_triangles = sum(len(part.faces) for _, _, _, part in self._moving) + (
            len(assembler.body_model.faces) if self.has_body else 0)

    def set_frame(self, t, body_vertices=None):
        """Move the dynamic scene to frame t (body_vertices: pass them when already evaluated)."""
        if self.dynamic is None:
            return
        transforms = {}  # per instance, not per part: an articulated object has many parts
        for key, inst, p, part in self._moving:
            if inst.id not in transforms:
                transforms[inst.id] = inst.part_transforms(t)
            set_mesh_vertices(self.mi, self.dynamic_params, key,
                              transform_points(transforms[inst.id][p], part.vertices))
        if self.has_body:
            vertices = self.assembler.body(t).vertices if body_vertices is None else body_vertices
            set_mesh_vertices(self.mi, self.dynamic_params, "human", vertices)
        self.dynamic_params.update()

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
