"""Closest points and robust inside/outside on triangle meshes, through NVIDIA Warp's BVH
queries (`mesh_query_point_sign_winding_number`: the sign is a generalised winding number, so
holes in a mesh do not flip it the way ray parity does). Runs on CPU, or CUDA when present."""
import contextlib
import os
import sys
import warnings

import numpy as np

_wp = None
_kernel = None


@contextlib.contextmanager
def _native_output_silenced():
    """Standard output and error closed at the file-descriptor level: Warp's native code writes
    with fprintf, past Python's sys.stdout and sys.stderr."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _warp():
    global _wp, _kernel
    if _wp is None:
        with _native_output_silenced():  # its import and init print a banner and, without a GPU, a CUDA warning
            import warp as wp

            if hasattr(wp.config, "log_level"):  # "Module ... load on device 'cpu' took ..." is info
                wp.config.log_level = wp.LOG_WARNING
            else:  # older Warp's switch for the same lines
                wp.config.quiet = True
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                wp.init()

        @wp.kernel
        def closest_signed(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float, threshold: float,
                           out_point: wp.array(dtype=wp.vec3), out_dist: wp.array(dtype=float),
                           out_sign: wp.array(dtype=float), out_face: wp.array(dtype=int)):
            tid = wp.tid()
            p = points[tid]
            q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, 2.0, threshold)
            if q.result:
                c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
                out_point[tid] = c
                out_dist[tid] = wp.length(c - p)
                out_sign[tid] = q.sign
                out_face[tid] = q.face
            else:
                out_dist[tid] = 1.0e30
                out_sign[tid] = 1.0
                out_face[tid] = -1

        _wp, _kernel = wp, closest_signed
    return _wp


class MeshQuery:
    """A BVH over one mesh (object space). `query(points, max_dist)` -> closest points (N, 3),
    distances (N,), signs (N,: −1 inside, +1 outside), faces (N,: −1 if none within max_dist)."""

    def __init__(self, vertices, faces, device="cpu"):
        wp = _warp()
        self.device = device
        self._points = wp.array(np.ascontiguousarray(vertices, np.float32), dtype=wp.vec3, device=device)
        self._indices = wp.array(np.ascontiguousarray(faces, np.int32).ravel(), dtype=int, device=device)
        self.mesh = wp.Mesh(points=self._points, indices=self._indices)
        self.bounds = np.stack([vertices.min(0), vertices.max(0)])

    def query(self, points, max_dist, inside_threshold=0.5):
        """inside_threshold: the winding number above which a point is inside (0.5: a closed
        mesh's rule; lower counts points half-enclosed by an open shell as inside too)."""
        wp = _warp()
        n = len(points)
        if n == 0:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, int)
        pts = wp.array(np.ascontiguousarray(points, np.float32), dtype=wp.vec3, device=self.device)
        out_p = wp.zeros(n, dtype=wp.vec3, device=self.device)
        out_d = wp.zeros(n, dtype=float, device=self.device)
        out_s = wp.zeros(n, dtype=float, device=self.device)
        out_f = wp.zeros(n, dtype=int, device=self.device)
        wp.launch(_kernel, dim=n, inputs=[self.mesh.id, pts, float(max_dist), float(inside_threshold), out_p, out_d, out_s, out_f],
                  device=self.device)
        return out_p.numpy(), out_d.numpy(), out_s.numpy(), out_f.numpy()


def is_watertight(vertices, faces):
    import trimesh

    return bool(trimesh.Trimesh(vertices, faces, process=True).is_watertight)
