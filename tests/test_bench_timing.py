"""The comparing benchmarks' one timer: sides take turns round by round, so a change in
the machine's speed while a bench runs lands on both sides of a ratio alike."""

import numpy as np

from harness.bench import render as bench
from harness.bench.timing import best_times, least, take_turns
from renderer.config import Config


def test_sides_take_turns_and_every_call_is_timed():
    calls = []
    times = take_turns({"ours": lambda k: calls.append(("ours", k)),
                        "theirs": lambda k: calls.append(("theirs", k))}, 3)
    assert calls == [(n, k) for k in range(3) for n in ("ours", "theirs")]
    assert {k: len(t) for k, t in times.items()} == {"ours": 3, "theirs": 3}
    assert all(w >= 0 and c >= 0 for t in times.values() for w, c in t)


def test_best_times_leave_out_the_warm_up_round():
    calls = []
    best = best_times({"ours": lambda: calls.append("ours"),
                       "theirs": lambda: calls.append("theirs")}, 2)
    assert calls == ["ours", "theirs"] * 3
    assert set(best) == {"ours", "theirs"}
    assert least([(3.0, 1.0), (2.0, 2.0)]) == (2.0, 1.0)  # each its own minimum


def test_convergence_series_times_ours_and_mitsuba_in_turn(monkeypatch):
    """The report's seconds-against-spp series: per spp a first render of each side, then
    `repeat` rounds of one each, never one side's renders all before the other's."""
    calls = []
    monkeypatch.setattr(bench, "import_mitsuba", lambda: None)
    monkeypatch.setattr(bench, "build_accel", lambda scene: None)
    monkeypatch.setattr(bench, "reference_scene", lambda scene, config: scene)
    monkeypatch.setattr(bench, "load_scene", lambda *a, **kw: None)
    monkeypatch.setattr(bench, "render", lambda scene, cfg, **kw: calls.append(("ours", cfg.spp)))
    monkeypatch.setattr(bench, "mitsuba_render", lambda mi_scene, spp, seed:
                        calls.append(("mitsuba", spp)) or np.zeros(1))
    out = bench.series_seconds(None, None, Config.parse("-s 1"), [2, 4], repeat=2)
    assert calls == [(side, n) for n in (2, 4) for _ in range(3) for side in ("ours", "mitsuba")]
    for side in ("ours", "mitsuba"):
        assert len(out[side]["seconds"]) == len(out[side]["first_excess_s"]) == 2
    assert out["spp"] == [2, 4] and out["repeat"] == 2
