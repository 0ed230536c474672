"""Products whose bits do not depend on the machine: the world state is built only from these.

BLAS (numpy's `@`, `np.dot`, `np.linalg`) splits and orders its sums by thread count and by the
CPU kernel it picks (OPENBLAS_CORETYPE), and may fuse multiply-adds: the same product gives other
bits under Ray's `OMP_NUM_THREADS=1` than in a 2-thread local run, or on another CPU. Three
constructions here give one answer everywhere:

* `matmul`, `transform_points`, `inverse_rigid`, ...: small inner dimensions (3, 4, ≤ a few
  dozen) summed term by term in index order with numpy's elementwise ufuncs, which round each
  product and each sum once (IEEE 754) and never fuse or reorder them.
* `sparse_rows`: a scipy CSR matrix; its product loops over each row's entries in column order
  (compiled C++ for the x86-64 baseline, no BLAS, no threads). Skinning weights and joint
  regressors are sparse, so this is also fast.
* `FixedPointProduct`: a large dense product (pose correctives, expression blend shapes) on
  operands rounded to integer multiples of powers of two, scaled so that every partial sum of
  every order is an integer below 2**53: float64 represents each exactly, so BLAS's threads,
  blocking and fused multiply-adds cannot change a bit, and it keeps BLAS's speed.
"""
import numpy as np
import scipy.sparse

_EXACT_INTEGER_BITS = 53  # float64 holds every integer below 2**53 exactly


def matmul(a, b):
    """a @ b (broadcast over leading axes; b may be a vector) in a fixed order: Σ_k a[..., k] ·
    b[k, ...] for k = 0, 1, ... For small inner dimensions (the loop is over k in Python)."""
    a = np.asarray(a)
    b = np.asarray(b)
    if b.ndim == 1:
        return matmul(a, b[:, None])[..., 0]
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k, None] * b[..., None, k, :]
    return out


def rows_times(rows, matrix):
    """rows (..., K) @ matrix (K, ...) in a fixed order: Σ_k rows[..., k] · matrix[k]."""
    rows = np.asarray(rows)
    matrix = np.asarray(matrix)
    lead = rows.shape[:-1] + (1,) * (matrix.ndim - 1)  # a matrix (K, ...) of any trailing shape
    out = rows[..., 0].reshape(lead) * matrix[0]
    for k in range(1, rows.shape[-1]):
        out = out + rows[..., k].reshape(lead) * matrix[k]
    return out


def transform_points(matrix, points):
    """Apply (..., 4, 4) transforms to (..., N, 3) points: R·p + t, in a fixed order."""
    matrix = np.asarray(matrix)
    rotation = np.swapaxes(matrix[..., :3, :3], -1, -2)
    return matmul(points, rotation) + matrix[..., None, :3, 3]


def transform_vectors(matrix, vectors):
    """Apply the linear part of (..., 4, 4) transforms to (..., N, 3) vectors."""
    return matmul(vectors, np.swapaxes(np.asarray(matrix)[..., :3, :3], -1, -2))


def inverse_rigid(matrix):
    """Inverse of (..., 4, 4) rigid (or rotation-and-uniform-scale-free) transforms: [Rᵀ, −Rᵀt].
    Only for transforms already checked rigid; LAPACK's inverse is kernel-dependent."""
    matrix = np.asarray(matrix)
    out = np.zeros_like(matrix)
    rt = np.swapaxes(matrix[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -matrix_vector(rt, matrix[..., :3, 3])
    out[..., 3, 3] = 1
    return out


def inverse_affine(matrix):
    """Inverse of (..., 4, 4) affine transforms (any invertible linear part), by the adjugate of
    the 3×3 block in a fixed order: for object-space queries on scaled objects."""
    matrix = np.asarray(matrix, np.float64)
    linear_inv = inverse_3x3(matrix[..., :3, :3])
    out = np.zeros_like(matrix)
    out[..., :3, :3] = linear_inv
    out[..., :3, 3] = -matrix_vector(linear_inv, matrix[..., :3, 3])
    out[..., 3, 3] = 1
    return out


def inverse_3x3(m):
    """(..., 3, 3) inverse by the adjugate (cofactors in a fixed order) over the determinant."""
    m = np.asarray(m, np.float64)
    cof = np.empty_like(m)
    for i in range(3):
        for j in range(3):
            r0, r1 = [r for r in range(3) if r != i]
            c0, c1 = [c for c in range(3) if c != j]
            minor = m[..., r0, c0] * m[..., r1, c1] - m[..., r0, c1] * m[..., r1, c0]
            cof[..., i, j] = minor if (i + j) % 2 == 0 else -minor
    det = m[..., 0, 0] * cof[..., 0, 0] + m[..., 0, 1] * cof[..., 0, 1] + m[..., 0, 2] * cof[..., 0, 2]
    return np.swapaxes(cof, -1, -2) / det[..., None, None]


def determinant_3x3(m):
    m = np.asarray(m, np.float64)
    return (m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
            - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
            + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0]))


def matrix_vector(m, v):
    """(..., R, K) @ (..., K) in a fixed order."""
    m = np.asarray(m)
    v = np.asarray(v)
    out = m[..., :, 0] * v[..., None, 0]
    for k in range(1, m.shape[-1]):
        out = out + m[..., :, k] * v[..., None, k]
    return out


def dot(a, b):
    """Σ over the last axis, term by term: a row-wise dot product."""
    a = np.asarray(a)
    b = np.asarray(b)
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def norm(v):
    return np.sqrt(dot(v, v))


def sparse_rows(dense):
    """A CSR copy of a mostly-zero matrix: `sparse_rows(W) @ X` sums each row's nonzero entries
    in column order, with no BLAS (skinning weights, joint regressors)."""
    if scipy.sparse.issparse(dense):
        return scipy.sparse.csr_matrix(dense)
    return scipy.sparse.csr_matrix(np.asarray(dense))


class FixedPointProduct:
    """basis (K, N) applied to rows (T, K), returned as (N, T), exact in any summation order (see
    the module docstring). The (N, T) layout is what vertex-major callers (skinning) read.

    The basis is rounded once to integer multiples of 2**-s (s chosen from its largest entry),
    each call's rows to multiples of 2**-r (r fixed by `row_bound`, so a frame's bits never
    depend on the other frames of its call), with |basis| ≤ 2**A and |rows| ≤ 2**B integer
    units, A + B + ceil(log2 K) ≤ 53. The result is that exact integer sum times 2**-(s + r),
    rounded once to float32. Rounding the operands costs a relative 2**-A of the largest basis
    entry and 2**-B of the row bound: for SMPL-X's pose correctives (K = 486, A = B = 22), under
    0.03 µm per term."""

    def __init__(self, basis, row_bound):
        """basis (K, N); row_bound: the largest |row entry| any call will pass."""
        basis = np.asarray(basis, np.float64)
        k = basis.shape[0]
        budget = _EXACT_INTEGER_BITS - int(np.ceil(np.log2(max(k, 2))))
        basis_bits = budget // 2
        row_bits = budget - basis_bits
        largest = float(np.abs(basis).max()) if basis.size else 0.0
        # the operands are integers in units of 2**-basis_shift and 2**-row_shift; a product's
        # integer sum is in units of `unit`
        self.basis_shift = self._shift_for(largest, basis_bits)
        self.row_shift = self._shift_for(float(row_bound), row_bits)
        self.row_bound = float(row_bound)
        self._basis_t = np.ascontiguousarray(np.rint(np.ldexp(basis, self.basis_shift)).T)  # (N, K)
        self.unit = np.float32(np.ldexp(1.0, -(self.basis_shift + self.row_shift)))

    @staticmethod
    def _shift_for(largest, bits):
        """The power of two s with largest · 2**s ≤ 2**bits."""
        if largest == 0.0:
            return 0
        return bits - int(np.ceil(np.log2(largest)))

    def __call__(self, rows):
        """rows (T, K) -> (N, T) float32."""
        rows = np.asarray(rows, np.float64)
        if np.abs(rows).max(initial=0.0) > self.row_bound:
            raise ValueError(f"row entry beyond the bound {self.row_bound} fixed at construction")
        quantised = np.rint(np.ldexp(rows, self.row_shift))
        exact = self._basis_t @ quantised.T  # integers below 2**53: every order gives these bits
        # One rounding (integer -> float32), then an exact power-of-two scale.
        return exact.astype(np.float32) * self.unit
