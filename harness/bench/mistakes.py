"""`python -m harness.bench mistakes`: does the grader name the homework's known mistakes?

Every catalogued mistake (renderer.mistakes) that changes the image of the config is
rendered on two course scenes with fresh seeds, written as the binary's 8-bit PNG, and
graded (harness.grade, one truth); so are correct renders of the same config.  The
confusion matrix counts, per mistake, how often the grader names it right, names another
mistake, leaves it indistinguishable (below), says biased without naming one (or only a
global scale), or does not call the render biased at all; and how often a correct render
is blamed on a mistake, which must stay at or below the grader's α.  Mistakes that do not
change the config's image on a scene (renderer.mistakes: their `applies`) are listed as
such and not rendered: the grader does not fit them either.

A mistake is *detectable at this spp* when the grader's family, run on its expected image
(noise-free), has a test whose noncentrality |z| reaches z(α/2N) + z(0.9): a bias the
family sees with 90% power.  Beside it the bench says how far each mistake stands from
the nearest other candidate (`separation`): Σ z² of the difference of their expected
images in its noise, about what a trial's naming margin (a deviance difference) averages.
Two mistakes less than the grader's CLEAR_MARGIN apart are *indistinguishable on this
scene*: even a grader told the right answer would need the noise to favour it to name it
(no_pdf and no_ns_area on CBspheres_lambertian at -l 4: both clip every pixel, the same
all-white PNG, 0 apart).  A trial there whose grader says `ambiguous` with a tied set that
holds the true mistake and only candidates within CLEAR_MARGIN of it is counted as
*indistinguishable here*, not as unnamed; naming one of them is still counted as a wrong
name.  The goal: named right in ≥ 90% of trials for every mistake on every scene where it
is detectable and distinguishable; the others are listed as undetectable or
indistinguishable there.

Sizes: `--full` the course's view, 480×360 at 64 spp, 10 trials; default (`--quick`) the
-r 120 90 view (the centre of the course's, as the binary narrows it) at 64 spp, 3 trials;
`--tiny` a bundled scene at -r 32 24 and 16 spp (the CI test).  Trial t of scene i renders
its correct image and each mistake under seeds of its own (`trial_seed`), from
`--seed-base` on: give a fresh base to measure on seeds nothing was tuned on.
"""

from __future__ import annotations

import functools
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats as sps

from harness import caches, jsonio
from harness.bench.calibration import upper_bound
from harness.executor import Executor, Task, from_args
from harness.executor import add_arguments as add_executor_arguments
from harness.grade import Grader, build_group
from harness.grade.calibrate import with_luminance
from harness.grade.family import run_family
from harness.grade.mistakes import AMBIGUOUS, CLEAR_MARGIN
from harness.grade.submission import read_submission
from renderer.accel import build_accel
from renderer.cli import ArgumentParser, run_cli
from renderer.collada import load
from renderer.config import Config
from renderer.errors import UserError, printable
from renderer.fsutil import write_text
from renderer.imageio import write_png
from renderer.mistakes import CATALOGUE
from renderer.render import render
from scenes.make_scenes import SCENES_DIR, course_scenes_dir

POWER = 0.9
ALPHA = 0.01  # the grader's family-wise α in the bench
SEED_BASE = 0x7E57_0000  # submissions: far from the replicates', the candidates' and users'
OUTCOMES = ("right", "wrong", "indistinguishable", "unnamed", "missed")
print_now = functools.partial(print, flush=True)  # the log reaches a file as it is written


@dataclass(frozen=True)
class Size:
    scenes: tuple[str, ...]  # course scenes by path below course_scenes_dir, else bundled
    flags: str
    trials: int
    k: int
    course: bool = True


SIZES = {
    "full": Size(("sky/CBspheres_lambertian.dae", "sky/CBbunny.dae"),
                 "-s 64 -l 4 -m 5 -a 32 0 -r 480 360", 10, 16),
    "quick": Size(("sky/CBspheres_lambertian.dae", "sky/CBbunny.dae"),
                  "-s 64 -l 4 -m 5 -a 32 0 -r 120 90", 3, 16),
    "tiny": Size(("cornell_spheres.dae",), "-s 16 -l 2 -m 2 -a 32 0 -r 32 24", 1, 8,
                 course=False),
}


def default_json(root: Path = caches.ROOT) -> Path:
    """Where the bench writes its record unless told otherwise, and the report reads it."""
    return caches.bench_dir(root) / "mistakes.json"


def scene_path(size: Size, name: str) -> Path:
    return (course_scenes_dir() if size.course else SCENES_DIR) / name


def detectable(grader: Grader, name: str) -> tuple[bool, float]:
    """Whether the family sees candidate `name`'s expected image with POWER: its largest
    noncentrality |z| (blocks and pooled regions) against the threshold, and that |z|."""
    cand = next(c for c in grader.candidates if c.name == name)
    centre = grader.candidate_centre(cand)
    fam, _ = grader._test(with_luminance(centre.mean), grader.null("exr"))
    z = np.abs(fam.blocks.estimate / fam.blocks.se)[fam.blocks.tested]
    zs = [float(z.max()) if z.size else 0.0]
    zs += [abs(p.estimate / p.se) for p in fam.pooled if p.se > 0 and math.isfinite(p.se)]
    need = sps.norm.isf(grader.alpha / (2 * max(fam.n_tests, 1))) + sps.norm.isf(1 - POWER)
    return max(zs) >= need, max(zs)


def separation(grader: Grader, names: list[str]
               ) -> dict[str, tuple[str, float, dict[str, float]]]:
    """Per candidate in `names`, the nearest other candidate and how far apart their
    expected PNG images are in this candidate's noise: Σ z² over the luminance blocks of
    the other's expected image tested against this one's null model (noncentralities, no
    noise ratio fitted).  A submission of this mistake beats that candidate's deviance
    (harness.grade.mistakes.deviance) by about this much on average, when the noise ratio
    fitted against the other brings its variance to this one's; one below CLEAR_MARGIN
    cannot be named clearly at this size (the record keeps it as "margin"; all such
    candidates, with theirs, as "close": those it is indistinguishable from).  Each
    candidate's null model is built at most twice and not kept (one at a time: each holds
    K replicates of the image)."""
    cands = [c for c in grader.candidates if c.judge is None]
    expected = {c.name: grader.candidate_null(c, "png").expected for c in cands}
    out = {}
    for n in names:
        null = grader.candidate_null(next(c for c in cands if c.name == n), "png")
        apart = {}
        for o, e in expected.items():
            if o == n:
                continue
            diff = e - null.expected
            ok = grader.mask & np.isfinite(diff).all(axis=-1)
            fam = run_family(diff, null, null.terms, null.third, ok, grader.regions,
                             grader.block, grader.alpha)
            b = fam.all_blocks
            z = (b.estimate / b.se)[b.tested & (b.se > 0)]
            apart[o] = float(np.sum(z * z))
        nearest = min(apart, key=apart.get)
        out[n] = (nearest, apart[nearest],
                  {o: d for o, d in apart.items() if d < CLEAR_MARGIN})
    return out


def trial_seed(base: int, scene: int, trial: int, trials: int, slot: int) -> int:
    """The seed of one render: slot 0 the correct render, 1 + i the catalogue's i-th
    mistake; every (scene, trial, slot) its own seed for any number of trials."""
    return base + ((scene * trials + trial) * (len(CATALOGUE) + 1) + slot)


def outcome(grade, truth: str, close: dict[str, float] | None = None) -> str:
    """right / wrong:NAME / indistinguishable / unnamed / missed for a render of mistake
    `truth` ("" = none: ok or the cause blamed).  close: the candidates whose expected
    images lie within CLEAR_MARGIN (Σ z²) of the true one's on this scene; an `ambiguous`
    cause whose tied set holds the truth and otherwise only those is `indistinguishable`."""
    if grade.verdict != "biased":
        return "missed" if truth else "ok"
    name = grade.cause["name"] if grade.cause else None
    if name in CATALOGUE or name == "hemisphere_mixup":
        return "right" if name == truth else f"wrong:{name}"
    tied = set(grade.cause.get("also", ())) if name == AMBIGUOUS else set()
    if truth in tied and tied - {truth} <= set(close or ()):
        return "indistinguishable"
    return "unnamed"


@functools.cache
def _set_up(path: Path, flags: str, truth: str, k: int, cache_dir: Path) -> tuple:
    """(config, grader, scene, accel) of one scene, built once per process (a pool worker
    builds it on its first trial of the scene, from the caches the set-up phase filled)."""
    config = Config.parse(flags, Config(semantics=truth))
    group = build_group(path, config, k=k, ref_spp=None, cache_dir=cache_dir,
                        refresh=False, alpha=ALPHA, block=None, resolution=0.05)
    scene = load(path)
    return config, group.grader, scene, build_accel(scene)


def _trial(path: Path, flags: str, truth: str, k: int, cache_dir: Path, seeds: dict,
           close: dict) -> dict:
    """One trial of one scene, a task of plain data: the correct render (seeds[""]) and
    each mistake (seeds[name]) rendered, written as the binary's PNG and graded; returns
    the correct render's verdict, whether it was blamed on a mistake, and each mistake's
    outcome (close[name]: the candidates it is indistinguishable from, `outcome`)."""
    config, grader, scene, acc = _set_up(path, flags, truth, k, cache_dir)
    with tempfile.TemporaryDirectory() as tmp:
        def grade(cfg: Config):
            png = Path(tmp) / "submission.png"
            write_png(png, render(scene, cfg, accel=acc).mean)
            return grader.grade(read_submission(png, cfg.width, cfg.height))

        g = grade(config.with_(seed=seeds[""]))
        outs = {name: outcome(grade(config.with_(seed=seed, mistake=name)), name, close[name])
                for name, seed in seeds.items() if name}
    return {"verdict": g.verdict,
            "blamed": bool(g.verdict == "biased" and g.cause and g.cause["name"] in CATALOGUE),
            "outcomes": outs}


def _scene_rows(path: Path, size: Size, truth: str, names: list[str] | None,
                cache_dir: Path, rows: dict) -> tuple[Config, list[str], list[str]]:
    """Set one scene's grader up (`_set_up`) and add its mistakes' rows (detectability,
    nearest other candidate) to rows; returns the config, the mistakes fitted there and
    those asked for that do not change its image."""
    config, grader, _, _ = _set_up(path, size.flags, truth, size.k, cache_dir)
    fitted = {c.name for c in grader.candidates}
    wanted = [n for n in CATALOGUE if names is None or n in names]
    chosen = [n for n in wanted if n in fitted]
    apart = separation(grader, chosen)
    for name in chosen:
        seen, z = detectable(grader, name)
        nearest, margin, close = apart[name]
        row = rows.setdefault(name, {"trials": 0, "wrong": {}, "detectable": {},
                                     **{o: 0 for o in OUTCOMES if o != "wrong"}})
        row["detectable"].setdefault(path.stem, {
            "detectable": seen, "max_z": z, "nearest": nearest, "margin": margin,
            "close": close, "trials": 0, "wrong": {},
            **{o: 0 for o in OUTCOMES if o != "wrong"}})
    return config, chosen, [n for n in wanted if n not in fitted]


def run(size: Size, *, trials: int, cache_dir: Path, truth: str, names: list[str] | None,
        seed_base: int = SEED_BASE, log: Callable[[str], None] = print_now,
        keep: Callable[[dict], None] | None = None, resume: dict | None = None,
        executor: Executor | None = None) -> dict:
    """Render, grade and count; returns the bench's JSON record: per mistake the totals
    over scenes and, per scene, its outcomes, detectability and nearest other candidate;
    per scene the mistakes that do not change its image.  Every scene's grader is set up
    first; then each scene's trial is a task (`_trial`, every mistake of it) on executor
    (default: in this process, one after another), and keep(record), when given, stores
    the record after each round of trials, counted once all its scenes are in: a run cut
    short still has the same number of trials of every mistake.  resume: such a record of
    a run cut short with the same size, truth, seeds and mistakes; its counts are kept and
    the rounds it did not reach are run.  Each trial's seeds are its own (`trial_seed`),
    so the record is the uninterrupted run's, whichever executor ran it."""
    rows: dict[str, dict] = {}
    correct = {"trials": 0, "blamed": 0, "biased": 0}
    inapplicable: dict[str, list[str]] = {}
    slot = {n: 1 + i for i, n in enumerate(CATALOGUE)}
    t_start = time.perf_counter()
    record = {"size": size.flags, "scenes": list(size.scenes), "truth": truth, "names": names,
              "trials": 0, "k": size.k, "seed_base": seed_base,
              "seeds": [seed_base, trial_seed(seed_base, len(size.scenes), 0, trials, 0) - 1],
              "alpha": ALPHA, "power": POWER, "mistakes": rows, "inapplicable": inapplicable,
              "correct": correct, "seconds": 0.0}
    start = 0
    if resume is not None:
        start, seconds = _resumed(record, resume)
        t_start -= seconds
        record["trials"] = start
        rows.update(resume["mistakes"])
        correct.update(resume["correct"])
    executor = executor or Executor()
    scenes = []
    for si, rel in enumerate(size.scenes):
        path = scene_path(size, rel)
        if not path.is_file():
            raise UserError("scene not found (set CS184_SCENES)", path=str(path))
        t0 = time.perf_counter()
        config, chosen, skipped = _scene_rows(path, size, truth, names, cache_dir, rows)
        inapplicable[path.stem] = skipped
        scenes.append((si, path, chosen))
        log(f"{printable(path.name)} {config}: set-up {time.perf_counter() - t0:.0f} s, "
            f"{len(chosen)} mistakes apply")
    if executor.parallel:
        _set_up.cache_clear()   # the workers hold their own
    tasks = {(trial, si): Task(f"{path.stem} trial {trial}", _trial, (
        path, size.flags, truth, size.k, cache_dir,
        {"": trial_seed(seed_base, si, trial, trials, 0),
         **{n: trial_seed(seed_base, si, trial, trials, slot[n]) for n in chosen}},
        {n: rows[n]["detectable"][path.stem]["close"] for n in chosen}))
        for trial in range(start, trials) for si, path, chosen in scenes}
    key_of = {task.label: key for key, task in tasks.items()}
    results: dict[tuple[int, int], dict] = {}
    trial = start
    # Tasks finish in any order; a round is counted, logged and kept once all its scenes
    # are in, in round order, so a record cut short has whole rounds only.
    for d in executor.map(tasks.values(), desc="scene trials"):
        if not d.ok:
            raise UserError(f"{d.task.label} failed: {d.error}", where="harness.bench")
        results[key_of[d.task.label]] = d.value
        while trial < trials and all((trial, si) in results for si, _, _ in scenes):
            for si, path, chosen in scenes:
                res = results.pop((trial, si))
                outs = res["outcomes"]
                correct["trials"] += 1
                correct["biased"] += res["verdict"] == "biased"
                correct["blamed"] += res["blamed"]
                for name in chosen:
                    out = outs[name]
                    for r in (rows[name], rows[name]["detectable"][path.stem]):
                        r["trials"] += 1
                        if out.startswith("wrong:"):
                            r["wrong"][out[6:]] = r["wrong"].get(out[6:], 0) + 1
                        else:
                            r[out] += 1
                log(f"trial {trial} {path.stem}: correct {res['verdict']}; "
                    f"{', '.join(f'{n} {outs[n]}' for n in chosen)}")
            trial += 1
            record["trials"] = trial
            record["seconds"] = time.perf_counter() - t_start
            if keep is not None:
                keep(record)
    return record


RESUMED_KEYS = ("size", "scenes", "truth", "names", "k", "seed_base", "seeds", "alpha")


def _resumed(record: dict, resume: dict) -> tuple[int, float]:
    """The rounds a record to resume has done and the seconds they took, after checking
    that it is this run's: the same size, truth, mistakes asked for and seeds (their range
    fixes the planned trials).  A mismatch is the user's error: a record of another run."""
    try:
        differs = [k for k in RESUMED_KEYS if resume[k] != record[k]]
        done, seconds = int(resume["trials"]), float(resume["seconds"])
        if set(resume["correct"]) != set(record["correct"]) or not isinstance(
                resume["mistakes"], dict):
            differs.append("counts")
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"not a mistakes bench record ({e})", where="--resume") from None
    if differs:
        raise UserError(f"the record is of another run ({', '.join(differs)} differ): run "
                        "without --resume, or with the same options", where="--resume")
    return done, seconds


def table(record: dict) -> str:
    """The confusion matrix and the goal, as the terminal shows them: per mistake its
    totals, then per scene its outcomes, the goal's rate with its one-sided 95%
    Clopper–Pearson lower bound where the goal applies (detectable and distinguishable
    there), or why it does not."""
    lines = [f"mistakes bench: {record['size']} on {', '.join(record['scenes'])}, truth "
             f"{record['truth']}, {record['trials']} trial(s) per scene, seeds from "
             f"{record['seed_base']:#x}",
             f"  {'mistake':<18} {'n':>3} {'right':>6} {'wrong':>6} {'indist.':>8} "
             f"{'unnamed':>8} {'missed':>7}  per scene: right/n (95% lower bound) or why "
             "the goal does not apply; max |z|; nearest other, Σz² apart"]
    goal_met = True
    for name, r in record["mistakes"].items():
        wrong = sum(r["wrong"].values())
        parts = []
        for s, d in r["detectable"].items():
            if not d["detectable"]:
                why = "undetectable at this spp"
            elif d["margin"] < CLEAR_MARGIN:
                why = f"indistinguishable here from {', '.join(d['close'])}"
            else:
                rate = d["right"] / d["trials"] if d["trials"] else 0.0
                low = 1.0 - upper_bound(d["trials"] - d["right"], d["trials"])
                goal_met &= rate >= 0.9
                why = f"{d['right']}/{d['trials']} (≥ {low:.0%})"
            parts.append(f"{s} {why}; {d['max_z']:.1f}; {d['nearest']} {d['margin']:+.0f}")
        wtext = f"; named {', '.join(f'{k}×{v}' for k, v in r['wrong'].items())}" if wrong else ""
        lines.append(f"  {name:<18} {r['trials']:>3} {r['right']:>6} {wrong:>6} "
                     f"{r['indistinguishable']:>8} {r['unnamed']:>8} {r['missed']:>7}  "
                     f"{' | '.join(parts)}{wtext}")
    c = record["correct"]
    bound = upper_bound(c["blamed"], c["trials"]) if c["trials"] else 1.0
    lines.append(f"  correct renders: {c['trials']}, biased {c['biased']}, blamed on a mistake "
                 f"{c['blamed']} (95% upper bound {bound:.1%}; α = {record['alpha']})")
    for s, names in record.get("inapplicable", {}).items():
        lines.append(f"  not fitted on {s} (they do not change this config's image): "
                     f"{', '.join(names) or 'none'}")
    lines.append(f"  goal (named right in ≥ 90% of trials wherever detectable and "
                 f"distinguishable): {'met' if goal_met else 'NOT met'}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = ArgumentParser(prog="python -m harness.bench mistakes",
                       description=__doc__.split("\n\n")[0])
    sz = p.add_mutually_exclusive_group()
    for name in SIZES:
        sz.add_argument(f"--{name}", dest="size", action="store_const", const=name)
    p.add_argument("--trials", type=int, help="trials per scene and mistake [by size]")
    p.add_argument("--truth", choices=("course", "physical"), default="course")
    p.add_argument("--mistakes", help="comma-separated names (default: every one)")
    p.add_argument("--seed-base", type=lambda t: int(t, 0), default=SEED_BASE,
                   help=f"the first submission seed; a fresh base for seeds nothing was "
                   f"tuned on [{SEED_BASE:#x}]")
    p.add_argument("--cache-dir", type=Path, default=caches.REFERENCE,
                   help="the grader's reference cache")
    p.add_argument("--json", type=Path, default=default_json(),
                   help=f"write the record as JSON here [{default_json()}, where the report "
                   "reads it]")
    add_executor_arguments(p)
    p.add_argument("--resume", action="store_true",
                   help="go on from the record at --json, of a run with the same options "
                   "cut short")
    args = p.parse_args(argv)
    size = SIZES[args.size or "quick"]
    names = args.mistakes.split(",") if args.mistakes else None
    for n in names or ():
        if n not in CATALOGUE:
            raise UserError(f"unknown mistake {n!r} (python -m renderer --mistake help)",
                            where="--mistakes")

    def keep(record: dict) -> None:
        write_text(args.json, jsonio.dumps(record, indent=2) + "\n")

    resume = None
    if args.resume:
        try:
            resume = json.loads(args.json.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise UserError(f"cannot read the record to resume ({e})",
                            path=str(args.json)) from None
    with from_args(args) as ex:
        record = run(size, trials=args.trials or size.trials, cache_dir=args.cache_dir,
                     truth=args.truth, names=names, seed_base=args.seed_base, keep=keep,
                     resume=resume, executor=ex)
    print(table(record))
    keep(record)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
