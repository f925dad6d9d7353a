"""Render one config in both renderers and compare: what the gates, `harness.compare` and
the report share.

A `Preset` fixes resolution, our spp, the reference's spp and the test's block size and α;
a `SceneRun` holds what is computed once per scene (the loaded scene, its BVH, its plan);
`run_config` renders ours, fetches or renders the Mitsuba reference, and compares.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.compare import Comparison, compare
from harness.configs import Plan, Planned, plan
from renderer.camera import Camera, place
from renderer.config import Config
from renderer.result import RenderResult
from renderer.scene import Scene

DEFAULT_CACHE = Path(".cache") / "reference"


@dataclass(frozen=True)
class Preset:
    """name; image size; our spp; the reference's spp (more: a sharper test); Welch block
    size in pixels; family-wise α of one comparison."""

    name: str
    width: int
    height: int
    spp: int
    ref_spp: int
    block: int = 8
    alpha: float = 0.01

    def base(self, seed: int = 0) -> Config:
        return Config(spp=self.spp, light_samples=1, width=self.width, height=self.height,
                      seed=seed)


PRESETS = {
    "ci": Preset("ci", 48, 36, 64, 256, block=12),
    "quick": Preset("quick", 96, 72, 64, 256, block=8),
    "full": Preset("full", 480, 360, 256, 2048, block=16),
}


@dataclass
class SceneRun:
    """Everything computed once per scene: the scene and its BVH."""

    name: str
    path: Path
    scene: Scene
    accel: object = field(repr=False, default=None)
    load_seconds: float = 0.0

    @classmethod
    def load(cls, path: str | Path) -> SceneRun:
        from renderer.accel import build_accel
        from renderer.collada import load

        t0 = time.perf_counter()
        path = Path(path)
        scene = load(path)
        accel = build_accel(scene)
        return cls(path.stem, path, scene, accel, time.perf_counter() - t0)

    def plan(self, preset: Preset, seed: int = 0) -> Plan:
        return plan(self.scene, preset.base(seed))

    def camera(self, config: Config) -> Camera:
        return place(self.scene, config.width, config.height)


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


def render_ours(run: SceneRun, config: Config) -> RenderResult:
    from renderer.render import render

    return render(run.scene, config, accel=run.accel)


def render_reference(run: SceneRun, config: Config, ref_spp: int, *,
                     cache_dir: Path = DEFAULT_CACHE, refresh: bool = False) -> RenderResult:
    """The Mitsuba reference for `config` (its expected image) at ref_spp samples.

    Adaptive sampling converges to the same image as fixed sampling, so its reference is
    the fixed-spp one."""
    from harness.reference import reference

    cfg = config.with_(spp=ref_spp, adaptive_batch=0, seed=config.seed + 1_000_003)
    return reference(run.scene, run.camera(config), cfg, cache_dir=cache_dir,
                     refresh=refresh)


def run_config(run: SceneRun, planned: Planned, preset: Preset, *,
               cache_dir: Path = DEFAULT_CACHE, refresh: bool = False,
               alpha: float | None = None) -> Outcome:
    """Render ours and the reference for one planned config and compare them."""
    ours = render_ours(run, planned.config)
    ref = render_reference(run, planned.config, preset.ref_spp, cache_dir=cache_dir,
                           refresh=refresh)
    comparison = compare(ours, ref, block=preset.block,
                         alpha=preset.alpha if alpha is None else alpha)
    return Outcome(planned, ours, ref, comparison)
