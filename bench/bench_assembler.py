import time
from pathlib import Path

from bench.common import machine, scratch_dir

ROOM = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "trumans" / "room.glb"


def run():
    import yaml

    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    if not ROOM.is_file():
        return {"benchmark": "assembler_room", "skipped": f"{ROOM} not found"}
    folder = scratch_dir()
    manifest = folder / "s.yaml"
    manifest.write_text(yaml.safe_dump({"name": "room", "frames": 1, "static": [
        {"name": "room", "class": "other", "mesh": str(ROOM), "expand": True}]}))
    t0 = time.perf_counter()
    seq = load_sequence(manifest)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state = SceneAssembler(seq).frame(0)
    frame_s = time.perf_counter() - t0
    triangles = sum(len(p.faces) for i in seq.instances for p in i.parts)
    return {"benchmark": "assembler_room", "load_s": load_s, "frame_state_s": frame_s,
            "instances": len(seq.instances), "triangles": triangles, "parts": len(state.part_transforms), **machine()}
