"""Leaks through closed meshes: rays aimed exactly at shared edges and vertices.

The leak rates are measured by harness.stability.leak_rates (the numbers the report
shows) and gated against bounds recorded from that same deterministic measurement
(`python -m harness.stability --out PATH.json --quick`, key "leaks"): a kernel whose leak
rate rises above its bound fails.  The watertight kernels' bound is zero.  The companion
plants a regression (a Möller–Trumbore that rejects hits within 10⁻⁹ of an edge in
barycentric terms) and shows the gate rejects it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from harness.stability import leak_rates
from renderer.intersect import ray_triangle, triangle_rows
from renderer.watertight import (
    KERNELS,
    feature_rays,
    ray_triangle_mt,
    ray_triangle_watertight,
    vertex_rows,
)
from scenes.geometry import geodesic_sphere

# Leak rates (edge rays, vertex rays) measured with leak_rates(quick=True), deterministic;
# the bound allows a 25% rise (a reordering of the arithmetic moves a few rays either way).
RECORDED = {
    "sphere@origin": {"mt64": (0.0962, 0.0721), "mt32": (0.1023, 0.1026)},
    "sphere@1e3": {"mt64": (0.00287, 0.0784), "mt32": (0.000185, 0.0)},
    "blob": {"mt64": (0.0725, 0.0485), "mt32": (0.0497, 0.0756)},
}
SLACK = 1.25


def leak_gate(measured: dict) -> list[str]:
    """Every (mesh, kernel) whose edge or vertex leak rate exceeds its bound: watertight
    kernels 0, Möller–Trumbore SLACK × the recorded rate."""
    bad = []
    for mesh, entry in measured["meshes"].items():
        for kernel in KERNELS:
            rates = entry[kernel]["edge_leak_rate"], entry[kernel]["vertex_leak_rate"]
            bounds = RECORDED[mesh].get(kernel, (0.0, 0.0))
            for what, rate, bound in zip(("edge", "vertex"), rates, bounds, strict=True):
                if rate > bound * SLACK:
                    bad.append(f"{mesh} {kernel} {what} leak rate {rate:.3g} > bound "
                               f"{bound * SLACK:.3g}")
    return bad


@pytest.fixture(scope="module")
def measured():
    return leak_rates(quick=True)


def test_leak_rates_within_recorded_bounds(measured):
    for mesh, entry in measured["meshes"].items():
        print(f"\n{mesh} ({entry['triangles']} triangles, {entry['edge_rays']} edge rays, "
              f"{entry['vertex_rays']} vertex rays)")
        for kernel in KERNELS:
            e = entry[kernel]
            print(f"  {kernel}: edge {e['edge_leak_rate']:.4%}, vertex "
                  f"{e['vertex_leak_rate']:.4%}, double hits {e['double_hit_rate']:.2%}")
    assert not leak_gate(measured)


def test_watertight_kernels_never_leak(measured):
    for entry in measured["meshes"].values():
        assert entry["wt64"]["leaks"] == 0 and entry["wt32"]["leaks"] == 0


def test_moller_trumbore_leaks_are_reported_not_hidden(measured):
    """Exactly-on-edge rays through a float64 Möller–Trumbore do leak; the measurement
    must see it (a zero here would mean the rays miss the edges they aim at)."""
    assert measured["meshes"]["sphere@origin"]["mt64"]["leaks"] > 0


@njit(cache=True)
def _mt_shrunk(rows, k, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """The planted regression: Möller–Trumbore that drops hits within 1e-9 of an edge."""
    hit, t, b1, b2 = ray_triangle(rows, k, ox, oy, oz, dx, dy, dz, tmin, tmax)
    margin = 1e-9
    if hit and (b1 < margin or b2 < margin or 1.0 - b1 - b2 < margin):
        return False
    return hit


@njit(cache=True)
def _count_shrunk(rows, origins, dirs, ptr, cand):
    out = np.zeros(origins.shape[0], np.int64)
    for i in range(origins.shape[0]):
        for j in range(ptr[i], ptr[i + 1]):
            out[i] += _mt_shrunk(rows, cand[j], origins[i, 0], origins[i, 1], origins[i, 2],
                                 dirs[i, 0], dirs[i, 1], dirs[i, 2], 0.0, np.inf)
    return out


def test_leak_gate_rejects_a_planted_regression(measured):
    v, f = geodesic_sphere(12)
    v, f = np.asarray(v), np.asarray(f)
    rays = feature_rays(v, f, per_edge=4, seed=8, inside=np.zeros(3), inside_radius=0.5)
    hits = _count_shrunk(triangle_rows(v[f]), rays.origins, rays.dirs, rays.ptr, rays.cand)
    planted = {"meshes": {"sphere@origin": {**measured["meshes"]["sphere@origin"], "mt64": {
        "edge_leak_rate": float(np.mean(hits[~rays.is_vertex] == 0)),
        "vertex_leak_rate": float(np.mean(hits[rays.is_vertex] == 0))}}}}
    bad = leak_gate(planted)
    assert bad and all("mt64" in b for b in bad), bad


def test_float32_kernel_is_the_renderers_algorithm():
    """In float64, renderer.watertight.ray_triangle_mt is bit for bit the renderer's
    Möller–Trumbore, so its float32 leak rate measures the same algorithm."""
    rng = np.random.default_rng(3)
    tris = rng.normal(size=(200, 3, 3))
    rows = triangle_rows(tris)
    for k in range(len(tris)):
        for _ in range(10):
            o = rng.normal(size=3) * 2
            d = tris[k].mean(axis=0) + rng.normal(size=3) * 0.3 - o
            a = ray_triangle(rows, k, *o, *d, 0.0, math.inf)
            b = ray_triangle_mt(rows, k, *o, *d, 0.0, math.inf, 1.0)
            assert a[0] == b[0]
            if a[0]:
                assert a[1:] == b[1:]


def test_watertight_agrees_with_moller_trumbore_away_from_edges():
    """Off the edges (every barycentric weight beyond 1e-6 from 0) the two tests agree
    on hit/miss and on t."""
    rng = np.random.default_rng(4)
    tris = rng.normal(size=(300, 3, 3))
    mt_rows, wt_rows = triangle_rows(tris), vertex_rows(tris)
    checked = 0
    for k in range(len(tris)):
        for _ in range(10):
            w = rng.uniform(-0.3, 1.3, size=2)
            w0 = 1.0 - w.sum()
            if min(abs(w[0]), abs(w[1]), abs(w0)) < 1e-6:
                continue
            target = w0 * tris[k, 0] + w[0] * tris[k, 1] + w[1] * tris[k, 2]
            o = target + rng.normal(size=3) * 2
            d = target - o
            a = ray_triangle(mt_rows, k, *o, *d, 0.0, math.inf)
            b = ray_triangle_watertight(wt_rows, k, *o, *d, 0.0, math.inf, 1.0)
            assert a[0] == b[0], (tris[k].tolist(), o.tolist(), d.tolist())
            if a[0]:
                assert b[1] == pytest.approx(a[1], rel=1e-9)
                assert (b[2], b[3]) == pytest.approx((a[2], a[3]), abs=1e-9)
            checked += 1
    assert checked > 2500
