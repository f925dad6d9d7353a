"""Direction samplers and the local shading frame, as scalar numba functions.

Everything here takes and returns plain floats (a 3-vector is three floats), so the
integrator's hot loop allocates nothing.  The samplers follow the homework's
`sampler.cpp`: cosine-weighted hemisphere via r = √ξ₁ (pdf cos θ/π) and uniform hemisphere
via cos θ = ξ₁ (pdf 1/2π); both sample the +z hemisphere of the local frame.
"""

from __future__ import annotations

import math

from numba import njit

INV_PI = 1.0 / math.pi
INV_2PI = 1.0 / (2.0 * math.pi)


@njit(cache=True, inline="always")
def onb(nx: float, ny: float, nz: float):
    """Tangent and bitangent (tx,ty,tz, bx,by,bz) completing unit n to a right-handed
    frame (Duff et al. 2017, branchless).  Which frame is picked does not change any
    expectation; CS184's `make_coord_space` picks another one."""
    sign = math.copysign(1.0, nz)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return (1.0 + sign * nx * nx * a, sign * b, -sign * nx,
            b, sign + ny * ny * a, -ny)


@njit(cache=True, inline="always")
def to_local(vx, vy, vz, tx, ty, tz, bx, by, bz, nx, ny, nz):
    return (vx * tx + vy * ty + vz * tz,
            vx * bx + vy * by + vz * bz,
            vx * nx + vy * ny + vz * nz)


@njit(cache=True, inline="always")
def to_world(x, y, z, tx, ty, tz, bx, by, bz, nx, ny, nz):
    return (x * tx + y * bx + z * nx,
            x * ty + y * by + z * ny,
            x * tz + y * bz + z * nz)


@njit(cache=True, inline="always")
def cosine_hemisphere(u1: float, u2: float):
    """(x, y, z, pdf) with pdf = cos θ / π (CosineWeightedHemisphereSampler3D)."""
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    z = math.sqrt(max(0.0, 1.0 - u1))
    return r * math.cos(phi), r * math.sin(phi), z, z * INV_PI


@njit(cache=True, inline="always")
def uniform_hemisphere(u1: float, u2: float):
    """(x, y, z) uniform on the +z hemisphere, pdf 1/2π (UniformHemisphereSampler3D)."""
    z = u1
    s = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * u2
    return s * math.cos(phi), s * math.sin(phi), z


@njit(cache=True, inline="always")
def luminance(r: float, g: float, b: float) -> float:
    """Rec. 709 luminance, what adaptive sampling and the error metrics use."""
    return 0.2126 * r + 0.7152 * g + 0.0722 * b
