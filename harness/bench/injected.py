"""`python -m harness.bench injected`: would the report have seen a real bias?

A report in which no config is flagged means something only if the same procedure flags
a renderer that is wrong.  This benchmark takes the report's own configs, caches and
level (the preset's α split over all N planned configs of the given scenes, Šidák, as
harness.report.generate splits it) and judges each chosen config twice with
harness.pipeline.judge: our render as it is, and our render with a known transport-only
bias injected (every pixel that does not see an emitter scaled by 1 − b, emission left
alone: harness.bench.calibration.transport_scaled).  A correct renderer should come out
`consistent` and then `biased`.

The injected render of every stage is the correct one scaled, so after a report the first
stage renders nothing; a rejection is confirmed at CONFIRM_FACTOR and CONFIRM_FACTOR² × the
samples under fresh seeds, as in the report, and so is a `consistent` whose test cannot see
the preset's target bias (Preset.target_bias); those renders are what this costs.  They
go through the report's caches, so an interrupted run picks up where it stopped.  A config
that renders emission only (`-m 0`) has no transport to bias; it is left out, and the
table says so.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from harness import caches, jsonio
from harness.bench.calibration import transport_scaled
from harness.compare import Comparison
from harness.pipeline import SceneRun, judge, render_ours, sees_a_light, transport_lit
from harness.plan import PRESETS, Planned, Preset
from harness.render_cache import RenderCache
from harness.report.calibration import INJECTED_SOURCE
from harness.report.generate import resolve_scenes
from harness.stats import POWER
from renderer import limits
from renderer.cli import ArgumentParser, run_cli
from renderer.errors import UserError, printable
from renderer.fsutil import write_text

DEFAULT_BIAS = 0.03


def default_json(root: Path = caches.ROOT) -> Path:
    return caches.bench_dir(root) / INJECTED_SOURCE


def biasable(planned: Planned) -> bool:
    """Whether a transport-only bias changes the config's image: not for emission only."""
    return planned.config.max_depth > 0


def chosen(runs: list[SceneRun], preset: Preset, names: list[str] | None,
           per_scene: int | None, seed: int) -> list[tuple[SceneRun, Planned]]:
    """The (scene, config) pairs to judge: every biasable planned config, or those named,
    or `per_scene` of each scene's drawn at random (numpy's generator under `seed`, the
    scenes in the order given)."""
    rng = np.random.default_rng(seed)
    out = []
    for run in runs:
        configs = [p for p in run.plan(preset).configs
                   if biasable(p) and (not names or p.name in names)]
        if per_scene is not None and len(configs) > per_scene:
            configs = [configs[i] for i in sorted(rng.choice(len(configs), per_scene,
                                                             replace=False))]
        out += [(run, p) for p in configs]
    return out


def outcome(cmp: Comparison, keep: np.ndarray) -> dict:
    """A judged config as the table shows it: the verdict, the stages it took, and the
    deciding stage's whole-image relative bias, smallest adjusted p and detectable bias."""
    final = cmp.final
    bias, se = final.welch.region_bias()
    return {"verdict": cmp.verdict, "stages": len(cmp.stages()), "spp": final.spp,
            "relative_bias": bias, "relative_bias_se": se, "p_family": final.welch.p_family,
            "detectable_bias": final.detectable_bias(keep)}


def run(paths: list[Path], preset: Preset, *, bias: float, cache: Path,
        names: list[str] | None = None, per_scene: int | None = None, seed: int = 0,
        progress: Callable[[str], None] = print,
        keep_record: Callable[[dict], None] | None = None) -> dict:
    """Judge the chosen configs of the scenes at `paths` as they are and with the bias
    injected; returns the record (what --json writes).  keep_record: called with the
    record so far after each config (with "done" false until the last), so a run cut
    short still leaves its figures."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    runs = [SceneRun.load(p, view=preset.view) for p in paths]
    n_configs = sum(len(r.plan(preset).configs) for r in runs)
    alpha = 1.0 - (1.0 - preset.alpha) ** (1.0 / max(1, n_configs))
    ours_cache = RenderCache(caches.ours_dir(cache))
    ref_cache = caches.reference_dir(cache)
    pairs = chosen(runs, preset, names, per_scene, seed)
    if not pairs:
        raise UserError("no planned config to judge (a transport bias changes nothing at "
                        "-m 0)", where="--configs" if names else "--scenes")
    left_out = {r.name: [p.name for p in r.plan(preset).configs if not biasable(p)]
                for r in runs}
    rows: list[dict] = []

    def record(done: bool) -> dict:
        return {"preset": preset.name, "target_bias": preset.target_bias,
                "bias": bias, "alpha_report": preset.alpha,
                "alpha_config": alpha, "configs_planned": n_configs,
                "scenes": [str(p) for p in paths], "seed": seed, "per_scene": per_scene,
                "chosen": len(pairs), "done": done, "power": POWER,
                "rows": rows, "summary": counts(rows, bias),
                "left_out": {k: v for k, v in left_out.items() if v},
                "seconds": time.perf_counter() - t0,
                "cpu_seconds": time.process_time() - cpu0}

    for k, (scene, planned) in enumerate(pairs, 1):
        cfg = planned.config
        keep = sees_a_light(scene, cfg, ref_cache)

        def ours(c, scene=scene):
            return render_ours(scene, c, ours_cache)

        def injected(c, ours=ours, keep=keep):
            return transport_scaled(ours(c), keep, 1.0 - bias)

        row = {"scene": scene.name, "config": planned.name, "args": str(cfg)}
        for side, fn in (("correct", ours), ("injected", injected)):
            judged = judge(scene, cfg, preset.ref_spp, fn, block=preset.block, alpha=alpha,
                           cache_dir=ref_cache, target_bias=preset.target_bias)[2]
            row[side] = outcome(judged, keep)
        # hemisphere sampling never finds a delta light: then nothing is lit by transport
        row["transport"] = transport_lit(cfg, judged.ref_mean, keep)
        rows.append(row)
        progress(printable(f"harness.bench injected: {k}/{len(pairs)} {scene.name} "
                           f"{planned.name}: {row['correct']['verdict']}, injected "
                           f"{row['injected']['verdict']}"))
        if keep_record is not None and k < len(pairs):
            keep_record(record(False))
    return record(True)


def powered(row: dict, bias: float) -> bool:
    """Whether the correct render's deciding test sees `bias` with POWER probability."""
    d = row["correct"]["detectable_bias"]
    return d is not None and d <= bias


def counts(rows: list[dict], bias: float) -> dict:
    """What the rows add up to: correct renders flagged; configs with light transport, and
    of them where the bias was found; those whose test claims POWER at `bias`, and of
    them where it was found (the claim's check)."""
    lit = [r for r in rows if r["transport"]]
    able = [r for r in lit if powered(r, bias)]

    def found(rs: list[dict]) -> int:
        return sum(r["injected"]["verdict"] == "biased" for r in rs)

    return {"configs": len(rows),
            "flagged": sum(r["correct"]["verdict"] != "consistent" for r in rows),
            "lit": len(lit), "found": found(lit), "powered": len(able),
            "found_powered": found(able)}


def table(record: dict) -> str:
    rows = record["rows"]
    cut = "" if record.get("done", True) else f" (cut short: of {record['chosen']} chosen)"
    lines = [f"injected-bias bench: {len(rows)} configs{cut} at the {record['preset']} preset, "
             f"a {record['bias']:.1%} transport bias, α = {record['alpha_report']:g} over "
             f"the {record['configs_planned']} planned configs (per config "
             f"{record['alpha_config']:.2g})"
             + (f"; a stage short of {record['target_bias']:.1%} goes on"
                if record.get("target_bias") else ""),
             f"  {'scene':<28} {'config':<20} {'correct':<12} {'injected':<12} stages  "
             f"{POWER:.0%}-power bias   whole-image bias seen (injected)"]
    for r in rows:
        c, b = r["correct"], r["injected"]
        d = c["detectable_bias"]
        seen = (f"{d:.1%}" if d is not None else "> 100%") if r["transport"] else "no transport"
        shift = (f"{b['relative_bias']:+.2%} ± {b['relative_bias_se']:.2%} at {b['spp']} spp"
                 if b["relative_bias_se"] is not None and math.isfinite(b["relative_bias_se"])
                 else "—")   # (the record's JSON writes inf as null)
        lines.append(f"  {r['scene']:<28} {r['config']:<20} {c['verdict']:<12} "
                     f"{b['verdict']:<12} {c['stages']}/{b['stages']}     {seen:<16}  "
                     f"{shift}")
    n = counts(rows, record["bias"])
    lines.append(f"  correct renders flagged: {n['flagged']} of {n['configs']}; the injected "
                 f"bias found: {n['found']} of the {n['lit']} with light transport, and "
                 f"{n['found_powered']} of the {n['powered']} whose test sees "
                 f"{record['bias']:.1%} with {POWER:.0%} power")
    by_names: dict[str, list[str]] = {}
    for scene, names in record["left_out"].items():
        by_names.setdefault(", ".join(names), []).append(scene)
    for names, scenes in by_names.items():
        lines.append(f"  left out (emission only, nothing to bias): {names} on "
                     f"{', '.join(scenes)}")
    lines.append(f"  {record['seconds']:.0f} s wall, {record['cpu_seconds']:.0f} CPU s "
                 "in this process")
    return "\n".join(printable(line) for line in lines)


def main(argv: list[str]) -> int:
    p = ArgumentParser(prog="python -m harness.bench injected",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", metavar="DIR_OR_FILE",
                   help="scene files or folders of .dae files (default: the bundled scenes)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                   help="the report's preset [quick]")
    # (the bounds of flags with the same ranges: a fraction in (0, 1), a count, a seed)
    p.add_argument("--bias", type=limits.flag("--alpha"), default=DEFAULT_BIAS,
                   help=f"the transport bias injected, a fraction [{DEFAULT_BIAS}]")
    p.add_argument("--configs", nargs="+", metavar="NAME",
                   help="only these planned configs (default: every one that renders "
                   "more than emission)")
    p.add_argument("--target-bias", type=limits.flag("--alpha"), metavar="B",
                   help="as the report's --target-bias: a stage short of B goes on")
    p.add_argument("--per-scene", type=limits.flag("--trials"), metavar="K",
                   help="K configs of each scene drawn at random (default: all)")
    p.add_argument("--seed", type=limits.flag("--seed"), default=0, help="the draw's seed [0]")
    p.add_argument("--cache", type=Path, default=caches.ROOT,
                   help="cache root, the report's [.cache]")
    p.add_argument("--json", type=Path,
                   help="write the record as JSON here [bench/injected.json below --cache, "
                   "where the report reads it]")
    args = p.parse_args(argv)
    out = args.json or default_json(args.cache)

    def keep(record: dict) -> None:
        write_text(out, jsonio.dumps(record, indent=2) + "\n")

    preset = dataclasses.replace(PRESETS[args.preset], target_bias=args.target_bias)
    record = run(resolve_scenes(args.scenes), preset, bias=args.bias,
                 cache=args.cache, names=args.configs, per_scene=args.per_scene,
                 seed=args.seed, keep_record=keep)
    print(table(record))
    keep(record)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
