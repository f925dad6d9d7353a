"""Properties of the path tracer that need no reference image.

* Determinism: the same seed gives bit-identical moments on 1 and on 2 threads.
* Russian roulette is unbiased: termination 0 and 0.35 at the same depth agree.
* Bounce decomposition: the one-bounce-k images (`-o 0 -m k`) for k = 0…m sum to the
  accumulated depth-m image.
* A sample that comes out NaN is dropped and counted, never averaged in.

Agreement is Welch's test per 8×8 block (harness.compare) at family-wise α = 0.01 with
Holm's correction; each test has a companion with a known bias (the image 3% darker, one
bounce left out) that the same test must reject.
"""

from __future__ import annotations

import numpy as np
import pytest
from bias_injection import scaled
from test_analytic import area_box, look_at

from harness.compare import welch_blocks
from renderer.accel import build_accel
from renderer.config import Config
from renderer.render import render
from renderer.result import RenderResult
from renderer.scene import LIGHT_POINT, make_lights, make_scene

ALPHA = 0.01
SMALL = Config(width=40, height=30, light_samples=1)
CAMERA = look_at((0, 0, 3.2), (0, 0, 0), 40, 30, hfov=45)


@pytest.fixture(scope="module")
def cornell():
    """A Cornell-style box built in code (walls facing in, an area light, a sphere)."""
    scene = area_box()
    return scene, build_accel(scene)


def _render(cornell, config):
    scene, acc = cornell
    return render(scene, config, accel=acc, camera=CAMERA)


def sum_of(results: list[RenderResult]) -> RenderResult:
    """The sum of independent renders as one result: means add and so do the variances of
    the means (moments synthesised at the smallest count)."""
    n = np.minimum.reduce([r.count for r in results])
    mean = sum(r.mean for r in results)
    var_mean = sum(r.mean_variance for r in results)
    nn = n[..., None].astype(np.float64)
    sum_sq = var_mean * nn * np.maximum(nn - 1, 1) + nn * mean * mean
    return RenderResult(mean * nn, sum_sq, n.astype(np.int64), {})


def test_same_image_on_one_and_two_threads(cornell):
    cfg = SMALL.with_(spp=4, max_depth=3, roulette=0.35, seed=5)
    one = _render(cornell, cfg.with_(threads=1))
    two = _render(cornell, cfg.with_(threads=2))
    assert one.stats["threads"] == 1 and two.stats["threads"] == 2
    np.testing.assert_array_equal(one.sum, two.sum)
    np.testing.assert_array_equal(one.sum_sq, two.sum_sq)
    np.testing.assert_array_equal(one.count, two.count)
    other = _render(cornell, cfg.with_(seed=6, threads=2))
    assert not np.array_equal(one.sum, other.sum)


def test_roulette_is_unbiased(cornell):
    cfg = SMALL.with_(spp=128, max_depth=5)
    plain = _render(cornell, cfg.with_(seed=1))
    rr = _render(cornell, cfg.with_(seed=2, roulette=0.35))
    assert rr.stats["bounce_rays"] < plain.stats["bounce_rays"]
    assert not welch_blocks(rr, plain, block=8, alpha=ALPHA).reject
    assert welch_blocks(scaled(rr, 0.97), plain, block=8, alpha=ALPHA).reject


def test_bounce_images_sum_to_the_accumulated_image(cornell):
    m = 3
    cfg = SMALL.with_(spp=64)
    parts = [_render(cornell, cfg.with_(max_depth=k, accumulate=False, seed=10 + k))
             for k in range(m + 1)]
    total = _render(cornell, cfg.with_(max_depth=m, seed=20))
    assert not welch_blocks(sum_of(parts), total, block=8, alpha=ALPHA).reject
    # leaving out the direct light (bounce 1) must show
    assert welch_blocks(sum_of(parts[:1] + parts[2:]), total, block=8, alpha=ALPHA).reject
    # bounce 0 is the emission the camera rays see: nothing else is traced
    assert parts[0].stats["shadow_rays"] == parts[0].stats["bounce_rays"] == 0


def test_rays_are_counted(cornell):
    r = _render(cornell, SMALL.with_(spp=2, max_depth=2, light_samples=3))
    s = r.stats
    assert s["camera_rays"] == 2 * 40 * 30
    assert s["shadow_rays"] > 0 and s["bounce_rays"] > 0 and s["nan_count"] == 0
    assert s["mrays_per_s"] > 0
    direct = _render(cornell, SMALL.with_(spp=2, max_depth=1, light_samples=3))
    assert direct.stats["bounce_rays"] == 0


def test_non_finite_samples_are_dropped_and_counted(cornell):
    """A point light of infinite radiance makes every lit sample infinite: those samples
    are counted in nan_count and left out of the pixel, which keeps its count honest."""
    box, _ = cornell
    lights = make_lights([{"kind": LIGHT_POINT, "radiance": (np.inf,) * 3,
                           "position": (0.0, 0.5, 0.0)}])
    scene = make_scene(tri_vertices=box.tri_vertices, tri_material=box.tri_material,
                       sphere_center=box.sphere_center, sphere_radius=box.sphere_radius,
                       sphere_material=box.sphere_material, materials=box.materials,
                       lights=lights, camera=box.camera)
    r = render(scene, SMALL.with_(spp=3, max_depth=1), camera=CAMERA)
    bad = r.stats["nan_count"]
    assert 0 < bad < r.stats["camera_rays"]
    assert int(r.count.sum()) == r.stats["camera_rays"] - bad
    assert np.all(np.isfinite(r.sum)) and np.all(np.isfinite(r.mean))


def test_draw_is_rand01():
    """The integrator's per-sample stream gives exactly renderer.rng.rand01's numbers."""
    from numba import njit

    from renderer.integrator import draw, sample_stream
    from renderer.rng import rand01

    @njit
    def both(keys):
        out = np.empty((keys.shape[0], 2))
        for i in range(keys.shape[0]):
            s, p, n, d = keys[i]
            out[i, 0] = rand01(s, p, n, d)
            out[i, 1] = draw(sample_stream(s, p, n), d)
        return out

    rng = np.random.default_rng(1)
    keys = rng.integers(-2**62, 2**62, size=(20_000, 4))
    keys[:1000] = rng.integers(0, 100, size=(1000, 4))
    x = both(keys)
    np.testing.assert_array_equal(x[:, 0], x[:, 1])
