"""Denoising (render/pathtrace/denoise.py): analytic radiance, untouched ground truth, guides against a
high-spp aov render, reproducibility, and clear errors for a backend that cannot run."""
import json

import numpy as np
import pytest
import trimesh

from tests.conftest import write_yaml

W, H = 48, 36


def _plane_sequence(tmp_path, albedo=0.5):
    """A diffuse plane filling the view under a constant environment of radiance 1: every
    pixel's radiance is exactly `albedo` (the plane hides only the hemisphere behind it)."""
    # wound to face the camera at the origin (-x): Mitsuba's diffuse BSDF is one-sided
    plane = trimesh.Trimesh([[3, -20, -20], [3, 20, -20], [3, 20, 20], [3, -20, 20]], [[0, 2, 1], [0, 3, 2]])
    plane.export(tmp_path / "wall.obj")
    return write_yaml(tmp_path / "s.yaml", {"name": "plane", "frames": 2, "lights": [{"type": "constant", "radiance": 1.0}],
                                            "static": [{"name": "wall", "class": "wall", "mesh": "wall.obj",
                                                        "material": {"base_color": [albedo] * 3, "roughness": 1.0}}]})


def _renderer(path, **kw):
    from render import FrameRenderer, RenderSettings
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    return FrameRenderer(SceneAssembler(load_sequence(path)), RenderSettings(width=W, height=H, progress=False, **kw))


def _camera():
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at

    return PinholeCamera(intrinsics_from_fov(W, H, 60), look_at([0, 0, 0], [1, 0, 0]), W, H)


def test_denoised_flat_lit_plane_approaches_the_analytic_radiance(tmp_path):
    """At 4 spp the raw estimate is up to ~60 % off; denoised, every pixel is within 2 % and the
    mean within 0.5 %. (#12 asks for 1 % at every pixel: measured 0.9-1.9 % at worst, OIDN's
    low-frequency residual, so not met. Mirror padding at the border took the worst pixel from
    22-45 % to this.)"""
    renderer = _renderer(_plane_sequence(tmp_path), spp=4, passes=("rgb", "noisy"), denoise="oidn")
    rgb, gt = renderer.render(0, _camera())
    error, raw = np.abs(rgb / 0.5 - 1), np.abs(gt.noisy / 0.5 - 1)
    assert error.max() < 0.02 and error.mean() < 0.005
    assert raw.max() > 0.2  # the input really is noisy (the test can fail)


def test_denoising_never_touches_ground_truth(demo_manifest):
    from render import fixed_camera

    plain, denoised = (_renderer(demo_manifest, spp=2, denoise=d) for d in ("none", "oidn"))
    camera = fixed_camera(plain.assembler, W, H)
    (rgb_a, gt_a), (rgb_b, gt_b) = plain.render(7, camera), denoised.render(7, camera)
    for name in ("depth", "normal", "instance", "semantic", "contact", "part", "alpha"):
        np.testing.assert_array_equal(getattr(gt_a, name), getattr(gt_b, name), err_msg=name)
    assert not np.array_equal(rgb_a, rgb_b)


def test_guides_equal_a_high_spp_aov_render(demo_manifest):
    """The 4-spp guides against a 256-spp aov render through the same box film."""
    from render import Denoiser
    from render import fixed_camera

    renderer = _renderer(demo_manifest, spp=2, passes=("rgb", "guides"), denoise="oidn")
    camera = fixed_camera(renderer.assembler, W, H)
    _, gt = renderer.render(11, camera)
    mi = renderer.rgb_scene.mi
    aov = mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"})
    ref = np.asarray(mi.render(renderer.rgb_scene.scene, sensor=renderer.rgb_scene.sensor, integrator=aov, spp=256,
                               seed=3))
    assert np.abs(gt.guide_albedo - ref[..., :3]).mean() < 0.02
    assert np.abs(gt.guide_albedo - ref[..., :3]).max() < 0.45  # edge pixels at 4 spp: partial coverage of contrasty edges
    # normals as averaged over the pixel's samples (OIDN's convention), not renormalised
    normal_error = np.abs(gt.guide_normal - ref[..., 3:6])
    assert normal_error.mean() < 0.05 and np.median(normal_error) < 1e-3  # measured 0.029 and 6e-8 (2 spp)
    length = np.linalg.norm(gt.guide_normal, axis=-1)
    assert (length < 1 + 1e-4).all() and np.mean(np.abs(length - 1) < 1e-3) > 0.75  # measured 0.86
    assert (length < 0.9).sum() > 10  # measured 190: edge pixels whose samples saw two surfaces
    assert Denoiser("oidn", "llvm_ad_rgb").describe()["guides"].startswith("aov")


def test_same_input_same_output_in_one_process(tmp_path):
    from render import Denoiser, Guides

    rng = np.random.default_rng(0)
    noisy = rng.gamma(2.0, 0.2, (H, W, 3)).astype(np.float32)
    guides = Guides(np.full((H, W, 3), 0.5, np.float32), np.tile(np.float32([0, 0, 1]), (H, W, 1)))
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    np.testing.assert_array_equal(denoiser(noisy, guides), denoiser(noisy, guides))


def test_exr_holds_the_denoised_image_and_the_raw_one_on_request(tmp_path, demo_manifest):
    from render import RenderSettings, render_sequence
    from render import read_exr

    settings = RenderSettings(width=W, height=H, spp=2, progress=False, video=False, denoise="oidn",
                              passes=("rgb", "depth", "instance", "noisy", "guides"))
    meta = render_sequence(demo_manifest, tmp_path / "out", settings, frames=[5], annotate=False)
    exr = read_exr(tmp_path / "out" / "exr" / "000005.exr")
    assert {"R", "noisy.R", "guide_albedo.G", "guide_normal.Z", "depth.Z"} <= set(exr)
    assert not np.array_equal(exr["R"], exr["noisy.R"])
    assert meta["denoise"]["denoiser"] == "oidn" and meta["denoise"]["device"] == "cpu"
    assert json.loads((tmp_path / "out" / "meta.json").read_text())["denoise"]["version"]
    from render import check_output

    assert check_output(tmp_path / "out")[1] == []


def test_optix_without_a_cuda_variant_is_one_clear_line(tmp_path, capsys, demo_manifest):
    from render.cli import main

    status = main(["preview", str(demo_manifest), "--frame", "0", "--out", str(tmp_path / "p.png"),
                   "--denoise", "optix"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert status == 2 and len(err) == 1 and "cuda" in err[0] and "--denoise oidn" in err[0]


def test_denoised_frames_are_bit_identical_across_processes(tmp_path, demo_manifest):
    """Two processes render and denoise the same frame: the same bytes (box film, fixed seed)."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, numpy as np\n"
            "from scenes.assembler import SceneAssembler\n"
            "from scenes.sequence.manifest import load_sequence\n"
            "from render import FrameRenderer, RenderSettings, fixed_camera\n"
            "a = SceneAssembler(load_sequence(sys.argv[1]))\n"
            "r = FrameRenderer(a, RenderSettings(width=48, height=36, spp=4, progress=False, denoise='oidn'))\n"
            "rgb, _ = r.render(9, fixed_camera(a, 48, 36))\n"
            "np.save(sys.argv[2], rgb)\n")
    root = Path(__file__).resolve().parents[1]
    for i in (1, 2):
        subprocess.run([sys.executable, "-c", code, str(demo_manifest), str(tmp_path / f"{i}.npy")], cwd=root,
                       check=True, capture_output=True, timeout=300)
    np.testing.assert_array_equal(np.load(tmp_path / "1.npy"), np.load(tmp_path / "2.npy"))


def test_spp_auto_picks_the_smallest_spp_reaching_the_target(demo_manifest):
    from render import RenderSettings, fixed_camera
    from render import choose_spp
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(demo_manifest))
    camera = fixed_camera(assembler, 96, 72)
    chosen = {}
    for denoise in ("none", "oidn"):
        settings = RenderSettings(width=96, height=72, denoise=denoise, progress=False)
        for target in ((0.3, 0.03) if denoise == "none" else (0.03,)):
            spp, quality, report = choose_spp(assembler, settings, camera, 10, target)
            assert report["reached"] and report["chosen_relative_mse"] <= target
            for q in {t["quality"] for t in report["tried"]}:  # per quality: the first spp that reached it
                runs = [t for t in report["tried"] if t["quality"] == q]
                assert all(t["relative_mse"] > target for t in runs[:-1])
            reached = [t for t in report["tried"] if t["relative_mse"] <= target]
            fastest = min(reached, key=lambda t: t["seconds"])
            assert (spp, quality) == (fastest["spp"], fastest["quality"] or settings.denoise_quality)
            if denoise == "oidn":
                assert {t["quality"] for t in report["tried"]} == {"high", "balanced", "fast"}
            chosen[denoise, target] = report
    assert chosen["none", 0.3]["chosen_spp"] < chosen["none", 0.03]["chosen_spp"]
    # denoising reaches the target sooner (at some quality)
    assert min(t["spp"] for t in chosen["oidn", 0.03]["tried"] if t["relative_mse"] <= 0.03) < \
        chosen["none", 0.03]["chosen_spp"]


def test_spp_auto_choice_is_within_the_target_against_a_converged_render(demo_manifest):
    """The pilot's reference is averaged from renders whose own error is at most a quarter of the
    target (raised from 2 x 256 spp where needed) at the render's resolution, and the chosen
    (spp, quality), rendered afresh at a frame seed, is within the target measured against an
    independent converged render (two 2048-spp renders at other seeds, their own error
    subtracted). A target no reference can verify is refused in one line."""
    from render import RenderSettings, fixed_camera, relative_mse, render_rgb
    from render import choose_spp
    from render.pathtrace.scene import MitsubaScene
    from render.pathtrace.spp_pilot import REFERENCE_SHARE
    from scenes.assembler import SceneAssembler
    from scenes.errors import InputError
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(demo_manifest))
    camera = fixed_camera(assembler, 40, 30)
    scene = MitsubaScene(assembler, "llvm_ad_rgb", 40, 30, 8, camera=camera)
    scene.set_frame(assembler.frame(10), camera)
    a, b = render_rgb(scene, 2048, 91), render_rgb(scene, 2048, 92)
    converged, converged_error = (a + b) / 2, relative_mse(a, b) / 4
    target = 0.01
    assert converged_error < target / 10
    for denoise in ("none", "oidn"):
        settings = RenderSettings(width=40, height=30, denoise=denoise, progress=False)
        spp, quality, report = choose_spp(assembler, settings.path_tracing, camera, 10, target)
        assert report["reached"] and report["pilot_resolution"] == [40, 30]
        assert report["reference_own_error"] <= REFERENCE_SHARE * target
        if denoise == "none":
            image = render_rgb(scene, spp, 12345)
        else:
            from render import Denoiser

            image = Denoiser("oidn", "llvm_ad_rgb", quality).render(scene, spp, 12345).rgb
        error = relative_mse(image, converged) - converged_error
        assert error <= target, (denoise, spp, quality, error, report["chosen_relative_mse"])
    with pytest.raises(InputError, match="cannot be verified.*--target-error|--target-error.*cannot be verified"):
        choose_spp(assembler, RenderSettings(width=40, height=30, denoise="none").path_tracing, camera, 10, 1e-7)


def test_spp_auto_is_recorded_and_used_by_render(demo_manifest, tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "auto"
    result = subprocess.run([sys.executable, "-m", "render.cli", "render", str(demo_manifest), "--out", str(out),
                             "--frames", "10:12", "--res", "64x48", "--spp", "auto", "--target-error", "0.1",
                             "--passes", "rgb,depth", "--quiet"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["spp"] == meta["spp_auto"]["chosen_spp"] and meta["spp_auto"]["target_relative_mse"] == 0.1
    assert meta["denoise"]["quality"] == meta["spp_auto"]["chosen_quality"]
    assert meta["spp_auto"]["chosen_relative_mse"] <= 0.1
    bad = subprocess.run([sys.executable, "-m", "render.cli", "render", str(demo_manifest), "--out", str(tmp_path / "x"),
                          "--spp", "auto"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--target-error" in bad.stderr


def _lit_ceiling(tmp_path):
    """A floor lit by a downward area light under a dim ceiling; the camera looks up at the light,
    so it sees a bright emitter edge on a dark, indirectly lit surface (the demo's worst region)."""
    floor = trimesh.Trimesh([[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]], [[0, 1, 2], [0, 2, 3]])
    ceiling = trimesh.Trimesh([[-5, -5, 2.05], [5, -5, 2.05], [5, 5, 2.05], [-5, 5, 2.05]], [[0, 2, 1], [0, 3, 2]])
    floor.export(tmp_path / "floor.obj")
    ceiling.export(tmp_path / "ceiling.obj")
    static = [{"name": n, "class": n, "mesh": f"{n}.obj", "material": {"base_color": [0.6] * 3, "roughness": 1.0}}
              for n in ("floor", "ceiling")]
    return write_yaml(tmp_path / "lit.yaml", {"name": "lit", "frames": 2, "static": static, "lights": [
        {"type": "area", "center": [0.6, 0.0, 2.0], "size": [0.5, 0.5], "radiance": 12.0}]})


def test_directly_visible_lights_are_rendered_apart_and_keep_their_edges(tmp_path):
    """Denoised at 4 spp, the light's edge against a 1024-spp reference: rendered apart (the
    default) it is at least 10x closer than denoising the light with the rest; the raw sum of the
    two parts estimates the same image as one plain render."""
    from render import Denoiser
    from render import cast_ground_truth, render_rgb
    from scenes.classes import class_id
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scipy.ndimage import binary_dilation

    w, h = 96, 72
    renderer = _renderer(_lit_ceiling(tmp_path), spp=4, denoise="oidn")
    camera = PinholeCamera(intrinsics_from_fov(w, h, 70), look_at([-0.4, 0, 1.0], [0.6, 0, 2.0]), w, h)
    renderer.settings = renderer.settings.resolved(width=w, height=h)
    from render import MitsubaScene

    scene = MitsubaScene(renderer.assembler, width=w, height=h, rfilter="box", camera=camera)
    scene.set_frame(renderer.assembler.frame(0), camera)
    rays = renderer.assembler.ray_scenes()
    rays.set_frame(0)
    gt = cast_ground_truth(rays, camera)
    light = gt.semantic == class_id("light")
    assert 50 < light.sum() < 0.3 * w * h
    edge = binary_dilation(light, iterations=2) & binary_dilation(~light, iterations=2)  # 2 px either side
    reference = render_rgb(scene, 1024, 1)
    denoiser = Denoiser("oidn", "llvm_ad_rgb")
    apart = denoiser.render(scene, 4, 5)
    together = denoiser(render_rgb(scene, 4, 5), denoiser.guides(scene, 5, spp=4))

    def edge_error(image):
        return float(np.mean(((image - reference) ** 2 / (reference ** 2 + 0.01))[edge]))

    assert edge_error(apart.rgb) < edge_error(together) / 10  # measured 0.005 against 0.42
    np.testing.assert_allclose(apart.noisy.mean(), reference.mean(), rtol=0.03)
    assert (apart.rgb[light & ~edge] > 11.9).all()  # inside the light: its radiance, not a denoised blur


def test_denoising_is_the_default_with_fewer_samples(demo_manifest):
    from render.cli import build_parser, settings_from_args

    parser = build_parser()
    default = settings_from_args(parser.parse_args(["render", str(demo_manifest), "--out", "o"]))
    raw = settings_from_args(parser.parse_args(["render", str(demo_manifest), "--out", "o", "--denoise", "none"]))
    assert (default.denoise, default.spp) == ("oidn", 8)
    assert (raw.denoise, raw.spp) == ("none", 64)
    # demo and preview: the spp bench default_spp measured at their own resolution
    demo = settings_from_args(parser.parse_args(["demo", "--out", "o"]))
    preview = settings_from_args(parser.parse_args(["preview", str(demo_manifest), "--frame", "0", "--out", "p.png"]))
    assert (demo.spp, demo.width, preview.spp, preview.width) == (8, 320, 4, 640)
    film = settings_from_args(parser.parse_args(["render", str(demo_manifest), "--out", "o", "--film", "gaussian"]))
    assert film.rfilter == "gaussian" and default.rfilter == raw.rfilter == "box"


def test_every_frame_gets_exactly_the_samples_asked_for(demo_manifest):
    """Stratified (multijitter) where Mitsuba can take the count as it is; the counts it would
    round up (32 -> 35, 128 -> 132) render with the independent sampler instead."""
    from render import render_rgb

    renderer = _renderer(demo_manifest, spp=8, passes=("rgb",), denoise="none")
    from render import fixed_camera

    renderer.render(3, fixed_camera(renderer.assembler, W, H))
    scene = renderer.rgb_scene
    for spp, sampler in ((8, "MultijitterSampler"), (16, "MultijitterSampler"), (36, "MultijitterSampler"),
                         (32, "IndependentSampler"), (128, "IndependentSampler")):
        render_rgb(scene, spp, 1)
        used = scene.sensor_of(0, spp).sampler()
        assert used.sample_count() == spp and str(used).startswith(sampler + "["), spp


def _lit_ceiling_view(tmp_path, eye, fov):
    """The lit ceiling seen from `eye` towards the light (96x72): the path-tracing scene, the
    ground truth's emitter pixel centres, and Mitsuba's own depth-1 render at 1024 spp (what a
    camera ray sees emitted, box-filtered), the reference for render/pathtrace/emission.py."""
    from render import emitter_pixels
    from render import MitsubaScene
    from render import cast_ground_truth
    from scenes.assembler import SceneAssembler
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scenes.sequence.manifest import load_sequence

    w, h = 96, 72
    assembler = SceneAssembler(load_sequence(_lit_ceiling(tmp_path)))
    camera = PinholeCamera(intrinsics_from_fov(w, h, fov), look_at(eye, [0.6, 0, 2.0]), w, h)
    scene = MitsubaScene(assembler, width=w, height=h, rfilter="box", camera=camera)
    scene.set_frame(assembler.frame(0), camera)
    mi = scene.mi
    depth_one = mi.load_dict({"type": "path", "max_depth": 1})
    reference = np.asarray(mi.render(scene.scene, sensor=scene.sensor_of(0, 1024), integrator=depth_one, spp=1024,
                                     seed=2), np.float32)[..., :3]
    rays = assembler.ray_scenes()
    rays.set_frame(0)
    return scene, emitter_pixels(cast_ground_truth(rays, camera)), reference


def test_emitters_sampled_where_they_are_equal_a_full_frame_emission_render(tmp_path):
    """render/pathtrace/emission.py against Mitsuba's own depth-1 path tracer at 1024 spp over the whole
    frame: the same image (edges included), and nothing where no emitter is seen."""
    from render import directly_visible_emission

    scene, centres, reference = _lit_ceiling_view(tmp_path, [-0.4, 0, 1.0], 70)
    sampled = directly_visible_emission(scene, 0, seed=3)
    # the ground truth's pixel centres find the same emitters as Mitsuba's own rays
    np.testing.assert_array_equal(directly_visible_emission(scene, 0, seed=3, emitters=centres), sampled)
    assert reference.max() > 11.9 and ((reference > 0) & (reference < 11.9)).sum() > 40  # a light with edges
    assert np.abs(sampled - reference).max() < 0.4  # measured 0.25: 16x16 jittered strata at the edge
    assert np.abs(sampled - reference).mean() < 0.01
    assert (sampled[reference == 0] == 0).all()


def test_a_light_seen_at_a_grazing_angle_keeps_its_thin_corners(tmp_path):
    """Seen edge-on from a diagonal, the square light is a thin diamond: its sharp corners cover
    pixels whose centres, and whose neighbours' centres, all miss it. The edge is followed from
    the pixel-centre estimate, so those pixels get their emission (with pixel centres alone, 3
    pixels got none, up to 3.6 of the light's 12 off)."""
    from render import directly_visible_emission
    from scipy.ndimage import binary_dilation

    scene, centres, reference = _lit_ceiling_view(tmp_path, [-2.5, -1.8, 1.55], 50)
    sampled = directly_visible_emission(scene, 0, seed=3, emitters=centres)
    seen = reference.mean(-1) > 0.3
    near_a_centre = binary_dilation(centres, np.ones((3, 3), bool))
    assert (seen & ~near_a_centre).sum() >= 2  # the case: lit pixels with no emitter centre in their 3x3
    assert np.abs(sampled - reference).max() < 0.4  # measured 0.20
    assert np.abs(sampled - reference).mean() < 0.01
    assert (sampled[reference == 0] == 0).all()


def test_a_visible_light_keeps_what_its_surface_reflects(tmp_path):
    """The light's surface reflects the lit floor below it: the denoised frame keeps that
    (Mitsuba's hide_emitters dropped it, leaving exactly the emitted 12.0), checked against a
    plain 1024-spp render on the light's interior."""
    from render import Denoiser
    from scipy.ndimage import binary_erosion

    scene, centres, reference = _lit_ceiling_view(tmp_path, [-0.4, 0, 1.0], 70)
    mi = scene.mi
    plain = np.asarray(mi.render(scene.scene, sensor=scene.sensor_of(0, 1024), spp=1024, seed=4,
                                 integrator=mi.load_dict({"type": "path", "max_depth": 8})), np.float32)[..., :3]
    inside = binary_erosion(reference.mean(-1) > 11.99, np.ones((5, 5), bool))
    reflected = plain[inside].mean() - 12.0
    assert inside.sum() > 20 and reflected > 0.02  # the floor lights the light's surface
    frame = Denoiser("oidn", "llvm_ad_rgb").render(scene, 16, 3, emitters=centres)
    assert abs(frame.rgb[inside].mean() - plain[inside].mean()) < 0.1 * reflected


def _hidden_beauty(scene, spp=16):
    """What the denoiser passes as `surroundings`: the frame with visible emitters hidden."""
    from render import render_rgb

    mi = scene.mi
    from render import hidden_direct_emission_integrator

    return render_rgb(scene, spp, 5, 0, hidden_direct_emission_integrator(mi, 8))


def test_edge_strata_follow_the_contrast_and_stay_exact(tmp_path):
    """With the raw beauty at hand (the default path), each edge pixel gets the strata its
    contrast needs: the bright light's edge (12 against ~0.2) stays as exact as with 8x8 and then
    16x16 wherever the light was seen, for about the same rays (low-contrast edges are where it
    saves: the sky window below)."""
    from render import directly_visible_emission

    scene, centres, reference = _lit_ceiling_view(tmp_path, [-0.4, 0, 1.0], 70)
    fixed, adaptive = {}, {}
    blind = directly_visible_emission(scene, 0, seed=3, emitters=centres, stats=fixed)
    sampled = directly_visible_emission(scene, 0, seed=3, emitters=centres, surroundings=_hidden_beauty(scene),
                                        stats=adaptive)
    for image in (blind, sampled):
        assert np.abs(image - reference).max() < 0.4 and np.abs(image - reference).mean() < 0.01
        assert (image[reference == 0] == 0).all()
    assert adaptive["rays"] <= 1.1 * fixed["rays"]


def _sky_window(tmp_path):
    """A dark room wall with a window onto the generated sky (its sun in view): the environment
    fills part of the frame, as the TRUMANS kitchen's openings do."""
    from scenes.sky import write_sky_exr

    write_sky_exr(tmp_path / "sky.exr", sun_azimuth_deg=0.0, sun_elevation_deg=8.0, sun_radius_deg=3.0)
    # a wall at x = 3 with a 2 x 1.2 m hole around (0, 1.5): four quads around the window
    quads = [((-10, -10), (10, 1.0)), ((-10, 2.2), (10, 10)), ((-10, 1.0), (-1.0, 2.2)), ((1.0, 1.0), (10, 2.2))]
    vertices, faces = [], []
    for (y0, z0), (y1, z1) in quads:
        k = len(vertices)
        vertices += [[3, y0, z0], [3, y1, z0], [3, y1, z1], [3, y0, z1]]
        faces += [[k, k + 2, k + 1], [k, k + 3, k + 2]]
    trimesh.Trimesh(vertices, faces).export(tmp_path / "wall.obj")
    return write_yaml(tmp_path / "window.yaml", {"name": "window", "frames": 1, "lights": [
        {"type": "envmap", "filename": "sky.exr"}], "static": [{"name": "wall", "class": "wall", "mesh": "wall.obj",
                                                                "material": {"base_color": [0.5] * 3}}]})


def test_environment_through_a_window_equals_a_full_frame_emission_render(tmp_path):
    """Sky and sun seen through an opening: the sampled emitter image against Mitsuba's own
    depth-1 render at 1024 spp, sun disc and window edges included."""
    from render import directly_visible_emission, emitter_pixels
    from render import MitsubaScene
    from render import cast_ground_truth
    from scenes.assembler import SceneAssembler
    from camera.pinhole import PinholeCamera, intrinsics_from_fov, look_at
    from scenes.sequence.manifest import load_sequence

    w, h = 96, 72
    assembler = SceneAssembler(load_sequence(_sky_window(tmp_path)))
    camera = PinholeCamera(intrinsics_from_fov(w, h, 60), look_at([0, 0, 1.5], [3, 0, 1.5]), w, h)
    scene = MitsubaScene(assembler, width=w, height=h, camera=camera)
    scene.set_frame(assembler.frame(0), camera)
    mi = scene.mi
    reference = np.asarray(mi.render(scene.scene, sensor=scene.sensor_of(0, 1024), spp=1024, seed=2,
                                     integrator=mi.load_dict({"type": "path", "max_depth": 1})), np.float32)[..., :3]
    rays = assembler.ray_scenes()
    rays.set_frame(0)
    centres = emitter_pixels(cast_ground_truth(rays, camera))
    sampled = directly_visible_emission(scene, 0, seed=3, emitters=centres, surroundings=_hidden_beauty(scene))
    assert 0.1 < centres.mean() < 0.6 and reference.max() > 100  # sky through the window, the sun in it
    error = np.abs(sampled - reference) / (reference + 0.1)
    assert np.median(error[reference > 0]) < 0.01 and np.abs(sampled - reference).mean() < 0.05
    assert (sampled[reference == 0] == 0).all()


def test_denoiser_quality_is_a_setting_and_recorded(demo_manifest):
    from render.cli import build_parser, settings_from_args
    from render import Denoiser, Guides
    from scenes.errors import InputError

    settings = settings_from_args(build_parser().parse_args(["render", str(demo_manifest), "--out", "o",
                                                    "--denoise-quality", "fast"]))
    assert settings.denoise_quality == "fast"
    rng = np.random.default_rng(1)
    noisy = rng.gamma(2.0, 0.2, (H, W, 3)).astype(np.float32)
    guides = Guides(np.full((H, W, 3), 0.5, np.float32), np.tile(np.float32([0, 0, 1]), (H, W, 1)))
    fast, high = Denoiser("oidn", "llvm_ad_rgb", "fast"), Denoiser("oidn", "llvm_ad_rgb", "high")
    assert fast.describe()["quality"] == "fast"
    assert not np.array_equal(fast(noisy, guides), high(noisy, guides))
    with pytest.raises(InputError, match="quality"):
        Denoiser("oidn", "llvm_ad_rgb", "best")


def test_one_film_for_raw_and_denoised_frames_recorded_in_meta(demo_manifest, tmp_path):
    """--denoise no longer switches the film: both modes use the film asked for (box by
    default), and meta.json says which."""
    from render import RenderSettings, render_sequence

    metas = {}
    for denoise, film in (("none", "box"), ("oidn", "box"), ("none", "gaussian")):
        out = tmp_path / f"{denoise}_{film}"
        metas[denoise, film] = render_sequence(demo_manifest, out, RenderSettings(
            width=W, height=H, spp=2, denoise=denoise, rfilter=film, passes=("rgb",), progress=False,
            video=False), frames=[3], annotate=False)
        assert json.loads((out / "meta.json").read_text())["film"]["rfilter"] == film
    assert metas["none", "box"]["film"] == metas["oidn", "box"]["film"] == {
        "rfilter": "box", "pixel_format": "rgb", "sample_border": False, "radius_px": 0.5}
    assert RenderSettings().rfilter == "box"


def test_gaussian_film_keeps_the_plane_and_its_emitters_exact(tmp_path, monkeypatch):
    """Under a gaussian film the emitter image is rendered through that film (the stratified
    box image would not line up), and a flat-lit plane is still its analytic radiance (within
    2 %: the correlated noise is denoised less than a box film's)."""
    from render import directly_visible_emission

    renderer = _renderer(_plane_sequence(tmp_path), spp=16, passes=("rgb",), denoise="oidn", rfilter="gaussian")
    called = []
    monkeypatch.setattr("render.pathtrace.denoise.directly_visible_emission",
                        lambda *a, **k: called.append(1) or directly_visible_emission(*a, **k))
    rgb, _ = renderer.render(0, _camera())
    assert renderer.rgb_scene.rfilter == "gaussian" and not called
    assert np.abs(rgb / 0.5 - 1).mean() < 0.02


def test_emitter_image_with_no_pixel_inside_an_emitter(tmp_path):
    """Emitter centres one pixel wide (a light's outline alone, as a far or thin light gives):
    no pixel lies inside an emitter, the interior cast is empty and skipped, and the outline's
    pixels still get their emission."""
    from render import directly_visible_emission
    from scipy.ndimage import binary_erosion

    scene, centres, reference = _lit_ceiling_view(tmp_path, [-0.4, 0, 1.0], 70)
    light = reference.mean(-1) > 11.9
    outline = light & ~binary_erosion(light, np.ones((3, 3), bool))
    assert outline.any() and not binary_erosion(outline, np.ones((3, 3), bool)).any()
    sampled = directly_visible_emission(scene, 0, seed=3, emitters=outline)
    assert np.abs(sampled[outline] - reference[outline]).max() < 0.5
