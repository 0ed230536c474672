"""Poses between frames, for motion blur's sub-frame times: rotations by slerp, rigid
transforms by screw interpolation, never vertex lerp.

Screw interpolation (T0 (T0^-1 T1)^a) follows a revolute joint's arc and a prismatic joint's
line exactly, since each moves its link by a screw about a fixed axis; SMPL-X joints are
slerped in their parents' frames (scenes/sequence/motion.params_at) and the body re-skinned,
so a swinging arm sweeps an arc.
"""
import numpy as np
from scipy.spatial.transform import Rotation


def screw_interpolate(m0, m1, alpha):
    """Rigid (4, 4) transforms -> m0 (m0^-1 m1)^alpha (the constant-velocity screw between them)."""
    m0, m1 = np.asarray(m0, np.float64), np.asarray(m1, np.float64)
    if alpha == 0 or np.array_equal(m0, m1):
        return m0.copy()
    if alpha == 1:
        return m1.copy()
    delta = np.linalg.solve(m0, m1)
    omega = Rotation.from_matrix(delta[:3, :3]).as_rotvec()
    theta = float(np.linalg.norm(omega))
    t = delta[:3, 3]
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec(alpha * omega).as_matrix()
    if theta < 1e-9:
        step[:3, 3] = alpha * t
    else:  # the fractional screw exp(a xi), xi = (w, V(w)^-1 t): translation a V(a w) V(w)^-1 t
        step[:3, 3] = alpha * (_v_matrix(alpha * omega) @ np.linalg.solve(_v_matrix(omega), t))
    return m0 @ step


def _v_matrix(omega):
    theta = float(np.linalg.norm(omega))
    w = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    if theta < 1e-9:
        return np.eye(3) + w / 2
    return np.eye(3) + (1 - np.cos(theta)) / theta ** 2 * w + (theta - np.sin(theta)) / theta ** 3 * (w @ w)
