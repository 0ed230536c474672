"""Motion and occlusion ground truth, from the pixel-centre hits the ground truth already casts.

Each hit (leaf, primitive, barycentrics) is carried to the neighbouring frame by its own shape's
motion: static geometry stays, a rigid object or articulated link moves by its part transform,
a body point keeps its triangle and barycentrics on the body of that frame. The carried point is
projected with that frame's camera, so flow agrees with depth, poses and K by construction.
Occlusion at t±1 is a ray cast in the scene *at t±1* from that frame's camera towards the
carried point (scenes.engines.ray_scenes holds the dynamic scenes of t-1, t and t+1, so
rendering in order updates one per frame).

Invalid values are NaN (background, and the missing direction of the first and last frames).
"""
from dataclasses import dataclass

import numpy as np

from camera.lens import drjit_ops
from scenes import exact_math
from scenes.conventions import transform_points
from scenes.engines.mitsuba_runtime import concatenate_meshes, make_mesh

BACKGROUND, VISIBLE, OCCLUDED, OUTSIDE = 0, 1, 2, 3  # flow_*_valid codes ("0: no flow here")
# A carried point counts as occluded when something lies nearer than this along the ray from the
# camera (relative + absolute, metres): float32 hits are good to ~1e-6 relative, and a hand
# resting on an object (B.6 contact: <= 2 cm) must still occlude it.
OCCLUSION_SLACK_REL, OCCLUSION_SLACK_ABS = 2e-4, 1e-4
PEEL_STEP = 1e-4      # metres past a hit before the next amodal layer
MAX_PEEL_LAYERS = 24  # surfaces of dynamic geometry along one ray (body + carried object: < 12)


@dataclass
class Hits:
    """Pixel-centre hits of one frame (flattened, row-major)."""
    valid: np.ndarray   # (N,) bool
    leaf: np.ndarray    # (N,) int32, -1 on misses
    prim: np.ndarray    # (N,) uint32: triangle (within the body for body hits)
    bary: np.ndarray    # (N, 2) Mitsuba's (u, v): point = (1-u-v) p0 + u p1 + v p2
    on_body: np.ndarray  # (N,) bool
    device: dict        # the same, as evaluated Dr.Jit arrays: valid, t, leaf, prim, u, v, d (world dirs)
    body_weights: np.ndarray | None = None  # (B, 3) corner weights of the body hits (on_body order)
    body_corner: np.ndarray | None = None   # (B,) the nearest corner's model vertex


def _leaf_motion(rays, t, t_other):
    """(L, 12) float32 per leaf: the 3x4 of world(t_other) <- world(t); identity for static
    parts and the body (which moves by its vertices)."""
    table = np.tile(np.eye(4)[:3].ravel(), (len(rays.leaf_instance), 1))
    by_id = {inst.id: inst for inst in rays.assembler.instances}
    leaves = np.arange(len(table))
    dynamic = np.flatnonzero((leaves >= rays.static_count) & ~rays.on_body(leaves))
    transforms = {}
    for lf in dynamic:
        inst = by_id[int(rays.leaf_instance[lf])]
        if inst.id not in transforms:  # one FK per instance and frame
            transforms[inst.id] = (inst.part_transforms(t), inst.part_transforms(t_other))
        now, other = transforms[inst.id]
        p = rays.leaf_part[lf]
        table[lf] = exact_math.matmul(other[p], exact_math.inverse_affine(now[p]))[:3].ravel()
    return table.astype(np.float32)


def flow_to(rays, hits: Hits, camera, t, t_other, camera_other, occlusion=True, scene_flow=False):
    """Optical flow of frame t's pixels towards t_other, whose scene the ray scenes must hold
    now (set_frame(t_other)): (H, W, 2) pixels, (H, W) validity codes, and with `scene_flow`
    the (H, W, 3) displacement in metres in the OpenCV camera frame of t. One Dr.Jit kernel:
    carry, project, and the occlusion ray cast at t_other."""
    import drjit as dr

    h, w = camera.height, camera.width
    flow = np.full((h, w, 2), np.nan, np.float32)
    valid = np.zeros((h, w), np.uint32)
    sflow = np.full((h, w, 3), np.nan, np.float32) if scene_flow else None
    if t_other is None:
        return flow, valid, sflow
    assert rays.frame_index in (None, t_other), "flow_to needs the ray scenes at t_other"
    mi = rays.mi
    dev = hits.device
    op = _opaque(mi)
    p, moved = _carried(rays, hits, camera, t, t_other)
    E = camera_other.world_to_camera
    xc = [op(E[r, 0]) * moved[0] + op(E[r, 1]) * moved[1] + op(E[r, 2]) * moved[2] + op(E[r, 3]) for r in range(3)]
    K = camera_other.K
    if camera_other.distortion is None:
        px = (op(K[0, 0]) * xc[0] + op(K[0, 1]) * xc[1]) / xc[2] + op(K[0, 2])
        py = op(K[1, 1]) * xc[1] / xc[2] + op(K[1, 2])
    else:  # into the neighbour's distorted pixels, by the lens model its rays came from
        xd, yd = camera_other.distortion.distort(xc[0] / xc[2], xc[1] / xc[2], drjit_ops())
        px = op(K[0, 0]) * xd + op(K[0, 1]) * yd + op(K[0, 2])
        py = op(K[1, 1]) * yd + op(K[1, 2])
    index = dr.arange(mi.UInt32, h * w)
    x0, y0 = mi.Float(index % w), mi.Float(index // w)
    hit = dev["valid"]
    inside = hit & (xc[2] > 0) & (px >= -0.5) & (px < camera_other.width - 0.5) & \
        (py >= -0.5) & (py < camera_other.height - 0.5)
    outputs = [dr.select(hit, px - x0, dr.nan), dr.select(hit, py - y0, dr.nan)]
    code = dr.select(hit, mi.UInt32(OUTSIDE), mi.UInt32(BACKGROUND))
    if occlusion:
        code = dr.select(inside, dr.select(_blocked(rays, camera_other, moved, inside), mi.UInt32(OCCLUDED),
                                           mi.UInt32(VISIBLE)), code)
        outputs.append(code)
    if scene_flow:
        R = camera.world_to_camera
        delta = [moved[k] - p[k] for k in range(3)]
        outputs += [dr.select(hit, op(R[r, 0]) * delta[0] + op(R[r, 1]) * delta[1] + op(R[r, 2]) * delta[2], dr.nan)
                    for r in range(3)]
    dr.eval(*outputs)
    arrays = [np.asarray(o) for o in outputs]
    flow = np.stack(arrays[:2], -1).reshape(h, w, 2).astype(np.float32)
    if occlusion:
        valid = arrays[2].reshape(h, w).astype(np.uint32)
    if scene_flow:
        sflow = np.stack(arrays[-3:], -1).reshape(h, w, 3).astype(np.float32)
    return flow, valid, sflow


def _opaque(mi):
    """Per-frame values as opaque variables: a literal would change the kernel and recompile it."""
    import drjit as dr

    return lambda x: dr.opaque(mi.Float, float(x))


def _carried(rays, hits, camera, t, t_other):
    """(hit points at t, the same points carried to t_other), world, as Dr.Jit vectors: each by
    its leaf's motion; body points keep their triangle and barycentrics on the body of t_other."""
    import drjit as dr

    mi = rays.mi
    dev = hits.device
    op = _opaque(mi)
    table = dr.copy(mi.Float(_leaf_motion(rays, t, t_other).ravel()))
    leaf = mi.UInt32(dr.maximum(dev["leaf"], 0))
    m = [dr.gather(mi.Float, table, leaf * 12 + k, dev["valid"]) for k in range(12)]
    c = [op(x) for x in camera.center]
    p = [c[k] + dev["d"][k] * dev["t"] for k in range(3)]  # the hit at t, world
    moved = [m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3] for r in range(3)]
    if rays.has_body:
        on_body = dev["valid"] & rays.on_body(dev["leaf"])
        body_vertices = rays.body_buffer()
        corners = [dr.gather(mi.UInt32, rays.body_faces_device, dev["prim"] * 3 + k, on_body) for k in range(3)]
        weights = [1.0 - dev["u"] - dev["v"], dev["u"], dev["v"]]
        for axis in range(3):
            value = sum(weights[k] * dr.gather(mi.Float, body_vertices, corners[k] * 3 + axis, on_body) for k in range(3))
            moved[axis] = dr.select(on_body, value, moved[axis])
    return p, moved


def _blocked(rays, camera_other, moved, inside):
    """Whether something lies nearer than the carried point along the ray from t_other's camera
    (OCCLUSION_SLACK_* short of it), in the scenes at t_other."""
    import drjit as dr

    mi = rays.mi
    co = [_opaque(mi)(x) for x in camera_other.center]
    to = mi.Vector3f(moved[0] - co[0], moved[1] - co[1], moved[2] - co[2])
    length = dr.norm(to)
    ray = mi.Ray3f(mi.Ray3f(mi.Point3f(*co), to / length),
                   dr.maximum(length - (OCCLUSION_SLACK_REL * length + OCCLUSION_SLACK_ABS), 0.0))
    blocked = mi.Bool(False)
    for scene in (rays.static, rays.dynamic):
        if scene is not None:
            blocked |= scene.ray_intersect_preliminary(ray, coherent=True, active=inside).is_valid()
    return blocked


def body_correspondence(rays, hits: Hits, camera):
    """body_vertex (H, W) uint32 (nearest corner's SMPL-X index + 1, 0 elsewhere), body_person
    (H, W) uint32 (the instance id of the person that vertex is of, 0 elsewhere) and body_uv
    (H, W, 2) on that person's model UV layout (NaN off the bodies, on characters, or without
    a layout)."""
    h, w = camera.height, camera.width
    vertex = np.zeros(h * w, np.uint32)
    person_id = np.zeros(h * w, np.uint32)
    uv = np.full((h * w, 2), np.nan, np.float32)
    people, crowd = rays.assembler.people, rays.assembler.human_surface
    if people and hits.body_corner is not None:
        on = np.flatnonzero(hits.on_body)
        which = crowd.vertex_person[hits.body_corner]
        for k, person in enumerate(people):
            mine = which == k
            if not mine.any():
                continue
            pixels, corner = on[mine], hits.body_corner[mine] - crowd.person_vertices[k].start
            surface, model = person.surface_model, person.body_model
            vertex[pixels] = (corner if surface.is_body else surface.smplx_vertex[corner]) + 1
            person_id[pixels] = person.id
            if model.texcoords is not None and surface.is_body:
                faces = hits.prim[pixels] - crowd.person_faces[k].start
                corners = model.texcoords[model.texcoord_faces[faces]]
                uv[pixels] = np.einsum("nk,nkc->nc", hits.body_weights[mine], corners)
    return vertex.reshape(h, w), person_id.reshape(h, w), uv.reshape(h, w, 2)


def amodal_masks(rays, camera, static_requests=None, part_leaves=None):
    """{instance id: (H, W) bool}: each dynamic instance's (and the human's) full silhouette from
    pixel-centre rays that pass through every dynamic surface (layer peeling in the dynamic
    scene), and for `static_requests` ({instance id: mi.Scene of that instance alone}) a cast
    against that instance alone. Uses the ray scenes at their current frame. With
    `part_leaves` (leaf ids), also {leaf: flat pixel indices} of those parts' silhouettes, as
    `masks["parts"]`."""
    import drjit as dr

    mi = rays.mi
    h, w = camera.height, camera.width
    masks = {}
    if rays.dynamic is not None:
        d_cam = rays.camera_directions(camera)
        R = camera.world_to_camera[:3, :3]
        rows = [[dr.opaque(mi.Float, float(x)) for x in row] for row in R]
        d = mi.Vector3f(*(rows[0][k] * d_cam[0] + rows[1][k] * d_cam[1] + rows[2][k] * d_cam[2] for k in range(3)))
        n = h * w
        origin = mi.Point3f(*(dr.opaque(mi.Float, float(c), n) for c in camera.center))
        layers = []  # (pixel indices, instance ids) per layer
        pixels = np.arange(n)
        for _ in range(MAX_PEEL_LAYERS):
            _, valid, t, leaf, _, _, _ = rays.intersect(mi.Ray3f(origin, d), static=False)
            instance, _ = rays.ids(leaf)
            o_next = origin + d * (t + PEEL_STEP)
            dr.eval(valid, instance, o_next, leaf)
            hit = np.asarray(valid)
            if not hit.any():
                break
            layers.append((pixels[hit], np.asarray(instance)[hit], np.asarray(leaf)[hit]))
            # the next layer: only the rays that hit, from just past their hit
            keep = mi.UInt32(np.flatnonzero(hit).astype(np.uint32))
            origin = mi.Point3f(*(dr.gather(mi.Float, c, keep) for c in (o_next.x, o_next.y, o_next.z)))
            d = mi.Vector3f(*(dr.gather(mi.Float, c, keep) for c in (d.x, d.y, d.z)))
            dr.eval(origin, d)
            pixels = pixels[hit]
        flat = {}
        for where, ids, _ in layers:
            for iid in np.unique(ids):
                flat.setdefault(int(iid), np.zeros(n, bool))[where[ids == iid]] = True
        masks = {iid: m.reshape(h, w) for iid, m in flat.items()}
        if part_leaves:
            parts = {}
            for where, _, leaves in layers:
                for lf in np.intersect1d(np.unique(leaves), list(part_leaves)):
                    parts.setdefault(int(lf), []).append(where[leaves == lf])
            masks["parts"] = {lf: np.unique(np.concatenate(v)) for lf, v in parts.items()}
    for iid, scene in (static_requests or {}).items():
        origin, dirs, _ = camera.pixel_rays()
        o = np.broadcast_to(origin, dirs.shape)
        ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.ascontiguousarray(o[:, k], np.float32)) for k in range(3))),
                       mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3))))
        masks[int(iid)] = np.asarray(scene.ray_intersect_preliminary(ray).is_valid()).reshape(h, w)
    return masks


def instance_scene(mi, assembler, instance_id):
    """A scene holding one static instance alone (its amodal mask on request), built once."""
    inst = assembler.instance(instance_id)
    mats = inst.part_transforms(0)
    v, f, _ = concatenate_meshes([(transform_points(mats[p], part.vertices), part.faces)
                                  for p, part in enumerate(inst.parts)])
    return mi.load_dict({"type": "scene", "alone": make_mesh(mi, "alone", v, f)})
