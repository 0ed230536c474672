"""Mitsuba (hsi-render) against Blender Cycles + OIDN (what BlenderProc runs) on the same scene,
in the same run (#12): time and error of a denoised frame, each renderer against its own
high-spp reference (two seeds; half their relative MSD, the reference's own error, is
subtracted). Scene: an open-topped diffuse room with a box and a sphere under a constant white
environment, 160x120, 8 bounces, 2 threads.

Cycles runs in a separate interpreter that has `bpy` (Blender as a Python module; not a
dependency of hsi-render): HSI_BPY_PYTHON, else /tmp/bpyenv/bin/python. Without one the
benchmark says so and exits."""
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from bench.common import machine, scratch_dir
from render import relative_mse

W, H, FOV = 160, 120, 60.0
EYE, TARGET = (1.8, -1.7, 1.5), (0.0, 0.3, 0.6)
SPPS = (4, 16)
REFERENCE_SPP = 256
OBJECTS = {  # name: (trimesh constructor, linear albedo)
    "floor": ("floor", (0.6, 0.55, 0.5)), "walls": ("walls", (0.7, 0.7, 0.7)),
    "box": ("box", (0.7, 0.2, 0.15)), "ball": ("ball", (0.15, 0.35, 0.7)),
}

BLENDER_SCRIPT = r"""
import json, math, sys, time
import bpy
from mathutils import Vector
cfg = json.load(open(sys.argv[1]))
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
for name, spec in cfg["objects"].items():
    bpy.ops.wm.obj_import(filepath=spec["path"], forward_axis="Y", up_axis="Z")
    obj = bpy.context.selected_objects[0]
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*spec["albedo"], 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    obj.data.materials.clear()
    obj.data.materials.append(mat)
world = bpy.data.worlds.new("world")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
scene.world = world
cam_data = bpy.data.cameras.new("cam")
cam_data.sensor_fit = "HORIZONTAL"
cam_data.angle = math.radians(cfg["fov"])
cam = bpy.data.objects.new("cam", cam_data)
scene.collection.objects.link(cam)
cam.location = Vector(cfg["eye"])
cam.rotation_euler = (Vector(cfg["target"]) - Vector(cfg["eye"])).to_track_quat("-Z", "Y").to_euler()
scene.camera = cam
r = scene.render
r.engine = "CYCLES"
r.resolution_x, r.resolution_y, r.resolution_percentage = cfg["width"], cfg["height"], 100
r.threads_mode, r.threads = "FIXED", cfg["threads"]
r.image_settings.file_format = "OPEN_EXR"
r.image_settings.color_depth = "32"
scene.cycles.device = "CPU"
scene.cycles.use_adaptive_sampling = False
scene.cycles.max_bounces = 8
scene.view_settings.view_transform = "Standard"
times = {}
for job in cfg["jobs"]:
    scene.cycles.samples = job["spp"]
    scene.cycles.seed = job["seed"]
    scene.cycles.use_denoising = job["denoise"]
    if job["denoise"]:
        scene.cycles.denoiser = "OPENIMAGEDENOISE"
        scene.cycles.denoising_input_passes = "RGB_ALBEDO_NORMAL"
    r.filepath = job["out"]
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    times[job["out"]] = time.perf_counter() - t0
json.dump(times, open(cfg["times"], "w"))
"""


def _meshes(folder):
    import trimesh

    made = {
        "floor": trimesh.Trimesh([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], [[0, 1, 2], [0, 2, 3]]),
        "walls": trimesh.util.concatenate([
            trimesh.creation.box(extents=[4, 0.05, 2.5], transform=trimesh.transformations.translation_matrix([0, 2, 1.25])),
            trimesh.creation.box(extents=[0.05, 4, 2.5], transform=trimesh.transformations.translation_matrix([-2, 0, 1.25]))]),
        "box": trimesh.creation.box(extents=[0.6, 0.6, 0.8], transform=trimesh.transformations.translation_matrix([-0.5, 0.6, 0.4])),
        "ball": trimesh.creation.icosphere(subdivisions=4, radius=0.35).apply_translation([0.6, 0.3, 0.35]),
    }
    paths = {}
    for name, mesh in made.items():
        paths[name] = folder / f"{name}.obj"
        mesh.export(paths[name])
    return paths


def _mitsuba(folder, paths):
    import yaml

    from render import Denoiser
    from render import MitsubaScene
    from render import render_rgb
    from scenes.assembler import SceneAssembler
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scenes.sequence.manifest import load_sequence

    manifest = folder / "room.yaml"
    manifest.write_text(yaml.safe_dump({"name": "room", "frames": 1, "lights": [{"type": "constant", "radiance": 1.0}],
                                        "static": [{"name": n, "class": "other", "mesh": str(p),
                                                    "material": {"base_color": list(OBJECTS[n][1]), "roughness": 1.0}}
                                                   for n, p in paths.items()]}))
    assembler = SceneAssembler(load_sequence(manifest))
    camera = PinholeCamera(intrinsics_from_fov(W, H, FOV), look_at(EYE, TARGET), W, H)
    scene = MitsubaScene(assembler, width=W, height=H, rfilter="box", camera=camera, threads=2)
    scene.set_frame(assembler.frame(0), camera)
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    render_rgb(scene, 4, 0)
    for spp in SPPS:  # warm-up: every spp's kernels compiled before anything is timed (Cycles renders
        denoiser.render(scene, spp, 0)  # its references first, so it is warm too)
    t0 = time.perf_counter()
    ref_a = render_rgb(scene, REFERENCE_SPP, 11)
    reference_s = time.perf_counter() - t0
    ref_b = render_rgb(scene, REFERENCE_SPP, 12)
    rows = []
    for spp in SPPS:
        t0 = time.perf_counter()
        image = denoiser.render(scene, spp, 100 + spp).rgb
        rows.append({"spp": spp, "seconds": time.perf_counter() - t0, "relative_mse": relative_mse(image, ref_a)})
    return {"reference_s": reference_s, "reference_own_error": relative_mse(ref_b, ref_a) / 2, "rows": rows}


def _cycles(folder, paths, python):
    from render import read_exr

    jobs = [{"spp": REFERENCE_SPP, "seed": 1, "denoise": False, "out": str(folder / "c_ref_a.exr")},
            {"spp": REFERENCE_SPP, "seed": 2, "denoise": False, "out": str(folder / "c_ref_b.exr")}]
    jobs += [{"spp": spp, "seed": 3, "denoise": True, "out": str(folder / f"c_{spp}.exr")} for spp in SPPS]
    cfg = {"objects": {n: {"path": str(p), "albedo": list(OBJECTS[n][1])} for n, p in paths.items()},
           "fov": FOV, "eye": EYE, "target": TARGET, "width": W, "height": H, "threads": 2, "jobs": jobs,
           "times": str(folder / "times.json")}
    (folder / "cfg.json").write_text(json.dumps(cfg))
    (folder / "blender_job.py").write_text(BLENDER_SCRIPT)
    subprocess.run([python, str(folder / "blender_job.py"), str(folder / "cfg.json")], check=True,
                   capture_output=True, timeout=3000)
    times = json.loads((folder / "times.json").read_text())
    rgb = lambda p: np.stack([read_exr(p)[c] for c in ("R", "G", "B")], -1).astype(np.float64)  # noqa: E731
    ref_a, ref_b = rgb(jobs[0]["out"]), rgb(jobs[1]["out"])
    rows = [{"spp": j["spp"], "seconds": times[j["out"]], "relative_mse": relative_mse(rgb(j["out"]), ref_a)}
            for j in jobs[2:]]
    return {"reference_s": times[jobs[0]["out"]], "reference_own_error": relative_mse(ref_b, ref_a) / 2, "rows": rows}


def run():
    python = os.environ.get("HSI_BPY_PYTHON", "/tmp/bpyenv/bin/python")
    if not Path(python).is_file():
        return {"benchmark": "cycles", "skipped": f"no interpreter with bpy at {python} (set HSI_BPY_PYTHON)"}
    folder = scratch_dir("hsi-bench-cycles-")
    paths = _meshes(folder)
    ours = _mitsuba(folder, paths)
    cycles = _cycles(folder, paths, python)
    for side in (ours, cycles):
        for row in side["rows"]:
            row["relative_mse_minus_reference_noise"] = row["relative_mse"] - side["reference_own_error"]
    ratio = {str(a["spp"]): b["seconds"] / a["seconds"] for a, b in zip(ours["rows"], cycles["rows"])}
    return {"benchmark": "cycles", "resolution": [W, H], "reference_spp": REFERENCE_SPP, "hsi_render": ours,
            "cycles_oidn": cycles, "cycles_time_over_ours_same_spp": ratio, **machine()}
