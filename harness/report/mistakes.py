"""The report's "Known mistakes" section: what each catalogued homework mistake
(renderer.mistakes) does to one config of a scene, and how often the grader names it.

Per scene, the plan's deepest accumulating config of at most SHOWN_DEPTH bounces (deep
enough for every mistake, shallow enough that one bounce more or less still shows) is
rendered by our renderer, correct and
with each mistake that changes its image switched on (same seed, so the ratio shows the
mistake, not noise), at the preset's size and spp: the two images and log2 of their
luminance ratio.  The detection rate comes from `python -m harness.bench mistakes`'s JSON
at BENCH_JSON below the cache root, when a bench has been run; its content is part of the
item's key, so a new bench run refreshes the section.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from harness.bench.mistakes import default_json
from harness.compare import error_map_png, luminance
from harness.pipeline import SceneRun
from harness.plan import Plan
from harness.report.items import RATIO_FLOOR, Context, Item, _finite, _guarded, _rel
from renderer.config import Config
from renderer.imageio import write_png
from renderer.mistakes import CATALOGUE

SHOWN_DEPTH = 5


def detection_rates(path: Path) -> dict[str, dict]:
    """Per mistake, the bench's figures (trials, named right, its rate, how many trials it
    was indistinguishable from another mistake, whether it is detectable anywhere); empty
    without a readable bench JSON."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        rows = record["mistakes"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {name: {"trials": r["trials"], "right": r["right"],
                   "rate": r["right"] / r["trials"] if r["trials"] else None,
                   "indistinguishable": r.get("indistinguishable", 0),
                   "detectable": any(d["detectable"] for d in r["detectable"].values()),
                   "size": record.get("size", "")}
            for name, r in rows.items()}


def applicable(run: SceneRun, config: Config) -> list[str]:
    """The catalogued mistakes that change `config`'s image as the report renders it:
    through the run's camera (the preset's view, SceneRun.camera), which can show an
    emitter the binary's camera for the same -r leaves out (no_zero_bounce)."""
    camera = run.camera(config)
    return [n for n, m in CATALOGUE.items() if m.applies(run.scene, config, camera)]


def mistakes_item(ctx: Context, work_run: SceneRun, slug: str, plan: Plan) -> Item | None:
    """The section's item for one scene, or None when the plan has no accumulating config
    with direct light."""
    shown = [p for p in plan.configs if p.config.accumulate and p.config.max_depth >= 1
             and not p.config.adaptive]
    if not shown:
        return None
    base = max(shown, key=lambda p: (p.config.max_depth <= SHOWN_DEPTH, p.config.max_depth,
                                     p.config.light_samples)).config
    names = applicable(work_run, base)
    camera = work_run.camera(base)
    bench_path = default_json(ctx.ref_cache.parent)
    bench = bench_path.read_bytes() if bench_path.is_file() else b""

    def run() -> dict:
        folder = ctx.folder / "img" / slug
        ok = ctx.ours.render(work_run.scene, base, accel=work_run.accel, camera=camera)
        correct = ctx.output(folder / "mistake-none.png")
        write_png(correct, ok.mean, watermark=False)
        y_ok = luminance(ok.mean)
        lit = y_ok > RATIO_FLOOR * max(float(y_ok.max()), 1e-300)
        rates = detection_rates(bench_path)
        rows = []
        for name in names:
            bad = ctx.ours.render(work_run.scene, base.with_(mistake=name),
                                  accel=work_run.accel, camera=camera)
            y = luminance(bad.mean)
            # only where the correct image is lit: elsewhere y_ok can be a denormal
            ratio = np.divide(np.maximum(y, 0.0), y_ok, out=np.full_like(y, np.nan),
                              where=lit)
            with np.errstate(divide="ignore"):   # a black mistake pixel: log2(0) = −inf
                log_ratio = np.log2(ratio)
            images = {"mistake": ctx.output(folder / f"mistake-{name}.png"),
                      "ratio": ctx.output(folder / f"mistake-{name}-ratio.png")}
            write_png(images["mistake"], bad.mean, watermark=False)
            error_map_png(images["ratio"], np.clip(log_ratio, -2.0, 2.0), cmap="RdBu_r",
                          vmin=-2.0, vmax=2.0, label="log2(mistake / correct luminance)")
            m = CATALOGUE[name]
            rows.append({"name": name, "function": m.function, "effect": m.summary,
                         "difference": _finite(float(y.sum() / y_ok.sum() - 1.0))
                         if y_ok.sum() > 0 else None,
                         "bench": rates.get(name),
                         "images": {k: _rel(ctx, v) for k, v in images.items()}})
        sizes = sorted({r["size"] for r in rates.values()})
        return {"name": "mistakes", "args": str(base), "correct": _rel(ctx, correct),
                "bench_size": ", ".join(sizes) or None, "rows": rows}

    key = ctx.outputs.key({"item": "mistakes", "slug": slug, "names": names,
                           "bench": hashlib.sha256(bench).hexdigest(),
                           **ctx.digests(work_run, base)})
    ours = [(base, "radiance")] + [(base.with_(mistake=n), "radiance") for n in names]
    return Item("mistakes", _guarded(run, {"name": "mistakes"}), key, ours)
