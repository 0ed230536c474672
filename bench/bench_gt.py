"""Ground-truth passes alone (no RGB) on the demo at 640x480, per-frame update and writing included."""
import time
from pathlib import Path

import numpy as np

from bench.common import demo_sequence, machine, scratch_dir


def run(frames=120):
    from annotate.contact import ContactAnnotator
    from render import FrameRenderer, FrameWriter, RenderSettings, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(120)
    assembler = SceneAssembler(load_sequence(manifest))
    settings = RenderSettings(width=640, height=480, progress=False,
                              passes=("depth", "normal", "instance", "semantic", "contact"))  # the list
    cameras, _ = plan_cameras(assembler, settings)
    annotator = ContactAnnotator(assembler)
    t0 = time.perf_counter()
    contacts = {t: np.maximum(annotator.frame(t).instance, 0).astype(np.uint32) for t in range(frames)}
    contact_s = time.perf_counter() - t0
    renderer = FrameRenderer(assembler, settings)
    writer = FrameWriter(settings.output, timings=renderer.timings.write)
    out = scratch_dir()
    renderer.render(0, cameras[0], contacts[0])  # warm-up
    renderer.timings.__init__()
    t0 = time.perf_counter()
    for t in range(frames):
        _, gt = renderer.render(t, cameras[t], contacts[t])
        writer.write(out, t, None, gt)
    writer.flush()
    total = time.perf_counter() - t0
    split = {k: v["mean_s"] for k, v in renderer.timings.summary().items() if k != "rgb"}
    return {"benchmark": "gt_passes", "frames": frames, "resolution": [640, 480], "fps": frames / total,
            "target_fps": 8, "split_mean_s": split, "contact_labels_fps": frames / contact_s, **machine()}
