"""#32: the per-frame cost of a rigged character (SMPL-X joints -> retarget -> skin every mesh)
against the SMPL-X body's own forward pass (vertices, joints, normals), on the demo's motion,
for the Mixamo fixture (7.4k vertices) and the Character Creator rig of TRUMANS (14k)."""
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
    kwargs = lambda a, t: a._model_kwargs(a._params(np.array([t])))  # noqa: E731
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
    return {**out, **machine()}
