"""The homework's lights (`SceneLight::sample_L`) over one packed light table.

`sample_light(lt, i, p, u1, u2) → (wi, dist, pdf, L)`, world space, as in light.cpp:

* area: a uniform point on the parallelogram, solid-angle pdf d²/(A·|cos θ_light|), radiance
  only on the side the light faces (one-sided).  Physical, unlike the starter code, whose
  `AreaLight::sample_L` takes cos θ as dot(d, direction) with d *not* normalised, so its
  pdf is d/(A·|cos θ|) and direct light falls off as 1/d (the deviation docs/design.md measured
  on the staff binary).  A is |dim_x × dim_y| (the starter code's |dim_x|·|dim_y| is the
  same for the rectangles the files contain).
* point: radiance, no 1/r² falloff, pdf 1.  directional: towards −direction, pdf 1,
  distance ∞.  hemisphere (InfiniteHemisphereLight): uniform over the world's +y
  hemisphere, pdf 1/2π, distance ∞.

Area lights are also geometry (`SceneObjects::Scene` holds the lights as objects and
`AreaLight::get_primitives` makes two triangles): `hit_area_light` intersects them, so
camera rays see them and hemisphere-sampled direct lighting finds them.

Under the `course` semantics (renderer.semantics) the table carries the starter code's
formulas instead: the sampling pdf d/(A·|cos θ|) (L_PDF_D = 1, the power of d), and rays
that hit the light see (L/A)·cos θ (L_HIT scales the radiance, L_HIT_COS says whether the
cosine applies).  The kernels read the columns; they have no semantics switch of their own.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from renderer.sampling import INV_2PI, uniform_hemisphere
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_DIRECTIONAL,
    LIGHT_HEMISPHERE,
    LIGHT_POINT,
    Lights,
)
from renderer.semantics import COURSE, PHYSICAL, check

# Columns of the packed light table.  For area lights N is the unit geometric normal
# (dim_x × dim_y, turned to agree with `direction`), UX/UY the dual basis of dim_x/dim_y
# in the light's plane (so a point q on the plane has coordinates (q−c)·UX, (q−c)·UY).
# L_PDF_D: the power of the distance in the area pdf d^p/(A·|cos θ|); L_HIT: the factor on
# the radiance a ray that hits the light sees, L_HIT_COS: 1 when that is also times cos θ.
(L_KIND, L_RAD, L_POS, L_DIR, L_DX, L_DY, L_N, L_UX, L_UY, L_AREA, L_PDF_D, L_HIT,
 L_HIT_COS) = (0, 1, 4, 7, 10, 13, 16, 19, 22, 25, 26, 27, 28)
N_COLS = 29


def light_table(lights: Lights, semantics: str = PHYSICAL) -> np.ndarray:
    """Pack the Lights table into a contiguous float64 (L, N_COLS) array, with the area
    lights' formulas of `semantics`."""
    course = check(semantics) == COURSE
    n = len(lights)
    t = np.zeros((max(n, 1), N_COLS))
    if n == 0:
        t[0, L_KIND] = -1
        return t[:0]
    t[:, L_KIND] = lights.kind
    t[:, L_RAD:L_RAD + 3] = lights.radiance
    t[:, L_POS:L_POS + 3] = lights.position
    d = np.asarray(lights.direction, np.float64)
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    t[:, L_DIR:L_DIR + 3] = np.divide(d, ln, out=np.zeros_like(d), where=ln > 0)
    t[:, L_DX:L_DX + 3] = lights.dim_x
    t[:, L_DY:L_DY + 3] = lights.dim_y
    for i in np.flatnonzero(lights.kind == LIGHT_AREA):
        dx, dy = lights.dim_x[i], lights.dim_y[i]
        c = np.cross(dx, dy)
        area = float(np.linalg.norm(c))
        if area == 0.0:
            t[i, L_KIND] = -1  # degenerate: emits nothing, never hit
            continue
        g = c / area
        if g @ t[i, L_DIR:L_DIR + 3] < 0:
            g = -g
        t[i, L_N:L_N + 3] = g
        ux = np.cross(dy, g)
        uy = np.cross(g, dx)
        t[i, L_UX:L_UX + 3] = ux / (ux @ dx)
        t[i, L_UY:L_UY + 3] = uy / (uy @ dy)
        t[i, L_AREA] = area
        # starter code: area = |dim_x|·|dim_y|, equal to |dim_x × dim_y| for its rectangles
        t[i, L_PDF_D], t[i, L_HIT], t[i, L_HIT_COS] = ((1.0, 1.0 / area, 1.0) if course
                                                       else (2.0, 1.0, 0.0))
    return t


@njit(cache=True, inline="always")
def is_delta_light(kind: int) -> bool:
    return kind in (LIGHT_POINT, LIGHT_DIRECTIONAL)


@njit(cache=True, inline="always")
def sample_light(lt, i, px, py, pz, u1, u2):
    """(wix, wiy, wiz, dist, pdf, Lr, Lg, Lb) for light i seen from p; pdf 0: no light."""
    wx, wy, wz, dist, pdf, _, er, eg, eb = sample_light_pair(lt, lt, i, px, py, pz, u1, u2)
    return wx, wy, wz, dist, pdf, er, eg, eb


@njit(cache=True)
def sample_light_pair(lt, lt1, i, px, py, pz, u1, u2):
    """`sample_light` under two tables at once: (wix, wiy, wiz, dist, pdf, pdf1, Lr, Lg,
    Lb), pdf1 the density under lt1 (the other semantics).  The semantics change an area
    light's pdf, never the sampled direction or the radiance it returns, and pdf1 is
    computed exactly as lt1's own `sample_light` computes it (bit for bit)."""
    kind = int(lt[i, L_KIND])
    if kind == LIGHT_AREA:
        sx, sy = u1 - 0.5, u2 - 0.5
        dx = lt[i, L_POS] + sx * lt[i, L_DX] + sy * lt[i, L_DY] - px
        dy = lt[i, L_POS + 1] + sx * lt[i, L_DX + 1] + sy * lt[i, L_DY + 1] - py
        dz = lt[i, L_POS + 2] + sx * lt[i, L_DX + 2] + sy * lt[i, L_DY + 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        dist = math.sqrt(d2)
        if dist == 0.0:
            return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        inv = 1.0 / dist
        wx, wy, wz = dx * inv, dy * inv, dz * inv
        cos_l = wx * lt[i, L_N] + wy * lt[i, L_N + 1] + wz * lt[i, L_N + 2]
        if cos_l >= 0.0:  # p is behind the light (or in its plane)
            return wx, wy, wz, dist, 0.0, 0.0, 0.0, 0.0, 0.0
        pdf = (d2 if lt[i, L_PDF_D] == 2.0 else dist) / (lt[i, L_AREA] * -cos_l)
        pdf1 = (d2 if lt1[i, L_PDF_D] == 2.0 else dist) / (lt1[i, L_AREA] * -cos_l)
        return (wx, wy, wz, dist, pdf, pdf1,
                lt[i, L_RAD], lt[i, L_RAD + 1], lt[i, L_RAD + 2])
    if kind == LIGHT_POINT:
        dx, dy, dz = lt[i, L_POS] - px, lt[i, L_POS + 1] - py, lt[i, L_POS + 2] - pz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist == 0.0:
            return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        inv = 1.0 / dist
        return (dx * inv, dy * inv, dz * inv, dist, 1.0, 1.0,
                lt[i, L_RAD], lt[i, L_RAD + 1], lt[i, L_RAD + 2])
    if kind == LIGHT_DIRECTIONAL:
        return (-lt[i, L_DIR], -lt[i, L_DIR + 1], -lt[i, L_DIR + 2], math.inf, 1.0, 1.0,
                lt[i, L_RAD], lt[i, L_RAD + 1], lt[i, L_RAD + 2])
    if kind == LIGHT_HEMISPHERE:
        x, y, z = uniform_hemisphere(u1, u2)
        return (x, z, -y, math.inf, INV_2PI, INV_2PI,
                lt[i, L_RAD], lt[i, L_RAD + 1], lt[i, L_RAD + 2])
    return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True)
def hit_area_light(lt, i, ox, oy, oz, dx, dy, dz, tmin, tmax) -> float:
    """Ray parameter of the hit on area light i within (tmin, tmax), or −1."""
    nx, ny, nz = lt[i, L_N], lt[i, L_N + 1], lt[i, L_N + 2]
    denom = dx * nx + dy * ny + dz * nz
    if denom == 0.0:
        return -1.0
    cx, cy, cz = lt[i, L_POS] - ox, lt[i, L_POS + 1] - oy, lt[i, L_POS + 2] - oz
    t = (cx * nx + cy * ny + cz * nz) / denom
    if not (tmin < t < tmax):
        return -1.0
    qx, qy, qz = t * dx - cx, t * dy - cy, t * dz - cz
    a = qx * lt[i, L_UX] + qy * lt[i, L_UX + 1] + qz * lt[i, L_UX + 2]
    b = qx * lt[i, L_UY] + qy * lt[i, L_UY + 1] + qz * lt[i, L_UY + 2]
    if abs(a) > 0.5 or abs(b) > 0.5:
        return -1.0
    return t


@njit(cache=True)
def area_light_pdf(lt, i, px, py, pz, wx, wy, wz) -> float:
    """Solid-angle density with which `sample_light` picks direction w from p (0 where
    w misses the light or sees its back)."""
    t = hit_area_light(lt, i, px, py, pz, wx, wy, wz, 0.0, math.inf)
    if t < 0.0:
        return 0.0
    cos_l = wx * lt[i, L_N] + wy * lt[i, L_N + 1] + wz * lt[i, L_N + 2]
    if cos_l >= 0.0:
        return 0.0
    return (t * t if lt[i, L_PDF_D] == 2.0 else t) / (lt[i, L_AREA] * -cos_l)
