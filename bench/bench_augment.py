"""B.5 augmentation on real chair geometry (the two TRUMANS chairs, carried with the right hand
on the seat): fraction of the original hand-contact vertices still in contact after scaling,
from a re-annotation, for scales 0.8-1.3 (target >= 90 %), with each fix switched off in turn."""
import time
from pathlib import Path

from bench.common import demo_sequence, machine, scratch_dir

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "trumans" / "objects"
SCALES = (0.8, 0.9, 1.1, 1.2, 1.3)
VARIANTS = {"full": {}, "no_orientation_keep": {"keep_orientation": False}, "no_refine": {"refine": False},
            "neither": {"keep_orientation": False, "refine": False}}


def run(frames=12):
    from annotate.augment.pipeline import augment_sequence
    from tests.carried_chair import write_carried_chair

    manifest, _ = demo_sequence(80)
    root = scratch_dir("hsi-bench-augment-")
    out = {}
    t0 = time.perf_counter()
    for chair in ("office_chair.obj", "kitchen_chair_1.obj"):
        sequence = write_carried_chair(manifest, FIXTURES / chair, root / chair, frames=frames, start=40)
        for variant, options in VARIANTS.items():
            for scale in SCALES if variant == "full" else (0.8, 1.3):
                _, report = augment_sequence(sequence, "chair", root / f"{chair}_{variant}_{scale}", scale=scale, **options)
                out.setdefault(chair, {}).setdefault(variant, {})[str(scale)] = round(report["contact_kept"]["kept_fraction"], 4)
    worst = min(v for chair in out.values() for v in chair["full"].values())
    return {"benchmark": "augment_contact", "frames": frames, "kept_fraction": out, "worst_full": worst,
            "target_min": 0.9, "elapsed_s": time.perf_counter() - t0, **machine()}
