"""Per-frame cost against static-scene size: update, ground truth and writing at 640x480 with the
body and two moving rigid objects (the demo's bottle and a carried real 110k-triangle office
chair), static geometry from the real fixtures (room.glb, the two TRUMANS chairs, tiled copies of
the Draco-compressed test.glb, its skinned character excluded) at about 20k, 200k, 1M and 4M triangles.

Baseline in the same run: the previous design, one flat Mitsuba scene whose moving vertices are
rewritten each frame (every update rebuilds the whole BVH). Also: the path-tracing scene's
update (Mitsuba 3.9.1 re-commits every shapegroup, so it still grows with the static size).
"""
import time
from pathlib import Path

import numpy as np
import yaml

from bench.common import demo_sequence, machine, scratch_dir

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures"
LEVELS = {  # name -> static fixture tiles added to the demo room: (mesh, count)
    "20k": [("trumans/room.glb", 1)],
    "200k": [("trumans/objects/kitchen_chair_1.obj", 1), ("trumans/objects/office_chair.obj", 1)],
    "1M": [("trumans/test.glb", 3)],
    "4M": [("trumans/test.glb", 13)],
}


def carried_chair_poses(frames, path):
    """A chair lifted and carried across the room: a smooth rigid track."""
    t = np.linspace(0, 1, frames)
    poses = np.tile(np.eye(4), (frames, 1, 1))
    angle = 0.6 * np.sin(2 * np.pi * t)
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)
    poses[:, :3, 3] = np.stack([-1.0 + 1.5 * t, 1.2 + 0 * t, 0.3 + 0.2 * np.sin(np.pi * t)], 1)
    np.save(path, poses)


def scaling_sequence(root, level, frames):
    manifest, _ = demo_sequence(frames)
    data = yaml.safe_load(manifest.read_text())
    k = 0
    for mesh, count in LEVELS[level]:
        for i in range(count):
            offset = np.eye(4)
            if k:  # the first tile overlaps the demo room (visible); the rest stand beside it
                offset[:3, 3] = [9.0 * (k % 4), 9.0 * (k // 4 + 1), 0.0]
            up = "y" if mesh.endswith(".obj") else "z"  # TRUMANS OBJs are y-up; glTF says so itself
            data["static"].append({"name": f"tile_{k}", "class": "other", "mesh": str(FIXTURES / mesh),
                                   "transform": offset.tolist(), "up": up, **({"expand": True, "exclude": ["CC_Base_Body"]} if mesh.endswith(".glb") else {})})
            k += 1
    carried_chair_poses(frames, manifest.parent / "assets" / "chair_poses.npy")
    data["rigid"].append({"name": "carried_chair", "class": "rigid_chair", "up": "y",
                          "mesh": str(FIXTURES / "trumans/objects/office_chair.obj"), "poses": "assets/chair_poses.npy"})
    manifest.write_text(yaml.safe_dump(data))
    return manifest


def flat_baseline_update(assembler, frames):
    """The previous design: one flat scene, moving vertices rewritten, whole-BVH rebuild."""
    from scenes.conventions import transform_points
    from scenes.engines.mitsuba_runtime import init_mitsuba, make_mesh, set_mesh_vertices

    mi = init_mitsuba()
    scene_dict, moving = {"type": "scene"}, []
    f0 = assembler.frame(0)
    for inst in assembler.instances:
        for p, part in enumerate(inst.parts):
            key = f"i{inst.id}_p{p}"
            scene_dict[key] = make_mesh(mi, key, transform_points(f0.part_transforms[inst.id][p], part.vertices), part.faces)
            if inst.dynamic:
                moving.append((key, inst, p, part))
    scene_dict["human"] = make_mesh(mi, "human", f0.body.vertices, assembler.body_model.faces)
    scene = mi.load_dict(scene_dict)
    params = mi.traverse(scene)
    times = []
    for t in frames:
        state = assembler.frame(t)
        t0 = time.perf_counter()
        for key, inst, p, part in moving:
            set_mesh_vertices(mi, params, key, transform_points(state.part_transforms[inst.id][p], part.vertices))
        set_mesh_vertices(mi, params, "human", state.body.vertices)
        params.update()
        times.append(time.perf_counter() - t0)
    del scene, params
    return float(np.median(times))


def measure_level(level, frames=24):
    from render import FrameRenderer, FrameWriter, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    root = scratch_dir(f"hsi-scaling-{level}-")
    assembler = SceneAssembler(load_sequence(scaling_sequence(root, level, frames)))
    triangles = sum(len(p.faces) for i in assembler.instances if not i.dynamic for p in i.parts)
    moving = sum(len(p.faces) for i in assembler.instances if i.dynamic for p in i.parts)
    camera = fixed_camera(assembler, 640, 480)
    settings = RenderSettings(width=640, height=480, progress=False,
                              passes=("depth", "normal", "instance", "semantic", "contact"))
    t0 = time.perf_counter()
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    build_s = time.perf_counter() - t0
    out = root / "out"
    renderer.render(0, camera)  # warm-up: kernel compilation
    renderer.timings.__init__()
    t0 = time.perf_counter()
    for t in range(1, frames):
        _, gt = renderer.render(t, camera)
        writer.write(out, t, None, gt)
    writer.flush()
    wall = time.perf_counter() - t0
    tm = renderer.timings
    # The path-tracing scene's per-frame update (RGB only), few frames at a tiny film.
    rgb = FrameRenderer(assembler, RenderSettings(width=64, height=48, spp=1, progress=False, passes=("rgb",)))
    small = fixed_camera(assembler, 64, 48)
    for t in range(4):
        rgb.render(t, small)
    baseline = flat_baseline_update(assembler, range(1, 6))
    return {"static_triangles": triangles, "moving_triangles": moving, "scene_build_s": build_s,
            "update_ms": 1000 * float(np.median(tm.update)), "ground_truth_ms": 1000 * float(np.median(tm.ground_truth)),
            "write_ms": 1000 * float(np.median(tm.write)), "gt_only_fps": (frames - 1) / wall,
            "rgb_scene_update_ms": 1000 * float(np.median(rgb.timings.rgb_update[1:])),
            "baseline_flat_update_ms": 1000 * baseline}


def run():
    results = {level: measure_level(level) for level in LEVELS}
    updates = [r["update_ms"] for r in results.values()]
    return {"benchmark": "scene_scaling", "resolution": [640, 480], "levels": results,
            "update_flatness_max_over_min": max(updates) / min(updates),
            "targets": {"update_ms_max": 60, "flatness_max": 2.0, "gt_only_fps_at_1M_min": 8}, **machine()}
