"""#32: the per-frame cost of a rigged character (SMPL-X joints -> retarget -> skin every mesh)
against the SMPL-X body's own forward pass (vertices, joints, normals), on the demo's motion,
for the Mixamo fixture (7.4k vertices) and the Character Creator rig of TRUMANS (14k); and a
frame's scene update + ground truth (320x240, depth/instance/part, the RGB scene updated too)
with the body and with the CC character, on the demo and on the TRUMANS kitchen (333k-triangle
scene + carried chair + PartNet cabinet, bench/bench_batch_kitchen.py)."""
import time

import numpy as np

from bench.common import demo_sequence, machine

RIGS = {"mixamo_soldier": ("characters", "Soldier.glb"), "character_creator_trumans": ("trumans", "test.glb")}


def _per_frame(fn, frames, repeats=3):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for t in frames:
            fn(t)
        best = min(best, (time.perf_counter() - t0) / len(frames))
    return best


def run(frames=60):
    from pathlib import Path

    import yaml

    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    fixtures = Path(__file__).resolve().parents[2] / "shared" / "fixtures"
    manifest, _ = demo_sequence(frames)
    base = SceneAssembler(load_sequence(manifest))
    base.body(0)
    kwargs = lambda a, t: a.people[0].model_kwargs(a.people[0]._params(np.array([t])))  # noqa: E731
    body_s = _per_frame(lambda t: base.body_model.forward(**kwargs(base, t)), range(frames))
    out = {"benchmark": "character", "frames": frames, "body_vertices": base.body_model.num_vertices,
           "smplx_body_forward_ms": body_s * 1e3}
    for name, (folder, file) in RIGS.items():
        data = yaml.safe_load(Path(manifest).read_text())
        data["human"]["character"] = str(fixtures / folder / file)
        with_character = Path(manifest).with_name(f"{name}.yaml")
        with_character.write_text(yaml.safe_dump(data))
        assembler = SceneAssembler(load_sequence(with_character))
        assembler.posed_character([0])
        seconds = _per_frame(lambda t: assembler.posed_character([t]), range(frames))
        out[name] = {"vertices": sum(len(m.vertices) for m in assembler.character.meshes),
                     "pose_and_skin_ms": seconds * 1e3, "ratio_to_body_forward": seconds / body_s}
    out["frame_update_and_truth"] = {scene: _frame_costs(path, frames=12) for scene, path in
                                     (("demo", manifest), ("kitchen", _kitchen()))}
    return {**out, **machine()}


def _kitchen():
    from bench.bench_batch_kitchen import kitchen_dataset
    from bench.common import scratch_dir

    return kitchen_dataset(scratch_dir(), 30) / "kitchen" / "sequence.yaml"


def _frame_costs(manifest, frames):
    """Per-frame update and ground-truth seconds (median over frames 2..), body vs character."""
    from pathlib import Path

    import yaml

    from render import FrameRenderer, RenderSettings, fixed_camera
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    fixtures = Path(__file__).resolve().parents[2] / "shared" / "fixtures"
    data = yaml.safe_load(Path(manifest).read_text())
    data["human"]["character"] = str(fixtures / "trumans" / "test.glb")
    with_character = Path(manifest).with_name("with_cc_character.yaml")
    with_character.write_text(yaml.safe_dump(data))
    out = {}
    for name, path in (("body", manifest), ("character", with_character)):
        assembler = SceneAssembler(load_sequence(path))
        settings = RenderSettings(width=320, height=240, spp=1, passes=("rgb", "depth", "instance", "part"),
                                  denoise="none", progress=False)
        renderer = FrameRenderer(assembler, settings)
        camera = fixed_camera(assembler, 320, 240)
        for t in range(frames):
            renderer.render(t, camera)
        timings = renderer.timings
        out[name] = {"update_ms": float(np.median(timings.update[2:]) * 1e3),
                     "ground_truth_ms": float(np.median(timings.ground_truth[2:]) * 1e3)}
    out["update_ratio"] = out["character"]["update_ms"] / out["body"]["update_ms"]
    return out
