"""Faces the rest correction turns over, turned back (Retarget's rest pose).

Placing a rig's bones on SMPL-X's joints moves neighbouring bones by different amounts; where
the skin blends them over a narrow band of faces (a thumb turned 25 degrees against its palm, a
knee or a waist whose joint moved), linear blend skinning folds the band: at SMPL-X's rest pose
28 of the Soldier's 11,186 faces and 43 of the CC body's 28,092 had turned over. Here the
vertices of the folded faces and a few rings around them are moved as little as possible (least
squares) while every face of that patch keeps at least UNFOLDED_SHARE of its bind-pose area
facing its bind-pose normal. The result is stored as bind-space vertices, so the posed mesh is
ordinary skinning of them: the unfolded mesh at the rest pose, carried by the bones in every
other pose. On the fixture rigs every face then keeps its side, the largest move being 0.9 cm
on the Soldier (faces about 1.2 cm across) and 0.33 cm on the CC body (tests/test_character.py).

The minimisation is an L-BFGS written here in elementwise numpy and sums taken in index order
(cumulative sums, bincount): scipy's L-BFGS-B sums through BLAS, whose order depends on the thread count and
CPU kernel, and the rig's vertices keep the same bits everywhere (tests/test_same_bits.py).
"""
import numpy as np

from scenes import exact_math

from .skinning import apply_blended, blended_transforms

# A face of the patch must keep this share of its bind-pose area facing its bind-pose normal
# (a margin over 0, so the solution does not sit on the fold).
UNFOLDED_SHARE = 0.1
# What a shortfall of the whole share costs, in squared metres of vertex movement: a 1 %
# shortfall costs as much as moving a vertex 10 cm, so the share is in effect a constraint
# (at 1e3 the fixtures' moves are the same to 0.4 mm and the search takes 2-3x the steps).
SHORTFALL_WEIGHT = 100
# Past this share of folded faces the rig is broken, not folded at a few joints (swapped hips
# turn 3.5 % over): it is left as it is, for the character's QC to report.
MOST_FOLDED_SHARE = 0.01
# The rings of neighbours around the folded faces' vertices that may move, tried in turn until
# no face is left turned over (3 unfolds both fixture rigs).
PATCH_RINGS = (3, 6, 12)
LBFGS_MEMORY = 8
LBFGS_ITERATIONS = 2000
# Converged: SLOW_STEPS steps in a row each lowering the energy by less than CONVERGED_M2
# (about (30 µm)², a vertex moved 30 µm).
CONVERGED_M2 = 1e-9
SLOW_STEPS = 3
DEGENERATE_AREA = 1e-12  # |cross product| below which a bind face has no side to keep


def face_normals(vertices, faces):
    """(F, 3) unnormalised normals (twice the area) of (V, 3) vertices."""
    v = np.asarray(vertices, np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return np.cross(b - a, c - a)


def turned_over(bind_normals, posed, faces):
    """(F,) bool: faces whose posed normal points away from their bind-pose normal (faces with
    no bind-pose area excluded)."""
    keeps_side = exact_math.dot(bind_normals, face_normals(posed, faces)) >= 0
    return ~keeps_side & (exact_math.norm(bind_normals) > DEGENERATE_AREA)


def unfolded_vertices(mesh, rest_matrices, to_body):
    """(V, 3) float64 bind-space vertices whose skinning under `rest_matrices` (J, 3, 4) turns no
    face over against the bind pose (mesh.vertices turned by to_body, the bind pose in the model
    frame); the mesh's own vertices where nothing folds, and wherever the patch cannot unfold
    (the character's QC then counts what is left)."""
    vertices = mesh.vertices.astype(np.float64)
    blended = blended_transforms(mesh, rest_matrices[None])  # (V, 3, 4, 1)
    posed = apply_blended(blended, vertices)[0]  # skinning's own arithmetic: the bits every pose gets
    blended = blended[..., 0]
    bind_normals = face_normals(exact_math.matrix_vector(to_body, vertices), mesh.faces)
    folded = turned_over(bind_normals, posed, mesh.faces)
    if not folded.any() or folded.mean() > MOST_FOLDED_SHARE:
        return vertices
    # Seam copies (one bind position, one rest position) move as one, so the patch stays closed.
    _, first, welded = np.unique(np.concatenate([vertices, posed], 1), axis=0, return_index=True,
                                 return_inverse=True)
    welded = welded.ravel()
    faces, targets = welded[mesh.faces], posed[first]
    moved, left = targets, int(folded.sum())
    for rings in PATCH_RINGS:
        tried = _unfold(targets, faces, bind_normals, folded, rings)
        still = int(turned_over(bind_normals, tried[welded], mesh.faces).sum())
        if still < left:
            moved, left = tried, still
        if not left:
            break
    moved = moved[welded]
    changed = np.flatnonzero((moved != posed).any(1))
    out = vertices.copy()
    inverse = exact_math.inverse_3x3(blended[changed, :, :3])
    out[changed] = exact_math.matrix_vector(inverse, moved[changed] - blended[changed, :, 3])
    return out


def _unfold(targets, faces, bind_normals, folded, rings):
    """(N, 3) positions: `targets` with the patch `rings` around the folded faces moved."""
    free = np.zeros(len(targets), bool)
    free[faces[folded].ravel()] = True
    for _ in range(rings):
        free[faces[free[faces].any(1)].ravel()] = True
    free_index = np.flatnonzero(free)
    patch = np.flatnonzero(free[faces].any(1) & (exact_math.norm(bind_normals) > DEGENERATE_AREA))
    patch_faces = faces[patch]
    corners = patch_faces.T.ravel()  # corner 0 of every face, then 1, then 2
    area = exact_math.norm(bind_normals[patch])
    side = bind_normals[patch] / area[:, None]

    def energy(z):
        x = targets.copy()
        x[free_index] = z.reshape(-1, 3)
        move = x[free_index] - targets[free_index]
        a, b, c = (x[patch_faces[:, k]] for k in range(3))
        kept = exact_math.dot(side, np.cross(b - a, c - a)) / area  # share of the area on its side
        shortfall = np.maximum(0.0, UNFOLDED_SHARE - kept)
        value = _sum((move * move).ravel()) + SHORTFALL_WEIGHT * _sum(shortfall * shortfall)
        # d kept / d corner: the triple product's gradient, (c - a) x n, n x (b - a), and minus both
        pull = (-2 * SHORTFALL_WEIGHT * shortfall / area)[:, None]
        grad_b, grad_c = np.cross(c - a, side) * pull, np.cross(side, b - a) * pull
        corner_gradients = np.concatenate([-grad_b - grad_c, grad_b, grad_c])
        # bincount adds in index order: the same sum everywhere
        gradient = np.stack([np.bincount(corners, corner_gradients[:, k], len(targets)) for k in range(3)], 1)
        gradient[free_index] += 2 * move
        return value, gradient[free_index].ravel()

    z = _lbfgs(energy, targets[free_index].ravel())
    out = targets.copy()
    out[free_index] = z.reshape(-1, 3)
    return out


def _sum(a):
    """Σ a, in index order (a cumulative sum has one order; numpy's sum is pairwise, blocked by
    the SIMD width it was built for)."""
    return float(np.cumsum(a)[-1]) if len(a) else 0.0


def _dot(a, b):
    return _sum(a * b)


def _lbfgs(energy, x):
    """A local minimum of energy(x) -> (value, gradient) from x: L-BFGS with an Armijo
    backtracking line search; every reduction summed in index order, so the path has one set of
    bits."""
    value, gradient = energy(x)
    history = []  # (s, y, 1 / y.s), newest last
    slow = 0
    for _ in range(LBFGS_ITERATIONS):
        q, alphas = gradient.copy(), []
        for s, y, rho in reversed(history):
            alphas.append(rho * _dot(s, q))
            q -= alphas[-1] * y
        if history:
            s, y, _ = history[-1]
            q *= _dot(s, y) / _dot(y, y)
        else:
            q *= 1e-3 / max(float(np.abs(gradient).max()), 1e-300)  # a first step of at most 1 mm
        for (s, y, rho), alpha in zip(history, reversed(alphas)):
            q += s * (alpha - rho * _dot(y, q))
        direction = -q
        slope = _dot(gradient, direction)
        if not slope < 0:
            return x
        step = 1.0
        for _ in range(40):
            trial = x + step * direction
            trial_value, trial_gradient = energy(trial)
            if trial_value <= value + 1e-4 * step * slope:
                break
            step /= 2
        else:
            return x
        s, y = trial - x, trial_gradient - gradient
        sy = _dot(s, y)
        if sy > 0:
            history = (history + [(s, y, 1 / sy)])[-LBFGS_MEMORY:]
        slow = slow + 1 if value - trial_value <= CONVERGED_M2 else 0
        x, value, gradient = trial, trial_value, trial_gradient
        if slow == SLOW_STEPS:
            break
    return x
