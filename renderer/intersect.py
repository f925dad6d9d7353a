"""Ray–primitive intersection: Möller–Trumbore triangles and numerically stable spheres.

Both tests read one row of a float64 primitive table (the layout renderer.accel stores,
see `triangle_rows` / `sphere_rows`) and accept a hit only inside the closed interval
[tmin, tmax], as the CS184 starter code does (`t < min_t || t > max_t` is a miss).  The
caller shrinks tmax to the closest hit so far.  They return a hit flag rather than a
sentinel t so that a hit exactly at tmax = inf can never be confused with a miss.

No fastmath: the BVH tests demand bit-identical t from every traversal order, which holds
only if each test evaluates the same floating-point expression wherever it is inlined.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TRI_WIDTH = 9  # v0, e1 = v1 − v0, e2 = v2 − v0
SPHERE_WIDTH = 4  # centre, radius


def triangle_rows(vertices: np.ndarray) -> np.ndarray:
    """(T,3,3) corner positions → (T,9) rows (v0, e1, e2) for `ray_triangle`."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3, 3)
    return np.ascontiguousarray(np.concatenate([v[:, 0], v[:, 1] - v[:, 0],
                                                v[:, 2] - v[:, 0]], axis=1))


def sphere_rows(center: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(S,3) centres and (S,) radii → (S,4) rows for `ray_sphere`."""
    c = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radius, dtype=np.float64).reshape(-1, 1)
    return np.ascontiguousarray(np.concatenate([c, r], axis=1))


@njit(cache=True, error_model="numpy", inline="always")
def ray_triangle(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Möller–Trumbore against row k = (v0, e1, e2) of `data`.

    Returns (hit, t, b1, b2): b1, b2 are the barycentric weights of v1 and v2 (v0 gets
    1 − b1 − b2).  Rays parallel to the plane (det == 0) miss; both faces are hit.  Every
    test is written so that NaN fails it: a hit always has finite t, b1, b2."""
    e1x, e1y, e1z = data[k, 3], data[k, 4], data[k, 5]
    e2x, e2y, e2z = data[k, 6], data[k, 7], data[k, 8]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return False, math.inf, 0.0, 0.0
    inv = 1.0 / det
    if not abs(inv) < math.inf:  # a sliver so thin that 1/det overflows: no hit
        return False, math.inf, 0.0, 0.0
    tx, ty, tz = ox - data[k, 0], oy - data[k, 1], oz - data[k, 2]
    b1 = (tx * px + ty * py + tz * pz) * inv
    if not (b1 >= 0.0 and b1 <= 1.0):  # written so that NaN misses too
        return False, math.inf, 0.0, 0.0
    qx = ty * e1z - tz * e1y
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    b2 = (dx * qx + dy * qy + dz * qz) * inv
    if not (b2 >= 0.0 and b1 + b2 <= 1.0):
        return False, math.inf, 0.0, 0.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    if not (t >= tmin and t <= tmax and t < math.inf):
        return False, math.inf, 0.0, 0.0
    return True, t, b1, b2


@njit(cache=True, error_model="numpy", inline="always")
def ray_sphere(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Ray against the sphere in row k = (cx, cy, cz, r) of `data`; returns (hit, t).

    The textbook discriminant b² − 4ac loses every digit when the sphere is small and far
    (b² ≈ 4ac).  Here (Haines et al., "Precision improvements for ray/sphere
    intersection", Ray Tracing Gems 2019) the discriminant is a·(r² − |l|²) with l the
    vector from the centre to the line's closest point, computed relative to the centre;
    the two roots come from q = b' + sign(b')·√disc as c/q and q/a, so neither subtracts
    nearly equal numbers.  The nearer root inside [tmin, tmax] wins (CS184 order)."""
    return ray_sphere_at(data[k, 0], data[k, 1], data[k, 2], data[k, 3],
                         ox, oy, oz, dx, dy, dz, tmin, tmax)


@njit(cache=True, error_model="numpy", inline="always")
def ray_sphere_at(cx, cy, cz, r, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """`ray_sphere` of the sphere (cx, cy, cz, r), wherever its table stores it."""
    fx, fy, fz = ox - cx, oy - cy, oz - cz
    a = dx * dx + dy * dy + dz * dz
    if a == 0.0:
        return False, math.inf
    bh = -(fx * dx + fy * dy + fz * dz)  # −b/2: roots are (bh ± √disc)/a
    s = bh / a
    lx, ly, lz = fx + s * dx, fy + s * dy, fz + s * dz
    disc = a * (r * r - (lx * lx + ly * ly + lz * lz))
    if not disc >= 0.0:
        return False, math.inf
    c = fx * fx + fy * fy + fz * fz - r * r
    q = bh + math.copysign(math.sqrt(disc), bh)
    if q == 0.0:  # grazing at the origin: a double root at t = 0
        t0 = t1 = 0.0
    else:
        t0, t1 = c / q, q / a
        if t0 > t1:
            t0, t1 = t1, t0
    if tmin <= t0 <= tmax:
        return True, t0
    if tmin <= t1 <= tmax:
        return True, t1
    return False, math.inf
