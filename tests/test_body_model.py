"""SMPL-X forward model against independent computations (template, hand-written LBS)."""
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenes.body.body_model import BodyModel
from scenes.errors import InputError
from scenes.body.smplx_layout import JOINT_INDEX, NUM_JOINTS, PARENTS, PART_NAMES
from tests.conftest import CodeInPickle, zero_motion


def _forward(model, frames=1, **overrides):
    p = zero_motion(frames, **overrides)
    return model.forward(p["global_orient"], p["body_pose"], p["left_hand_pose"], p["right_hand_pose"],
                         p["transl"], betas=p["betas"])


def test_standin_has_official_layout(standin_path):
    with np.load(standin_path) as data:
        assert data["v_template"].shape == (10475, 3)
        assert data["shapedirs"].shape == (10475, 3, 400)
        assert data["posedirs"].shape == (10475, 3, 486)
        assert data["J_regressor"].shape == (55, 10475)
        assert data["weights"].shape == (10475, 55)
        assert data["kintree_table"].shape == (2, 55)
        assert data["hands_componentsl"].shape == (45, 45)
        assert data["vt"].shape[1] == 2 and data["ft"].shape == data["f"].shape
        np.testing.assert_allclose(data["weights"].sum(1), 1.0, atol=1e-9)


def test_rest_pose_returns_the_template(body_model):
    out = _forward(body_model)
    np.testing.assert_allclose(out.vertices[0], body_model.v_template, atol=1e-6)
    np.testing.assert_allclose(out.joints[0], body_model.joint_regressor @ body_model.v_template, atol=1e-6)


def _subtree(joint):
    members = {joint}
    for j in range(NUM_JOINTS):
        if PARENTS[j] in members:
            members.add(j)
    return sorted(members)


def test_single_joint_rotation_matches_hand_written_lbs(body_model):
    """Rotating one joint moves each vertex by its subtree weight, as LBS predicts:
    v' = w·(R (v − J) + J) + (1 − w)·v (pose correctives removed to isolate skinning)."""
    model = BodyModel({**_raw(body_model), "posedirs": np.zeros((10475, 3, 486))})
    elbow = JOINT_INDEX["left_elbow"]
    rotvec = np.array([0.3, -0.5, 0.8])
    body_pose = np.zeros((1, 63))
    body_pose[0, (elbow - 1) * 3:elbow * 3] = rotvec
    out = _forward(model, body_pose=body_pose)
    v = model.v_template.astype(np.float64)
    joint = (model.joint_regressor @ v)[elbow]
    w = model.weights[:, _subtree(elbow)].sum(1)[:, None]
    R = Rotation.from_rotvec(rotvec).as_matrix()
    expected = w * ((v - joint) @ R.T + joint) + (1 - w) * v
    np.testing.assert_allclose(out.vertices[0], expected, atol=2e-5)
    untouched = w[:, 0] == 0
    assert untouched.sum() > 5000
    np.testing.assert_allclose(out.vertices[0][untouched], model.v_template[untouched], atol=1e-6)


def test_global_orient_rotates_about_the_pelvis_and_transl_shifts(body_model):
    rotvec = np.array([[0.0, 1.2, 0.0]])
    transl = np.array([[0.5, -0.2, 3.0]])
    out = _forward(body_model, global_orient=rotvec, transl=transl)
    v = body_model.v_template.astype(np.float64)
    pelvis = (body_model.joint_regressor @ v)[0]
    R = Rotation.from_rotvec(rotvec[0]).as_matrix()
    np.testing.assert_allclose(out.vertices[0], (v - pelvis) @ R.T + pelvis + transl, atol=2e-5)


def test_pose_correctives_are_added_as_posedirs_times_rotation_feature(body_model):
    """With skinning removed (all weight on the root, root unrotated), the output is exactly
    v_template + posedirs · (R − I)."""
    raw = _raw(body_model)
    weights = np.zeros((10475, 55)); weights[:, 0] = 1
    model = BodyModel({**raw, "weights": weights})
    body_pose = np.random.default_rng(1).normal(size=(1, 63)) * 0.4
    out = _forward(model, body_pose=body_pose)
    R = Rotation.from_rotvec(body_pose.reshape(21, 3)).as_matrix()
    feature = np.zeros((54, 3, 3))
    feature[:21] = R - np.eye(3)
    posedirs = raw["posedirs"].reshape(-1, 486)
    expected = model.v_template + (posedirs @ feature.reshape(-1)).reshape(-1, 3)
    np.testing.assert_allclose(out.vertices[0], expected, atol=2e-5)


def test_hand_pca_equals_full_pose_of_its_components(body_model):
    coeffs = np.random.default_rng(2).normal(size=(2, 6))
    full = coeffs @ body_model.hand_components["left"][:6]
    a = body_model.forward(np.zeros((2, 3)), np.zeros((2, 63)), coeffs, np.zeros((2, 6)), np.zeros((2, 3)),
                           use_pca=True, flat_hand_mean=True)
    b = body_model.forward(np.zeros((2, 3)), np.zeros((2, 63)), full, np.zeros((2, 45)), np.zeros((2, 3)))
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-5)
    c = body_model.forward(np.zeros((1, 3)), np.zeros((1, 63)), np.zeros((1, 45)), np.zeros((1, 45)),
                           np.zeros((1, 3)), flat_hand_mean=False)
    assert np.abs(c.vertices[0] - body_model.v_template).max() > 1e-3  # the mean hand is applied


def test_normals_match_brute_force_accumulation(body_model):
    out = _forward(body_model, body_pose=np.random.default_rng(3).normal(size=(1, 63)) * 0.3)
    v, f = out.vertices[0].astype(np.float64), body_model.faces
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    acc = np.zeros_like(v)
    for c in range(3):
        np.add.at(acc, f[:, c], fn)
    acc /= np.linalg.norm(acc, axis=1, keepdims=True)
    np.testing.assert_allclose(out.normals[0], acc, atol=1e-4)


def test_every_part_has_vertices(body_model):
    parts = np.unique(body_model.vertex_part)
    assert set(parts) == set(range(1, len(PART_NAMES) + 1))


def test_pkl_and_npz_files_load_alike(body_model, standin_path, tmp_path):
    raw = dict(np.load(standin_path))
    pkl = tmp_path / "SMPLX_NEUTRAL.pkl"
    pkl.write_bytes(pickle.dumps(raw))
    other = BodyModel.load(pkl)
    pose = np.random.default_rng(4).normal(size=(1, 63)) * 0.3
    np.testing.assert_allclose(_forward(other, body_pose=pose).vertices, _forward(body_model, body_pose=pose).vertices)


def test_pickle_with_code_is_refused(tmp_path):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"v_template": CodeInPickle()}))
    with pytest.raises(InputError, match="refusing"):
        BodyModel.load(path)


def test_model_errors_name_the_file_and_key(tmp_path, standin_path):
    with pytest.raises(InputError, match="not found"):
        BodyModel.load(tmp_path / "missing.npz")
    raw = dict(np.load(standin_path))
    del raw["weights"]
    path = tmp_path / "broken.npz"
    np.savez(path, **raw)
    with pytest.raises(InputError, match="weights"):
        BodyModel.load(path)


def test_nan_pose_is_rejected(body_model):
    pose = np.zeros((1, 63)); pose[0, 5] = np.nan
    with pytest.raises(InputError, match="NaN"):
        _forward(body_model, body_pose=pose)


def _raw(model):
    return {k: v for k, v in np.load(model.path).items()}


def test_joints_only_path_equals_full_forward(body_model):
    rng = np.random.default_rng(5)
    args = dict(global_orient=rng.normal(size=(3, 3)) * 0.3, body_pose=rng.normal(size=(3, 63)) * 0.3,
                left_hand_pose=rng.normal(size=(3, 45)) * 0.3, right_hand_pose=rng.normal(size=(3, 45)) * 0.3,
                transl=rng.normal(size=(3, 3)), betas=rng.normal(size=10), expression=rng.normal(size=(3, 10)))
    np.testing.assert_allclose(body_model.joints(**args), body_model.forward(**args).joints, atol=1e-5)


# --- The layouts of the official downloads, built to their real layout from the stand-in ---

def _official_npz(path, raw):
    """As SMPLX_*.npz (and the _2020 locked-head files) are released: joint2num and part2num
    are pickled dicts in object arrays, beside landmark arrays the model does not need."""
    extra = {"joint2num": np.array({"pelvis": 0, "left_hip": 1}, dtype=object),
             "part2num": np.array({"global": 0, "head": 1}, dtype=object),
             "lmk_faces_idx": np.arange(51, dtype=np.int64), "lmk_bary_coords": np.full((51, 3), 1 / 3),
             "dynamic_lmk_faces_idx": np.zeros((79, 17), np.int64),
             "dynamic_lmk_bary_coords": np.zeros((79, 17, 3)),
             "hands_coeffsl": np.zeros((1554, 45)), "hands_coeffsr": np.zeros((1554, 45))}
    np.savez(path, **raw, **extra)  # object arrays are pickled into the npz, as in the release
    return path


def _posed(model, frames=2, seed=6, **kw):
    rng = np.random.default_rng(seed)
    args = dict(global_orient=rng.normal(size=(frames, 3)) * 0.3, body_pose=rng.normal(size=(frames, 63)) * 0.3,
                left_hand_pose=rng.normal(size=(frames, 45)) * 0.3, right_hand_pose=rng.normal(size=(frames, 45)) * 0.3,
                transl=rng.normal(size=(frames, 3)), betas=rng.normal(size=10), expression=rng.normal(size=(frames, 10)))
    args.update(kw)
    return model.forward(**args)


def test_released_npz_with_object_arrays_loads_without_unpickling(body_model, tmp_path, monkeypatch):
    path = _official_npz(tmp_path / "SMPLX_NEUTRAL_2020.npz", _raw(body_model))
    import pickle as pickle_module

    def no_unpickling(*args, **kwargs):
        raise AssertionError("an npz member was unpickled")

    monkeypatch.setattr(pickle_module, "loads", no_unpickling)
    monkeypatch.setattr(pickle_module, "load", no_unpickling)
    loaded = BodyModel.load(path)
    np.testing.assert_array_equal(_posed(loaded).vertices, _posed(body_model).vertices)


def test_required_key_as_an_object_array_is_one_line_naming_it(body_model, tmp_path):
    raw = _raw(body_model)
    raw["weights"] = np.array({"not": "numbers"}, dtype=object)
    path = _official_npz(tmp_path / "SMPLX_MALE.npz", raw)
    with pytest.raises(InputError, match="weights") as info:
        BodyModel.load(path)
    assert "SMPLX_MALE.npz" in str(info.value) and "\n" not in str(info.value)


def test_python2_pkl_with_sparse_regressor_loads_like_the_npz(body_model, tmp_path):
    """SMPLX_*.pkl as released: a Python 2 protocol-2 pickle (latin-1 strings, numpy.core paths)
    whose J_regressor is a scipy.sparse.csc matrix with an old scipy's state."""
    import scipy.sparse

    from tests.py2_pickle import dumps_python2

    raw = _raw(body_model)
    raw["J_regressor"] = scipy.sparse.csc_matrix(raw["J_regressor"])
    raw["bs_style"], raw["bs_type"] = "lbs", "lrotmin"
    path = tmp_path / "SMPLX_FEMALE.pkl"
    path.write_bytes(dumps_python2(raw))
    assert b"numpy.core.multiarray" in path.read_bytes() and b"scipy.sparse.csc\ncsc_matrix" in path.read_bytes()
    loaded = BodyModel.load(path)
    np.testing.assert_array_equal(_posed(loaded).vertices, _posed(body_model).vertices)


def test_chumpy_pkl_is_refused_with_the_fix(tmp_path):
    """SMPL's original .pkl files hold chumpy objects: refused (never imported), with the fix."""
    from tests.py2_pickle import dumps_python2

    class Ch:
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    path = tmp_path / "basicModel_f_lbs.pkl"
    path.write_bytes(dumps_python2({"shapedirs": Ch()}))
    with pytest.raises(InputError, match="chumpy.*clean_ch") as info:
        BodyModel.load(path)
    assert "basicModel_f_lbs.pkl" in str(info.value)


def test_ten_plus_ten_shapedirs_are_shape_then_expression(body_model, tmp_path):
    """SMPL-X v1.0 files hold 20 columns, 10 shape + 10 expression (smplx reads them so); the
    v1.1 files 400, 300 + 100. The same first coefficients give the same body."""
    raw = _raw(body_model)
    raw["shapedirs"] = np.concatenate([raw["shapedirs"][:, :, :10], raw["shapedirs"][:, :, 300:310]], axis=2)
    old = BodyModel(raw, "SMPLX_NEUTRAL_v1.0.npz")
    assert old.shape_dirs.shape[2] == 10 and old.expr_dirs.shape[2] == 10
    np.testing.assert_allclose(_posed(old).vertices, _posed(body_model).vertices, atol=1e-6)
    raw["shapedirs"] = raw["shapedirs"][:, :, :5]
    with pytest.raises(InputError, match="shapedirs.*20 or 400"):
        BodyModel(raw, "x.npz")


def test_posedirs_in_either_released_layout(body_model):
    raw = _raw(body_model)
    flat = raw["posedirs"].reshape(-1, 486).T.copy()  # (486, V*3), as smplx holds it
    np.testing.assert_array_equal(_posed(BodyModel({**raw, "posedirs": flat})).vertices, _posed(body_model).vertices)
    with pytest.raises(InputError, match="posedirs"):
        BodyModel({**raw, "posedirs": flat[:, :-3]}, "broken.npz")


@pytest.mark.parametrize("use_pca, flat_hand_mean", [(False, True), (True, False), (True, True), (False, False)])
def test_hand_pose_conventions_as_smplx_applies_them(body_model, use_pca, flat_hand_mean):
    """AMASS SMPL-X and TRUMANS pass 45-d axis-angle with flat_hand_mean=True; PCA fits pass K
    coefficients: full pose = coeffs · components[:K] (+ hands_mean unless flat_hand_mean), as
    smplx's SMPLX.forward computes it, checked on the posed vertices."""
    rng = np.random.default_rng(7)
    width = 12 if use_pca else 45
    left, right = rng.normal(size=(2, width)) * 0.4, rng.normal(size=(2, width)) * 0.4
    full = {}
    for side, pose in (("left", left), ("right", right)):
        expected = pose @ body_model.hand_components[side][:width] if use_pca else pose
        full[side] = expected + (0 if flat_hand_mean else body_model.hand_mean[side])
    a = _posed(body_model, left_hand_pose=left, right_hand_pose=right, use_pca=use_pca, flat_hand_mean=flat_hand_mean)
    b = _posed(body_model, left_hand_pose=full["left"], right_hand_pose=full["right"])
    np.testing.assert_allclose(a.vertices, b.vertices, atol=2e-5)


def _sparse_state(matrix, **forged):
    """A Python 2-style pickled CSC matrix's state, with fields forged."""
    state = {"_shape": matrix.shape, "maxprint": 50, "format": "csc", "indices": matrix.indices.copy(),
             "indptr": matrix.indptr.copy(), "data": matrix.data.copy()}
    state.update(forged)
    return state


@pytest.mark.parametrize("case", ["index past the end", "negative index", "indptr past nnz", "indptr decreasing",
                                  "short indptr", "shape 2^20 x 2^20", "object data", "format claims csr"])
def test_a_forged_sparse_regressor_is_one_line_never_a_crash(body_model, tmp_path, case):
    """scipy's C code trusts a sparse matrix's indices and indptr: forged ones (one index just
    past the end, the heap overflow that exited 0) are refused in one line naming the file and
    the field, in a subprocess so that a crash would show as a signal, not kill the test run."""
    import copyreg
    import subprocess
    import sys

    import scipy.sparse

    from tests import py2_pickle

    csc = scipy.sparse.csc_matrix(_raw(body_model)["J_regressor"])
    forged = {
        "index past the end": {"indices": np.where(np.arange(csc.nnz) == csc.nnz - 1, csc.shape[0], csc.indices)},
        "negative index": {"indices": np.where(np.arange(csc.nnz) == 0, -5, csc.indices)},
        "indptr past nnz": {"indptr": np.where(np.arange(len(csc.indptr)) == len(csc.indptr) - 1, csc.nnz + 1000,
                                               csc.indptr)},
        "indptr decreasing": {"indptr": csc.indptr[::-1].copy()},
        "short indptr": {"indptr": csc.indptr[:-5].copy()},
        "shape 2^20 x 2^20": {"_shape": (2 ** 20, 2 ** 20)},
        "object data": {"data": np.array([{"x": 1}] * csc.nnz, dtype=object)},
        "format claims csr": {"format": "csr", "_shape": (csc.shape[1], csc.shape[0])},
    }[case]
    raw = _raw(body_model)
    raw["J_regressor"] = csc

    class Forging(py2_pickle._Python2Pickler):
        def reducer_override(self, obj):
            if isinstance(obj, scipy.sparse.spmatrix):
                return copyreg.__newobj__, (type(obj),), _sparse_state(obj, **forged)
            return NotImplemented

    import io

    buffer = io.BytesIO()
    Forging(buffer, protocol=2).dump(raw)
    path = tmp_path / "SMPLX_NEUTRAL.pkl"
    path.write_bytes(buffer.getvalue())
    code = ("import sys\nfrom scenes.body.body_model import BodyModel\nfrom scenes.errors import InputError\n"
            "try:\n    BodyModel.load(sys.argv[1])\nexcept InputError as exc:\n    print(exc, file=sys.stderr); sys.exit(2)\n")
    result = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120,
                            cwd=__import__("pathlib").Path(__file__).resolve().parents[1])
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, (result.returncode, result.stderr[-500:])  # no signal, no exit 0
    assert len(lines) == 1 and "SMPLX_NEUTRAL.pkl" in lines[0] and ("J_regressor" in lines[0] or "object" in lines[0])


def test_a_pickle_cannot_change_the_classes_it_may_name(tmp_path):
    """A pickle that BUILDs state onto an allowed class itself (not an instance) changes nothing
    outside its own load: the stand-ins and wrappers are fresh per load."""
    import pickle

    import scipy.sparse

    from scenes.importers.safe_pickle import NumpyOnlyUnpickler, load_numpy_pickle

    # GLOBAL scipy.sparse.csc_matrix; BUILD (None, {"toarray": 1}) onto the class; STOP
    payload = (b"\x80\x02cscipy.sparse.csc\ncsc_matrix\nN}q\x00X\x07\x00\x00\x00toarrayq\x01K\x01s\x86b.")
    path = tmp_path / "evil.pkl"
    path.write_bytes(payload)
    before = scipy.sparse.csc_matrix.toarray
    try:
        load_numpy_pickle(path)
    except Exception:  # noqa: BLE001  (refused or loaded: either way nothing outside may change)
        pass
    assert scipy.sparse.csc_matrix.toarray is before and "toarray" not in vars(scipy.sparse.csc_matrix)
    other = NumpyOnlyUnpickler(open(path, "rb"))
    assert not hasattr(other.find_class("scipy.sparse.csc", "csc_matrix"), "toarray")
