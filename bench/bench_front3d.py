"""#41: a 3D-FRONT house of 100 furniture pieces and ~1 M triangles, read unchanged: load time
(cold: every model read; warm: the process's model cache), the models held once, and the
per-frame update and ground truth at 320x240 against the same person in the test house with
no furniture added (baseline in the same run: static furniture should cost nothing per frame).

The house is the tests' two-room house (tests/front3d_house.py) with 100 more pieces that
reference 50 models of 10,240 triangles each (twice each) (two subdivided icospheres, textured).
"""
import time

import numpy as np
import yaml

from bench.common import demo_sequence, machine, rss_mib, scratch_dir

MODELS, PIECES = 50, 100  # each model referenced twice, as pieces repeat in a real house


def _write_model(folder, k):
    import trimesh
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    a = trimesh.creation.icosphere(subdivisions=4, radius=0.25)
    b = trimesh.creation.icosphere(subdivisions=4, radius=0.15)
    b.apply_translation([0.3 + 0.01 * k, 0.2, 0.0])
    mesh = trimesh.util.concatenate([a, b])
    mesh.apply_translation([0, 0.25, 0])  # standing on y = 0 (Y up, as 3D-FUTURE)
    v = mesh.vertices
    uv = np.column_stack([np.arctan2(v[:, 2], v[:, 0]) / (2 * np.pi) + 0.5, v[:, 1] / 0.6])
    lines = ["mtllib model.mtl", "usemtl m"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {s:.6f} {t:.6f}" for s, t in uv]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in mesh.faces]
    (folder / "raw_model.obj").write_text("\n".join(lines) + "\n")
    (folder / "model.mtl").write_text("newmtl m\nKd 0.7 0.7 0.7\nKe 0.5 0.5 0.5\n")
    Image.fromarray(np.full((64, 64, 3), 40 + 4 * k, np.uint8)).save(folder / "texture.png")
    return len(mesh.faces)


def _house(root, with_furniture):
    from tests.front3d_house import ROOMS, write_house

    rng = np.random.default_rng(7)
    triangles = [0]

    def add_pieces(doc):
        models = root / "3D-FUTURE-model"
        for k in range(MODELS):
            jid = f"bench-model-{k:02d}"
            triangles[0] += _write_model(models / jid, k)
            doc["furniture"].append({"uid": f"b{k}/model", "jid": jid, "category": "Armchair", "valid": True})
        rooms = doc["scene"]["room"]
        for n in range(PIECES):
            r = n % len(rooms)
            (x0, y0), (x1, y1) = ROOMS[rooms[r]["instanceid"]]
            x, y = rng.uniform(x0 + 0.4, x1 - 0.4), rng.uniform(y0 + 0.4, y1 - 0.4)
            yaw = rng.uniform(0, 2 * np.pi)
            rooms[r]["children"].append({"ref": f"b{n % MODELS}/model", "instanceid": f"furniture/b{n}",
                                         "pos": [x, 0.0, -y], "rot": [0, np.sin(yaw / 2), 0, np.cos(yaw / 2)],
                                         "scale": [1, 1, 1]})

    return write_house(root, edit=add_pieces if with_furniture else None), triangles[0]


def _manifest(folder, house, demo):
    from scenes.sequence.manifest import absolute_paths

    data = yaml.safe_load(demo.read_text())
    absolute_paths(data, demo.parent)
    manifest = {"format": data["format"], "name": "house_bench", "fps": data["fps"], "frames": data["frames"],
                "human": data["human"],
                "scene": {"front3d": str(house), "models": str(house.parent / "3D-FUTURE-model"),
                          "textures": str(house.parent / "3D-FRONT-texture")}}
    path = folder / "sequence.yaml"
    path.write_text(yaml.safe_dump(manifest))
    return path


def _per_frame(assembler, frames):
    from render import FrameRenderer, RenderSettings
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at

    camera = PinholeCamera(intrinsics_from_fov(320, 240, 70.0), look_at([-2.2, -1.8, 1.5], [0.0, 0.0, 0.9]), 320, 240)
    settings = RenderSettings(width=320, height=240, progress=False, passes=("depth", "normal", "instance", "semantic"))
    t0 = time.perf_counter()
    renderer = FrameRenderer(assembler, settings)
    build = time.perf_counter() - t0
    renderer.render(0, camera)  # warm-up: kernel compilation
    renderer.timings.__init__()
    for t in range(1, frames):
        renderer.render(t, camera)
    tm = renderer.timings
    return {"scene_build_s": build, "update_ms": 1000 * float(np.median(tm.update)),
            "ground_truth_ms": 1000 * float(np.median(tm.ground_truth))}


def run(frames=24):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    demo, _ = demo_sequence(frames)
    root = scratch_dir("hsi-front3d-")
    results = {}
    for label, furnished in (("baseline_house_without_the_100_pieces", False), ("house_100_pieces", True)):
        folder = root / label
        house, model_triangles = _house(folder / "download", furnished)
        manifest = _manifest(folder, house, demo)
        rss0 = rss_mib()
        t0 = time.perf_counter()
        sequence = load_sequence(manifest)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        load_sequence(manifest)
        warm = time.perf_counter() - t0
        static = sum(len(p.faces) for i in sequence.instances if not i.dynamic for p in i.parts)
        furniture = [i for i in sequence.instances if "jid" in i.attributes]
        distinct = {id(p.vertices) for i in furniture for p in i.parts}
        results[label] = {"static_triangles": static, "furniture_pieces": len(furniture),
                          "distinct_models_in_memory": len(distinct), "load_cold_s": cold, "load_warm_s": warm,
                          "rss_after_load_mib": rss_mib() - rss0,
                          **_per_frame(SceneAssembler(sequence), frames)}
    base, house = results["baseline_house_without_the_100_pieces"], results["house_100_pieces"]
    return {"benchmark": "front3d_house", "resolution": [320, 240], "cases": results,
            "update_ratio_to_baseline": house["update_ms"] / base["update_ms"],
            "ground_truth_ratio_to_baseline": house["ground_truth_ms"] / base["ground_truth_ms"],
            "targets": {"load_cold_s": "seconds", "update_ratio_max": "~1 (static furniture costs nothing per frame)"},
            **machine()}
