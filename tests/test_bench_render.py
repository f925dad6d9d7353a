"""The render bench's fresh-install cold start: a child with an empty numba cache."""

import subprocess
import sys
from pathlib import Path

import pytest

from harness.bench import render as bench
from renderer.config import Config
from renderer.errors import UserError


def test_cold_start_runs_the_cli_on_an_empty_numba_cache(monkeypatch, tmp_path):
    seen = {}

    def fake_run(cmd, env, **kw):
        cache = Path(env["NUMBA_CACHE_DIR"])
        seen.update(cmd=cmd, empty=cache.is_dir() and not any(cache.iterdir()))
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    cold = bench.bench_cold(tmp_path / "scene.dae")
    assert seen["empty"]
    assert seen["cmd"][:3] == [sys.executable, "-m", "renderer"]
    assert seen["cmd"][3:-3] == bench.COLD_FLAGS.split() and seen["cmd"][-1].endswith("scene.dae")
    assert cold["cold_install_s"] >= 0 and cold["cold_install_cpu_s"] >= 0
    ours = {"cold_s": 2.0, "warm_s": 1.0, "repeat": 3, "rays": 1e6, "mrays_per_s": 1.0}
    text = bench.report(Config.parse("-s 1"), tmp_path / "scene.dae", ours, None, cold)
    assert "fresh install (empty numba cache" in text and "goal < 60 s" in text
    assert "staff binary" not in text  # its 42 s is of the default scene and flags only
    default = bench.report(Config.parse(bench.DEFAULT_FLAGS), bench.default_scene(), ours, None)
    assert "CS184 staff binary: 42 s" in default


def test_a_failed_cold_render_is_a_user_error(monkeypatch, tmp_path):
    monkeypatch.setattr(bench.subprocess, "run", lambda cmd, env, **kw:
                        subprocess.CompletedProcess(cmd, 2, "", "x.dae: no scene\n"))
    with pytest.raises(UserError, match="cold render failed .exit 2.: x.dae: no scene"):
        bench.bench_cold(tmp_path / "x.dae")


def test_render_sides_take_turns(monkeypatch):
    calls = []

    def side(name):
        return lambda scene, config, camera: ({}, lambda k: calls.append((name, k)))

    monkeypatch.setattr(bench, "our_side", side("ours"))
    monkeypatch.setattr(bench, "mitsuba_side", side("mitsuba"))
    monkeypatch.setattr(bench, "place", lambda scene, w, h: None)
    ours, mits = bench.bench_sides(None, Config.parse("-s 1"), 2)
    assert calls == [(n, k) for k in range(3) for n in ("ours", "mitsuba")]
    assert ours["repeat"] == mits["repeat"] == 2
    assert {"cold_s", "warm_s", "cold_cpu_s", "warm_cpu_s"} <= ours.keys() & mits.keys()
