"""The path-tracing scene of a sequence: built once with `mi.load_dict`, then updated per frame.

Up to STATIC_FLAT_MAX_TRIANGLES of static geometry the scene is flat: plain meshes, moving ones
rewritten per frame (the old way; instancing would put a nested call on every ray's path for no
saving, since the flat top level is rebuilt on any update). Above it, the static geometry is one
shapegroup and each rigid object or articulated link a shapegroup moved by its instance
transform; only the body's vertices are rewritten. Mitsuba 3.9.1 re-commits every BVH of the scene on
an update (a group's at Embree's medium quality, ~0.2 µs per triangle; the top level's at high
quality, ~0.8 µs), so this scene is updated only when RGB (or albedo) is rendered; ground truth
uses scenes.engines.ray_scenes, which never rebuilds the static geometry. Reloading per frame instead leaks memory (Mitsuba issue 1890).
"""
import numpy as np

from scenes.conventions import OPENCV_TO_MITSUBA_CAMERA, transform_points
from scenes.errors import InputError
from scenes.engines.mitsuba_runtime import (concatenate_meshes, init_mitsuba, make_mesh, mitsuba_uv,
                                            scalar_transform, set_mesh_vertices, transform_param)

from .materials import bsdf_for, material_key

SENSOR_KEY = "sensor"
STATIC_GROUP = "static_group"
# Static geometry stays plain top-level meshes up to this size: their rebuild on each RGB frame
# (Embree high quality, ~0.8 us per triangle: < 0.5 s) costs less than routing every static hit
# through an instance (the demo's 64-spp frame: +17 % render time). Above it, one shapegroup
# (rebuilt at ~0.2 us per triangle).
STATIC_FLAT_MAX_TRIANGLES = 600_000


def check_sensor_camera(camera):
    """What the perspective sensor can represent: square pixels (fx == fy), no skew."""
    K = camera.K
    if abs(K[0, 0] - K[1, 1]) > 1e-6 * abs(K[0, 0]):
        raise InputError(f"RGB needs square pixels (fx == fy), got fx={K[0, 0]:g}, fy={K[1, 1]:g}",
                         field="K")
    if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]):
        raise InputError("RGB needs a K without skew (K[0][1] == 0)", file=where, field="K")


def sensor_parameters(camera):
    """OpenCV K (pixel centres at integers) -> Mitsuba's x_fov (degrees) and principal-point
    offsets (fractions of the film size from its centre; Mitsuba's pixel i spans [i, i+1), and
    its offsets point the other way from OpenCV's in both axes, measured in tests/test_render)."""
    K, w, h = camera.K, camera.width, camera.height
    fov_x = float(np.degrees(2 * np.arctan(w / (2 * K[0, 0]))))
    offset_x = -float((K[0, 2] + 0.5 - w / 2) / w)
    offset_y = -float((K[1, 2] + 0.5 - h / 2) / h)
    return fov_x, offset_x, offset_y


def _merged_parts(instances):
    """[(key, instance, part indices, uv wanted, material key)]: parts of one instance merged
    when they share a material and a transform at every frame (a PartNet cabinet's 97 OBJ parts
    sit on 3 links), static parts of all instances merged by material. The path tracer dispatches
    over shapes and BSDFs, so a hundred parts made a 30,000-op kernel (30 s per 160x120 frame)."""
    groups, order = {}, []
    for inst in instances:
        if inst.emission is not None:
            for p, part in enumerate(inst.parts):
                order.append((f"i{inst.id}_p{p}", inst, [p], False, material_key(part.material, inst.class_name, False)))
            continue
        for motion, members in enumerate(inst.motion_groups()):
            for p in members:
                part = inst.parts[p]
                uv = part.uv is not None and part.material.texture is not None
                mat = material_key(part.material, inst.class_name, uv)
                group = ("moving", inst.id, motion, mat) if inst.dynamic else ("static", mat)
                if group not in groups:
                    groups[group] = (f"i{inst.id}_p{p}", inst, [], uv, mat)
                    order.append(groups[group])
                groups[group][2].append(p)
    return order


def _concatenate(parts, world=None, uv_wanted=False):
    """One mesh of several parts (world: per-part transforms to apply, None for part space)."""
    vertices, faces, _ = concatenate_meshes([
        (part.vertices if world is None else transform_points(world[i], part.vertices), part.faces)
        for i, part in enumerate(parts)])
    uv = np.concatenate([mitsuba_uv(part) for part in parts]) if uv_wanted else None
    return vertices, faces, uv


class MitsubaScene:
    """Materials, emitters, sensor and integrator of a sequence in one mi.Scene (RGB only)."""

    def __init__(self, assembler, variant="llvm_ad_rgb", width=640, height=480, spp=16,
                 max_depth=8, threads=None, rfilter="gaussian", camera=None):
        self.mi = mi = init_mitsuba(variant, threads)
        self.assembler = assembler
        self.sequence = assembler.sequence
        self.width, self.height = width, height
        scene_dict = {"type": "scene"}
        static_group = {"type": "shapegroup"}
        self._moving = []     # (key, instance, part index whose transform the merged group follows)
        self._rewritten = []  # (key, instance, part index, part-space vertices): flat moving meshes
        frame0 = assembler.frame(0)
        bsdfs = {}  # material key -> one loaded BSDF, shared
        static_triangles = sum(len(p.faces) for i in assembler.instances if not i.dynamic for p in i.parts)
        self.static_instanced = static_triangles > STATIC_FLAT_MAX_TRIANGLES
        static_target = static_group if self.static_instanced else scene_dict
        for key, inst, members, uv_wanted, mat_key in _merged_parts(assembler.instances):
            p0 = members[0]
            mats = frame0.part_transforms[inst.id]
            parts = [inst.parts[p] for p in members]
            if mat_key not in bsdfs:
                bsdfs[mat_key] = mi.load_dict(bsdf_for(mi, parts[0].material, inst.class_name, uv_wanted))
            props = mi.Properties()
            props["bsdf"] = bsdfs[mat_key]
            if inst.emission is not None:
                # Mitsuba's rectangle over the same quad the ground truth casts against (centred,
                # facing -z): its analytic sampling measured 5 % faster than a 2-triangle mesh.
                v = parts[0].vertices
                T = mi.ScalarTransform4f
                to_world = T(np.asarray(mats[p0], np.float64).tolist()) @ T().rotate([1, 0, 0], 180.0) @ \
                    T().scale([float(np.ptp(v[:, 0])) / 2, float(np.ptp(v[:, 1])) / 2, 1.0])
                scene_dict[key] = {"type": "rectangle", "to_world": to_world, "bsdf": bsdfs[mat_key],
                                   "emitter": {"type": "area", "radiance": {"type": "rgb", "value": list(inst.emission)}}}
            elif inst.dynamic and not self.static_instanced:
                # With flat static meshes every update rebuilds the top level anyway: moving parts
                # as plain meshes too (world vertices rewritten), no instance on any ray's path.
                vertices, faces, uv = _concatenate(parts, None, uv_wanted)
                scene_dict[key] = make_mesh(mi, key, transform_points(mats[p0], vertices), faces, uv=uv, props=props)
                self._rewritten.append((key, inst, p0, vertices))
            elif inst.dynamic:  # parts of one link move together: one mesh in that link's frame
                vertices, faces, uv = _concatenate(parts, None, uv_wanted)
                scene_dict[f"{key}_group"] = {"type": "shapegroup", key: make_mesh(
                    mi, key, vertices, faces, uv=uv, props=props)}
                scene_dict[f"{key}_inst"] = {"type": "instance", "to_world": scalar_transform(mi, mats[p0]),
                                             "shapegroup": {"type": "ref", "id": f"{key}_group"}}
                self._moving.append((key, inst, p0))
            else:
                vertices, faces, uv = _concatenate(parts, [mats[p] for p in members], uv_wanted)
                static_target[key] = make_mesh(mi, key, vertices, faces, uv=uv, props=props)
        if len(static_group) > 1:
            scene_dict[STATIC_GROUP] = static_group
            scene_dict["static"] = {"type": "instance", "shapegroup": {"type": "ref", "id": STATIC_GROUP}}
        self.body_model = assembler.body_model
        if self.body_model is not None:
            body = frame0.body
            props = mi.Properties()
            props["bsdf"] = mi.load_dict(bsdf_for(mi, None, "human", False))
            scene_dict["human"] = make_mesh(mi, "human", body.vertices, self.body_model.faces,
                                            normals=body.normals, props=props)
        scene_dict.update(self._emitters())
        scene_dict["integrator"] = {"type": "path", "max_depth": int(max_depth)}
        fov_x, off_x, off_y = (60.0, 0.0, 0.0) if camera is None else sensor_parameters(camera)
        scene_dict[SENSOR_KEY] = {
            "type": "perspective", "fov_axis": "x", "fov": fov_x, "near_clip": 0.01, "far_clip": 1000.0,
            "principal_point_offset_x": off_x, "principal_point_offset_y": off_y,
            "to_world": mi.ScalarTransform4f(),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": rfilter}},
            "sampler": {"type": "independent", "sample_count": int(spp)},
        }
        self._principal = (off_x, off_y)
        self._intrinsics = None
        self.scene = mi.load_dict(scene_dict)
        self.params = mi.traverse(self.scene)

    def _emitters(self):
        """Non-geometric lights (area lights are instances of class `light`; the manifest loader
        has checked centres and environment-map files)."""
        lights = self.sequence.manifest.lights
        if not lights:
            return {"ambient": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
        out = {}
        for i, light in enumerate(lights):
            radiance = light.radiance if isinstance(light.radiance, (int, float)) else list(light.radiance)
            if light.type == "constant":
                out[f"light_{i}"] = {"type": "constant", "radiance": {"type": "rgb", "value": radiance}}
            elif light.type == "point":
                intensity = light.intensity if isinstance(light.intensity, (int, float)) else list(light.intensity)
                out[f"light_{i}"] = {"type": "point", "position": list(light.center),
                                     "intensity": {"type": "rgb", "value": intensity}}
            elif light.type == "envmap":
                out[f"light_{i}"] = {"type": "envmap", "filename": str(self.sequence.path.parent / light.filename),
                                     "scale": float(radiance if isinstance(radiance, (int, float)) else 1.0)}
        return out

    def set_frame(self, frame_state, camera):
        """Stage what moves at this frame (and the camera); one params.update()."""
        mi = self.mi
        for key, inst, p in self._moving:
            self.params[f"{key}_inst.to_world"] = transform_param(mi, frame_state.part_transforms[inst.id][p])
        for key, inst, p, vertices in self._rewritten:
            set_mesh_vertices(mi, self.params, key, transform_points(frame_state.part_transforms[inst.id][p], vertices))
        if frame_state.body is not None:
            set_mesh_vertices(mi, self.params, "human", frame_state.body.vertices, frame_state.body.normals)
        self._set_sensor(camera)
        self.params.update()

    def _set_sensor(self, camera):
        if (camera.width, camera.height) != (self.width, self.height):
            raise InputError(f"camera is {camera.width}x{camera.height} but the film is {self.width}x{self.height}",
                             field="width")
        key = (camera.K.tobytes(), camera.width, camera.height)
        if key != self._intrinsics:
            # The principal point is fixed when the scene is built; fov can change per frame.
            fov_x, off_x, off_y = sensor_parameters(camera)
            if max(abs(off_x - self._principal[0]), abs(off_y - self._principal[1])) > 1e-9:
                raise InputError("the principal point must be the same for every frame", field="K")
            check_sensor_camera(camera)
            self.params[f"{SENSOR_KEY}.x_fov"] = fov_x
            self._intrinsics = key
        to_world = camera.camera_to_world @ OPENCV_TO_MITSUBA_CAMERA
        self.params[f"{SENSOR_KEY}.to_world"] = transform_param(self.mi, to_world)

    @property
    def sensor(self):
        return self.scene.sensors()[0]
