"""Adaptive sampling (Part 5) on a small CBspheres_lambertian.

The view of `-r 480 360` at 48×36 pixels, `-s 512 -a 32 0.05 -l 2 -m 2`.  Pixels where
the light is seen directly (constant radiance, σ = 0) must stop after the first batch;
fully lit floor pixels stop early; floor pixels in the spheres' penumbra, whose direct
light is the noisiest, take more samples.  Which floor pixels are lit or in penumbra is
found independently: the fraction of 256 points on the light that the floor point sees.
The adaptive image must still agree with a fixed-spp render (Welch per 8×8 block,
family-wise α = 0.01), and the rate image is `rate = count / spp`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from bias_injection import scaled
from conftest import cs184_scene
from numba import njit

from harness.compare import welch_blocks
from renderer.accel import any_hit, build_accel, trace_rays
from renderer.camera import place
from renderer.collada import load
from renderer.config import Config
from renderer.render import render

CFG = Config(spp=512, adaptive_batch=32, adaptive_tol=0.05, light_samples=2, max_depth=2,
             width=48, height=36, seed=3)


@pytest.fixture(scope="module")
def setup():
    scene = load(cs184_scene("CBspheres_lambertian"))
    cam = dataclasses.replace(place(scene, 480, 360), width=CFG.width, height=CFG.height)
    acc = build_accel(scene)
    return scene, cam, acc, render(scene, CFG, accel=acc, camera=cam)


def pixel_rays(cam, du: float = 0.5, dv: float = 0.5):
    """One ray per pixel through the point (du, dv) of each pixel."""
    h, w = cam.height, cam.width
    rows, cols = np.mgrid[0:h, 0:w]
    d = cam.ray_directions((cols + du) / w, (h - 1 - rows + dv) / h).reshape(-1, 3)
    return np.broadcast_to(cam.position, d.shape).copy(), np.ascontiguousarray(d)


def sees_light_everywhere(scene, cam, acc) -> np.ndarray:
    """(H,W): pixels whose four corners all see the area light's front before anything."""
    lc, ldx, ldy = scene.lights.position[0], scene.lights.dim_x[0], scene.lights.dim_y[0]
    ok = np.ones(cam.height * cam.width, bool)
    for du, dv in ((0, 0), (0, 1), (1, 0), (1, 1)):
        o, d = pixel_rays(cam, du, dv)
        t, _ = trace_rays(acc, o, d, cam.nclip, cam.fclip)
        tl = (lc[1] - o[:, 1]) / d[:, 1]
        q = o + tl[:, None] * d - lc
        inside = (np.abs(q @ ldx) / (ldx @ ldx) < 0.5) & (np.abs(q @ ldy) / (ldy @ ldy) < 0.5)
        ok &= inside & (tl > 0) & (tl < t)
    return ok.reshape(cam.height, cam.width)


@njit(cache=True)
def _visible(acc, points, target, eps):
    out = np.empty(points.shape[0], np.bool_)
    for i in range(points.shape[0]):
        d = target - points[i]
        dist = math.sqrt(d @ d)
        out[i] = not any_hit(acc, points[i, 0], points[i, 1], points[i, 2], d[0] / dist,
                             d[1] / dist, d[2] / dist, eps, dist - eps)
    return out


def light_visibility(scene, acc, points: np.ndarray, n: int = 16) -> np.ndarray:
    """Fraction of an n×n grid of points on the (only) area light each point sees."""
    c, dx, dy = scene.lights.position[0], scene.lights.dim_x[0], scene.lights.dim_y[0]
    g = (np.arange(n) + 0.5) / n - 0.5
    grid = (c + g[:, None, None] * dx + g[None, :, None] * dy).reshape(-1, 3)
    points = np.ascontiguousarray(points)
    return np.mean([_visible(acc, points, q, 1e-6) for q in grid], axis=0)


def regions(scene, cam, acc):
    """(light pixels, fully lit floor pixels, penumbra floor pixels) as (H,W) masks."""
    o, d = pixel_rays(cam)
    t, prim = trace_rays(acc, o, d, cam.nclip, cam.fclip)
    hit = o + t[:, None] * d
    floor = np.array([scene.mesh_names[i] == "floor" for i in range(len(scene.mesh_names))])
    floor_prims = np.concatenate([np.arange(a, b) for (a, b), f in
                                  zip(scene.mesh_ranges, floor, strict=True) if f])
    on_floor = np.isin(prim, floor_prims)
    vis = np.full(len(o), np.nan)
    vis[on_floor] = light_visibility(scene, acc, hit[on_floor])
    shape = (cam.height, cam.width)
    return (sees_light_everywhere(scene, cam, acc), (on_floor & (vis == 1.0)).reshape(shape),
            (on_floor & (vis > 0.1) & (vis < 0.9)).reshape(shape))


def test_lit_pixels_stop_early_and_penumbra_takes_more(setup):
    scene, cam, acc, r = setup
    light, lit, penumbra = regions(scene, cam, acc)
    assert light.sum() >= 2 and lit.sum() >= 20 and penumbra.sum() >= 10
    n = r.count
    assert np.all(n[light] == CFG.adaptive_batch)           # σ = 0: stop at the first check
    assert np.median(n[lit]) < CFG.spp / 2
    assert np.median(n[penumbra]) > 2 * np.median(n[lit])
    assert n.min() >= CFG.adaptive_batch and n.max() <= CFG.spp
    np.testing.assert_array_equal(r.extra["rate"], n / CFG.spp)
    assert r.stats["camera_rays"] == n.sum()


def test_adaptive_image_agrees_with_fixed_spp(setup):
    scene, cam, acc, r = setup
    fixed = render(scene, CFG.with_(adaptive_batch=0, spp=256, seed=4), accel=acc, camera=cam)
    assert not welch_blocks(r, fixed, block=8, alpha=0.01).reject
    assert welch_blocks(scaled(r, 0.97), fixed, block=8, alpha=0.01).reject
