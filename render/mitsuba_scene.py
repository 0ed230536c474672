"""The Mitsuba scene of a sequence: built once with `mi.load_dict`, then updated per frame.

Only what moves is written per frame (body vertices, moving objects' vertices, the sensor) via
`mi.traverse` + `params.update()`: reloading a scene per frame leaks memory (Mitsuba issue 1890)
and costs seconds. Every vertex write rebuilds the whole BVH (~0.8 µs per scene triangle).
"""
import numpy as np

from scenes.conventions import OPENCV_TO_MITSUBA_CAMERA, transform_points
from scenes.mitsuba_runtime import init_mitsuba, make_mesh, set_mesh_vertices

from .materials import bsdf_for

SENSOR_KEY = "sensor"


def _shape_key(inst_id, part_index):
    return f"i{inst_id}_p{part_index}"


class MitsubaScene:
    """Geometry (+ materials and emitters unless geometry_only) of a sequence in one mi.Scene.

    shape_instance_ids[k] / shape_semantic_ids[k]: the ids of scene.shapes()[k] (0 for emitters).
    """

    def __init__(self, assembler, variant="llvm_ad_rgb", width=640, height=480, spp=16,
                 max_depth=8, geometry_only=False, threads=None, rfilter="gaussian"):
        self.mi = mi = init_mitsuba(variant, threads)
        self.assembler = assembler
        self.sequence = assembler.sequence
        self.width, self.height = width, height
        self.geometry_only = geometry_only
        scene_dict = {"type": "scene"}
        self._moving = []  # (key, instance, part_index, part)
        self._owner = {}   # shape key -> (instance id, class id)
        frame0 = assembler.frame(0)
        for inst in assembler.instances:
            mats = frame0.part_transforms[inst.id]
            for p, part in enumerate(inst.parts):
                key = _shape_key(inst.id, p)
                props = mi.Properties()
                if not geometry_only:
                    props["bsdf"] = mi.load_dict(bsdf_for(mi, part.material, inst.class_name, part.uv is not None))
                uv = None if part.uv is None else np.stack([part.uv[:, 0], 1.0 - part.uv[:, 1]], 1)
                scene_dict[key] = make_mesh(mi, key, transform_points(mats[p], part.vertices), part.faces,
                                            uv=uv, props=props)
                self._owner[key] = (inst.id, inst.class_id)
                if inst.dynamic:
                    self._moving.append((key, inst, p, part))
        self.body_model = assembler.body_model
        if self.body_model is not None:
            human = self.sequence.human
            props = mi.Properties()
            if not geometry_only:
                props["bsdf"] = mi.load_dict(bsdf_for(mi, None, "human", False))
            body = frame0.body
            scene_dict["human"] = make_mesh(mi, "human", body.vertices, self.body_model.faces,
                                            normals=body.normals, props=props)
            from scenes.classes import class_id
            self._owner["human"] = (human.id, class_id("human"))
        if not geometry_only:
            scene_dict.update(self._emitters(mi))
            scene_dict["integrator"] = {"type": "path", "max_depth": int(max_depth)}
            scene_dict[SENSOR_KEY] = {
                "type": "perspective", "fov_axis": "x", "fov": 60.0, "near_clip": 0.01, "far_clip": 1000.0,
                "to_world": mi.ScalarTransform4f(),
                "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                         "rfilter": {"type": rfilter}},
                "sampler": {"type": "independent", "sample_count": int(spp)},
            }
        self.scene = mi.load_dict(scene_dict)
        self.params = mi.traverse(self.scene)
        shapes = self.scene.shapes()
        self.shape_keys = [s.id() for s in shapes]
        self.shape_instance_ids = np.array([self._owner.get(k, (0, 0))[0] for k in self.shape_keys], np.uint32)
        self.shape_semantic_ids = np.array([self._owner.get(k, (0, 0))[1] for k in self.shape_keys], np.uint32)
        self.human_shape_index = self.shape_keys.index("human") if "human" in self.shape_keys else -1
        # Id tables indexed by shape index + 1 (entry 0: misses), for gathers inside the kernel.
        if "scalar" not in mi.variant():
            self.instance_table = mi.UInt32(np.concatenate([[0], self.shape_instance_ids]).astype(np.uint32))
            self.semantic_table = mi.UInt32(np.concatenate([[0], self.shape_semantic_ids]).astype(np.uint32))
        self._shape_ptrs = [mi.ShapePtr(s) for s in shapes]
        self.current_frame = 0

    def _emitters(self, mi):
        lights = self.sequence.manifest.lights
        out = {}
        if not lights:
            return {"ambient": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
        T = mi.ScalarTransform4f
        for i, light in enumerate(lights):
            radiance = light.radiance if isinstance(light.radiance, (int, float)) else list(light.radiance)
            if light.type == "area":
                w, d = light.size or (1.0, 1.0)
                to_world = (T().translate(list(light.center)) @ T().rotate([1, 0, 0], 180.0)
                            @ T().scale([w / 2, d / 2, 1.0]))
                out[f"light_{i}"] = {"type": "rectangle", "to_world": to_world,
                                     "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance}}}
            elif light.type == "constant":
                out[f"light_{i}"] = {"type": "constant", "radiance": {"type": "rgb", "value": radiance}}
            elif light.type == "point":
                intensity = light.intensity if isinstance(light.intensity, (int, float)) else list(light.intensity)
                out[f"light_{i}"] = {"type": "point", "position": list(light.center),
                                     "intensity": {"type": "rgb", "value": intensity}}
            elif light.type == "envmap":
                out[f"light_{i}"] = {"type": "envmap", "filename": str(self.sequence.path.parent / light.filename),
                                     "scale": float(radiance if isinstance(radiance, (int, float)) else 1.0)}
        return out

    def set_frame(self, frame_state, camera=None):
        """Write what moves at this frame (and the camera) in one params.update()."""
        mi = self.mi
        for key, inst, p, part in self._moving:
            world = frame_state.part_transforms[inst.id][p]
            set_mesh_vertices(mi, self.params, key, transform_points(world, part.vertices))
        if frame_state.body is not None:
            set_mesh_vertices(mi, self.params, "human", frame_state.body.vertices, frame_state.body.normals)
        if camera is not None and not self.geometry_only:
            self._set_sensor(camera)
        self.params.update()
        self.current_frame = frame_state.frame

    def _set_sensor(self, camera):
        K = camera.K
        if abs(K[0, 0] - K[1, 1]) > 1e-6 * K[0, 0]:
            raise ValueError("the RGB sensor needs square pixels (fx == fy)")
        if abs(K[0, 2] - (self.width - 1) / 2) > 1e-6 or abs(K[1, 2] - (self.height - 1) / 2) > 1e-6:
            raise ValueError("the RGB sensor needs a centred principal point ((W-1)/2, (H-1)/2)")
        fov_x = np.degrees(2 * np.arctan(self.width / (2 * K[0, 0])))
        to_world = camera.camera_to_world @ OPENCV_TO_MITSUBA_CAMERA
        self.params[f"{SENSOR_KEY}.x_fov"] = float(fov_x)
        self.params[f"{SENSOR_KEY}.to_world"] = self.mi.ScalarTransform4f(to_world.tolist()) \
            if "scalar" in self.mi.variant() else self.mi.Transform4f(to_world.tolist())

    def shape_index(self, shape_ptr):
        """Per-ray index into scene.shapes() (-1 for misses), vectorised: one masked select per
        shape, evaluated in a single kernel."""
        mi, dr = self.mi, __import__("drjit")
        index = mi.Int32(-1)
        for k, ptr in enumerate(self._shape_ptrs):
            index = dr.select(shape_ptr == ptr, k, index)
        return index

    @property
    def sensor(self):
        return self.scene.sensors()[0]
