"""Contact + penetration per frame for the 10,475-vertex body against the demo scene (body
evaluation excluded), its scaling with the number of nearby objects, and agreement with an
exact float64 check (trimesh closest points and containment)."""
import time
from collections import defaultdict

import numpy as np

from bench.common import demo_sequence, machine


def _nearby(annotator, vertices, t, band):
    from annotate.contact import _world_box

    lo, hi = vertices.min(0) - band, vertices.max(0) + band
    count = set()
    for target in annotator.targets:
        wlo, whi = _world_box(target.instance.part_transforms(t)[target.part_index], *target.query.bounds)
        if not (np.any(wlo > hi) or np.any(whi < lo)):
            count.add(target.instance_id)
    return len(count)


def run(frames=120):
    import trimesh

    from annotate import penetration
    from annotate.contact import ContactAnnotator
    from scenes.assembler import SceneAssembler
    from scenes.conventions import transform_points
    from scenes.sequence.manifest import load_sequence

    manifest, _ = demo_sequence(frames)
    assembler = SceneAssembler(load_sequence(manifest))
    annotator = ContactAnnotator(assembler)
    bodies = assembler.bodies(range(frames))
    annotator.label(bodies[0].vertices, bodies[0].normals, 0)  # kernel compile
    per_frame, by_count = [], defaultdict(list)
    results = []
    t_all = time.perf_counter()
    for t, body in enumerate(bodies):
        t0 = time.perf_counter()
        result = annotator.label(body.vertices, body.normals, t)
        penetration.frame_stats(result.signed_distance)
        dt = time.perf_counter() - t0
        per_frame.append(dt)
        results.append(result)
        by_count[_nearby(annotator, body.vertices, t, annotator.config.distance_threshold)].append(dt)
    fps = frames / (time.perf_counter() - t_all - 0)  # includes the small nearby-count bookkeeping
    # Exact float64 reference on every 20th frame, over vertices within 5 cm of some object.
    agree, checked = 0, 0
    cfg = annotator.config
    for t in range(0, frames, 20):
        body = bodies[t]
        v = body.vertices.astype(np.float64)
        n = body.normals.astype(np.float64)
        ref = np.zeros(len(v), bool)
        relevant = np.zeros(len(v), bool)
        for inst in assembler.instances:
            for part, m in zip(inst.parts, inst.part_transforms(t)):
                mesh = trimesh.Trimesh(transform_points(m, part.vertices), part.faces, process=False)
                for piece in mesh.split(only_watertight=False):
                    lo, hi = piece.bounds
                    near = np.all((v > lo - 0.05) & (v < hi + 0.05), axis=1)
                    if not near.any():
                        continue
                    closest, dist, _ = trimesh.proximity.closest_point(piece, v[near])
                    inside = piece.contains(v[near]) if piece.is_watertight else np.zeros(near.sum(), bool)
                    vec = closest - v[near]
                    cos = np.einsum("ij,ij->i", n[near], vec) / np.maximum(np.linalg.norm(vec, axis=1), 1e-12)
                    hit = inside | ((dist <= cfg.distance_threshold) & (cos > np.cos(np.radians(cfg.angle_threshold_deg))))
                    ref[near] |= hit
                    relevant[near] |= dist < 0.05
        agree += int((results[t].contact == ref)[relevant].sum())
        checked += int(relevant.sum())
    return {"benchmark": "contact", "frames": frames, "vertices": len(bodies[0].vertices), "fps": fps,
            "target_fps": 100, "ms_per_frame": 1000 * float(np.mean(per_frame)),
            "ms_by_nearby_objects": {str(k): 1000 * float(np.mean(v)) for k, v in sorted(by_count.items())},
            "frames_by_nearby_objects": {str(k): len(v) for k, v in sorted(by_count.items())},
            "agreement_with_float64_trimesh": agree / max(checked, 1), "vertices_checked": checked,
            "pieces": len(annotator.targets), **machine()}
