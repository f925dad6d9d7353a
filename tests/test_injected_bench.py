"""The injected-bias benchmark in miniature (harness.bench.injected): the report's own
procedure at its own α passes a correct render and flags one with a transport bias."""

from __future__ import annotations

import dataclasses
import json

import pytest

from harness.bench import injected
from harness.plan import PRESETS
from harness.report.calibration import injected_section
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


def test_a_stage_short_of_the_target_bias_goes_on(scene, tmp_path):
    """Preset.target_bias (harness.pipeline.judge): at `tiny` one stage of `direct_light`
    sees 3.1% and misses a 2% transport bias; asked to see 1%, a stage that does not reject
    but sees less goes on, so the correct render is `consistent` after 2 stages (the first
    marked underpowered) and the 2% bias is found after 3."""
    def judged(target):
        preset = dataclasses.replace(PRESETS["tiny"], target_bias=target)
        return injected.run([scene], preset, bias=0.02, cache=tmp_path,
                            names=["direct_light"], progress=lambda _: None)["rows"][0]

    alone = judged(None)
    assert alone["correct"]["stages"] == 1 and alone["correct"]["detectable_bias"] > 0.02
    assert alone["injected"]["verdict"] == "consistent"   # missed: one stage cannot see it
    powered = judged(0.01)
    assert powered["correct"]["verdict"] == "consistent" and powered["correct"]["stages"] == 2
    assert powered["correct"]["detectable_bias"] <= 0.01
    assert powered["injected"]["verdict"] == "biased" and powered["injected"]["stages"] == 3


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
    section = injected_section(out, "bench/injected.json")   # the report's section
    assert section["source"] == "bench/injected.json" and section["folders"] == ["scenes"]
    assert section["summary"] == {"configs": 1, "flagged": 0, "lit": 1, "found": 1,
                                  "powered": 1, "found_powered": 1}
    assert section["rows"][0][:4] == ["cornell_empty", "direct_light", "consistent", "biased"]
    out.write_text("{")
    assert injected_section(out) is None and injected_section(tmp_path / "none") is None

