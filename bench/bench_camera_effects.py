"""#24: what each camera effect costs, against the plain frame in the same run, at 640x480.

  * motion blur (shutter 0.5, K = 7 sub-frames) against a sharp frame at the same total spp
    (8, denoised: the default) — target <= 1.3x;
  * OpenCV distortion through the Python lens sensor against Mitsuba's perspective sensor,
    RGB alone (16 spp, raw) — target <= 5 % more;
  * the thin lens (depth of field), the same way;
  * the sensor + ISP camera image (noise, white balance, vignetting, tone curve, JPEG 90) per
    frame — target <= 20 ms.
On the demo room and on the demo plus ~1M static triangles (bench/bench_scene_scaling.py's
"1M" level: three tiles of the real Draco TRUMANS scene and a carried 110k-triangle chair).
Configurations alternate frame by frame so that drift on the machine hits them alike.
"""
import time

import numpy as np

from bench.common import demo_sequence, machine, scratch_dir

W, H = 640, 480
FRAMES = (30, 31, 32)  # timed; frame 29 warms each renderer (kernels compiled)
BLUR = {"motion_blur": {"shutter": 0.5, "samples": 7}}
DISTORTION = {"distortion": {"model": "opencv", "coeffs": [-0.25, 0.06, 0.001, -0.001, 0.0]}}
DOF = {"depth_of_field": {"f_number": 2.0, "focus": "hand"}}


def _renderers(assembler, configs):
    from render import FrameRenderer, RenderSettings
    from scenes.sequence.manifest_schema import CameraEffectsSpec

    out = {}
    for name, (effects, spp, denoise) in configs.items():
        settings = RenderSettings(width=W, height=H, spp=spp, denoise=denoise, passes=("rgb",), progress=False,
                                  camera_effects=None if effects is None else CameraEffectsSpec.model_validate(effects))
        out[name] = (FrameRenderer(assembler, settings), settings)
    return out


def _cameras(assembler, settings):
    from render.pipeline.cameras import fixed_camera
    from render.pipeline.effects import with_lens

    camera = fixed_camera(assembler, W, H)
    frames = [FRAMES[0] - 1, *FRAMES]
    return with_lens({t: camera for t in frames}, settings.camera_effects, assembler)


def _time_configs(assembler, configs):
    """{config: mean seconds of RGB per frame}, the configurations interleaved per frame."""
    renderers = _renderers(assembler, configs)
    cameras = {name: _cameras(assembler, settings) for name, (_, settings) in renderers.items()}
    for name, (renderer, _) in renderers.items():
        renderer.set_cameras(cameras[name])
        renderer.render(FRAMES[0] - 1, cameras[name][FRAMES[0] - 1])
    seconds = {name: [] for name in renderers}
    for t in FRAMES:
        for name, (renderer, _) in renderers.items():
            t0 = time.perf_counter()
            renderer.render(t, cameras[name][t])
            seconds[name].append(time.perf_counter() - t0)
    return {name: float(np.mean(v)) for name, v in seconds.items()}


def _scene(level):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    if level == "demo":
        manifest, _ = demo_sequence(60)
    else:
        from bench.bench_scene_scaling import scaling_sequence

        manifest = scaling_sequence(scratch_dir(), level, 60)
    assembler = SceneAssembler(load_sequence(manifest))
    triangles = sum(len(p.faces) for i in assembler.instances for p in i.parts)
    return assembler, triangles


def _isp_ms(repeats=20):
    from render.output.isp import camera_image, encode, vignetting
    from camera.pinhole import PinholeCamera, intrinsics_from_fov
    from scenes.sequence.manifest_schema import SensorSpec

    spec = SensorSpec(iso=800, vignetting=0.5, tone="filmic", jpeg_quality=90)
    rgb = np.random.default_rng(0).uniform(0, 1, (H, W, 3)).astype(np.float32) * 0.6
    falloff = vignetting(PinholeCamera(intrinsics_from_fov(W, H, 60), np.eye(4), W, H), spec.vignetting)
    encode(camera_image(rgb, spec, 0.0, 0, falloff), spec.jpeg_quality)
    t0 = time.perf_counter()
    for k in range(repeats):
        encode(camera_image(rgb, spec, 0.0, k, falloff), spec.jpeg_quality)
    return (time.perf_counter() - t0) / repeats * 1000


def run():
    result = {"benchmark": "camera_effects", "resolution": [W, H], "frames": list(FRAMES), "machine": machine(),
              "isp_ms_per_frame": _isp_ms()}
    for level in ("demo", "1M"):
        assembler, triangles = _scene(level)
        blur = _time_configs(assembler, {"sharp": (None, 8, "oidn"), "motion_blur": (BLUR, 8, "oidn")})
        lens = _time_configs(assembler, {"perspective": (None, 16, "none"), "distortion": (DISTORTION, 16, "none"),
                                         "depth_of_field": (DOF, 16, "none")})
        result[level] = {
            "triangles": triangles,
            "sharp_denoised_8spp_s": blur["sharp"], "motion_blur_k7_8spp_s": blur["motion_blur"],
            "motion_blur_ratio": blur["motion_blur"] / blur["sharp"],
            "perspective_raw_16spp_s": lens["perspective"], "distortion_raw_16spp_s": lens["distortion"],
            "distortion_ratio": lens["distortion"] / lens["perspective"],
            "depth_of_field_raw_16spp_s": lens["depth_of_field"],
            "depth_of_field_ratio": lens["depth_of_field"] / lens["perspective"],
        }
    return result
