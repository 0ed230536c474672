"""The catalogue of careless and hostile input: one case per class, each ending in exit status 2
and ONE line on stderr that names the file / field / frame, with nothing written outside the
output folder. Process cases (signals, kills, concurrent runs) run the CLI as a subprocess and
check that no process is left behind."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.conftest import write_yaml, zero_motion

ROOT = Path(__file__).resolve().parents[1]


# ---- a small valid sequence, mutated per case --------------------------------------------------
def _base(tmp_path, standin_path=None, frames=6):
    d = tmp_path / "in"
    d.mkdir(exist_ok=True)
    trimesh.creation.box(extents=(4, 4, 0.1)).export(d / "floor.obj")
    trimesh.creation.box(extents=(0.2, 0.2, 0.2)).export(d / "cube.obj")
    np.save(d / "poses.npy", np.tile(np.eye(4), (frames, 1, 1)))
    data = {"format": "hsi-render/sequence-1", "name": "seq", "frames": frames, "fps": 30,
            "static": [{"name": "floor", "class": "floor", "mesh": "floor.obj"}],
            "rigid": [{"name": "cube", "class": "cup", "mesh": "cube.obj", "poses": "poses.npy"}]}
    if standin_path is not None:
        np.savez(d / "motion.npz", **zero_motion(frames))
        data["human"] = {"model": str(standin_path), "motion": "motion.npz", "motion_format": "smplx"}
    return d, data


def _cli(capsys, *args):
    """Run the CLI in this process: (status, stderr lines)."""
    from render.cli import main

    try:
        status = main([str(a) for a in args])
    except SystemExit as exc:  # argparse
        status = exc.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return status, err


def _files_outside(tmp_path, allowed):
    return [p for p in tmp_path.rglob("*") if p.is_file() and not any(a in p.parents for a in allowed)]


def _assert_one_line(status, err, *needles):
    assert status == 2, (status, err)
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    for needle in needles:
        assert needle in err[0], (needle, err[0])


# ---- manifests, meshes, textures, lights, tracks -------------------------------------------------
def _mutate_random_bytes(d, data):
    (d / "s.yaml").write_bytes(os.urandom(256) + b"\xff\xfe")
    return "s.yaml", ("not UTF-8",)


def _mutate_yaml_syntax(d, data):
    (d / "s.yaml").write_text("name: seq\nframes: 6\nstatic: [\n  - {name: a\n")
    return "s.yaml", ("not valid YAML at line", "column")


def _mutate_field(key, value, needles):
    def mutate(d, data):
        node = data
        for part in key[:-1]:
            node = node[part]
        if value is None:
            del node[key[-1]]
        else:
            node[key[-1]] = value
        return None, needles
    return mutate


def _mutate_file(name, content, needles):
    def mutate(d, data):
        path = d / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif callable(content):
            content(path)
        return None, needles
    return mutate


def _with_texture(d, data):
    (d / "tex.png").write_bytes(os.urandom(300))
    data["static"][0]["material"] = {"texture": "tex.png"}
    return None, ("tex.png", "cannot read texture")


def _mesh_is_folder(d, data):
    (d / "assets").mkdir()
    data["static"][0]["mesh"] = "assets"
    return None, ("assets", "is a folder, not a mesh file", "static[0].mesh")


def _light(spec, needles):
    def mutate(d, data):
        data["lights"] = [spec]
        return None, needles
    return mutate


def _pose_npz(**arrays):
    def write(path):
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
    return write


def _rigid_poses_npz(arrays, needles):
    def mutate(d, data):
        _pose_npz(**arrays)(d / "poses.npz")
        data["rigid"][0]["poses"] = "poses.npz"
        return None, needles
    return mutate


def _non_rigid(matrix_fn, needles):
    def mutate(d, data):
        poses = np.tile(np.eye(4), (6, 1, 1))
        matrix_fn(poses)
        np.save(d / "poses.npy", poses)
        return None, needles
    return mutate


def _urdf(text, needles, joints=None):
    def mutate(d, data):
        (d / "obj.urdf").write_text(text)
        entry = {"name": "art", "class": "cabinet", "urdf": "obj.urdf"}
        if joints is not None:
            joints(d / "joints.npz")
            entry["joints"] = "joints.npz"
        data["articulated"] = [entry]
        return None, needles
    return mutate


BOX_URDF = """<robot name="r"><link name="base"><visual><geometry><mesh filename="cube.obj"/></geometry></visual></link>
<link name="door"><visual><geometry><mesh filename="cube.obj"/></geometry></visual></link>
<joint name="hinge" type="revolute"><parent link="{parent}"/><child link="door"/><axis xyz="0 0 1"/>
<limit lower="0" upper="1.5" effort="1" velocity="1"/></joint></robot>"""

MANIFEST_CASES = {
    "random-bytes manifest": _mutate_random_bytes,
    "YAML syntax error, one line": _mutate_yaml_syntax,
    "missing required field, static[0] path": _mutate_field(("static", 0, "mesh"), None, ("static[0].mesh", "Field required")),
    "unknown class": _mutate_field(("rigid", 0, "class"), "spaceship", ("spaceship",)),
    "escaping sequence name": _mutate_field(("name",), "../../ESCAPED_SEQ", ("cannot be used as a file name",)),
    "missing mesh": _mutate_field(("static", 0, "mesh"), "nope.obj", ("nope.obj", "not found")),
    "mesh is a folder": _mesh_is_folder,
    "corrupt mesh": _mutate_file("floor.obj", b"v 1 2\nf 9 9 9\n" + os.urandom(64), ("floor.obj",)),
    "corrupt texture": _with_texture,
    "area light without centre": _light({"type": "area", "size": [1, 1]}, ("lights[0].center",)),
    "point light without centre": _light({"type": "point"}, ("lights[0].center",)),
    "envmap file missing": _light({"type": "envmap", "filename": "sky.exr"}, ("sky.exr", "lights[0].filename")),
    "zero quaternion": _rigid_poses_npz({"location": np.zeros((6, 3)), "quaternion_wxyz": np.zeros((6, 4))},
                                        ("quaternion_wxyz", "frame 0")),
    "NaN quaternion": _rigid_poses_npz({"location": np.zeros((6, 3)),
                                        "quaternion_wxyz": np.array([[1.0, 0, 0, 0]] * 3 + [[np.nan, 0, 0, 0]] * 3)},
                                       ("quaternion_wxyz", "frame 3")),
    "rotation of the wrong shape": _rigid_poses_npz({"location": np.zeros((6, 3)), "rotation_euler_xyz": np.zeros((6, 2))},
                                                    ("rotation_euler_xyz", "(6, 2)")),
    "location/rotation length mismatch": _rigid_poses_npz({"location": np.zeros((6, 3)), "rotation_euler_xyz": np.zeros((5, 3))},
                                                          ("rotation_euler_xyz", "5 frames")),
    "scaled pose (non-rigid)": _non_rigid(lambda p: p.__setitem__((2, 0, 0), 2.0), ("poses", "frame 2", "rigid")),
    "sheared pose": _non_rigid(lambda p: p.__setitem__((4, 0, 1), 0.3), ("frame 4", "orthonormal")),
    "zero rotation": _non_rigid(lambda p: p.__setitem__((1, slice(0, 3), slice(0, 3)), 0.0), ("frame 1",)),
    "bad bottom row": _non_rigid(lambda p: p.__setitem__((5, 3, 0), 1.0), ("frame 5", "bottom row")),
    "singular static transform": _mutate_field(("static", 0, "transform"), [[0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                                               ("static[0].transform", "singular")),
    "URDF not XML": _urdf("this is not xml", ("obj.urdf", "not valid XML")),
    "URDF joint with undefined parent link": _urdf(BOX_URDF.format(parent="ghost"), ("obj.urdf",)),
    "joints file of random bytes": _urdf(BOX_URDF.format(parent="base"), ("joints.npz", "cannot read joint values"),
                                         joints=lambda p: p.write_bytes(os.urandom(200))),
    "joints file that is a plain .npy": _urdf(BOX_URDF.format(parent="base"), ("joints.npz", "plain .npy"),
                                              joints=lambda p: open(p, "wb").write(b"") or np.save(open(p, "wb"), np.zeros(6))),
    "(T, 2) joint track": _urdf(BOX_URDF.format(parent="base"), ("hinge", "(6, 2)"),
                                joints=_pose_npz(hinge=np.zeros((6, 2)))),
    "variation range low above high": _mutate_field(("variation",), {"camera": {"fov_deg": [80, 40]}},
                                                    ("low end above", "variation.camera.fov_deg")),
    "variation HDR file missing": _mutate_field(("variation",), {"lighting": {"envmaps": {"files": ["nope.exr"]}}},
                                                ("nope.exr", "variation.lighting.envmaps.files")),
    "variation unknown class": _mutate_field(("variation",), {"materials": [{"classes": ["spaceship"]}]},
                                             ("spaceship", "variation.materials[0].classes")),
    "stereo view of an unknown view": _mutate_field(("views",), [{"name": "r", "type": "stereo", "of": "nope"}],
                                                    ("view 'r'", "`of` must name")),
    "fixed view without a camera": _mutate_field(("views",), [{"name": "rig", "type": "fixed"}],
                                                 ("view 'rig'", "needs `camera`")),
    "escaping view name": _mutate_field(("views",), [{"name": "../x"}], ("views[0].name",)),
    "camera_effects: an unknown effect": _mutate_field(("camera_effects",), {"bloom": {}},
                                                       ("camera_effects.bloom",)),
    "camera_effects: a lens that folds": _mutate_field(
        ("camera_effects",), {"distortion": {"coeffs": [-0.6, 0.0, 0.0, 0.0, 0.0]}},
        ("camera_effects.distortion.coeffs", "folds back")),
    "variation camera_effects low above high": _mutate_field(("variation",), {"camera_effects": {"shutter": [0.8, 0.2]}},
                                                             ("variation.camera_effects.shutter",)),
}


@pytest.mark.parametrize("case", sorted(MANIFEST_CASES))
def test_bad_sequence_input_is_one_line_naming_where(tmp_path, capsys, case):
    d, data = _base(tmp_path)
    written, needles = MANIFEST_CASES[case](d, data)
    manifest = d / "s.yaml"
    if written is None:
        write_yaml(manifest, data)
    status, err = _cli(capsys, "render", manifest, "--out", tmp_path / "out", "--res", "16x12", "--spp", "1",
                       "--quiet", "--passes", "depth,instance")
    _assert_one_line(status, err, *needles)
    assert not _files_outside(tmp_path, [d, tmp_path / "out"])


HUMAN_CASES = {
    "NaN betas": ({"betas": np.array([np.nan] * 10)}, ("betas", "NaN")),
    "2-D betas": ({"betas": np.zeros((6, 10))}, ("betas", "(6, 10)")),
    "12-wide hand pose without use_pca": ({"left_hand_pose": np.zeros((6, 12))}, ("left_hand_pose", "use_pca")),
    "expression beyond the model": ({"expression": np.zeros((6, 500))}, ("expression", "500 coefficients")),
}


@pytest.mark.parametrize("case", sorted(HUMAN_CASES))
def test_bad_motion_is_one_line_naming_the_field(tmp_path, capsys, standin_path, case):
    d, data = _base(tmp_path, standin_path)
    overrides, needles = HUMAN_CASES[case]
    np.savez(d / "motion.npz", **zero_motion(6, **overrides))
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--res", "16x12", "--spp", "1",
                       "--quiet", "--camera", _camera(tmp_path, 16, 12))
    _assert_one_line(status, err, "motion.npz", *needles)


def test_body_texture_missing_or_unreadable(tmp_path, capsys, standin_path):
    d, data = _base(tmp_path, standin_path)
    data["human"]["texture"] = "skin.png"
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--res", "16x12", "--spp", "1",
                       "--quiet")
    _assert_one_line(status, err, "skin.png", "human.texture")
    (d / "skin.png").write_bytes(os.urandom(200))
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out2", "--res", "16x12", "--spp", "1",
                       "--quiet", "--passes", "rgb,depth")
    _assert_one_line(status, err, "skin.png", "human.texture")


def test_corrupt_actions_file(tmp_path, capsys):
    d, data = _base(tmp_path)
    (d / "actions.npy").write_bytes(os.urandom(128))
    data["actions"] = {"names": ["walk"], "labels": "actions.npy"}
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--quiet")
    _assert_one_line(status, err, "actions.npy", "actions.labels")


# ---- command-line values -----------------------------------------------------------------------
CLI_CASES = {
    "--spp 0": (["render", "{seq}", "--spp", "0"], "--spp"),
    "negative --max-depth": (["render", "{seq}", "--max-depth", "-1"], "--max-depth"),
    "--res 0x0": (["render", "{seq}", "--res", "0x0"], "--res"),
    "absurd --res": (["render", "{seq}", "--res", "100000x100000"], "--res"),
    "too big for memory": (["render", "{seq}", "--res", "16000x12000"], "GiB"),
    "--frames reversed": (["render", "{seq}", "--frames", "5:2"], "--frames"),
    "--frames outside the sequence": (["render", "{seq}", "--frames", "10:20"], "frame 10"),
    "--passes ,": (["render", "{seq}", "--passes", ","], "--passes"),
    "--exposure nan": (["render", "{seq}", "--exposure", "nan"], "--exposure"),
    "scalar variant": (["render", "{seq}", "--variant", "scalar_rgb"], "--variant"),
    "--chunk 0": (["batch", "{dir}", "--chunk", "0"], "--chunk"),
    "--workers 0": (["batch", "{dir}", "--workers", "0"], "--workers"),
    "--proposals 0": (["camera", "{seq}", "--proposals", "0"], "--proposals"),
    "--keyframe-interval 0": (["camera", "{seq}", "--keyframe-interval", "0"], "--keyframe-interval"),
    "augment --scale 0": (["augment", "{seq}", "--object", "cube", "--scale", "0"], "--scale"),
    "augment --scale abc": (["augment", "{seq}", "--object", "cube", "--scale", "abc"], "--scale"),
    "augment --scale 1,2": (["augment", "{seq}", "--object", "cube", "--scale", "1,2"], "--scale"),
    "augment --window -5": (["augment", "{seq}", "--object", "cube", "--window", "-5"], "--window"),
    "annotate --distance -1": (["annotate", "{seq}", "--distance", "-1"], "--distance"),
    "malformed --splits": (["import-trumans", "{dir}", "--splits", "train=1-"], "--splits"),
    "folder with two manifests": (["render", "{dir2}"], "2 sequence manifests"),
    "--spp auto without --target-error": (["render", "{seq}", "--spp", "auto"], "--target-error"),
    "--target-error 0": (["render", "{seq}", "--spp", "auto", "--target-error", "0"], "--target-error"),
    "--amodal of an unknown instance": (["render", "{seq}", "--passes", "depth,amodal", "--amodal", "nope"], "'nope'"),
    "--variation file missing": (["render", "{seq}", "--variation", "{dir}/nope.yaml"], "--variation"),
    "--denoise bogus": (["render", "{seq}", "--denoise", "bogus"], "--denoise"),
    "--denoise-quality best": (["render", "{seq}", "--denoise-quality", "best"], "--denoise-quality"),
    "--distortion with 3 coefficients": (["render", "{seq}", "--distortion", "opencv:0.1,0,0"], "--distortion"),
    "--distortion of an unknown model": (["render", "{seq}", "--distortion", "kannala:0.1"], "--distortion"),
    "--shutter-samples even": (["render", "{seq}", "--shutter", "0.5", "--shutter-samples", "6"], "--shutter-samples"),
    "--shutter above 1": (["render", "{seq}", "--shutter", "1.5"], "--shutter"),
    "motion blur with fewer spp than sub-frames": (["render", "{seq}", "--shutter", "0.5", "--spp", "3"], "7 spp"),
    "--focus on an unknown instance": (["render", "{seq}", "--f-number", "2", "--focus", "nope"], "'nope'"),
    "--f-number with --aperture-radius": (["render", "{seq}", "--f-number", "2", "--aperture-radius", "0.01"],
                                          "not both"),
    "--shake with one number": (["render", "{seq}", "--shake", "0.5"], "--shake"),
    "--shake-band reversed": (["render", "{seq}", "--shake", "0.5,1", "--shake-band", "4,1"], "band_hz"),
    "--jpeg-quality 101": (["render", "{seq}", "--iso", "200", "--jpeg-quality", "101"], "--jpeg-quality"),
    "--effects file missing": (["render", "{seq}", "--effects", "{dir}/nope.yaml"], "--effects"),
}
# Effects refused with their reason and the flag's own name, before any file is written (#30)
EFFECT_CASES = {
    "--distortion not numbers": (["--distortion", "opencv:abc,0,0,0"], ("--distortion", "'abc'")),
    "--shake negative": (["--shake", "-0.3,0.5"], ("--shake", "greater than or equal to 0")),
    "--shake-band above Nyquist": (["--shake", "0.5,1", "--shake-band", "1,40"], ("Nyquist", "15 Hz")),
    "--aperture-radius negative": (["--aperture-radius", "-0.01"], ("--aperture-radius",)),
    "--spp below the sub-frames": (["--spp", "3", "--shutter", "0.5", "--shutter-samples", "5"], ("--spp", "5 spp")),
    "--distortion negative k1": (["--distortion", "opencv:-9,0,0,0", "--res", "64x48"], ("distortion", "folds back")),
}


@pytest.mark.parametrize("case", sorted(EFFECT_CASES))
def test_bad_effects_name_their_flag_and_reason_and_write_nothing(tmp_path, capsys, case):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    flags, needles = EFFECT_CASES[case]
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", *flags)
    _assert_one_line(status, err, *needles)
    assert not any(f in err[0] for f in ("--samples", "--aperture-radius-m", "--rotation-deg", "--band-hz",
                                          "invalid parse_distortion"))
    assert not (tmp_path / "out").exists() or not [p for p in (tmp_path / "out").rglob("*") if p.is_file()]


@pytest.mark.parametrize("ranges, needle", [({"shutter": [0.5, 3.0]}, "shutter: 3"),
                                            ({"jpeg_quality": [0, 50]}, "jpeg_quality: 0"),
                                            ({"iso": [-100, 400]}, "iso: -100")])
def test_variation_ranges_are_checked_against_each_effect(tmp_path, capsys, ranges, needle):
    """Both ends of a drawn range must be values the effect takes (before: a shutter [0.5, 3]
    failed for some seeds with a pydantic dump; jpeg_quality [0, 50] was accepted)."""
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    variation = write_yaml(tmp_path / "variation.yaml", {"camera_effects": ranges})
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--variation", variation)
    _assert_one_line(status, err, needle, "camera_effects")


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_bad_command_line_values_are_refused_before_work(tmp_path, capsys, case):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    two = tmp_path / "two"
    two.mkdir()
    write_yaml(two / "a.yaml", data)
    write_yaml(two / "b.yaml", dict(data, name="other"))
    args, needle = CLI_CASES[case]
    args = [a.format(seq=d / "s.yaml", dir=d, dir2=two) for a in args] + ["--out", str(tmp_path / "out")]
    status, err = _cli(capsys, *args)
    _assert_one_line(status, err, needle)
    assert not list((tmp_path / "out").rglob("*.exr"))  # refused before any frame was rendered


# ---- camera files, output folders, check ---------------------------------------------------------
def _camera(tmp_path, w, h, K=None, m=None, name="cam.json"):
    from camera.pinhole import intrinsics_from_fov, look_at

    K = intrinsics_from_fov(max(w, 1), max(h, 1), 60) if K is None else K
    m = look_at([3, 3, 2], [0, 0, 0]) if m is None else m
    path = tmp_path / name
    path.write_text(json.dumps({"width": w, "height": h, "frames": [{"frame": 0, "K": np.asarray(K).tolist(),
                                                                     "world_to_camera": np.asarray(m).tolist()}]}))
    return path


@pytest.mark.parametrize("case, K, m, size, needle", [
    ("NaN in K", np.full((3, 3), np.nan), None, (16, 12), "K"),
    ("singular K", np.zeros((3, 3)), None, (16, 12), "K"),
    ("width 0", None, None, (0, 12), "width"),
    ("non-rigid world_to_camera", None, np.diag([2.0, 2, 2, 1]), (16, 12), "world_to_camera"),
    ("singular world_to_camera", None, np.diag([0.0, 0, 0, 1]), (16, 12), "world_to_camera"),
])
def test_bad_camera_files(tmp_path, capsys, case, K, m, size, needle):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    cam = _camera(tmp_path, *size, K=K, m=m)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--camera", cam, "--quiet")
    _assert_one_line(status, err, "cam.json", needle)
    assert not (tmp_path / "out").exists()  # the folder the command made for nothing is gone


def test_failed_command_keeps_a_folder_it_did_not_make(tmp_path, capsys):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "mine.txt").write_text("the user's")
    cam = _camera(tmp_path, 16, 12, K=np.zeros((3, 3)))
    status, _ = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--camera", cam, "--quiet")
    assert status == 2 and (tmp_path / "out" / "mine.txt").read_text() == "the user's"


def test_output_folder_that_is_a_file(tmp_path, capsys):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    (tmp_path / "out").write_text("a file")
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out")
    _assert_one_line(status, err, "output folder is a file")


def test_output_folder_that_cannot_be_created(tmp_path, capsys):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", "/proc/hsi-render-cannot-write-here")
    _assert_one_line(status, err, "cannot create the output folder")


def test_full_disk_is_one_line_and_leaves_no_temporary(tmp_path, monkeypatch):
    import errno

    from scenes.errors import InputError
    from scenes.io_utils import write_json

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(InputError, match="no space left") as info:
        write_json(tmp_path / "a.json", {"x": 1})
    assert "a.json" in str(info.value) and not list(tmp_path.iterdir())


def test_check_refuses_a_missing_folder_and_reports_corrupt_files(tmp_path, capsys, demo_manifest):
    status, err = _cli(capsys, "check", tmp_path / "nowhere")
    _assert_one_line(status, err, "nowhere", "not found")
    out = tmp_path / "r"
    _cli(capsys, "render", demo_manifest, "--out", out, "--res", "24x18", "--spp", "1", "--frames", "0:2", "--quiet")
    (out / "rgb" / "000000.png").write_bytes((out / "rgb" / "000000.png").read_bytes()[:60])  # truncated
    (out / "preview" / "depth" / "000001.png").write_bytes(os.urandom(100))
    from render import check_output

    _, problems = check_output(out)
    assert any("rgb/000000.png corrupt" in p for p in problems) and any("depth/000001.png corrupt" in p for p in problems)
    (out / "camera.json").write_text("{ not json")
    _, problems = check_output(out)
    assert problems and "camera.json: cannot read the JSON" in problems[0]


def test_odd_resolution_writes_a_real_mp4(tmp_path, capsys, demo_manifest):
    out = tmp_path / "r"
    status, _ = _cli(capsys, "render", demo_manifest, "--out", out, "--res", "65x49", "--spp", "1",
                     "--frames", "0:2", "--quiet")
    assert status == 0 and (out / "preview.mp4").stat().st_size > 1000


# ---- names from data never leave the output folder ------------------------------------------------
def test_import_trumans_refuses_escaping_names(tmp_path, capsys):
    """A release whose object name is '../../x/ESCAPED' and whose segment is '..': refused, and
    nothing lands outside --out."""
    from tests.test_trumans_release import write_release

    root = tmp_path / "release"
    write_release(root, object_name="../../x/ESCAPED")
    status, err = _cli(capsys, "import-trumans", root, "--out", tmp_path / "out")
    _assert_one_line(status, err, "ESCAPED", "cannot be used as a file name")
    assert not _files_outside(tmp_path, [root, tmp_path / "out"])
    root2 = tmp_path / "release2"
    write_release(root2, segment_name="..")
    status, err = _cli(capsys, "import-trumans", root2, "--out", tmp_path / "out2")
    _assert_one_line(status, err, "segment name")
    assert not _files_outside(tmp_path, [root, root2, tmp_path / "out", tmp_path / "out2"])


def test_batch_reports_bad_manifests_and_never_writes_outside(tmp_path, capsys):
    d, data = _base(tmp_path)
    write_yaml(d / "good.yaml", data)
    write_yaml(d / "escape.yaml", dict(data, name="../../ESCAPED_SEQ"))
    (d / "broken.yaml").write_text("format: hsi-render/sequence-1\nname: [unclosed\n")
    status, _ = _cli(capsys, "batch", d, "--out", tmp_path / "out", "--res", "16x12", "--spp", "1", "--quiet",
                     "--passes", "depth,instance")
    failures = json.loads((tmp_path / "out" / "failures.json").read_text())
    failed = {f["unit"]["manifest"].split("/")[-1]: f["error"] for f in failures}
    assert status == 1 and set(failed) == {"escape.yaml", "broken.yaml"}
    assert "line" in failed["broken.yaml"] and "file name" in failed["escape.yaml"]
    assert (tmp_path / "out" / "seq" / "exr" / "000005.exr").is_file()
    assert not _files_outside(tmp_path, [d, tmp_path / "out"])


# ---- processes: signals, kills, concurrent runs --------------------------------------------------
def _hsi(*args, **kwargs):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "render.cli", *map(str, args)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def _children_alive(pid):
    out = subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines()[1:] if f"hsi-render-marker-{pid}" in line or
            (line.split()[1] == str(pid) and "python" in line)]


def _wait_for(predicate, timeout=120.0):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def test_sigterm_stops_render_cleanly(tmp_path, demo_manifest):
    out = tmp_path / "r"
    proc = _hsi("render", demo_manifest, "--out", out, "--res", "64x48", "--spp", "4", "--quiet")
    assert _wait_for(lambda: len(list((out / "exr").glob("*.exr"))) >= 2), proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip() and "Warp" not in line and "Module " not in line]
    assert proc.returncode == 143 and "Traceback" not in err
    assert lines[-1].startswith("hsi-render: stopped by SIGTERM")
    assert not list(out.rglob(".*.tmp-*"))


def test_batch_workers_die_with_a_killed_parent_and_a_second_run_is_refused(tmp_path, demo_manifest):
    import yaml

    data_dir = tmp_path / "data"
    data_dir.mkdir()
    from scenes.sequence.manifest import absolute_paths

    data = yaml.safe_load(demo_manifest.read_text())
    absolute_paths(data, demo_manifest.parent)
    write_yaml(data_dir / "s.yaml", data)
    out = tmp_path / "out"
    proc = _hsi("batch", data_dir, "--out", out, "--res", "32x24", "--spp", "2", "--chunk", "2", "--quiet")
    try:
        assert _wait_for(lambda: (out / "demo" / "camera.json").is_file()), "the batch wrote no camera.json"
        # a second run on the same folder refuses at once
        second = _hsi("batch", data_dir, "--out", out, "--quiet")
        _, err2 = second.communicate(timeout=120)
        assert second.returncode == 2 and "another hsi-render batch" in err2 and "Traceback" not in err2
        workers = lambda: [l for l in subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True)
                           .stdout.splitlines() if l.split()[1] == str(proc.pid)]  # noqa: E731
        assert _wait_for(lambda: any("multiprocessing" in l for l in workers()))
        worker_pids = [int(l.split()[0]) for l in workers() if "multiprocessing" in l]
    finally:  # a failed check must not leave the batch running
        proc.kill()
        proc.communicate(timeout=30)
    alive = lambda: [p for p in worker_pids if os.path.exists(f"/proc/{p}") and  # noqa: E731
                     "Z" not in open(f"/proc/{p}/stat").read().split()[2]]
    assert _wait_for(lambda: not alive(), timeout=10), f"workers {alive()} outlived their parent"


def test_sweep_removes_only_temporaries_of_dead_processes(tmp_path):
    from scenes.io_utils import sweep_temporaries

    live = tmp_path / f".a.exr.tmp-{os.getpid()}.exr"            # this process: alive
    dead_pid = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout.strip()
    dead = tmp_path / f".b.exr.tmp-{dead_pid}.exr"
    live.write_text("x")
    dead.write_text("x")
    removed = sweep_temporaries(tmp_path)
    assert removed == [dead] and live.exists() and not dead.exists()


def test_corrupt_release_object_pose_is_an_input_error(tmp_path, capsys):
    from tests.test_trumans_release import write_release

    root = tmp_path / "release"
    write_release(root)
    (root / "Object_all" / "Object_pose" / "seg_a.npy").write_bytes(b"\x93NUMPY" + os.urandom(120))
    status, err = _cli(capsys, "import-trumans", root, "--out", tmp_path / "out")
    _assert_one_line(status, err, "seg_a.npy")


def test_a_folder_with_one_manifest_is_the_sequence(tmp_path, capsys):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d, "--out", tmp_path / "out", "--res", "16x12", "--spp", "1", "--quiet",
                       "--passes", "depth,instance")
    assert status == 0 and (tmp_path / "out" / "exr" / "000005.exr").is_file(), err


def test_listed_variants_work_or_say_why_in_one_line(tmp_path, capsys):
    """llvm_ad_spectral renders; cuda_* without a GPU is one line (on a GPU machine: renders)."""
    from PIL import Image

    d, data = _base(tmp_path)
    data["lights"] = [{"type": "constant", "radiance": 1.0}]
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "preview", d / "s.yaml", "--frame", "0", "--out", tmp_path / "spectral.png",
                       "--res", "24x18", "--spp", "4", "--variant", "llvm_ad_spectral")
    assert status == 0, err
    assert np.asarray(Image.open(tmp_path / "spectral.png")).mean() > 20
    status, err = _cli(capsys, "preview", d / "s.yaml", "--frame", "0", "--out", tmp_path / "cuda.png",
                       "--res", "24x18", "--spp", "4", "--variant", "cuda_ad_rgb")
    if status != 0:
        _assert_one_line(status, err, "cuda_ad_rgb", "GPU")


# ---- exporters: one line for what they cannot export ---------------------------------------------

@pytest.fixture(scope="module")
def gt_only_render(demo_manifest, tmp_path_factory):
    """Four demo frames with depth alone: no instance channel, no amodal masks."""
    from render import RenderSettings, render_sequence

    out = tmp_path_factory.mktemp("gt_only") / "out"
    render_sequence(demo_manifest, out, RenderSettings(width=32, height=24, progress=False, video=False,
                                                       passes=("depth",)), frames=range(10, 14))
    return out


def test_exporters_refuse_what_they_cannot_export_in_one_line(gt_only_render, tmp_path, capsys):
    status, err = _cli(capsys, "export-bop", gt_only_render, "--out", tmp_path / "bop")
    _assert_one_line(status, err, "meta.json", "amodal")
    status, err = _cli(capsys, "index", gt_only_render)
    _assert_one_line(status, err, "meta.json", "instance")
    status, err = _cli(capsys, "export-hmr", tmp_path, "--out", tmp_path / "hmr")
    _assert_one_line(status, err, "no rendered sequence")
    (gt_only_render / "annotations" / "smplx_world.npz").rename(tmp_path / "smplx_world.npz")
    try:
        status, err = _cli(capsys, "export-trumans", gt_only_render, "--out", tmp_path / "release")
        _assert_one_line(status, err, "smplx_world.npz")
    finally:
        (tmp_path / "smplx_world.npz").rename(gt_only_render / "annotations" / "smplx_world.npz")
    import json

    meta = json.loads((gt_only_render / "meta.json").read_text())
    (gt_only_render / "meta.json").write_text(json.dumps({**meta, "manifest": str(tmp_path / "gone.yaml")}))
    status, err = _cli(capsys, "export-trumans", gt_only_render, "--out", tmp_path / "release")
    _assert_one_line(status, err, "meta.json", "manifest")
    assert not (tmp_path / "release").exists() and not (tmp_path / "bop").exists()


@pytest.fixture(scope="module")
def amodal_render(demo_manifest, tmp_path_factory):
    from render import RenderSettings, render_sequence

    out = tmp_path_factory.mktemp("amodal") / "out"
    render_sequence(demo_manifest, out, RenderSettings(width=32, height=24, progress=False, video=False,
                                                       passes=("depth", "instance", "amodal")),
                    frames=range(30, 32), annotate=False)
    return out


@pytest.mark.parametrize("forge, needle", [
    (lambda r: {**r, "size": [300000, 300000]}, "the frame's"),   # pycocotools' decoder trusts the size
    (lambda r: {**r, "counts": r["counts"] + "Z1"}, "runs cover"),  # runs past the buffer
    (lambda r: {**r, "counts": "\x7f\x7f"}, "corrupt RLE"),
    (lambda r: {"size": r["size"]}, "counts: str"),
])
def test_a_forged_amodal_mask_is_refused_before_pycocotools_decodes_it(amodal_render, tmp_path, capsys, forge, needle):
    """An amodal record from a downloaded output: size and runs checked against the frame
    before the C decoder sees it, by `view`, `export-bop` and `open_dataset` alike."""
    import shutil

    from render import open_dataset
    from scenes.errors import InputError

    out = tmp_path / "out"
    shutil.copytree(amodal_render, out)
    path = out / "amodal" / "000030.json"
    data = json.loads(path.read_text())
    key = next(iter(data["masks"]))
    data["masks"][key] = forge(data["masks"][key])
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=needle):
        open_dataset(out, fields=("amodal",))[0]
    for command in (["view", out, "--out", tmp_path / "site", "--quiet"], ["export-bop", out, "--out", tmp_path / "bop"]):
        status, err = _cli(capsys, *command)
        _assert_one_line(status, err, needle, "000030.json")


def _tampered_copy(render, tmp_path):
    import shutil

    out = tmp_path / "downloaded"
    shutil.copytree(render, out)
    return out


def test_names_from_a_downloaded_output_never_leave_the_output_folder(amodal_render, tmp_path, capsys):
    """A split or sequence name in meta.json that would make a path outside --out (absolute,
    `..`) is refused in one line by every exporter that makes paths of it; nothing is written
    outside --out."""
    for i, split in enumerate(("../../escaped", "/tmp/escaped-abs")):
        out = _tampered_copy(amodal_render, tmp_path / f"copy{i}")
        meta = json.loads((out / "meta.json").read_text())
        (out / "meta.json").write_text(json.dumps({**meta, "split": split}))
        for command in ("export-hmr", "export-bop"):
            status, err = _cli(capsys, command, out, "--out", tmp_path / "exports" / command)
            _assert_one_line(status, err, "cannot be used as a file name")
    assert not (tmp_path / "escaped").exists() and not Path("/tmp/escaped-abs").exists()
    assert not [p for p in (tmp_path / "exports").rglob("*") if p.is_file()]


def test_a_manifest_instance_named_as_a_path_is_refused(tmp_path, capsys):
    d, data = _base(tmp_path)
    data["rigid"][0]["name"] = "/etc/cron.d/evil"
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out")
    _assert_one_line(status, err, "instance name", "cannot be used as a file name")


@pytest.mark.parametrize("linked, command", [
    ("preview/depth_legend.png", "view"), ("rgb/000030.png", "export-bop"), ("meta.json", "export-bop"),
    ("exr/000031.exr", "index"), ("labels.json", "view"),
])
def test_readers_of_an_output_follow_no_link(amodal_render, tmp_path, capsys, linked, command):
    """A file of a downloaded output that is a link (here to a system file) is never read,
    copied or served: one line naming it (before: /etc/passwd ended up in the site and exports)."""
    out = _tampered_copy(amodal_render, tmp_path)
    target = out / linked
    if target.exists():
        target.unlink()
    target.parent.mkdir(parents=True, exist_ok=True)
    target.symlink_to("/etc/passwd")
    args = [command, out] + (["--out", tmp_path / "x"] if command != "index" else []) + \
        (["--quiet"] if command in ("index", "view") else [])
    status, err = _cli(capsys, *args)
    _assert_one_line(status, err, "symbolic link")
    site_or_export = tmp_path / "x"
    passwd = Path("/etc/passwd").read_bytes()
    assert not [p for p in site_or_export.rglob("*") if p.is_file() and p.read_bytes() == passwd]


@pytest.mark.parametrize("flag", [None, "--effects", "--variation", "--views"])
def test_yaml_nested_20000_deep_is_one_line(tmp_path, capsys, flag):
    """A YAML nested 20,000 deep: one line naming the file (before: RecursionError tracebacks)."""
    d, data = _base(tmp_path)
    deep = tmp_path / "deep.yaml"
    deep.write_text("[" * 20000 + "]" * 20000 + "\n")
    if flag is None:
        status, err = _cli(capsys, "render", deep, "--out", tmp_path / "out")
    else:
        write_yaml(d / "s.yaml", data)
        status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", flag, deep)
    _assert_one_line(status, err, "deep.yaml")


def test_forged_array_sizes_are_refused_before_allocating(body_model, tmp_path, capsys):
    """An npz member whose header declares 1 TiB, a model npz with a huge unused member (only
    the model's members are read), a pickle whose _reconstruct asks for 10^12 elements: one
    line each, nothing allocated."""
    import io
    import zipfile

    from scenes.body.body_model import BodyModel
    from scenes.errors import InputError
    from scenes.importers.safe_pickle import load_numpy_pickle

    raw = {k: v for k, v in np.load(body_model.path).items()}
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2 ** 37,)})
    forged = tmp_path / "forged.npz"
    np.savez(forged, **raw)
    with zipfile.ZipFile(forged, "a") as archive:
        archive.writestr("landmarks_unused.npy", header.getvalue() + b"\0" * 64)
    assert BodyModel.load(forged).num_vertices == body_model.num_vertices  # the unused member is never read
    with zipfile.ZipFile(tmp_path / "terabyte.npz", "w") as archive:
        for key, value in raw.items():
            if key != "v_template":
                buf = io.BytesIO()
                np.save(buf, value)
                archive.writestr(f"{key}.npy", buf.getvalue())
        archive.writestr("v_template.npy", header.getvalue() + b"\0" * 64)
    with pytest.raises(InputError, match="v_template.*declares 1099511627776 bytes"):
        BodyModel.load(tmp_path / "terabyte.npz")
    big = tmp_path / "big.pkl"
    big.write_bytes(b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n\x8a\x06\x00\x10\xa5\xd4\xe8\x00"
                    b"\x85U\x01b\x87R.")
    with pytest.raises(InputError, match="larger than"):
        load_numpy_pickle(big)


def test_huge_ids_cost_what_their_pixels_cost(amodal_render, tmp_path):
    """One pixel with instance id 2^32 - 1 and a labels.json id 10^10: view and index finish in
    bounded time and memory (before: a palette and find_objects up to the id, 32 GiB asked)."""
    import subprocess
    import sys

    from render import read_exr, write_exr

    out = _tampered_copy(amodal_render, tmp_path)
    path = out / "exr" / "000030.exr"
    channels = read_exr(path)
    channels["instance"] = channels["instance"].copy()
    channels["instance"][0, 0] = 2 ** 32 - 1
    write_exr(path, channels)
    labels = json.loads((out / "labels.json").read_text())
    labels["instances"]["10000000000"] = {"name": "far", "class": "other"}
    (out / "labels.json").write_text(json.dumps(labels))
    root = Path(__file__).resolve().parents[1]
    for command in (["view", str(out), "--quiet", "--format", "png"], ["index", str(out), "--quiet"]):
        result = subprocess.run([sys.executable, "-m", "render.cli", *command], cwd=root, capture_output=True,
                                text=True, timeout=180)
        assert result.returncode == 0, result.stderr[-400:]
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "index.parquet").to_pylist()
    assert 2 ** 32 - 1 in next(r for r in rows if r["frame"] == 30)["visible_instances"]


@pytest.mark.parametrize("case", ["faces past the last vertex", "negative face", "texture face past the end",
                                  "NaN v_template", "truncated npz"])
def test_a_broken_model_file_is_one_line_and_leaves_nothing(body_model, tmp_path, capsys, case):
    """Model files a download can break: one line naming the file and field, and the render
    that used it leaves no file behind (before: tracebacks, 13-17 files)."""
    raw = {k: v for k, v in np.load(body_model.path).items()}
    model = tmp_path / "model" / "SMPLX_NEUTRAL.npz"
    model.parent.mkdir()
    if case == "faces past the last vertex":
        raw["f"] = raw["f"].copy()
        raw["f"][0, 0] = len(raw["v_template"])
    elif case == "negative face":
        raw["f"] = raw["f"].astype(np.int64)
        raw["f"][3, 1] = -1
    elif case == "texture face past the end":
        raw["ft"] = raw["ft"].copy()
        raw["ft"][0, 0] = len(raw["vt"]) + 7
    elif case == "NaN v_template":
        raw["v_template"] = raw["v_template"].copy()
        raw["v_template"][5, 1] = np.nan
    np.savez(model, **raw)
    if case == "truncated npz":
        model.write_bytes(model.read_bytes()[: model.stat().st_size // 2])
    d, data = _base(tmp_path, model)
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", "--res", "32x24", "--spp", "1",
                       "--quiet")
    _assert_one_line(status, err, "SMPLX_NEUTRAL.npz")
    assert not (tmp_path / "out").exists() or not [p for p in (tmp_path / "out").rglob("*") if p.is_file()]


@pytest.mark.parametrize("tamper, needle, command", [
    (lambda out: (out / "meta.json").write_text("[1, 2]"), "not an object", "view"),
    (lambda out: (out / "camera.json").write_text(json.dumps({"width": 32, "height": 24})), "frames", "index"),
    (lambda out: (out / "labels.json").write_text(json.dumps({"instances": {"abc": {"name": "x", "class": "y"}}})),
     "integer ids", "view"),
    (lambda out: _json_edit(out / "meta.json", fps=float("nan")), "fps", "view"),
    (lambda out: _json_edit(out / "meta.json", fps=0), "fps", "view"),
    (lambda out: _json_edit(out / "camera.json", frames=[{"frame": 30, "K": [[float("inf")] * 3] * 3,
                                                           "world_to_camera": np.eye(4).tolist()}]), "finite", "index"),
])
def test_a_tampered_output_is_one_line_from_its_readers(amodal_render, tmp_path, capsys, tamper, needle, command):
    """meta.json a list, camera.json without frames, labels.json id "abc", NaN or zero fps,
    infinite K: open_dataset raises the project's one error naming the file, and a command that
    reads that file says so in one line; `check` names the infinite K too."""
    from render import check_output, open_dataset
    from scenes.errors import InputError

    out = _tampered_copy(amodal_render, tmp_path)
    tamper(out)
    with pytest.raises(InputError, match=needle):
        ds = open_dataset(out, fields=("instance", "K"))
        ds.sequences[0].labels, ds.sequences[0].cameras, ds.sequences[0].meta
        ds[0]
    args = [command, out, "--quiet"] + (["--out", tmp_path / "site"] if command == "view" else [])
    status, err = _cli(capsys, *args)
    _assert_one_line(status, err, needle)
    if needle == "finite":
        assert any("camera.json" in p and "finite" in p and "frame 30" in p for p in check_output(out)[1])


def _json_edit(path, **changes):
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("flags", [["--shake", "inf,inf"], ["--shake-band", "0.5,inf"], ["--aperture-radius", "inf"],
                                   ["--f-number", "1e-30"], ["--iso", "inf"], ["--focus", "nan", "--f-number", "2"]])
def test_infinite_or_absurd_effects_are_refused(tmp_path, capsys, flags):
    d, data = _base(tmp_path)
    write_yaml(d / "s.yaml", data)
    status, err = _cli(capsys, "render", d / "s.yaml", "--out", tmp_path / "out", *flags)
    _assert_one_line(status, err)
    assert not (tmp_path / "out").exists() or not [p for p in (tmp_path / "out").rglob("*") if p.is_file()]


def test_focus_at_infinity_is_a_lens_not_an_error(tmp_path, capsys, demo_manifest):
    """`--focus inf` (focused at infinity, legitimate) renders through the thin lens and is
    written as the word "infinity", which strict JSON parsers read (before: refused, and
    earlier a uniform grey frame with `Infinity` in camera.json)."""
    out = tmp_path / "out"
    status, err = _cli(capsys, "render", demo_manifest, "--out", out, "--res", "32x24", "--spp", "2",
                       "--frames", "30:31", "--passes", "rgb", "--f-number", "2", "--focus", "inf", "--quiet")
    assert status == 0, err
    text = (out / "camera.json").read_text()
    frame = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))["frames"][0]
    assert frame["focus_distance_m"] == "infinity" and frame["aperture_radius_m"] > 0
    from render import read_exr

    rgb = np.stack([read_exr(out / "exr" / "000030.exr")[c] for c in "RGB"], -1)
    assert np.isfinite(rgb).all() and rgb.std() > 0.01  # an image, not a uniform frame


def _many_people(tmp_path, standin_path, count, frames=6, name=None):
    d, data = _base(tmp_path, standin_path, frames)
    person = data.pop("human")
    data["humans"] = [{**person, "name": name or f"p{k}"} for k in range(count)]
    return write_yaml(d / "seq.yaml", data)


@pytest.mark.parametrize("command", ["render", "export"])
def test_sigterm_stops_a_long_list_of_people_while_it_loads(tmp_path, standin_path, command):
    """64 people, each a 120 fps motion to read and resample (half a second each): SIGTERM while
    they load stops the command at the next person (exit 143, one line), as between frames."""
    manifest = _many_people(tmp_path, standin_path, 64, frames=3000)
    np.savez(tmp_path / "in" / "motion.npz", **zero_motion(12000), mocap_framerate=np.array(120.0))
    out = tmp_path / "out"
    args = ["--out", out, "--res", "32x24", "--spp", "1", "--quiet"] if command == "render" else \
        ["--frame", "1", "--out", out / "frame.glb"]
    proc = _hsi(command, manifest, *args)
    time.sleep(5)  # past the imports, into the people (they take 30 s)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    t0 = time.perf_counter()
    _, err = proc.communicate(timeout=120)
    assert time.perf_counter() - t0 < 10, err[-800:]
    assert proc.returncode == 143 and "Traceback" not in err, err[-800:]
    assert [line for line in err.splitlines() if line.strip()][-1].startswith("hsi-render: stopped by SIGTERM")


def test_people_beyond_the_bound_and_repeated_names_are_one_line_before_any_motion_is_read(tmp_path, standin_path,
                                                                                            capsys):
    manifest = _many_people(tmp_path, standin_path, 65)
    status, err = _cli(capsys, "export", manifest, "--frame", 1, "--out", tmp_path / "o.glb")
    _assert_one_line(status, err, "humans", "64")
    (tmp_path / "in" / "motion.npz").unlink()  # no motion read: the names fail first
    manifest = _many_people(tmp_path, standin_path, 3, name="same")
    (tmp_path / "in" / "motion.npz").unlink()
    status, err = _cli(capsys, "export", manifest, "--frame", 1, "--out", tmp_path / "o.glb")
    _assert_one_line(status, err, "humans[1].name", "used twice")


def test_a_missing_motion_names_its_person_and_a_repeated_warning_is_said_once(tmp_path, standin_path, capsys):
    manifest = _many_people(tmp_path, standin_path, 3)
    import yaml

    data = yaml.safe_load(manifest.read_text())
    data["humans"][1]["motion"] = "gone.npz"
    write_yaml(manifest, data)
    status, err = _cli(capsys, "export", manifest, "--frame", 1, "--out", tmp_path / "o.glb")
    _assert_one_line(status, err, "humans[1].motion", "gone.npz")
    # the same warning for each of five people (a 120 fps motion resampled): once, then its count
    d = tmp_path / "in"
    np.savez(d / "fast.npz", **zero_motion(24))
    data["humans"] = [{**data["humans"][0], "name": f"q{k}", "motion": "fast.npz"} for k in range(5)]
    data["fps"] = 30
    write_yaml(manifest, data)
    motion = dict(np.load(d / "fast.npz"))
    np.savez(d / "fast.npz", **motion, mocap_framerate=np.array(120.0))
    run = _hsi("export", manifest, "--frame", 1, "--out", tmp_path / "o.glb")
    _, stderr = run.communicate(timeout=300)
    repeated = [line for line in stderr.splitlines() if "resampled" in line]
    assert run.returncode == 0 and len(repeated) == 2 and "said 5 times" in repeated[1], stderr


def test_shake_past_a_hands_is_one_line(tmp_path, capsys, demo_manifest):
    """--shake 1e300,1e300 once reached the shake's SVD as inf (a traceback): bounded at 30 degrees, 100 cm."""
    status, err = _cli(capsys, "render", demo_manifest, "--out", tmp_path / "o", "--shake", "1e300,1e300")
    _assert_one_line(status, err, "--shake")
    assert not (tmp_path / "o").exists()
