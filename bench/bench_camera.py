"""Camera planning for a 10-minute sequence (18,000 frames at 30 fps), after the scene is built
and the body evaluated."""
import time

from bench.common import demo_sequence, machine


def run(frames=18000):
    from camera.planner import PlannerConfig, plan_sequence
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from scenes.engines.ray_scenes import RayScenes

    manifest, _ = demo_sequence(frames)
    assembler = SceneAssembler(load_sequence(manifest))
    t0 = time.perf_counter()
    scenes = RayScenes(assembler)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = plan_sequence(assembler, PlannerConfig(), scenes=scenes)
    total = time.perf_counter() - t0
    tm = result.timings
    planning = total - tm["body_s"]
    keyframes = len(result.plan["keyframes"])
    return {"benchmark": "camera_plan", "frames": frames, "keyframes": keyframes, "proposals": 20,
            "planning_s_excluding_body": planning, "target_s": 15.0, "ms_per_keyframe": 1000 * planning / keyframes,
            "body_evaluation_s": tm["body_s"], "scene_build_s": build_s, "split_s": tm,
            "rays_per_s": tm["rays"] / tm["visibility_s"], "dynamic_triangles": scenes.dynamic_triangles, **machine()}
