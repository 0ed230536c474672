"""#20: the emitter image's share of a denoised frame's RGB time, and the default against raw
16 spp, on the demo (frame 60, its planned camera) and on two real TRUMANS scenes lit by the
demo's sky HDR through their openings: `room.glb` and the Draco kitchen `test.glb`, each with
the demo's body walking through it, 320x240, denoised 8 spp (the default).

Per scene: the emitter image's time and share of the RGB time (target <= 10 %), its casts and
rays, the whole denoised RGB time, and raw 16 spp's RGB time in the same process (target: the
default never slower), and OIDN `high` alone on the frame, the floor of any denoised default.
Times are medians over FRAMES frames after one warm-up frame."""
import time

import numpy as np
import yaml

from bench.common import demo_sequence, machine

FRAMES = 4
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
FIXTURES = ROOT.parent / "shared" / "fixtures" / "trumans"


def _scene_manifest(kind):
    manifest, _ = demo_sequence(120)
    if kind == "demo":
        return manifest
    data = yaml.safe_load(manifest.read_text())
    # The real scene in place of the demo's room; the demo's sky lights it (as a window would).
    data["static"] = [{"name": "scene", "class": "other", "mesh": str(FIXTURES / f"{kind}.glb"), "expand": True,
                       "exclude": ["CC_Base_Body"]}]
    data["rigid"], data["articulated"] = [], []
    data["lights"] = [{"type": "envmap", "filename": "assets/sky.exr"}]
    data["name"] = kind
    manifest.write_text(yaml.safe_dump(data))
    return manifest


def _measure(kind, width=320, height=240):
    from render import FrameRenderer, RenderSettings, plan_cameras
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    assembler = SceneAssembler(load_sequence(_scene_manifest(kind)))
    frames = list(range(56, 56 + FRAMES + 1))
    settings = RenderSettings(width=width, height=height, progress=False, video=False)
    cameras, _ = plan_cameras(assembler, settings, None, frames)
    out = {}
    for label, denoise, spp in (("default", "oidn", 8), ("raw16", "none", 16)):
        renderer = FrameRenderer(assembler, RenderSettings(width=width, height=height, spp=spp, denoise=denoise,
                                                          passes=("rgb", "instance", "semantic"), progress=False))
        rgb_s, emission_s, casts, rays, coverage = [], [], [], [], []
        for t in frames:
            renderer.render(t, cameras[t])
            rgb_s.append(renderer.timings.rgb[-1])
            stats = renderer.denoiser.last_emission
            if stats:
                emission_s.append(stats["seconds"])
                casts.append(stats["casts"])
                rays.append(stats["rays"])
                coverage.append(stats["emitter_pixel_fraction"])
        rgb = float(np.median(rgb_s[1:]))
        out[label] = {"rgb_s": rgb}
        if emission_s:
            emission = float(np.median(emission_s[1:]))
            out[label].update(emission_s=emission, emission_share_of_rgb=emission / rgb, casts=casts[1:],
                              rays=rays[1:], emitter_pixel_fraction=float(np.mean(coverage)),
                              first_frame_emission_s=emission_s[0])
    out["default_over_raw16"] = out["default"]["rgb_s"] / out["raw16"]["rgb_s"]
    # The floor: OIDN at `high` alone on this frame size (padded as the denoiser pads it); where it
    # exceeds raw 16 spp's whole RGB time, no denoised default at `high` can be faster.
    out["oidn_high_alone_s"] = _oidn_seconds(width, height)
    out["oidn_high_alone_over_raw16"] = out["oidn_high_alone_s"] / out["raw16"]["rgb_s"]
    return out


def _oidn_seconds(width, height):
    import pyoidn

    from render import BORDER

    image = np.random.default_rng(0).random((height + 2 * BORDER, width + 2 * BORDER, 3)).astype(np.float32)
    pyoidn.denoise(image, albedo=image, normal=image, hdr=True, quality="high", clean_aux=True)  # warm
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        pyoidn.denoise(image, albedo=image, normal=image, hdr=True, quality="high", clean_aux=True)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run():
    scenes = {kind: _measure(kind) for kind in ("demo", "room", "test")}
    return {"benchmark": "emission", "resolution": [320, 240], "scenes": scenes,
            "targets": {"emission_share_of_rgb": "<= 0.10", "default_over_raw16": "<= 1.0"}, **machine()}
