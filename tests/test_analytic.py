"""Light transport against closed forms, independent of Mitsuba.

* White furnace: a closed box, every wall diffuse of albedo ρ and emitting Le.  With
  hemisphere-sampled direct light (which sees emitters) the depth-m image is exactly
  Le·Σ_{k≤m} ρ^k everywhere, Le·ρ^m with only bounce m, and Le/(1−ρ) with all bounces.
* A diffuse plane under a point light (no falloff): L = ρ/π · I · cos θ, deterministic at
  one centred sample per pixel, so the check is to rounding.
* A diffuse plane under a large area light: L = ρ/π · E with E from Lambert's polygon
  formula.
* Hemisphere and light sampling agree on an area-lit box (Welch's test per block).

Statistical checks: the per-pixel estimates are independent, so the mean residual over a
set of pixels has standard error √(Σ var)/P; they are two-sided z-tests at α = 1e-4 (per
8×8 block with Holm's correction where the expectation varies over the image; the whole
file stays below ~2e-3 false alarms).  Each has a companion that multiplies the image, or
half of it, by 0.98 or 0.95 (tests/bias_injection.py) and must be rejected.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from bias_injection import scaled
from scipy import stats

from harness.compare import welch_blocks
from harness.stats import VarianceTerm, block_test
from renderer.camera import Camera
from renderer.config import Config
from renderer.render import render
from renderer.result import RenderResult
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_POINT,
    MAT_DIFFUSE,
    CameraSpec,
    make_lights,
    make_materials,
    make_scene,
)

ALPHA = 1e-4
Z_CRIT = stats.norm.isf(ALPHA / 2)
SPEC = CameraSpec(np.array([0.0, 0.0, 1.0]), 60.0, 45.0, 1e-3, 1e3)


def look_at(eye, target, width, height, hfov=60.0) -> Camera:
    """A pinhole camera at eye looking at target (+y up unless looking along y)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    back = eye - target
    back /= np.linalg.norm(back)
    up = np.array([0.0, 0.0, -1.0]) if abs(back[1]) > 0.99 else np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    c2w = np.stack([right, np.cross(back, right), back], axis=1)
    vfov = 2 * math.degrees(math.atan(math.tan(math.radians(hfov) / 2) * height / width))
    return Camera(position=eye, c2w=c2w, hfov=hfov, vfov=vfov, nclip=1e-3, fclip=1e3,
                  width=width, height=height, target=target)


def quad(center, ex, ey):
    """Two triangles spanning center ± ex ± ey, wound so that ex × ey is their normal."""
    c, ex, ey = (np.asarray(v, float) for v in (center, ex, ey))
    a, b, cc, d = c - ex - ey, c + ex - ey, c + ex + ey, c - ex + ey
    return [[a, b, cc], [a, cc, d]]


def box_inward(half=1.0):
    """The 12 triangles of a cube, normals facing in."""
    h = half
    faces = [((0, -h, 0), (0, 0, h), (h, 0, 0)), ((0, h, 0), (h, 0, 0), (0, 0, h)),
             ((-h, 0, 0), (0, h, 0), (0, 0, h)), ((h, 0, 0), (0, 0, h), (0, h, 0)),
             ((0, 0, -h), (h, 0, 0), (0, h, 0)), ((0, 0, h), (0, h, 0), (h, 0, 0))]
    tris = np.array([t for c, ex, ey in faces for t in quad(c, ex, ey)])
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert np.all(np.einsum("ij,ij->i", n, -tris.mean(axis=1)) > 0), "normals face in"
    return tris


def z_of_residual(result: RenderResult, expected: np.ndarray, mask=None) -> float:
    """z statistic of the mean of (pixel mean − expected) over the masked pixels."""
    mask = np.ones(result.shape, bool) if mask is None else mask
    resid = (result.mean - expected)[mask]
    var = result.mean_variance[mask]
    return float(resid.sum() / math.sqrt(var.sum()))


# --- white furnace -------------------------------------------------------------------------

RHO, LE = 0.5, 0.8


def furnace(config: Config) -> RenderResult:
    mats = make_materials([{"kind": MAT_DIFFUSE, "reflectance": (RHO,) * 3,
                            "emission": (LE,) * 3}])
    # Hemisphere sampling takes lights × ns_area_light rays, as the homework does, so the
    # box holds one black point light to give it a count.
    lights = make_lights([{"kind": LIGHT_POINT, "radiance": (0, 0, 0), "position": (0, 0, 0)}])
    scene = make_scene(tri_vertices=box_inward(), materials=mats, lights=lights, camera=SPEC)
    cam = look_at((0.1, -0.2, 0.3), (0.6, 0.5, -1.0), config.width, config.height, hfov=100)
    return render(scene, config, camera=cam)


FURNACE = Config(spp=32, light_samples=4, hemisphere=True, width=24, height=16)


@pytest.mark.parametrize("depth", [0, 1, 2, 4])
@pytest.mark.parametrize("accumulate", [True, False])
def test_furnace_partial_sums(depth, accumulate):
    r = furnace(FURNACE.with_(max_depth=depth, accumulate=accumulate, seed=depth))
    expected = LE * (sum(RHO**k for k in range(depth + 1)) if accumulate else RHO**depth)
    if depth == 0:  # emission only: no randomness at all
        np.testing.assert_allclose(r.mean, expected, rtol=1e-12)
        return
    assert abs(z_of_residual(r, expected)) < Z_CRIT
    assert abs(z_of_residual(scaled(r, 0.98), expected)) > Z_CRIT
    assert r.stats["nan_count"] == 0


def test_furnace_all_bounces_with_roulette():
    r = furnace(FURNACE.with_(max_depth=60, roulette=0.35, spp=16, seed=3))
    expected = LE / (1 - RHO)
    assert abs(z_of_residual(r, expected)) < Z_CRIT
    assert abs(z_of_residual(scaled(r, 0.98), expected)) > Z_CRIT


# --- a diffuse plane under a point light and under a large area light ----------------------

PLANE_RHO = 0.6


def plane_scene(light: dict):
    tris = quad((0, 0, 0), (0, 0, 4), (4, 0, 0))  # y = 0, normal +y
    mats = make_materials([{"kind": MAT_DIFFUSE, "reflectance": (PLANE_RHO,) * 3}])
    return make_scene(tri_vertices=np.array(tris), materials=mats,
                      lights=make_lights([light]), camera=SPEC)


# Below the area light's plane (y = 0.9) and pitched down by more than half the vertical
# field of view, so every pixel sees the plane y = 0 and none sees a light.
PLANE_CAM = dict(eye=(0.2, 0.85, 2.2), target=(0.0, 0.0, 0.8), width=32, height=24, hfov=50)


def plane_hits(cam: Camera, sub: int = 1) -> np.ndarray:
    """World points where pixel-centre rays (or a sub×sub grid per pixel) meet y = 0."""
    h, w = cam.height, cam.width
    offs = (np.arange(sub) + 0.5) / sub
    rows, cols, ou, ov = np.meshgrid(np.arange(h), np.arange(w), offs, offs, indexing="ij")
    x = (cols + ou) / w
    y = (h - 1 - rows + ov) / h
    d = cam.ray_directions(x, y)
    t = -cam.position[1] / d[..., 1]
    p = cam.position + t[..., None] * d
    assert np.all(t > 0) and np.all(np.abs(p[..., [0, 2]]) < 4), "camera sees only the plane"
    return p


def polygon_irradiance(p: np.ndarray, corners: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Lambert's formula: E/L = ½ Σ_i Θ_i (n · normalize(r_i × r_{i+1})), |·| for winding."""
    total = np.zeros(p.shape[:-1])
    k = len(corners)
    for i in range(k):
        a = corners[i] - p
        b = corners[(i + 1) % k] - p
        an, bn = a / np.linalg.norm(a, axis=-1, keepdims=True), b / np.linalg.norm(
            b, axis=-1, keepdims=True)
        theta = np.arccos(np.clip(np.sum(an * bn, axis=-1), -1, 1))
        c = np.cross(a, b)
        c /= np.linalg.norm(c, axis=-1, keepdims=True)
        total += theta * (c @ n)
    return 0.5 * np.abs(total)


def test_point_light_no_falloff():
    pos, intensity = np.array([0.4, 1.3, -0.2]), 2.5
    scene = plane_scene({"kind": LIGHT_POINT, "radiance": (intensity,) * 3, "position": pos})
    cam = look_at(**PLANE_CAM)
    r = render(scene, Config(spp=1, max_depth=1, width=cam.width, height=cam.height),
               camera=cam)
    p = plane_hits(cam)[..., 0, 0, :]
    to_l = pos - p
    cos = to_l[..., 1] / np.linalg.norm(to_l, axis=-1)
    expected = PLANE_RHO / math.pi * intensity * cos
    np.testing.assert_allclose(r.mean[..., 1], expected, rtol=1e-9, atol=1e-12)
    assert np.abs(r.mean[..., 1] * 0.98 - expected).max() > 1e-3  # the check can fail


AREA = {"kind": LIGHT_AREA, "radiance": (3.0,) * 3, "position": (0.2, 0.9, -0.1),
        "direction": (0, -1, 0), "dim_x": (2.4, 0, 0), "dim_y": (0, 0, 1.8)}


def area_expected(cam: Camera, sub: int) -> np.ndarray:
    """ρ/π·L·E/L averaged over a sub×sub grid in each pixel (the pixel footprint)."""
    p = plane_hits(cam, sub=sub)
    c, dx, dy = (np.asarray(AREA[k], float) for k in ("position", "dim_x", "dim_y"))
    corners = np.array([c - dx / 2 - dy / 2, c + dx / 2 - dy / 2, c + dx / 2 + dy / 2,
                        c - dx / 2 + dy / 2])
    e = polygon_irradiance(p, corners, np.array([0.0, 1.0, 0.0]))
    return (PLANE_RHO / math.pi * AREA["radiance"][0] * e).mean(axis=(2, 3))


def blocks_against(result: RenderResult, expected: np.ndarray) -> bool:
    """Per 8×8 block (one channel: the scene is grey), is the mean residual zero?  Holm
    over the blocks at family-wise α.  True when some block rejects."""
    diff = result.mean[..., 0] - expected
    term = VarianceTerm(result.mean_variance[..., 0], result.count - 1.0)
    return block_test(diff, [term], ref=expected, block=8, alpha=ALPHA).reject


def test_area_light_irradiance():
    scene = plane_scene(AREA)
    cam = look_at(**PLANE_CAM)
    r = render(scene, Config(spp=16, light_samples=4, max_depth=1, width=cam.width,
                             height=cam.height, seed=11), camera=cam)
    expected = area_expected(cam, sub=12)
    z = z_of_residual(r, expected[..., None])
    assert abs(z) < Z_CRIT, z
    assert not blocks_against(r, expected)
    assert abs(z_of_residual(scaled(r, 0.98), expected[..., None])) > Z_CRIT
    left = np.zeros(r.shape, bool)
    left[:, : cam.width // 2] = True
    assert blocks_against(scaled(r, 0.95, where=left), expected)


# --- hemisphere sampling against light sampling ---------------------------------------------

def box_walls(left: int = 1, right: int = 2) -> tuple[list, list]:
    """The five walls of a 2-unit box open towards +z, facing in: triangles and material
    indices (0 for floor, ceiling and back; `left` and `right` for the side walls)."""
    walls = [((0, -1, 0), (0, 0, 1), (1, 0, 0), 0), ((0, 1, 0), (1, 0, 0), (0, 0, 1), 0),
             ((-1, 0, 0), (0, 1, 0), (0, 0, 1), left), ((1, 0, 0), (0, 0, 1), (0, 1, 0), right),
             ((0, 0, -1), (1, 0, 0), (0, 1, 0), 0)]
    tris, mat = [], []
    for c, ex, ey, m in walls:
        for t in quad(c, ex, ey):
            tris.append(t)
            mat.append(m)
    return tris, mat


def area_box():
    tris, mat = box_walls()
    mats = make_materials([{"kind": MAT_DIFFUSE, "reflectance": (0.7, 0.7, 0.7)},
                           {"kind": MAT_DIFFUSE, "reflectance": (0.7, 0.2, 0.2)},
                           {"kind": MAT_DIFFUSE, "reflectance": (0.2, 0.2, 0.7)}])
    light = {"kind": LIGHT_AREA, "radiance": (4.0,) * 3, "position": (0, 0.98, 0),
             "direction": (0, -1, 0), "dim_x": (1.0, 0, 0), "dim_y": (0, 0, 0.8)}
    return make_scene(tri_vertices=np.array(tris), tri_material=np.array(mat),
                      sphere_center=np.array([[0.3, -0.6, 0.1]]), sphere_radius=np.array([0.4]),
                      sphere_material=np.array([0]), materials=mats,
                      lights=make_lights([light]), camera=SPEC)


def test_hemisphere_agrees_with_light_sampling():
    scene = area_box()
    cam = look_at((0, 0, 3.2), (0, 0, 0), 32, 24, hfov=45)
    cfg = Config(spp=32, light_samples=2, max_depth=2, width=32, height=24)
    light = render(scene, cfg.with_(seed=1), camera=cam)
    hemi = render(scene, cfg.with_(seed=2, hemisphere=True, spp=128), camera=cam)
    test = welch_blocks(hemi, light, block=4, alpha=0.01)
    assert not test.reject, test.p_family
    assert welch_blocks(scaled(hemi, 0.97), light, block=4, alpha=0.01).reject
