"""Ray–triangle and ray–sphere tests against hand-computed and exact answers."""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest

from renderer.intersect import ray_sphere, ray_triangle, sphere_rows, triangle_rows

TRI = triangle_rows(np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]))


def tri_hit(o, d, tmin=0.0, tmax=math.inf, rows=TRI):
    return ray_triangle(rows, 0, *o, *d, tmin, tmax)


def sph_hit(o, d, c, r, tmin=0.0, tmax=math.inf):
    return ray_sphere(sphere_rows(np.array([c]), np.array([r])), 0, *o, *d, tmin, tmax)


def test_triangle_hit_t_and_barycentrics():
    hit, t, b1, b2 = tri_hit((0.25, 0.5, 2.0), (0.0, 0.0, -1.0))
    assert hit and (t, b1, b2) == (2.0, 0.25, 0.5)
    # from behind: both faces are hit (CS184 triangles are two-sided for intersection)
    hit, t, b1, b2 = tri_hit((0.25, 0.5, -3.0), (0.0, 0.0, 1.0))
    assert hit and (t, b1, b2) == (3.0, 0.25, 0.5)
    # a slanted direction: t is the distance for a unit direction
    d = np.array([1.0, 1.0, -2.0]) / math.sqrt(6.0)
    hit, t, b1, b2 = tri_hit((0.0, 0.0, 1.0), d)
    assert hit and t == pytest.approx(math.sqrt(6.0) / 2, rel=1e-15)
    assert (b1, b2) == pytest.approx((0.5, 0.5), rel=1e-15)


@pytest.mark.parametrize("o", [(0.75, 0.75, 1.0), (-0.01, 0.5, 1.0), (0.5, -0.01, 1.0),
                               (2.0, 2.0, 1.0)])
def test_triangle_miss_outside(o):
    assert not tri_hit(o, (0.0, 0.0, -1.0))[0]


def test_triangle_parallel_and_degenerate_miss():
    assert not tri_hit((0.2, 0.2, 0.0), (1.0, 0.0, 0.0))[0]  # in the plane
    assert not tri_hit((0.2, 0.2, 1.0), (0.0, 1.0, 0.0))[0]  # parallel above it
    sliver = triangle_rows(np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]]))
    assert not tri_hit((0.5, 0.0, 1.0), (0.0, 0.0, -1.0), rows=sliver)[0]


def test_triangle_interval_is_closed():
    o, d = (0.25, 0.25, 1.0), (0.0, 0.0, -1.0)
    assert tri_hit(o, d, tmax=1.0)[0]  # t == tmax counts (CS184: t > max_t misses)
    assert tri_hit(o, d, tmin=1.0)[0]
    assert not tri_hit(o, d, tmax=0.999)[0]
    assert not tri_hit(o, d, tmin=1.001)[0]
    assert not tri_hit((0.25, 0.25, -1.0), d)[0]  # behind the origin


def test_sphere_near_far_and_inside():
    c, r = (0.0, 0.0, -5.0), 1.0
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), c, r) == (True, 4.0)
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), c, r, tmin=4.5) == (True, 6.0)
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), c, r, tmax=3.9) == (False, math.inf)
    assert sph_hit((0.0, 0.0, -5.0), (0.0, 1.0, 0.0), c, r) == (True, 1.0)  # from inside
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), c, r)[0] is False  # behind
    assert sph_hit((0.0, 1.5, 0.0), (0.0, 0.0, -1.0), c, r)[0] is False  # passes by
    # not a unit direction: t is in units of |d|
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, -2.0), c, r) == (True, 2.0)
    assert sph_hit((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), c, r)[0] is False  # no direction


def test_sphere_tangent():
    hit, t = sph_hit((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -5.0), 1.0)
    assert hit and t == 5.0


def exact_near_root(o, d, c, r) -> float:
    """The nearer root of |o + t·d − c| = r in 60-digit decimal arithmetic."""
    getcontext().prec = 60
    o, d, c = ([Decimal(float(x)) for x in v] for v in (o, d, c))
    r = Decimal(float(r))
    f = [oi - ci for oi, ci in zip(o, c, strict=True)]
    a = sum(x * x for x in d)
    b = sum(fi * di for fi, di in zip(f, d, strict=True))
    cc = sum(x * x for x in f) - r * r
    return float((-b - (b * b - a * cc).sqrt()) / a)


def naive_near_root(o, d, c, r) -> float:
    """The textbook (−b − √(b² − 4ac)) / 2a, in float64."""
    o, d, c = (np.asarray(v, np.float64) for v in (o, d, c))
    f = o - c
    a, b, cc = d @ d, 2.0 * (f @ d), f @ f - r * r
    return float((-b - math.sqrt(b * b - 4 * a * cc)) / (2 * a))


@pytest.mark.parametrize("distance", [1e3, 1e5, 1e6])
def test_far_small_sphere_is_precise(distance):
    """A unit sphere far away, hit off-centre: the error in t must stay a small fraction
    of the radius.  The textbook formula loses it (its error grows like distance²·eps/r),
    which the last assertion shows, so the case really is hard."""
    rng = np.random.default_rng(int(distance))
    c, r = np.array([0.3, -0.2, -distance]), 1.0
    worst_ours = worst_naive = 0.0
    for _ in range(200):
        aim = c + rng.uniform(-0.7, 0.7, 3) * r
        d = aim / np.linalg.norm(aim)
        hit, t = sph_hit((0.0, 0.0, 0.0), tuple(d), tuple(c), r)
        exact = exact_near_root((0, 0, 0), d, c, r)
        assert hit
        worst_ours = max(worst_ours, abs(t - exact))
        worst_naive = max(worst_naive, abs(naive_near_root((0, 0, 0), d, c, r) - exact))
    # t itself is only representable to distance·eps; allow 8 ulps of that on top of 1e-9·r
    assert worst_ours <= 8 * distance * 2.0**-52 + 1e-9 * r
    if distance >= 1e5:
        assert worst_naive > 100 * worst_ours
