"""Pixel-centre rays that slip between two triangles sharing an edge, found and cast again.

Mitsuba 3.9.1 builds its Embree scenes with RTC_SCENE_FLAG_NONE, not ROBUST
(src/render/scene_embree.inl), and Python cannot set the flag: a ray that meets an edge shared by
two triangles exactly can miss both and hit what lies behind (on a plane meshed along pixel rays,
9 % of the pixels). A slipped pixel lies deeper than its neighbours on both sides; those
candidates are cast again along four rays turned SLIP_TURN either way about
two crossing axes. A pair on opposite sides that both meet a nearer surface, at depths that
agree, straddles a covered point: the ray slipped. Its hit becomes that pair's (the first ray's
ids, normal and triangle, the pair's mean distance: exact to first order on a plane). A
silhouette passes that test only where the pixel-centre ray misses the object by less than
SLIP_TURN times its distance (2 µm a metre); a real gap in a mesh narrower than twice that is
closed the same way.
"""
import numpy as np

SLIP_TURN = 2e-6            # radians: 33 float32 ulps of a unit direction, far past Embree's crack
SLIP_DEPTH_GAP = 1e-3       # relative: a candidate lies this much deeper than a neighbour
PAIR_AGREEMENT = 1e-4       # relative: the two sides' distances agree this well on one surface


def slip_candidates(distance, height, width):
    """(K,) flat pixel indices deeper, by SLIP_DEPTH_GAP, than both neighbours along their row,
    their column or a diagonal (a miss, +inf, is deeper than any hit): a slipped ray's
    neighbours meet the surface it slipped through. A plane never has such a pit (its distance
    is monotone along any line of pixels); silhouettes, concave corners and real holes do, and
    the pairs' test tells them apart."""
    d = np.pad(distance.reshape(height, width), 1, constant_values=np.inf)
    centre = d[1:-1, 1:-1]
    pit = np.zeros((height, width), bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        across = np.maximum(d[1 + dy:height + 1 + dy, 1 + dx:width + 1 + dx], d[1 - dy:height + 1 - dy, 1 - dx:width + 1 - dx])
        pit |= np.isfinite(across) & (centre > across * (1 + SLIP_DEPTH_GAP))
    return np.flatnonzero(pit)


def turned_directions(directions):
    """(4, K, 3) unit directions: each of (K, 3) turned by SLIP_TURN towards +a, -a, +b, -b,
    a and b crossing axes perpendicular to it (diagonals of the image plane, so no pair runs
    along the image's rows or columns, where meshes' edges often do)."""
    diagonal = np.array([1.0, 0.6180339887, 0.0])
    a = np.cross(directions, diagonal)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(directions, a)
    turned = np.stack([directions + s * SLIP_TURN * axis for axis in (a, b) for s in (1, -1)])
    return turned / np.linalg.norm(turned, axis=2, keepdims=True)


def slipped(original_distance, turned_distance):
    """(K,) which of the 4 turned rays stands for each candidate: 0 or 2 (the pair's first) where
    both rays of a pair meet a surface nearer than the original at agreeing distances, -1
    where neither pair does; and (K,) the standing pair's mean distance."""
    pick = np.full(len(original_distance), -1)
    mean = np.full(len(original_distance), np.nan)
    for first in (2, 0):  # pair a wins where both pairs agree
        t1, t2 = turned_distance[first], turned_distance[first + 1]
        both = np.isfinite(t1) & np.isfinite(t2)
        nearer = both & (np.maximum(t1, t2) < original_distance / (1 + SLIP_DEPTH_GAP))
        gap = np.abs(np.subtract(t1, t2, out=np.full_like(t1, np.inf), where=both))  # misses: no gap to take
        agree = nearer & (gap <= PAIR_AGREEMENT * np.minimum(t1, t2))
        pick[agree] = first
        mean[agree] = (t1[agree] + t2[agree]) / 2
    return pick, mean
