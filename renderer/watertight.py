"""A watertight ray–triangle test, a float32 Möller–Trumbore, and leak counting.

Möller–Trumbore (renderer.intersect) decides each triangle on its own from (v0, e1, e2):
a ray through a shared edge can be rejected by both neighbours when rounding pushes a
barycentric just below 0 on each side, and the ray "leaks" through a closed mesh.  The
watertight test of Woop, Benthin and Wald ("Watertight ray/triangle intersection", JCGT
2(1), 2013) shears space so the ray is the +z axis through the origin; each edge function
then depends only on the edge's two transformed vertices, and the two triangles sharing
an edge evaluate it from the same floating-point numbers with opposite signs, so no ray
through the edge can miss both.  The renderer keeps Möller–Trumbore (the homework's
algorithm); this module exists to measure what that costs (`count_hits`).

The kernels are written once for both precisions: they take their scalars and rows in the
dtype to use, and `one` of that dtype, so numba compiles float32 code with no float64
promotion (a bare literal would promote).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from renderer.intersect import triangle_rows

MT64, MT32, WT64, WT32 = "mt64", "mt32", "wt64", "wt32"
KERNELS = (MT64, MT32, WT64, WT32)


def vertex_rows(vertices: np.ndarray, dtype=np.float64) -> np.ndarray:
    """(T,3,3) corners → (T,9) rows (v0, v1, v2) for `ray_triangle_watertight`: the
    corners themselves, so a vertex shared by two triangles is the same number in both."""
    v = np.asarray(vertices, dtype=dtype).reshape(-1, 9)
    return np.ascontiguousarray(v)


def edge_rows_f32(vertices: np.ndarray) -> np.ndarray:
    """(T,3,3) corners → float32 (T,9) rows (v0, e1, e2) as a float32 renderer stores them:
    corners rounded to float32, edges subtracted in float32."""
    v = np.asarray(vertices, dtype=np.float32).reshape(-1, 3, 3)
    return np.ascontiguousarray(np.concatenate([v[:, 0], v[:, 1] - v[:, 0],
                                                v[:, 2] - v[:, 0]], axis=1))


@njit(cache=True, inline="always")
def ray_triangle_mt(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax, one):
    """Möller–Trumbore on row k = (v0, e1, e2), in the dtype of `one`: the same expression
    and tests as renderer.intersect.ray_triangle (bit-identical in float64).
    (hit, t, b1, b2); NaN fails every test."""
    zero = one - one
    e1x, e1y, e1z = data[k, 3], data[k, 4], data[k, 5]
    e2x, e2y, e2z = data[k, 6], data[k, 7], data[k, 8]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == zero:
        return False, zero, zero, zero
    inv = one / det
    if not abs(inv) < math.inf:  # 1/det overflowed: a sliver, no hit
        return False, zero, zero, zero
    tx, ty, tz = ox - data[k, 0], oy - data[k, 1], oz - data[k, 2]
    b1 = (tx * px + ty * py + tz * pz) * inv
    if not (b1 >= zero and b1 <= one):
        return False, zero, zero, zero
    qx = ty * e1z - tz * e1y
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    b2 = (dx * qx + dy * qy + dz * qz) * inv
    if not (b2 >= zero and b1 + b2 <= one):
        return False, zero, zero, zero
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    if not (t >= tmin and t <= tmax and t < math.inf):
        return False, zero, zero, zero
    return True, t, b1, b2


@njit(cache=True, inline="always")
def ray_triangle_watertight(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax, one):
    """Woop–Benthin–Wald on row k = (v0, v1, v2), in the dtype of `one`; both faces hit.

    Returns (hit, t, b1, b2) like Möller–Trumbore (b1, b2 the weights of v1, v2).  An edge
    function that rounds to exactly 0 counts as inside for both neighbours, so the two
    share the ray instead of both rejecting it."""
    zero = one - one
    ax, ay, az = abs(dx), abs(dy), abs(dz)
    # kz: the dominant axis of d; kx, ky the other two, swapped to keep the winding
    if ax >= ay and ax >= az:
        kz = 0
    elif ay >= az:
        kz = 1
    else:
        kz = 2
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    d = (dx, dy, dz)
    dkx, dky, dkz = d[kx], d[ky], d[kz]
    if dkz < zero:
        kx, ky = ky, kx
        dkx, dky = dky, dkx
    if dkz == zero:
        return False, zero, zero, zero
    sx, sy, sz = dkx / dkz, dky / dkz, one / dkz
    o = (ox, oy, oz)
    # vertices relative to the origin, sheared: the same numbers in every triangle
    a0, a1, a2 = data[k, 0] - o[0], data[k, 1] - o[1], data[k, 2] - o[2]
    b0, b1_, b2_ = data[k, 3] - o[0], data[k, 4] - o[1], data[k, 5] - o[2]
    c0, c1, c2 = data[k, 6] - o[0], data[k, 7] - o[1], data[k, 8] - o[2]
    av, bv, cv = (a0, a1, a2), (b0, b1_, b2_), (c0, c1, c2)
    axs, ays = av[kx] - sx * av[kz], av[ky] - sy * av[kz]
    bxs, bys = bv[kx] - sx * bv[kz], bv[ky] - sy * bv[kz]
    cxs, cys = cv[kx] - sx * cv[kz], cv[ky] - sy * cv[kz]
    u = cxs * bys - cys * bxs
    v = axs * cys - ays * cxs
    w = bxs * ays - bys * axs
    if (u < zero or v < zero or w < zero) and (u > zero or v > zero or w > zero):
        return False, zero, zero, zero
    det = u + v + w
    if det == zero:
        return False, zero, zero, zero
    tt = u * (sz * av[kz]) + v * (sz * bv[kz]) + w * (sz * cv[kz])
    inv = one / det
    t = tt * inv
    if not (t >= tmin and t <= tmax and t < math.inf):  # NaN fails too
        return False, zero, zero, zero
    return True, t, v * inv, w * inv


@njit(cache=True)
def _hits(kind, rows, origins, dirs, ptr, cand, tmin, tmax, one):
    """Per ray, how many of its candidate triangles report a hit, in the dtype of `one`:
    kind 0 Möller–Trumbore (in float64 bit for bit the renderer's own), 1 watertight."""
    n = origins.shape[0]
    out = np.zeros(n, np.int64)
    for i in range(n):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        for j in range(ptr[i], ptr[i + 1]):
            if kind == 0:
                h = ray_triangle_mt(rows, cand[j], ox, oy, oz, dx, dy, dz, tmin, tmax, one)[0]
            else:
                h = ray_triangle_watertight(rows, cand[j], ox, oy, oz, dx, dy, dz, tmin, tmax,
                                            one)[0]
            out[i] += h
    return out


def count_hits(kernel: str, vertices: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
               ptr: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """For each ray i, the number of triangles cand[ptr[i]:ptr[i+1]] that `kernel` (one of
    KERNELS) reports hit in [0, ∞).  0 where the candidates cover the ray's crossing is a
    leak.  mt64 is the renderer's own kernel on its own rows (ray_triangle_mt in float64
    is renderer.intersect.ray_triangle bit for bit, tests/test_watertight.py)."""
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; choose one of {KERNELS}")
    ptr = np.ascontiguousarray(ptr, np.int64)
    cand = np.ascontiguousarray(cand, np.int64)
    if kernel in (MT64, WT64):
        f = np.float64
        rows = triangle_rows(vertices) if kernel == MT64 else vertex_rows(vertices)
    else:
        f = np.float32
        rows = edge_rows_f32(vertices) if kernel == MT32 else vertex_rows(vertices, f)
    return _hits(0 if kernel in (MT64, MT32) else 1, rows, np.ascontiguousarray(origins, f),
                 np.ascontiguousarray(dirs, f), ptr, cand, f(0.0), f(np.inf), f(1.0))


class FeatureRays(NamedTuple):
    """Rays from inside a closed mesh aimed exactly at its shared edges and vertices.

    origins, dirs: float64 (N,3), unit directions.  ptr (N+1,), cand: CSR lists of the
    triangles around each ray's target (the two sharing an edge, the fan of a vertex),
    which between them cover the point where the ray crosses the surface.  is_vertex:
    bool (N,), True for a vertex target."""

    origins: np.ndarray
    dirs: np.ndarray
    ptr: np.ndarray
    cand: np.ndarray
    is_vertex: np.ndarray


def feature_rays(positions: np.ndarray, faces: np.ndarray, *, per_edge: int, seed: int,
                 inside: np.ndarray, inside_radius: float) -> FeatureRays:
    """Rays at every edge (its midpoint and `per_edge` uniform points on it, away from the
    ends) and every vertex of the closed, convex mesh (positions, faces), each from a
    uniform random origin in the ball (inside, inside_radius) that must lie in the mesh.
    Every ray crosses the surface exactly once, at its target, so a correct test reports
    at least one hit among the candidates."""
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    rng = np.random.default_rng(seed)
    edge_faces: dict[tuple[int, int], list[int]] = {}
    vert_faces: list[list[int]] = [[] for _ in range(len(p))]
    for fi, tri in enumerate(f.tolist()):
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            edge_faces.setdefault((min(a, b), max(a, b)), []).append(fi)
            vert_faces[a].append(fi)
    targets, cands = [], []
    for (a, b), fs in edge_faces.items():
        for s in (0.5, *rng.uniform(0.02, 0.98, per_edge)):
            targets.append(p[a] + s * (p[b] - p[a]))
            cands.append(fs)
    n_edge_rays = len(targets)
    for v, fs in enumerate(vert_faces):
        targets.append(p[v])
        cands.append(fs)
    targets = np.asarray(targets)
    n = len(targets)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    origins = np.asarray(inside, np.float64) + u * (inside_radius * rng.uniform(size=(n, 1))
                                                    ** (1 / 3))
    d = targets - origins
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ptr = np.concatenate([[0], np.cumsum([len(c) for c in cands])]).astype(np.int64)
    cand = np.fromiter((fi for c in cands for fi in c), np.int64, count=int(ptr[-1]))
    is_vertex = np.arange(n) >= n_edge_rays
    return FeatureRays(origins, d, ptr, cand, is_vertex)
