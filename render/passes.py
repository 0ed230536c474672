"""Per-frame passes: path-traced RGB and exact ground truth from one pixel-centre ray per pixel.

Ground truth is never filtered: each pixel's ids/depth/normal come from the single ray through
its centre (Mitsuba's `aov` integrator blends ids across edges and measures depth from the near
clip plane, so it is not used). All rays of a frame go through one vectorised Mitsuba call.
"""
from dataclasses import dataclass

import numpy as np

GT_PASSES = ("depth", "distance", "normal", "instance", "semantic", "contact", "part", "alpha")
ALL_PASSES = ("rgb",) + GT_PASSES
DEFAULT_PASSES = ("rgb", "depth", "normal", "instance", "semantic", "contact", "part", "alpha")


@dataclass
class GroundTruth:
    """(H, W) arrays: depth/distance float32 metres (+inf on misses); normal (H, W, 3) float32
    unit, camera (OpenCV) axes, facing the camera; instance/semantic/contact/part uint32; alpha."""
    depth: np.ndarray
    distance: np.ndarray
    normal: np.ndarray
    instance: np.ndarray
    semantic: np.ndarray
    contact: np.ndarray
    part: np.ndarray
    alpha: np.ndarray


def _to_numpy(x):
    return np.asarray(x)


def cast_ground_truth(mscene, camera, vertex_part=None, vertex_contact=None, body_normals=None) -> GroundTruth:
    """vertex_part (V,) / vertex_contact (V,) per-body-vertex labels (uint32; 0 = none);
    body_normals (V, 3): the body's vertex normals this frame, interpolated at body hits (the
    other meshes are flat-shaded, so their normal is the face normal)."""
    mi = mscene.mi
    import drjit as dr

    h, w = camera.height, camera.width
    origin, dirs, cos_z = camera.pixel_rays()
    if "scalar" in mi.variant():
        t, shape_idx, prim, bary, normals = _cast_scalar(mscene, origin, dirs)
    else:
        o = mi.Point3f(*(mi.Float(np.full(len(dirs), c, np.float32)) for c in origin))
        d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3)))
        ray = mi.Ray3f(o, d)
        pi = mscene.scene.ray_intersect_preliminary(ray, coherent=True)
        # Minimal: position and geometric normal only; UVs, derivatives and shading frames cost
        # several times more and are not needed (the body's smooth normal is interpolated below).
        si = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal)
        shape_idx = mscene.shape_index(pi.shape)
        valid = pi.is_valid()
        t = dr.select(valid, pi.t, dr.inf)
        dr.eval(t, shape_idx, pi.prim_index, pi.prim_uv, si.n)
        t = _to_numpy(t)
        shape_idx = _to_numpy(shape_idx)
        prim = _to_numpy(pi.prim_index)
        bary = np.stack([_to_numpy(pi.prim_uv.x), _to_numpy(pi.prim_uv.y)], 1)
        normals = np.stack([_to_numpy(si.n.x), _to_numpy(si.n.y), _to_numpy(si.n.z)], 1)
    hit = shape_idx >= 0
    on_body = hit & (shape_idx == mscene.human_shape_index)
    body_corner = None
    if on_body.any() and mscene.body_model is not None:
        faces = mscene.body_model.faces[prim[on_body]]
        b = bary[on_body]
        weights = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)
        body_corner = faces[np.arange(len(faces)), np.argmax(weights, axis=1)]  # the nearest vertex
        if body_normals is not None:
            smooth = np.einsum("fk,fkc->fc", weights, body_normals[faces])
            normals[on_body] = smooth / np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-12)
    safe_idx = np.where(hit, shape_idx, 0)
    instance = np.where(hit, mscene.shape_instance_ids[safe_idx], 0).astype(np.uint32)
    semantic = np.where(hit, mscene.shape_semantic_ids[safe_idx], 0).astype(np.uint32)
    distance = np.where(hit, t, np.inf).astype(np.float32)
    depth = np.where(hit, t * cos_z, np.inf).astype(np.float32)
    # Normals in camera axes, turned towards the camera (rays hit back faces of open meshes too).
    n_cam = normals @ camera.world_to_camera[:3, :3].T
    d_cam = dirs @ camera.world_to_camera[:3, :3].T
    flip = np.sum(n_cam * d_cam, axis=1) > 0
    n_cam[flip] *= -1
    n_cam[~hit] = 0
    part = np.zeros(h * w, np.uint32)
    contact = np.zeros(h * w, np.uint32)
    if body_corner is not None:
        if vertex_part is not None:
            part[on_body] = vertex_part[body_corner]
        if vertex_contact is not None:
            contact[on_body] = vertex_contact[body_corner]
    return GroundTruth(depth.reshape(h, w), distance.reshape(h, w), n_cam.reshape(h, w, 3).astype(np.float32),
                       instance.reshape(h, w), semantic.reshape(h, w), contact.reshape(h, w),
                       part.reshape(h, w), hit.reshape(h, w).astype(np.float32))


def _cast_scalar(mscene, origin, dirs):
    """The scalar variant has no vectorised rays: the same queries, one ray at a time."""
    mi = mscene.mi
    n = len(dirs)
    t = np.full(n, np.inf, np.float32)
    idx = np.full(n, -1, np.int64)
    prim = np.zeros(n, np.int64)
    bary = np.zeros((n, 2), np.float32)
    normals = np.zeros((n, 3), np.float32)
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
    return t, idx, prim, bary, normals


def render_rgb(mscene, spp, seed) -> np.ndarray:
    """(H, W, 3) float32 linear Rec.709 radiance, path traced."""
    mi = mscene.mi
    image = mi.render(mscene.scene, sensor=mscene.sensor, spp=int(spp), seed=int(seed))
    return np.asarray(image, np.float32)[..., :3]


def frame_seed(sequence_name: str, frame: int, base_seed: int = 0) -> int:
    """Sampler seed from (sequence, frame) only, so any schedule renders the same frame alike."""
    import zlib

    return (zlib.crc32(f"{sequence_name}:{frame}".encode()) + base_seed * 0x9E3779B1) & 0x7FFFFFFF
