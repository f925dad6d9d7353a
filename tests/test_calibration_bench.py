"""The calibration benchmark in miniature (harness.bench.calibration): its trials, rates,
bounds and power series are what the report's "How often is this harness wrong?" shows, so
their arithmetic and their shape are tested here on a few tiny renders."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from harness.bench import calibration as cal
from harness.pipeline import SceneRun
from harness.plan import PRESETS
from harness.report.calibration import calibration_section
from scenes.make_scenes import bundled_scenes

PRESET = PRESETS["tiny"]
TINY = cal.Size(trials=6, power_trials=3, configs=("direct_light",), calibrations=2,
                submissions=1, power_last=1)


SCENE = next(p for p in bundled_scenes() if p.stem == "cornell_empty")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("calibration")


@pytest.fixture(scope="module")
def result(root):
    return cal.run_bench(TINY, PRESET, ref_cache=root / "ref", scenes=[SCENE],
                         cache=root / "trials")


def test_clopper_pearson_upper_bound():
    for k, n in [(0, 200), (3, 200), (10, 50)]:
        exact = stats.binomtest(k, n).proportion_ci(0.90, method="exact").high
        assert cal.upper_bound(k, n) == pytest.approx(exact)   # one-sided 95% = two-sided 90%
    assert cal.upper_bound(0, 200) == pytest.approx(1 - 0.05 ** (1 / 200))


def test_detected_at_interpolates_in_log_bias():
    rates = {"0.01": 0.2, "0.02": 0.6, "0.05": 1.0}
    assert cal.detected_at(rates, 0.5) == pytest.approx(0.01 * 2 ** 0.75)
    assert cal.detected_at(rates, 0.1) == 0.01
    assert cal.detected_at({"0.01": 0.0, "0.1": 0.3}, 0.9) is None


def test_power_rate_counts_a_pending_last_stage_at_the_rate_it_rejects_where_rendered():
    """Two trials rendered the last stage (one biased), two left it pending, one was
    consistent early: (1 + 2 · 1/2) / 5."""
    def trial(verdict, reached):
        return {"verdicts": {"0.01": {"0.01": verdict}}, "reached": {"0.01": {"0.01": reached}}}
    trials = [trial("biased", True), trial("consistent", True), trial("pending", False),
              trial("pending", False), trial("consistent", False)]
    rate, counts = cal.power_rate(trials, "0.01", "0.01")
    assert rate == pytest.approx(0.4)
    assert counts == {"last_rendered": 2, "last_biased": 1, "last_pending": 2}


def test_the_benchmark_measures_rates_bounds_and_power(result):
    (c,) = result["configs"]
    assert c["trials"] == TINY.trials
    for a in ("0.01", "0.001", "0.0001"):
        fa = c["false_alarms"][a]
        assert fa["biased"] == fa["too_dark"] + fa["too_bright"]
        assert len(fa["where"]) == fa["biased"]
        assert fa["upper_95"] == pytest.approx(cal.upper_bound(fa["biased"], TINY.trials))
    first, *later = c["stages"]
    assert first["trials"] == TINY.trials and sum(first["histogram"]) == first["blocks"] > 0
    assert [st["stage"] for st in c["stages"]] == list(range(cal.CONFIRM_STAGES + 1))
    assert all(st["trials"] <= TINY.trials for st in later)
    assert c["power"]["0.01"]["trials"] == TINY.power_trials
    assert c["power"]["0.01"]["rates"]["0.1"] == 1.0   # 10% darker: always found
    last = c["power"]["0.01"]["last_stage"]["0.1"]  # 10% darker reaches the last stage in
    assert last["last_rendered"] >= TINY.power_last  # every trial: rendered or estimated
    assert last["last_rendered"] + last["last_pending"] == TINY.power_trials
    assert result["pooled"]["trials"] == TINY.trials
    kinds = result["grader"]["kinds"]
    assert result["grader"]["trial_seed"] == result["trial_seed"]  # its seeds move with it
    assert kinds["correct"]["n"] == TINY.calibrations * TINY.submissions
    assert kinds["global_0.05"]["biased"] == kinds["global_0.05"]["n"]
    for v in kinds.values():   # biased at α: the family p-value at most α, so fewer at less
        at = [v["biased_at"][f"{a:g}"] for a in cal.ALPHAS]
        assert at[0] == v["biased"] and at == sorted(at, reverse=True)


def test_pooled_false_alarms_count_a_config_of_the_same_flags_once():
    def config(scene, args, biased):
        return {"scene": scene, "args": args, "trials": 200,
                "false_alarms": {f"{a:g}": {"biased": biased} for a in cal.ALPHAS}}

    p = cal.pooled([config("a", "-m 1", 1), config("a", "-m 1", 1), config("b", "-m 1", 0)])
    assert (p["configs"], p["trials"]) == (2, 400)
    assert p["false_alarms"]["0.001"]["biased"] == 1
    assert p["false_alarms"]["0.001"]["upper_95"] == pytest.approx(cal.upper_bound(1, 400))


def test_the_trials_resume_from_their_cache(result, root):
    run = SceneRun.load(SCENE, view=PRESET.view)
    planned = {p.name: p for p in run.plan(PRESET).configs}["direct_light"]
    path = cal._trial_cache(run, planned.config, PRESET, TINY.power_last, cal.TRIAL_SEED,
                            root / "trials")
    trials = json.loads(path.read_text())
    assert len(trials) == TINY.trials
    for t in trials:   # the deciding stage's most significant block, for the sign split
        assert t["sign"] in ("dark", "bright") and len(t["worst_block"]) == 2
        assert (t["worst_t"] < 0) == (t["sign"] == "dark")


def test_configs_on_a_pool_give_the_same_rows(result, root):
    """Each config is a task (`config_trials`): run by a worker process, from the same
    trial cache, its row is the one the inline run wrote."""
    from harness.executor import make_executor

    with make_executor("local", workers=2) as pool:
        pooled = cal.run_bench(TINY, PRESET, ref_cache=root / "ref", scenes=[SCENE],
                               cache=root / "trials", grader=False, executor=pool)
    drop = {"seconds"}
    assert [{k: v for k, v in c.items() if k not in drop} for c in pooled["configs"]] == \
        [{k: v for k, v in c.items() if k not in drop} for c in result["configs"]]


def test_grader_calibrations_on_a_pool_give_the_same_counts_and_resume(result, root,
                                                                       monkeypatch):
    """Each calibration is a task (`calibration_trials`): on two workers, and for a subset
    of the kinds, the counts are the inline run's; run again, they come from the cache,
    nothing graded."""
    from harness.executor import make_executor

    run, config = cal.grader_setting(PRESET)
    kinds = ("correct", "global_0.05")
    with make_executor("local", workers=2) as pool:
        g = cal.grader_trials(run, config, TINY, ref_cache=root / "ref", cache=root / "trials",
                              kinds=kinds, executor=pool)
    assert g["kinds"] == {k: result["grader"]["kinds"][k] for k in kinds}

    def no_grading(*args, **kwargs):
        raise AssertionError("graded again")
    monkeypatch.setattr(cal, "Grader", no_grading)
    again = cal.grader_trials(run, config, TINY, ref_cache=root / "ref",
                              cache=root / "trials", kinds=kinds)
    assert again["kinds"] == g["kinds"]

def test_each_stage_counts_the_p_values_of_the_trials_that_reached_it():
    """Stage k's QQ tail is over every trial that rendered stage k; the last stage's over
    the blocks the skewness rule trusts only (where a rejection is `biased`), and a tail
    heavier than uniform shows as points below the band."""
    low = [1e-6] * 12
    def trial(*stages):
        return {"block_p": [{"p": st, "trusted": [True] * (len(st) - 1) + [False]}
                            for st in stages]}
    trials = [trial([0.5, 0.2], [0.3, 1e-9]), trial([0.9, 0.1]), trial(low, low, low)]
    first, second, last = (cal.stage_summary(trials, k) for k in range(3))
    assert (first["trials"], first["blocks"]) == (3, 16)
    assert (second["trials"], second["blocks"]) == (2, 14)
    assert (last["trials"], last["blocks"]) == (1, 11) and last["trusted_only"]
    assert last["below_band"] > 0 and first["below_band"] > 0
    flat = cal.stage_summary([trial(list(np.linspace(0.001, 1, 400)))], 0)
    assert flat["below_band"] == 0


def test_the_procedure_confirms_skewed_stages_and_the_last_one_decides(monkeypatch):
    """As harness.pipeline.judge: a stage rejected only by too-skewed blocks is confirmed
    at more samples, not stopped at `cannot tell`; only the last stage's skewness can
    make the verdict `cannot tell`, and any stage that does not reject makes it
    `consistent`.  Stages here are (rejects, rejects in a block the skewness rule trusts)."""
    monkeypatch.setattr(cal, "rejected_validly", lambda stage, alpha: stage)
    skewed, valid, quiet = (True, False), (True, True), (False, False)
    assert cal.procedure([skewed], 0.01) == "pending"
    assert cal.procedure([valid, skewed], 0.01) == "pending"
    assert cal.procedure([valid, skewed, skewed], 0.01) == "cannot tell"
    assert cal.procedure([skewed, skewed, valid], 0.01) == "biased"
    assert cal.procedure([valid, quiet], 0.01) == "consistent"


def test_every_stage_has_a_reference_of_its_own_far_sharper_than_it(monkeypatch):
    """The last stage renders CONFIRM_FACTOR² × the spp: judged against the first stage's
    reference, that reference would hold most of its variance, and its one error would be
    shared by every trial's deciding test.  Each stage gets its own, with at least
    REFERENCE_BOOST × the stage's spp, under seeds of its own."""
    asked = []
    monkeypatch.setattr(cal, "render_reference",
                        lambda run, cfg, spp, cache_dir: asked.append((cfg, spp)))
    config = PRESET.base()
    for k in range(cal.CONFIRM_STAGES + 1):
        cal.stage_reference(None, config, k, PRESET, None)
    ours = [PRESET.spp * cal.CONFIRM_FACTOR**k for k in range(cal.CONFIRM_STAGES + 1)]
    assert all(spp >= cal.REFERENCE_BOOST * n for (_, spp), n in zip(asked, ours, strict=True))
    assert asked[0][1] == cal.REFERENCE_BOOST * PRESET.ref_spp
    assert len({cfg.seed for cfg, _ in asked}) == len(asked)


def test_the_report_section_reads_the_json(result, tmp_path):
    source = tmp_path / "calibration.json"
    assert not calibration_section(tmp_path, source)["available"]
    source.write_text(json.dumps(result))
    section = calibration_section(tmp_path, source)
    assert section["available"] and len(section["rows"]) == 2   # the config, then pooled
    assert section["rows"][-1][0] == "all 1 distinct configs, pooled"
    assert (tmp_path / section["qq"]).is_file() and (tmp_path / section["power"]).is_file()
    source.write_text("{")
    assert "error" in calibration_section(tmp_path, source)
