"""#33: the per-frame cost of several people on the demo (320x240): the scene update (bodies
posed, ray scenes and path-tracing scene moved) and the ground truth (depth, normal, instance,
part, contact), with 1, 3 and 6 people, each walking the demo's motion from its own place in
the room; plus the B.6 contact labels per person (person–person contact included). Medians
over frames 2.., ratios to one person measured in the same run."""
import time

import numpy as np

from bench.common import demo_sequence, machine

PLACES = [(0.0, 0.0), (0.0, 1.6), (1.2, 2.4), (-1.0, 2.6), (1.9, -1.9), (-0.6, -1.6)]  # offsets (m) in the room


def _manifest(base, people):
    from pathlib import Path

    import yaml

    data = yaml.safe_load(Path(base).read_text())
    person = data.pop("human")
    data["humans"] = []
    for k in range(people):
        entry = dict(person, name=f"person_{k}")
        m = np.asarray(entry["model_to_world"], np.float64)
        m[:2, 3] += PLACES[k]
        entry["model_to_world"] = m.tolist()
        data["humans"].append(entry)
    path = Path(base).with_name(f"people_{people}.yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _grouped_people(base, frames):
    """#43: the people in one shapegroup (render/pathtrace/scene.PEOPLE_IN_GROUP) against flat
    meshes, same run: the path-tracing scene's update and the RGB time at 4 and 8 spp."""
    import render.pathtrace.scene as scene_module
    from render import FrameRenderer, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    out = {}
    default = scene_module.PEOPLE_IN_GROUP
    try:
        for grouped in (False, True):
            scene_module.PEOPLE_IN_GROUP = grouped
            for people in (1, 6):
                for spp in (4, 8):
                    assembler = SceneAssembler(load_sequence(_manifest(base, people)))
                    renderer = FrameRenderer(assembler, RenderSettings(width=320, height=240, spp=spp, denoise="none",
                                                                       progress=False, passes=("rgb",)))
                    camera = fixed_camera(assembler, 320, 240)
                    for t in range(frames):
                        renderer.render(t, camera)
                    tm = renderer.timings
                    out[f"{'group' if grouped else 'flat'}_{people}_people_{spp}spp"] = {
                        "rgb_scene_update_ms": float(np.median(tm.rgb_update[2:]) * 1e3),
                        "rgb_ms": float(np.median(tm.rgb[2:]) * 1e3)}
    finally:
        scene_module.PEOPLE_IN_GROUP = default
    return out


def _update_profile(base, frames):
    """#43: where a frame's update goes, per stage, for 1 and 6 people (medians, ms)."""
    import drjit as dr

    from render import FrameRenderer, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.engines.mitsuba_runtime import set_mesh_vertices
    from scenes.sequence.manifest import load_sequence

    out = {}
    for people in (1, 6):
        assembler = SceneAssembler(load_sequence(_manifest(base, people)))
        renderer = FrameRenderer(assembler, RenderSettings(width=320, height=240, spp=1, denoise="none",
                                                           progress=False, passes=("rgb", "depth", "instance")))
        camera = fixed_camera(assembler, 320, 240)
        renderer.render(0, camera)
        stages = {"pose_people_ms": [], "ray_scenes_set_frame_ms": [], "vertex_upload_ms": [],
                  "path_tracing_params_update_ms": []}
        for t in range(1, frames):
            assembler.forget_bodies()
            t0 = time.perf_counter()
            state = assembler.frame(t)
            t1 = time.perf_counter()
            renderer.ray_scenes.set_frame(t, state.surface.vertices, state.part_transforms)
            t2 = time.perf_counter()
            scene, crowd = renderer.rgb_scene, assembler.human_surface
            for k, meshes in enumerate(scene._people_shapes):
                rows = crowd.person_vertices[k]
                v, n = state.surface.vertices[rows], state.surface.normals[rows]
                for key, index in meshes:
                    set_mesh_vertices(scene.mi, scene.params, key, v if index is None else v[index],
                                      n if index is None else n[index])
            t3 = time.perf_counter()
            scene.params.update()
            dr.eval()
            t4 = time.perf_counter()
            for name, seconds in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                stages[name].append(seconds * 1e3)
        out[f"people_{people}"] = {k: float(np.median(v)) for k, v in stages.items()}
    return out


def run(frames=12):
    from render import FrameRenderer, RenderSettings, fixed_camera
    from annotate.contact import ContactAnnotator
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    base, _ = demo_sequence(frames)
    out = {"benchmark": "people", "frames": frames, "resolution": [320, 240],
           "update_profile": _update_profile(base, frames), "people_in_one_shapegroup": _grouped_people(base, frames)}
    for people in (1, 3, 6):
        assembler = SceneAssembler(load_sequence(_manifest(base, people)))
        settings = RenderSettings(width=320, height=240, spp=1, denoise="none", progress=False,
                                  passes=("rgb", "depth", "normal", "instance", "part", "contact"))
        renderer = FrameRenderer(assembler, settings)
        camera = fixed_camera(assembler, 320, 240)
        contact = None
        for t in range(frames):
            if contact is None:
                contact = np.zeros(sum(p.body_model.num_vertices for p in assembler.people), np.uint32)
            renderer.render(t, camera, contact)
        timings = renderer.timings
        annotator = ContactAnnotator(assembler)
        t0 = time.perf_counter()
        for t in range(frames):
            for person in assembler.people:
                annotator.frame(t, person)
        contact_s = (time.perf_counter() - t0) / frames
        out[f"people_{people}"] = {
            "update_ms": float(np.median(timings.update[2:]) * 1e3),
            "rgb_scene_update_ms": float(np.median(timings.rgb_update[2:]) * 1e3),
            "ground_truth_ms": float(np.median(timings.ground_truth[2:]) * 1e3),
            "contact_per_frame_ms": contact_s * 1e3,
            "triangles_of_people": int(len(assembler.human_surface.faces))}
    one = out["people_1"]
    for people in (3, 6):
        row = out[f"people_{people}"]
        row["update_ratio_to_1"] = row["update_ms"] / one["update_ms"]
        row["ground_truth_ratio_to_1"] = row["ground_truth_ms"] / one["ground_truth_ms"]
        row["contact_ratio_to_1"] = row["contact_per_frame_ms"] / one["contact_per_frame_ms"]
    return {**out, **machine()}
