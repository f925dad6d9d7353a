"""Property tests of ray–triangle, ray–sphere and the BVH (hypothesis).

The properties are written once, in harness.properties (what each asserts, its oracle,
its cases, its check; registry.PROPERTIES); `test_property` runs every one under the
active hypothesis profile (tests/hypothesis_profiles.py), with the open findings as
strict xfails so that a fix is noticed.  The report runs the same properties through
harness.properties.runner and shows each outcome with its counterexample.

The planted-bug tests here are the companions: each hands a property's check a broken
copy of a kernel (a sign error in Möller–Trumbore, the textbook sphere quadratic, a BVH
that stops at the first hit) through `hypothesis.find`, which returns the shrunk, minimal
failing case, and requires the real kernel to pass on it.  The watertightness check's
companion is a finding: it rejects Möller–Trumbore, which leaks at shared edges.  A runner
check shows a failing property reaches the record as "fails" with its counterexample.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import find, settings
from hypothesis_profiles import examples
from numba import njit

from harness.properties.cases import Soup, soups, sphere_cases, triangle_cases
from harness.properties.checks import (
    bvh_closest,
    check_bvh,
    check_sphere,
    check_sphere_mitsuba,
    check_triangle,
    check_triangle_mitsuba,
    soup_scene,
)
from harness.properties.registry import PROPERTIES
from harness.properties.runner import hypothesis_test, run_property
from renderer.accel import _traverse, build_accel
from renderer.intersect import ray_sphere, ray_triangle

SHRINK_CALLS = 400  # evaluations a planted-bug search may spend shrinking its find


def _param(prop):
    marks = [pytest.mark.xfail(strict=True, reason=f"open finding ({prop.finding})")] \
        if prop.finding else []
    return pytest.param(prop, id=prop.name, marks=marks)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # Mitsuba's mesh parameters
@pytest.mark.parametrize("prop", [_param(p) for p in PROPERTIES])
def test_property(prop):
    hypothesis_test(prop, settings(max_examples=examples(prop.share)))()


def test_a_failing_property_is_a_red_row_with_its_counterexample():
    """The runner's record of a property whose check fails: outcome "fails", the shrunk
    counterexample as numbers, the check's message; a finding that holds is said so."""
    prop = next(p for p in PROPERTIES if p.name == "sphere_exact")
    broken = dataclasses.replace(prop, check=lambda case: check_sphere(sphere_naive, case))
    rec = run_property(broken, budget=100)
    assert rec["outcome"] == "fails" and rec["counterexample"].startswith("SphereCase(")
    assert rec["message"] and rec["examples"] >= 1 and rec["seed"] == 0
    fixed = dataclasses.replace(prop, finding="a finding since fixed")
    assert run_property(fixed, 2)["outcome"] == "finding not reproduced"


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



def test_runner_command_writes_the_outcomes(tmp_path, capsys):
    """`python -m harness.properties --out FILE`: the JSON has each property's record;
    an open finding exits 0; an unknown property is one line and exit 2."""
    import json

    from harness.properties.__main__ import main
    from renderer.cli import run_cli

    out = tmp_path / "properties.json"
    assert run_cli(main, ["--only", "packet_is_scalar", "bvh_bit_identical",
                          "--examples", "2", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert [p["outcome"] for p in data["properties"]] == ["holds", "open finding"]
    assert data["properties"][1]["counterexample"].startswith("Soup(")
    capsys.readouterr()
    assert run_cli(main, ["--only", "nope"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_every_preset_has_a_budget():
    """The report runs the properties under every preset, --full included."""
    from harness.plan import PRESETS
    from harness.properties.runner import BUDGETS

    assert set(BUDGETS) == set(PRESETS) and BUDGETS["full"] > BUDGETS["quick"]
