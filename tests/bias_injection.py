"""Renders with a known bias, for the tests that prove a gate or the grader can fail.

`scaled` multiplies a render's samples by a constant (a darker image; a pdf off by a
constant factor is exactly this).  `direct_without_cosine` is a small numpy re-implementation
of the homework's light-sampled direct lighting that forgets the receiver's cos θ — the
classic Part 3 bug, whose bias is spatially structured (grazing light too bright).
"""

from __future__ import annotations

import numpy as np

from renderer.accel import Accel, trace_rays
from renderer.camera import Camera, place
from renderer.config import Config
from renderer.result import RenderResult
from renderer.scene import LIGHT_AREA, MAT_DIFFUSE, Scene


def scaled(result: RenderResult, k: float, where: np.ndarray | None = None) -> RenderResult:
    """Every sample multiplied by k (only in pixels `where`, if given), its luminance
    moments too, so the tests' skewness rule sees the scaled render as it would a real one."""
    return result.scaled(k if where is None else np.where(where, k, 1.0))


def direct_without_cosine(scene: Scene, config: Config, accel: Accel,
                          camera: Camera | None = None) -> RenderResult:
    """Zero bounce + direct light from the area lights, f·L/pdf without cos θ at the
    receiver, for diffuse scenes (config.max_depth must be 1).  One light sample per area
    light per camera sample, seeded by config.seed.  camera: the placed camera (default:
    the binary's at config's -r, as harness.pipeline.SceneRun.camera gives without a view)."""
    assert config.max_depth == 1 and not config.hemisphere
    cam = camera or place(scene, config.width, config.height)
    h, w, n = config.height, config.width, config.spp
    rng = np.random.default_rng(config.seed + 7919)
    total = np.zeros((h, w, 3))
    total_sq = np.zeros((h, w, 3))
    lights = scene.lights
    area = np.flatnonzero(lights.kind == LIGHT_AREA)
    eps = 1e-4 * scene.diagonal()
    chunk = max(1, min(n, (1 << 18) // (h * w)))  # samples per pass: ~256k rays at once
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        rows, cols = (np.broadcast_to(g, (m, h, w)) for g in np.mgrid[0:h, 0:w])
        u, v = rng.random((2, m, h, w))
        d = cam.ray_directions((cols + u) / w, (h - 1 - rows + v) / h).reshape(-1, 3)
        o = np.broadcast_to(cam.position, d.shape).copy()
        t, prim = trace_rays(accel, o, d, cam.nclip, cam.fclip)
        value = np.zeros_like(d)
        hit = prim >= 0
        tri = np.where(hit, prim, 0)
        p = o + d * np.where(hit, t, 0.0)[:, None]
        v0 = scene.tri_vertices[tri]
        ng = np.cross(v0[:, 1] - v0[:, 0], v0[:, 2] - v0[:, 0])
        ng /= np.linalg.norm(ng, axis=1, keepdims=True)
        ng *= np.sign((ng * scene.tri_normals[tri].sum(1)).sum(1))[:, None]
        mat = scene.tri_material[tri]
        assert np.all(scene.materials.kind[mat[hit]] == MAT_DIFFUSE)
        rho = scene.materials.reflectance[mat]
        for i in area:
            a, b = rng.random((2, len(d)))
            q = lights.position[i] + (a - 0.5)[:, None] * lights.dim_x[i] \
                + (b - 0.5)[:, None] * lights.dim_y[i]
            to = q - p
            dist = np.linalg.norm(to, axis=1)
            wi = to / dist[:, None]
            cos_l = (to * lights.direction[i]).sum(1) / dist
            size = np.linalg.norm(lights.dim_x[i]) * np.linalg.norm(lights.dim_y[i])
            pdf = dist**2 / (size * np.maximum(np.abs(cos_l), 1e-300))
            ok = hit & (cos_l < 0) & ((wi * ng).sum(1) > 0)
            t_s, _ = trace_rays(accel, p + eps * ng, wi, eps, np.inf)
            ok &= t_s >= dist - 2 * eps  # shadow ray clear
            value += np.where(ok, 1.0 / pdf, 0.0)[:, None] * rho / np.pi * lights.radiance[i]
            # Zero bounce: the camera sees the (one-sided) light itself.
            t_l, facing = _hit_parallelogram(o, d, lights, i)
            seen = facing & (t_l < np.where(hit, t, np.inf))
            value = np.where(seen[:, None], lights.radiance[i], value)
        value = value.reshape(m, h, w, 3)
        total += value.sum(axis=0)
        total_sq += (value * value).sum(axis=0)
    return RenderResult(total, total_sq, np.full((h, w), n, np.int64))


def _hit_parallelogram(o, d, lights, i):
    """Distance along each ray to area light i (inf on a miss) and whether it faces the
    ray."""
    nrm = lights.direction[i]
    denom = d @ nrm
    t = np.where(denom != 0, ((lights.position[i] - o) @ nrm) / np.where(denom != 0, denom, 1),
                 np.inf)
    q = o + d * np.where(np.isfinite(t), t, 0)[:, None] - lights.position[i]
    ex, ey = lights.dim_x[i], lights.dim_y[i]
    inside = (np.abs(q @ ex) <= 0.5 * ex @ ex) & (np.abs(q @ ey) <= 0.5 * ey @ ey)
    ok = (t > 0) & inside
    return np.where(ok, t, np.inf), ok & (denom < 0)
