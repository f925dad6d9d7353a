"""Meshes for the bundled scenes: quads, boxes and a displaced geodesic sphere.

Every mesh is an oriented manifold with its faces wound counter-clockwise seen from the
side its normal points to, as the CS184 half-edge build requires.  The blob uses only
+, −, ×, ÷ and √ on Python floats (IEEE-exact everywhere) and Python's Mersenne Twister,
whose `random()` stream is stable across versions, so its bytes do not depend on the
machine, the numpy build or its SIMD paths.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

import numpy as np

Vec = tuple[float, float, float]


def quad(p0: Sequence[float], p1: Sequence[float], p2: Sequence[float],
         p3: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles for the open quad p0 p1 p2 p3 whose shading normal, as the CS184
    binary computes it, is the right-hand normal of p0 p1 p2.

    The binary gives boundary vertices the NEGATED winding normal (renderer/mesh.py), and
    every vertex of an open quad is on the boundary, so the triangles are wound the other
    way round (as the course's own Cornell boxes are)."""
    return np.array([p0, p1, p2, p3], dtype=np.float64), np.array([[0, 2, 1], [0, 3, 2]])


def unit_cube() -> tuple[np.ndarray, np.ndarray]:
    """The cube [−0.5, 0.5]³, 8 vertices and 12 outward-facing triangles."""
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    # faces as quads of vertex indices (bit 2 = x, bit 1 = y, bit 0 = z), CCW from outside
    quads = [(0, 1, 3, 2), (4, 6, 7, 5),  # −x, +x
             (0, 4, 5, 1), (2, 3, 7, 6),  # −y, +y
             (0, 2, 6, 4), (1, 5, 7, 3)]  # −z, +z
    f = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return v, np.array(f)


_PHI = (1.0 + 5.0 ** 0.5) / 2.0
_ICO_V: list[Vec] = [(-1, _PHI, 0), (1, _PHI, 0), (-1, -_PHI, 0), (1, -_PHI, 0),
                     (0, -1, _PHI), (0, 1, _PHI), (0, -1, -_PHI), (0, 1, -_PHI),
                     (_PHI, 0, -1), (_PHI, 0, 1), (-_PHI, 0, -1), (-_PHI, 0, 1)]
_ICO_F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
          (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
          (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
          (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]


def _normalized(p: Vec) -> Vec:
    n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) ** 0.5
    return (p[0] / n, p[1] / n, p[2] / n)


def _outward(a: Vec, b: Vec, c: Vec) -> bool:
    """Is triangle abc (on a sphere about the origin) wound counter-clockwise outside?"""
    u = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    w = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    n = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    return n[0] * (a[0] + b[0] + c[0]) + n[1] * (a[1] + b[1] + c[1]) \
        + n[2] * (a[2] + b[2] + c[2]) > 0


def geodesic_sphere(frequency: int) -> tuple[list[Vec], list[tuple[int, int, int]]]:
    """Unit geodesic sphere: each icosahedron face split into frequency² triangles.

    10·f² + 2 vertices, 20·f² faces.  Lattice points are keyed by their integer
    barycentric weights on the icosahedron's vertex ids, so a point on a shared edge gets
    one index (and one position, computed once) for both faces: welded, manifold."""
    n = int(frequency)
    if n < 1:
        raise ValueError("frequency must be >= 1")
    index: dict[tuple, int] = {}
    verts: list[Vec] = []

    def vertex(weights: dict[int, int]) -> int:
        key = tuple(sorted((vid, w) for vid, w in weights.items() if w))
        if key not in index:
            p = [0.0, 0.0, 0.0]
            for vid, w in key:
                for k in range(3):
                    p[k] += w * _ICO_V[vid][k]
            index[key] = len(verts)
            verts.append(_normalized((p[0] / n, p[1] / n, p[2] / n)))
        return index[key]

    faces: list[tuple[int, int, int]] = []
    for a, b, c in _ICO_F:
        grid = {(i, j): vertex({a: n - i - j, b: i, c: j})
                for i in range(n + 1) for j in range(n + 1 - i)}
        for i in range(n):
            for j in range(n - i):
                tris = [(grid[i, j], grid[i + 1, j], grid[i, j + 1])]
                if i + j < n - 1:
                    tris.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
                for t in tris:
                    ok = _outward(verts[t[0]], verts[t[1]], verts[t[2]])
                    faces.append(t if ok else (t[0], t[2], t[1]))
    return verts, faces


def blob(frequency: int, seed: int, bumps: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A geodesic sphere displaced along its radius by smooth random caps, scaled so its
    farthest point is at radius 1.

    r(p) = 1 + Σ_k a_k·s_k²(3 − 2·s_k), s_k = clamp((p·d_k − c_k)/(1 − c_k), 0, 1):
    bumps (a_k > 0) and dents (a_k < 0) over caps around random directions d_k.  The
    surface stays star-shaped (r > 0), hence embedded and free of self-intersections."""
    rng = random.Random(seed)
    caps = []
    for _ in range(bumps):
        while True:  # uniform direction by rejection from the cube
            d = (2 * rng.random() - 1, 2 * rng.random() - 1, 2 * rng.random() - 1)
            if 0.01 < d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= 1.0:
                break
        cos_cap = 0.35 + 0.55 * rng.random()
        amp = -0.12 + 0.42 * rng.random()
        caps.append((_normalized(d), cos_cap, amp))
    verts, faces = geodesic_sphere(frequency)
    out = []
    for p in verts:
        r = 1.0
        for d, c, a in caps:
            s = (p[0] * d[0] + p[1] * d[1] + p[2] * d[2] - c) / (1.0 - c)
            if s > 0.0:
                s = min(s, 1.0)
                r += a * s * s * (3.0 - 2.0 * s)
        out.append((r * p[0], r * p[1], r * p[2]))
    radii = [(x * x + y * y + z * z) ** 0.5 for x, y, z in out]
    if min(radii) <= 0.05:
        raise ValueError("blob collapsed through its centre; pick another seed")
    top = max(radii)
    v = np.array([(x / top, y / top, z / top) for x, y, z in out], dtype=np.float64)
    return v, np.array(faces, dtype=np.int64)
