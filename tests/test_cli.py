"""The command line end to end on tiny settings, and its error handling."""
import json
import subprocess
import sys

import numpy as np
import pytest

from render.cli import main


def test_demo_runs_the_whole_pipeline(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "12", "--res", "48x36", "--spp", "2", "--quiet"]) == 0
    render = tmp_path / "render"
    for rel in ("exr/000011.exr", "rgb/000000.png", "preview.mp4", "camera.json", "camera_plan.json",
                "labels.json", "meta.json", "annotations/contact.npz", "annotations/keypoints.npz",
                "annotations/penetration.json", "annotations/plots/penetration_curve.png",
                "plots/camera_map.png", "plots/camera_visibility.png"):
        assert (render / rel).is_file(), rel
    assert (tmp_path / "sequence" / "sequence.yaml").is_file()
    assert "outputs under" in capsys.readouterr().out
    contact = np.load(render / "annotations" / "contact.npz")
    assert contact["contact"].shape == (12, 10475) and contact["contact_instance"].dtype == np.int32
    kp = np.load(render / "annotations" / "keypoints.npz")
    assert kp["joints_2d"].shape == (12, 55, 2) and set(np.unique(kp["visibility"])) <= {0, 1, 2}


def test_preview_export_camera_annotate_commands(tmp_path, demo_manifest):
    png = tmp_path / "p.png"
    assert main(["preview", str(demo_manifest), "--frame", "3", "--res", "40x30", "--spp", "2", "--out", str(png)]) == 0
    assert png.stat().st_size > 100
    assert main(["export", str(demo_manifest), "--frame", "3", "--out", str(tmp_path / "f.glb")]) == 0
    assert main(["camera", str(demo_manifest), "--out", str(tmp_path / "cam"), "--plot", "--res", "40x30"]) == 0
    plan = json.loads((tmp_path / "cam" / "camera_plan.json").read_text())
    assert len(plan["chosen"]) == len(plan["keyframes"])
    assert main(["annotate", str(demo_manifest), "--out", str(tmp_path / "cam"), "--quiet"]) == 0
    world = np.load(tmp_path / "cam" / "annotations" / "smplx_camera.npz")
    assert world["K"].shape == (40, 3, 3)


def test_camera_frame_params_reproduce_the_body_in_camera_coordinates(tmp_path, demo_manifest, demo_assembler):
    """SMPL-X parameters written for the camera frame, run through the body model, give the
    world body transformed by world_to_camera (an independent check of the re-parameterisation)."""
    main(["camera", str(demo_manifest), "--out", str(tmp_path), "--res", "40x30"])
    main(["annotate", str(demo_manifest), "--out", str(tmp_path), "--quiet"])
    cam = np.load(tmp_path / "annotations" / "smplx_camera.npz")
    t = 17
    model = demo_assembler.body_model
    out = model.forward(cam["global_orient"][t:t + 1], cam["body_pose"][t:t + 1], cam["left_hand_pose"][t:t + 1],
                        cam["right_hand_pose"][t:t + 1], cam["transl"][t:t + 1], betas=cam["betas"],
                        with_normals=False)
    w2c = cam["world_to_camera"][t]
    expected = demo_assembler.body(t).vertices @ w2c[:3, :3].T + w2c[:3, 3]
    np.testing.assert_allclose(out.vertices[0], expected, atol=1e-4)


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:  # refused while parsing the arguments
        main(["render", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "missing.yaml" in err and "not found" in err
    assert not (tmp_path / "o").exists()


def test_console_script_help():
    result = subprocess.run([sys.executable, "-m", "render.cli", "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "import-trumans" in result.stdout


def test_annotate_without_a_camera_writes_the_world_parameters(tmp_path, demo_manifest, demo_assembler):
    """smplx_world.npz needs no camera: written without --camera, and it reproduces the world
    body through the model (model_to_world folded into global_orient/transl)."""
    assert main(["annotate", str(demo_manifest), "--out", str(tmp_path), "--quiet"]) == 0
    annotations = tmp_path / "annotations"
    assert not (annotations / "keypoints.npz").exists() and not (annotations / "smplx_camera.npz").exists()
    world = np.load(annotations / "smplx_world.npz")
    t = 9
    out = demo_assembler.body_model.forward(world["global_orient"][t:t + 1], world["body_pose"][t:t + 1],
                                            world["left_hand_pose"][t:t + 1], world["right_hand_pose"][t:t + 1],
                                            world["transl"][t:t + 1], betas=world["betas"], with_normals=False)
    np.testing.assert_allclose(out.vertices[0], demo_assembler.body(t).vertices, atol=1e-4)


def test_preview_shows_what_render_writes_for_that_frame(tmp_path, demo_manifest):
    """`preview` uses render's camera (the planner's path, with shake) and the frame's own
    sampler seed: its PNG is render's rgb/<frame>.png (before: a fixed look-at camera, the body
    seen from behind where render saw it from the front)."""
    from PIL import Image

    common = ["--res", "40x30", "--spp", "2", "--denoise", "none", "--shake", "0.3,0.5"]
    assert main(["render", str(demo_manifest), "--out", str(tmp_path / "r"), "--frames", "20:22", "--passes", "rgb",
                 "--quiet", *common]) == 0
    assert main(["preview", str(demo_manifest), "--frame", "21", "--out", str(tmp_path / "p.png"), *common]) == 0
    rendered = np.asarray(Image.open(tmp_path / "r" / "rgb" / "000021.png"), np.int16)
    preview = np.asarray(Image.open(tmp_path / "p.png"), np.int16)
    assert np.abs(rendered - preview).max() <= 1


def test_a_quiet_render_says_one_line_and_nothing_else(tmp_path, demo_manifest):
    """--quiet: "wrote DIR" and nothing on stderr: no Warp CUDA-driver or module-load lines
    (native writes: run in a fresh process), no "not watertight" notes about the demo's own
    meshes, no timings dictionary."""
    import subprocess
    import sys

    out = tmp_path / "q"
    result = subprocess.run([sys.executable, "-m", "render.cli", "render", str(demo_manifest), "--out", str(out),
                             "--frames", "0:2", "--res", "32x24", "--spp", "1", "--quiet"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"wrote {out}" and result.stderr.strip() == "", (result.stdout, result.stderr)


def test_help_explains_every_option_and_shows_defaults():
    """Every option and positional of every command has help text, and a default is shown."""
    import argparse

    from render.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    bare = [f"{name} {a.option_strings[-1] if a.option_strings else a.dest}" for name, p in commands.items()
            for a in p._actions if not a.help and a.dest != "help"]
    assert bare == []
    text = commands["render"].format_help()
    assert "A:B" in text and "(default: 0)" in text and "(default: llvm_ad_rgb)" in text


def test_view_serve_refuses_a_bad_or_taken_port_before_building(tmp_path, capsys, demo_manifest):
    import socket

    out = tmp_path / "r"
    assert main(["render", str(demo_manifest), "--out", str(out), "--frames", "0:2", "--res", "32x24",
                 "--passes", "depth,instance", "--quiet"]) == 0
    capsys.readouterr()
    try:
        status = main(["view", str(out), "--serve", "99999", "--quiet"])
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "--serve" in err[0] and "65535" in err[0]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        status = main(["view", str(out), "--serve", str(port), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and f"127.0.0.1:{port}" in err[0]
    assert not (out / "site").exists()  # refused before any image was encoded
