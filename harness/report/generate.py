"""The comparison write-up: every homework part of every scene beside Mitsuba 3.

    python -m harness.report                       # bundled scenes, quick preset
    python -m harness.report --scenes ../shared/cs184-scenes/sky --out reports/sky
    python -m harness.report --full                # the publication preset
    python -m harness.report --preset ci           # any preset of harness.plan

It prints an estimate before it starts (a ray-count model calibrated by one small render
per scene, see harness.report.estimate), shows a progress bar per scene and per config, and
ends with the path of index.html and a one-line summary.  The report is written into a
temporary folder beside the target and renamed into place at the end, so an interrupted
run leaves the previous report whole; both renderers' caches (harness.render_cache for
ours, harness.mitsuba.reference for Mitsuba) make the next run pick up where it stopped.

Verdicts: each config's staged Welch block test (harness.pipeline.judge: a rejection
counts only when a render at more samples confirms it) runs at α_config = 1 − (1 − α)^(1/N)
for the N configs of the report (Šidák), as the gates do, so a correct renderer shows a
false "biased" anywhere in the whole report with probability at most α (the preset's α,
0.01).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import glob
import os
import shutil
import time
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from harness import caches, envinfo
from harness.executor import Executor, prefetch
from harness.mitsuba import mitsuba_variant, mitsuba_version
from harness.pipeline import SceneRun
from harness.plan import Plan, Preset
from harness.render_cache import RenderCache
from harness.report.bench import run_bench
from harness.report.calibration import INJECTED_SOURCE, calibration_section, injected_section
from harness.report.estimate import estimate
from harness.report.html import write_report
from harness.report.items import (
    Context,
    Item,
    SceneWork,
    describe,
    figure_scene,
    part_views,
    report_tasks,
    scene_work,
    slugify,
)
from harness.report.mistakes import mistakes_item
from harness.report.outputs import OutputCache
from harness.report.properties import property_section
from harness.report.stability import stability_summary
from harness.report.text import duration
from harness.stats import RESOLUTION
from renderer import fsutil
from renderer.errors import UserError, printable
from scenes.make_scenes import bundled_scenes

REPORT_FORMAT = 1


# -- inputs --------------------------------------------------------------------------------

def resolve_scenes(items: list[str] | None) -> list[Path]:
    """Scene files from folders (their *.dae, sorted) and files; default: the bundled
    scenes.  Duplicates are dropped; a missing path or an empty folder is a UserError."""
    if not items:
        return bundled_scenes()
    out: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.glob("*.dae") if p.is_file())
            if not found:
                raise UserError("folder holds no .dae scene files", path=item)
            out += found
        else:
            fsutil.regular_file(path, "scene file or folder")
            out.append(path)
    seen: set[Path] = set()
    return [p for p in out if not (p.resolve() in seen or seen.add(p.resolve()))]


def default_out(preset: Preset, scene_args: list[str] | None) -> Path:
    if not scene_args:
        return Path("reports") / preset.name
    first = Path(scene_args[0])
    return Path("reports") / slugify(f"{first.stem or first.name}-{preset.name}", set())


# -- estimate ------------------------------------------------------------------------------

# -- output --------------------------------------------------------------------------------

def _swap_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished folder onto `out`; the old report is moved aside first and
    removed once the new one is in place, even when a stop signal arrives meanwhile.  (A
    kill between the two renames leaves the old one aside: `_recover` puts it back.)"""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
    try:
        os.replace(tmp, out)
    finally:
        if old is not None:
            if out.exists():
                shutil.rmtree(old)
            else:  # the new report never arrived: the old one goes back
                os.replace(old, out)


def _recover(out: Path) -> None:
    """What a killed run left beside `out`: its temporary folders go, and a previous
    report it had moved aside comes back if nothing took its place."""
    name = glob.escape(out.name)  # a name holding * or [ matches only itself
    for stale in out.parent.glob(f".{name}.partial-*"):
        shutil.rmtree(stale, ignore_errors=True)
    for old in sorted(out.parent.glob(f".{name}.old-*")):
        if out.exists():
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(old, out)


# -- the run -------------------------------------------------------------------------------

def columns(works: list[SceneWork]) -> list[str]:
    """Config names in plan order, across all scenes (the overview table's columns)."""
    out: list[str] = []
    for w in works:
        out += [n for n in w.plan.names() if n not in out]
    return out


def run_item(item: Item, ctx: Context) -> dict:
    """The item's record: from the output cache (nothing renders; its renders count as
    cache hits) or made now and stored there unless it failed."""
    rec = ctx.outputs.load(item.key, ctx.folder)
    if rec is not None:
        for side in ("ours", "mitsuba"):
            if isinstance(rec.get(side), dict):
                rec[side]["cache"] = "hit"
        rec["output_cache"] = "hit"
        return rec
    ctx.files.clear()
    rec = item.run()
    if rec.get("verdict") != "error":
        ctx.outputs.store(item.key, rec, ctx.files, ctx.folder)
    rec["output_cache"] = "miss"
    return rec


def run_scene(work: SceneWork, ctx: Context, display: str, position: int = 1) -> dict:
    records: dict[str, dict] = {}
    extras: dict[str, dict] = {}
    names = set(work.plan.names())
    bar = tqdm(work.items, desc=work.slug[:24], position=position, leave=False,
               unit="item", dynamic_ncols=True)
    for item in bar:
        bar.set_postfix_str(item.name)
        rec = run_item(item, ctx)
        (records if item.name in names else extras)[item.name] = rec
        if rec.get("verdict") == "error":
            tqdm.write(printable(f"harness.report: {work.run.name} {item.name}: "
                                 f"{rec['error']}"))
    bar.close()
    return {
        "name": work.run.name, "slug": work.slug, "file": display,
        "contents": describe(work.run, ctx.preset),
        "plan": {"configs": work.plan.names(), "left_out": dict(work.plan.left_out)},
        "configs": [records[n] for n in work.plan.names()],
        "normals": extras.get("normals"),
        "convergence": extras.get("convergence"),
        "course": extras.get("course"),
        "spp_figure": extras.get("spp_figure"),
        "mistakes": extras.get("mistakes"),
        "parts": part_views(ctx, work.slug, records),
    }


def select_configs(work: SceneWork, names: list[str] | None) -> SceneWork:
    """The scene's work restricted to the configs `names` (None: all), with the normal
    image and the convergence series kept."""
    if not names:
        return work
    plan = Plan([p for p in work.plan.configs if p.name in names],
                {**work.plan.left_out, "not_selected": "not selected (--configs)"})
    planned = set(work.plan.names())
    items = [i for i in work.items if i.name in names or i.name not in planned]
    return SceneWork(work.run, work.slug, plan, items)


def with_mistakes(ctx: Context, work: SceneWork) -> SceneWork:
    """The scene's work with its "Known mistakes" item (harness.report.mistakes) added."""
    item = mistakes_item(ctx, work.run, work.slug, work.plan)
    return work if item is None else SceneWork(work.run, work.slug, work.plan,
                                               [*work.items, item])


def generate(paths: list[Path], preset: Preset, out: Path, *, cache: Path = caches.ROOT,
             command: str = "", bench: bool = True, configs: list[str] | None = None,
             executor: Executor | None = None, stability: bool = True,
             properties: bool = True) -> dict:
    """Render, compare and write the whole report to `out`; returns report.json's dict.
    configs: only these planned configs; executor: where the renders run (the caches are
    filled through it first when it is parallel, see harness.executor); bench, stability,
    properties: run those sections."""
    t_start = time.perf_counter()
    phases: dict[str, float] = {}  # seconds of each stage, for report.json
    last = t_start

    def lap(name: str) -> None:
        nonlocal last
        now = time.perf_counter()
        phases[name], last = now - last, now

    runs = [SceneRun.load(p, view=preset.view)
            for p in tqdm(paths, desc="loading scenes", leave=False)]
    lap("load")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _recover(out)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    tmp.mkdir()
    try:
        n_configs = sum(len([p for p in r.plan(preset).configs
                             if not configs or p.name in configs]) for r in runs)
        if configs and not n_configs:
            raise UserError(f"no scene plans any of {', '.join(configs)}", where="--configs")
        alpha = 1.0 - (1.0 - preset.alpha) ** (1.0 / max(1, n_configs))
        ctx = Context(tmp, preset, caches.reference_dir(cache),
                      RenderCache(caches.ours_dir(cache)), output_cache(cache), alpha)
        taken: set[str] = set()
        figure = figure_scene(runs, preset)
        works = [with_mistakes(ctx, select_configs(
            scene_work(ctx, r, slugify(r.name, taken), r is figure), configs)) for r in runs]
        guess = estimate(works, ctx, bench=bench, stability=stability, properties=properties)
        lap("estimate")
        # the printed figure is for the whole run: what has passed, plus the model
        guess["elapsed_before"] = time.perf_counter() - t_start
        guess["seconds"] += guess["elapsed_before"]
        print(f"harness.report: {len(works)} scenes, {n_configs} configs at {preset.width}×"
              f"{preset.height}, {preset.spp} spp (Mitsuba {preset.ref_spp}); "
              f"{guess['ours_renders']} of our renders and {guess['mitsuba_renders']} Mitsuba "
              f"references to make; estimated {duration(guess['seconds'])}",
              flush=True)
        if executor is not None:
            prefetch(executor, report_tasks(works, ctx), "renders")
        cols = columns(works)
        scenes = []
        for work, path in zip(tqdm(works, desc="scenes", position=0, unit="scene"), paths,
                              strict=True):
            scene = run_scene(work, ctx, portable(path))
            scene["plan"]["why_not"] = {n: work.plan.why_not(n) for n in cols
                                        if n not in scene["plan"]["configs"]}
            scenes.append(scene)
        lap("scenes")
        records = [c for s in scenes for c in s["configs"]]
        report = {
            "format": REPORT_FORMAT,
            "title": "CS184 path tracer against Mitsuba 3",
            "generated": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "command": command,
            "preset": asdict(preset),
            "alpha": {"report": preset.alpha, "per_config": alpha, "configs": n_configs},
            "columns": cols,
            "scenes": scenes,
            "bench": run_bench(runs, preset, ctx.outputs) if bench else None,
        }
        lap("bench")
        report["stability"] = stability_summary(scenes, preset, ctx.outputs, stability)
        lap("stability")
        report["calibration"] = calibration_section(tmp)
        injected = caches.bench_dir(cache) / INJECTED_SOURCE
        report["injected"] = injected_section(injected, portable(injected))
        report["properties"] = property_section(preset, ctx.outputs) if properties else None
        lap("properties")
        report["environment"] = envinfo.environment()
        weak = [r for r in records if r.get("transport_lit") and (
            r.get("detectable_bias") is None or r["detectable_bias"] > RESOLUTION)]
        report["summary"] = {
            "scenes": len(scenes), "configs": len(records),
            # configs whose ✓ could not have seen a transport bias of RESOLUTION (90%)
            "weak": {"resolution": RESOLUTION, "configs": len(weak),
                     "names": {n: sum(r["name"] == n for r in weak)
                               for n in sorted({r["name"] for r in weak})}},
            "passed": sum(r["verdict"] == "consistent" for r in records),
            "failed": sum(r["verdict"] == "biased" for r in records),
            "undecided": sum(r["verdict"] == "cannot tell" for r in records),
            "errors": sum(r["verdict"] == "error" for r in records),
            "properties_failed": report["properties"]["failed"] if properties else 0,
            "estimate_seconds": guess["seconds"], "estimate": guess,
            "seconds": time.perf_counter() - t_start,
            "ours_cache": {"hits": ctx.ours.hits, "misses": ctx.ours.misses},
            "phases": phases,
        }
        write_report(report, tmp)
        _swap_into_place(tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(tmp)
    return report


def output_cache(cache: Path) -> OutputCache:
    """The report's output cache below the cache root, salted with Mitsuba's identity."""
    return OutputCache(caches.report_dir(cache), {"mitsuba": mitsuba_version(),
                                                  "variant": mitsuba_variant()})


def portable(path: str | os.PathLike) -> str:
    """A path as the report prints it: relative to the working directory (the scene folder
    a reader ran the report from), never the machine's absolute path."""
    return os.path.relpath(path) if os.path.isabs(path) else str(path)
