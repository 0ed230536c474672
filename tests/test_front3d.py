"""3D-FRONT houses read unchanged (`scene: {front3d, models, textures, rooms}`): furniture by the
toolbox's formula and one proper turn to z-up, architecture per room and kind, classes and the
original names in labels.json, lamps and rooms as lights, skipped models, and the demo motion
rendered in the house with drawn people on its floor.

The house is written by tests/front3d_house.py from the format's facts. Independent truth:
scipy's quaternion rotation (scalar last) applied to the OBJ's own vertices, trimesh's signed
volume and containment, and trimesh's Embree cast of the assembled world."""
import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from tests.conftest import write_yaml, zero_motion
from tests.front3d_house import BEDROOM, CHAIRS, CHIRAL, FLOOR_UV_TRANSFORM, HEIGHT, LIVING, ROOMS, WARDROBE, write_house

ROOT = Path(__file__).resolve().parents[1]
W, H = 96, 72


def house_manifest(demo_manifest, folder, rooms=None, people=0, name="house_demo", edit=None):
    """The demo's person (its motion and model) in the test house, nothing else of the demo's
    (edit: a change to the house JSON, tests/front3d_house.write_house)."""
    from scenes.sequence.manifest import absolute_paths

    folder = Path(folder)
    house = write_house(folder / "download", edit=edit)
    data = yaml.safe_load(demo_manifest.read_text())
    absolute_paths(data, demo_manifest.parent)
    manifest = {"format": data["format"], "name": name, "fps": data["fps"], "frames": data["frames"],
                "human": data["human"],
                "scene": {"front3d": str(house), "models": str(folder / "download" / "3D-FUTURE-model"),
                          "textures": str(folder / "download" / "3D-FRONT-texture")}}
    if rooms is not None:
        manifest["scene"]["rooms"] = rooms
    if people:
        manifest["variation"] = {"people": {"count": [people, people], "motions": data["human"]["motion"],
                                            "motion_format": "smplx", "up": "y", "tries": 400}}  # the demo motion is y-up
    path = folder / "sequence.yaml"
    write_yaml(path, manifest)
    return path


@pytest.fixture(scope="module")
def house(demo_manifest, tmp_path_factory):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    path = house_manifest(demo_manifest, tmp_path_factory.mktemp("house"))
    return path, SceneAssembler(load_sequence(path))


def _obj_vertices(path):
    """The OBJ's `v` lines, read without trimesh (an independent reading of the model)."""
    return np.array([[float(x) for x in line.split()[1:4]] for line in Path(path).read_text().splitlines()
                     if line.startswith("v ")])


def _toolbox(vertices, pos, rot, scale):
    """The dataset toolbox's transform_v, then the z-up turn (x, y, z) -> (x, -z, y)."""
    house = np.asarray(pos) + Rotation.from_quat(rot).apply(np.asarray(scale) * vertices)  # scipy: [x, y, z, w]
    return np.stack([house[:, 0], -house[:, 2], house[:, 1]], 1)


def _chairs(assembler):
    return [i for i in assembler.instances if i.attributes.get("jid") == CHIRAL]


def test_furniture_follows_the_toolbox_formula_and_keeps_its_handedness(house):
    """Every vertex of the three chairs within 1e-6 m of the toolbox formula + the z-up turn;
    each chair's signed volume positive (a reflection, as the y/z swap, would make it negative)
    and its scale's determinant times the model's; the model read once and shared."""
    manifest, assembler = house
    model = manifest.parent / "download" / "3D-FUTURE-model" / CHIRAL / "raw_model.obj"
    obj = _obj_vertices(model)
    chairs = _chairs(assembler)
    assert len(chairs) == 3
    read = trimesh.load(model, force="mesh", process=False)
    model_volume = read.volume
    assert read.is_winding_consistent and model_volume > 0  # a closed, oriented solid: its volume is its sign
    worlds = {}
    for inst, part, vertices in assembler.world_parts(0):
        worlds.setdefault(inst.id, []).append((part, vertices))
    for inst, (pos, rot, scale) in zip(chairs, CHAIRS):
        (part, vertices), = worlds[inst.id]
        # trimesh keeps the OBJ's order here (process=False, one material): match it by position
        expected = _toolbox(part.vertices, pos, rot, scale)
        assert np.abs(vertices - expected).max() < 1e-6
        order = [int(np.argmin(np.linalg.norm(obj - v, axis=1))) for v in part.vertices]
        np.testing.assert_allclose(part.vertices, obj[order], atol=1e-9)  # the file's own vertices
        volume = trimesh.Trimesh(vertices, part.faces, process=False).volume
        assert volume > 0
        assert volume == pytest.approx(model_volume * np.prod(scale), rel=1e-6)
    assert all(c.parts[0] is chairs[0].parts[0] for c in chairs)  # one model in memory


def test_architecture_is_one_instance_per_room_and_kind_with_its_materials(house):
    """floor, ceiling, wall, door and window (class other) of the bedroom, floor/ceiling/wall of
    the living room; the floor's texture by its URL's folder, its UVs through the UVTransform's
    2x2 block; colours /255 as sRGB; the window's missing texture leaves its colour."""
    import colour

    _, assembler = house
    arch = {(i.attributes["room"], i.attributes["kind"]): i for i in assembler.instances if "kind" in i.attributes}
    assert set(arch) == {(BEDROOM, k) for k in ("floor", "ceiling", "wall", "door", "window")} | \
        {(LIVING, k) for k in ("floor", "ceiling", "wall")}
    assert {k: i.class_name for (r, k), i in arch.items() if r == BEDROOM} == \
        {"floor": "floor", "ceiling": "ceiling", "wall": "wall", "door": "door", "window": "other"}
    floor = arch[(BEDROOM, "floor")].parts[0]
    (x0, y0), (x1, y1) = ROOMS[BEDROOM]
    np.testing.assert_allclose(np.sort(floor.vertices[:, :2], axis=0)[[0, -1]], [[x0, y0], [x1, y1]], atol=1e-12)
    m = np.reshape(FLOOR_UV_TRANSFORM, (3, 3))[:2, :2]
    np.testing.assert_allclose(floor.uv, floor.vertices[:, :2] @ m.T, atol=1e-9)
    assert floor.material.texture is not None and floor.material.texture.shape == (8, 8, 3)
    walls = arch[(BEDROOM, "wall")]
    assert len(walls.parts) == 1 and len(walls.parts[0].faces) == 8  # four walls, one part, not slivers
    assert walls.parts[0].material.texture is not None                # by the material's jid
    window = arch[(BEDROOM, "window")].parts[0].material
    assert window.texture is None
    expected = colour.cctf_decoding(np.array([160, 190, 220]) / 255.0, function="sRGB")
    np.testing.assert_allclose(window.base_color, expected, atol=1e-6)
    ceiling = arch[(BEDROOM, "ceiling")].parts[0]
    assert ceiling.uv is None and np.allclose(ceiling.vertices[:, 2], HEIGHT)


def test_classes_labels_lights_and_skipped_models(house, demo_manifest, tmp_path, caplog):
    """Categories mapped (Armchair -> rigid_chair, Dining Table -> table, Pendant Lamp -> light)
    and kept with the jid in labels.json; the MTL's Ke/Tf make no emitter; the lamp a point
    light under it, the lamp-less living room an area light under its ceiling's centre; the
    invalid, missing and unreadable models one warning with their count and jids."""
    from scenes.sequence.manifest import load_sequence

    _, assembler = house
    labels = assembler.sequence.labels()["instances"]
    by_jid = {v["jid"]: v for v in labels.values() if "jid" in v}
    assert by_jid[CHIRAL]["class"] == "rigid_chair" and by_jid[CHIRAL]["category"] == "Armchair"
    assert by_jid["glow-table-0004"] == {**by_jid["glow-table-0004"], "class": "table", "category": "Dining Table",
                                         "room": LIVING}
    assert by_jid["lamp-0005"]["class"] == "light"
    table = next(i for i in assembler.instances if i.attributes.get("jid") == "glow-table-0004")
    assert table.emission is None and table.parts[0].material.texture is None
    lights = assembler.sequence.manifest.lights
    point = [light for light in lights if light.type == "point"]
    area = [i for i in assembler.instances if i.emission is not None]
    assert len(point) == 1 and point[0].center == pytest.approx((-0.5, 0.0, 2.3 - 0.15))
    assert len(area) == 1
    centre = area[0].world_from_object[:3, 3]
    (x0, y0), (x1, y1) = ROOMS[LIVING]
    np.testing.assert_allclose(centre, [(x0 + x1) / 2, (y0 + y1) / 2, HEIGHT - 0.02], atol=1e-9)
    caplog.set_level(logging.WARNING)
    load_sequence(house_manifest(demo_manifest, tmp_path))
    skipped = [r.getMessage() for r in caplog.records if "skipped" in r.getMessage()]
    assert len(skipped) == 1
    assert "3 furniture piece(s) skipped (1 not valid, 1 missing, 1 unreadable)" in skipped[0]
    assert all(j in skipped[0] for j in ("invalid-0002", "missing-0003", "corrupt-0006"))


def test_rooms_lists_type_size_and_furniture(house):
    manifest, _ = house
    cmd = [sys.executable, "-m", "render.cli", "rooms", str(manifest.parent / "download" / "house.json")]
    table = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert table.returncode == 0, table.stderr
    assert BEDROOM in table.stdout and "MasterBedroom" in table.stdout and "4.00 x 3.50" in table.stdout
    rows = json.loads(subprocess.run(cmd + ["--json"], capture_output=True, text=True, cwd=ROOT, timeout=120).stdout)
    assert [(r["room"], r["furniture"], r["floor_area_m2"]) for r in rows] == [(BEDROOM, 6, 14.0), (LIVING, 2, 13.58)]  # valid pieces; 4.0 x 3.5 and 3.88 x 3.5 m


def test_one_room_and_a_motion_off_its_floor(demo_manifest, tmp_path, caplog):
    """rooms: [LIVING] loads that room alone; the demo's motion (in the bedroom) is one warning
    naming its file."""
    from scenes.sequence.manifest import load_sequence

    caplog.set_level(logging.WARNING)
    sequence = load_sequence(house_manifest(demo_manifest, tmp_path, rooms=[LIVING]))
    assert {i.attributes.get("room") for i in sequence.instances if i.emission is None} == {LIVING}
    off = [r.getMessage() for r in caplog.records if "leaves the room's floor" in r.getMessage()]
    assert len(off) == 1 and "motion.npz" in off[0]


def test_a_motion_through_a_wall_is_one_warning(demo_manifest, tmp_path, caplog):
    """Both rooms: a root that jumps from the bedroom to the living room between two frames stays
    over the floors on every frame, but its path meets the shared wall: one warning naming the
    motion and the frames. The demo's motion, inside the bedroom, gets none."""
    from scenes.sequence.manifest import load_sequence

    caplog.set_level(logging.WARNING)
    manifest = house_manifest(demo_manifest, tmp_path)
    data = yaml.safe_load(manifest.read_text())
    load_sequence(manifest)
    assert not [r for r in caplog.records if "through a wall" in r.getMessage() or "leaves the room" in r.getMessage()]

    frames = data["frames"]
    half = frames // 2
    transl = np.zeros((frames, 3))
    transl[:half, :2] = (0.5, 0.0)                                   # the bedroom: x < 1.5
    transl[half:, :2] = (ROOMS[LIVING][0][0] + 0.7, 0.0)             # the living room, past the 12 cm wall
    np.savez(tmp_path / "jump.npz", **zero_motion(frames, transl=transl))
    data["human"].update(motion=str(tmp_path / "jump.npz"), motion_format="smplx", model_to_world=np.eye(4).tolist())
    data["human"].pop("frame_start", None)
    write_yaml(manifest, data)
    caplog.clear()
    load_sequence(manifest)
    walls = [r.getMessage() for r in caplog.records if "through a wall" in r.getMessage()]
    assert len(walls) == 1 and "jump.npz" in walls[0] and f"frames {half - 1}-{half}" in walls[0], walls
    assert not [r for r in caplog.records if "leaves the room's floor" in r.getMessage()]


@pytest.mark.parametrize("linked", ["folder", "file"])
def test_a_model_linked_out_of_the_download_is_refused(demo_manifest, tmp_path, linked):
    """A model folder, or its raw_model.obj, that is a link to somewhere outside 3D-FUTURE-model is
    one error naming the house and the piece's jid (never read)."""
    import shutil

    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    manifest = house_manifest(demo_manifest, tmp_path)
    folder = tmp_path / "download" / "3D-FUTURE-model" / CHIRAL
    outside = tmp_path / "elsewhere"
    if linked == "folder":
        shutil.move(folder, outside)
        folder.symlink_to(outside, target_is_directory=True)
    else:
        outside.mkdir()
        shutil.move(folder / "raw_model.obj", outside / "raw_model.obj")
        (folder / "raw_model.obj").symlink_to(outside / "raw_model.obj")
    with pytest.raises(InputError, match=r"lies outside its folder") as error:
        load_sequence(manifest)
    assert "house.json" in str(error.value) and ".jid" in str(error.value)


@pytest.fixture(scope="module")
def rendered(demo_manifest, tmp_path_factory):
    """The demo motion in the house with two drawn people, B.7's camera, three frames."""
    from render import RenderSettings, render_sequence
    from render.pipeline.sequence import load_varied

    folder = tmp_path_factory.mktemp("house_render")
    manifest = house_manifest(demo_manifest, folder, people=2)
    settings = RenderSettings(width=W, height=H, spp=1, denoise="none", progress=False, video=False,
                              passes=("rgb", "depth", "instance", "semantic"))
    assembler, _, _ = load_varied(manifest, settings)
    out = folder / "out"
    render_sequence(manifest, out, settings, frames=[0, 15, 30], assembler=assembler)
    return out, assembler


def test_rendered_ids_and_depth_match_an_independent_cast(rendered):
    from render import read_exr
    from tests.test_camera_effects import opencv_pixel_rays  # noqa: F401  (the independent pixel rays)
    from tests.test_people import _camera, _independent_cast

    out, assembler = rendered
    labels = json.loads((out / "labels.json").read_text())["instances"]
    assert any(v.get("jid") == CHIRAL for v in labels.values())
    for t in (0, 15, 30):
        gt = read_exr(out / "exr" / f"{t:06d}.exr")
        instance, depth, _, _, clear, _, _ = _independent_cast(assembler, t, _camera(out, t))
        ours = gt["instance"].astype(np.int64).ravel()
        assert clear.sum() > 0.8 * W * H
        np.testing.assert_array_equal(ours[clear], instance[clear])
        np.testing.assert_allclose(gt["depth.Z"].ravel()[clear], depth[clear], rtol=1e-5)
        seen = {labels[str(i)]["class"] for i in np.unique(ours[clear]) if i}
        assert {"floor", "wall", "human"} <= seen


def test_people_stand_on_the_floor_and_cameras_stay_in_the_room(rendered):
    """The two drawn people's lowest vertex on a room's floor on every frame, their feet over
    it; every camera of B.7's plan inside the house's rooms and outside every piece of furniture."""
    from camera.pinhole import load_cameras

    out, assembler = rendered
    assert len(assembler.people) == 3
    for person in assembler.people[1:]:
        bodies = person.bodies(range(person.frames))
        lowest = np.array([b.vertices[:, 2].min() for b in bodies])
        assert np.abs(lowest).max() < 0.05 + 1e-6, person.name
        pelvis = np.array([b.joints[0, :2] for b in bodies])
        assert ((pelvis[:, 0] > -2.5) & (pelvis[:, 0] < 5.5) & (pelvis[:, 1] > -2) & (pelvis[:, 1] < 1.5)).all()
    cameras, _ = load_cameras(out / "camera.json")
    centres = np.array([c.center for c in cameras])
    assert ((centres[:, 0] > -2.5) & (centres[:, 0] < 5.5) & (centres[:, 1] > -2.0) & (centres[:, 1] < 1.5)).all()
    assert ((centres[:, 2] > 0) & (centres[:, 2] < HEIGHT)).all()
    for inst in assembler.instances:
        if "jid" in inst.attributes:
            world = [v for i, _, v in assembler.world_parts(0) if i.id == inst.id][0]
            mesh = trimesh.Trimesh(world, inst.parts[0].faces, process=False)
            assert not mesh.contains(centres).any(), inst.name


def test_variation_draws_a_room_per_sequence_and_leaves_the_other_draws(demo_manifest, tmp_path):
    """variation.scenes: each seed draws a house's room (recorded in the draw; the sequence
    then holds that room alone); the camera's draw is the same with or without it; a pattern
    no room matches is one error naming the field."""
    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.manifest_schema import VariationSpec
    from scenes.sequence.variation import vary

    manifest = house_manifest(demo_manifest, tmp_path)
    sequence = load_sequence(manifest)
    download = tmp_path / "download"
    scenes = {"houses": [str(download)], "models": str(download / "3D-FUTURE-model"),
              "textures": str(download / "3D-FRONT-texture")}
    camera = {"fov_deg": [40.0, 80.0]}
    drawn_rooms = set()
    for seed in range(6):
        varied, drawn = vary(sequence, VariationSpec.model_validate({"scenes": scenes, "camera": camera}), seed)
        room = drawn["scene"]["room"]
        drawn_rooms.add(room)
        assert {i.attributes.get("room") for i in varied.instances if i.emission is None} == {room}
        _, plain = vary(sequence, VariationSpec.model_validate({"camera": camera}), seed)
        assert plain["camera"] == drawn["camera"]
    assert drawn_rooms == {BEDROOM, LIVING}
    _, drawn = vary(sequence, VariationSpec.model_validate({"scenes": {**scenes, "rooms": ["living*"]}}), 0)
    assert drawn["scene"]["room"] == LIVING
    with pytest.raises(InputError, match="variation.scenes.rooms"):
        vary(sequence, VariationSpec.model_validate({"scenes": {**scenes, "rooms": ["Kitchen*"]}}), 0)


def test_camera_proposals_stay_inside_the_walls_and_out_of_the_wardrobe(house):
    """B.7's ring in the bedroom: every valid proposal inside the room (walls pulled in) and
    outside every piece of furniture, among them the proposals whose full-radius ring point
    falls inside the wardrobe (pulled in front of it, not left inside where it would see nothing)."""
    from camera.human_frame import ring_positions
    from camera.planner import plan_sequence

    _, assembler = house
    result = plan_sequence(assembler)
    plan, cfg = result.plan, result.plan["config"]
    keyframes = np.asarray(plan["keyframes"])
    angles, radius, valid = (np.asarray(plan[k]) for k in ("proposal_angles", "proposal_radius", "valid"))
    origin, facing = result.origin[keyframes], result.facing[keyframes]
    eyes = ring_positions(origin, facing, angles, radius, cfg["camera_height"])[valid]
    unpulled = ring_positions(origin, facing, angles, cfg["radius"], cfg["camera_height"])[valid]
    (x0, y0), (x1, y1) = ROOMS[BEDROOM]
    assert ((eyes[:, 0] > x0) & (eyes[:, 0] < x1) & (eyes[:, 1] > y0) & (eyes[:, 1] < y1)).all()
    worlds = {inst.id: v for inst, _, v in assembler.world_parts(0)}
    wardrobe_hit = 0
    for inst in assembler.instances:
        if "jid" not in inst.attributes:
            continue
        mesh = trimesh.Trimesh(worlds[inst.id], inst.parts[0].faces, process=False)
        assert not mesh.contains(eyes).any(), inst.name
        if inst.attributes["jid"] == WARDROBE:
            wardrobe_hit = int(mesh.contains(unpulled).sum())
    assert wardrobe_hit > 0  # the wardrobe stood on the ring: the test saw the pull-in work
