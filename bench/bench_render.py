"""Our whole frame (update, RGB, ground truth, EXR + PNG) vs plain Mitsuba on the same scene
(loaded directly from PLY files with mi.load_dict), in the same process."""
import time
from pathlib import Path

import numpy as np
import yaml

from bench.common import demo_sequence, machine, scratch_dir

W, H, SPP, DEPTH = 640, 480, 64, 8


def _one_light(manifest_path):
    data = yaml.safe_load(manifest_path.read_text())
    data["lights"] = [{"type": "area", "center": [0.0, 0.0, 2.59], "size": [1.0, 1.0], "radiance": 15.0}]
    data["human"].pop("texture", None)  # the plain scene below has the untextured body BSDF
    manifest_path.write_text(yaml.safe_dump(data, sort_keys=False))


def _plain_scene(mi, assembler, frame, camera, folder):
    import trimesh

    from render import bsdf_for
    from scenes.conventions import OPENCV_TO_MITSUBA_CAMERA

    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": DEPTH}}
    for inst, part, verts in assembler.world_parts(frame):
        path = folder / f"{inst.id}_{len(scene)}.ply"
        mesh = trimesh.Trimesh(verts, part.faces, process=False)
        if part.uv is not None:
            mesh.visual = trimesh.visual.TextureVisuals(uv=part.uv)
        mesh.export(path)
        scene[path.stem] = {"type": "ply", "filename": str(path), "face_normals": True,
                            "bsdf": bsdf_for(mi, part.material, inst.class_name, part.uv is not None)}
    body = assembler.body(frame)
    path = folder / "human.ply"
    trimesh.Trimesh(body.vertices, assembler.body_model.faces, vertex_normals=body.normals, process=False).export(path)
    scene["human"] = {"type": "ply", "filename": str(path), "bsdf": bsdf_for(mi, None, "human", False)}
    T = mi.ScalarTransform4f
    scene["light"] = {"type": "rectangle", "to_world": T().translate([0, 0, 2.59]) @ T().rotate([1, 0, 0], 180) @ T().scale([0.5, 0.5, 1]),
                      "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 15.0}}}
    fov = float(np.degrees(2 * np.arctan(W / (2 * camera.K[0, 0]))))
    scene["sensor"] = {"type": "perspective", "fov_axis": "x", "fov": fov, "near_clip": 0.01, "far_clip": 1000.0,
                       "to_world": T((camera.camera_to_world @ OPENCV_TO_MITSUBA_CAMERA).tolist()),
                       "film": {"type": "hdrfilm", "width": W, "height": H, "pixel_format": "rgb"},
                       "sampler": {"type": "multijitter", "sample_count": SPP}}  # the sampler ours uses
    return mi.load_dict(scene)


def run(frames=(30, 60)):
    from render import FrameRenderer, FrameWriter, RenderSettings, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, folder = demo_sequence(120)
    _one_light(manifest)
    assembler = SceneAssembler(load_sequence(manifest))
    # The RGB call itself against plain Mitsuba: no denoiser (it is measured in equal_quality).
    settings = RenderSettings(width=W, height=H, spp=SPP, max_depth=DEPTH, progress=False, denoise="none")
    cameras, _ = plan_cameras(assembler, settings, frames=frames)
    t0 = time.perf_counter()
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    build_s = time.perf_counter() - t0
    mi = renderer.ray_scenes.mi
    triangles = sum(len(p.faces) for i in assembler.instances for p in i.parts) + len(assembler.body_model.faces)
    vertex_part = renderer.vertex_part
    out = scratch_dir()
    renderer.render(frames[0], cameras[frames[0]])  # JIT warm-up
    ours, plain, parts = [], [], {"update": [], "ground_truth": [], "rgb": [], "write": []}
    for t in frames:
        t0 = time.perf_counter()
        rgb, gt = renderer.render(t, cameras[t], vertex_part)
        writer.write(out, t, rgb, gt)
        writer.flush()  # the whole frame, files on disk
        ours.append(time.perf_counter() - t0)
        for key in parts:
            parts[key].append(getattr(renderer.timings, key)[-1])
        scene = _plain_scene(mi, assembler, t, cameras[t], folder)
        np.asarray(mi.render(scene, spp=SPP, seed=1))  # its own warm-up, evaluated (Dr.Jit is lazy)
        t0 = time.perf_counter()
        image = mi.render(scene, spp=SPP, seed=2)
        np.asarray(image)
        plain.append(time.perf_counter() - t0)
    ours_s, plain_s = float(np.mean(ours)), float(np.mean(plain))
    return {"benchmark": "render_overhead", "resolution": [W, H], "spp": SPP, "max_depth": DEPTH,
            "triangles": triangles, "scene_build_s": build_s, "ours_frame_s": ours_s, "plain_mitsuba_s": plain_s,
            "overhead": ours_s / plain_s - 1.0, "target_overhead": 0.10,
            "split_s": {k: float(np.mean(v)) for k, v in parts.items()}, **machine()}
