"""Linear blend skinning of a character's meshes, in a fixed order of operations (no BLAS), so a
frame's vertices have the same bits under any thread count and CPU kernel, as the SMPL-X body's."""
import numpy as np


def skin_vertices(mesh, matrices):
    """(T, V, 3) vertices of a SkinnedMesh under skinning matrices (T, J, 3, 4) (the glTF rule's
    joint world matrix x inverse bind matrix, or retarget.py's): sum over the influences of
    weight x (M v + m)."""
    v = mesh.vertices
    out = np.zeros((len(matrices), len(v), 3))
    for slot in range(mesh.joints.shape[1]):
        m = matrices[:, mesh.joints[:, slot]]                     # (T, V, 3, 4)
        w = mesh.weights[:, slot][None, :, None]
        moved = m[..., 0] * v[None, :, 0, None] + m[..., 1] * v[None, :, 1, None] + m[..., 2] * v[None, :, 2, None] \
            + m[..., 3]
        out += w * moved
    return out


def dominant_joint(mesh):
    """(V,) the skin joint with the largest weight at each vertex (its body part)."""
    return mesh.joints[np.arange(len(mesh.joints)), np.argmax(mesh.weights, 1)]
