"""Per-frame passes: path-traced RGB and exact ground truth from one pixel-centre ray per pixel.

Ground truth is never filtered: each pixel's ids/depth/normal come from the single ray through
its centre (Mitsuba's `aov` integrator blends ids across edges and measures depth from the near
clip plane, so it is not used). All rays of a frame go through one vectorised Mitsuba call.
"""
from dataclasses import dataclass

import numpy as np

GT_PASSES = ("depth", "distance", "normal", "instance", "semantic", "contact", "part", "alpha", "albedo")
ALL_PASSES = ("rgb",) + GT_PASSES
DEFAULT_PASSES = ("rgb", "depth", "normal", "instance", "semantic", "contact", "part", "alpha")


@dataclass
class GroundTruth:
    """(H, W) arrays: depth/distance float32 metres (+inf on misses); normal (H, W, 3) float32
    unit, camera (OpenCV) axes, facing the camera; instance/semantic/contact/part uint32; alpha;
    albedo (H, W, 3) float32 linear diffuse reflectance, when asked for."""
    depth: np.ndarray
    distance: np.ndarray
    normal: np.ndarray
    instance: np.ndarray
    semantic: np.ndarray
    contact: np.ndarray
    part: np.ndarray
    alpha: np.ndarray
    albedo: np.ndarray | None = None


def cast_ground_truth(mscene, camera, vertex_part=None, vertex_contact=None, body_normals=None,
                      albedo=False) -> GroundTruth:
    """vertex_part (V,) / vertex_contact (V,) per-body-vertex labels (uint32; 0 = none);
    body_normals (V, 3): the body's vertex normals this frame, interpolated at body hits (the
    other meshes are flat-shaded, so their normal is the face normal)."""
    mi = mscene.mi
    h, w = camera.height, camera.width
    origin, dirs, cos_z = camera.pixel_rays()
    R = camera.world_to_camera[:3, :3]
    if "scalar" in mi.variant():
        t, shape_idx, prim, bary, normals, albedo_rgb = _cast_scalar(mscene, origin, dirs, albedo)
        hit = shape_idx >= 0
        safe = np.where(hit, shape_idx, 0)
        instance = np.where(hit, mscene.shape_instance_ids[safe], 0).astype(np.uint32)
        semantic = np.where(hit, mscene.shape_semantic_ids[safe], 0).astype(np.uint32)
        distance = np.where(hit, t, np.inf).astype(np.float32)
        depth = np.where(hit, t * cos_z, np.inf).astype(np.float32)
        n_cam = (normals @ R.T).astype(np.float32)
        d_cam = dirs @ R.T
        n_cam[np.sum(n_cam * d_cam, axis=1) > 0] *= -1
        n_cam[~hit] = 0
    else:
        depth, distance, n_cam, instance, semantic, shape_idx, prim, bary, albedo_rgb = _cast_vectorised(
            mscene, origin, dirs, cos_z, R, albedo)
        hit = shape_idx >= 0
    part = np.zeros(h * w, np.uint32)
    contact = np.zeros(h * w, np.uint32)
    on_body = hit & (shape_idx == mscene.human_shape_index)
    if on_body.any() and mscene.body_model is not None:
        faces = mscene.body_model.faces[prim[on_body]]
        b = bary[on_body]
        weights = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)
        corner = faces[np.arange(len(faces)), np.argmax(weights, axis=1)]  # the nearest vertex
        if vertex_part is not None:
            part[on_body] = vertex_part[corner]
        if vertex_contact is not None:
            contact[on_body] = vertex_contact[corner]
        if body_normals is not None:  # smooth shading normal, as Mitsuba interpolates it
            smooth = np.einsum("fk,fkc->fc", weights, body_normals[faces]) @ R.T
            smooth /= np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-12)
            d_cam = dirs[on_body] @ R.T
            smooth[np.sum(smooth * d_cam, axis=1) > 0] *= -1
            n_cam[on_body] = smooth
    return GroundTruth(depth.reshape(h, w), distance.reshape(h, w), n_cam.reshape(h, w, 3),
                       instance.reshape(h, w), semantic.reshape(h, w), contact.reshape(h, w),
                       part.reshape(h, w), hit.reshape(h, w).astype(np.float32),
                       None if albedo_rgb is None else albedo_rgb.reshape(h, w, 3).astype(np.float32))


def _cast_vectorised(mscene, origin, dirs, cos_z, R, albedo=False):
    """One Dr.Jit kernel: intersection, ids by table lookup, planar depth, camera-space normals
    turned towards the camera (rays also hit back faces of open meshes)."""
    import drjit as dr

    mi = mscene.mi
    n = len(dirs)
    d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3)))
    # Camera values enter as opaque variables, not literals: one compiled kernel for every frame.
    ray = mi.Ray3f(mi.Point3f(*(dr.opaque(mi.Float, float(c), n) for c in origin)), d)
    pi = mscene.scene.ray_intersect_preliminary(ray, coherent=True)
    # Minimal: position and geometric normal only; UVs, derivatives and shading frames cost more.
    si = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal)
    valid = pi.is_valid()
    shape_idx = mscene.shape_index(pi.shape)
    lookup = dr.select(valid, shape_idx + 1, 0)
    instance = dr.gather(mi.UInt32, mscene.instance_table, lookup)
    semantic = dr.gather(mi.UInt32, mscene.semantic_table, lookup)
    distance = dr.select(valid, pi.t, dr.inf)
    depth = dr.select(valid, pi.t * mi.Float(np.ascontiguousarray(cos_z, np.float32)), dr.inf)
    rows = [[dr.opaque(mi.Float, float(x)) for x in row] for row in R]
    cam_n = [rows[i][0] * si.n.x + rows[i][1] * si.n.y + rows[i][2] * si.n.z for i in range(3)]
    cam_d = [rows[i][0] * d.x + rows[i][1] * d.y + rows[i][2] * d.z for i in range(3)]
    facing = cam_n[0] * cam_d[0] + cam_n[1] * cam_d[1] + cam_n[2] * cam_d[2]
    sign = dr.select(valid, dr.select(facing > 0, -1.0, 1.0), 0.0)
    cam_n = [c * sign for c in cam_n]
    outputs = [depth, distance, *cam_n, instance, semantic, shape_idx, pi.prim_index, pi.prim_uv.x, pi.prim_uv.y]
    if albedo:  # the BSDF's diffuse reflectance at the hit (textures need the full interaction)
        full = pi.compute_surface_interaction(ray, mi.RayFlags.All)
        reflectance = full.bsdf(ray).eval_diffuse_reflectance(full, valid)
        outputs += [dr.select(valid, reflectance[k], 0.0) for k in range(3)]
    dr.eval(*outputs)
    arrays = [np.asarray(o) for o in outputs]
    depth, distance, nx, ny, nz, instance, semantic, shape_idx, prim, bu, bv = arrays[:11]
    albedo_rgb = np.stack(arrays[11:14], axis=1) if albedo else None
    normals = np.stack([nx, ny, nz], axis=1)
    return depth, distance, normals, instance, semantic, shape_idx, prim, np.stack([bu, bv], axis=1), albedo_rgb


def _cast_scalar(mscene, origin, dirs, albedo=False):
    """The scalar variant has no vectorised rays: the same queries, one ray at a time."""
    mi = mscene.mi
    n = len(dirs)
    t = np.full(n, np.inf, np.float32)
    idx = np.full(n, -1, np.int64)
    prim = np.zeros(n, np.int64)
    bary = np.zeros((n, 2), np.float32)
    normals = np.zeros((n, 3), np.float32)
    reflectance = np.zeros((n, 3), np.float32) if albedo else None
    shapes = mscene.scene.shapes()
    ids = {s.id(): k for k, s in enumerate(shapes)}
    o = mi.Point3f(*origin)
    for i, d in enumerate(dirs):
        ray = mi.Ray3f(o, mi.Vector3f(*d))
        pi = mscene.scene.ray_intersect_preliminary(ray)
        if pi.is_valid():
            si = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal)
            t[i], idx[i], prim[i] = pi.t, ids[si.shape.id()], pi.prim_index
            bary[i] = (pi.prim_uv.x, pi.prim_uv.y)
            normals[i] = (si.n.x, si.n.y, si.n.z)
            if albedo:
                full = pi.compute_surface_interaction(ray, mi.RayFlags.All)
                reflectance[i] = np.asarray(full.bsdf(ray).eval_diffuse_reflectance(full)).reshape(3)
    return t, idx, prim, bary, normals, reflectance


def render_rgb(mscene, spp, seed) -> np.ndarray:
    """(H, W, 3) float32 linear Rec.709 radiance, path traced."""
    mi = mscene.mi
    image = mi.render(mscene.scene, sensor=mscene.sensor, spp=int(spp), seed=int(seed))
    return np.asarray(image, np.float32)[..., :3]


def frame_seed(sequence_name: str, frame: int, base_seed: int = 0) -> int:
    """Sampler seed from (sequence, frame) only, so any schedule renders the same frame alike."""
    import zlib

    return (zlib.crc32(f"{sequence_name}:{frame}".encode()) + base_seed * 0x9E3779B1) & 0x7FFFFFFF
