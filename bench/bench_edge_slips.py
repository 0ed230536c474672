"""The ground truth's second look at pixels whose ray may have slipped between two triangles
sharing an edge (render/truth/edge_leaks.py): its cost against the plain cast, in the same run,
on the demo and the TRUMANS kitchen at 640x480, and how many pixels it cast again and mended."""
import time

import numpy as np

from bench.bench_scale import scale_manifest
from bench.common import demo_sequence, machine

FRAMES = 24


def _measure(manifest, frames):
    import render.truth.passes as passes
    from render import fixed_camera
    from render.truth.edge_leaks import slip_candidates
    from scenes.assembler import SceneAssembler
    from scenes.engines.ray_scenes import RayScenes
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(manifest))
    scenes = RayScenes(assembler)
    camera = fixed_camera(assembler, 640, 480)
    step = max(1, assembler.frames // frames)
    times = {"mended": [], "plain": []}
    candidates = mended = 0
    plain_cast = passes._cast_vectorised
    for t in range(0, step * frames, step):
        scenes.set_frame(t)
        R = camera.world_to_camera[:3, :3]
        for kind in ("plain", "mended", "plain", "mended"):  # interleaved: the machine's drift falls on both
            start = time.perf_counter()
            cast = (passes._cast_mended if kind == "mended" else plain_cast)(scenes, camera, R)
            times[kind].append(time.perf_counter() - start)
            if kind == "mended":
                fixed = cast
            else:
                plain = cast
        candidates += len(slip_candidates(plain[1], camera.height, camera.width))
        mended += int((plain[1] != fixed[1]).sum())
    pixels = camera.width * camera.height * frames
    plain_ms, mended_ms = (float(np.median(times[k]) * 1e3) for k in ("plain", "mended"))
    return {"cast_ms": plain_ms, "cast_and_second_look_ms": mended_ms, "ratio": mended_ms / plain_ms,
            "candidates_share": candidates / pixels, "mended_pixels": mended, "pixels": pixels}


def run(frames=FRAMES):
    demo, _ = demo_sequence(120)
    return {"benchmark": "edge_slips", "frames": frames, "resolution": [640, 480],
            "demo": _measure(demo, frames), "kitchen": _measure(scale_manifest(120), frames), **machine()}
