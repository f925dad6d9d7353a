"""How long a report run will take, said before it starts.

A render's time is modelled as a fixed part plus its samples times a per-sample cost that
grows with the work a path does: T = F + N·(c₀ + c₁·W), where W is the expected number of
shading points per sample (paths continue past each bounce with the share measured on the
scene, thinned by Russian roulette) weighted by the shadow rays each one casts.  Three
small renders of ours per scene (8 and 64 spp at depth 0, 64 spp at depth 2, at the
preset's resolution) give F, c₀ and c₁ and the continuation share; three Mitsuba renders of
the first scene that needs any (8 and 64 spp at depth 1, 64 spp at depth 3) give Mitsuba's.
Renders already in a cache cost nothing; the per-config work after rendering (comparison,
maps, PNGs) is timed once on synthetic images and added, and so are typical figures for
the BVH bench, the stability cases and the property tests when they are not cached.  The
renders made only to be timed (the convergence plot's) are priced by the model too.

It is a model, not a promise: the report prints it with a margin and records it beside
the measured time in report.json, so its accuracy is visible.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.compare import compare
from harness.mitsuba.reference import reference, reference_export
from harness.pipeline import SceneRun
from harness.plan import Preset, mitsuba_meaning, reference_config
from harness.report.bench import bench_key, bench_scenes
from harness.report.items import Context, SceneWork
from harness.report.properties import properties_key
from harness.report.stability import stability_key
from renderer.config import Config
from renderer.imageio import write_png
from renderer.render import render
from renderer.result import RenderResult
from renderer.scene import DELTA_LIGHTS, LIGHT_AREA

MARGIN = 1.25  # the printed estimate is the model's figure times this
MITSUBA_RR_DEPTH = 5  # Mitsuba's path integrator starts its own roulette here
MITSUBA_RR_KEEP = 0.6  # …and keeps about this share of paths per bounce in a Cornell box
# typical seconds on 2 cores (measured once, not per run), indexed by "is the preset full":
BENCH_SCENE_SECONDS = (15.0, 60.0)  # one scene of the BVH bench (compiling included)
RENDER_TABLE_SECONDS = (15.0, 240.0)  # Part 2's render seconds with and without the BVH
STABILITY_SECONDS = (45.0, 300.0)  # harness.stability's cases, quick and full sizes
PROPERTIES_SECONDS = (15.0, 120.0)  # harness.properties at the quick and full budgets
CAL_DEPTH = 2
CAL_SPP = (8, 64)  # near the presets' own counts: per-sample costs fall as batches grow


@dataclass(frozen=True)
class Cost:
    """T = fixed + samples·(per_sample + per_unit·W) for one renderer on one scene."""

    fixed: float
    per_sample: float
    per_unit: float

    def seconds(self, samples: float, work: float) -> float:
        return self.fixed + samples * (self.per_sample + self.per_unit * work)


@dataclass(frozen=True)
class SceneShape:
    """Measured on one scene: the share of samples that continue past each bounce, shadow
    rays per shading point at -l 1, and the light counts."""

    continuation: float
    shadow_per_vertex: float
    n_area: int
    n_delta: int


def vertices(depth: int, keep: float, *, mitsuba_rr: bool = False) -> float:
    """Expected shading points per sample of a path of at most `depth` bounces."""
    total, alive = 0.0, 1.0
    for k in range(1, depth + 1):
        alive *= keep * (MITSUBA_RR_KEEP if mitsuba_rr and k > MITSUBA_RR_DEPTH else 1.0)
        total += alive
        if alive < 1e-4:
            break
    return total


def work(config: Config, shape: SceneShape) -> float:
    """Our work units per sample: shading points × (1 + shadow rays at each)."""
    keep = shape.continuation * (1.0 - config.roulette)
    if config.hemisphere:
        shadow = 1.0
    else:
        lights = shape.n_area + shape.n_delta
        scale = (shape.n_area * config.light_samples + shape.n_delta) / lights if lights else 1
        shadow = shape.shadow_per_vertex * scale
    return vertices(config.max_depth, keep) * (1.0 + shadow)


def mitsuba_work(cs184_depth: int, shape: SceneShape) -> float:
    return vertices(cs184_depth, shape.continuation, mitsuba_rr=True)


def ours_seconds(config: Config, cost: Cost, shape: SceneShape, *,
                 normals: bool = False) -> float:
    """Seconds of one render of ours (a normals image traces camera rays only)."""
    samples = config.width * config.height * config.spp
    return cost.seconds(samples, 0.0 if normals else work(config, shape))


def mitsuba_seconds(config: Config, cost: Cost, shape: SceneShape) -> float:
    """Seconds of the Mitsuba render behind `config` (a reference config; a bounce-only
    pass traces the paths of both its depths)."""
    samples = config.width * config.height * config.spp
    return sum(cost.seconds(samples, mitsuba_work(d - 1, shape))
               for d in mitsuba_meaning(config).depths)


def _fit(t_small: float, n_small: float, t_big: float, n_big: float, t_work: float,
         units: float) -> Cost:
    """Cost from two renders that differ in samples and one that differs in work."""
    per_sample = max((t_big - t_small) / max(n_big - n_small, 1), 0.5 * t_big / n_big)
    fixed = max(0.0, t_small - n_small * per_sample)
    per_unit = max(0.0, (t_work - t_big) / (n_big * max(units, 1e-9)))
    return Cost(fixed, per_sample, per_unit)


def warm_up(run: SceneRun) -> None:
    """Load the compiled kernels (seconds on the first render of a process), so that the
    calibration measures rendering and not loading."""
    render(run.scene, Config(spp=1, max_depth=CAL_DEPTH, width=8, height=6), accel=run.accel)


def measure_ours(run: SceneRun, preset: Preset) -> tuple[Cost, SceneShape]:
    """Three small renders of ours on this scene (after `warm_up`): CAL_SPP[0] and
    CAL_SPP[1] spp at depth 0, CAL_SPP[1] at depth CAL_DEPTH."""
    base = preset.base().with_(spp=CAL_SPP[1], max_depth=0)
    cam = run.camera(base)

    def timed(cfg: Config) -> dict:
        return render(run.scene, cfg, accel=run.accel, camera=cam).stats

    one = timed(base.with_(spp=CAL_SPP[0]))
    flat, deep = timed(base), timed(base.with_(max_depth=CAL_DEPTH))
    lights = run.scene.lights
    camera, shadow, bounce = deep["camera_rays"], deep["shadow_rays"], deep["bounce_rays"]
    shape = SceneShape(continuation=min(1.0, bounce / max(1, camera)),
                       shadow_per_vertex=shadow / max(1, camera + bounce),
                       n_area=lights.count(LIGHT_AREA),
                       n_delta=sum(lights.count(k) for k in DELTA_LIGHTS))
    pixels = base.width * base.height
    units = work(base.with_(max_depth=CAL_DEPTH), shape)
    return _fit(one["seconds"], CAL_SPP[0] * pixels, flat["seconds"], CAL_SPP[1] * pixels,
                deep["seconds"], units), shape


def measure_mitsuba(run: SceneRun, preset: Preset, shape: SceneShape) -> Cost:
    """Three Mitsuba renders of one scene (after warming both kernels up) into a
    throwaway cache."""
    base = preset.base().with_(max_depth=1)
    cam = run.camera(base)
    with tempfile.TemporaryDirectory(prefix="cs184-estimate-") as tmp:
        def seconds(cfg: Config, seed: int) -> float:
            t0 = time.perf_counter()
            reference(run.scene, cam, cfg.with_(seed=seed), cache_dir=Path(tmp))
            return time.perf_counter() - t0

        # each max_depth is its own kernel: compile both before timing either
        seconds(base.with_(spp=1), 1)
        seconds(base.with_(spp=1, max_depth=3), 5)
        small = seconds(base.with_(spp=CAL_SPP[0]), 2)
        big = seconds(base.with_(spp=CAL_SPP[1]), 3)
        deep = seconds(base.with_(spp=CAL_SPP[1], max_depth=3), 4)
    pixels = base.width * base.height
    # per_unit from depth 1 → 3: the extra shading points of the deeper render
    units = mitsuba_work(3, shape) - mitsuba_work(1, shape)
    cost = _fit(small, CAL_SPP[0] * pixels, big, CAL_SPP[1] * pixels, deep, units)
    # per_sample above includes depth 1's own shading points; move them to per_unit
    per_sample = max(0.0, cost.per_sample - cost.per_unit * mitsuba_work(1, shape))
    return Cost(cost.fixed, per_sample, cost.per_unit)


# -- the whole run --------------------------------------------------------------------------

def _reference_missing(work: SceneWork, ctx: Context) -> list:
    """The reference configs of this scene's items that are not all in the cache."""
    missing, seen = [], set()
    for item in work.items:
        if ctx.outputs.has(item.key):
            continue
        for cfg, spp in item.refs:
            rc = reference_config(cfg, spp)
            meaning = mitsuba_meaning(rc)
            ident = (meaning, rc.spp, rc.seed, rc.width, rc.height)
            if ident in seen:
                continue
            seen.add(ident)
            _, _, key = reference_export(work.run.scene, work.run.camera(rc), rc)
            if not (ctx.ref_cache / f"{key}.exr").is_file():
                missing.append(rc)
    return missing


def _post_seconds(preset: Preset) -> float:
    """Seconds of the work after rendering one config (comparison, 3 maps, 2 PNGs),
    timed on a synthetic render pair."""
    rng = np.random.default_rng(0)
    h, w = preset.height, preset.width

    def fake() -> RenderResult:
        s = rng.random((h, w, 3)) * 4
        return RenderResult(s, s * s / 2, np.full((h, w), 4))

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cs184-estimate-") as tmp:
        a, b = fake(), fake()
        cmp = compare(a, b, block=preset.block, alpha=preset.alpha)
        cmp.summary()
        cmp.write_maps(tmp)
        write_png(Path(tmp) / "a.png", a.mean)
        write_png(Path(tmp) / "b.png", b.mean)
    return time.perf_counter() - t0


def estimate(works: list[SceneWork], ctx: Context, *, bench: bool = True,
             stability: bool = True, properties: bool = True) -> dict:
    """Seconds the run will take: renders not in a cache, priced by the model of
    this module, the post-processing of every comparison to make, and the
    bench, the stability cases and the property tests unless cached (a typical figure
    each, not measured)."""
    ours_s = mits_s = 0.0
    n_ours = n_refs = 0
    mitsuba_cost = None
    for work in works:
        ours_missing = [(c, sh) for item in work.items if not ctx.outputs.has(item.key)
                        for c, sh in item.ours
                        if not ctx.ours.has(ctx.ours.key(work.run.scene, c, sh,
                                                          work.run.camera(c)))]
        refs_missing = _reference_missing(work, ctx)
        timed = [(c, runs) for item in work.items if not ctx.outputs.has(item.key)
                 for c, runs in item.timed]
        if not ours_missing and not refs_missing and not timed:
            continue
        if n_ours + n_refs == 0:
            warm_up(work.run)
        cost, shape = measure_ours(work.run, ctx.preset)
        ours_s += sum(ours_seconds(c, cost, shape, normals=sh == "normals")
                      for c, sh in ours_missing)
        if (refs_missing or timed) and mitsuba_cost is None:
            mitsuba_cost = measure_mitsuba(work.run, ctx.preset, shape)
        mits_s += sum(mitsuba_seconds(rc, mitsuba_cost, shape) for rc in refs_missing)
        ours_s += sum(runs * ours_seconds(c, cost, shape) for c, runs in timed)
        mits_s += sum(runs * mitsuba_seconds(reference_config(c, c.spp), mitsuba_cost, shape)
                      for c, runs in timed)
        n_ours += len(ours_missing)
        n_refs += len(refs_missing)
    todo = sum(i.compares for w in works for i in w.items if not ctx.outputs.has(i.key))
    post = _post_seconds(ctx.preset) * todo if todo else 0.0
    full = ctx.preset.name == "full"
    extra = 0.0
    bench_runs = bench_scenes([w.run for w in works])
    if bench and not ctx.outputs.has(bench_key(bench_runs, ctx.preset, ctx.outputs)):
        extra += BENCH_SCENE_SECONDS[full] * len(bench_runs) + RENDER_TABLE_SECONDS[full]
    if stability and not ctx.outputs.has(stability_key(ctx.preset, ctx.outputs)):
        extra += STABILITY_SECONDS[full]
    if properties and not ctx.outputs.has(properties_key(ctx.preset, ctx.outputs)):
        extra += PROPERTIES_SECONDS[full]
    model = ours_s + mits_s + post + extra
    return {"seconds": model * MARGIN, "ours_seconds": ours_s, "mitsuba_seconds": mits_s,
            "post_seconds": post, "bench_stability_seconds": extra,
            "ours_renders": n_ours, "mitsuba_renders": n_refs}
