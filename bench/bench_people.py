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


def run(frames=12):
    from render import FrameRenderer, RenderSettings, fixed_camera
    from annotate.contact import ContactAnnotator
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    base, _ = demo_sequence(frames)
    out = {"benchmark": "people", "frames": frames, "resolution": [320, 240]}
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
