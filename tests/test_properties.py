"""Property tests of ray–triangle, ray–sphere and the BVH (hypothesis).

Every property is a plain `check_*` function of a kernel and a generated case (one
primitive, one ray) that raises AssertionError naming the ray and the primitive as exact
float reprs; the `@given` tests run it on the renderer's kernels (hypothesis prints the
shrunk failing case), and the planted-bug tests run it on a broken copy (a sign error in
Möller–Trumbore, the textbook sphere quadratic, a BVH that stops at the first hit)
through `hypothesis.find`, which returns the shrunk, minimal failing case.  Example
counts come from the hypothesis profile (tests/hypothesis_profiles.py).

References and tolerances.  The exact reference evaluates the same geometry in rational
arithmetic (fractions.Fraction on the exact values of the float inputs; the sphere's
square root in 60-digit decimal), so its answer is the true answer for those inputs.  A
float64 kernel may differ from it only inside a band that follows the kernel's rounding
error: C_EXACT ulps (ε = 2⁻⁵³) times the problem's size and condition number.  Triangle:
distance band C·ε·κ·L from the edges, L = |o − v0| + |e1| + |e2| and κ = |e1||e2||d| /
|det|, which grows for grazing rays and slivers; t within the band over |d|.  Sphere:
tangency band |r² − h²| ≤ C·ε·Λ·r with Λ = |o| + |c| + r, the accuracy the stable
discriminant of Haines et al. keeps (the textbook b² − 4ac has C·ε·Λ² and fails for small
spheres seen from afar); t within C·ε·Λ·(1 + r/√|r² − h²|)/|d|.  Outside the bands
hit/miss must agree and t must agree within its bound.  Mitsuba (llvm_ad_rgb) intersects
in float32, so the cases sent to it have float32 inputs, unit directions and tmin = 0
(Mitsuba's rays have no tmin), sizes 1e-2…1e3 within 1e3 of the origin, and agreement is
required outside a band of C_MITSUBA float32 ulps (ε = 2⁻²⁴): within C_MITSUBA·2⁻²⁴·κ·L of
an edge of a triangle, and for spheres see `check_sphere_mitsuba`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import example, find, given, note, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from hypothesis_profiles import examples
from numba import njit

from renderer.accel import _traverse, _tri4, any_hit, build_accel, closest_hit
from renderer.intersect import ray_sphere, ray_triangle, sphere_rows, triangle_rows
from renderer.scene import CameraSpec, empty_materials, make_lights, make_scene

EPS64 = 2.0 ** -53
EPS32 = 2.0 ** -24
# Slack of the error bands, in units of the bounds below.  Calibrated on random cases
# (2000 per exact property, 3000 per Mitsuba one): the renderer's kernels needed at most
# 1.1 (triangles) and 1.7 (spheres) against the exact reference, Mitsuba at most 2.6
# (triangles) and 0.6 (spheres); the constants leave a margin of about 10.
C_EXACT = 16
C_MITSUBA = 32
FINITE = {"allow_nan": False, "allow_infinity": False}
SHRINK_CALLS = 400  # evaluations a planted-bug search may spend shrinking its find


@dataclass(frozen=True)
class Ray:
    o: tuple[float, float, float]
    d: tuple[float, float, float]
    tmin: float
    tmax: float

    def __repr__(self) -> str:
        return f"Ray(o={self.o!r}, d={self.d!r}, tmin={self.tmin!r}, tmax={self.tmax!r})"


@dataclass(frozen=True)
class TriangleCase:
    v: tuple[tuple[float, float, float], ...]  # the three corners
    ray: Ray

    def __repr__(self) -> str:
        return f"TriangleCase(v={self.v!r}, ray={self.ray!r})"


@dataclass(frozen=True)
class SphereCase:
    c: tuple[float, float, float]
    r: float
    ray: Ray

    def __repr__(self) -> str:
        return f"SphereCase(c={self.c!r}, r={self.r!r}, ray={self.ray!r})"


# --------------------------------------------------------------------------- helpers

def _f32(x: float) -> float:
    return float(np.float32(x))


def _norm(v) -> float:
    return math.hypot(*(_float(x) for x in v))


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b, strict=True))


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b, strict=True))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _frac(v):
    return tuple(Fraction(x) for x in v)


def _float(x: Fraction) -> float:
    """A rational as the nearest float, ±inf beyond the float range."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


# ------------------------------------------------------------------------ strategies
# Ray parameters are drawn by plain functions inside the composites (not by strategies
# built per primitive): hypothesis would otherwise describe every new strategy's lambdas
# by reading their source, which costs more than the property itself.

def _unit_vector(v) -> tuple[float, float, float]:
    n = _norm(v)
    return (1.0, 0.0, 0.0) if n < 1e-3 else tuple(x / n for x in v)


unit = st.tuples(*[st.floats(-1, 1, **FINITE)] * 3).map(_unit_vector)
unit_interval = st.floats(0, 1)
TANGENT_OFFSET = st.floats(-12, -1)  # log10 of 1 − ρ or ρ − 1 near the silhouette
CHOICE = {n: st.integers(0, n - 1) for n in range(2, 6)}
TMIN = st.one_of(st.just(0.0), st.floats(0, 2))
TMAX = st.one_of(st.just(math.inf), st.floats(0, 3))
LOG_SCALE = {True: st.floats(-2, 3), False: st.floats(-4, 4)}
LOG_WIDTH = st.floats(2, 8)
# Mitsuba cases keep origins near (float32 bands grow with the distance) and most
# triangles well shaped (a sliver's band covers it), or few would be compared at all
LOG_DIST = {False: st.floats(-3, 3), True: st.floats(-1, 1.5)}
SHAPES = {False: ("generic", "sliver", "degenerate"),
          True: ("generic", "generic", "generic", "sliver", "degenerate")}
# barycentric aim: anywhere in −0.5…1.5 (hypothesis favours the ends and 0, 1: edges), or
# for Mitsuba, clearly inside (0.05…0.45 each) or clearly outside
AIM = {False: st.floats(-0.5, 1.5),
       True: st.one_of(st.floats(0.05, 0.45), st.floats(-0.5, -0.05), st.floats(1.05, 1.5))}
D_SCALES = (1.0, 1e-3, 1e3)
LOG_FAR = {False: st.floats(0.01, 6), True: st.floats(0.01, 2)}
INSIDE = st.floats(0, 0.999)
RHO = st.floats(0, 2)
COORD = {True: st.one_of(st.just(0.0), st.floats(-1e3, 1e3, **FINITE)),
         False: st.one_of(st.just(0.0), st.floats(-1e5, 1e5, **FINITE))}


def _pick(draw, options):
    return options[draw(CHOICE[len(options)])]


def _ray_range(draw, t_ref: float) -> tuple[float, float]:
    """(tmin, tmax): 0 or a fraction of t_ref, ∞ or a multiple of it."""
    tmin = draw(TMIN) * t_ref
    tmax = draw(TMAX) * t_ref
    return tmin, (math.inf if math.isnan(tmax) else tmax)


EDGE_LENGTH = st.floats(0.2, 2.0)
CORNER_ANGLE = st.floats(0.2, math.pi - 0.2)


def _frame(draw) -> tuple[tuple, tuple]:
    """Two orthonormal directions (a fallback keeps them so when the draws are parallel)."""
    w1 = draw(unit)
    w2 = _cross(w1, draw(unit))
    if _norm(w2) < 1e-3:
        w2 = _cross(w1, (0.0, 0.0, 1.0) if abs(w1[2]) < 0.9 else (1.0, 0.0, 0.0))
    return w1, _unit_vector(w2)


@st.composite
def triangle_cases(draw, *, mitsuba: bool = False):
    """A triangle, 1e-4…1e4 in size and up to 1e5 from the origin, and a ray aimed in or
    around it (within 80° of its normal, or from anywhere), at an edge or a vertex, or
    parallel to its plane.  Shapes: generic
    (edges 0.2…2 × size at a corner angle of 0.2…π − 0.2, so never degenerate), sliver
    (10⁻²…10⁻⁸ as wide as long) and degenerate (collinear or coincident corners).
    mitsuba: float32 inputs, unit directions, tmin = 0."""
    scale = 10.0 ** draw(LOG_SCALE[mitsuba])
    center = tuple(draw(COORD[mitsuba]) for _ in range(3))
    u0 = draw(unit)
    w1, w2 = _frame(draw)
    length = draw(EDGE_LENGTH)
    shape = _pick(draw, SHAPES[mitsuba])
    if shape == "generic":
        other, angle = draw(EDGE_LENGTH), draw(CORNER_ANGLE)
        far = tuple(other * (math.cos(angle) * a + math.sin(angle) * b)
                    for a, b in zip(w1, w2, strict=True))
    else:
        s = draw(unit_interval)
        width = 0.0 if shape == "degenerate" else 10.0 ** -draw(LOG_WIDTH)
        far = tuple(s * length * a + width * b for a, b in zip(w1, w2, strict=True))
    corners = (u0, tuple(a + length * b for a, b in zip(u0, w1, strict=True)),
               tuple(a + b for a, b in zip(u0, far, strict=True)))
    v = [tuple(c + scale * x for c, x in zip(center, u, strict=True)) for u in corners]
    if mitsuba or shape == "degenerate":
        v = [tuple(_f32(x) for x in p) for p in v]
    size = max(_norm(_sub(v[1], v[0])), _norm(_sub(v[2], v[0])), scale * 1e-3)
    return TriangleCase(tuple(v), _triangle_ray(draw, v, size, mitsuba))


RAY_KINDS = {False: ("facing", "aimed", "edge", "vertex", "parallel"),
             # Mitsuba is not compared within its band of an edge or of grazing: mostly
             # rays through the inside, within 80° of the normal
             True: ("facing", "facing", "facing", "aimed", "parallel")}
TILT = st.floats(0.0, 1.4)  # radians from the normal
AZIMUTH = st.floats(0.0, 2 * math.pi)


def _facing_direction(draw, v) -> tuple[float, float, float]:
    """A unit direction within TILT of either side's normal (any direction for a
    triangle without one)."""
    e1, e2 = _sub(v[1], v[0]), _sub(v[2], v[0])
    n = _cross(e1, e2)
    if _norm(n) == 0.0 or _norm(e1) == 0.0:
        return draw(unit)
    n, a = _unit_vector(n), _unit_vector(e1)
    b = _cross(n, a)
    tilt, phi = draw(TILT), draw(AZIMUTH)
    side = 1.0 if draw(CHOICE[2]) else -1.0
    return _unit_vector(tuple(side * math.cos(tilt) * x + math.sin(tilt) * (
        math.cos(phi) * y + math.sin(phi) * z) for x, y, z in zip(n, a, b, strict=True)))


def _triangle_ray(draw, v, size: float, mitsuba: bool) -> Ray:
    kind = _pick(draw, RAY_KINDS[mitsuba])
    if kind in ("facing", "aimed"):
        a1, a2 = draw(AIM[mitsuba]), draw(AIM[mitsuba])
    elif kind == "edge":
        s = draw(unit_interval)
        a1, a2 = _pick(draw, ((s, 0.0), (0.0, s), (s, 1.0 - s)))
    else:
        a1, a2 = _pick(draw, ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))
    q = tuple(p0 + a1 * (p1 - p0) + a2 * (p2 - p0) for p0, p1, p2 in zip(*v, strict=True))
    dist = size * 10.0 ** draw(LOG_DIST[mitsuba])
    if kind == "parallel":  # along an edge: exactly in the plane for float32 corners
        i, j = _pick(draw, ((0, 1), (0, 2), (1, 2)))
        d = _sub(v[j], v[i])
        if _norm(d) == 0.0:
            d = draw(unit)
        w = _unit_vector(d) if draw(CHOICE[2]) else draw(unit)  # in the plane or not
    else:
        w = _facing_direction(draw, v) if kind == "facing" else draw(unit)
        dscale = 1.0 if mitsuba else _pick(draw, D_SCALES)
        d = tuple(x * dscale for x in w)
    o = tuple(a - dist * b for a, b in zip(q, w, strict=True))
    if mitsuba:
        o = tuple(_f32(x) for x in o)
        d = tuple(_f32(x) for x in _unit_vector(d))
    tmin, tmax = _ray_range(draw, dist / max(_norm(d), 1e-300))
    return Ray(o, d, 0.0 if mitsuba else tmin, tmax)


@st.composite
def sphere_cases(draw, *, mitsuba: bool = False):
    """A sphere of radius 1e-4…1e4 (up to 1e5 from the origin) and a ray from inside, from
    its surface or from afar (up to 10⁶ radii), aimed through it, at its silhouette
    (tangent or within 10⁻¹²…10⁻¹ of it) or past it.  mitsuba: float32, unit d, tmin 0."""
    r = 10.0 ** draw(LOG_SCALE[mitsuba])
    if draw(CHOICE[2]) == 0:
        c = tuple(draw(COORD[mitsuba]) for _ in range(3))
    else:  # far from the origin
        c = tuple(x * (1e3 if mitsuba else 1e5) for x in draw(unit))
    if mitsuba:
        r, c = _f32(r), tuple(_f32(x) for x in c)
    return SphereCase(c, r, _sphere_ray(draw, c, r, mitsuba))


def _sphere_ray(draw, c, r: float, mitsuba: bool) -> Ray:
    w = draw(unit)
    where = _pick(draw, ("outside", "inside", "surface"))
    if where == "outside":
        dist = r * 10.0 ** draw(LOG_FAR[mitsuba])
    elif where == "inside":
        dist = r * draw(INSIDE)
    else:
        dist = r
    o = tuple(a + dist * b for a, b in zip(c, w, strict=True))
    # aim at c + r·ρ·v, v ⊥ w: ρ < 1 through the sphere, 1 tangent, > 1 past it
    v = _cross(w, draw(unit))
    if _norm(v) < 1e-6:
        v = _cross(w, (1.0, 0.0, 0.0) if abs(w[0]) < 0.9 else (0.0, 1.0, 0.0))
    v = _unit_vector(v)
    how = _pick(draw, ("any", "tangent", "just outside", "just inside"))
    if how == "any":
        rho = draw(RHO)
    elif how == "tangent":
        rho = 1.0
    else:
        rho = 1.0 + (1 if how == "just outside" else -1) * 10.0 ** draw(TANGENT_OFFSET)
    aim = tuple(a + r * rho * b for a, b in zip(c, v, strict=True))
    d = _sub(aim, o)
    if _norm(d) == 0.0:
        d = draw(unit)
    dscale = 1.0 if mitsuba else _pick(draw, D_SCALES)
    d = tuple(x * dscale for x in _unit_vector(d))
    if mitsuba:
        o = tuple(_f32(x) for x in o)
        d = tuple(_f32(x) for x in d)
    tmin, tmax = _ray_range(draw, max(dist, r) / max(_norm(d), 1e-300))
    return Ray(o, d, 0.0 if mitsuba else tmin, tmax)


# --------------------------------------------------------------- exact references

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
    v0, v1, v2 = (_frac(p) for p in v)
    o, d = _frac(ray.o), _frac(ray.d)
    e1, e2, tv = _sub(v1, v0), _sub(v2, v0), _sub(o, v0)
    n = _cross(e1, e2)
    det = _dot(e1, _cross(d, e2))
    ne1, ne2, nd, nn = _norm(e1), _norm(e2), _norm(d), _norm(n)
    size = _norm(tv) + ne1 + ne2
    shape = ne1 * ne2 / nn if nn > 0 else math.inf
    if det == 0:
        return ExactTriangle(det, math.nan, (math.nan,) * 3, math.inf, size, shape)
    q = _cross(tv, e1)
    b1 = _dot(tv, _cross(d, e2)) / det
    b2 = _dot(d, q) / det
    t = _dot(e2, q) / det
    b0 = 1 - b1 - b2
    heights = (nn / _norm(_sub(v2, v1)), nn / ne2, nn / ne1)
    dist = tuple(_float(b) * h for b, h in zip((b0, b1, b2), heights, strict=True))
    kappa = _float(Fraction(ne1 * ne2 * nd) / abs(det))
    return ExactTriangle(det, _float(t), dist, kappa, size, shape)


def plane_distance(v, ray: Ray, t: float) -> float:
    """Exact distance of o + t·d (t as the float the kernel returned) from the plane."""
    v0, v1, v2 = (_frac(p) for p in v)
    n = _cross(_sub(v1, v0), _sub(v2, v0))
    p = tuple(a + Fraction(t) * b for a, b in zip(_frac(ray.o), _frac(ray.d), strict=True))
    return abs(_float(_dot(_sub(p, v0), n) / _dot(n, n))) * _norm(n)


def _segment_dist2(p, a, b) -> Fraction:
    """Exact squared distance from point p to the segment ab (a point when a = b)."""
    ab, ap = _sub(b, a), _sub(p, a)
    den = _dot(ab, ab)
    s = min(max(_dot(ap, ab) / den, Fraction(0)), Fraction(1)) if den else Fraction(0)
    q = _sub(ap, tuple(s * x for x in ab))
    return _dot(q, q)


def triangle_distance(v, ray: Ray, t: float) -> float:
    """Exact distance from o + t·d to the closed triangle v as a point set (a segment or a
    point when it is degenerate)."""
    v0, v1, v2 = (_frac(c) for c in v)
    p = tuple(a + Fraction(t) * b for a, b in zip(_frac(ray.o), _frac(ray.d), strict=True))
    n = _cross(_sub(v1, v0), _sub(v2, v0))
    nn = _dot(n, n)
    if nn:
        h = _dot(_sub(p, v0), n) / nn
        q = _sub(p, tuple(h * x for x in n))
        w = [_dot(_cross(_sub(b, q), _sub(c, q)), n) for b, c in ((v1, v2), (v2, v0), (v0, v1))]
        if all(x >= 0 for x in w) or all(x <= 0 for x in w):
            return math.sqrt(_float(h * h * nn))
    d2 = min(_segment_dist2(p, a, b) for a, b in ((v0, v1), (v1, v2), (v2, v0)))
    return math.sqrt(_float(d2))


def barycentric_gap(v, ray: Ray, t: float, b1: float, b2: float) -> float:
    """Exact distance between v0 + b1·e1 + b2·e2 (the returned weights, which shading
    interpolates with) and o + t·d (the returned t)."""
    v0, v1, v2 = (_frac(p) for p in v)
    w1, w2 = Fraction(b1), Fraction(b2)
    q = tuple(a + w1 * (b - a) + w2 * (c - a) for a, b, c in zip(v0, v1, v2, strict=True))
    p = tuple(a + Fraction(t) * b for a, b in zip(_frac(ray.o), _frac(ray.d), strict=True))
    return _norm(_sub(p, q))


@dataclass(frozen=True)
class ExactSphere:
    """The exact roots t0 ≤ t1 (empty when the line misses) and r² − h², h the distance
    from the centre to the line (> 0: the line passes through the sphere)."""

    roots: tuple[float, ...]
    r2_minus_h2: float
    scale: float  # Λ = |o| + |c| + r


def exact_sphere(c, r: float, ray: Ray) -> ExactSphere:
    f = _sub(_frac(ray.o), _frac(c))
    d = _frac(ray.d)
    a = _dot(d, d)
    bh = -_dot(f, d)
    disc = bh * bh - a * (_dot(f, f) - Fraction(r) ** 2)
    scale = _norm(ray.o) + _norm(c) + r
    if disc < 0:
        return ExactSphere((), _float(disc / a), scale)
    with localcontext() as ctx:
        ctx.prec = 60
        s = (Decimal(disc.numerator) / Decimal(disc.denominator)).sqrt()
        bd = Decimal(bh.numerator) / Decimal(bh.denominator)
        ad = Decimal(a.numerator) / Decimal(a.denominator)
        roots = (float((bd - s) / ad), float((bd + s) / ad))
    return ExactSphere(roots, _float(disc / a), scale)


def sphere_residual(c, r: float, ray: Ray, t: float) -> float:
    """Exact |o + t·d − c| − r for the float t the kernel returned."""
    p = tuple(a + Fraction(t) * b for a, b in zip(_frac(ray.o), _frac(ray.d), strict=True))
    q = _sub(p, _frac(c))
    return _float(_dot(q, q) - Fraction(r) ** 2) / (_norm(q) + r)


def expected_root(roots, tmin: float, tmax: float, tol_t: float):
    """The first root in [tmin, tmax]; "ambiguous" when a root is within tol_t of an end."""
    for t in roots:
        if abs(t - tmin) <= tol_t or abs(t - tmax) <= tol_t:
            return "ambiguous"
    inside = [t for t in roots if tmin <= t <= tmax]
    return inside[0] if inside else None


# ------------------------------------------------------------------------- checks

def _call_triangle(kernel, v, ray: Ray, tmin: float | None = None):
    rows = triangle_rows(np.asarray(v, np.float64)[None])
    hit, t, b1, b2 = kernel(rows, 0, *ray.o, *ray.d, ray.tmin if tmin is None else tmin,
                            ray.tmax)
    return bool(hit), float(t), float(b1), float(b2)


def check_triangle(kernel, case: TriangleCase) -> None:
    """Against the exact reference: a hit has a finite t in [tmin, tmax], lies on the plane
    and inside the triangle within the error band, and its barycentric weights locate the
    same point; outside the band hit/miss and t agree.  For rays parallel to the plane and
    for degenerate triangles (det = 0 exactly) a hit must have a finite t and lie on the
    triangle (within C·ε·(L + |t·d|) of it as a point set)."""
    ray = case.ray
    hit, t, b1, b2 = _call_triangle(kernel, case.v, ray)
    ex = exact_triangle(case.v, ray)
    tol_d = C_EXACT * EPS64 * ex.kappa * ex.size
    tol_t = tol_d / _norm(ray.d)
    what = (f"{case!r}: kernel (hit, t, b1, b2) = {(hit, t, b1, b2)!r}; exact t = {ex.t!r}, "
            f"edge distances {ex.edge_dist!r}, band {tol_d:.3g}")
    if hit:
        assert math.isfinite(t) and ray.tmin <= t <= ray.tmax, f"t out of range: {what}"
    if ex.parallel:  # parallel or degenerate: a hit may only be a point of the triangle
        if hit:
            dist = triangle_distance(case.v, ray, t)
            tol = C_EXACT * EPS64 * (ex.size + abs(t) * _norm(ray.d))
            assert dist <= tol, f"hit {dist:.3g} away from the triangle: {what}"
        return
    if hit:
        pd = plane_distance(case.v, ray, t)
        assert pd <= C_EXACT * EPS64 * ex.size * ex.shape, f"hit {pd:.3g} off the plane: {what}"
        assert min(ex.edge_dist) >= -tol_d, f"hit outside the triangle: {what}"
        gap = barycentric_gap(case.v, ray, t, b1, b2)
        assert gap <= tol_d, f"barycentrics {gap:.3g} away from the hit point: {what}"
    inside = min(ex.edge_dist) > tol_d
    outside = min(ex.edge_dist) < -tol_d
    in_range = ray.tmin + tol_t < ex.t < ray.tmax - tol_t
    out_of_range = ex.t < ray.tmin - tol_t or ex.t > ray.tmax + tol_t
    if inside and in_range:
        assert hit, f"missed a hit: {what}"
        assert abs(t - ex.t) <= tol_t, f"t off by {abs(t - ex.t):.3g} > {tol_t:.3g}: {what}"
    if outside or out_of_range:
        assert not hit, f"reported a hit that is not there: {what}"


def _call_sphere(kernel, c, r, ray: Ray, tmin: float | None = None):
    rows = sphere_rows(np.asarray(c, np.float64)[None], np.asarray([r], np.float64))
    hit, t = kernel(rows, 0, *ray.o, *ray.d, ray.tmin if tmin is None else tmin, ray.tmax)
    return bool(hit), float(t)


def check_sphere(kernel, case: SphereCase) -> None:
    """Against the exact reference: a hit has a finite t in [tmin, tmax] and lies on the
    sphere within C·ε·(Λ + |t·d|); outside the tangency band C·ε·Λ·r (and away from the
    ends of [tmin, tmax]) hit/miss agree and t agrees within its error bound."""
    ray, r = case.ray, case.r
    hit, t = _call_sphere(kernel, case.c, r, ray)
    ex = exact_sphere(case.c, r, ray)
    band = C_EXACT * EPS64 * ex.scale * r
    nd = _norm(ray.d)
    tol_t = C_EXACT * EPS64 * ex.scale * (1 + r / math.sqrt(max(abs(ex.r2_minus_h2), band))) / nd
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}; exact roots {ex.roots!r}, "
            f"r²−h² = {ex.r2_minus_h2!r}, band {band:.3g}")
    if hit:
        assert math.isfinite(t) and ray.tmin <= t <= ray.tmax, f"t out of range: {what}"
        res = sphere_residual(case.c, r, ray, t)
        tol_res = C_EXACT * EPS64 * (ex.scale + abs(t) * nd)
        assert abs(res) <= tol_res, f"hit {res:.3g} off the surface: {what}"
    if abs(ex.r2_minus_h2) <= band:
        return
    want = expected_root(ex.roots, ray.tmin, ray.tmax, tol_t)
    if want is None:
        assert not hit, f"reported a hit that is not there: {what}"
    elif want != "ambiguous":
        assert hit, f"missed a hit: {what}"
        assert abs(t - want) <= tol_t, f"t off by {abs(t - want):.3g} > {tol_t:.3g}: {what}"


# --------------------------------------------------------------------- Mitsuba side

def _mitsuba():
    from harness.mitsuba import import_mitsuba

    return import_mitsuba()


def _drjit():
    _mitsuba()
    import drjit

    return drjit


def mitsuba_intersect(shape, ray: Ray) -> tuple[bool, float]:
    """Mitsuba's scene.ray_intersect of the ray (maxt = tmax) with one shape: (valid, t)."""
    mi, dr = _mitsuba(), _drjit()
    scene = mi.load_dict({"type": "scene", "shape": shape})
    o, d = (float(x) for x in np.float32(ray.o)), (float(x) for x in np.float32(ray.d))
    mray = mi.Ray3f(mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d)), float(np.float32(ray.tmax)))
    si = scene.ray_intersect(mray)
    valid, t = si.is_valid(), si.t
    dr.eval(valid, t)  # one kernel launch for both
    return bool(np.asarray(valid).reshape(-1)[0]), float(np.asarray(t).reshape(-1)[0])


def mitsuba_triangle(v):
    """A one-triangle mi.Mesh with the corners v (float32)."""
    mi = _mitsuba()
    mesh = mi.Mesh("triangle", 3, 1)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.asarray(v, np.float32).ravel())
    params["faces"] = mi.UInt32([0, 1, 2])
    params.update()
    return mesh


def check_triangle_mitsuba(kernel, case: TriangleCase) -> None:
    """Hit/miss and t agree with Mitsuba's ray_intersect except within C_MITSUBA float32
    ulps (scaled by κ·L) of an edge, of t = 0 or of tmax; parallel rays are not compared."""
    ray = case.ray
    ex = exact_triangle(case.v, ray)
    if ex.parallel:
        return
    mv, mt = mitsuba_intersect(mitsuba_triangle(case.v), ray)
    hit, t, _, _ = _call_triangle(kernel, case.v, ray)
    band = C_MITSUBA * EPS32 * ex.kappa * ex.size
    tol_t = band / _norm(ray.d)
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}, Mitsuba {(mv, mt)!r}; exact t = "
            f"{ex.t!r}, edge distances {ex.edge_dist!r}, band {band:.3g}")
    if (min(abs(x) for x in ex.edge_dist) <= band or abs(ex.t) <= tol_t
            or abs(ex.t - ray.tmax) <= tol_t):
        return
    assert hit == mv, f"hit/miss disagree with Mitsuba: {what}"
    if hit:
        assert abs(t - mt) <= tol_t, f"t differs from Mitsuba's by {abs(t - mt):.3g}: {what}"


def check_sphere_mitsuba(kernel, case: SphereCase) -> None:
    """Hit/miss and t agree with Mitsuba's sphere shape except where float32 cannot decide.
    Mitsuba solves b² − 4ac for f = o − c in float32 and its t carries the rounding of
    world coordinates (measured: an error of about one float32 ulp of |c|), so r² − h² is
    known to about 2⁻²⁴·(|f|² + r² + Λ·(|f| + r)) and t to 2⁻²⁴·Λ plus the square-root
    amplification near tangency; within C_MITSUBA times that band, or with a root that
    close to 0 or tmax, the two are not compared."""
    ray, r = case.ray, case.r
    mv, mt = mitsuba_intersect({"type": "sphere", "center": list(case.c), "radius": r}, ray)
    hit, t = _call_sphere(kernel, case.c, r, ray)
    ex = exact_sphere(case.c, r, ray)
    f = _norm(_sub(ray.o, case.c))
    spread = f * f + r * r + ex.scale * (f + r)
    band = C_MITSUBA * EPS32 * spread
    tol_t = C_MITSUBA * EPS32 * (ex.scale + spread / math.sqrt(
        max(abs(ex.r2_minus_h2), band))) / _norm(ray.d)
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}, Mitsuba {(mv, mt)!r}; exact roots "
            f"{ex.roots!r}, r²−h² = {ex.r2_minus_h2!r}, band {band:.3g}")
    if abs(ex.r2_minus_h2) <= band or expected_root(ex.roots, 0.0, ray.tmax,
                                                    tol_t) == "ambiguous":
        return
    assert hit == mv, f"hit/miss disagree with Mitsuba: {what}"
    if hit:
        assert abs(t - mt) <= tol_t, f"t differs from Mitsuba's by {abs(t - mt):.3g}: {what}"


# -------------------------------------------------------------------------- the BVH

@dataclass(frozen=True)
class Soup:
    tris: np.ndarray  # (T,3,3)
    centers: np.ndarray  # (S,3)
    radii: np.ndarray  # (S,)
    origins: np.ndarray  # (N,3)
    dirs: np.ndarray  # (N,3)
    leaf: int
    tmax: float

    def __repr__(self) -> str:
        return (f"Soup(tris={self.tris.tolist()!r}, centers={self.centers.tolist()!r}, "
                f"radii={self.radii.tolist()!r}, origins={self.origins.tolist()!r}, "
                f"dirs={self.dirs.tolist()!r}, leaf={self.leaf}, tmax={self.tmax!r})")


KINDS = ("random", "duplicate", "zero_area", "thin", "axis")


@st.composite
def soups(draw):
    """Triangle soups with duplicates, zero-area triangles, long thin ones and flat
    axis-aligned ones, or (mode "same_centroid") every box centred on the origin; up to 3
    spheres; rays aimed at points on the primitives from random origins.  Corners are
    multiples of 1/4 so that many hits tie exactly."""
    n = draw(st.integers(1, 40))
    grid = draw(hnp.arrays(np.int8, (n, 4, 3), elements=st.integers(-8, 8))) / 4.0
    kinds = draw(hnp.arrays(np.int8, n, elements=st.integers(0, len(KINDS) - 1)))
    picks = draw(hnp.arrays(np.int8, n, elements=st.integers(0, 127)))
    tv = grid[:, :3].copy()
    if draw(CHOICE[2]):  # same_centroid: corners a, −a, b with |b| ≤ |a|
        a = grid[:, 0]
        tv = np.stack([a, -a, np.clip(grid[:, 1], -np.abs(a), np.abs(a))], axis=1)
    else:
        for i, kind in enumerate(KINDS[k] for k in kinds):
            p, q, extra = grid[i, 0], grid[i, 1], grid[i, 3]
            if kind == "duplicate" and i > 0:
                tv[i] = tv[picks[i] % i]
            elif kind == "zero_area":
                tv[i, 2] = (p, q, 0.5 * (p + q))[picks[i] % 3]
            elif kind == "thin":
                tv[i] = np.array([p, q, p + 1e-3 * extra]) * 50
            elif kind == "axis":  # flat in one axis, like a Cornell box wall
                tv[i, :, picks[i] % 3] = extra[0]
    n_sph = min(draw(st.integers(0, 3)), n)
    centers = grid[:n_sph, 3] * 2
    radii = np.array([0.25, 0.5, 1.0])[picks[:n_sph] % 3]
    m = draw(st.integers(1, 12))
    prim = draw(hnp.arrays(np.int16, m, elements=st.integers(0, n + n_sph - 1)))
    weights = np.array([(1, 0, 0), (0.2, 0.3, 0.5), (0.5, 0.5, 0)])
    w = weights[draw(hnp.arrays(np.int8, m, elements=st.integers(0, 2)))]
    u = draw(hnp.arrays(np.float64, (m, 3), elements=st.floats(-1, 1)))
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-3)
    dist = draw(hnp.arrays(np.float64, (m, 1), elements=st.floats(0.5, 20)))
    target = np.einsum("mk,mkj->mj", w, tv[np.minimum(prim, n - 1)])
    is_sph = prim >= n
    if is_sph.any():
        k = prim[is_sph] - n
        target[is_sph] = centers[k] + 0.9 * radii[k, None] * u[is_sph]
    origins = target + (u + np.array([0.0, 0.0, 1e-3])) * dist
    d = target - origins
    dirs = d / np.linalg.norm(d, axis=1, keepdims=True)
    tmax = (math.inf, 5.0)[draw(CHOICE[2])]
    return Soup(tv, centers, radii, origins, dirs, draw(st.integers(1, 8)), tmax)


def soup_scene(soup: Soup):
    camera = CameraSpec(np.array([0.0, 0.0, -1.0]), 50.0, 40.0, 1e-3, 1e3)
    return make_scene(tri_vertices=soup.tris, sphere_center=soup.centers,
                      sphere_radius=soup.radii, materials=empty_materials(),
                      lights=make_lights([]), camera=camera)


@njit(cache=True)
def brute_force(tri, sph, origins, dirs, tmin, tmax):
    """Closest hit by testing every primitive in id order: (t, prim); ties keep the
    smaller id, as the BVH promises."""
    n = origins.shape[0]
    t_out = np.full(n, np.inf)
    p_out = np.full(n, -1, np.int32)
    n_tri = tri.shape[0]
    for i in range(n):
        o, d = origins[i], dirs[i]
        best, prim = tmax, -1
        for k in range(n_tri):
            h, t, _, _ = ray_triangle(tri, k, o[0], o[1], o[2], d[0], d[1], d[2], tmin, best)
            if h and (prim < 0 or t < best):
                best, prim = t, k
        for k in range(sph.shape[0]):
            h, t = ray_sphere(sph, k, o[0], o[1], o[2], d[0], d[1], d[2], tmin, best)
            if h and (prim < 0 or t < best):
                best, prim = t, n_tri + k
        if prim >= 0:
            t_out[i], p_out[i] = best, prim
    return t_out, p_out


@njit(cache=True)
def _closest_rays(acc, origins, dirs, tmin, tmax):
    """closest_hit and any_hit for each ray, serially (tiny batches: no thread start-up)."""
    n = origins.shape[0]
    t_out = np.empty(n)
    p_out = np.empty(n, np.int32)
    any_out = np.empty(n, np.bool_)
    for i in range(n):
        o, d = origins[i], dirs[i]
        t, p, _, _ = closest_hit(acc, o[0], o[1], o[2], d[0], d[1], d[2], tmin, tmax)
        t_out[i], p_out[i] = t, p
        any_out[i] = any_hit(acc, o[0], o[1], o[2], d[0], d[1], d[2], tmin, tmax)
    return t_out, p_out, any_out


def bvh_closest(soup: Soup, method: str):
    """(t, prim, any_hit) of the renderer's BVH for the soup's rays."""
    acc = build_accel(soup_scene(soup), method, soup.leaf)
    return _closest_rays(acc, soup.origins, soup.dirs, 0.0, soup.tmax)


def _prim_t(soup: Soup, prim: int, i: int) -> float:
    """t at which ray i hits primitive prim on its own (inf on a miss)."""
    o, d = soup.origins[i], soup.dirs[i]
    n_tri = len(soup.tris)
    if prim < n_tri:
        h, t, _, _ = ray_triangle(triangle_rows(soup.tris[prim:prim + 1]), 0, *o, *d, 0.0,
                                  soup.tmax)
    else:
        k = prim - n_tri
        h, t = ray_sphere(sphere_rows(soup.centers[k:k + 1], soup.radii[k:k + 1]), 0, *o, *d,
                          0.0, soup.tmax)
    return t if h else math.inf


def _t_tolerance(soup: Soup, prim: int, i: int) -> float:
    """The error bound of the t at which ray i hits primitive prim (check_triangle's or
    check_sphere's, from the exact reference)."""
    ray = Ray(tuple(soup.origins[i]), tuple(soup.dirs[i]), 0.0, soup.tmax)
    n_tri = len(soup.tris)
    if prim < n_tri:
        ex = exact_triangle(tuple(map(tuple, soup.tris[prim])), ray)
        return C_EXACT * EPS64 * ex.kappa * ex.size / _norm(ray.d)
    c, r = tuple(soup.centers[prim - n_tri]), float(soup.radii[prim - n_tri])
    ex = exact_sphere(c, r, ray)
    band = C_EXACT * EPS64 * ex.scale * r
    return C_EXACT * EPS64 * ex.scale * (1 + r / math.sqrt(max(abs(ex.r2_minus_h2), band)))


def check_bvh(closest, soup: Soup, *, exact: bool = False) -> None:
    """For both split rules: the BVH hits what brute force hits, its any-hit (shadow)
    answer agrees, its primitive is hit at exactly the t it returns, and no primitive is
    nearer: its t is brute force's, or farther only within the error bound of brute
    force's own t (a box test that rounds past a primitive's t cannot be told from that
    primitive's rounding).  exact: bit-identical t and the same primitive, ties to the
    smaller id, as renderer.accel promises."""
    want_t, want_p = brute_force(triangle_rows(soup.tris),
                                 sphere_rows(soup.centers, soup.radii), soup.origins,
                                 soup.dirs, 0.0, soup.tmax)
    for method in ("sah", "homework"):
        t, p, hit = closest(soup, method)
        bad = (hit != (want_p >= 0)) | ((p >= 0) != (want_p >= 0)) | (t < want_t)
        for i in np.flatnonzero(~bad & (p >= 0) & ((p != want_p) | (t != want_t))):
            bad[i] = exact or _prim_t(soup, int(p[i]), int(i)) != t[i] or \
                t[i] - want_t[i] > _t_tolerance(soup, int(want_p[i]), int(i))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise AssertionError(
                f"{method} BVH: ray o={soup.origins[i].tolist()!r} d={soup.dirs[i].tolist()!r} "
                f"hits prim {int(p[i])} at t={float(t[i])!r} (any_hit {bool(hit[i])}), brute "
                f"force prim {int(want_p[i])} at t={float(want_t[i])!r}; {soup!r}")


# ------------------------------------------------------------------ the properties

# Failures hypothesis found, kept so every run replays them:
# a sliver whose 1/det overflows: Möller–Trumbore's NaN barycentrics pass its range tests
SUBNORMAL_SLIVER = TriangleCase(((0.0, 1.0, 0.0), (5e-324, 1.0, 0.0), (1.0, 0.0, 0.0)),
                                Ray((0.0, 1.0, -1.4142135623730951), (0.0, 0.0, 1.0), 0.0,
                                    math.inf))
# SAH cost divided by the half-area of a node box that is a line segment
SEGMENT_BOX_SOUP = Soup(np.array([[[0.0, 0.25, 0.25], [0.25, 0.25, 0.25], [0.25, 0.25, 0.25]],
                                  [[0.25, 0.25, 0.25]] * 3]), np.zeros((0, 3)), np.zeros(0),
                        np.array([[0.0, 0.25, 0.251]]), np.array([[0.0, 0.0, -1.0]]), 2,
                        math.inf)

# two copies of a sliver hit exactly at its corner, the corner of its box: the box test's
# rounding culls the other leaf at the tie, so the larger id wins (brute force: the smaller)
_B = [[0.0, 87.5, 87.5], [87.5, 87.5, 87.5], [0.08750000000000001, 87.58749999999999,
                                              87.58749999999999]]
TIE_AT_BOX_CORNER_SOUP = Soup(np.array([_B, _B]), np.zeros((0, 3)), np.zeros(0),
                              np.array([[88.07735026918962, 88.07735026918962,
                                         88.07835026918963]]),
                              np.array([[-0.5770169360782886, -0.5770169360782886,
                                         -0.5780163587284087]]), 1, math.inf)


@given(triangle_cases())
@example(SUBNORMAL_SLIVER)
@settings(max_examples=examples(4))
def test_triangle_against_exact(case):
    note(repr(case))
    check_triangle(ray_triangle, case)


# Hits at t = −0 that thorough runs found: every numerator rounds to exactly 0 while det
# rounds to a tiny nonzero value, so b1 = b2 = t = −0 pass the tests when tmin = 0 —
# a triangle with two equal corners, and a ray along the line of an edge, in the plane.
ZERO_NUMERATOR_CASES = [
    TriangleCase(((0.25, 1.25, -1.25), (-1.25, -1.25, -1.25), (-1.25, -1.25, -1.25)),
                 Ray((8.131941874331417, 8.131941874331417, 8.148191874331419),
                     (-0.5770169360782902, -0.5770169360782902, -0.5780163587284056), 0.0,
                     5.0)),
    TriangleCase(((10.0, 0.0, 0.0), (10.0, 9.70142500145332, 2.42535625036333),
                  (15.85925186360365, 6.706515264392961, -4.548826288980638)),
                 Ray((-51.10700611258888, 31.23435753735317, 72.73478337896397),
                     (5.8592518636036495, -2.9949097370603583, -6.974182539343968), 0.0,
                     math.inf)),
]


@pytest.mark.xfail(strict=True, reason="open finding (issue 8): Möller–Trumbore reports a hit "
                   "at t = −0, away from the triangle, when its numerators round to exactly 0 "
                   "and det to a tiny nonzero (degenerate triangle, ray along an edge line)")
@pytest.mark.parametrize("case", ZERO_NUMERATOR_CASES, ids=["equal corners", "along an edge"])
def test_triangle_zero_numerator_hits(case):
    check_triangle(ray_triangle, case)


@njit(cache=True)
def _packet_test(packet, ox, oy, oz, dx, dy, dz, tmin, tmax):
    mask, ts, b1s, b2s = _tri4(packet, 0, ox, oy, oz, dx, dy, dz, tmin, tmax)
    return mask, np.array(ts), np.array(b1s), np.array(b2s)


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.int64))


@given(st.lists(triangle_cases(), min_size=1, max_size=4), st.integers(0, 3))
@example([SUBNORMAL_SLIVER, *ZERO_NUMERATOR_CASES], 1)
@settings(max_examples=examples(2))
def test_packet_test_is_the_scalar_test(cases, which):
    """renderer.accel's four-lane Möller–Trumbore is, lane for lane, ray_triangle: the
    same hits, with t, b1, b2 equal to the last bit (−0 included), on one case's ray
    against up to four triangles; unused lanes (NaN) never hit."""
    ray = cases[which % len(cases)].ray
    rows = triangle_rows(np.array([c.v for c in cases], np.float64))
    packet = np.full((1, 9, 4), np.nan)
    packet[0, :, :len(cases)] = rows.T
    mask, ts, b1s, b2s = _packet_test(packet, *ray.o, *ray.d, ray.tmin, ray.tmax)
    for j in range(4):
        lane = (bool(mask >> j & 1),)
        if lane[0]:
            lane += tuple(_bits(x[j]) for x in (ts, b1s, b2s))
        want = (False,)
        if j < len(cases):
            hit, t, b1, b2 = ray_triangle(rows, j, *ray.o, *ray.d, ray.tmin, ray.tmax)
            want = (True, _bits(t), _bits(b1), _bits(b2)) if hit else (False,)
        assert lane == want, f"lane {j} of {cases!r}, ray {ray!r}"


@given(sphere_cases())
@settings(max_examples=examples(4))
def test_sphere_against_exact(case):
    note(repr(case))
    check_sphere(ray_sphere, case)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@given(triangle_cases(mitsuba=True))
@settings(max_examples=examples(1))
def test_triangle_against_mitsuba(case):
    note(repr(case))
    check_triangle_mitsuba(ray_triangle, case)


@given(sphere_cases(mitsuba=True))
@settings(max_examples=examples(1))
def test_sphere_against_mitsuba(case):
    note(repr(case))
    check_sphere_mitsuba(ray_sphere, case)


@given(soups())
@example(SEGMENT_BOX_SOUP)
@settings(max_examples=examples(2))
def test_bvh_equals_brute_force(soup):
    note(repr(soup))
    check_bvh(bvh_closest, soup)


@given(soups())
@example(TIE_AT_BOX_CORNER_SOUP)
@settings(max_examples=examples(2))
@pytest.mark.xfail(strict=True, reason="open finding (issue 8): where a primitive is hit at "
                   "a corner or edge of its box, the box entry can round past the "
                   "primitive's t (93 ulps on TIE_AT_BOX_CORNER_SOUP, beyond renderer.accel's "
                   "64-ulp pad): a tie then goes to a larger id, or a hit a few ulps nearer is "
                   "skipped")
def test_bvh_is_bit_identical_to_brute_force(soup):
    """renderer.accel's stronger promise: bit-identical t, ties to the smaller id.  Strict,
    so a fix is noticed."""
    note(repr(soup))
    check_bvh(bvh_closest, soup, exact=True)


# ------------------------------------------------------------- planted bugs caught

@njit(cache=True)
def mt_sign_error(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Möller–Trumbore with one sign flipped in p = d × e2 (its y component)."""
    e1x, e1y, e1z = data[k, 3], data[k, 4], data[k, 5]
    e2x, e2y, e2z = data[k, 6], data[k, 7], data[k, 8]
    px = dy * e2z - dz * e2y
    py = dx * e2z - dz * e2x  # planted: should be dz·e2x − dx·e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return False, math.inf, 0.0, 0.0
    inv = 1.0 / det
    tx, ty, tz = ox - data[k, 0], oy - data[k, 1], oz - data[k, 2]
    b1 = (tx * px + ty * py + tz * pz) * inv
    if b1 < 0.0 or b1 > 1.0:
        return False, math.inf, 0.0, 0.0
    qx = ty * e1z - tz * e1y
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    b2 = (dx * qx + dy * qy + dz * qz) * inv
    if b2 < 0.0 or b1 + b2 > 1.0:
        return False, math.inf, 0.0, 0.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    if t < tmin or t > tmax or t != t:
        return False, math.inf, 0.0, 0.0
    return True, t, b1, b2


@njit(cache=True)
def sphere_naive(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """The textbook quadratic: b² − 4ac and (−b ∓ √disc)/2a, in float64."""
    fx, fy, fz = ox - data[k, 0], oy - data[k, 1], oz - data[k, 2]
    r = data[k, 3]
    a = dx * dx + dy * dy + dz * dz
    b = 2.0 * (fx * dx + fy * dy + fz * dz)
    c = fx * fx + fy * fy + fz * fz - r * r
    disc = b * b - 4.0 * a * c
    if disc < 0.0 or a == 0.0:
        return False, math.inf
    s = math.sqrt(disc)
    t0, t1 = (-b - s) / (2.0 * a), (-b + s) / (2.0 * a)
    if tmin <= t0 <= tmax:
        return True, t0
    if tmin <= t1 <= tmax:
        return True, t1
    return False, math.inf


@njit(cache=True)
def sphere_naive_f32(data, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """The textbook quadratic in float32 on world coordinates, c = |o|² − 2o·c + |c|² − r²:
    it loses what Mitsuba (which subtracts the centre first) keeps."""
    f32 = np.float32
    cx, cy, cz, r = f32(data[k, 0]), f32(data[k, 1]), f32(data[k, 2]), f32(data[k, 3])
    px, py, pz, ux, uy, uz = f32(ox), f32(oy), f32(oz), f32(dx), f32(dy), f32(dz)
    a = ux * ux + uy * uy + uz * uz
    b = f32(2.0) * (px * ux + py * uy + pz * uz - (cx * ux + cy * uy + cz * uz))
    c = (px * px + py * py + pz * pz) - f32(2.0) * (px * cx + py * cy + pz * cz) \
        + (cx * cx + cy * cy + cz * cz) - r * r
    disc = b * b - f32(4.0) * a * c
    if disc < f32(0.0) or a == f32(0.0):
        return False, math.inf
    s = math.sqrt(disc)
    t0, t1 = float((-b - s) / (f32(2.0) * a)), float((-b + s) / (f32(2.0) * a))
    if tmin <= t0 <= tmax:
        return True, t0
    if tmin <= t1 <= tmax:
        return True, t1
    return False, math.inf


@njit(cache=True)
def _first_hit_rays(acc, origins, dirs, tmin, tmax):
    n = origins.shape[0]
    t_out = np.empty(n)
    p_out = np.empty(n, np.int32)
    for i in range(n):
        t, p, _, _ = _traverse(acc, origins[i, 0], origins[i, 1], origins[i, 2],
                               dirs[i, 0], dirs[i, 1], dirs[i, 2], tmin, tmax, True, None)
        t_out[i], p_out[i] = t, p
    return t_out, p_out, p_out >= 0


def bvh_first_hit(soup: Soup, method: str):
    """A BVH that returns the first hit it finds (the shadow-ray early exit) as closest."""
    acc = build_accel(soup_scene(soup), method, soup.leaf)
    return _first_hit_rays(acc, soup.origins, soup.dirs, 0.0, soup.tmax)


def _fails(check, kernel, case) -> bool:
    try:
        check(kernel, case)
    except AssertionError:
        return True
    return False


def _minimal_failure(strategy, check, planted, budget: int):
    """hypothesis.find's shrunk case on which `planted` fails its property, searching at
    most `budget` examples and then shrinking with at most SHRINK_CALLS new evaluations
    (past that, cases not seen before count as passing, so shrinking stops where it got;
    answers are remembered so a replayed case gets the same one).  The case must pass with
    the real kernel, so the failure is the planted bug's."""
    seen: dict[str, bool] = {}
    first = [0]  # evaluations when the first failure was found

    def fails(case) -> bool:
        key = repr(case)
        if key not in seen:
            if first[0] and len(seen) - first[0] >= SHRINK_CALLS:
                return False
            seen[key] = _fails(check, planted, case)
            if seen[key] and not first[0]:
                first[0] = len(seen)
        return seen[key]

    found = find(strategy, fails, settings=settings(max_examples=budget, database=None,
                                                    derandomize=True, deadline=None))
    try:
        check(planted, found)
    except AssertionError as err:
        print(f"\nplanted bug found after {first[0]} examples, shrunk in "
              f"{len(seen) - first[0]} evaluations; minimal example: {err}")
    return found


# Search budgets (ci profile: 500, 500, 1000, 1000, 400 examples) against the examples each
# planted bug took to be found from 10 random seeds: at most 147 (sign error, exact), 142
# (sign error, Mitsuba), 263 (naive sphere, exact), 53 (float32 sphere, Mitsuba) and 58
# (first-hit BVH).
@pytest.mark.parametrize("check", [check_triangle, check_triangle_mitsuba],
                         ids=["exact", "mitsuba"])
def test_planted_mt_sign_error_is_caught(check):
    mitsuba = check is check_triangle_mitsuba
    case = _minimal_failure(triangle_cases(mitsuba=mitsuba), check, mt_sign_error,
                            examples(5))
    check(ray_triangle, case)


@pytest.mark.parametrize(("check", "planted"), [(check_sphere, sphere_naive),
                                                (check_sphere_mitsuba, sphere_naive_f32)],
                         ids=["exact", "mitsuba"])
def test_planted_naive_sphere_is_caught(check, planted):
    """float64 b² − 4ac against the exact reference; float32 b² − 4ac on world coordinates
    against Mitsuba (float64 rounding is far below what a float32 comparison can see)."""
    mitsuba = check is check_sphere_mitsuba
    case = _minimal_failure(sphere_cases(mitsuba=mitsuba), check, planted, examples(10))
    check(ray_sphere, case)


def test_planted_first_hit_bvh_is_caught():
    soup = _minimal_failure(soups(), check_bvh, bvh_first_hit, examples(4))
    assert len(soup.origins) == 1, f"not shrunk to one ray: {soup!r}"
    check_bvh(bvh_closest, soup)

