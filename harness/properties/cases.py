"""The generated cases of the intersection properties: rays, primitives, triangle soups.

A case is a frozen dataclass whose repr is its exact numbers (floats as Python writes
them, which read back bit for bit), so a counterexample printed in a test's output or in
the report can be pasted back as a Python literal.  The strategies aim rays where kernels
go wrong: at edges and vertices, at a sphere's silhouette, parallel to a plane, from far
away, at slivers and degenerate triangles, at soups full of ties.  The recorded cases at
the end are failures hypothesis once found, replayed by every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

FINITE = {"allow_nan": False, "allow_infinity": False}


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


@dataclass(frozen=True)
class PacketCase:
    """Up to four triangles in one four-lane leaf packet, and the ray of one of them."""

    triangles: tuple[TriangleCase, ...]
    which: int

    @property
    def ray(self) -> Ray:
        return self.triangles[self.which % len(self.triangles)].ray


# --------------------------------------------------------------------------- helpers

def f32(x: float) -> float:
    return float(np.float32(x))


def norm(v) -> float:
    return math.hypot(*(to_float(x) for x in v))


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b, strict=True))


def dot(a, b):
    return sum(x * y for x, y in zip(a, b, strict=True))


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def to_float(x: Fraction) -> float:
    """A rational as the nearest float, ±inf beyond the float range."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


# ------------------------------------------------------------------------ strategies
# Ray parameters are drawn by plain functions inside the composites (not by strategies
# built per primitive): hypothesis would otherwise describe every new strategy's lambdas
# by reading their source, which costs more than the property itself.

def unit_vector(v) -> tuple[float, float, float]:
    n = norm(v)
    return (1.0, 0.0, 0.0) if n < 1e-3 else tuple(x / n for x in v)


unit = st.tuples(*[st.floats(-1, 1, **FINITE)] * 3).map(unit_vector)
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
    w2 = cross(w1, draw(unit))
    if norm(w2) < 1e-3:
        w2 = cross(w1, (0.0, 0.0, 1.0) if abs(w1[2]) < 0.9 else (1.0, 0.0, 0.0))
    return w1, unit_vector(w2)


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
        v = [tuple(f32(x) for x in p) for p in v]
    size = max(norm(sub(v[1], v[0])), norm(sub(v[2], v[0])), scale * 1e-3)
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
    e1, e2 = sub(v[1], v[0]), sub(v[2], v[0])
    n = cross(e1, e2)
    if norm(n) == 0.0 or norm(e1) == 0.0:
        return draw(unit)
    n, a = unit_vector(n), unit_vector(e1)
    b = cross(n, a)
    tilt, phi = draw(TILT), draw(AZIMUTH)
    side = 1.0 if draw(CHOICE[2]) else -1.0
    return unit_vector(tuple(side * math.cos(tilt) * x + math.sin(tilt) * (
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
        d = sub(v[j], v[i])
        if norm(d) == 0.0:
            d = draw(unit)
        w = unit_vector(d) if draw(CHOICE[2]) else draw(unit)  # in the plane or not
    else:
        w = _facing_direction(draw, v) if kind == "facing" else draw(unit)
        dscale = 1.0 if mitsuba else _pick(draw, D_SCALES)
        d = tuple(x * dscale for x in w)
    o = tuple(a - dist * b for a, b in zip(q, w, strict=True))
    if mitsuba:
        o = tuple(f32(x) for x in o)
        d = tuple(f32(x) for x in unit_vector(d))
    tmin, tmax = _ray_range(draw, dist / max(norm(d), 1e-300))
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
        r, c = f32(r), tuple(f32(x) for x in c)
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
    v = cross(w, draw(unit))
    if norm(v) < 1e-6:
        v = cross(w, (1.0, 0.0, 0.0) if abs(w[0]) < 0.9 else (0.0, 1.0, 0.0))
    v = unit_vector(v)
    how = _pick(draw, ("any", "tangent", "just outside", "just inside"))
    if how == "any":
        rho = draw(RHO)
    elif how == "tangent":
        rho = 1.0
    else:
        rho = 1.0 + (1 if how == "just outside" else -1) * 10.0 ** draw(TANGENT_OFFSET)
    aim = tuple(a + r * rho * b for a, b in zip(c, v, strict=True))
    d = sub(aim, o)
    if norm(d) == 0.0:
        d = draw(unit)
    dscale = 1.0 if mitsuba else _pick(draw, D_SCALES)
    d = tuple(x * dscale for x in unit_vector(d))
    if mitsuba:
        o = tuple(f32(x) for x in o)
        d = tuple(f32(x) for x in d)
    tmin, tmax = _ray_range(draw, max(dist, r) / max(norm(d), 1e-300))
    return Ray(o, d, 0.0 if mitsuba else tmin, tmax)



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



# ---------------------------------------------------------------- shared edges

@dataclass(frozen=True)
class EdgeCase:
    """Two triangles (p, q, a) and (q, p, b), wound alike, sharing the edge pq as
    neighbours in a closed mesh do, and a ray aimed at a point of pq."""

    p: tuple[float, float, float]
    q: tuple[float, float, float]
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    ray: Ray

    @property
    def triangles(self) -> tuple[tuple, tuple]:
        return (self.p, self.q, self.a), (self.q, self.p, self.b)


EDGE_AT = st.floats(0.05, 0.95)  # where on pq the ray aims: away from the corners
FOLD = st.floats(-1.0, 1.0)  # b's height over a's plane, in units of |pq|


@st.composite
def edge_cases(draw):
    """A shared edge 1e-2…1e3 long up to 1e3 from the origin, b mirrored from a through
    the edge's midpoint and lifted off the plane (a fold of up to 45°), and a ray aimed at
    the edge from 0.1…100 edge lengths away within 80° of a's normal (either side)."""
    scale = 10.0 ** draw(LOG_SCALE[True])
    center = tuple(draw(COORD[True]) for _ in range(3))
    p, q, a = (tuple(c + scale * x for c, x in zip(center, draw(unit), strict=True))
               for _ in range(3))
    n = unit_vector(cross(sub(q, p), sub(a, p)))
    lift = draw(FOLD) * norm(sub(q, p))
    b = tuple(x + y - z + lift * m for x, y, z, m in zip(p, q, a, n, strict=True))
    s = draw(EDGE_AT)
    aim = tuple(x + s * (y - x) for x, y in zip(p, q, strict=True))
    d = _facing_direction(draw, (p, q, a))
    dist = norm(sub(q, p)) * 10.0 ** draw(LOG_DIST[True])
    o = tuple(x - dist * y for x, y in zip(aim, d, strict=True))
    return EdgeCase(p, q, a, b, Ray(o, d, 0.0, math.inf))


# ------------------------------------------------------------------ recorded cases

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


def packet_cases():
    """Up to four triangle cases sharing one leaf packet, with the ray of one of them."""
    return st.builds(PacketCase, st.lists(triangle_cases(), min_size=1, max_size=4).map(tuple),
                     st.integers(0, 3))


# a ray through the edge two neighbours share that Möller–Trumbore lets through: both
# reject it by rounding (hypothesis.find's shrunk case)
_E = 31.622776601683793
MT_EDGE_LEAK = EdgeCase((0.0, 0.0, _E), (0.0, _E, 0.0), (_E, 0.0, 0.0), (-_E, _E, _E),
                        Ray((-8.141588388291039, -22.339728703764777, 37.67932852886649),
                            (0.18205145081041715, 0.8530849103984868, -0.48898200877765247),
                            0.0, math.inf))

# every recorded triangle in one packet: the NaN and −0 lanes side by side
MIXED_PACKET = PacketCase((SUBNORMAL_SLIVER, *ZERO_NUMERATOR_CASES), 1)
