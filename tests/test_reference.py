"""harness.reference: Mitsuba references with per-pixel moments, cached as checksummed EXR.

Tiny renders (24×18, a few spp) of the hand-built Cornell box of test_mitsuba_export.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from test_mitsuba_export import resized, small_box

from harness.compare import LUMINANCE_WEIGHTS, luminance
from harness.mitsuba import reference as hr
from harness.mitsuba.export import joint_gap as export_joint_gap
from renderer.camera import place
from renderer.config import Config
from renderer.result import LUMINANCE_MOMENTS, RenderResult
from renderer.semantics import COURSE, SEMANTICS

ROOT = Path(__file__).resolve().parents[1]
W, H = 24, 18
CONFIG = Config(spp=8, max_depth=2, width=W, height=H, seed=7)


@pytest.fixture(scope="module")
def box():
    scene = small_box("area")
    return scene, resized(place(scene, 800, 600), W, H)  # the whole box in 24×18 px


def _no_render(*args, **kwargs):
    raise AssertionError("a cache hit must not render")


def test_reference_renders_then_hits_the_cache(box, tmp_path, monkeypatch):
    scene, cam = box
    first = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    assert first.stats["cache"] == "miss" and first.stats["seconds"] > 0
    assert first.shape == (H, W) and np.all(first.count == CONFIG.spp)
    assert np.all(np.isfinite(first.mean)) and first.mean.max() > 0
    assert np.all(first.sample_variance >= 0)
    assert len(list(tmp_path.glob("*.exr"))) == 1
    assert len(list((tmp_path / "scenes").glob("*/scene.xml"))) == 1

    monkeypatch.setattr(hr, "render_moments", _no_render)
    second = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    assert second.stats["cache"] == "hit"
    assert second.stats["seconds"] == first.stats["seconds"]  # as measured when rendered
    np.testing.assert_array_equal(second.sum, first.sum)
    np.testing.assert_array_equal(second.sum_sq, first.sum_sq)


def _flip_bytes(path: Path) -> None:
    data = bytearray(path.read_bytes())
    for i in range(len(data) // 2, len(data) // 2 + 16):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _tamper_pixels(path: Path) -> None:
    """Rewrite the file with one pixel changed and the old header: intact EXR, wrong data."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        header = dict(f.header())
        channels = {k: np.array(v.pixels) for k, v in f.channels().items()}
    channels["R"][3, 4] += 1.0
    header = {k: v for k, v in header.items() if k.startswith("cs184") or k == "compression"}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


@pytest.mark.parametrize("damage", [_flip_bytes, _truncate, _tamper_pixels],
                         ids=["flipped-bytes", "truncated", "tampered-pixels"])
def test_damaged_cache_entry_is_detected_and_rerendered(box, tmp_path, damage, capsys):
    scene, cam = box
    good = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.exr")
    damage(path)
    again = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    assert again.stats["cache"] == "miss"
    assert "damaged; re-rendering" in capsys.readouterr().err
    # same seed: the same samples (up to the order of float additions in the film)
    np.testing.assert_allclose(again.mean, good.mean, rtol=1e-4, atol=1e-6)
    assert hr.reference(scene, cam, CONFIG, cache_dir=tmp_path).stats["cache"] == "hit"


def test_refresh_rebuilds(box, tmp_path):
    scene, cam = box
    hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    assert hr.reference(scene, cam, CONFIG, cache_dir=tmp_path,
                        refresh=True).stats["cache"] == "miss"


def test_one_sample_moment_is_the_square(box, tmp_path):
    """spp 1: the film's m2 AOV is that one sample squared, channel by channel (checks
    the channel order and that m2 is per RGB channel, not Mitsuba `moment`'s XYZ)."""
    scene, cam = box
    r = hr.reference(scene, cam, CONFIG.with_(spp=1, max_depth=3), cache_dir=tmp_path)
    np.testing.assert_allclose(r.sum_sq, r.sum ** 2, rtol=1e-5, atol=1e-12)
    assert np.any(r.sum[..., 0] != r.sum[..., 2])  # coloured walls: channels differ


def test_chunks_cover_spp_with_progress(box, tmp_path, monkeypatch):
    scene, cam = box
    monkeypatch.setattr(hr, "CHUNK_LANES", W * H * 3)
    assert hr.chunk_plan(8, W, H) == [3, 3, 2]
    seen = []
    r = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path,
                     progress=lambda done, total: seen.append((done, total)))
    assert seen == [(3, 8), (6, 8), (8, 8)]
    assert np.all(r.count == 8) and np.all(r.sample_variance >= 0)


def test_one_bounce_is_one_pass_on_one_random_stream(box, tmp_path):
    """A bounce-only reference is path(m + 1) − path(m) per sample, on one stream: its mean
    is the difference of two independent references', and its variance a fraction of
    theirs (they share every vertex but the last; two independent renders add both
    images' variances)."""
    scene, cam = box
    cfg = CONFIG.with_(accumulate=False, spp=64)
    only = hr.reference(scene, cam, cfg, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.exr"))) == 1
    upto2 = hr.reference(scene, cam, cfg.with_(accumulate=True), cache_dir=tmp_path)
    upto1 = hr.reference(scene, cam, cfg.with_(accumulate=True, max_depth=1, seed=8),
                         cache_dir=tmp_path)
    apart = upto2.mean_variance + upto1.mean_variance
    diff = only.mean - (upto2.mean - upto1.mean)
    z = diff.sum() / np.sqrt((only.mean_variance + apart).sum())
    assert abs(z) < stats.norm.ppf(1 - ALPHA / 2), z
    assert only.mean_variance.sum() < 0.5 * apart.sum()
    assert np.all(only.mean >= -1e-6)  # the light of one bounce is never negative
    zero = hr.reference(scene, cam, CONFIG.with_(max_depth=0, accumulate=False),
                        cache_dir=tmp_path)
    assert "minus_cs184_max_ray_depth" not in hr.reference_export(
        scene, cam, CONFIG.with_(max_depth=0, accumulate=False))[0].meta["integrator"]
    assert zero.mean.max() > 0


def test_hemisphere_reference_keeps_only_lights_rays_can_hit(tmp_path):
    """-H sees neither delta lights nor the sky light (no geometry: a miss is black)."""
    scene = small_box("all")
    cam = resized(place(scene, 800, 600), W, H)
    ex, _, _ = hr.reference_export(scene, cam, CONFIG.with_(hemisphere=True))
    assert [m["kind"] for m in ex.meta["lights"]] == ["area"]
    ex, _, _ = hr.reference_export(scene, cam, CONFIG)
    assert len(ex.meta["lights"]) == 4


def test_cache_key_follows_what_changes_the_reference(box):
    scene, cam = box

    def key(cfg, s=scene):
        return hr.reference_export(s, cam, cfg)[2]

    base = key(CONFIG)
    assert key(CONFIG.with_(light_samples=16, roulette=0.3)) == base  # our estimator only
    assert key(CONFIG.with_(spp=9)) != base
    assert key(CONFIG.with_(seed=8)) != base
    assert key(CONFIG.with_(max_depth=3)) != base
    brighter = small_box("area")
    brighter.lights.radiance[0] *= 2
    assert key(CONFIG, brighter) != base


def test_cache_key_needs_no_live_mitsuba():
    code = ("import sys; sys.path.insert(0, 'tests')\n"
            "from test_mitsuba_export import small_box, resized\n"
            "from harness.mitsuba import reference as hr\n"
            "from renderer.camera import place\n"
            "from renderer.config import Config\n"
            "s = small_box('area')\n"
            "cam = resized(place(s, 800, 600), 24, 18)\n"
            "cfg = Config(spp=8, max_depth=2, width=24, height=18, seed=7)\n"
            "print(hr.reference_export(s, cam, cfg)[2])\n"
            "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    scene = small_box("area")
    cam = resized(place(scene, 800, 600), W, H)
    assert proc.stdout.split() == [hr.reference_export(scene, cam, CONFIG)[2]]


# -- the moments are right: predicted variance vs variance across seeds -------------------

ALPHA = 0.01  # two-sided false-alarm rate of the variance check
K_SEEDS = 16
SCALE_SPP = 256  # the independent render that only sets each pixel's scale


def _variance_z(renders: list[RenderResult], scale: np.ndarray, inflate: float = 1.0) -> float:
    """z statistic of mean_p D_p, D_p = (empirical − predicted variance of the pixel mean)
    / scale_p averaged over channels.  Both variances are unbiased for Var(mean) under a
    correct moment integrator, scale comes from an independent render, and pixels are
    independent, so E[D_p] = 0 and the CLT over pixels gives z ~ N(0, 1) (for
    heavy-tailed D the self-normalised mean is, if anything, conservative)."""
    means = np.stack([r.mean for r in renders])
    empirical = means.var(axis=0, ddof=1)
    predicted = inflate * np.mean([r.mean_variance for r in renders], axis=0)
    keep = np.all(scale > 0, axis=-1)
    d = ((empirical - predicted) / np.where(scale > 0, scale, 1.0)).mean(axis=-1)[keep]
    return float(d.mean() / (d.std(ddof=1) / np.sqrt(d.size)))


@pytest.fixture(scope="module", params=[True, False], ids=["accumulated", "bounce_only"])
def seed_renders(box, tmp_path_factory, request):
    """K_SEEDS references of a config and the independent one that sets the scale: as
    accumulated, and of only its last bounce (one pass of two depths: its moments are
    those of the per-sample difference)."""
    scene, cam = box
    cache = tmp_path_factory.mktemp("seeds")
    cfg = CONFIG.with_(spp=16, accumulate=request.param)
    renders = [hr.reference(scene, cam, cfg.with_(seed=100 + i), cache_dir=cache)
               for i in range(K_SEEDS)]
    independent = hr.reference(scene, cam, cfg.with_(seed=999, spp=SCALE_SPP),
                               cache_dir=cache)
    var = independent.mean_variance * (SCALE_SPP / cfg.spp)  # at the renders' spp
    scale = np.where(var > 0, np.maximum(var, 0.1 * np.median(var[var > 0])), 0.0)
    return renders, scale


def test_moment_variance_matches_variance_across_seeds(seed_renders):
    renders, scale = seed_renders
    z = _variance_z(renders, scale)
    assert abs(z) < stats.norm.ppf(1 - ALPHA / 2), z


@pytest.mark.parametrize("inflate", [1.25, 0.8])
def test_variance_check_rejects_a_wrong_variance(seed_renders, inflate):
    """The companion: a variance 25% too large or 20% too small is rejected."""
    renders, scale = seed_renders
    assert abs(_variance_z(renders, scale, inflate)) > stats.norm.ppf(1 - ALPHA / 2)


def test_cache_entry_holds_its_metadata(box, tmp_path):
    scene, cam = box
    r = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.exr")
    m1, m2, ym, meta = hr.read_entry(path, path.stem)
    assert meta["spp"] == CONFIG.spp and meta["max_depth"] == CONFIG.max_depth + 1
    assert meta["config"] == json.loads(json.dumps(CONFIG.key()))
    np.testing.assert_allclose(m1 * CONFIG.spp, r.sum)
    assert hr.read_entry(path, "another-key") is None
    np.testing.assert_allclose(ym * CONFIG.spp, r.extra[LUMINANCE_MOMENTS])


def test_the_moments_hold_the_luminance_squared_and_cubed(box, tmp_path):
    """Y2 and Y3 are means of the samples' luminance squared and cubed: Jensen bounds Y2
    below by the squared mean, Cauchy–Schwarz above by (Σ w_c √m2_c)² (exact where one
    path carries all three channels), Y3 ≥ Y2^1.5 (Lyapunov) for non-negative radiance;
    and the plugins' luminance is the comparison's (harness.compare)."""
    from harness.mitsuba import import_mitsuba

    import_mitsuba()
    from harness.mitsuba.plugins.common import LUMINANCE

    np.testing.assert_allclose(LUMINANCE, LUMINANCE_WEIGHTS)
    scene, cam = box
    hr.reference(scene, cam, CONFIG, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.exr")
    m1, m2, ym, _ = hr.read_entry(path, path.stem)
    y2, y3, tol = ym[..., 0].astype(np.float64), ym[..., 1].astype(np.float64), 1e-5
    assert np.all(y2 >= luminance(m1) ** 2 * (1 - tol))
    assert np.all(y2 <= (np.sqrt(m2) @ LUMINANCE_WEIGHTS) ** 2 * (1 + tol) + 1e-12)
    assert np.all(y3 >= y2**1.5 * (1 - tol)) and y3.max() > 0


def test_joint_pass_renders_both_truths_once(box, tmp_path, monkeypatch):
    """The grader's pass (joint=True): one render gives both truths, each cached as its own
    entry; its course part is the course plugin's image alone (same seed, same samples:
    the physical weights draw no random numbers)."""
    scene, cam = box
    course_cfg = CONFIG.with_(semantics=COURSE)
    course = hr.reference(scene, cam, course_cfg, cache_dir=tmp_path, joint=True)
    assert course.stats["cache"] == "miss" and len(list(tmp_path.glob("*.exr"))) == 2
    alone = hr.reference(scene, cam, course_cfg, cache_dir=tmp_path / "alone")
    np.testing.assert_allclose(course.mean, alone.mean, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(course.extra[LUMINANCE_MOMENTS], alone.extra[LUMINANCE_MOMENTS],
                               rtol=1e-5, atol=1e-7)
    monkeypatch.setattr(hr, "render_moments", _no_render)
    physical = hr.reference(scene, cam, CONFIG, cache_dir=tmp_path, joint=True)
    assert physical.stats["cache"] == "hit"
    assert np.all(physical.count == CONFIG.spp) and physical.mean.max() > 0
    assert not np.allclose(physical.mean, course.mean)  # the area light: 1/d, (L/A)·cos θ
    y2 = physical.extra[LUMINANCE_MOMENTS][..., 0] / CONFIG.spp
    assert np.all(y2 >= luminance(physical.mean) ** 2 * (1 - 1e-5))


@pytest.mark.parametrize("kinds, why", [((3, 0), "refraction"), ((7, 0), "emissive"),
                                       ((5, 0), "glossy")])
def test_joint_pass_only_where_the_exports_agree(kinds, why, tmp_path):
    """Glass or refraction (the course's 1/η² scale) and emissive meshes (which only
    physics lets emit) make the two truths' scenes differ, and on glossy microfacet
    surfaces next-event estimation alone is heavy-tailed: each truth has its own pass."""
    scene = small_box("area", sphere_kinds=kinds)
    cam = resized(place(scene, 800, 600), W, H)
    assert why in export_joint_gap(scene)
    for semantics in SEMANTICS:
        cfg = CONFIG.with_(semantics=semantics)
        assert hr.reference_export(scene, cam, cfg, joint=True) \
            == hr.reference_export(scene, cam, cfg)
