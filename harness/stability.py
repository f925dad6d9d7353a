"""Stiff and extreme cases: what the renderer does where floating point and Monte Carlo are
under stress, measured and written as JSON for the report's stability section.

    python -m harness.stability --out reports/stability.json [--quick]

Each case is a function `case(quick) -> dict` of plain numbers; `run_stability` runs them
all.  The cases (see each docstring for the set-up and what is checked):

- leaks: rays aimed exactly at the shared edges and vertices of closed meshes, and the
  share that pass between the triangles, for Möller–Trumbore in float64 (the renderer's
  kernel) and float32 and for the watertight test (renderer.watertight);
- fireflies: the share of all energy carried by the brightest 0.1% of samples, for the
  2 cm light of stiff_tiny_light against the same power spread over cornell_spheres' light;
- near_point_light: a CS184 point light (no 1/r² falloff) 0.1 … 10⁻⁶ above a floor, and
  exactly on it, against the closed form ρ/π·I·cos θ;
- grazing: views that skim a floor at 1°, 0.01° and from inside its plane;
- scale: cornell_spheres scaled by 1e-3 and 1e3 against the unscaled scene under Welch's
  test (independent seeds), with a 3%-darker companion that must be rejected;
- slivers: a floor of 10⁴:1 triangles against the same floor as two triangles;
- coincident: two coplanar floors of different colours (z-fighting), reported;
- shadow_epsilon: self-intersection of shadow rays (acne) and light leaks against the ray
  offset ε, at scales 1e-3 … 1e3 and 10⁴ from the origin;
- deep_paths: max depth 100 with and without Russian roulette, under Welch's test;
- nan_inf: every bundled scene, light and hemisphere sampling, a synthetic stress scene
  of degenerate geometry and every material, and the sliver on which Möller–Trumbore
  once returned NaN hits: NaN/Inf samples the estimator produced (dropped and counted by
  the renderer) and non-finite pixels.

Every render is seeded; the same code and seeds give the same JSON.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.compare import compare, luminance
from renderer import fsutil
from renderer.accel import build_accel, occluded, trace_rays
from renderer.camera import Camera
from renderer.cli import ArgumentParser, run_cli
from renderer.collada import load
from renderer.config import Config
from renderer.errors import printable
from renderer.raygen import primary_hits
from renderer.render import EPS_REL, render, scene_epsilon
from renderer.result import RenderResult
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_DIRECTIONAL,
    LIGHT_POINT,
    MAT_DIFFUSE,
    MAT_GLASS,
    MAT_MICROFACET,
    MAT_MIRROR,
    MAT_REFRACTION,
    CameraSpec,
    Scene,
    make_lights,
    make_materials,
    make_scene,
)
from renderer.watertight import KERNELS, count_hits, feature_rays
from scenes.geometry import blob, geodesic_sphere
from scenes.make_scenes import SCENES_DIR, bundled_scenes

SCHEMA = 1
ALPHA = 0.01  # family-wise false-alarm rate of every Welch comparison here
BIAS = 0.97  # the companion's injected bias: a 3% darker image
TOP_SHARE = 0.001  # fireflies: the brightest 0.1% of samples
ALBEDO = 0.5
COMMAND = "python -m harness.stability --out PATH.json"


@dataclass(frozen=True)
class Sizes:
    """How big each case runs: image size, spp, seeds, rays."""

    width: int
    height: int
    spp: int
    seeds: int
    rays: int
    leak_frequency: int
    slivers: int


QUICK = Sizes(width=32, height=24, spp=32, seeds=32, rays=4000, leak_frequency=12,
              slivers=2000)
FULL = Sizes(width=64, height=48, spp=64, seeds=128, rays=40000, leak_frequency=32,
             slivers=20000)


def sizes(quick: bool) -> Sizes:
    return QUICK if quick else FULL


# ------------------------------------------------------------------- building blocks

def look_at(eye, target, width: int, height: int, vfov: float, up=(0.0, 1.0, 0.0),
            nclip: float = 1e-4, fclip: float = math.inf) -> Camera:
    """A pinhole camera at eye looking at target (vfov in degrees, square pixels)."""
    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    z = eye - target
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up, np.float64), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    hfov = 2 * math.degrees(math.atan(math.tan(math.radians(vfov) / 2) * width / height))
    return Camera(position=eye, c2w=np.stack([x, y, z], axis=1), hfov=hfov, vfov=vfov,
                  nclip=nclip, fclip=fclip, width=width, height=height, target=target)


def floor_quad(half: float = 1.0, y: float = 0.0) -> np.ndarray:
    """(2,3,3) the square |x|, |z| ≤ half at height y, wound to face +y."""
    a, b, c, d = (-half, y, -half), (-half, y, half), (half, y, half), (half, y, -half)
    return np.array([[a, b, c], [a, c, d]], np.float64)


def synthetic_scene(tris: np.ndarray, lights: list[dict], *, materials: list[dict] | None = None,
                    tri_material: np.ndarray | None = None, spheres=None) -> Scene:
    """A scene of grey diffuse triangles (and spheres) under `lights` (make_lights rows)."""
    mats = make_materials(materials or [{"kind": MAT_DIFFUSE, "reflectance": (ALBEDO,) * 3}])
    centers, radii = spheres if spheres is not None else (None, None)
    return make_scene(tri_vertices=tris, tri_material=tri_material, sphere_center=centers,
                      sphere_radius=radii, materials=mats, lights=make_lights(lights),
                      camera=CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.0, math.inf))


def sun(direction=(-0.3, -1.0, -0.2), radiance: float = 2.0) -> dict:
    """A directional light travelling along `direction`."""
    d = np.asarray(direction, np.float64)
    return {"kind": LIGHT_DIRECTIONAL, "radiance": (radiance,) * 3,
            "direction": tuple(d / np.linalg.norm(d))}


def sun_floor_value(light: dict) -> float:
    """What a +y-facing floor of albedo ALBEDO shows under the sun at depth 1."""
    return ALBEDO / math.pi * light["radiance"][0] * max(0.0, -light["direction"][1])


def direct(width: int, height: int, **kw) -> Config:
    """One ray through each pixel centre, direct light only: deterministic under delta
    lights, so a pixel can be checked against a closed form."""
    return Config(spp=1, max_depth=1, width=width, height=height, **kw)


def _nan_stats(result: RenderResult) -> dict:
    return {"nan_samples": int(result.stats.get("nan_count", 0)),
            "nonfinite_pixels": int(np.count_nonzero(~np.isfinite(result.mean)))}


def _bundled(name: str) -> Scene:
    return load(SCENES_DIR / f"{name}.dae")


# ------------------------------------------------------------------------ leaks

def leak_rates(quick: bool) -> dict:
    """Rays from inside closed meshes aimed exactly at shared edges (midpoints and
    uniform points) and at vertices (renderer.watertight.feature_rays); a ray none of
    whose candidate triangles reports a hit has leaked.  Meshes: a geodesic sphere at the
    origin, the same sphere 10³ from the origin (float32 spacing there is 6e-5) and the
    bundled blob's shape as cornell_blob places it (all rays from its centre, about which
    it is star-shaped)."""
    f = sizes(quick).leak_frequency
    sphere_v, sphere_f = geodesic_sphere(f)
    sphere_v = np.asarray(sphere_v, np.float64)
    blob_v, blob_f = blob(f, 184)
    blob_v = 0.5 * blob_v + np.array([0.0, 0.6, 0.0])
    meshes = {
        "sphere@origin": (sphere_v, np.asarray(sphere_f), np.zeros(3), 0.5),
        "sphere@1e3": (sphere_v + 1e3, np.asarray(sphere_f), np.full(3, 1e3), 0.5),
        "blob": (blob_v, blob_f, np.array([0.0, 0.6, 0.0]), 0.0),
    }
    out = {}
    for name, (v, faces, inside, radius) in meshes.items():
        rays = feature_rays(v, faces, per_edge=4, seed=8, inside=inside, inside_radius=radius)
        tris = v[faces]
        entry = {"triangles": int(len(faces)), "edge_rays": int(np.count_nonzero(~rays.is_vertex)),
                 "vertex_rays": int(np.count_nonzero(rays.is_vertex))}
        for kernel in KERNELS:
            hits = count_hits(kernel, tris, rays.origins, rays.dirs, rays.ptr, rays.cand)
            e, vtx = hits[~rays.is_vertex], hits[rays.is_vertex]
            entry[kernel] = {"edge_leak_rate": float(np.mean(e == 0)),
                             "vertex_leak_rate": float(np.mean(vtx == 0)),
                             "leaks": int(np.count_nonzero(hits == 0)),
                             "double_hit_rate": float(np.mean(hits >= 2))}
        out[name] = entry
    return {"kernels": {"mt64": "Möller–Trumbore, float64 (renderer.intersect)",
                        "mt32": "Möller–Trumbore, float32 corners, edges and arithmetic",
                        "wt64": "watertight (Woop, Benthin, Wald 2013), float64",
                        "wt32": "watertight, float32"},
            "meshes": out}


# -------------------------------------------------------------------- fireflies

def per_sample_luminance(scene: Scene, config: Config, seeds: int) -> tuple[np.ndarray, int]:
    """Luminance of individual samples: `seeds` 1-spp renders with seeds 1…seeds (one ray
    through each pixel centre, independent paths).  Returns (samples, NaN/Inf count)."""
    acc = build_accel(scene)
    values, bad = [], 0
    for s in range(1, seeds + 1):
        res = render(scene, config.with_(spp=1, seed=s), accel=acc)
        values.append(luminance(res.mean).ravel())
        bad += int(res.stats.get("nan_count", 0))
    return np.concatenate(values), bad


def top_share(samples: np.ndarray, fraction: float = TOP_SHARE) -> float:
    """Share of the total carried by the largest ⌈fraction·N⌉ samples."""
    total = float(samples.sum())
    if total <= 0:
        return 0.0
    k = max(1, math.ceil(fraction * samples.size))
    return float(np.sort(samples)[-k:].sum() / total)


def samples_for_share(samples: np.ndarray, share: float = 0.5) -> int:
    """How few of the largest samples carry `share` of the total."""
    total = float(samples.sum())
    if total <= 0:
        return 0
    cum = np.cumsum(np.sort(samples)[::-1])
    return int(np.searchsorted(cum, share * total) + 1)


def fireflies(quick: bool) -> dict:
    """stiff_tiny_light (2 cm light, radiance 7500) and cornell_spheres (the same power
    over 0.5 × 0.4 m): per-sample luminance of direct light by light sampling, by
    hemisphere sampling (-H: only the rare sample that hits the light sees it) and of
    global illumination to depth 5; the energy share of the top 0.1%."""
    sz = sizes(quick)
    configs = {"light -m 1": Config(max_depth=1), "hemisphere -H -m 1": Config(
        max_depth=1, hemisphere=True), "light -m 5": Config(max_depth=5)}
    out = {}
    for name in ("stiff_tiny_light", "cornell_spheres"):
        scene = _bundled(name)
        rows = {}
        for label, cfg in configs.items():
            cfg = cfg.with_(width=sz.width, height=sz.height)
            y, bad = per_sample_luminance(scene, cfg, sz.seeds)
            rows[label] = {"samples": int(y.size), "top_0.1%_energy_share": top_share(y),
                           "samples_with_half_the_energy": samples_for_share(y),
                           "mean": float(y.mean()), "max": float(y.max()),
                           "max_over_mean": float(y.max() / y.mean()) if y.mean() > 0 else 0.0,
                           "nan_samples": bad}
        out[name] = rows
    return {"what": "share of all sample energy in the brightest 0.1% of samples "
                    "(1 spp renders, one per seed, pooled over pixels)", "scenes": out}


# ------------------------------------------------------------- near point light

def near_point_light(quick: bool) -> dict:
    """A grey floor (2 × 2 m) under a point light of intensity 1 at height h, seen from
    2 m above through pixel centres; the centre pixel's ray hits the light's foot exactly.
    CS184 semantics: no falloff, so a pixel shows ρ/π·I·cos θ, never more than ρ/π·I
    however close the light (a 1/r² light would reach I/h² there)."""
    n = 33 if quick else 65  # odd: the centre pixel looks straight down at the origin
    camera = look_at((0, 2, 0), (0, 0, 0), n, n, 60.0, up=(0, 0, -1))
    out = {}
    for h in (1e-1, 1e-3, 1e-6, 0.0):
        light = {"kind": LIGHT_POINT, "radiance": (1.0,) * 3, "position": (0.0, h, 0.0)}
        scene = synthetic_scene(floor_quad(), [light])
        res = render(scene, direct(n, n), camera=camera)
        points, prims = primary_hits(scene, camera)
        hit = prims >= 0
        p = points[hit]
        dist = np.linalg.norm(p - np.array([0.0, h, 0.0]), axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.where(dist > 0, h / dist, 0.0)
        want = ALBEDO / math.pi * cos
        got = res.mean[..., 0][hit]
        finite = np.isfinite(got)
        err = np.abs(got - want)[finite] / (ALBEDO / math.pi)
        out[f"h={h:g}"] = {
            "max_pixel": float(np.max(got[finite])) if finite.any() else None,
            "bound": ALBEDO / math.pi,
            "max_error_vs_closed_form": float(err.max()) if err.size else None,
            **_nan_stats(res)}
    return {"semantics": "CS184 PointLight: radiance, pdf 1, no 1/r² falloff", "heights": out}


# ---------------------------------------------------------------------- grazing

def grazing(quick: bool) -> dict:
    """A 200 m grey floor under a sun, seen from 1 mm above it looking along +x, pitched
    down by 1°, by 0.01° and level (vfov max(2α, 2°)), and from inside its plane (the
    middle row's rays lie in it, the lower rows start on it: t = 0 < nClip, a miss).
    Depth 1 at pixel centres is deterministic: every pixel whose ray hits the floor must
    show exactly ρ/π·E; darker ones are shadow acne."""
    sz = sizes(quick)
    light = sun()
    scene = synthetic_scene(floor_quad(100.0), [light])
    want = sun_floor_value(light)
    out = {}
    views = (("1°", 1e-3, 1.0), ("0.01°", 1e-3, 0.01), ("level", 1e-3, 0.0),
             ("in the plane", 0.0, 0.0))
    for label, height, alpha in views:
        target = (50.0, height - 50.0 * math.tan(math.radians(alpha)), 0.0)
        camera = look_at((0.0, height, 0.0), target, sz.width, sz.height, max(2 * alpha, 2.0))
        res = render(scene, direct(sz.width, sz.height), camera=camera)
        _, prims = primary_hits(scene, camera)
        hit = prims >= 0
        got = res.mean[..., 0][hit]
        acne = np.abs(got - want) > 1e-9 * want
        out[label] = {"floor_pixels": int(hit.sum()), "acne_pixels": int(acne.sum()),
                      "max_relative_error": float(np.max(np.abs(got - want)) / want)
                      if got.size else 0.0, **_nan_stats(res)}
    return {"floor_value": want, "views": out}


# ------------------------------------------------------------------------ scale

def darker(result: RenderResult, factor: float = BIAS) -> RenderResult:
    """The same render with every sample multiplied by factor (an injected bias)."""
    return RenderResult(result.sum * factor, result.sum_sq * factor ** 2, result.count,
                        dict(result.stats))


def scale_invariance(quick: bool) -> dict:
    """cornell_spheres and Scene.transformed(1e-3), (1e3): radiance does not depend on
    scale (area-light pdf and geometry terms scale alike; ε is scale-relative), so the
    scaled renders (independent seeds) must agree with the unscaled one under Welch's
    block test at family-wise α = ALPHA; the 3%-darker companion must be rejected."""
    sz = sizes(quick)
    cfg = Config(spp=sz.spp, max_depth=2, width=sz.width, height=sz.height)
    scene = _bundled("cornell_spheres")
    base = render(scene, cfg.with_(seed=1))
    out = {"config": str(cfg), "alpha": ALPHA, "unscaled": _nan_stats(base)}
    for i, s in enumerate((1e-3, 1e3)):
        res = render(scene.transformed(s), cfg.with_(seed=2 + i))
        cmp = compare(res, base, alpha=ALPHA)
        out[f"x{s:g}"] = {"welch": cmp.to_dict(), "summary": cmp.summary(), **_nan_stats(res)}
    companion = compare(darker(render(scene.transformed(1e3), cfg.with_(seed=9))), base,
                        alpha=ALPHA)
    out["companion_3%_darker"] = {"welch": companion.to_dict(), "summary": companion.summary()}
    return out


# ---------------------------------------------------------------------- slivers

def sliver_floor(n: int) -> np.ndarray:
    """The 2 × 2 floor as n strips of two triangles each: 2/n wide, 2 long (n:1)."""
    x = np.linspace(-1.0, 1.0, n + 1)
    a = np.stack([x[:-1], np.zeros(n), np.full(n, -1.0)], axis=1)
    b = np.stack([x[:-1], np.zeros(n), np.full(n, 1.0)], axis=1)
    c = np.stack([x[1:], np.zeros(n), np.full(n, 1.0)], axis=1)
    d = np.stack([x[1:], np.zeros(n), np.full(n, -1.0)], axis=1)
    return np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])


def slivers(quick: bool) -> dict:
    """A floor of n:1 strips against the same floor as two triangles, from 2.2 m above:
    pixels whose rays hit the two-triangle floor but miss the strips are leaks through
    shared edges (checked at the pixel centres and 8 more offsets per pixel); at depth 1
    under a sun every floor pixel must show exactly ρ/π·E."""
    sz = sizes(quick)
    light = sun()
    camera = look_at((0, 2.2, 0), (0, 0, 0), sz.width, sz.height, 60.0, up=(0, 0, -1))
    plain = synthetic_scene(floor_quad(), [light])
    strips = synthetic_scene(sliver_floor(sz.slivers), [light])
    acc_plain, acc_strips = build_accel(plain), build_accel(strips)
    rng = np.random.default_rng(5)
    leaks, rays = 0, 0
    for u, v in [(0.5, 0.5), *rng.uniform(size=(8, 2))]:
        _, p_plain = primary_hits(plain, camera, acc_plain, float(u), float(v))
        _, p_strips = primary_hits(strips, camera, acc_strips, float(u), float(v))
        leaks += int(np.count_nonzero((p_plain >= 0) & (p_strips < 0)))
        rays += int(np.count_nonzero(p_plain >= 0))
    res = render(strips, direct(sz.width, sz.height), camera=camera, accel=acc_strips)
    _, prims = primary_hits(strips, camera, acc_strips)
    want = sun_floor_value(light)
    got = res.mean[..., 0][prims >= 0]
    return {"triangles": int(strips.n_triangles), "aspect_ratio": sz.slivers,
            "floor_rays": rays, "leaked_rays": leaks,
            "max_relative_error": float(np.max(np.abs(got - want)) / want), **_nan_stats(res)}


# ------------------------------------------------------------------- coincident

def _tilt(tris: np.ndarray, degrees: float = 20.0) -> np.ndarray:
    """Rotate about the x axis: a plane no coordinate axis lies in, so that rounding
    differs between triangulations."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return tris @ rot.T


def coincident(quick: bool) -> dict:
    """Two coplanar 2 × 2 floors tilted by 20°, red (triangles 0–1) and green (2–3), seen
    from above: z-fighting.  Reported, not judged: the share of red pixels when the green
    floor is an exact duplicate (equal t: the smaller id wins, all red), when it is split
    along the other diagonal (t differs by rounding: either may win), and when it is 10⁻⁹
    nearer the camera (green must win)."""
    sz = sizes(quick)
    light = sun()
    camera = look_at((0, 2.2, 0), (0, 0, 0), sz.width, sz.height, 50.0, up=(0, 0, -1))
    mats = [{"kind": MAT_DIFFUSE, "reflectance": (0.6, 0.05, 0.05)},
            {"kind": MAT_DIFFUSE, "reflectance": (0.05, 0.6, 0.05)}]
    red = floor_quad()  # (a, b, c), (a, c, d)
    a, b, c, d = red[0, 0], red[0, 1], red[0, 2], red[1, 2]
    variants = {"duplicate": red, "other diagonal": np.array([[a, b, d], [b, c, d]]),
                "1e-9 nearer": floor_quad(y=1e-9)}
    out = {}
    for label, green in variants.items():
        tris = _tilt(np.concatenate([red, green]))
        scene = synthetic_scene(tris, [light], materials=mats,
                                tri_material=np.array([0, 0, 1, 1], np.int32))
        res = render(scene, direct(sz.width, sz.height), camera=camera)
        img = res.mean
        seen = img.sum(axis=2) > 0
        is_red = img[..., 0] > img[..., 1]
        out[label] = {"floor_pixels": int(seen.sum()),
                      "red_share": float(np.mean(is_red[seen])) if seen.any() else 0.0,
                      **_nan_stats(res)}
    return {"variants": out}


# --------------------------------------------------------------- shadow epsilon

SHADOW_EPS = (0.0, 1e-12, 1e-9, EPS_REL, 1e-3, 3e-2)


def _occluder_scene(scale: float, offset: float) -> tuple[Scene, np.ndarray, float]:
    """A 2 × 2 floor and a sphere (r 0.3) floating 0.05 above it, ×scale, +offset."""
    o = np.full(3, offset)
    center = (np.array([0.0, 0.35, 0.0]) * scale + o)[None]
    scene = synthetic_scene(floor_quad() * scale + o, [sun((0, -1, 0))],
                            spheres=(center, np.array([0.3 * scale])))
    return scene, center[0], 0.3 * scale


def shadow_epsilon(quick: bool) -> dict:
    """Shadow rays straight up (to a sun overhead) from the points where rays cast from
    above hit the floor or the sphere, with tmin = ε_rel × the renderer's scene size
    (render.scene_epsilon / EPS_REL).  Acne: a point facing the light outside the sphere's
    shadow that reports itself occluded.  Leak: a floor point in the shadow (≥ 0.05 below
    the sphere) that reports itself lit.  Points within 1e-3·r of the shadow's rim and
    sphere points with |n_y| < 0.05 are left out."""
    n = sizes(quick).rays
    rng = np.random.default_rng(11)
    out = {}
    for scale, offset in ((1e-3, 0.0), (1.0, 0.0), (1e3, 0.0), (1.0, 1e4)):
        scene, center, r = _occluder_scene(scale, offset)
        acc = build_accel(scene)
        on_floor = rng.uniform(size=n) < 0.6
        target = np.empty((n, 3))
        target[:, 0] = rng.uniform(-1, 1, n) * scale + offset
        target[:, 2] = rng.uniform(-1, 1, n) * scale + offset
        target[:, 1] = offset
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u[:, 1] = np.abs(u[:, 1])
        target[~on_floor] = center + r * u[~on_floor]
        w = rng.normal(size=(n, 3))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        w[:, 1] = np.abs(w[:, 1]) + 0.2
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        origins = target + 1.5 * scale * w
        dirs = -w
        t, prim = trace_rays(acc, origins, dirs, 0.0, math.inf)
        ok = prim >= 0
        p = origins[ok] + t[ok, None] * dirs[ok]
        prim = prim[ok]
        floor = prim < 2
        rho = np.hypot(p[:, 0] - center[0], p[:, 2] - center[2])
        ny = (p[:, 1] - center[1]) / r
        shadowed = floor & (rho < r * (1 - 1e-3))
        lit = (floor & (rho > r * (1 + 1e-3))) | (~floor & (ny > 0.05))
        size = scene_epsilon(scene) / EPS_REL
        up = np.tile([0.0, 1.0, 0.0], (len(p), 1))
        rows = {}
        for eps in SHADOW_EPS:
            blocked = occluded(acc, p, up, eps * size, math.inf)
            rows[f"{eps:g}"] = {"acne_rate": float(np.mean(blocked[lit])),
                                "leak_rate": float(np.mean(~blocked[shadowed]))}
        out[f"scale {scale:g}, offset {offset:g}"] = {
            "size": size, "lit_points": int(lit.sum()), "shadowed_points": int(shadowed.sum()),
            "by_eps_rel": rows}
    return {"eps_rel_renderer": EPS_REL, "eps_rel": list(SHADOW_EPS), "configs": out}


# ------------------------------------------------------------------- deep paths

def deep_paths(quick: bool) -> dict:
    """cornell_spheres at max depth 100 without Russian roulette and with termination
    probability 0.3 (from the second bounce, divided out): unbiased, so the two agree under
    Welch's test at α = ALPHA, and the roulette render made 3% darker must be rejected;
    seconds and bounce rays per camera ray show what roulette saves."""
    sz = sizes(quick)
    cfg = Config(spp=sz.spp, max_depth=100, width=sz.width, height=sz.height)
    scene = _bundled("cornell_spheres")
    runs = {}
    for label, q, seed in (("no roulette", 0.0, 1), ("roulette 0.3", 0.3, 2)):
        start = time.perf_counter()
        res = render(scene, cfg.with_(roulette=q, seed=seed))
        runs[label] = (res, time.perf_counter() - start)
    a, b = runs["roulette 0.3"][0], runs["no roulette"][0]
    cmp = compare(a, b, alpha=ALPHA)
    companion = compare(darker(a), b, alpha=ALPHA)
    rows = {label: {"seconds": sec, "bounce_rays_per_camera_ray":
                    res.stats["bounce_rays"] / max(res.stats["camera_rays"], 1),
                    **_nan_stats(res)} for label, (res, sec) in runs.items()}
    return {"config": str(cfg), "alpha": ALPHA, "runs": rows, "welch": cmp.to_dict(),
            "summary": cmp.summary(), "companion_3%_darker": {
                "welch": companion.to_dict(), "summary": companion.summary()}}


# ---------------------------------------------------------------------- NaN/Inf

def stress_scene() -> tuple[Scene, Camera]:
    """Everything that could make an estimator divide by zero, in one scene: a floor, a
    collinear triangle, a one-point triangle and one 10⁻³⁰⁰ wide (mirror, glass,
    microfacet), spheres of radius 0.2, 10⁻⁷ and 10⁻³⁰⁰ (glass, refraction, microfacet),
    a point light lying on the floor, a sun and a small area light."""
    mats = [{"kind": MAT_DIFFUSE, "reflectance": (ALBEDO,) * 3},
            {"kind": MAT_MIRROR, "reflectance": (0.9,) * 3},
            {"kind": MAT_GLASS, "reflectance": (1.0,) * 3, "transmittance": (1.0,) * 3,
             "ior": 1.5},
            {"kind": MAT_MICROFACET, "eta": (0.2, 0.9, 1.1), "k": (3.9, 2.4, 2.2),
             "alpha": 0.05},
            {"kind": MAT_REFRACTION, "transmittance": (1.0,) * 3, "ior": 1.33}]
    degenerate = np.array([[[0, 0.2, 0], [0.5, 0.2, 0], [1.0, 0.2, 0]],
                           [[0.1, 0.3, 0.1]] * 3,
                           [[-0.5, 0.1, 0], [0.5, 0.1, 1e-300], [0.5, 0.1, 0]]])
    lights = [{"kind": LIGHT_POINT, "radiance": (1.0,) * 3, "position": (0.3, 0.0, -0.6)},
              sun(), {"kind": LIGHT_AREA, "radiance": (5.0,) * 3, "position": (0, 1, 0),
                      "direction": (0, -1, 0), "dim_x": (0.2, 0, 0), "dim_y": (0, 0, 0.2)}]
    spheres = (np.array([[0.3, 0.2, 0.3], [-0.3, 1e-7, -0.3], [0.0, 0.5, 0.0]]),
               np.array([0.2, 1e-7, 1e-300]))
    scene = synthetic_scene(np.concatenate([floor_quad(), degenerate]), lights,
                            materials=mats, tri_material=np.array([0, 0, 1, 2, 3], np.int32),
                            spheres=spheres)
    scene.sphere_material[:] = (2, 4, 3)
    return scene, look_at((0, 1.5, 1.5), (0, 0, 0), 48, 36, 60.0)


def subnormal_sliver() -> tuple[Scene, Camera]:
    """The sliver hypothesis found (harness.properties.cases.SUBNORMAL_SLIVER): corners
    (0,1,0), (5e-324,1,0), (1,0,0), seen along +z from z = −√2 through odd-sized pixels so
    the centre ray is the one of the failing case.  Where Möller–Trumbore's 1/det
    overflowed it reported NaN hits (5 NaN samples in this image, dropped by the
    renderer, before renderer.intersect refused them): a regression probe."""
    tri = np.array([[[0.0, 1.0, 0.0], [5e-324, 1.0, 0.0], [1.0, 0.0, 0.0]]])
    camera = look_at((0.0, 1.0, -1.4142135623730951), (0.0, 1.0, 0.0), 9, 9, 30.0)
    return synthetic_scene(tri, [sun()]), camera


def nan_inf(quick: bool) -> dict:
    """Every bundled scene at -m 3, by light sampling and by hemisphere sampling, the
    stress scene at -m 6 (also -o 0 with roulette) and the subnormal sliver: samples the
    estimator produced as NaN/Inf (the renderer drops and counts them) and non-finite
    output pixels (must be none)."""
    sz = sizes(quick)
    cfg = Config(spp=4, max_depth=3, width=sz.width, height=sz.height, seed=3)
    out = {}
    for path in bundled_scenes():
        scene = load(path)
        acc = build_accel(scene)
        out[path.stem] = {label: _nan_stats(render(scene, c, accel=acc)) for label, c in
                          (("light", cfg), ("hemisphere", cfg.with_(hemisphere=True)))}
    scene, camera = stress_scene()
    deep = Config(spp=8, max_depth=6, width=camera.width, height=camera.height, seed=3)
    out["stress (synthetic)"] = {
        label: _nan_stats(render(scene, c, camera=camera)) for label, c in
        (("light", deep), ("hemisphere", deep.with_(hemisphere=True)),
         ("-o 0, roulette 0.5", deep.with_(accumulate=False, roulette=0.5)))}
    scene, camera = subnormal_sliver()
    out["subnormal sliver (synthetic)"] = {"direct": _nan_stats(render(
        scene, direct(camera.width, camera.height), camera=camera))}
    return {"config": str(cfg), "scenes": out}


# ------------------------------------------------------------------------- all

CASES = {"leaks": leak_rates, "fireflies": fireflies, "near_point_light": near_point_light,
         "grazing": grazing, "scale": scale_invariance, "slivers": slivers,
         "coincident": coincident, "shadow_epsilon": shadow_epsilon,
         "deep_paths": deep_paths, "nan_inf": nan_inf}


def run_stability(quick: bool) -> dict:
    """Run every case; the dict the report's stability section reads."""
    out = {"schema": SCHEMA, "quick": bool(quick), "command": COMMAND + (" --quick" if quick
                                                                         else "")}
    for name, case in CASES.items():
        start = time.perf_counter()
        out[name] = case(quick)
        out[name]["seconds"] = time.perf_counter() - start
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


def main(argv: list[str]) -> int:
    parser = ArgumentParser(prog="python -m harness.stability",
                            description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds, for CI)")
    args = parser.parse_args(argv)
    fsutil.distinct_outputs({"--out": args.out}, {})  # a FIFO or a folder fails now, not later
    result = run_stability(args.quick)
    fsutil.write_text(args.out, json.dumps(_jsonable(result), indent=1, allow_nan=False) + "\n")
    print(f"wrote {printable(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
