"""The same bits on every scheduler: world state (body vertices, joints, normals, object poses),
cameras and every ground-truth channel are byte-identical whatever the math libraries' thread
count (Ray runs its workers with OMP_NUM_THREADS=1) and whatever kernel OpenBLAS picks for the
CPU. Each configuration runs in its own process, on the demo and on a scene of real fixtures
(the Draco TRUMANS kitchen, a real TRUMANS motion with expressions, the PartNet cabinet, a
TRUMANS chair)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from scenes.exact_math import FixedPointProduct
from tests.conftest import FIXTURES, write_yaml

ROOT = Path(__file__).resolve().parents[1]
TRUMANS = FIXTURES / "trumans"


def _cpu_flags():
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((l for l in text.splitlines() if l.startswith("flags")), "")
    return set(line.split(":", 1)[-1].split())


def configurations():
    """(threads, OPENBLAS_CORETYPE or None): thread counts 1, 2 and 4, and every kernel this CPU
    can run (Sandybridge: AVX without FMA, so other roundings), each in one process at least.
    Where the machine's environment pins OPENBLAS_CORETYPE (done on processors whose other
    kernels crash or compute wrong), it is left as it is and only the thread counts vary."""
    if os.environ.get("OPENBLAS_CORETYPE"):
        return [(1, None), (4, None), (2, None)]
    flags = _cpu_flags()
    configs = [(1, None)]
    if "fma" in flags and "avx2" in flags:
        configs += [(4, "Haswell"), (2, "Zen")]
    else:
        configs += [(4, None), (2, None)]
    if "avx" in flags:
        configs.append((2, "Sandybridge"))
    if "avx512f" in flags:
        configs.append((1, "SkylakeX"))
    return configs


@pytest.fixture(scope="module")
def sequences(tmp_path_factory, standin_path):
    from scenes.demo import write_demo_sequence

    root = tmp_path_factory.mktemp("same_bits")
    manifests = [write_demo_sequence(root / "demo", frames=18)]
    if all(p.exists() for p in (TRUMANS / "test.glb", TRUMANS / "objects", FIXTURES / "partnet-mobility")):
        manifests.append(_real_kitchen(root / "kitchen", standin_path))
    return manifests


def _real_kitchen(folder, standin_path):
    from scenes.importers.trumans import import_trumans

    manifest = import_trumans(TRUMANS / "2023-02-12@22-16-01_smplx_results.pkl", folder.parent / "imported",
                              standin_path, scene_mesh=TRUMANS / "test.glb", scene_id=75)[0]
    data = yaml.safe_load(manifest.read_text())
    data["human"]["frame_start"] = 1200
    data["frames"] = 6
    data["static"][0]["exclude"] = ["CC_Base_Body"]
    np.savez(manifest.parent / "cabinet_joints.npz", joint_0=np.linspace(0, 1.2, 6), joint_1=np.linspace(0, 0.3, 6))
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, 3] = np.stack([np.linspace(0.5, 0.8, 6), np.full(6, 0.4), np.zeros(6)], axis=1)
    np.save(manifest.parent / "chair_poses.npy", poses)
    data["articulated"] = [{"name": "cabinet", "class": "cabinet", "joints": "cabinet_joints.npz", "scale": 0.6,
                            "up": "y", "urdf": str(FIXTURES / "partnet-mobility" / "40147" / "mobility.urdf"),
                            "base_pose": [[1, 0, 0, -1.0], [0, 1, 0, 1.0], [0, 0, 1, 0.4], [0, 0, 0, 1]]}]
    data["rigid"] = [{"name": "chair", "class": "rigid_chair", "mesh": str(TRUMANS / "objects" / "kitchen_chair_1.obj"),
                      "up": "y", "poses": "chair_poses.npy"}]
    return write_yaml(manifest, data)


def _probe(sequences, out, threads, coretype):
    env = dict(os.environ)  # OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE set by the machine stay as they are
    env.update(OPENBLAS_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads), PYTHONPATH=str(ROOT))
    if coretype:
        env["OPENBLAS_CORETYPE"] = coretype
    run = subprocess.run([sys.executable, "-m", "tests.same_bits_probe", str(out), *map(str, sequences)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_world_state_and_ground_truth_are_identical_under_every_blas_configuration(sequences, tmp_path):
    configs = configurations()
    results = {}
    # Two processes at a time: the machine's cores, and still every configuration in its own.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        futures = {cfg: pool.submit(_probe, sequences, tmp_path / f"{cfg[0]}_{cfg[1]}", *cfg) for cfg in configs}
        results = {cfg: f.result() for cfg, f in futures.items()}
    reference_cfg = configs[0]
    reference = results[reference_cfg]
    assert set(reference) == {Path(m).parent.name for m in sequences} | {"character"}
    if (TRUMANS / "test.glb").is_file():
        assert reference["character"].keys() == {"matrices", "unfolded", "vertices"}  # a rig driven by the motion too
    for name, digests in ((n, d) for n, d in reference.items() if n != "character"):
        assert {"vertices", "joints", "normals", "object_poses", "camera.json"} <= digests.keys()
        assert any(k.endswith("/depth.Z") for k in digests) and any(k.endswith("/instance") for k in digests)
        assert any(k.startswith("contact.npz/") for k in digests)
    for cfg, result in results.items():
        for name in reference:
            differing = sorted(k for k in reference[name] if result[name].get(k) != reference[name][k])
            assert not differing, f"{name} under threads={cfg[0]} OPENBLAS_CORETYPE={cfg[1]} differs from " \
                                  f"{reference_cfg}: {differing[:12]}"


def test_fixed_point_product_equals_exact_integer_arithmetic():
    """The construction is exact, not merely stable: its result equals the integer product
    computed with Python's unbounded integers, for any entries within its bounds."""
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(486, 40)) * 0.05
    rows = rng.uniform(-2, 2, size=(5, 486))
    product = FixedPointProduct(basis, 2.0)
    got = product(rows)
    basis_q = np.rint(np.ldexp(basis, product.basis_shift)).astype(np.int64)
    rows_q = np.rint(np.ldexp(rows, product.row_shift)).astype(np.int64)
    exact = [[sum(int(a) * int(b) for a, b in zip(basis_q[:, n], rows_q[t])) for t in range(5)] for n in range(40)]
    # float(v) is exact below 2**53; one rounding to float32, then the exact power-of-two unit.
    expected = np.array([[np.float32(float(v)) * product.unit for v in row] for row in exact])
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_allclose(got, (rows @ basis).T, atol=2e-6)  # and close to the float product
    with pytest.raises(ValueError, match="bound"):
        product(rows * 2)
