"""The exact references of the intersection properties.

Each evaluates the same geometry in rational arithmetic (fractions.Fraction on the exact
values of the float inputs; the sphere's square root in 60-digit decimal), so its answer
is the true answer for those inputs: the oracle a float kernel is measured against, with
no tolerance of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, localcontext
from fractions import Fraction

from harness.properties.cases import Ray, cross, dot, norm, sub, to_float


def frac(v):
    """A float vector as exact rationals (every float is one)."""
    return tuple(Fraction(x) for x in v)


@dataclass(frozen=True)
class ExactTriangle:
    """The exact line–plane crossing: t, and the signed distances of the crossing point to
    the three edge lines (positive inside).  det = e1·(d × e2); parallel when it is 0."""

    det: Fraction
    t: float
    edge_dist: tuple[float, float, float]
    kappa: float  # |e1||e2||d| / |det|
    size: float  # L = |o − v0| + |e1| + |e2|
    shape: float  # |e1||e2| / |e1 × e2|

    @property
    def parallel(self) -> bool:
        return self.det == 0


def exact_triangle(v, ray: Ray) -> ExactTriangle:
    v0, v1, v2 = (frac(p) for p in v)
    o, d = frac(ray.o), frac(ray.d)
    e1, e2, tv = sub(v1, v0), sub(v2, v0), sub(o, v0)
    n = cross(e1, e2)
    det = dot(e1, cross(d, e2))
    ne1, ne2, nd, nn = norm(e1), norm(e2), norm(d), norm(n)
    size = norm(tv) + ne1 + ne2
    shape = ne1 * ne2 / nn if nn > 0 else math.inf
    if det == 0:
        return ExactTriangle(det, math.nan, (math.nan,) * 3, math.inf, size, shape)
    q = cross(tv, e1)
    b1 = dot(tv, cross(d, e2)) / det
    b2 = dot(d, q) / det
    t = dot(e2, q) / det
    b0 = 1 - b1 - b2
    heights = (nn / norm(sub(v2, v1)), nn / ne2, nn / ne1)
    dist = tuple(to_float(b) * h for b, h in zip((b0, b1, b2), heights, strict=True))
    kappa = to_float(Fraction(ne1 * ne2 * nd) / abs(det))
    return ExactTriangle(det, to_float(t), dist, kappa, size, shape)


def plane_distance(v, ray: Ray, t: float) -> float:
    """Exact distance of o + t·d (t as the float the kernel returned) from the plane."""
    v0, v1, v2 = (frac(p) for p in v)
    n = cross(sub(v1, v0), sub(v2, v0))
    p = tuple(a + Fraction(t) * b for a, b in zip(frac(ray.o), frac(ray.d), strict=True))
    return abs(to_float(dot(sub(p, v0), n) / dot(n, n))) * norm(n)


def _segment_dist2(p, a, b) -> Fraction:
    """Exact squared distance from point p to the segment ab (a point when a = b)."""
    ab, ap = sub(b, a), sub(p, a)
    den = dot(ab, ab)
    s = min(max(dot(ap, ab) / den, Fraction(0)), Fraction(1)) if den else Fraction(0)
    q = sub(ap, tuple(s * x for x in ab))
    return dot(q, q)


def triangle_distance(v, ray: Ray, t: float) -> float:
    """Exact distance from o + t·d to the closed triangle v as a point set (a segment or a
    point when it is degenerate)."""
    v0, v1, v2 = (frac(c) for c in v)
    p = tuple(a + Fraction(t) * b for a, b in zip(frac(ray.o), frac(ray.d), strict=True))
    n = cross(sub(v1, v0), sub(v2, v0))
    nn = dot(n, n)
    if nn:
        h = dot(sub(p, v0), n) / nn
        q = sub(p, tuple(h * x for x in n))
        w = [dot(cross(sub(b, q), sub(c, q)), n) for b, c in ((v1, v2), (v2, v0), (v0, v1))]
        if all(x >= 0 for x in w) or all(x <= 0 for x in w):
            return math.sqrt(to_float(h * h * nn))
    d2 = min(_segment_dist2(p, a, b) for a, b in ((v0, v1), (v1, v2), (v2, v0)))
    return math.sqrt(to_float(d2))


def barycentric_gap(v, ray: Ray, t: float, b1: float, b2: float) -> float:
    """Exact distance between v0 + b1·e1 + b2·e2 (the returned weights, which shading
    interpolates with) and o + t·d (the returned t)."""
    v0, v1, v2 = (frac(p) for p in v)
    w1, w2 = Fraction(b1), Fraction(b2)
    q = tuple(a + w1 * (b - a) + w2 * (c - a) for a, b, c in zip(v0, v1, v2, strict=True))
    p = tuple(a + Fraction(t) * b for a, b in zip(frac(ray.o), frac(ray.d), strict=True))
    return norm(sub(p, q))


@dataclass(frozen=True)
class ExactSphere:
    """The exact roots t0 ≤ t1 (empty when the line misses) and r² − h², h the distance
    from the centre to the line (> 0: the line passes through the sphere)."""

    roots: tuple[float, ...]
    r2_minus_h2: float
    scale: float  # Λ = |o| + |c| + r


def exact_sphere(c, r: float, ray: Ray) -> ExactSphere:
    f = sub(frac(ray.o), frac(c))
    d = frac(ray.d)
    a = dot(d, d)
    bh = -dot(f, d)
    disc = bh * bh - a * (dot(f, f) - Fraction(r) ** 2)
    scale = norm(ray.o) + norm(c) + r
    if disc < 0:
        return ExactSphere((), to_float(disc / a), scale)
    with localcontext() as ctx:
        ctx.prec = 60
        s = (Decimal(disc.numerator) / Decimal(disc.denominator)).sqrt()
        bd = Decimal(bh.numerator) / Decimal(bh.denominator)
        ad = Decimal(a.numerator) / Decimal(a.denominator)
        roots = (float((bd - s) / ad), float((bd + s) / ad))
    return ExactSphere(roots, to_float(disc / a), scale)


def sphere_residual(c, r: float, ray: Ray, t: float) -> float:
    """Exact |o + t·d − c| − r for the float t the kernel returned."""
    p = tuple(a + Fraction(t) * b for a, b in zip(frac(ray.o), frac(ray.d), strict=True))
    q = sub(p, frac(c))
    return to_float(dot(q, q) - Fraction(r) ** 2) / (norm(q) + r)


def expected_root(roots, tmin: float, tmax: float, tol_t: float):
    """The first root in [tmin, tmax]; "ambiguous" when a root is within tol_t of an end."""
    for t in roots:
        if abs(t - tmin) <= tol_t or abs(t - tmax) <= tol_t:
            return "ambiguous"
    inside = [t for t in roots if tmin <= t <= tmax]
    return inside[0] if inside else None
