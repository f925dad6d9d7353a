"""`python -m harness.bench calibration`: how often is this harness wrong?  Measured.

A verdict's false-alarm rate is a claim about a procedure; this benchmark measures it on
seeds that nothing was tuned on (TRIAL_SEED onwards: no test, gate, preset or block size
uses them), and prints and writes (`calibration.json`) for each planned config:

- **Gate false alarms.**  `trials` of our renders of the config at the gates' preset, each
  judged by the gates' staged procedure (harness.pipeline.judge) against fixed high-spp
  Mitsuba references, one per stage (`stage_reference`): the rate of `biased` at α = 0.01,
  1e-3 and 1e-4 with its one-sided 95% Clopper–Pearson upper bound, split by sign (too
  dark / too bright, in the deciding stage's most significant block), the `cannot tell`
  rate, and per stage the block p-values of the trials that rendered it (their histogram
  and the lower tail of their QQ plot, with its 95% band: `stage_pvalues`), so the report
  can show whether the test is valid below the levels a few hundred trials resolve; and
  the rates pooled over every distinct config (`pooled`), which resolve α = 10⁻³ where
  one config's 200 trials cannot.
- **Gate power.**  The first `power_trials` of the same renders with a transport-only bias:
  every pixel that does not see an emitter scaled by 1 − b (emission itself is never
  scaled: no real bug scales the light) for b in BIASES, judged the same way: the rate of
  `biased` per b, and the b found 50% and 90% of the time.  A biased render that passes
  the first stages pends on the last, whose render (CONFIRM_FACTOR² × the spp) costs more
  than all the others of a trial together; it is rendered for the first `power_last`
  trials that need it per bias (at α = 0.01), and for the rest its outcome is estimated
  from those (`power_rate`), which is unbiased because each stage renders under its own
  seeds and so, against its fixed reference, is independent of the stages before it.
  (At a smaller α, where none of those needed it but some others do, the others count as
  not found: a lower bound, and the counts say so.)  The
  correct renders (b = 0) always take every stage they need: the false-alarm rates are
  the procedure's own.
- **Grader.**  Correct PNG submissions (our renders under fresh seeds, encoded as the
  binary encodes them) graded by `calibrations` independently calibrated graders (each its
  own K replicates), so the false-alarm rate is one over calibrations too, also for correct
  submissions noisier than ours (a quarter of the spp); and the rate of `biased` for 1–5%
  transport-only biases, globally and in one quadrant; one task per calibration, its
  counts cached; the false alarms also at the smaller ALPHAS (a family p-value ≤ α).
  `--grader-only` runs this part alone, `--calibrations`, `--submissions` and `--kinds`
  size it: a false-alarm rate exact at α = 0.01 shows about 2 alarms in 200 trials, and
  its 95% bound comes down to 1.5·α only after about 1,100.  `--course-power N` measures the
  same at the course's view (CBspheres_lambertian `-s 64 -l 4 -m 5 -r 480 360`, N
  submissions per calibration): the grader's power where homework is graded.  The
  scene's light is clipped in every PNG, so the near-clip case is in all of them.

`--quick` keeps to a few configs (QUICK_CONFIGS: one of each kind of estimator) and trials
and finishes in minutes on 2 cores with coarse figures; the full run takes hours and
resumes from its cache (`.cache/bench-calibration`,
one JSON file per config, keyed by the scene's content, the config, the preset and the
renderer's source).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import stats as sps

from harness import caches, identity, jsonio, stats
from harness import grade as grade_module
from harness.compare import Comparison, compare
from harness.executor import Executor, Task, from_args
from harness.executor import add_arguments as add_executor_arguments
from harness.grade import Grader
from harness.grade.calibrate import calibrate, code_values, with_luminance
from harness.grade.submission import Submission
from harness.pipeline import SceneRun, render_ours, render_reference, sees_a_light
from harness.plan import (
    CONFIRM_FACTOR,
    CONFIRM_STAGES,
    PRESETS,
    Preset,
    confirm_config,
    reference_spp,
)
from harness.report.calibration import SOURCE
from renderer import fsutil, limits
from renderer.cli import ArgumentParser, run_cli
from renderer.config import Config
from renderer.errors import UserError, printable
from renderer.fsutil import write_text
from renderer.imageio import encode_cs184
from renderer.result import RenderResult
from scenes.make_scenes import bundled_scenes, course_scenes_dir

FORMAT = 5  # 2: verdicts may be "pending" (the last stage left to power_rate), "reached";
#            3: a reference per stage, skew-corrected p-values, skewed stages confirmed;
#            4: the references' own skewness in the correction (their third moments)
#            5: block p-values of every stage rendered, with the skewness rule's trust
TRIAL_SEED = 7_000_000     # trial i renders under seed TRIAL_SEED + i
GRADER_SEED = 0x7A11_0000  # grader calibration c uses replicate seeds from GRADER_SEED + 64·c
ALPHAS = (1e-2, 1e-3, 1e-4)
BIASES = (0.005, 0.01, 0.02, 0.05, 0.10)
GRADER_BIASES = (0.01, 0.02, 0.03, 0.05)
REFERENCE_BOOST = 16       # a fixed reference's spp per spp of what it judges (stage_reference)
CONFIDENCE = 0.95
GLOSSY = ("CBspheres_microfacet_al_ag", "CBbunny_microfacet_cu")
CACHE = caches.ROOT / "bench-calibration"
COURSE_VIEW = "-s 64 -l 4 -m 5 -r 480 360"


@dataclass(frozen=True)
class Size:
    """How much a run measures: trials per config, of those how many carry the power
    series, which configs (planned names, or SCENE/NAME for one scene's; None: all
    planned), grader calibrations × submissions each,
    and power_last: per bias, how many power trials that reach the last stage (at α = 0.01)
    render it (the rest are estimated from them: `power_rate`)."""

    trials: int
    power_trials: int
    configs: tuple[str, ...] | None
    calibrations: int
    submissions: int
    power_last: int


# What --quick measures: light sampling, hemisphere sampling (the two share a reference on
# a scene with only area lights) and the glossy heavy tail, the one config whose last stage
# every run reaches.  Every config that a power series takes to the last stage renders a
# Mitsuba reference of REFERENCE_BOOST × CONFIRM_FACTOR² × the spp (262,144 at the gates'
# preset: 60–454 CPU s each on this 2-core machine, docs/measurements.md), so the 17 other
# configs a quick run covered before the references per stage (the bundled scenes' other
# 12, the glossy spheres' other 2, the bunny's 3) would take it far past its 10 minutes;
# the full run keeps them.
QUICK_CONFIGS = ("cornell_spheres/direct_light", "cornell_spheres/direct_hemisphere",
                 "CBspheres_microfacet_al_ag/depth_2")
# The full run's power series renders the last stage for 10 trials per bias.  That stage,
# at 256× the spp, made 93% of a config's samples when all 50 power trials rendered it
# (50 × 256 of 50 × 256 + 50 × 16 + 200 × 1 stage-one spp), and each further trial only
# narrows the rate `power_rate` estimates, unbiased either way.
SIZES = {
    "quick": Size(40, 8, QUICK_CONFIGS, 8, 6, 3),
    "full": Size(200, 50, None, 8, 25, 10),
}


def upper_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided Clopper–Pearson upper bound of a rate seen k times in n trials."""
    return 1.0 if k >= n else float(sps.beta.ppf(confidence, k + 1, n - k))


def rejected_validly(cmp: Comparison, alpha: float) -> tuple[bool, bool]:
    """(rejects at α, rejects at α in some block the skewness rule trusts)."""
    wt = cmp.welch
    rej = wt.tested & (wt.p_adj <= alpha)
    rej = rej if rej.ndim == 2 else rej.any(axis=-1)
    return bool(rej.any()), bool((rej & ~cmp.skewed_blocks).any())


def procedure(chain: list[Comparison], alpha: float) -> str:
    """The gates' verdict at level α from the stages rendered so far (harness.pipeline.judge,
    re-run at another α without re-rendering): "pending" when it needs another stage."""
    if not all(rejected_validly(stage, alpha)[0] for stage in chain):
        return "consistent"
    if len(chain) <= CONFIRM_STAGES:
        return "pending"
    return "biased" if rejected_validly(chain[-1], alpha)[1] else "cannot tell"


def transport_scaled(result: RenderResult, keep: np.ndarray, factor: float) -> RenderResult:
    """Every sample of the pixels outside `keep` (those that see an emitter) times factor."""
    return result.scaled(np.where(keep, 1.0, factor))


def stage_reference(run: SceneRun, config: Config, stage: int, preset: Preset,
                    ref_cache: Path) -> RenderResult:
    """The fixed reference that stage `stage` (0: the first) of every trial of `config` is
    judged against: REFERENCE_BOOST × the spp of the stage's own render, and never fewer
    than REFERENCE_BOOST × the preset's reference spp (the first stage's, as before), so
    it holds at most a seventeenth of a stage's variance.

    Why one per stage: one reference for all stages held, at the last stage (our render at
    CONFIRM_FACTOR² × the spp), four fifths of the variance; its own error was then shared
    by every trial's deciding test.  On CBspheres_microfacet_al_ag `-m 2` it was 0.9%
    (2.7 of its standard errors) too bright in one block against an independent render of
    16× its spp, and that block was where the false alarms fell."""
    cfg = config
    for _ in range(stage):
        cfg = confirm_config(cfg)
    spp = REFERENCE_BOOST * max(preset.ref_spp, cfg.spp)
    return render_reference(run, cfg, spp, cache_dir=ref_cache)


def _trial_cache(run: SceneRun, config: Config, preset: Preset, power_last: int,
                 trial_seed: int, cache: Path) -> Path:
    cfg = config.key()
    cfg.pop("seed")
    key = identity.key({"format": FORMAT, "scene": identity.scene_digest(run.scene),
                        "trial_seed": trial_seed,
                        "config": cfg, "preset": preset.name, "biases": list(BIASES),
                        "power_last": power_last,
                        "stages": CONFIRM_STAGES, "factor": CONFIRM_FACTOR,
                        "renderer": identity.renderer_digest()})
    return cache / f"{key}.json"


def gate_trials(run: SceneRun, config: Config, preset: Preset, size: Size, *,
                ref_cache: Path, trial_seed: int = TRIAL_SEED, cache: Path = CACHE
                ) -> list[dict]:
    """The trials of one config, from the cache (a JSON file in `cache`) as far as it
    goes, then rendered.  Each records per bias and α its verdict ("pending" where the
    last stage was left to `power_rate`) and whether it reached the last stage and
    rendered it."""
    path = _trial_cache(run, config, preset, size.power_last, trial_seed, cache)
    done = json.loads(path.read_text()) if path.is_file() else []
    if len(done) >= size.trials:
        return done[: size.trials]
    refs: list[RenderResult] = []
    keep = sees_a_light(run, config, ref_cache)
    for i in range(len(done), size.trials):
        cfg = config.with_(seed=trial_seed + i)
        biases = (0.0, *BIASES) if i < size.power_trials else (0.0,)
        chains: dict[float, list[Comparison]] = {b: [] for b in biases}
        while cfg is not None:
            stage = render_ours(run, cfg)
            k = len(chains[0.0])
            if k == len(refs):
                refs.append(stage_reference(run, config, k, preset, ref_cache))
            ref = refs[k]
            for b in biases:
                chains[b].append(compare(transport_scaled(stage, keep, 1 - b), ref,
                                         block=preset.block, stopped=cfg.adaptive,
                                         measure=False))
            first = max(ALPHAS)     # pending at a smaller α implies pending at this one
            wanted = [b for b in biases if procedure(chains[b], first) == "pending"
                      and (b == 0.0 or len(chains[b]) < CONFIRM_STAGES
                           or _reached(done, b, first) < size.power_last)]
            cfg = confirm_config(cfg) if wanted else None
        trial = {"seed": trial_seed + i, "verdicts": {
            f"{b:g}": {f"{a:g}": procedure(c, a) for a in ALPHAS} for b, c in chains.items()},
            "reached": {f"{b:g}": {f"{a:g}": len(c) > CONFIRM_STAGES
                                   and procedure(c[:CONFIRM_STAGES], a) == "pending"
                                   for a in ALPHAS} for b, c in chains.items()}}
        trial["block_p"] = [stage_pvalues(c) for c in chains[0.0]]
        trial.update(deciding_block(chains[0.0][-1]))
        trial["stages"] = max(len(c) for c in chains.values())
        done.append(trial)
        write_text(path, jsonio.dumps(done, indent=None))
    return done


def stage_pvalues(stage: Comparison) -> dict:
    """One stage's block p-values (skew-corrected, before the family correction) and
    whether the skewness rule trusts each block (a last-stage rejection counts as `biased`
    only in a trusted one, `rejected_validly`).

    Why per stage: the procedure says `biased` only where every stage rejects, so its
    false-alarm rate is at most any one stage's (`procedure`), and it is valid if one stage
    is.  On a heavy-tailed config the first stage is not (at 64 spp a block that has not
    drawn its rare bright paths is too dark, and its own sample cannot show the skewness
    it lacks), so the QQ plot that vouches for the procedure below the levels the trials
    resolve is the last stage's.  Each stage renders under its own seeds against its own
    fixed reference, so the trials that reached a stage are, for that stage's p-values, a
    sample of the null like any other: which trials get there depends only on earlier
    stages."""
    wt = stage.welch
    tested = wt.tested if wt.tested.ndim == 2 else wt.tested.any(axis=-1)
    p = wt.p if wt.p.ndim == 2 else wt.p.min(axis=-1)
    return {"p": [float(v) for v in p[tested]],
            "trusted": [bool(v) for v in ~stage.skewed_blocks[tested]]}


def deciding_block(stage: Comparison) -> dict:
    """The most significant block of the stage that decides a correct render's verdict
    (its last): "sign" (too dark or too bright, how a false alarm is split), and where it
    is, its t and its skewness, so that false alarms that share a block (the mark of a
    fixed reference's own error, not of our noise) can be seen."""
    wt = stage.welch
    worst = np.unravel_index(np.argmin(np.where(wt.tested, wt.p, 2.0)), wt.p.shape)
    t = float(wt.estimate[worst] / wt.se[worst]) if wt.se[worst] > 0 else 0.0
    skew = float(stage.skewness[worst[:2]]) if stage.skewness is not None else None
    return {"sign": "dark" if wt.estimate[worst] < 0 else "bright",
            "worst_block": [int(i) for i in worst[:2]], "worst_t": t, "worst_skewness": skew,
            "worst_p_adj": float(wt.p_adj[worst])}


def _reached(trials: list[dict], b: float, alpha: float) -> int:
    """How many of these trials rendered the last stage at bias b, needed at level α."""
    return sum(t["reached"][f"{b:g}"][f"{alpha:g}"] for t in trials if f"{b:g}" in t["reached"])


def power_rate(trials: list[dict], b: str, a: str) -> tuple[float, dict]:
    """The rate of `biased` at bias b and level α over these power trials, with those whose
    last stage was left pending counted at the rate at which the last stage rejects where
    it was rendered (k of the n trials that reached it): the stages render under their own
    seeds, so the last one's outcome does not depend on how a trial got there, and
    (biased + pending·k/n) / trials estimates the procedure's rate without bias.  Also
    those counts, so the figure says what it rests on."""
    verdicts = [t["verdicts"][b][a] for t in trials]
    reached = [t["verdicts"][b][a] for t in trials if t["reached"][b][a]]
    pending = verdicts.count("pending")
    k, n = reached.count("biased"), len(reached)
    # None reached at this α (the render rule counts at the largest α) but some pending:
    # they count as not found, a lower bound, and the counts say so.
    last = k / n if n else 0.0
    rate = (verdicts.count("biased") + pending * last) / len(trials)
    return rate, {"last_rendered": n, "last_biased": k, "last_pending": pending}


def summarize_gate(trials: list[dict]) -> dict:
    """Rates, bounds, the p-value histogram and QQ tail, and the power series."""
    n = len(trials)
    out = {"trials": n, "false_alarms": {}, "power": {}}
    for a in ALPHAS:
        verdicts = [t["verdicts"]["0"][f"{a:g}"] for t in trials]
        k = verdicts.count("biased")
        dark = sum(v == "biased" and t["sign"] == "dark" for v, t in zip(verdicts, trials,
                                                                           strict=True))
        out["false_alarms"][f"{a:g}"] = {
            "biased": k, "rate": k / n if n else 0.0, "upper_95": upper_bound(k, n),
            "too_dark": dark, "too_bright": k - dark,
            "cannot_tell": verdicts.count("cannot tell"),
            "where": [{key: t[key] for key in ("seed", "worst_block", "worst_t",
                                               "worst_skewness")}
                      for v, t in zip(verdicts, trials, strict=True) if v == "biased"]}
    out["stages"] = [stage_summary(trials, k) for k in range(CONFIRM_STAGES + 1)]
    powered = [t for t in trials if len(t["verdicts"]) > 1]
    for a in ALPHAS:
        est = {f"{b:g}": power_rate(powered, f"{b:g}", f"{a:g}") if powered else (None, {})
               for b in BIASES}
        rates = {b: r for b, (r, _) in est.items()}
        out["power"][f"{a:g}"] = {"rates": rates, "trials": len(powered),
                                  "last_stage": {b: c for b, (_, c) in est.items()},
                                  "bias_50": detected_at(rates, 0.5),
                                  "bias_90": detected_at(rates, 0.9)}
    return out


def stage_summary(trials: list[dict], k: int) -> dict:
    """Stage k's block p-values over the trials that rendered it: how many trials and
    blocks, their histogram and QQ tail, and how many of its QQ points lie below the band
    (a lower tail heavier than uniform: the stage is not valid there).  The last stage
    counts the blocks the skewness rule trusts (where its rejections are `biased`); the
    earlier ones every block (any rejection there takes a trial on)."""
    last = k == CONFIRM_STAGES
    stages = [t["block_p"][k] for t in trials if len(t["block_p"]) > k]
    p = np.sort(np.array([v for st in stages for v, ok in zip(st["p"], st["trusted"],
                                                              strict=True) if ok or not last]))
    qq = qq_tail(p)
    return {"stage": k, "trials": len(stages), "blocks": len(p), "trusted_only": last,
            "histogram": np.histogram(p, bins=10, range=(0, 1))[0].tolist(),
            "below_band": int(sum(o < lo for o, lo in zip(qq["observed"], qq["low"],
                                                          strict=True))),
            "qq": qq}


def qq_tail(p: np.ndarray, points: int = 40) -> dict:
    """The lower tail of the p-values' QQ plot: observed order statistics against their
    expectation under uniformity, with the pointwise 95% band (Beta(i, n + 1 − i)), on a
    log grid of ranks."""
    n = len(p)
    if n == 0:
        return {"expected": [], "observed": [], "low": [], "high": []}
    ranks = np.unique(np.geomspace(1, n, points).astype(int))
    return {"expected": (ranks / (n + 1)).tolist(), "observed": p[ranks - 1].tolist(),
            "low": sps.beta.ppf(0.025, ranks, n + 1 - ranks).tolist(),
            "high": sps.beta.ppf(0.975, ranks, n + 1 - ranks).tolist()}


def detected_at(rates: dict[str, float | None], level: float) -> float | None:
    """The smallest bias found with probability `level`, interpolated in log bias between
    the measured points; None when no measured bias reaches it."""
    pts = [(float(b), r) for b, r in rates.items() if r is not None]
    for (b0, r0), (b1, r1) in zip(pts, pts[1:], strict=False):
        if r0 >= level:
            return b0
        if r1 >= level:
            w = (level - r0) / (r1 - r0)
            return float(math.exp(math.log(b0) + w * (math.log(b1) - math.log(b0))))
    return pts[0][0] if pts and pts[0][1] >= level else None


GRADER_KINDS = ("correct", "noisier", *(f"{where}_{b:g}" for where in ("global", "quadrant")
                                         for b in GRADER_BIASES))


def grader_trials(run: SceneRun, config: Config, size: Size, *, ref_cache: Path,
                  trial_seed: int = TRIAL_SEED, cache: Path = CACHE,
                  kinds: tuple[str, ...] = GRADER_KINDS,
                  executor: Executor | None = None) -> dict:
    """Correct and darker PNG submissions (`kinds` of GRADER_KINDS), each graded by
    `size.calibrations` independently calibrated graders, one task per calibration on
    executor (default: in this process).  Another `trial_seed` moves the submissions'
    seeds and the calibrations' replicate seeds by as much, so a run on fresh trial seeds
    is fresh here too."""
    render_reference(run, config, reference_spp(config.spp, grading=True),
                     cache_dir=ref_cache)   # into the cache here, not once per worker
    tasks = [Task(f"{run.name} / calibration {c}", calibration_trials,
                  (run.path, run.view, config, c, size.submissions, kinds, ref_cache,
                   trial_seed, cache))
             for c in range(size.calibrations)]
    counts = {k: _no_counts() for k in kinds}
    for d in (executor or Executor()).map(tasks, desc="calibrations"):
        if not d.ok:
            raise UserError(f"{d.task.label} failed: {d.error}", where="harness.bench")
        for kind, v in d.value.items():
            for a, n in v.pop("biased_at").items():
                counts[kind]["biased_at"][a] += n
            for field, n in v.items():
                counts[kind][field] += n
    for v in counts.values():
        v["rate"] = v["biased"] / v["n"] if v["n"] else 0.0
        v["upper_95"] = upper_bound(v["biased"], v["n"])
        v["upper_95_at"] = {a: upper_bound(k, v["n"]) for a, k in v["biased_at"].items()}
    return {"config": str(config), "trial_seed": trial_seed, "calibrations": size.calibrations,
            "submissions_per_calibration": size.submissions, "alpha": 0.01, "kinds": counts}


def calibration_trials(path: Path, view: tuple[int, int] | None, config: Config, c: int,
                       submissions: int, kinds: tuple[str, ...], ref_cache: Path,
                       trial_seed: int, cache: Path) -> dict:
    """Calibration c's verdict counts per kind: its own K replicates, and `submissions`
    correct renders under their own seeds, each graded as every kind asks (a transport-only
    bias b outside the pixels that see a light, everywhere or in the lower-left quadrant; a
    quarter of the spp for `noisier`).  A task of plain data, whose counts are kept in
    `cache` (keyed by the renderer's, the grader's and harness.stats' sources): a cut run
    resumes, and a run with more calibrations adds to those done."""
    run = SceneRun.load(path, view=view)
    kept = _counts_cache(run, config, c, submissions, kinds, trial_seed, cache)
    if kept.is_file():
        return json.loads(kept.read_text())
    shift = trial_seed - TRIAL_SEED
    ref = render_reference(run, config, reference_spp(config.spp, grading=True),
                           cache_dir=ref_cache)
    keep = sees_a_light(run, config, ref_cache)
    h, w = config.height, config.width
    quadrant = np.zeros((h, w), bool)
    quadrant[h // 2:, : w // 2] = True
    cal = calibrate(run.scene, config, k=16, cache_dir=cache / "grader",
                    render_fn=lambda cfg: render_ours(run, cfg).mean,
                    seed_base=GRADER_SEED + shift + 64 * c)
    grader = Grader(ref, cal, config=config)
    counts = {k: _no_counts() for k in kinds}
    for s in range(submissions):
        seed = trial_seed + 10_000 * (c + 1) + s
        renders = {}
        for kind in kinds:
            noisy = kind == "noisier"
            if noisy not in renders:
                spp = max(1, config.spp // 4) if noisy else config.spp
                renders[noisy] = render_ours(run, config.with_(seed=seed, spp=spp)).mean
            where, _, b = kind.rpartition("_")
            b = float(b) if where else 0.0
            f = np.where((quadrant if where == "quadrant" else True) & ~keep, 1 - b, 1.0)
            codes = encode_cs184(renders[noisy] * f[..., None])
            sub = Submission(Path(f"{kind}-{c}-{s}.png"), "png",
                             with_luminance(code_values(codes)), codes)
            grade = grader.grade(sub)
            counts[kind]["n"] += 1
            if grade.verdict in ("biased", "cannot tell"):
                counts[kind][grade.verdict] += 1
            for a in ALPHAS:   # biased at a smaller α: its family p-value at most α
                counts[kind]["biased_at"][f"{a:g}"] += int(grade.p_value <= a)
    kept.parent.mkdir(parents=True, exist_ok=True)
    write_text(kept, json.dumps(counts))
    return counts


def _counts_cache(run: SceneRun, config: Config, c: int, submissions: int,
                  kinds: tuple[str, ...], trial_seed: int, cache: Path) -> Path:
    key = identity.key({"format": FORMAT, "scene": identity.scene_digest(run.scene),
                        "view": run.view, "config": config.key(), "calibration": c,
                        "submissions": submissions, "kinds": list(kinds),
                        "trial_seed": trial_seed, "renderer": identity.renderer_digest(),
                        "grader": identity.renderer_digest(Path(grade_module.__file__).parent),
                        # the grader's tests are harness.stats' block tests and p-values
                        "stats": hashlib.sha256(Path(stats.__file__).read_bytes()).hexdigest()})
    return cache / "grader-counts" / f"{key}.json"


def _no_counts() -> dict:
    """One kind's verdict counts at the grader's α (0.01), and `biased` at each of ALPHAS."""
    return {"biased": 0, "cannot tell": 0, "n": 0,
            "biased_at": {f"{a:g}": 0 for a in ALPHAS}}


def scene_paths(glossy: bool = True) -> list[Path]:
    paths = [p for p in bundled_scenes() if p.stem != "cornell_blob"]
    sky = course_scenes_dir() / "sky"
    return paths + ([sky / f"{g}.dae" for g in GLOSSY if (sky / f"{g}.dae").is_file()]
                    if glossy else [])


def selected(size: Size, scene: str, config: str | None = None) -> bool:
    """Whether `size` measures this scene's config (config None: any config of it)."""
    if size.configs is None:
        return True
    for entry in size.configs:
        on, _, name = entry.rpartition("/")
        if on in ("", scene) and config in (None, name):
            return True
    return False


def config_trials(path: Path, name: str, preset: Preset, size: Size, ref_cache: Path,
                  trial_seed: int, cache: Path) -> dict:
    """One planned config's gate trials (`gate_trials`) and their summary, the config's
    row of the record: a task of plain data, so configs can run on an executor."""
    t = time.perf_counter()
    run = SceneRun.load(path, view=preset.view)
    planned = next(p for p in run.plan(preset).configs if p.name == name)
    trials = gate_trials(run, planned.config, preset, size, ref_cache=ref_cache,
                         trial_seed=trial_seed, cache=cache)
    return {"scene": run.name, "config": planned.name, "args": str(planned.config),
            **summarize_gate(trials), "seconds": time.perf_counter() - t}


def run_bench(size: Size, preset: Preset, *, ref_cache: Path = caches.REFERENCE,
              scenes: list[Path] | None = None, grader: bool = True,
              trial_seed: int = TRIAL_SEED, cache: Path = CACHE,
              executor: Executor | None = None) -> dict:
    """Every selected config's gate trials (one task each on executor, default in this
    process; the record lists them in plan order whichever finishes first), the rates
    pooled over them, and unless grader is False the grader's trials."""
    t0 = time.perf_counter()
    result = {"preset": preset.name, "alphas": list(ALPHAS), "biases": list(BIASES),
              "trial_seed": trial_seed, "confirm_factor": CONFIRM_FACTOR, "configs": []}
    tasks = []
    for path in scenes or scene_paths():
        if not selected(size, path.stem):
            continue
        run = SceneRun.load(path, view=preset.view)
        tasks += [Task(f"{run.name} / {planned.name}", config_trials,
                       (path, planned.name, preset, size, ref_cache, trial_seed, cache))
                  for planned in run.plan(preset).configs
                  if selected(size, run.name, planned.name)]
    rows = {}
    for d in (executor or Executor()).map(tasks, desc="configs"):
        if not d.ok:
            raise UserError(f"{d.task.label} failed: {d.error}", where="harness.bench")
        rows[d.task.label] = d.value
        print(_gate_line(d.value), flush=True)
    result["configs"] = [rows[t.label] for t in tasks]
    result["pooled"] = pooled(result["configs"])
    print(_pooled_line(result["pooled"]), flush=True)
    if grader:
        run, cfg = grader_setting(preset)
        result["grader"] = grader_trials(run, cfg, size, ref_cache=ref_cache,
                                         trial_seed=trial_seed, cache=cache,
                                         executor=executor)
        print(_grader_lines(result["grader"]), flush=True)
    result["seconds"] = time.perf_counter() - t0
    return result


def grader_setting(preset: Preset) -> tuple[SceneRun, Config]:
    """Where the full run measures the grader: cornell_spheres direct_light at `preset`."""
    run = SceneRun.load(bundled_scenes()[0].parent / "cornell_spheres.dae", view=preset.view)
    return run, run.plan(preset).configs[1].config  # direct_light


def pooled(configs: list[dict]) -> dict:
    """The gates' false alarms over all distinct configs together, per α: what a verdict
    of the suite, drawn from any of its configs, gets wrong.

    Why: with none in n trials the one-sided 95% bound is 1 − 0.05^(1/n) ≈ 3/n, so a bound
    of 1.5·α on one config needs n ≥ 1,996 at α = 10⁻³; over the suite the full run's
    trials reach that.  It is a rate over configs, not a bound on each one (a config with
    a high rate can hide among many with none), so it is shown beside the per-config
    figures, never instead of them.  Planned configs with the same flags on the same scene
    (direct_light and light_samples_1 on a scene of one light) share their renders and
    count once."""
    distinct = {(c["scene"], c["args"]): c for c in configs}.values()
    n = sum(c["trials"] for c in distinct)
    out = {"configs": len(distinct), "trials": n, "false_alarms": {}}
    for a in ALPHAS:
        k = sum(c["false_alarms"][f"{a:g}"]["biased"] for c in distinct)
        out["false_alarms"][f"{a:g}"] = {"biased": k, "rate": k / n if n else 0.0,
                                         "upper_95": upper_bound(k, n)}
    return out


def _pooled_line(p: dict) -> str:
    fa = p["false_alarms"]
    rates = "  ".join(f"α={a}: {fa[a]['biased']}/{p['trials']} (≤{fa[a]['upper_95']:.2g})"
                      for a in fa)
    return f"{'pooled over':>28} {p['configs']} distinct configs  {rates}"


def _gate_line(c: dict) -> str:
    fa = c["false_alarms"]
    rates = "  ".join(f"α={a}: {fa[a]['biased']}/{c['trials']} (≤{fa[a]['upper_95']:.3f}, "
                      f"? {fa[a]['cannot_tell']})" for a in fa)
    b90 = c["power"]["0.01"]["bias_90"]
    return (f"{c['scene']:>28} {c['config']:<18} {rates}  90% power at "
            f"{'—' if b90 is None else f'{b90:.1%}'}")


def _grader_lines(g: dict) -> str:
    lines = [f"grader, {g['config']}: {g['calibrations']} calibrations × "
             f"{g['submissions_per_calibration']} submissions, α = {g['alpha']}"]
    for kind, v in g["kinds"].items():
        line = (f"  {kind:<14} biased {v['biased']}/{v['n']} ({v['rate']:.1%}, "
                f"≤{v['upper_95']:.3f}), cannot tell {v['cannot tell']}")
        if kind in ("correct", "noisier") and "biased_at" in v:  # false alarms at smaller α
            line += "".join(f";  at α = {a}: {k} (≤{v['upper_95_at'][a]:.2g})"
                            for a, k in v["biased_at"].items() if a != f"{g['alpha']:g}")
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = ArgumentParser(prog="python -m harness.bench calibration", description=__doc__,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few configs and trials (minutes)")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="ci",
                    help="the comparison settings (default: the gates', %(default)s)")
    ap.add_argument("--scenes", type=Path, nargs="+",
                    help="scenes to measure (default: the bundled ones and the course's two "
                         "microfacet scenes)")
    ap.add_argument("--trials", type=limits.flag("--trials"),
                    help="trials per config (default: 40 with --quick, else 200)")
    ap.add_argument("--configs", nargs="+", metavar="NAME",
                    help="planned configs to measure, NAME on every scene or SCENE/NAME "
                         "(default: QUICK_CONFIGS with --quick, else all)")
    ap.add_argument("--trial-seed", type=limits.flag("--seed"), default=TRIAL_SEED,
                    help="trial i renders under this seed + i (default: %(default)s); "
                         "another range gives fresh seeds, which nothing was tuned on, to "
                         "the grader's submissions and calibrations too")
    ap.add_argument("--out", type=Path, default=SOURCE,
                    help="the JSON to write (default: %(default)s, which the report reads)")
    ap.add_argument("--no-grader", action="store_true", help="only the gates")
    ap.add_argument("--grader-only", action="store_true",
                    help="only the grader's trials (cornell_spheres direct_light at the "
                         "preset's view), written as the \"grader\" entry of --out beside "
                         "the gates' figures already there")
    ap.add_argument("--course-power", type=limits.flag("--course-power"), metavar="N",
                    help="only the grader at the course's view, N submissions for each of 2 "
                         "calibrations (or --calibrations); kept beside the gates' figures "
                         "in --out")
    ap.add_argument("--calibrations", type=limits.flag("--calibrations"), metavar="N",
                    help="the grader's independent calibrations (default: 8); calibration "
                         "c grades renders of seeds --trial-seed + 10,000·(c + 1) + s")
    ap.add_argument("--submissions", type=limits.flag("--submissions"), metavar="N",
                    help="correct renders graded by each calibration (default: 6 with "
                         "--quick, else 25)")
    ap.add_argument("--kinds", nargs="+", choices=GRADER_KINDS, default=GRADER_KINDS,
                    metavar="KIND", help="the grader's submissions: correct, noisier, "
                    "global_B or quadrant_B for B in "
                    f"{', '.join(f'{b:g}' for b in GRADER_BIASES)} (default: all)")
    add_executor_arguments(ap)
    args = ap.parse_args(argv)
    if args.out.is_dir():
        raise UserError("is a folder; give the path of the JSON file", where="--out")
    for path in args.scenes or []:
        fsutil.regular_file(path, "scene file")
    previous = _read(args.out)
    size = SIZES["quick" if args.quick else "full"]
    if args.trials:
        size = replace(size, trials=args.trials,
                       power_trials=min(size.power_trials, args.trials),
                       power_last=min(size.power_last, args.trials))
    if args.configs:
        size = replace(size, configs=tuple(args.configs))
    elif args.scenes and size.configs is not None:   # the quick configs on these scenes
        size = replace(size, configs=tuple(c.rpartition("/")[2] for c in size.configs))
    if args.calibrations:
        size = replace(size, calibrations=args.calibrations)
    if args.submissions:
        size = replace(size, submissions=args.submissions)
    t0 = time.perf_counter()
    with from_args(args) as executor:
        if args.course_power or args.grader_only:
            key, run, config = _grader_setting(args)
            if args.course_power:
                size = replace(size, calibrations=args.calibrations or 2,
                               submissions=args.course_power)
            g = grader_trials(run, config, size, ref_cache=caches.REFERENCE,
                              trial_seed=args.trial_seed, kinds=tuple(args.kinds),
                              executor=executor)
            print(_grader_lines(g))
            result = {**previous, key: {**g, "seconds": time.perf_counter() - t0}}
        else:
            result = run_bench(size, PRESETS[args.preset], scenes=args.scenes,
                               grader=not args.no_grader, trial_seed=args.trial_seed,
                               executor=executor)
            result["size"] = "quick" if args.quick else "full"
            for key in ("course_power", *(("grader",) if args.no_grader else ())):
                if key in previous:   # measured by a grader-only run: kept
                    result[key] = previous[key]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, jsonio.dumps(result, indent=1))
    print(f"{printable(str(args.out))}: written ({time.perf_counter() - t0:.0f} s)")
    return 0


def _grader_setting(args) -> tuple[str, SceneRun, Config]:
    """The record's key, the scene and the config of a grader-only run: the course's view
    (--course-power) or the full run's own grader setting (--grader-only)."""
    if args.course_power:
        run = SceneRun.load(course_scenes_dir() / "sky" / "CBspheres_lambertian.dae")
        return "course_power", run, Config.parse(COURSE_VIEW)
    run, config = grader_setting(PRESETS[args.preset])
    return "grader", run, config


def _read(path: Path) -> dict:
    """What an earlier run wrote there ({} when nothing readable is)."""
    try:
        return json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError):
        return {}


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
