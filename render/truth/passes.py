"""Exact per-frame ground truth from one pixel-centre ray per pixel.

Ground truth is never filtered: each pixel's ids/depth/normal come from the single ray through
its centre (Mitsuba's `aov` integrator blends ids across edges and measures depth from the near
clip plane, so it is not used). All rays of a frame go through one vectorised Mitsuba call.
"""
from dataclasses import dataclass

import numpy as np

from scenes import exact_math

from .edge_leaks import slip_candidates, slipped, turned_directions
from .motion import Hits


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
    noisy: np.ndarray | None = None         # (H, W, 3) the raw RGB estimate, when denoised
    guide_albedo: np.ndarray | None = None  # (H, W, 3) the denoiser's guides (box-filtered aov)
    guide_normal: np.ndarray | None = None
    flow_fw: np.ndarray | None = None       # (H, W, 2) pixels t -> t+1; NaN where invalid
    flow_bw: np.ndarray | None = None       # (H, W, 2) pixels t -> t-1
    flow_fw_valid: np.ndarray | None = None  # (H, W) uint32, render/truth/motion.py's codes
    flow_bw_valid: np.ndarray | None = None
    scene_flow: np.ndarray | None = None    # (H, W, 3) metres, camera frame of t
    body_vertex: np.ndarray | None = None   # (H, W) uint32, SMPL-X vertex index + 1
    body_person: np.ndarray | None = None   # (H, W) uint32, the instance id of that vertex's person (0 none)
    body_uv: np.ndarray | None = None       # (H, W, 2)
    hits: object = None                     # truth.motion.Hits: what the motion passes start from
    amodal: dict | None = None              # {instance id: (H, W) bool}
    amodal_parts: dict | None = None        # {leaf: flat pixel indices}: articulated parts' silhouettes
    instance_record: dict | None = None     # render/truth/instances.py, one frame


def cast_ground_truth(scenes, camera, vertex_part=None, vertex_contact=None, body_normals=None,
                      albedo_scene=None, motion=False) -> GroundTruth:
    """scenes: a scenes.engines.ray_scenes.RayScenes at this frame. vertex_part (V,) / vertex_contact
    (V,) per-body-vertex labels (uint32; 0 = none); body_normals (V, 3): the body's vertex
    normals this frame, interpolated at body hits (the other meshes are flat-shaded, so their
    normal is the face normal). albedo_scene: the path-tracing scene at this frame (it holds
    the BSDFs), for the albedo pass. motion: keep the hits on the device for flow (render/truth/motion.py)."""
    h, w = camera.height, camera.width
    R = camera.world_to_camera[:3, :3]
    dirs_cam = camera.camera_directions()
    cast = _cast_mended(scenes, camera, R, albedo_scene, motion)
    surface = scenes.assembler.human_surface
    if surface is not None and surface.opaque:  # alpha-tested character pieces (hair cards): cast on through holes
        offset = np.zeros(h * w)
        for _ in range(MAX_ALPHA_LAYERS):
            leaf, prim, bary = cast[5], cast[6], cast[7]
            on_body = np.flatnonzero(scenes.on_body(leaf))
            holes = on_body[surface.holes(prim[on_body], bary[on_body])]
            if not len(holes):
                break
            offset[holes] = cast[1][holes] + ALPHA_STEP  # distance so far, past the transparent texel
            cast = _cast_mended(scenes, camera, R, albedo_scene, motion, offset)
    depth, distance, n_cam, instance, semantic, leaf, prim, bary, albedo_rgb, device = cast
    hit = leaf >= 0
    part = np.zeros(h * w, np.uint32)
    contact = np.zeros(h * w, np.uint32)
    surface = scenes.assembler.human_surface  # the human as rendered: the body or its character
    on_body = hit & scenes.on_body(leaf)
    weights = corner = None
    if on_body.any() and surface is not None:
        faces = surface.faces[prim[on_body]]
        b = bary[on_body]
        weights = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)
        corner = faces[np.arange(len(faces)), np.argmax(weights, axis=1)]  # the nearest vertex
        if vertex_part is not None:
            part[on_body] = vertex_part[corner]
        if vertex_contact is not None:
            contact[on_body] = vertex_contact[corner]
        if body_normals is not None:  # smooth shading normal, as Mitsuba interpolates it
            smooth = exact_math.matmul(np.einsum("fk,fkc->fc", weights, body_normals[faces]), R.T)
            smooth /= np.maximum(exact_math.norm(smooth), 1e-12)[:, None]
            d_cam = dirs_cam[on_body]
            smooth[np.sum(smooth * d_cam, axis=1) > 0] *= -1
            n_cam[on_body] = smooth
    return GroundTruth(depth.reshape(h, w), distance.reshape(h, w), n_cam.reshape(h, w, 3),
                       instance.reshape(h, w), semantic.reshape(h, w), contact.reshape(h, w),
                       part.reshape(h, w), hit.reshape(h, w).astype(np.float32),
                       None if albedo_rgb is None else albedo_rgb.reshape(h, w, 3).astype(np.float32),
                       hits=Hits(hit, leaf, prim, bary, on_body, device, weights, corner))


MAX_ALPHA_LAYERS = 8   # transparent texels a pixel-centre ray passes before it counts as a hit anyway
ALPHA_STEP = 1e-5      # metres past a transparent texel where the ray goes on


MEND_ROUNDS = 3  # a slipped pixel beside another is a pit only once its neighbour is mended


def _cast_mended(scenes, camera, R, albedo_scene=None, motion=False, offset=None):
    """_cast_vectorised, with the pixels whose ray slipped between two triangles sharing an edge
    cast again (render/truth/edge_leaks.py)."""
    cast = _cast_vectorised(scenes, camera, R, albedo_scene, motion, offset)
    for _ in range(MEND_ROUNDS):
        cast, mended = _mend_slips(scenes, camera, R, cast, albedo_scene, offset)
        if not mended:
            break
    return cast


def _mend_slips(scenes, camera, R, cast, albedo_scene, offset):
    """(the cast with its slipped pixels' hits replaced, how many were)."""
    distance = cast[1]
    candidates = slip_candidates(distance, camera.height, camera.width)
    if not len(candidates):
        return cast, 0
    directions = camera.camera_directions()[candidates].astype(np.float64)
    turned = turned_directions(directions)
    start = None if offset is None else np.tile(offset[candidates], 4)
    again = _cast_vectorised(scenes, camera, R, albedo_scene, False, start, turned.reshape(-1, 3))
    pick, mean = slipped(distance[candidates], again[1].reshape(4, -1))
    mended = pick >= 0
    if not mended.any():
        return cast, 0
    pixels, rows = candidates[mended], pick[mended] * len(candidates) + np.flatnonzero(mended)
    out = [None if a is None else np.array(a) for a in cast[:9]]
    for k, values in enumerate(again[:9]):
        if values is not None and k != 1:
            out[k][pixels] = values[rows]
    out[1][pixels] = mean[mended]
    out[0][pixels] = mean[mended] * directions[mended, 2]  # planar depth along the pixel's own ray
    device = cast[9]
    if device is not None:  # the motion passes start from these hits
        mi = scenes.mi
        device = dict(device, valid=mi.Bool(np.isfinite(out[1])), t=mi.Float(out[1].astype(np.float32)),
                      leaf=mi.Int32(out[5].astype(np.int32)), prim=mi.UInt32(out[6].astype(np.uint32)),
                      u=mi.Float(np.ascontiguousarray(out[7][:, 0], np.float32)),
                      v=mi.Float(np.ascontiguousarray(out[7][:, 1], np.float32)))
    return (*out, device), len(pixels)


def _cast_vectorised(scenes, camera, R, albedo_scene=None, motion=False, offset=None, directions=None):
    """One Dr.Jit kernel: nearest hit of the static and dynamic scenes, ids by table lookup,
    planar depth, camera-space normals turned towards the camera (rays also hit back faces).
    offset (N,): metres along each ray where it starts (past alpha-tested holes); distances and
    depths count from the camera all the same. directions (K, 3): camera-space unit directions
    to cast instead of the pixel centres'."""
    import drjit as dr

    mi = scenes.mi
    if directions is None:
        d_cam = scenes.camera_directions(camera)
        n = camera.width * camera.height
    else:
        d_cam = [mi.Float(np.ascontiguousarray(directions[:, k], np.float32)) for k in range(3)]
        n = len(directions)
    # Camera values enter as opaque variables, not literals: a literal changes the kernel's IR,
    # and each change recompiles it.
    rows = [[dr.opaque(mi.Float, float(x)) for x in row] for row in R]  # world -> camera
    d = mi.Vector3f(*(rows[0][k] * d_cam[0] + rows[1][k] * d_cam[1] + rows[2][k] * d_cam[2] for k in range(3)))
    origin = [dr.opaque(mi.Float, float(c), n) for c in camera.center]
    if offset is not None:  # rays that pass alpha-tested holes start past them
        start = mi.Float(np.asarray(offset, np.float32))
        origin = [origin[k] + d[k] * start for k in range(3)]
    ray = mi.Ray3f(mi.Point3f(*origin), d)
    use_d, valid, t, leaf, prim, (bu, bv), normal = scenes.intersect(ray)
    if offset is not None:
        t = t + start  # from the camera
    instance, semantic = scenes.ids(leaf)
    distance = dr.select(valid, t, dr.inf)
    depth = dr.select(valid, t * d_cam[2], dr.inf)  # planar depth: the ray's camera-z component
    cam_n = [rows[i][0] * normal.x + rows[i][1] * normal.y + rows[i][2] * normal.z for i in range(3)]
    facing = cam_n[0] * d_cam[0] + cam_n[1] * d_cam[1] + cam_n[2] * d_cam[2]
    sign = dr.select(valid, dr.select(facing > 0, -1.0, 1.0), 0.0)
    cam_n = [c * sign for c in cam_n]
    outputs = [depth, distance, *cam_n, instance, semantic, leaf, prim, bu, bv]
    if albedo_scene is not None:  # the BSDF's diffuse reflectance at the hit (textures: full interaction)
        si = albedo_scene.scene.ray_intersect(ray, mi.RayFlags.All, coherent=True)
        reflectance = si.bsdf(ray).eval_diffuse_reflectance(si, si.is_valid())
        outputs += [dr.select(valid, reflectance[k], 0.0) for k in range(3)]
    # the motion passes carry these on the device; only they need the world directions evaluated
    device = {"valid": valid, "t": t, "leaf": leaf, "prim": prim, "u": bu, "v": bv, "d": d} if motion else None
    dr.eval(*outputs, d) if motion else dr.eval(*outputs)
    arrays = [np.asarray(o) for o in outputs]
    depth, distance, nx, ny, nz, instance, semantic, leaf, prim, bu, bv = arrays[:11]
    albedo_rgb = np.stack(arrays[11:14], axis=1) if albedo_scene is not None else None
    normals = np.stack([nx, ny, nz], axis=1)
    return depth, distance, normals, instance, semantic, leaf, prim, np.stack([bu, bv], axis=1), albedo_rgb, device
