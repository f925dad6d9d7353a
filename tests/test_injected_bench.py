"""The injected-bias benchmark in miniature (harness.bench.injected): the report's own
procedure at its own α passes a correct render and flags one with a transport bias."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.bench import injected
from harness.compare import compare
from harness.plan import PRESETS
from renderer.result import RenderResult
from scenes.make_scenes import bundled_scenes


@pytest.fixture(scope="module")
def scene():
    return next(p for p in bundled_scenes() if p.stem == "cornell_empty")


def test_a_correct_render_passes_and_an_injected_bias_is_found(scene, tmp_path):
    record = injected.run([scene], PRESETS["tiny"], bias=0.3, cache=tmp_path,
                          names=["direct_light", "zero_bounce"], progress=lambda _: None)
    (row,) = record["rows"]   # zero_bounce renders emission only: nothing to bias
    assert row["config"] == "direct_light"
    assert row["correct"]["verdict"] == "consistent"
    assert row["injected"]["verdict"] == "biased"
    assert row["injected"]["stages"] == 3          # confirmed twice, as the report does
    assert row["injected"]["relative_bias"] < -0.1
    assert row["transport"] and 0 < row["correct"]["detectable_bias"] < 0.3
    assert record["left_out"] == {"cornell_empty": ["zero_bounce"]}
    n = record["configs_planned"]
    assert record["alpha_config"] == pytest.approx(1 - (1 - 0.01) ** (1 / n))
    assert "found: 1 of the 1 with light transport, and 1 of the 1" in injected.table(record)


def test_per_scene_draws_that_many(scene):
    from harness.pipeline import SceneRun

    run = SceneRun.load(scene, view=PRESETS["tiny"].view)
    pairs = injected.chosen([run], PRESETS["tiny"], None, 2, seed=5)
    assert len(pairs) == 2 and all(injected.biasable(p) for _, p in pairs)
    assert pairs == injected.chosen([run], PRESETS["tiny"], None, 2, seed=5)


def test_cli_writes_the_record(scene, tmp_path, capsys):
    out = tmp_path / "injected.json"
    assert injected.main(["--scenes", str(scene), "--preset", "tiny", "--bias", "0.3",
                          "--configs", "direct_light", "--cache", str(tmp_path),
                          "--json", str(out)]) == 0
    assert json.loads(out.read_text())["rows"][0]["injected"]["verdict"] == "biased"
    assert "correct renders flagged: 0 of 1" in capsys.readouterr().out


def _normal_render(mu: np.ndarray, spp: int, rng) -> RenderResult:
    x = mu[..., None] * (1.0 + 0.5 * rng.standard_normal(mu.shape + (spp,)))
    s = np.repeat(x[..., None], 3, axis=-1)
    return RenderResult(s.sum(axis=2), (s * s).sum(axis=2), np.full(mu.shape, spp))


def test_the_stated_detectable_bias_is_found_about_that_often():
    """Where normal theory holds, a transport bias of the stated 90%-power size is found
    in about 90% of trials, and half of it far less often."""
    rng = np.random.default_rng(11)
    yy, xx = np.mgrid[0:32, 0:32]
    mu = 0.2 + 0.6 * xx / 32
    keep = xx < 8                        # these pixels "see a light": never scaled
    ref = _normal_render(mu, 256, rng)
    first = compare(_normal_render(mu, 16, rng), ref, block=8, alpha=0.01, measure=False)
    b90 = injected.detectable_bias(first, keep)
    assert 0.01 < b90 < 0.5

    def found(b: float) -> float:
        factor = np.where(keep, 1.0, 1.0 - b)
        return np.mean([compare(_normal_render(mu, 16, rng).scaled(factor), ref, block=8,
                                alpha=0.01, measure=False).welch.reject
                        for _ in range(200)])

    assert 0.8 <= found(b90) <= 0.97
    assert found(b90 / 2) < 0.5
    assert injected.detectable_bias(first, np.ones_like(keep)) is None   # all light
