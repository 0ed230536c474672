"""The path-tracing scene of a sequence: built once with `mi.load_dict`, then updated per frame.

Up to STATIC_FLAT_MAX_TRIANGLES of static geometry the scene is flat: plain meshes, moving ones
rewritten per frame (instancing would put a nested call on every ray's path for little saving,
since the flat top level is rebuilt on any update). Above it, the static geometry is one
shapegroup and each rigid object or articulated link a shapegroup moved by its instance
transform; only the body's vertices are rewritten. Mitsuba 3.9.1 re-commits every BVH of the
scene on an update (a group's at Embree's medium quality, the top level's at high quality; costs
in bench/RESULTS.md), so this scene is updated only when RGB (or albedo) is rendered; ground
truth uses scenes.engines.ray_scenes, which never rebuilds the static geometry. Reloading per
frame instead leaks memory (Mitsuba issue 1890).
"""
import functools

import numpy as np

from scenes.conventions import OPENCV_TO_MITSUBA_CAMERA, transform_points
from scenes.errors import InputError
from scenes.engines.mitsuba_runtime import (DEFAULT_VARIANT, concatenate_meshes, init_mitsuba, make_mesh, mitsuba_uv,
                                            scalar_transform, set_mesh_vertices, transform_param)

from . import lens_sensor
from .lights import emitter_dicts
from .materials import bsdf_for, character_bsdf, material_key, textured_body_bsdf, tinted_colors

SENSOR_KEY = "sensor"
STATIC_GROUP = "static_group"
# Static geometry stays plain top-level meshes up to this size: their rebuild on each RGB frame
# costs less than routing every static hit through an instance, whose nested call also grows the
# traced kernel (at few samples tracing dominates). Above it, one shapegroup. The measurements
# behind the threshold: bench/RESULTS.md (scene_scaling, the kitchen's flat and instanced RGB).
STATIC_FLAT_MAX_TRIANGLES = 600_000


def perspective_represents(camera):
    """Whether Mitsuba's perspective sensor can take this camera's K: square pixels, no skew
    (else the lens sensor renders it: render/pathtrace/lens_sensor.py)."""
    K = camera.K
    return abs(K[0, 0] - K[1, 1]) <= 1e-6 * abs(K[0, 0]) and abs(K[0, 1]) <= 1e-9 * abs(K[0, 0])


def check_sensor_camera(camera):
    """What the perspective sensor can represent: square pixels (fx == fy), no skew."""
    K = camera.K
    if abs(K[0, 0] - K[1, 1]) > 1e-6 * abs(K[0, 0]):
        raise InputError(f"RGB needs square pixels (fx == fy), got fx={K[0, 0]:g}, fy={K[1, 1]:g}",
                         field="K")
    if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]):
        raise InputError("RGB needs a K without skew (K[0][1] == 0)", field="K")


def sensor_parameters(camera):
    """OpenCV K (pixel centres at integers) -> Mitsuba's x_fov (degrees) and principal-point
    offsets (fractions of the film size from its centre; Mitsuba's pixel i spans [i, i+1), and
    its offsets point the other way from OpenCV's in both axes, measured in tests/test_render)."""
    K, w, h = camera.K, camera.width, camera.height
    fov_x = float(np.degrees(2 * np.arctan(w / (2 * K[0, 0]))))
    offset_x = -float((K[0, 2] + 0.5 - w / 2) / w)
    offset_y = -float((K[1, 2] + 0.5 - h / 2) / h)
    return fov_x, offset_x, offset_y


PEOPLE_GROUP = "people"
PEOPLE_IN_GROUP = False  # see MitsubaScene._body_shape


def _person_key(k):
    """The path-tracing scene's key of person k's mesh ("human" for the first, as with one person)."""
    return "human" if k == 0 else f"human{k}"


def _sensor_key(view, sampler="multijitter"):
    key = SENSOR_KEY if view == 0 else f"view{view}"  # not "sensor_1": Mitsuba 3.9 names that one "sensor" too
    return key if sampler == "multijitter" else f"{key}_{sampler}"


@functools.lru_cache(maxsize=None)
def stratifies_exactly(mi, spp):
    """Whether Mitsuba's multijitter sampler takes `spp` as it is. It rounds the others up to a
    grid it can stratify (32 -> 35, 128 -> 132, 512 -> 528); those render with the independent
    sampler instead, so that a frame gets exactly the samples asked for."""
    logger = mi.logger()
    level = logger.log_level()
    logger.set_log_level(mi.LogLevel.Error)  # the probe's rounding warning is expected
    try:
        probe = _multijitter_probe(mi)
        probe.set_sample_count(int(spp))
        return probe.sample_count() == int(spp)
    finally:
        logger.set_log_level(level)


@functools.lru_cache(maxsize=None)
def _multijitter_probe(mi):
    return mi.load_dict({"type": "multijitter", "sample_count": 1})  # one, reused (load_dict in a loop leaks)


def merged_parts(instances):
    """[(key, instance, members, uv wanted, material key)], members: (instance, part index)
    pairs. Parts of one instance are merged when they share a material and a transform at every
    frame (a PartNet cabinet's 97 OBJ parts sit on 3 links); static parts of all instances are
    merged by material, so one group's members come from several instances (`instance` is the
    first's). The path tracer dispatches over shapes and BSDFs, so a hundred parts made a
    30,000-op kernel (30 s per 160x120 frame)."""
    groups, order = {}, []
    for inst in instances:
        if inst.emission is not None:
            for p, part in enumerate(inst.parts):
                order.append((f"i{inst.id}_p{p}", inst, [(inst, p)], False,
                              material_key(part.material, inst.class_name, False)))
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
                groups[group][2].append((inst, p))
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

    def __init__(self, assembler, variant=DEFAULT_VARIANT, width=640, height=480,
                 max_depth=8, threads=None, rfilter="box", camera=None, instanced=None):
        """Samples per pixel are given per render call (render_rgb, Denoiser.render). camera:
        the first frame's camera, or one per view (its principal point is fixed here)."""
        self.mi = mi = init_mitsuba(variant, threads)
        self.assembler = assembler
        self.sequence = assembler.sequence
        self.width, self.height = width, height
        self.rfilter = rfilter
        self.max_depth = int(max_depth)
        self._moving = []     # (key, instance, part index whose transform the merged group follows)
        self._rewritten = []  # (key, instance, part index, part-space vertices): flat moving meshes
        self._bsdfs = {}      # material key -> one loaded BSDF, shared
        static_triangles = sum(len(p.faces) for i in assembler.instances if not i.dynamic for p in i.parts)
        self.static_instanced = static_triangles > STATIC_FLAT_MAX_TRIANGLES if instanced is None else bool(instanced)
        frame0 = assembler.frame(0)
        scene_dict = {"type": "scene", **self._object_shapes(frame0), **self._body_shape(frame0),
                      **emitter_dicts(mi, self.sequence),
                      "integrator": {"type": "path", "max_depth": self.max_depth}}
        # One sensor per view (multi-view: every view renders from this one scene and update).
        view_cameras = list(camera) if isinstance(camera, (list, tuple)) else [camera]
        # OpenCV distortion, a thin lens, fx != fy or skew: the Python sensor
        # (render/pathtrace/lens_sensor.py); otherwise Mitsuba's perspective sensor, as before those existed
        self.lens = any(c is not None and (c.distortion is not None or c.lens is not None or not perspective_represents(c))
                        for c in view_cameras)
        scene_dict.update(self._sensor_dicts(view_cameras))
        self.scene = mi.load_dict(scene_dict)
        self.params = mi.traverse(self.scene)
        self._sensors = {s.id(): s for s in self.scene.sensors()}

    def _bsdf(self, material, class_name, uv_wanted, key):
        if key not in self._bsdfs:
            self._bsdfs[key] = self.mi.load_dict(bsdf_for(self.mi, material, class_name, uv_wanted))
        return self._bsdfs[key]

    def _object_shapes(self, frame0):
        """{key: shape} of every instance's merged parts (merged_parts), laid out flat or
        instanced (the module docstring): area lights, moving parts, static geometry."""
        mi = self.mi
        shapes, static_group = {}, {"type": "shapegroup"}
        for key, inst, members, uv_wanted, mat_key in merged_parts(self.assembler.instances):
            p0 = members[0][1]  # the part whose transform a moving group follows
            transform = frame0.part_transforms[inst.id][p0]
            parts = [member.parts[p] for member, p in members]
            bsdf = self._bsdf(parts[0].material, inst.class_name, uv_wanted, mat_key)
            props = mi.Properties()
            props["bsdf"] = bsdf
            if inst.emission is not None:
                shapes[key] = self._area_light(parts[0], transform, bsdf, inst.emission)
            elif inst.dynamic and not self.static_instanced:
                # With flat static meshes every update rebuilds the top level anyway: moving parts
                # as plain meshes too (world vertices rewritten), no instance on any ray's path.
                vertices, faces, uv = _concatenate(parts, None, uv_wanted)
                shapes[key] = make_mesh(mi, key, transform_points(transform, vertices), faces, uv=uv, props=props)
                self._rewritten.append((key, inst, p0, vertices))
            elif inst.dynamic:  # parts of one link move together: one mesh in that link's frame
                vertices, faces, uv = _concatenate(parts, None, uv_wanted)
                shapes[f"{key}_group"] = {"type": "shapegroup", key: make_mesh(mi, key, vertices, faces, uv=uv,
                                                                               props=props)}
                shapes[f"{key}_inst"] = {"type": "instance", "to_world": scalar_transform(mi, transform),
                                         "shapegroup": {"type": "ref", "id": f"{key}_group"}}
                self._moving.append((key, inst, p0))
            else:
                world = [frame0.part_transforms[member.id][p] for member, p in members]
                vertices, faces, uv = _concatenate(parts, world, uv_wanted)
                (static_group if self.static_instanced else shapes)[key] = make_mesh(
                    mi, key, vertices, faces, uv=uv, props=props)
        if len(static_group) > 1:
            shapes[STATIC_GROUP] = static_group
            shapes["static"] = {"type": "instance", "shapegroup": {"type": "ref", "id": STATIC_GROUP}}
        return shapes

    def _area_light(self, part, transform, bsdf, emission):
        """Mitsuba's rectangle over the same quad the ground truth casts against (centred,
        facing -z): its analytic sampling beats a 2-triangle mesh (bench/RESULTS.md)."""
        T = self.mi.ScalarTransform4f
        v = part.vertices
        to_world = T(np.asarray(transform, np.float64).tolist()) @ T().rotate([1, 0, 0], 180.0) @ \
            T().scale([float(np.ptp(v[:, 0])) / 2, float(np.ptp(v[:, 1])) / 2, 1.0])
        return {"type": "rectangle", "to_world": to_world, "bsdf": bsdf,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": list(emission)}}}

    def _body_shape(self, frame0):
        """The people's meshes with their BSDFs: per person its body ("human": textured, one
        render vertex per seam side) or one mesh per character material; {} without people.
        With PEOPLE_IN_GROUP they sit in one shapegroup under one instance: Mitsuba 3.9.1's CPU
        update rebuilds a changed flat mesh with the top level (~2.4x the cost of a group's
        rebuild), but its JIT build traces instances slower, which costs more than it saves at
        any spp a render uses (bench `people`, bench/RESULTS.md #43): off."""
        shapes = {}
        crowd = self.assembler.human_surface
        self._people_shapes = []  # per person: (parameter key, render vertex -> surface vertex or None) of each mesh
        for k, person in enumerate(self.assembler.people):
            rows = crowd.person_vertices[k]
            vertices, normals = frame0.surface.vertices[rows], frame0.surface.normals[rows]
            made = self._character_shapes(person, k, vertices, normals) if person.character is not None else \
                self._person_body(person, k, vertices, normals)
            prefix = f"{PEOPLE_GROUP}." if PEOPLE_IN_GROUP else ""
            self._people_shapes.append([(prefix + key, index) for key, (_, index) in made.items()])
            shapes.update({key: shape for key, (shape, _) in made.items()})
        if PEOPLE_IN_GROUP and shapes:
            return {PEOPLE_GROUP: {"type": "shapegroup", **shapes},
                    f"{PEOPLE_GROUP}_inst": {"type": "instance", "shapegroup": {"type": "ref", "id": PEOPLE_GROUP}}}
        return shapes

    def _person_body(self, person, k, vertices, normals):
        mi, model = self.mi, person.body_model
        key = _person_key(k)
        props = mi.Properties()
        appearance = person.human.appearance
        if appearance.get("texture") is not None:
            bsdf, index, faces, uv = textured_body_bsdf(mi, model, appearance)
            props["bsdf"] = mi.load_dict(bsdf)
            return {key: (make_mesh(mi, key, vertices[index], faces, normals=normals[index], uv=uv, props=props), index)}
        props["bsdf"] = mi.load_dict(bsdf_for(mi, None, "human", False))
        return {key: (make_mesh(mi, key, vertices, model.faces, normals=normals, props=props), None)}

    def _character_shapes(self, person, k, vertices, normals):
        """{"human_<m>": mesh} per character mesh, each with its own material (base colour
        texture on the file's UVs, v down as Mitsuba's), from the surface the ground truth uses."""
        mi, shapes = self.mi, {}
        surface = person.surface_model
        tint = person.human.character.get("tint")  # variation.characters' clothing jitter
        for m, (mesh, rows, _) in enumerate(surface.pieces):
            key = f"{_person_key(k)}_{m}"
            props = mi.Properties()
            colors = None if mesh.colors is None else mesh.colors * np.asarray(mesh.material.base_color[:3])
            if colors is not None and tint is not None:
                colors = tinted_colors(colors, tint)
            opaque = (surface.opaque or {}).get(m)
            props["bsdf"] = mi.load_dict(character_bsdf(mi, mesh.material, mesh.uv is not None, colors is not None,
                                                        tint, opaque))
            shape = make_mesh(mi, key, vertices[rows], mesh.faces, normals=normals[rows], uv=mesh.uv, props=props)
            if colors is not None:
                shape.add_attribute("vertex_color", 3, np.ascontiguousarray(colors, np.float32).ravel())
            shapes[key] = (shape, np.arange(rows.start, rows.stop))
        return shapes

    def _sensor_dicts(self, view_cameras):
        """Two sensors per view: stratified in pixel position (multijitter: at 8 spp it halves
        the independent sampler's raw error for the same cost, and keeps emitter and object
        edges clean), and an independent-sampler twin for the counts multijitter would round.
        Loaded one by one: load_dict instantiates equal dicts once, so two views with equal
        intrinsics would share one sensor. Lens sensors are placed per frame (_set_sensor)."""
        mi = self.mi
        if self.lens:
            lens_sensor.register(mi)
            self._lens_to_world = {}
        sensors = {}
        self._principal, self._intrinsics = [], []
        for view, cam in enumerate(view_cameras):
            if self.lens:
                optics, principal = {"type": lens_sensor.SENSOR_TYPE}, None
            else:
                fov_x, off_x, off_y = (60.0, 0.0, 0.0) if cam is None else sensor_parameters(cam)
                optics = {"type": "perspective", "fov_axis": "x", "fov": fov_x, "near_clip": 0.01, "far_clip": 1000.0,
                          "principal_point_offset_x": off_x, "principal_point_offset_y": off_y,
                          "to_world": mi.ScalarTransform4f()}
                principal = (off_x, off_y)
            for sampler in ("multijitter", "independent"):
                sensor = mi.load_dict({
                    **optics,
                    "film": {"type": "hdrfilm", "width": self.width, "height": self.height, "pixel_format": "rgb",
                             "rfilter": {"type": self.rfilter}},
                    "sampler": {"type": sampler, "sample_count": 1},
                })
                sensor.set_id(_sensor_key(view, sampler))
                sensors[_sensor_key(view, sampler)] = sensor
            self._principal.append(principal)
            self._intrinsics.append(None)
        return sensors

    def set_frame(self, frame_state, camera):
        """Stage what moves at this frame (and the camera, or one camera per view); one
        params.update()."""
        mi = self.mi
        for key, inst, p in self._moving:
            self.params[f"{key}_inst.to_world"] = transform_param(mi, frame_state.part_transforms[inst.id][p])
        for key, inst, p, vertices in self._rewritten:
            set_mesh_vertices(mi, self.params, key, transform_points(frame_state.part_transforms[inst.id][p], vertices))
        if frame_state.surface is not None:
            crowd = self.assembler.human_surface
            for k, meshes in enumerate(self._people_shapes):
                rows = crowd.person_vertices[k]
                vertices, normals = frame_state.surface.vertices[rows], frame_state.surface.normals[rows]
                for key, index in meshes:
                    if index is None:
                        set_mesh_vertices(mi, self.params, key, vertices, normals)
                    else:
                        set_mesh_vertices(mi, self.params, key, vertices[index], normals[index])
        for view, cam in enumerate(camera if isinstance(camera, (list, tuple)) else [camera]):
            self._set_sensor(cam, view)
        self.params.update()

    def _set_sensor(self, camera, view=0):
        if (camera.width, camera.height) != (self.width, self.height):
            raise InputError(f"camera is {camera.width}x{camera.height} but the film is {self.width}x{self.height}",
                             field="width")
        sensor = _sensor_key(view)
        if self.lens:  # any K, principal point and focus per frame; the distortion model per sequence
            self._lens_to_world[view] = camera.camera_to_world @ OPENCV_TO_MITSUBA_CAMERA
            lens = camera.lens
            for twin in (sensor, _sensor_key(view, "independent")):
                self._sensors[twin].set_camera(camera.K, camera.camera_to_world, camera.distortion,
                                               0.0 if lens is None else lens.aperture_radius,
                                               1.0 if lens is None else lens.focus_distance)
            return
        key = (camera.K.tobytes(), camera.width, camera.height)
        if key != self._intrinsics[view]:
            # The principal point is fixed when the scene is built; fov can change per frame.
            fov_x, off_x, off_y = sensor_parameters(camera)
            if max(abs(off_x - self._principal[view][0]), abs(off_y - self._principal[view][1])) > 1e-9:
                raise InputError("the principal point must be the same for every frame", field="K")
            check_sensor_camera(camera)  # this view's first camera had square pixels: every frame's must
            for twin in (sensor, _sensor_key(view, "independent")):
                self.params[f"{twin}.x_fov"] = fov_x
            self._intrinsics[view] = key
        to_world = transform_param(self.mi, camera.camera_to_world @ OPENCV_TO_MITSUBA_CAMERA)
        for twin in (sensor, _sensor_key(view, "independent")):
            self.params[f"{twin}.to_world"] = to_world

    def world_to_sensor(self, view=0):
        """Mitsuba's world -> camera transform of a view (OptiX's denoiser wants camera-space
        normals); a lens sensor keeps its pose itself, not in a to_world parameter."""
        if self.lens:
            return self.mi.Transform4f(np.linalg.inv(self._lens_to_world[view]).tolist())
        return self.sensor_of(view).world_transform().inverse()

    def sensor_of(self, view, spp=None):
        """The view's sensor for rendering `spp` samples: stratified wherever that count can be."""
        exact = spp is None or stratifies_exactly(self.mi, spp)
        return self._sensors[_sensor_key(view, "multijitter" if exact else "independent")]

    @property
    def sensor(self):
        return self.sensor_of(0)
