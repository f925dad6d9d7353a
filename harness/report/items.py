"""One scene's share of the report: the work it needs and the records it produces.

`scene_work` lists, before anything renders, every item of a scene — each planned config
(ours + Mitsuba + comparison), the Part 1 normal image, the convergence series — with the
renders each item needs, so the estimate and the progress bars count the same things that
run.  Each item's `run` returns a JSON-able record; `part_views` then regroups a scene's
config records by homework part for the write-up.

Every file goes below the report folder under a sanitized scene slug, never a name taken
from the input.
"""

from __future__ import annotations

import math
import re
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import identity
from harness.bench.render import series_seconds
from harness.compare import RELMSE_EPS, error_map_png, luminance, mean_and_variance
from harness.executor import Planner, Task
from harness.mitsuba.export import LIGHT_SEMANTICS, MATERIAL_SEMANTICS, build_export
from harness.mitsuba.reference import reference_tasks
from harness.pipeline import (
    LIT_SPP,
    SceneRun,
    lit_config,
    render_ours,
    render_reference,
    run_config,
    sees_a_light,
    transport_lit,
)
from harness.plan import (
    DEEP,
    DEPTHS,
    LIGHT_SWEEP,
    Plan,
    Planned,
    Preset,
    bounce_name,
    depth_name,
    light_samples_name,
    reference_config,
)
from harness.render_cache import RenderCache, render_task
from harness.report import plots
from harness.report.outputs import OutputCache
from harness.stats import POWER, block_mean
from renderer.cli import stop_requested
from renderer.config import Config
from renderer.imageio import write_png, write_rate_png
from renderer.result import RenderResult
from renderer.scene import LIGHT_NAMES, MATERIAL_NAMES
from renderer.semantics import COURSE

NORMALS_SPP = 16
CONVERGENCE_HIGH_FACTOR = 4  # the convergence reference has this many times ref_spp
SEEDS = {"ours": 10, "mitsuba": 40, "high": 70, "figure": 100}  # seed bases of the series


@dataclass
class Context:
    """What every item needs: the report folder being written, the preset, the caches and
    the per-comparison α.  files: what the running item has written (for the output
    cache)."""

    folder: Path
    preset: Preset
    ref_cache: Path
    ours: RenderCache
    outputs: OutputCache
    alpha: float
    files: list[Path] = field(default_factory=list)

    def output(self, path: Path) -> Path:
        self.files.append(path)
        return path

    def digests(self, run: SceneRun, config: Config) -> dict:
        """What an item's output depends on besides the code: scene, camera, config."""
        return {"scene": self.ours.scene_digest(run.scene),
                "camera": identity.camera_digest(run.camera(config)),
                "config": config.key()}


@dataclass
class Item:
    """One unit of progress.  ours: (config, shading) renders of ours; refs: (config, spp)
    arguments of render_reference; compares: comparisons it makes (post-processing cost);
    timed: (config, runs) rendered `runs` times by both renderers only to be timed, never
    cached; key: the output cache's key of its record and files."""

    name: str
    run: Callable[[], dict]
    key: str
    ours: list[tuple[Config, str]] = field(default_factory=list)
    refs: list[tuple[Config, int]] = field(default_factory=list)
    compares: int = 0
    timed: list[tuple[Config, int]] = field(default_factory=list)


@dataclass
class SceneWork:
    run: SceneRun
    slug: str
    plan: Plan
    items: list[Item]


def slugify(name: str, taken: set[str]) -> str:
    """A file-name-safe, unique slug: letters, digits, '-' and '_' only, at most 48."""
    base = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-_")[:48] or "scene"
    slug, n = base, 2
    while slug.lower() in taken:
        slug, n = f"{base}-{n}", n + 1
    taken.add(slug.lower())
    return slug


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def luminance_variance(result: RenderResult) -> float:
    """Mean over pixels of the variance of the pixel estimate (luminance): the noise left
    in the image, what roulette and light samples trade against time."""
    _, term, ok = mean_and_variance(result)
    return float(np.mean(term.var[ok])) if ok.any() else math.nan


def relmse_against(test: RenderResult, ref: RenderResult) -> float:
    """relMSE of test against ref with the reference's own noise removed:
    mean(((t − r)² − Var r̄) / (r² + ε)): the test and the reference are independent, so
    E(t − r)² = E(t − L)² + Var r̄ per pixel, and what is left estimates the error against
    the exact image L (the weight uses the reference's own r, a second-order effect)."""
    t, r = test.mean, ref.mean
    w = 1.0 / (r * r + RELMSE_EPS)
    return float(np.mean(((t - r) ** 2 - ref.mean_variance) * w))


def _rel(ctx: Context, path: Path) -> str:
    return path.relative_to(ctx.folder).as_posix()


# -- items ---------------------------------------------------------------------------------

def config_item(ctx: Context, work_run: SceneRun, slug: str, planned: Planned) -> Item:
    base = {"name": planned.name, "part": planned.part, "title": planned.title,
            "args": str(planned.config), "anchor": f"{slug}--{planned.name}"}

    def run() -> dict:
        record = dict(base)
        out = run_config(work_run, planned, ctx.preset, cache_dir=ctx.ref_cache,
                         alpha=ctx.alpha, ours_cache=ctx.ours)
        folder = ctx.folder / "img" / slug
        images = {"ours": ctx.output(folder / f"{planned.name}-ours.png"),
                  "mitsuba": ctx.output(folder / f"{planned.name}-mitsuba.png")}
        write_png(images["ours"], out.ours.mean, watermark=False)
        write_png(images["mitsuba"], out.ref.mean, watermark=False)
        maps = out.comparison.final.write_maps(folder, prefix=f"{planned.name}-")
        images.update({k: ctx.output(Path(v)) for k, v in maps.items()})
        cfg = planned.config
        st = out.ours.stats
        keep = sees_a_light(work_run, planned.config, ctx.ref_cache)
        record.update({
            "verdict": out.comparison.verdict,
            # what the deciding stage could see: a transport bias found with POWER
            # (None: not even 100%; or nothing is lit by transport, as transport_lit says)
            "detectable_bias": out.comparison.final.detectable_bias(keep),
            "transport_lit": transport_lit(planned.config, out.ref.mean, keep),
            "summary": out.comparison.summary(),
            "comparison": out.comparison.to_dict(),
            "ours": {"seconds": st.get("seconds"), "mrays_per_s": st.get("mrays_per_s"),
                     "nan_count": int(st.get("nan_count", 0)), "cache": st.get("cache"),
                     "mean_spp": float(out.ours.count.mean()), "spp": cfg.spp,
                     "variance": _finite(luminance_variance(out.ours)),
                     "relmse_corrected": _finite(relmse_against(out.ours, out.ref))},
            "mitsuba": {"seconds": out.ref.stats.get("seconds"),
                        "cache": out.ref.stats.get("cache"),
                        "spp": out.ref.stats.get("spp")},
            "images": {k: _rel(ctx, Path(v)) for k, v in images.items()},
        })
        if cfg.adaptive:
            rate = ctx.output(folder / f"{planned.name}-rate.png")
            write_rate_png(rate, out.ours.count, cfg.spp)
            record["images"]["rate"] = _rel(ctx, rate)
            record["adaptive"] = {"budget_spp": cfg.spp, "batch": cfg.adaptive_batch,
                                  "tolerance": cfg.adaptive_tol,
                                  "samples_saved": 1.0 - float(out.ours.count.mean()) / cfg.spp,
                                  "min_spp": int(out.ours.count.min()),
                                  "max_spp": int(out.ours.count.max())}
        return record

    key = ctx.outputs.key({"item": "config", "name": planned.name, "slug": slug,
                           "power": POWER,
                           "preset": ctx.preset.name, "ref_spp": ctx.preset.ref_spp,
                           "block": ctx.preset.block, "alpha": ctx.alpha,
                           # only when set, so that a run without keeps its outputs
                           **({"target_bias": ctx.preset.target_bias}
                              if ctx.preset.target_bias else {}),
                           **ctx.digests(work_run, planned.config)})
    return Item(planned.name, _guarded(run, base), key,
                [(planned.config, "radiance")],
                [(planned.config, ctx.preset.ref_spp), (lit_config(planned.config), LIT_SPP)],
                compares=1)


def _guarded(fn: Callable[[], dict], base: dict) -> Callable[[], dict]:
    """Run an item; an exception becomes an "error" record (its `base` fields, shown and
    counted as failed) so one broken config does not lose the rest of the report.  A stop
    signal that C++ code turned into an exception stops the run instead."""
    def run() -> dict:
        try:
            return fn()
        except Exception as err:  # noqa: BLE001 - recorded and shown, never hidden
            stop = stop_requested()
            if stop is not None:
                raise stop() from err
            return {**base, "verdict": "error", "error": f"{type(err).__name__}: {err}",
                    "traceback": traceback.format_exc(limit=6)}
    return run


def normals_config(preset: Preset) -> Config:
    return preset.base().with_(spp=min(NORMALS_SPP, preset.spp))


def normals_item(ctx: Context, work_run: SceneRun, slug: str) -> Item:
    cfg = normals_config(ctx.preset)

    def run() -> dict:
        result = ctx.ours.render(work_run.scene, cfg, accel=work_run.accel,
                                 camera=work_run.camera(cfg), shading="normals")
        path = ctx.output(ctx.folder / "img" / slug / "normals.png")
        write_png(path, result.mean, watermark=False)
        return {"name": "normals", "image": _rel(ctx, path), "args": str(cfg),
                "seconds": result.stats.get("seconds")}

    key = ctx.outputs.key({"item": "normals", "slug": slug, **ctx.digests(work_run, cfg)})
    return Item("normals", _guarded(run, {"name": "normals"}), key, [(cfg, "normals")])


def convergence_config(plan: Plan) -> Planned | None:
    """The config whose error curve the write-up shows: 5 bounces where the scene has
    interreflection, else direct lighting."""
    by_name = {p.name: p for p in plan.configs}
    return by_name.get(depth_name(5)) or by_name.get("direct_light")


def spp_series(spp: int) -> list[int]:
    """2, 4, 8, … spp.  Not 1: one sample is the pixel centre in CS184 (and ours), a
    different estimator from the pixel average the reference converges to."""
    return [1 << k for k in range(1, int(math.log2(max(2, spp))) + 1)]


TIMING_REPEATS = {"full": 2}  # timed renders per point after the first; 5 elsewhere


def convergence_item(ctx: Context, work_run: SceneRun, slug: str, planned: Planned) -> Item:
    """relMSE of ours and of Mitsuba at 2, 4, 8, … spp against an independent Mitsuba
    reference with CONVERGENCE_HIGH_FACTOR × ref_spp; every point has its own seed.  The
    time of a point is not that render's (a cached render's time is whatever the machine
    was doing then, and a first render compiles): it is the median of repeated renders
    after a first one (harness.bench.render.series_seconds), with the one-off costs
    apart."""
    base = planned.config
    series = spp_series(ctx.preset.spp)
    ours = [base.with_(spp=n, seed=SEEDS["ours"] + k) for k, n in enumerate(series)]
    mits = [(base.with_(seed=SEEDS["mitsuba"] + k), n) for k, n in enumerate(series)]
    high = (base.with_(seed=SEEDS["high"]), ctx.preset.ref_spp * CONVERGENCE_HIGH_FACTOR)
    repeat = TIMING_REPEATS.get(ctx.preset.name, 5)

    def run() -> dict:
        ref = render_reference(work_run, high[0], high[1], cache_dir=ctx.ref_cache)
        timing = series_seconds(work_run.scene, work_run.camera(base), base, series, repeat)
        rows = {"ours": [], "mitsuba": []}
        for cfg, s in zip(ours, timing["ours"]["seconds"], strict=True):
            r = render_ours(work_run, cfg, ctx.ours)
            rows["ours"].append((cfg.spp, relmse_against(r, ref), s))
        for (cfg, n), s in zip(mits, timing["mitsuba"]["seconds"], strict=True):
            r = render_reference(work_run, cfg, n, cache_dir=ctx.ref_cache)
            rows["mitsuba"].append((n, relmse_against(r, ref), s))
        drawn = [plots.Series(label, [p[0] for p in pts], [p[1] for p in pts],
                              [p[2] for p in pts], plots.COLORS[key])
                 for key, label, pts in (("ours", "ours", rows["ours"]),
                                         ("mitsuba", "Mitsuba", rows["mitsuba"]))]
        path = ctx.output(ctx.folder / "plots" / f"{slug}-convergence.svg")
        slopes = plots.convergence(path, drawn, ylabel="relMSE (reference noise removed)")
        one_off = {"ours": {"bvh_build_s": timing["ours"]["bvh_build_s"],
                            "first_render_excess_s": max(timing["ours"]["first_excess_s"])},
                   "mitsuba": {"scene_load_s": timing["mitsuba"]["load_s"],
                               "first_render_excess_s":
                                   max(timing["mitsuba"]["first_excess_s"])}}
        return {"name": "convergence", "config": planned.name, "title": planned.title,
                "reference_spp": high[1], "plot": _rel(ctx, path), "repeat": repeat,
                "one_off": one_off,
                "monotone": {k: bool(np.all(np.diff(timing[k]["seconds"]) > 0))
                             for k in ("ours", "mitsuba")},
                "slopes": {"ours": _finite(slopes["ours"]),
                           "mitsuba": _finite(slopes["Mitsuba"])},
                "series": {k: [{"spp": n, "relmse": _finite(e), "seconds": s}
                               for n, e, s in v] for k, v in rows.items()}}

    key = ctx.outputs.key({"item": "convergence", "slug": slug, "series": series,
                           "high_spp": high[1], "repeat": repeat,
                           **ctx.digests(work_run, base)})
    return Item("convergence", _guarded(run, {"name": "convergence"}), key,
                [(c, "radiance") for c in ours], [*mits, high],
                timed=[(base.with_(spp=n), repeat + 1) for n in series])


# Part 4's "sample-per-pixel rates" figure: these counts, with 4 light rays, at depth 5
FIGURE_SPP = (1, 2, 4, 8, 16, 64, 1024)
FIGURE_LIGHT_SAMPLES = 4
FIGURE_DEPTH = 5
# the homework's scene for it and our copy of it, before any other
FIGURE_SCENES = ("CBspheres_lambertian", "cornell_spheres")


def figure_scene(runs: list[SceneRun], preset: Preset) -> SceneRun | None:
    """The one scene the spp figure is rendered on (it costs 1,119 spp of both
    renderers): a FIGURE_SCENES one when there, else the first that plans depth 5 and
    light samples (an area light)."""
    fits = [r for r in runs if {depth_name(FIGURE_DEPTH), light_samples_name(4)}
            <= set(r.plan(preset).names())]
    named = [r for name in FIGURE_SCENES for r in fits if r.name == name]
    return (named or fits or [None])[0]


def spp_figure_item(ctx: Context, work_run: SceneRun, slug: str) -> Item:
    """The homework's spp sweep: ours and Mitsuba at each of FIGURE_SPP, every image with
    the seconds its render took (a single render: the 1-spp ones are dominated by
    start-up, the 1024-spp ones by rendering)."""
    base = ctx.preset.base().with_(light_samples=FIGURE_LIGHT_SAMPLES, max_depth=FIGURE_DEPTH)
    ours = [base.with_(spp=n, seed=SEEDS["figure"] + k) for k, n in enumerate(FIGURE_SPP)]

    def run() -> dict:
        folder = ctx.folder / "img" / slug
        rows = []
        for cfg in ours:
            mine = render_ours(work_run, cfg, ctx.ours)
            ref = render_reference(work_run, cfg, cfg.spp, cache_dir=ctx.ref_cache)
            images = {k: ctx.output(folder / f"spp-{cfg.spp}-{k}.png") for k in ("ours",
                                                                                  "mitsuba")}
            write_png(images["ours"], mine.mean, watermark=False)
            write_png(images["mitsuba"], ref.mean, watermark=False)
            rows.append({"spp": cfg.spp, "args": str(cfg),
                         "ours": {"image": _rel(ctx, images["ours"]),
                                  "seconds": mine.stats["seconds"]},
                         "mitsuba": {"image": _rel(ctx, images["mitsuba"]),
                                     "seconds": ref.stats["seconds"]}})
        return {"name": "spp_figure", "args": str(base.with_(spp=FIGURE_SPP[-1])),
                "rows": rows}

    key = ctx.outputs.key({"item": "spp_figure", "slug": slug,
                           "configs": [c.key() for c in ours],
                           **ctx.digests(work_run, base)})
    return Item("spp_figure", _guarded(run, {"name": "spp_figure"}), key,
                [(c, "radiance") for c in ours], [(c, c.spp) for c in ours])


# The configs "The course binary against physics" shows, one per homework part it changes.
COURSE_VIEWS = ("zero_bounce", "direct_light", "direct_hemisphere", depth_name(5))


def course_item(ctx: Context, work_run: SceneRun, slug: str, plan: Plan) -> Item:
    """The two ground truths side by side (both Mitsuba): per config of COURSE_VIEWS the
    scene plans, the course truth's image, the physical one, their luminance ratio, and
    the relative difference of the whole image and of its most-changed block."""
    by_name = {p.name: p for p in plan.configs}
    shown = [by_name[n] for n in COURSE_VIEWS if n in by_name]
    pairs = [(p, p.config.with_(semantics=COURSE)) for p in shown]

    def run() -> dict:
        folder = ctx.folder / "img" / slug
        rows = []
        for planned, course in pairs:
            phys = render_reference(work_run, planned.config, ctx.preset.ref_spp,
                                    cache_dir=ctx.ref_cache)
            cour = render_reference(work_run, course, ctx.preset.ref_spp,
                                    cache_dir=ctx.ref_cache)
            y_p, y_c = luminance(phys.mean), luminance(cour.mean)
            lit = y_p > RATIO_FLOOR * max(float(y_p.max()), 1e-300)
            with np.errstate(divide="ignore", invalid="ignore"):
                log_ratio = np.where(lit, np.log2(np.maximum(y_c, 0.0) / y_p), np.nan)
            images = {"course": ctx.output(folder / f"{planned.name}-course.png"),
                      "physical": ctx.output(folder / f"{planned.name}-physical.png"),
                      "ratio": ctx.output(folder / f"{planned.name}-course-ratio.png")}
            write_png(images["course"], cour.mean, watermark=False)
            write_png(images["physical"], phys.mean, watermark=False)
            error_map_png(images["ratio"], np.clip(log_ratio, -1.0, 1.0), cmap="RdBu_r",
                          vmin=-1.0, vmax=1.0, label="log2(course / physical luminance)")
            rows.append({"name": planned.name, "part": planned.part, "title": planned.title,
                         "args": str(planned.config),
                         "difference": _finite(float(y_c.sum() / y_p.sum() - 1.0))
                         if y_p.sum() > 0 else None,
                         "largest_block": _largest_block(y_c, y_p, ctx.preset.block),
                         "images": {k: _rel(ctx, v) for k, v in images.items()}})
        return {"name": "course", "reference_spp": ctx.preset.ref_spp, "rows": rows}

    key = ctx.outputs.key({"item": "course", "slug": slug, "ref_spp": ctx.preset.ref_spp,
                           "configs": [c.key() for _, c in pairs],
                           **ctx.digests(work_run, ctx.preset.base())})
    refs = [(cfg, ctx.preset.ref_spp) for p, c in pairs for cfg in (p.config, c)]
    return Item("course", _guarded(run, {"name": "course"}), key, [], refs)


RATIO_FLOOR = 1e-3  # pixels darker than this share of the brightest have no ratio


def _largest_block(y_course: np.ndarray, y_physical: np.ndarray, block: int) -> float | None:
    """The course/physical ratio − 1 of the block (the test's block size) whose mean
    luminance changes most: block means, so that the references' own noise does not pick
    the winner."""
    c, p = block_mean(y_course, block), block_mean(y_physical, block)
    lit = p > RATIO_FLOOR * max(float(p.max()), 1e-300)
    if not lit.any():
        return None
    with np.errstate(divide="ignore"):
        change = np.abs(np.log(np.maximum(c[lit], 1e-300) / p[lit]))
    i = int(np.argmax(change))
    return _finite(float(c[lit][i] / p[lit][i] - 1.0))


def scene_work(ctx: Context, run: SceneRun, slug: str, figure: bool = False) -> SceneWork:
    """figure: this scene carries the homework's spp figure (see figure_scene)."""
    plan = run.plan(ctx.preset)
    items = [config_item(ctx, run, slug, p) for p in plan.configs]
    items.append(normals_item(ctx, run, slug))
    conv = convergence_config(plan)
    if conv is not None:
        items.append(convergence_item(ctx, run, slug, conv))
    items.append(course_item(ctx, run, slug, plan))
    if figure:
        items.append(spp_figure_item(ctx, run, slug))
    return SceneWork(run, slug, plan, items)


# -- what the scene is ---------------------------------------------------------------------

def describe(run: SceneRun, preset: Preset) -> dict:
    """Contents of the scene with the semantics each light and material is rendered with
    (taken from the Mitsuba export, the one place that maps them)."""
    scene = run.scene
    lights = [{"name": scene.lights.names[i] if i < len(scene.lights.names) else f"light{i}",
               "kind": LIGHT_NAMES[int(k)], "semantics": LIGHT_SEMANTICS[int(k)][1],
               "radiance": [float(x) for x in scene.lights.radiance[i]]}
              for i, k in enumerate(scene.lights.kind)]
    kinds = sorted({int(k) for k in scene.materials.kind})
    materials = [{"kind": MATERIAL_NAMES[k],
                  "count": int(np.count_nonzero(scene.materials.kind == k)),
                  "semantics": MATERIAL_SEMANTICS[k][1]} for k in kinds]
    try:
        notes = list(build_export(scene, run.camera(preset.base()), max_depth=1).meta["notes"])
    except Exception as err:  # noqa: BLE001 - the configs will show the same failure
        notes = [f"Mitsuba export failed: {type(err).__name__}: {err}"]
    return {"triangles": scene.n_triangles, "spheres": scene.n_spheres,
            "meshes": len(scene.mesh_names), "lights": lights, "materials": materials,
            "notes": notes, "load_seconds": run.load_seconds}


# -- the write-up's views of a scene's records ---------------------------------------------

def part_views(ctx: Context, slug: str, records: dict[str, dict]) -> dict:
    """Regroup a scene's config records (by name) per homework part, with the derived
    figures each part talks about: noise, time, efficiency, samples saved."""
    ok = {n: r for n, r in records.items() if r.get("verdict") != "error"}
    light = {light_samples_name(n): n for n in LIGHT_SWEEP}
    plain, roulette = depth_name(5), f"{depth_name(5)}_rr"

    def present(names: list[str]) -> list[str]:
        return [n for n in names if n in records]

    views: dict = {
        "direct": present(["direct_light", "direct_hemisphere"]),
        "light_series": present(list(light)),
        "depths": present(["zero_bounce"] + [depth_name(m) for m in DEPTHS]
                          + [f"{depth_name(DEEP)}_rr"]),
        "bounces": present([bounce_name(m) for m in DEPTHS]),
        "roulette": None, "adaptive": "adaptive" if "adaptive" in ok else None,
        "light_plot": None,
    }
    series = [ok[n] for n in light if n in ok]
    if len(series) >= 2:
        path = ctx.folder / "plots" / f"{slug}-light-samples.svg"
        plots.light_samples(path, [light[r["name"]] for r in series],
                            [r["ours"]["relmse_corrected"] or math.nan for r in series],
                            [r["ours"]["seconds"] for r in series])
        views["light_plot"] = _rel(ctx, path)
    if plain in ok and roulette in ok:
        a, b = ok[plain]["ours"], ok[roulette]["ours"]
        views["roulette"] = {
            "without": plain, "with": roulette,
            "time_ratio": _ratio(b["seconds"], a["seconds"]),
            "variance_ratio": _ratio(b["variance"], a["variance"]),
            # efficiency = 1 / (variance × time); > 1: roulette gives more per second
            "efficiency_ratio": _ratio(_product(a["variance"], a["seconds"]),
                                       _product(b["variance"], b["seconds"]))}
    return views


def _product(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a * b


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else _finite(a / b)


# -- what a parallel executor renders first ------------------------------------------------

def report_tasks(works: list[SceneWork], ctx: Context) -> list[Task]:
    """The renders of a report not yet in its caches, ours and Mitsuba, for every item
    whose finished record is not in the output cache (see harness.executor)."""
    plan = Planner()
    for work in works:
        run = work.run
        for item in work.items:
            if ctx.outputs.has(item.key):
                continue
            label = f"{run.name} / {item.name}"
            for cfg, shading in item.ours:
                camera = run.camera(cfg)
                key = ctx.ours.key(run.scene, cfg, shading, camera)
                plan.add(key, ctx.ours.has(key),
                         Task(label, render_task,
                              (run.scene, camera, cfg, shading, str(ctx.ours.folder))))
            for cfg, spp in item.refs:
                rc = reference_config(cfg, spp)
                reference_tasks(plan, label, run.scene, run.camera(rc), rc, ctx.ref_cache)
    return plan.tasks
