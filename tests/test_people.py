"""Several people in one scene (`humans:`): each person its own instance in every ground-truth
channel and label, person–person contact, placement of extra people without collisions, the
exports per person, and one-person manifests unchanged.

Two real motions share the demo room: the AMASS SMPL+H fixture and the TRUMANS segment, placed
side by side with one half behind the other from a fixed camera. Everything is checked against
independent truth: trimesh's Embree casts of the posed meshes, a numpy projection, brute-force
vertex distances, trimesh's containment and closest points."""
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
import yaml

from pathlib import Path

from tests.conftest import FIXTURES, needs, write_yaml

ROOT = Path(__file__).resolve().parents[1]

AMASS = FIXTURES / "amass" / "amass_sample.npz"
SEGMENT = FIXTURES / "trumans" / "2023-02-12@22-16-01_smplx_results.pkl"
pytestmark = needs(AMASS, SEGMENT, FIXTURES / "trumans" / "test.glb")
W, H = 160, 120
FRAMES = 8
PASSES = ("rgb", "depth", "normal", "instance", "semantic", "contact", "part", "alpha", "body_correspondence",
          "amodal", "flow")


def _standing(manifest, name, xy, heading_deg=0.0):
    """model_to_world placing person `name` of `manifest` with its frame-0 pelvis over xy,
    turned by heading about z, its lowest vertex on the floor (z = 0)."""
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    data = yaml.safe_load(manifest.read_text())
    entry = next(p for p in data["humans"] if p["name"] == name)
    base = np.asarray(entry.get("model_to_world", np.eye(4).tolist()), np.float64)
    person = SceneAssembler(load_sequence(manifest)).person(name)
    body = person.bodies(range(person.frames))
    c, s = np.cos(np.radians(heading_deg)), np.sin(np.radians(heading_deg))
    turn = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    pelvis = body[0].joints[0].astype(np.float64)
    move = np.eye(4)
    move[:3, 3] = [xy[0], xy[1], -min(float(b.vertices[:, 2].min()) for b in body)]
    recentre = np.eye(4)
    recentre[:2, 3] = -pelvis[:2]
    return (move @ turn @ recentre @ base).tolist()


@pytest.fixture(scope="module")
def two_people(tmp_path_factory):
    """(manifest, out, assembler): the demo room with the AMASS and TRUMANS people, rendered
    from a fixed camera that sees the TRUMANS person half behind the AMASS one."""
    from camera.pinhole import PinholeCamera, cameras_json, intrinsics_from_fov, look_at
    from render import RenderSettings, render_sequence
    from scenes.assembler import SceneAssembler
    from scenes.conventions import Y_UP_TO_Z_UP
    from scenes.demo import write_demo_sequence
    from scenes.io_utils import write_json
    from scenes.sequence.manifest import load_sequence

    root = tmp_path_factory.mktemp("people")
    manifest = write_demo_sequence(root / "demo", frames=FRAMES)
    data = yaml.safe_load(manifest.read_text())
    demo = data.pop("human")
    data.pop("actions", None)
    data["humans"] = [
        {"name": "amass", "model": demo["model"], "motion": str(AMASS)},
        {"name": "trumans", "model": demo["model"], "motion": str(SEGMENT), "motion_format": "trumans",
         "frame_start": 1200, "model_to_world": Y_UP_TO_Z_UP.tolist()}]
    write_yaml(manifest, data)
    front, back = np.array([-0.9, -0.9]), np.array([-0.35, -0.2])
    data["humans"][0]["model_to_world"] = _standing(manifest, "amass", front, 30.0)
    data["humans"][1]["model_to_world"] = _standing(manifest, "trumans", back, 200.0)
    write_yaml(manifest, data)
    assembler = SceneAssembler(load_sequence(manifest))
    # the camera on the line from the back person through the front one, a little to the side
    line = (front - back) / np.linalg.norm(front - back)
    eye = np.array([*(front + 1.6 * line + 0.3 * np.array([-line[1], line[0]])), 1.3])
    camera = PinholeCamera(intrinsics_from_fov(W, H, 70.0), look_at(eye, [*((front + back) / 2), 0.9]), W, H)
    camera_file = root / "camera.json"
    write_json(camera_file, cameras_json({0: camera}))
    out = root / "out"
    settings = RenderSettings(width=W, height=H, spp=1, denoise="none", progress=False, video=False, passes=PASSES)
    render_sequence(manifest, out, settings, camera_file=camera_file, assembler=assembler)
    return manifest, out, assembler


def _exr(out, t):
    from render import read_exr

    return read_exr(out / "exr" / f"{t:06d}.exr")


def _camera(out, t):
    from camera.pinhole import load_cameras

    cams, frames = load_cameras(out / "camera.json")
    return cams[0] if len(cams) == 1 else dict(zip(frames, cams))[t]


def _independent_cast(assembler, t, camera):
    """Per pixel: instance id, planar depth, and for body hits the person index and the part of
    the nearest corner, from trimesh's Embree cast of the posed meshes; `clear`: pixels whose
    hit is away from every triangle edge and whose nearest corner is unambiguous (float32 can
    decide the others either way)."""
    from tests.test_camera_effects import opencv_pixel_rays

    meshes, ids, person_of, part_of = [], [], [], []
    for inst, part, vertices in assembler.world_parts(t):
        meshes.append((vertices, part.faces))
        ids.append(np.full(len(part.faces), inst.id))
        person_of.append(np.full(len(part.faces), -1))
    parts = []
    for k, person in enumerate(assembler.people):
        faces = person.body_model.faces
        meshes.append((person.body(t).vertices.astype(np.float64), faces))
        ids.append(np.full(len(faces), person.id))
        person_of.append(np.full(len(faces), k))
    offsets = np.cumsum([0] + [len(v) for v, _ in meshes])
    face_start = np.cumsum([0] + [len(f) for _, f in meshes])
    mesh = trimesh.Trimesh(np.vstack([v for v, _ in meshes]),
                           np.vstack([f + o for (_, f), o in zip(meshes, offsets)]), process=False)
    face_ids, face_person = np.concatenate(ids), np.concatenate(person_of)
    origin, dirs = opencv_pixel_rays(camera)
    caster = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh)
    tri, ray, loc = caster.intersects_id(np.repeat(origin[None], len(dirs), 0), dirs, multiple_hits=False,
                                         return_locations=True)
    n = len(dirs)
    instance, depth = np.zeros(n, np.int64), np.full(n, np.inf)
    person, part, clear = np.full(n, -1), np.zeros(n, np.int64), np.zeros(n, bool)
    body_face, body_bary = np.full(n, -1), np.zeros((n, 3))
    instance[ray], depth[ray] = face_ids[tri], (loc - origin) @ camera.world_to_camera[2, :3]
    corners = mesh.vertices[mesh.faces[tri]]
    bary = trimesh.triangles.points_to_barycentric(corners, loc)
    ordered = np.sort(bary, axis=1)
    clear[ray] = (bary.min(1) > 1e-3) & (ordered[:, 2] - ordered[:, 1] > 1e-3)
    person[ray] = face_person[tri]
    for k, p in enumerate(assembler.people):
        on = face_person[tri] == k
        local = mesh.faces[tri[on]] - offsets[len(offsets) - 1 - len(assembler.people) + k]
        nearest = local[np.arange(on.sum()), np.argmax(bary[on], axis=1)]
        part[ray[on]] = p.body_model.vertex_part[nearest]
        body_face[ray[on]] = tri[on] - face_start[len(meshes) - len(assembler.people) + k]  # within its body
        body_bary[ray[on]] = bary[on]
    return instance, depth, person, part, clear, body_face, body_bary


def test_each_person_is_its_own_instance_in_ids_depth_and_part(two_people):
    """ids, depth and part of both people equal an independent cast on every pixel away from
    float32 edges, on three frames; both people are seen, and labels.json names them."""
    _, out, assembler = two_people
    labels = json.loads((out / "labels.json").read_text())["instances"]
    ids = {p.name: p.id for p in assembler.people}
    assert {labels[str(i)]["name"] for i in ids.values()} == set(ids)
    assert all(labels[str(i)]["class"] == "human" for i in ids.values())
    for t in (0, 3, FRAMES - 1):
        gt, camera = _exr(out, t), _camera(out, t)
        instance, depth, person, part, clear, _, _ = _independent_cast(assembler, t, camera)
        ours = gt["instance"].astype(np.int64).ravel()
        for name, iid in ids.items():
            mine = (instance == iid) & clear
            assert mine.sum() > 40, name  # each person has pixels
            np.testing.assert_array_equal(ours[mine], iid)
            np.testing.assert_allclose(gt["depth.Z"].ravel()[mine], depth[mine], rtol=1e-5)
            np.testing.assert_array_equal(gt["part"].ravel()[mine], part[mine])
            np.testing.assert_array_equal(gt["body_person"].ravel()[mine], iid)  # correspondences say whose
        assert (ours[clear] == instance[clear]).all()


def test_flow_and_amodal_masks_are_each_persons_own(two_people):
    """Forward flow on each person's pixels is its hit point carried on its own body (same
    triangle and barycentrics at t+1) and projected; each person has an amodal mask holding
    its visible pixels, and the one behind has hidden pixels in it."""
    from render.output.dataset import RenderedSequence

    _, out, assembler = two_people
    seq = RenderedSequence(out)
    for t in (2, 5):
        gt, camera = _exr(out, t), _camera(out, t)
        instance, _, person, _, clear, face, bary = _independent_cast(assembler, t, camera)
        flow = np.stack([gt["flow_fw.X"].ravel(), gt["flow_fw.Y"].ravel()], 1)
        amodal = seq.frame(t).amodal
        for k, p in enumerate(assembler.people):
            mine = np.flatnonzero((person == k) & clear)
            corners = p.body(t + 1).vertices.astype(np.float64)[p.body_model.faces[face[mine]]]
            moved = np.einsum("nk,nkc->nc", bary[mine], corners)
            pix, _ = camera.project(moved)
            here = np.stack([mine % W, mine // W], 1)
            np.testing.assert_allclose(flow[mine], pix - here, atol=2e-3)
            visible = gt["instance"] == p.id
            assert amodal[p.id][visible].all()
        hidden = amodal[assembler.person("trumans").id] & (gt["instance"] != assembler.person("trumans").id)
        assert hidden.sum() > 20


def test_keypoints_of_each_person_are_its_projected_joints_and_hidden_ones_are_occluded(two_people):
    from annotate.keypoints import OCCLUDED, VISIBLE
    from render.output.dataset import RenderedSequence

    _, out, assembler = two_people
    seq = RenderedSequence(out)
    occluded_behind = 0
    for k, person in enumerate(assembler.people):
        kp = seq.annotation("keypoints", k)
        for row, t in enumerate(kp["frames"]):
            camera = _camera(out, int(t))
            joints = person.body(int(t)).joints.astype(np.float64)
            cam = joints @ camera.world_to_camera[:3, :3].T + camera.world_to_camera[:3, 3]
            uv = cam @ camera.K.T
            np.testing.assert_allclose(kp["joints_2d"][row], uv[:, :2] / uv[:, 2:], atol=1e-3)
            if person.name != "trumans":
                continue
            gt = _exr(out, int(t))
            front = assembler.person("amass").id
            px = np.round(uv[:, :2] / uv[:, 2:]).astype(int)
            inside = (px[:, 0] >= 1) & (px[:, 0] < W - 1) & (px[:, 1] >= 1) & (px[:, 1] < H - 1)
            for j in np.flatnonzero(inside):
                x, y = px[j]
                around = np.s_[y - 1:y + 2, x - 1:x + 2]
                if (gt["instance"][around] == front).all() and (gt["depth.Z"][around] < cam[j, 2] - 0.15).all():
                    # the front person covers this joint and the pixels around it, by a margin: occluded
                    assert kp["visibility"][row, j] == OCCLUDED, (t, j)
                    occluded_behind += 1
            assert (kp["visibility"][row] == VISIBLE).any()
    assert occluded_behind >= 10  # the case exists: joints hidden by the other person


def test_hands_touching_are_person_contact_there_and_nowhere_else(tmp_path):
    """Two people in the T-pose, arms along x, the second walking towards the first until its
    right fingertips meet the first's left ones (gaps 10 cm to 0): person–person contact labels
    (each the other's id) are exactly the vertices within the threshold of the other body
    (brute force) where no object is nearer, on the hands alone, on the frames where the gap is
    under the threshold and on no other; both ways."""
    from annotate.contact import ContactAnnotator, ContactConfig
    from scenes.assembler import SceneAssembler
    from scenes.body.smplx_layout import PART_NAMES
    from scenes.demo import write_demo_sequence
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.motion import save_motion
    from tests.conftest import zero_motion

    gaps = np.array([0.10, 0.06, 0.035, 0.015, 0.005, 0.0])
    frames = len(gaps)
    manifest = write_demo_sequence(tmp_path / "demo", frames=frames)
    data = yaml.safe_load(manifest.read_text())
    demo = data.pop("human")
    data.pop("actions", None)
    save_motion(tmp_path / "still.npz", zero_motion(frames))
    data["humans"] = [{"name": "a", "model": demo["model"], "motion": str(tmp_path / "still.npz"),
                       "model_to_world": demo["model_to_world"]}]
    write_yaml(manifest, data)
    data["humans"][0]["model_to_world"] = _standing(manifest, "a", (-1.3, -0.5))
    write_yaml(manifest, data)
    first = SceneAssembler(load_sequence(manifest)).person("a").body(0).vertices.astype(np.float64)
    span = float(first[:, 0].max() - first[:, 0].min())  # fingertip to fingertip
    transl = np.zeros((frames, 3))
    transl[:, 0] = span + gaps  # model x is world x here
    save_motion(tmp_path / "approach.npz", zero_motion(frames, transl=transl))
    data["humans"].append({"name": "b", "model": demo["model"], "motion": str(tmp_path / "approach.npz"),
                           "model_to_world": data["humans"][0]["model_to_world"]})
    write_yaml(manifest, data)
    assembler = SceneAssembler(load_sequence(manifest))
    config = ContactConfig(distance_threshold=0.02)
    annotator = ContactAnnotator(assembler, config)
    people = assembler.people
    hands = [PART_NAMES.index(p) + 1 for p in ("left_hand", "right_hand")]
    for t in range(frames):
        for k, person in enumerate(people):
            other = people[1 - k]
            body = person.body(t)
            labels = annotator.frame(t, person)
            objects = annotator.label(body.vertices, body.normals, t)
            mine, theirs = body.vertices.astype(np.float64), other.body(t).vertices.astype(np.float64)
            gap = np.full(len(mine), np.inf)  # brute force over every pair near the other's box
            band = config.distance_threshold
            near = np.flatnonzero(np.all((mine >= theirs.min(0) - band) & (mine <= theirs.max(0) + band), axis=1))
            for start in range(0, len(near), 1024):
                d = np.linalg.norm(mine[near[start:start + 1024], None] - theirs[None], axis=-1)
                gap[near[start:start + 1024]] = d.min(1)
            object_nearer = objects.contact & (objects.signed_distance <= gap)
            expected = (gap <= band) & ~object_nearer
            labelled = labels.instance == other.id
            np.testing.assert_array_equal(labelled, expected, err_msg=f"frame {t}, person {person.name}")
            assert labelled.any() == (gaps[t] < config.distance_threshold), (t, person.name)
            assert np.isin(person.body_model.vertex_part[labelled], hands).all()
            np.testing.assert_array_equal(labels.instance[~labelled & objects.contact],
                                          objects.instance[~labelled & objects.contact])


def test_hmr_export_of_two_people_reprojects_both_rows(two_people, tmp_path):
    """A two-person frame gives two label rows (one per visible person), each reposed by
    BEDLAM's field rules onto its keypoints within 0.5 px."""
    from render import export_hmr

    _, out, assembler = two_people
    (path, count), = export_hmr(out, tmp_path / "hmr").items()
    with np.load(path) as labels:
        data = {k: labels[k] for k in labels.files}
    frame_rows = {}
    for i, t in enumerate(data["frame"]):
        frame_rows.setdefault(int(t), []).append(str(data["person"][i]))
    assert any(sorted(v) == ["amass", "trumans"] for v in frame_rows.values())
    assert all(data["imgname"][i] == data["imgname"][i + 1] for i in range(count - 1)
               if data["frame"][i] == data["frame"][i + 1])
    from tests.test_train_ready import bedlam_reprojection

    for i in range(count):
        model = assembler.person(str(data["person"][i])).body_model
        np.testing.assert_allclose(bedlam_reprojection(model, data, i), data["gtkps"][i][:, :2], atol=0.5)


def test_every_export_and_reader_is_per_person(two_people, tmp_path):
    """COCO: one annotation per visible person with its own keypoints; export-trumans: a
    segment per person; open_dataset: per-person arrays; index.parquet: who is visible, each
    person's hands and contact; the viewer: each person's overlays in its label colour."""
    import pyarrow.parquet as pq

    from render import build_index, export_coco, export_trumans, open_dataset
    from render.output.dataset import RenderedSequence
    from render.view.sequence_data import sequence_data

    _, out, assembler = two_people
    ids = {p.name: p.id for p in assembler.people}
    seq = RenderedSequence(out)
    assert seq.people == [(ids["amass"], "amass"), (ids["trumans"], "trumans")]
    export_coco(out, tmp_path / "coco.json")
    coco = json.loads((tmp_path / "coco.json").read_text())
    for name, iid in ids.items():
        anns = [a for a in coco["annotations"] if a["instance_id"] == iid]
        assert anns and all("keypoints" in a for a in anns), name
        kp = seq.annotation("keypoints", list(ids).index(name))
        first = anns[0]
        t = coco["images"][first["image_id"] - 1]["frame"]
        row = int(np.flatnonzero(kp["frames"] == t)[0])
        wrist = 9  # COCO's left wrist: SMPL-X's left_wrist, + 0.5 to COCO's pixel-corner origin
        from scenes.body.smplx_layout import JOINT_INDEX
        assert first["keypoints"][3 * wrist] == pytest.approx(kp["joints_2d"][row, JOINT_INDEX["left_wrist"], 0] + 0.5)

    report = export_trumans(out, tmp_path / "release", progress=False)
    assert set(report["segments"]) == {assembler.sequence.name, f"{assembler.sequence.name}_trumans"}
    seg_names = np.load(tmp_path / "release" / "seg_name.npy")
    transl = np.load(tmp_path / "release" / "human_transl.npy")
    assert not np.allclose(transl[seg_names == assembler.sequence.name][0],
                           transl[seg_names == f"{assembler.sequence.name}_trumans"][0])

    ds = open_dataset(out)
    item = ds[3]
    assert item["people_ids"].tolist() == [ids["amass"], ids["trumans"]]
    assert item["people_keypoints_2d"].shape == (2, 55, 2)
    np.testing.assert_array_equal(item["people_keypoints_2d"][0], item["keypoints_2d"])
    np.testing.assert_array_equal(item["people_keypoints_2d"][1],
                                  seq.annotation("keypoints", 1)["joints_2d"][seq.row_of("keypoints", 3, 1)])

    build_index(out, progress=False)
    rows = pq.read_table(out / "index.parquet").to_pylist()
    for row in rows:
        gt = _exr(out, row["frame"])
        seen = [name for name, iid in ids.items() if (gt["instance"] == iid).any()]
        assert row["people_visible"] == seen
        assert [p["name"] for p in row["people"]] == ["amass", "trumans"]
        for k, p in enumerate(row["people"]):
            assert p["visible_pixels"] == int((gt["instance"] == p["id"]).sum())
            contact = seq.annotation("contact", k)
            touched = contact["contact_instance"][seq.row_of("contact", row["frame"], k)]
            assert p["contact_instances"] == sorted({int(i) for i in touched[touched >= 0]})

    data = sequence_data(seq, seq.frames, ["rgb"], (W, H), "png", None, {t: [] for t in seq.frames})
    people = data["overlays"]["3"]["people"]
    assert [p["name"] for p in people] == ["amass", "trumans"]
    assert people[0]["colour"] != people[1]["colour"]
    labels = {row["id"]: row["colour"] for row in data["labels"]}
    assert all(p["colour"] == labels[p["id"]] for p in people)  # the instance channel's colour


def test_a_one_person_manifest_renders_the_same_as_a_list_of_one(demo_manifest, tmp_path):
    """`human:` and `humans: [that person]` are one thing: every file's bytes equal (but
    meta.json's timings)."""
    from render import RenderSettings, render_sequence

    data = yaml.safe_load(demo_manifest.read_text())
    listed = dict(data)
    listed["humans"] = [listed.pop("human")]
    as_list = write_yaml(demo_manifest.parent / "as_list.yaml", listed)
    settings = RenderSettings(width=64, height=48, spp=2, progress=False, video=False,
                              passes=("rgb", "depth", "instance", "contact", "part", "flow", "body_correspondence",
                                      "amodal"))
    outs = []
    for name, path in (("single", demo_manifest), ("list", as_list)):
        render_sequence(path, tmp_path / name, settings, frames=range(4, 7))
        outs.append(tmp_path / name)
    timing_files = {"meta.json", "annotate_meta.json", "camera_plan.json"}
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(outs[1]) for p in outs[1].rglob("*") if p.is_file())
    for rel in files:
        if rel.name in timing_files:
            continue
        assert (outs[0] / rel).read_bytes() == (outs[1] / rel).read_bytes(), rel
    plan = [json.loads((o / "camera_plan.json").read_text()) for o in outs]
    for p in plan:
        p.pop("timings", None)
    assert plan[0] == plan[1]


@pytest.mark.parametrize("command", ["render", "export"])
@pytest.mark.parametrize("case", ["same_name", "follow_nobody", "empty_motions", "missing_motions"])
def test_bad_people_are_one_line_and_nothing_is_written(case, command, demo_manifest, tmp_path):
    data = yaml.safe_load(demo_manifest.read_text())
    person = data.pop("human")
    for key in ("model", "motion", "texture"):
        person[key] = str((demo_manifest.parent / person[key]).resolve())
    data["actions"]["labels"] = str((demo_manifest.parent / data["actions"]["labels"]).resolve())
    data["humans"] = [person, {**person, "name": "other"}]
    for entry in data.get("static", []) + data.get("rigid", []) + data.get("articulated", []):
        for key in ("mesh", "poses", "urdf", "joints"):
            if isinstance(entry.get(key), str):
                entry[key] = str((demo_manifest.parent / entry[key]).resolve())
        if isinstance((entry.get("material") or {}).get("texture"), str):
            entry["material"]["texture"] = str((demo_manifest.parent / entry["material"]["texture"]).resolve())
    expected = {"same_name": ("humans[1].name", "used twice"), "follow_nobody": ("camera.follow", "nobody_here"),
                "empty_motions": ("variation.people.motions", "no motion file"),
                "missing_motions": ("variation.people.motions", "not found")}[case]
    if case == "same_name":
        data["humans"][1]["name"] = person["name"]
    elif case == "follow_nobody":
        data["camera"] = {"follow": "nobody_here"}
    else:
        if case == "empty_motions":
            (tmp_path / "motions").mkdir()
        data["variation"] = {"people": {"count": [1, 2], "motions": str(tmp_path / "motions")}}
    manifest = write_yaml(tmp_path / "bad.yaml", data)
    out = tmp_path / "out"
    args = (["--out", str(out), "--res", "32x24", "--spp", "1", "--quiet"] if command == "render" else
            ["--frame", "1", "--out", str(out / "frame.glb")])
    run = subprocess.run([sys.executable, "-m", "render.cli.main", command, str(manifest), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 2, run.stderr[-2000:]
    lines = [line for line in run.stderr.splitlines() if line.strip() and "RuntimeWarning" not in line
             and "runpy" not in line]
    assert len(lines) == 1, lines
    assert all(part in lines[0] for part in expected), lines[0]
    assert not out.exists()


@pytest.fixture(scope="module")
def kitchen(tmp_path_factory, standin_path):
    """The TRUMANS kitchen (test.glb) with its segment's person, 8 frames."""
    from scenes.importers.trumans import import_trumans

    root = tmp_path_factory.mktemp("kitchen")
    manifest = import_trumans(SEGMENT, root / "imported", standin_path, scene_mesh=FIXTURES / "trumans" / "test.glb",
                              scene_id=75)[0]
    data = yaml.safe_load(manifest.read_text())
    data["human"]["frame_start"] = 1200
    data["frames"] = FRAMES
    data["static"][0]["exclude"] = ["CC_Base_Body"]
    return write_yaml(manifest, data)


def _deepest_inside(mesh, points):
    """The deepest any point lies inside a trimesh (its ray-parity containment and closest
    points), 0 when none is inside."""
    lo, hi = mesh.bounds
    near = points[np.all((points >= lo) & (points <= hi), axis=1)]
    if not len(near):
        return 0.0
    inside = near[mesh.contains(near)]
    if not len(inside):
        return 0.0
    _, distance, _ = trimesh.proximity.closest_point(mesh, inside)
    return float(distance.max())


def _floor_under(floor, xy):
    """The highest floor triangle's height at (x, y), by brute-force barycentric coordinates
    over every triangle (None: no floor there)."""
    tri = floor.triangles
    a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]
    v0, v1, v2 = b - a, c - a, np.asarray(xy) - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        v, w = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    inside = (den != 0) & (v >= 0) & (w >= 0) & (v + w <= 1)
    if not inside.any():
        return None
    z = tri[inside, 0, 2] * (1 - v[inside] - w[inside]) + tri[inside, 1, 2] * v[inside] + tri[inside, 2, 2] * w[inside]
    return float(z.max())


def test_twenty_seeded_placements_in_the_kitchen_collide_with_nothing(kitchen):
    """20 seeds, 3 extra people each (the AMASS and TRUMANS motions): on every frame, no body
    deeper than the stated depth inside a scene object or another person (trimesh's
    containment and closest points, not the placement's own queries), the lowest vertex within
    the stated tolerance of the floor under the body (brute-force barycentric coordinates, not
    the placement's ray cast), recorded in the
    draw; the same seed draws the same placement bit for bit."""
    import fnmatch

    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.manifest_schema import VariationSpec
    from scenes.sequence.variation import vary

    sequence = load_sequence(kitchen)
    spec = VariationSpec.model_validate({"people": {"count": [3, 3], "motions": [str(AMASS), str(SEGMENT)]}})
    people_spec = spec.people
    obstacles, floors = [], []
    for inst in sequence.instances:
        is_floor = any(fnmatch.fnmatch(n.lower(), p) for p in people_spec.floor for n in (inst.name, inst.class_name))
        for k, part in enumerate(inst.parts):
            world = trimesh.Trimesh(part.vertices, part.faces, process=False)
            world.apply_transform(inst.part_transforms(0)[k])
            (floors if is_floor else obstacles).append(world)
    floor = trimesh.util.concatenate(floors)
    tol, depth = people_spec.feet_tolerance_m, people_spec.max_penetration_m
    placed_total, models = 0, {}
    for seed in range(20):
        varied, drawn = vary(sequence, spec, seed)
        assert len(drawn["people"]) == 3 and len(varied.humans) == 4
        people = SceneAssembler(varied, body_models=models).people
        bodies = [[p.body(t).vertices.astype(np.float64) for t in range(FRAMES)] for p in people]
        meshes = [[trimesh.Trimesh(v, p.body_model.faces, process=False) for v in frames]
                  for p, frames in zip(people, bodies)]
        for k in range(1, len(people)):  # the drawn ones
            placed_total += 1
            for t in range(FRAMES):
                v = bodies[k][t]
                for mesh in obstacles:
                    assert _deepest_inside(mesh, v) <= depth + 1e-4, (seed, k, t)
                for other in range(len(people)):
                    if other != k:
                        assert _deepest_inside(meshes[other][t], v) <= depth + 1e-4, (seed, k, other, t)
                under = _floor_under(floor, v.mean(0)[:2])
                assert under is not None, (seed, k, t)  # a floor under the body
                assert abs(v[:, 2].min() - under) <= tol + 1e-6, (seed, k, t)
        assert drawn["people"][0]["tries"] >= 1 and "model_to_world" in drawn["people"][0]
    assert placed_total == 60
    again = vary(sequence, spec, 7)[1]["people"]
    assert json.dumps(again) == json.dumps(vary(sequence, spec, 7)[1]["people"])
    assert json.dumps(again) != json.dumps(vary(sequence, spec, 8)[1]["people"])


def test_the_camera_follows_the_named_person_else_the_hand_nearest_an_object(two_people, tmp_path):
    """camera.follow names whom B.7 plans around (its human frame is that person's pelvis path);
    without it, the person whose wrist comes nearest a dynamic object."""
    from camera.human_frame import human_frames
    from camera.planner import PlannerConfig, plan_sequence
    from scenes.assembler import SceneAssembler
    from scenes.body.smplx_layout import JOINT_INDEX
    from scenes.sequence.manifest import load_sequence

    manifest, _, assembler = two_people
    sample = np.arange(FRAMES)
    centres = np.array([[inst.part_transforms(t)[:, :3, 3].mean(0) for inst in assembler.instances
                         if inst.dynamic and inst.class_name != "light"] for t in sample])
    nearest = {p.name: float(np.linalg.norm(p.body_joints(sample)[:, [JOINT_INDEX["left_wrist"],
                                                                      JOINT_INDEX["right_wrist"]], None]
                                            - centres[:, None], axis=-1).min()) for p in assembler.people}
    assert assembler.followed.name == min(nearest, key=nearest.get)
    data = yaml.safe_load(manifest.read_text())
    for name in ("amass", "trumans"):
        data["camera"] = {"follow": name}
        followed = SceneAssembler(load_sequence(write_yaml(manifest.with_name(f"follow_{name}.yaml"), data)))
        assert followed.followed.name == name
        result = plan_sequence(followed, PlannerConfig(width=W, height_px=H, keyframe_interval=4))
        origin, _ = human_frames(followed.person(name).body_joints(), PlannerConfig().facing_sigma)
        np.testing.assert_allclose(result.origin, origin)


def test_a_person_with_no_place_is_one_warning_naming_the_motion(kitchen, caplog):
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.manifest_schema import VariationSpec
    from scenes.sequence.variation import vary

    spec = VariationSpec.model_validate({"people": {"count": [2, 2], "motions": [str(AMASS)], "tries": 3,
                                                    "feet_tolerance_m": 0.0}})  # a walk never keeps every foot at 0
    with caplog.at_level("WARNING", logger="scenes.sequence.placement"):
        varied, drawn = vary(load_sequence(kitchen), spec, 0)
    assert drawn["people"] == [] and len(varied.humans) == 1
    lines = [r.getMessage() for r in caplog.records if r.name == "scenes.sequence.placement"]
    assert len(lines) == 2 and all(AMASS.name in line and "3 tries" in line for line in lines)


def test_a_render_with_drawn_people_records_them_and_its_readers_see_them(tmp_path):
    """variation.people in the demo: the drawn person is in labels.json, meta.json's draw and
    people, its own annotation folder; export-trumans and the viewer read the render with it."""
    from render import RenderSettings, export_trumans, render_sequence
    from render.output.dataset import RenderedSequence
    from render.view.sequence_data import ContactProjector
    from scenes.demo import write_demo_sequence

    manifest = write_demo_sequence(tmp_path / "demo", frames=4)
    data = yaml.safe_load(manifest.read_text())
    data["variation"] = {"people": {"count": [1, 1], "motions": [str(AMASS)]}}
    write_yaml(manifest, data)
    out = tmp_path / "out"
    settings = RenderSettings(width=48, height=36, spp=1, denoise="none", progress=False, video=False,
                              passes=("depth", "instance", "contact"))
    meta = render_sequence(manifest, out, settings)
    drawn = meta["variation_drawn"]["people"]
    assert len(drawn) == 1 and drawn[0]["name"] == "person_1" and drawn[0]["motion"] == str(AMASS)
    assert meta["people"]["names"] == ["human", "person_1"]
    seq = RenderedSequence(out)
    assert [name for _, name in seq.people] == ["human", "person_1"]
    assert seq.annotation("keypoints", 1) is not None and (out / "annotations" / "people" / "person_1").is_dir()
    source = seq.source_sequence()
    assert [h.name for h in source.humans] == ["human", "person_1"]
    np.testing.assert_array_equal(source.humans[1].model_to_world, np.asarray(drawn[0]["model_to_world"]))
    report = export_trumans(out, tmp_path / "release", progress=False)
    assert len(report["segments"]) == 2
    projector = ContactProjector(seq)
    assert projector.assembler is not None and projector(0, 1) is not None
    # `export` of a frame holds the same world: the drawn person too, where render put it
    import trimesh

    from scenes.conventions import Y_UP_TO_Z_UP, transform_points

    run = subprocess.run([sys.executable, "-m", "render.cli.main", "export", str(manifest), "--frame", "2", "--out",
                          str(tmp_path / "frame.glb")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    scene = trimesh.load(tmp_path / "frame.glb", process=False)
    assert {"human", "person_1"} <= set(scene.geometry)
    body = source_assembler_body(source, 2)
    np.testing.assert_allclose(transform_points(Y_UP_TO_Z_UP, scene.geometry["person_1"].vertices), body, atol=1e-5)
    other = subprocess.run([sys.executable, "-m", "render.cli.main", "export", str(manifest), "--frame", "2", "--out",
                            str(tmp_path / "seed7.glb"), "--seed", "7"], cwd=ROOT, capture_output=True, text=True,
                           timeout=600)
    assert other.returncode == 0, other.stderr[-2000:]
    moved = trimesh.load(tmp_path / "seed7.glb", process=False).geometry["person_1"].vertices
    assert np.abs(moved - scene.geometry["person_1"].vertices).max() > 0.01  # another seed, another draw


def source_assembler_body(sequence, frame):
    """The drawn person's body at `frame`, as the render's readers re-create it."""
    from scenes.assembler import SceneAssembler

    return SceneAssembler(sequence).people[1].body(frame).vertices


def test_a_floor_named_otherwise_is_found_and_no_person_walks_off_it(tmp_path, caplog):
    """The demo's floor as a node named `Plane` of class `other` (as in a real kitchen): placement
    warns once naming `variation.people.floor`, stands people on the scene's lowest level surface,
    and on every frame each placed person's feet are over that floor (never past its edge) and
    on it within the tolerance."""
    from scenes.assembler import SceneAssembler
    from scenes.demo import ROOM, write_demo_sequence
    from scenes.sequence.manifest import load_sequence
    from scenes.sequence.manifest_schema import VariationSpec
    from scenes.sequence.variation import vary

    manifest = write_demo_sequence(tmp_path / "demo", frames=24)
    data = yaml.safe_load(manifest.read_text())
    floor = next(e for e in data["static"] if e["name"] == "floor")
    floor.update(name="Plane", **{"class": "other"})
    write_yaml(manifest, data)
    spec = VariationSpec.model_validate({"people": {"count": [3, 3], "motions": [str(AMASS)], "tries": 400}})
    with caplog.at_level("WARNING", logger="scenes.sequence.placement"):
        varied, drawn = vary(load_sequence(manifest), spec, 3)
    warnings = [r.getMessage() for r in caplog.records if "variation.people.floor" in r.getMessage()]
    assert len(warnings) == 1 and "Plane" not in warnings[0] and "lowest level" in warnings[0], warnings
    assert len(drawn["people"]) >= 1
    half = ROOM / 2  # the demo floor: a square about the origin, top at z = 0 (scenes/demo.py)
    people = SceneAssembler(varied).people
    for person in people[1:]:
        for body in person.bodies(range(varied.frames)):
            feet = body.vertices[body.vertices[:, 2] < body.vertices[:, 2].min() + 0.05]
            assert (np.abs(feet[:, :2]) <= half + 1e-6).all()  # over the floor
            assert abs(body.vertices[:, 2].min()) <= spec.people.feet_tolerance_m + 1e-6
