import os
from pathlib import Path

import numpy as np
import pytest

# HSI_FIXTURES: where the real fixtures are (tests/test_structure.py runs the fixture modules
# with it pointed at an empty folder, as a clone with no ../shared has them).
FIXTURES = Path(os.environ.get("HSI_FIXTURES") or Path(__file__).resolve().parents[1].parent / "shared" / "fixtures")
os.environ.setdefault("DRJIT_NUM_THREADS", "2")


def needs(*paths):
    """Skips a test (or a parameter: `pytest.param(..., marks=needs(p))`) whose real fixtures are
    absent, naming the first missing one: a clone without ../shared runs the rest of the suite."""
    missing = [p for p in paths if not Path(p).exists()]
    return pytest.mark.skipif(bool(missing), reason=f"fixture {missing[0] if missing else ''} not found")


def fixture_file(path):
    """`path`, or the calling test (or fixture) skipped when it is absent (see `needs`)."""
    if not Path(path).exists():
        pytest.skip(f"fixture {path} not found")
    return Path(path)


@pytest.fixture(scope="session")
def standin_path(tmp_path_factory):
    from scenes.body.standin_model import write_standin

    return write_standin(tmp_path_factory.mktemp("model") / "SMPLX_NEUTRAL.npz")


@pytest.fixture(scope="session")
def body_model(standin_path):
    from scenes.body.body_model import BodyModel

    return BodyModel.load(standin_path)


@pytest.fixture(scope="session")
def demo_manifest(tmp_path_factory):
    from scenes.demo import write_demo_sequence

    return write_demo_sequence(tmp_path_factory.mktemp("demo") / "sequence", frames=40)


@pytest.fixture(scope="session")
def demo_assembler(demo_manifest):
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    return SceneAssembler(load_sequence(demo_manifest))


def write_yaml(path, data):
    import yaml

    path.write_text(yaml.safe_dump(data))
    return path


def box_obj(path, extents=(1, 1, 1), center=(0, 0, 0)):
    import trimesh

    mesh = trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))
    mesh.export(path)
    return path


def zero_motion(frames, **overrides):
    params = {"global_orient": np.zeros((frames, 3)), "body_pose": np.zeros((frames, 63)),
              "left_hand_pose": np.zeros((frames, 45)), "right_hand_pose": np.zeros((frames, 45)),
              "transl": np.zeros((frames, 3)), "betas": np.zeros(10)}
    params.update(overrides)
    return params


class CodeInPickle:
    """Unpickling this calls a function: what a numpy-only unpickler must refuse."""

    def __reduce__(self):
        return (print, ("pwned",))


def pixel_centre_rays(mi, camera):
    """A Mitsuba ray through every pixel centre of `camera`, row-major."""
    origin, dirs, _ = camera.pixel_rays()
    return mi.Ray3f(mi.Point3f(*(mi.Float(np.full(len(dirs), c, np.float32)) for c in origin)),
                    mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, k], np.float32)) for k in range(3))))


def assert_path_traced_geometry_is_the_ground_truths(rgb_scene, camera, gt):
    """Every pixel-centre ray meets the path-tracing scene where the ground truth's geometry
    says (+inf both on a miss); lights are Mitsuba's analytic rectangles, so left out."""
    import drjit as dr
    from scenes.classes import class_id

    si = rgb_scene.scene.ray_intersect(pixel_centre_rays(rgb_scene.mi, camera))
    t = np.where(np.asarray(si.is_valid(), bool), np.asarray(si.t, np.float32), np.inf)
    dr.eval()
    rgb_distance = t.reshape(camera.height, camera.width)
    assert (np.isinf(rgb_distance) == np.isinf(gt.distance)).all()
    hit = np.isfinite(gt.distance) & (gt.semantic != class_id("light"))
    np.testing.assert_allclose(rgb_distance[hit], gt.distance[hit], rtol=1e-4, atol=1e-4)
