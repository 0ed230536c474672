"""Linear blend skinning of a character's meshes, as the SMPL-X body's (scenes/body/body_model.py):
the per-vertex blended transform is a sparse (V, J) weights x (J, 3·4·T) product (exact_math's
sparse rows: each row's entries summed in column order, no BLAS), then applied term by term, so
a frame's vertices have the same bits under any thread count and CPU kernel."""
import numpy as np
import scipy.sparse

from scenes import exact_math


def weight_matrix(mesh, joint_count):
    """The mesh's (V, J) skin weights as exact_math's sparse rows (cached on the mesh)."""
    cached = getattr(mesh, "_weight_matrix", None)
    if cached is None or cached.shape[1] != joint_count:
        rows = np.repeat(np.arange(len(mesh.vertices)), mesh.joints.shape[1])
        dense = scipy.sparse.coo_matrix((mesh.weights.ravel(), (rows, mesh.joints.ravel())),
                                        shape=(len(mesh.vertices), joint_count))
        cached = exact_math.sparse_rows(dense.tocsr())  # duplicate (vertex, joint) pairs summed once
        mesh._weight_matrix = cached
    return cached


def blended_transforms(mesh, matrices):
    """(V, 3, 4, T): each vertex's weighted sum of its joints' skinning matrices (T, J, 3, 4)."""
    frames, joints = matrices.shape[:2]
    blended = weight_matrix(mesh, joints) @ np.ascontiguousarray(matrices.transpose(1, 2, 3, 0)).reshape(joints, -1)
    return np.asarray(blended).reshape(len(mesh.vertices), 3, 4, frames)


def skin_vertices(mesh, matrices, vertices=None):
    """(T, V, 3) vertices of a SkinnedMesh under skinning matrices (T, J, 3, 4) (the glTF rule's
    joint world matrix x inverse bind matrix, or retarget.py's): Σ weight x (M v + m); v the
    mesh's bind vertices, or `vertices` (V, 3) in their place (the unfolded rest: unfold.py)."""
    return apply_blended(blended_transforms(mesh, matrices), mesh.vertices if vertices is None else vertices)


def apply_blended(blended, vertices):
    """(T, V, 3): blended transforms (V, 3, 4, T) applied to bind vertices (V, 3), term by term."""
    out = blended[:, :, 3].copy()
    for k in range(3):
        out += blended[:, :, k] * vertices[:, k, None, None]
    return out.transpose(2, 0, 1)


def dominant_joint(mesh):
    """(V,) the skin joint with the largest weight at each vertex (its body part)."""
    return mesh.joints[np.arange(len(mesh.joints)), np.argmax(mesh.weights, 1)]
