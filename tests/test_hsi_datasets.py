"""The human–object datasets read as their own loaders read them (`motion_format: omomo|grab|
behave|intercap|prox|circle|hoim3`): body joints at three frames against an independent SMPL-X
forward pass (tests/independent_smplx.py) of the file's parameters taken through the dataset's
stated transform, object vertices against the dataset's own placement formula, each rendered
with contact annotated, and the import commands for many-sequence files.

Fixture files are written in each dataset's layout by tests/hsi_dataset_files.py."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests import hsi_dataset_files as files
from tests.conftest import write_yaml
from tests.independent_smplx import smplx_joints

ROOT = Path(__file__).resolve().parents[1]
FPS = 30.0

WRITERS = {
    "omomo": lambda root, model: files.write_omomo(root, model),
    "grab": lambda root, model: files.write_grab(root, model),
    "behave": lambda root, model: files.write_behave(root, model=model),
    "behave_packed": lambda root, model: files.write_behave(root, packed=True, model=model),
    "intercap": lambda root, model: files.write_intercap(root, model=model),
    "intercap_uncalibrated": lambda root, model: files.write_intercap(root, calibrated=False, model=model),
    "prox": lambda root, model: files.write_prox(root),
    "circle": lambda root, model: files.write_circle(root),
    "hoim3": lambda root, model: files.write_hoim3(root),
    "hoim3_transposed": lambda root, model: files.write_hoim3(root, transposed=True),
}


def write_manifest(folder, written, model, frames=None, name="take"):
    step = written.fps / FPS
    count = int(np.floor((len(written.params["transl"]) - 1) / step + 1e-9)) + 1
    manifest = {"format": "hsi-render/sequence-1", "name": name, "fps": FPS, "frames": frames or count,
                "human": {"model": str(model), **written.person}}
    path = Path(folder) / "sequence.yaml"
    write_yaml(path, manifest)
    return path


@pytest.fixture(scope="module")
def takes(standin_path, tmp_path_factory):
    """dataset -> (Written, SceneAssembler) for every fixture."""
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    out = {}
    for key, writer in WRITERS.items():
        folder = tmp_path_factory.mktemp(key)
        written = writer(folder / "data", standin_path)
        out[key] = (written, SceneAssembler(load_sequence(write_manifest(folder, written, standin_path))))
    return out


def _expected_joints(written, standin_path, frames):
    source = [int(round(k * written.fps / FPS)) for k in frames]
    params = dict(written.params)
    if written.smplh:
        params.pop("betas", None)  # SMPL+H betas are not SMPL-X's: not used, as for AMASS
    joints = smplx_joints(standin_path, params, source, written.use_pca, written.flat_hand_mean, written.v_template)
    return np.einsum("ij,tkj->tki", written.to_world[:3, :3], joints) + written.to_world[:3, 3]


@pytest.mark.parametrize("key", list(WRITERS))
def test_body_joints_equal_an_independent_forward_pass_through_the_datasets_transform(takes, standin_path, key):
    written, assembler = takes[key]
    person = assembler.people[0]
    frames = [0, assembler.frames // 2, assembler.frames - 1]
    ours = np.stack([person.body(t).joints for t in frames]).astype(np.float64)
    expected = _expected_joints(written, standin_path, frames)
    if written.on_floor:  # no floor stored: set on z = 0 by the lowest body point, a pure vertical lift
        lift = ours[..., 2] - expected[..., 2]
        assert np.ptp(lift) < 1e-5
        expected[..., 2] += lift.mean()
        lowest = min(float(person.body(t).vertices[:, 2].min()) for t in range(0, assembler.frames, 5))
        assert abs(lowest) < 1e-5
    assert np.abs(ours - expected).max() < 1e-5 if written.on_floor else np.abs(ours - expected).max() < 1e-6


@pytest.mark.parametrize("key", [k for k in WRITERS if k not in ("prox", "circle")])
def test_object_vertices_follow_the_datasets_placement(takes, standin_path, key):
    """World vertices at three frames = (the dataset's transform) · (its placement of the mesh),
    e.g. OMOMO's v = s R v + t; the objects are moving instances with a class and their name."""
    written, assembler = takes[key]
    frames = [0, assembler.frames // 2, assembler.frames - 1]
    lift = np.eye(4)
    if written.on_floor:  # the same vertical lift as the body's (measured on the pelvis)
        pelvis = float(assembler.people[0].body(0).joints[0, 2])
        lift[2, 3] = pelvis - _expected_joints(written, standin_path, [0])[0, 0, 2]
    objects = {i.attributes["object"]: i for i in assembler.instances if "object" in i.attributes}
    assert set(objects) == set(written.objects)
    for name, (vertices, placement) in written.objects.items():
        inst = objects[name]
        assert inst.kind == "rigid" and inst.class_name in ("other", "rigid_chair", "table", "handbag")
        for t in frames:
            src = int(round(t * written.fps / FPS))
            world = lift @ written.to_world @ placement[src]
            expected = vertices @ world[:3, :3].T + world[:3, 3]
            ours = [v for i, _, v in assembler.world_parts(t) if i.id == inst.id][0]
            # trimesh may reorder a PLY's vertices: compare as sets of points
            assert np.abs(np.sort(ours, axis=0) - np.sort(expected, axis=0)).max() < 1e-6, (name, t)


def test_the_static_scenes_load_as_the_scene(takes):
    """PROX's scan in its world (cam2world applied to the body only), CIRCLE's GLB turned to z up."""
    import trimesh

    for key in ("prox", "circle"):
        written, assembler = takes[key]
        scene = [i for i in assembler.instances if i.kind == "static" and i.attributes.get("dataset")]
        assert scene, key
        world = np.concatenate([v for i, _, v in assembler.world_parts(0) if i.id in {s.id for s in scene}])
        if key == "prox":
            expected = trimesh.load(written.scene, force="mesh", process=False).vertices
            assert np.abs(np.sort(world, axis=0) - np.sort(expected, axis=0)).max() < 1e-6
        else:  # the GLB's floor slab, y-up in the file, is level at z in [-0.1, 0] after the turn
            assert world[:, 2].min() == pytest.approx(-0.1, abs=1e-6) and world[:, 2].max() == pytest.approx(0, abs=1e-6)


def test_hoi_m3s_transposed_upload_is_detected_or_selected(takes, standin_path, tmp_path):
    """auto reads both uploads the same way (the transposed one detected by its object sinking
    through the floor); `rotations: as_stored` on the transposed file reads it as it is."""
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    plain, transposed = takes["hoim3"][1], takes["hoim3_transposed"][1]
    for t in (0, 6, 11):
        a = [v for i, _, v in plain.world_parts(t) if "object" in i.attributes][0]
        b = [v for i, _, v in transposed.world_parts(t) if "object" in i.attributes][0]
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert transposed.people[0].human.dataset["object_R"] == "transposed"
    written = files.write_hoim3(tmp_path / "data", transposed=True)
    manifest = write_manifest(tmp_path, written, standin_path)
    data = yaml.safe_load(manifest.read_text())
    data["human"]["rotations"] = "as_stored"
    write_yaml(manifest, data)
    stored = SceneAssembler(load_sequence(manifest))
    low = [v for i, _, v in stored.world_parts(11) if "object" in i.attributes][0][:, 2].min()
    assert low < -0.05  # the transposed rotation read as stored sinks the bench


@pytest.mark.parametrize("key", ["omomo", "grab", "behave", "intercap", "prox", "circle", "hoim3"])
def test_each_dataset_renders_with_contact(standin_path, tmp_path, key):
    """render (B.7's camera: ids, depth) and B.6 contact of each dataset's take. Where the file's
    hand holds its object (tests/hsi_dataset_files._at_wrist), contact finds that object; every
    finite signed distance is the distance to the nearest instance surface (trimesh's closest
    points, an independent query)."""
    import trimesh

    from render import RenderSettings, render_sequence
    from render.output.dataset import RenderedSequence

    written = WRITERS[key](tmp_path / "data", standin_path)
    manifest = write_manifest(tmp_path, written, standin_path, frames=3)
    out = tmp_path / "out"
    settings = RenderSettings(width=32, height=24, spp=1, denoise="none", progress=False, video=False,
                              passes=("rgb", "depth", "instance", "contact"))
    render_sequence(manifest, out, settings)
    labels = json.loads((out / "labels.json").read_text())["instances"]
    assert any(v["class"] == "human" and v.get("dataset", {}).get("dataset") == key for v in labels.values())
    contact = np.load(out / "annotations" / "contact.npz")
    assert contact["contact"].shape[0] == 3
    assembler = RenderedSequence(out).source_sequence()
    from scenes.assembler import SceneAssembler

    assembler = SceneAssembler(assembler)
    held = {i.id for i in assembler.instances if "object" in i.attributes}
    if key in ("omomo", "grab", "behave", "intercap"):
        touched = set(np.unique(contact["contact_instance"][contact["contact"]]))
        assert touched & held, (key, touched, held)
    for row, t in enumerate(contact["frames"]):
        sd = contact["signed_distance"][row]
        finite = np.flatnonzero(np.isfinite(sd))
        if not len(finite):
            continue
        body = assembler.people[0].body(int(t)).vertices.astype(np.float64)[finite]
        meshes = [trimesh.Trimesh(v, p.faces, process=False) for i, p, v in assembler.world_parts(int(t))]
        distance = np.min([trimesh.proximity.closest_point(m, body)[1] for m in meshes], axis=0)
        np.testing.assert_allclose(np.abs(sd[finite]), distance, atol=2e-4)


def _run(*argv, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "render.cli", *map(str, argv)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_import_omomo_and_grab_write_one_manifest_per_sequence(standin_path, tmp_path):
    """import-omomo: both sequences of the .p; import-grab: every .npz of the folder; each
    manifest loads and names its take."""
    from scenes.sequence.manifest import load_sequence

    files.write_omomo(tmp_path / "omomo")
    result = _run("import-omomo", tmp_path / "omomo" / "train_diffusion_manip_seq_joints24.p", "--out",
                  tmp_path / "omomo_out", "--model", standin_path)
    assert result.returncode == 0, result.stderr
    manifests = sorted((tmp_path / "omomo_out").rglob("*.yaml"))
    assert [m.parent.name for m in manifests] == ["sub3_largebox_003", "sub7_woodchair_012"]
    for m in manifests:
        sequence = load_sequence(m)
        assert sequence.frames == files.FRAMES and sequence.humans[0].dataset["take"] == m.parent.name
    files.write_grab(tmp_path / "grab", standin_path)
    result = _run("import-grab", tmp_path / "grab" / "grab", "--out", tmp_path / "grab_out", "--model", standin_path)
    assert result.returncode == 0, result.stderr
    manifests = sorted((tmp_path / "grab_out").rglob("*.yaml"))
    assert len(manifests) == 1 and load_sequence(manifests[0]).frames == files.FRAMES  # 48 at 120 fps -> 12 at 30


def test_augment_varies_a_dataset_object_and_retargets_its_hand(standin_path, tmp_path):
    """B.5 on OMOMO's held object: the augmented manifest names the object as a rigid entry (its
    mesh scaled, its world track kept) and the person as an smplx motion with the take's world
    transform; it loads, and the report measured contact with the varied object."""
    from scenes.sequence.manifest import load_sequence

    written = files.write_omomo(tmp_path / "data", standin_path)
    manifest = write_manifest(tmp_path, written, standin_path)
    out = tmp_path / "augmented"
    result = _run("augment", manifest, "--object", "woodchair", "--scale", "1.2", "--out", out)
    assert result.returncode == 0, result.stderr
    data = yaml.safe_load((out / "sequence.yaml").read_text())
    assert data["human"]["motion_format"] == "smplx" and "sequence" not in data["human"]
    assert [e["name"] for e in data["rigid"]] == ["woodchair"]
    sequence = load_sequence(out / "sequence.yaml")
    original = load_sequence(manifest)
    np.testing.assert_allclose(sequence.instances[0].world_from_object, original.instances[0].world_from_object)
    np.testing.assert_allclose(sequence.humans[0].model_to_world, original.humans[0].model_to_world)
    report = json.loads((out / "augment_report.json").read_text())
    assert report["events"], "the held object gave B.5 contact events"


def test_omomo_per_frame_scale_and_sequence_by_index(standin_path, tmp_path):
    """`sequence: 0` picks the file's first take, whose object scale changes per frame: its
    vertices are still v = s R v + t (joblib's own reader gives the truth), its track rigid."""
    import joblib
    import trimesh

    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    written = files.write_omomo(tmp_path / "data", standin_path)
    written.person["sequence"] = 0
    assembler = SceneAssembler(load_sequence(write_manifest(tmp_path, written, standin_path)))
    truth = joblib.load(written.person["motion"])[0]
    mesh = trimesh.load(tmp_path / "data" / "captured_objects" / "largebox_cleaned_simplified.obj", force="mesh",
                        process=False).vertices
    inst = next(i for i in assembler.instances if i.attributes.get("object") == "largebox")
    for t in (0, 5, 11):
        r, s, trans = truth["obj_rot"][t].astype(np.float64), truth["obj_scale"][t], truth["obj_trans"][t, :, 0]
        expected = s * mesh @ r.T + trans
        ours = [v for i, _, v in assembler.world_parts(t) if i.id == inst.id][0]
        assert np.abs(np.sort(ours, axis=0) - np.sort(expected, axis=0)).max() < 1e-6
        rotation = inst.world_from_object[t][:3, :3]
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)  # obj_rot is float32 in the file


def test_an_object_mesh_linked_out_of_the_dataset_is_refused(standin_path, tmp_path):
    """OMOMO's captured_objects/<object>_cleaned_simplified.obj as a link to a file outside the
    dataset's root: one error naming it, the mesh never read."""
    import shutil

    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    written = files.write_omomo(tmp_path / "data", standin_path)
    mesh = tmp_path / "data" / "captured_objects" / "largebox_cleaned_simplified.obj"
    shutil.move(mesh, tmp_path / "elsewhere.obj")
    mesh.symlink_to(tmp_path / "elsewhere.obj")
    written.person["sequence"] = 0
    with pytest.raises(InputError, match=r"lies outside its folder"):
        load_sequence(write_manifest(tmp_path, written, standin_path))


def test_a_frame_folder_linked_out_of_the_take_is_refused(standin_path, tmp_path):
    """BEHAVE's per-frame layout: a frame folder (t*.000) that is a link to a folder outside the
    take is one error naming it, not followed."""
    import shutil

    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    written = files.write_behave(tmp_path / "data", model=standin_path)
    take = Path(written.person["motion"])
    frame = sorted(p for p in take.iterdir() if p.is_dir() and p.name.startswith("t"))[-1]
    shutil.move(frame, tmp_path / "elsewhere")
    frame.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    with pytest.raises(InputError, match=r"lies outside its folder") as error:
        load_sequence(write_manifest(tmp_path, written, standin_path))
    assert frame.name in str(error.value)
