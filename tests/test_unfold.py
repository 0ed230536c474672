"""The rest pose's unfold (scenes/character/unfold.py) on cases whose answer is known: its L-BFGS
against analytic minima, and a skinned strip whose blend band a bone pushed into a fold."""
from types import SimpleNamespace

import numpy as np
import scipy.optimize

from scenes.character.unfold import _lbfgs, face_normals, turned_over, unfolded_vertices


def test_the_lbfgs_finds_a_quadratics_minimum_and_rosenbrocks():
    """Against the analytic minima: A x = b for a well-conditioned quadratic, (1, 1) for
    Rosenbrock's valley (scipy's own test function)."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(12, 12))
    a, b = q @ q.T + 12 * np.eye(12), rng.normal(size=12)

    def quadratic(x):
        return 0.5 * x @ a @ x - b @ x, a @ x - b
    np.testing.assert_allclose(_lbfgs(quadratic, np.zeros(12)), np.linalg.solve(a, b), atol=1e-4)
    found = _lbfgs(lambda x: (scipy.optimize.rosen(x), scipy.optimize.rosen_der(x)), np.array([-1.2, 1.0]))
    np.testing.assert_allclose(found, [1.0, 1.0], atol=1e-3)


def _strip(columns=401, rows=5, band=(1.99, 2.01)):
    """A flat strip along x in [0, 4] m, 1 cm faces up (+z), skinned to two bones: the left one
    below band[0], the right one above band[1], blended linearly across the band (long enough
    that the fold is under 1 % of the faces, as at a sound rig's joints)."""
    x, y = np.meshgrid(np.linspace(0, 4, columns), np.linspace(0, 0.04, rows))
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    index = np.arange(x.size).reshape(rows, columns)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    right = np.clip((vertices[:, 0] - band[0]) / (band[1] - band[0]), 0, 1)
    return SimpleNamespace(vertices=vertices.astype(np.float32), faces=faces,
                           joints=np.tile([0, 1], (len(vertices), 1)), weights=np.stack([1 - right, right], 1))


def test_a_blend_band_pushed_into_a_fold_is_unfolded_by_small_moves_near_it():
    """The right bone moved 3 cm left across a 2 cm blend band: linear blend skinning folds the
    band over (its faces' normals point down); unfolded, every face keeps its side, the moves
    are under the push, and vertices more than the widest patch (12 rings) from the band do not
    move."""
    strip = _strip()
    matrices = np.zeros((2, 3, 4))
    matrices[:, :, :3] = np.eye(3)
    matrices[1, 0, 3] = -0.03
    bind_normals = face_normals(strip.vertices, strip.faces)
    blended = strip.weights[:, :, None, None] * matrices[strip.joints]
    plain = np.einsum("vjab,vb->va", blended[..., :3], strip.vertices).astype(np.float64) + blended[..., 3].sum(1)
    assert turned_over(bind_normals, plain, strip.faces).sum() > 0  # the push folds the band
    unfolded = unfolded_vertices(strip, matrices, np.eye(3))
    posed = np.einsum("vjab,vb->va", blended[..., :3], unfolded) + blended[..., 3].sum(1)
    assert not turned_over(bind_normals, posed, strip.faces).any()
    move = np.linalg.norm(posed - plain, axis=1)
    assert 0 < move.max() < 0.03
    far = np.abs(strip.vertices[:, 0] - 2) > 0.15
    assert (move[far] == 0).all()
