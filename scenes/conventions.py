"""Conventions, written once: metres, world z-up, camera axes OpenCV, depth planar along +z.

World: right-handed, z up, metres, floor at z = 0 where a scene has one.
Camera (camera.json): OpenCV — x right, y down, z forward; K maps camera points to pixel
coordinates in which the centre of pixel column u, row v is (u, v).
Depth: planar, the camera-space z of the visible point, metres; +inf where nothing is hit.
"""
import numpy as np

from scenes import exact_math

UP_AXIS = np.array([0.0, 0.0, 1.0])

# (x, y, z)_y-up -> (x, -z, y)_z-up: the inverse of TRUMANS' z-up -> y-up map (x, y, z) -> (x, z, -y).
Y_UP_TO_Z_UP = np.array(
    [[1.0, 0.0, 0.0, 0.0],
     [0.0, 0.0, -1.0, 0.0],
     [0.0, 1.0, 0.0, 0.0],
     [0.0, 0.0, 0.0, 1.0]]
)
Z_UP_TO_Y_UP = Y_UP_TO_Z_UP.T.copy()  # glTF's +Y up: (x, y, z) -> (x, z, -y)

# Mitsuba's camera space is x left, y up, z forward; OpenCV's is x right, y down, z forward.
OPENCV_TO_MITSUBA_CAMERA = np.diag([-1.0, -1.0, 1.0, 1.0])


def transform_points(matrix, points):
    """matrix (4, 4) or (..., 4, 4); points (..., N, 3) -> (..., N, 3), machine-independent bits
    (scenes/exact_math.py)."""
    return exact_math.transform_points(matrix, points)


def transform_vectors(matrix, vectors):
    return exact_math.transform_vectors(matrix, vectors)
