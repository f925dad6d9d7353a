"""Render one config in both renderers and compare: what the gates, `harness.compare` and
the report share.

A `SceneRun` holds what is computed once per scene (the loaded scene, its BVH, its plan);
`judge` renders ours, fetches or renders the Mitsuba reference, and compares them in two
stages (a rejection is confirmed at more samples before it counts); `run_config` does that
for a planned config with the settings of a `harness.plan.Preset` (resolution, spp on both
sides, block size, α).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from harness import caches
from harness.compare import Comparison, compare
from harness.mitsuba.reference import reference
from harness.plan import (
    CONFIRM_BUDGET,
    CONFIRM_FACTOR,
    Plan,
    Planned,
    Preset,
    confirm_config,
    plan,
    reference_config,
)
from renderer.accel import build_accel
from renderer.camera import Camera, place
from renderer.collada import load
from renderer.config import Config
from renderer.render import render
from renderer.result import RenderResult
from renderer.scene import Scene
from renderer.semantics import PHYSICAL

DEFAULT_CACHE = caches.REFERENCE


@dataclass
class SceneRun:
    """Everything computed once per scene: the scene and its BVH."""

    name: str
    path: Path
    scene: Scene
    accel: object = field(repr=False, default=None)
    load_seconds: float = 0.0
    view: tuple[int, int] | None = None  # see Preset.view

    @classmethod
    def load(cls, path: str | Path, view: tuple[int, int] | None = None) -> SceneRun:
        t0 = time.perf_counter()
        path = Path(path)
        scene = load(path)
        accel = build_accel(scene)
        return cls(path.stem, path, scene, accel, time.perf_counter() - t0, view)

    def plan(self, preset: Preset, seed: int = 0, semantics: str = PHYSICAL) -> Plan:
        return plan(self.scene, preset.base(seed).with_(semantics=semantics))

    def camera(self, config: Config) -> Camera:
        if self.view is None:
            return place(self.scene, config.width, config.height)
        return dataclasses.replace(place(self.scene, *self.view), width=config.width,
                                   height=config.height)


@dataclass
class Outcome:
    """One config of one scene, both renders and their comparison."""

    planned: Planned
    ours: RenderResult
    ref: RenderResult
    comparison: Comparison

    @property
    def passed(self) -> bool:
        return self.comparison.verdict == "consistent"


def render_ours(run: SceneRun, config: Config, cache=None) -> RenderResult:
    """Our render of `config`; through `cache` (a harness.render_cache.RenderCache) when
    given, so an unchanged renderer never renders the same thing twice."""
    camera = run.camera(config)
    if cache is not None:
        return cache.render(run.scene, config, accel=run.accel, camera=camera)
    return render(run.scene, config, accel=run.accel, camera=camera)


def render_reference(run: SceneRun, config: Config, ref_spp: int, *,
                     cache_dir: Path = DEFAULT_CACHE, refresh: bool = False) -> RenderResult:
    """The Mitsuba reference for `config` (its expected image) at ref_spp samples.

    Adaptive sampling draws the same samples as fixed sampling and only stops early, so
    its reference is the fixed-spp one; the comparison tests its sums, which the stopping
    rule leaves unbiased (harness.compare.stopped_difference)."""
    return reference(run.scene, run.camera(config), reference_config(config, ref_spp),
                     cache_dir=cache_dir, refresh=refresh)


def judge(run: SceneRun, config: Config, ref_spp: int, ours: Callable[[Config], RenderResult],
          *, block: int, alpha: float, cache_dir: Path = DEFAULT_CACHE,
          refresh: bool = False) -> tuple[RenderResult, RenderResult, Comparison]:
    """The two-stage test of `ours` (a function rendering a config) against the reference:
    our render of `config`, its reference, their comparison, whose verdict is the whole
    procedure's.

    Why two stages: where our estimator is heavy-tailed (light sampling of glossy surfaces
    without MIS, hemisphere sampling near small lights), a block that has not yet drawn its
    rare bright paths has a low mean and a small sample variance, while Mitsuba's MIS
    reference is light-tailed; Welch's t is then far more often "too dark" than α says.  So
    a rejection is re-tested with CONFIRM_FACTOR × the samples on both sides under fresh
    seeds (harness.plan.confirm_config), where the block means' skewness is a quarter, and
    the verdict is `biased` only if that test rejects too.  The false-alarm rate of the
    procedure is at most the second test's, P(first ∧ second) ≤ P(second) ≤ α, whatever
    the first stage does; a real bias passes both (the second has twice the resolution).
    Beyond CONFIRM_BUDGET samples the verdict is `cannot tell`, never `biased`; so is a
    confirmation whose rejected blocks are all too skewed for the t-test to hold
    (harness.compare.SKEW_MAX)."""
    test = ours(config)
    ref = render_reference(run, config, ref_spp, cache_dir=cache_dir, refresh=refresh)
    first = compare(test, ref, block=block, alpha=alpha, stopped=config.adaptive)
    if first.welch.reject:
        again = confirm_config(config)
        spp2 = ref_spp * CONFIRM_FACTOR
        if config.width * config.height * (again.spp + spp2) > CONFIRM_BUDGET:
            first.over_budget = again.spp
        else:
            ref2 = render_reference(run, again, spp2, cache_dir=cache_dir, refresh=refresh)
            first.confirmation = compare(ours(again), ref2, block=block, alpha=alpha,
                                         stopped=config.adaptive)
    return test, ref, first


def run_config(run: SceneRun, planned: Planned, preset: Preset, *,
               cache_dir: Path = DEFAULT_CACHE, refresh: bool = False,
               alpha: float | None = None, ours_cache=None) -> Outcome:
    """Render ours and the reference for one planned config and judge them (`judge`)."""
    ours, ref, comparison = judge(
        run, planned.config, preset.ref_spp, lambda cfg: render_ours(run, cfg, ours_cache),
        block=preset.block, alpha=preset.alpha if alpha is None else alpha,
        cache_dir=cache_dir, refresh=refresh)
    return Outcome(planned, ours, ref, comparison)
