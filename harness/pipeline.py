"""Render one config in both renderers and compare: what the gates, `harness.compare` and
the report share.

A `Preset` fixes resolution, our spp, the reference's spp and the test's block size and α;
a `SceneRun` holds what is computed once per scene (the loaded scene, its BVH, its plan);
`run_config` renders ours, fetches or renders the Mitsuba reference, and compares.
"""

from __future__ import annotations

import dataclasses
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
    size in pixels; family-wise α of one comparison; view: the -r W H whose field of view
    the camera takes (None: width × height itself).

    The binary's field of view narrows with -r (DESIGN.md): at 96×72 it is a 6° crop of
    the scene.  With view = (480, 360) a small preset shows what `-r 480 360` shows, at
    fewer pixels: each pixel's expectation is the mean of the 480×360 pixels it covers.

    Blocks: Welch's test needs each block mean of our render close to normal, with a
    sample variance that sees the estimator's spread.  Rare paths break that where a block
    is too small to draw them: uniform hemisphere sampling finds the Cornell light at
    grazing angles beside it about once per 3,000 samples (each worth ~8), and at `quick`
    with 8-pixel blocks (4,096 samples) whole blocks there drew no hit, so their sample
    variance was 0 and a correct render was rejected at p < 10⁻¹⁰⁰ (the cow's shadowed
    side, lit by rare indirect paths, does the same at `-r 120 90` with 8-pixel blocks).
    So a block must also hold well-sampled surfaces.  `ci`, `tiny` and `quick` use a
    quarter of their width, the same 120×120 pixels of the 480×360 view (`quick` fails at
    8 and 16, seeds 0–3); `full`, with 4× the samples per pixel, passes at 40 and fails at
    16 and 24 (seeds 0–2).  With these blocks no planned config falsely rejects in 111 × 7
    `ci` (seeds 0–6), 111 × 4 `quick` and 108 × 4 `tiny` runs (seeds 0–3)."""

    name: str
    width: int
    height: int
    spp: int
    ref_spp: int
    block: int = 8
    alpha: float = 0.01
    view: tuple[int, int] | None = None

    def base(self, seed: int = 0) -> Config:
        return Config(spp=self.spp, light_samples=1, width=self.width, height=self.height,
                      seed=seed)


PRESETS = {
    "ci": Preset("ci", 48, 36, 64, 256, block=12, view=(480, 360)),
    "tiny": Preset("tiny", 32, 24, 16, 64, block=8, view=(480, 360)),  # report tests
    "quick": Preset("quick", 96, 72, 64, 256, block=24, view=(480, 360)),
    "full": Preset("full", 480, 360, 256, 2048, block=40),
}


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
        from renderer.accel import build_accel
        from renderer.collada import load

        t0 = time.perf_counter()
        path = Path(path)
        scene = load(path)
        accel = build_accel(scene)
        return cls(path.stem, path, scene, accel, time.perf_counter() - t0, view)

    def plan(self, preset: Preset, seed: int = 0) -> Plan:
        return plan(self.scene, preset.base(seed))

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
    from renderer.render import render

    return render(run.scene, config, accel=run.accel, camera=camera)


def render_reference(run: SceneRun, config: Config, ref_spp: int, *,
                     cache_dir: Path = DEFAULT_CACHE, refresh: bool = False) -> RenderResult:
    """The Mitsuba reference for `config` (its expected image) at ref_spp samples.

    Adaptive sampling draws the same samples as fixed sampling and only stops early, so
    its reference is the fixed-spp one; the comparison tests its sums, which the stopping
    rule leaves unbiased (harness.compare.stopped_difference)."""
    from harness.reference import reference

    return reference(run.scene, run.camera(config), reference_config(config, ref_spp),
                     cache_dir=cache_dir, refresh=refresh)


def reference_config(config: Config, ref_spp: int) -> Config:
    """The config Mitsuba renders as `config`'s reference (its own seed, fixed spp)."""
    return config.with_(spp=ref_spp, adaptive_batch=0, seed=config.seed + 1_000_003)


def run_config(run: SceneRun, planned: Planned, preset: Preset, *,
               cache_dir: Path = DEFAULT_CACHE, refresh: bool = False,
               alpha: float | None = None, ours_cache=None) -> Outcome:
    """Render ours and the reference for one planned config and compare them."""
    ours = render_ours(run, planned.config, ours_cache)
    ref = render_reference(run, planned.config, preset.ref_spp, cache_dir=cache_dir,
                           refresh=refresh)
    comparison = compare(ours, ref, block=preset.block,
                         alpha=preset.alpha if alpha is None else alpha,
                         stopped=planned.config.adaptive)
    return Outcome(planned, ours, ref, comparison)
