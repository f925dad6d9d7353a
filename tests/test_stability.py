"""The stiff and extreme cases of harness.stability, at their quick sizes, with the claims
each one makes (see the case docstrings).  Statistical comparisons use Welch's block test
at family-wise α = harness.stability.ALPHA (a false alarm rate of 1% per comparison); each
has a 3%-darker companion that the same gate must reject.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness import stability
from renderer.render import EPS_REL

QUICK = True


@pytest.fixture(scope="module")
def results():
    """Each case run once for the whole module, on first use."""
    cache: dict[str, dict] = {}

    def get(name: str) -> dict:
        if name not in cache:
            cache[name] = stability.CASES[name](QUICK)
        return cache[name]

    return get


def _rows(tree):
    """Every dict in tree that carries NaN statistics."""
    if isinstance(tree, dict):
        if "nan_samples" in tree:
            yield tree
        for v in tree.values():
            yield from _rows(v)


def test_near_point_light_has_no_falloff_and_no_blow_up(results):
    r = results("near_point_light")
    for h, row in r["heights"].items():
        assert row["nonfinite_pixels"] == 0 and row["nan_samples"] == 0, h
        assert row["max_pixel"] <= row["bound"] * (1 + 1e-12), h
        assert row["max_error_vs_closed_form"] <= 1e-12, h


def test_grazing_views_are_exact_and_acne_free(results):
    r = results("grazing")
    for view, row in r["views"].items():
        assert row["nonfinite_pixels"] == 0 and row["acne_pixels"] == 0, view
        assert row["max_relative_error"] <= 1e-12, view
    assert all(r["views"][v]["floor_pixels"] > 0 for v in ("1°", "0.01°", "level"))


def test_scaled_scenes_agree_under_welch(results):
    r = results("scale")
    for key in ("x0.001", "x1000"):
        assert r[key]["welch"]["verdict"] == "consistent", r[key]["summary"]
        assert r[key]["nonfinite_pixels"] == 0
    assert r["companion_3%_darker"]["welch"]["verdict"] == "biased", \
        r["companion_3%_darker"]["summary"]


def test_long_thin_triangles_do_not_leak(results):
    r = results("slivers")
    assert r["aspect_ratio"] >= 1000
    assert r["leaked_rays"] == 0 and r["floor_rays"] > 1000
    assert r["max_relative_error"] <= 1e-12 and r["nonfinite_pixels"] == 0


def test_coincident_surfaces_are_reported_not_fatal(results):
    r = results("coincident")["variants"]
    for label, row in r.items():
        assert row["floor_pixels"] > 0 and row["nonfinite_pixels"] == 0, label
        assert 0.0 <= row["red_share"] <= 1.0
    assert r["duplicate"]["red_share"] == 1.0  # equal t: the smaller id, every time
    assert r["1e-9 nearer"]["red_share"] == 0.0  # the nearer floor wins


def test_shadow_epsilon_is_scale_relative_and_sufficient(results):
    r = results("shadow_epsilon")
    for name, cfg in r["configs"].items():
        ours = cfg["by_eps_rel"][f"{EPS_REL:g}"]
        assert ours["acne_rate"] == 0.0 and ours["leak_rate"] == 0.0, name
        assert cfg["lit_points"] > 1000 and cfg["shadowed_points"] > 20, name
        # companion: the same measurement sees acne when shadow rays start at t = 0
        assert cfg["by_eps_rel"]["0"]["acne_rate"] > 0.1, name


def test_depth_100_with_and_without_roulette_agree(results):
    r = results("deep_paths")
    assert r["welch"]["verdict"] == "consistent", r["summary"]
    assert r["companion_3%_darker"]["welch"]["verdict"] == "biased"
    runs = r["runs"]
    assert runs["roulette 0.3"]["bounce_rays_per_camera_ray"] < \
        runs["no roulette"]["bounce_rays_per_camera_ray"]
    assert all(row["nonfinite_pixels"] == 0 for row in runs.values())


def test_fireflies_concentrate_in_the_hemisphere_sampled_tiny_light(results):
    r = results("fireflies")["scenes"]
    tiny, big = r["stiff_tiny_light"], r["cornell_spheres"]
    key = "top_0.1%_energy_share"
    assert tiny["hemisphere -H -m 1"][key] > big["hemisphere -H -m 1"][key] > \
        big["light -m 1"][key]
    assert tiny["hemisphere -H -m 1"][key] > 0.5
    assert tiny["light -m 1"][key] < 0.01  # light sampling tames the tiny light
    assert all(row["nan_samples"] == 0 for row in _rows(r))


def test_no_nan_or_inf_on_any_bundled_or_stress_scene(results):
    r = results("nan_inf")["scenes"]
    assert {"cornell_empty", "cornell_spheres", "point_lit", "sun_lit", "stiff_tiny_light",
            "cornell_blob"} <= set(r)
    for scene, rows in r.items():
        for label, row in rows.items():
            assert row["nonfinite_pixels"] == 0, (scene, label)
            assert row["nan_samples"] == 0, (scene, label)


def test_top_share():
    x = np.ones(1000)
    assert stability.top_share(x) == pytest.approx(0.001)
    assert stability.samples_for_share(x) == 500
    x[0] = 999.0
    assert stability.top_share(x) == pytest.approx(0.5)
    assert stability.samples_for_share(x) == 1


def test_cli_writes_json(tmp_path, monkeypatch):
    monkeypatch.setattr(stability, "CASES", {"near_point_light": stability.near_point_light})
    out = tmp_path / "stability.json"
    assert stability.main(["--out", str(out), "--quick"]) == 0
    data = json.loads(out.read_text())
    assert data["schema"] == stability.SCHEMA and data["quick"] is True
    assert "near_point_light" in data and "seconds" in data["near_point_light"]
