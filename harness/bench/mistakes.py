"""`python -m harness.bench mistakes`: does the grader name the homework's known mistakes?

Every catalogued mistake (renderer.mistakes) that changes the image of the config is
rendered on two course scenes with fresh seeds, written as the binary's 8-bit PNG, and
graded (harness.grade, one truth); so are correct renders of the same config.  The
confusion matrix counts, per mistake, how often the grader names it right, names another
mistake, says biased without naming one (or only a global scale), or does not call the
render biased at all; and how often a correct render is blamed on a mistake, which must
stay at or below the grader's α.

A mistake is *detectable at this spp* when the grader's family, run on its expected image
(noise-free), has a test whose noncentrality |z| reaches z(α/2N) + z(0.9): a bias the
family sees with 90% power.  The goal: named right in ≥ 90% of trials for every detectable
mistake; the others are listed as undetectable.  Beside it the bench says how far each
mistake stands from the nearest other candidate (`separation`): Σ z² of the difference of
their expected images in its noise, about what a trial's naming margin averages; below the
grader's CLEAR_MARGIN this size cannot tell the two images apart, and the mistake is named
as itself only when the noise happens to favour it.

Sizes: `--full` the course's view, 480×360 at 64 spp, 10 trials; default (`--quick`) the
-r 120 90 view (the centre of the course's, as the binary narrows it) at 64 spp, 3 trials;
`--tiny` a bundled scene at -r 32 24 and 16 spp (the CI test).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats as sps

from harness import caches, jsonio
from harness.grade import Grader, build_group
from harness.grade.calibrate import with_luminance
from harness.grade.family import run_family
from harness.grade.mistakes import CLEAR_MARGIN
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
SEED_BASE = 0x7E57_0000  # submissions: far from the replicates', the candidates' and users'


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


def separation(grader: Grader, names: list[str]) -> dict[str, tuple[str, float]]:
    """Per candidate in `names`, the nearest other candidate and how far apart their
    expected PNG images are in this candidate's noise: Σ z² over the luminance blocks of
    the other's expected image tested against this one's null model (noncentralities, no
    noise ratio fitted).  A submission of this mistake beats that candidate's deviance
    (harness.grade.mistakes.deviance) by about this much on average, when the noise ratio
    fitted against the other brings its variance to this one's; one below CLEAR_MARGIN
    cannot be named clearly at this size (the record keeps it as "margin").  Each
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
            z = (fam.blocks.estimate / fam.blocks.se)[fam.blocks.tested & (fam.blocks.se > 0)]
            apart[o] = float(np.sum(z * z))
        nearest = min(apart, key=apart.get)
        out[n] = (nearest, apart[nearest])
    return out


def outcome(grade, truth: str) -> str:
    """right / wrong:NAME / unnamed / missed for a render of mistake `truth` ("" = none)."""
    if grade.verdict != "biased":
        return "missed" if truth else "ok"
    name = grade.cause["name"] if grade.cause else None
    if name in CATALOGUE or name == "hemisphere_mixup":
        return "right" if name == truth else f"wrong:{name}"
    return "unnamed"


def run(size: Size, *, trials: int, cache_dir: Path, truth: str, names: list[str] | None,
        log=print) -> dict:
    """Render, grade and count; returns the bench's JSON record."""
    rows: dict[str, dict] = {}
    correct = {"trials": 0, "blamed": 0, "biased": 0}
    alpha = 0.01
    with tempfile.TemporaryDirectory() as tmp:
        for si, rel in enumerate(size.scenes):
            path = scene_path(size, rel)
            if not path.is_file():
                raise UserError("scene not found (set CS184_SCENES)", path=str(path))
            config = Config.parse(size.flags, Config(semantics=truth))
            t0 = time.perf_counter()
            group = build_group(path, config, k=size.k, ref_spp=None, cache_dir=cache_dir,
                                refresh=False, alpha=alpha, block=None, resolution=0.05)
            grader = group.grader
            scene = load(path)
            acc = build_accel(scene)
            fitted = {c.name for c in grader.candidates}
            chosen = [n for n in CATALOGUE if n in fitted and (names is None or n in names)]
            log(f"{printable(path.name)} {config}: set-up {time.perf_counter() - t0:.0f} s, "
                f"{len(chosen)} mistakes apply")

            def grade(cfg: Config, tag: str, *, grader=grader, scene=scene, acc=acc):
                png = Path(tmp) / f"{tag}.png"
                write_png(png, render(scene, cfg, accel=acc).mean)
                return grader.grade(read_submission(png, cfg.width, cfg.height))

            for trial in range(trials):
                seed = SEED_BASE + 1000 * si + 100 * trial
                g = grade(config.with_(seed=seed), "correct")
                correct["trials"] += 1
                correct["biased"] += g.verdict == "biased"
                correct["blamed"] += bool(g.verdict == "biased" and g.cause
                                          and g.cause["name"] in CATALOGUE)
            apart = separation(grader, chosen)
            for i, name in enumerate(chosen):
                seen, z = detectable(grader, name)
                row = rows.setdefault(name, {"trials": 0, "right": 0, "wrong": {},
                                             "unnamed": 0, "missed": 0, "detectable": {}})
                nearest, margin = apart[name]
                row["detectable"][path.stem] = {"detectable": seen, "max_z": z,
                                                "nearest": nearest, "margin": margin}
                for trial in range(trials):
                    seed = SEED_BASE + 1000 * si + 100 * trial + 1 + i
                    out = outcome(grade(config.with_(seed=seed, mistake=name), name), name)
                    row["trials"] += 1
                    if out.startswith("wrong:"):
                        row["wrong"][out[6:]] = row["wrong"].get(out[6:], 0) + 1
                    else:
                        row[out] += 1
    return {"size": size.flags, "scenes": list(size.scenes), "truth": truth,
            "trials": trials, "alpha": alpha, "power": POWER, "mistakes": rows,
            "correct": correct}


def table(record: dict) -> str:
    """The confusion matrix and the goal, as the terminal shows them."""
    lines = [f"mistakes bench: {record['size']} on {', '.join(record['scenes'])}, truth "
             f"{record['truth']}, {record['trials']} trial(s) per scene",
             f"  {'mistake':<18} {'n':>3} {'right':>6} {'wrong':>6} {'unnamed':>8} "
             f"{'missed':>7}  detectable (max |z|; nearest other, Σz² apart) / wrong names"]
    goal_met = True
    for name, r in record["mistakes"].items():
        det = r["detectable"]
        any_det = any(d["detectable"] for d in det.values())
        wrong = sum(r["wrong"].values())
        rate = r["right"] / r["trials"] if r["trials"] else 0.0
        if any_det and rate < 0.9:
            goal_met = False
        dtext = ", ".join(f"{s} {'yes' if d['detectable'] else 'no'} ({d['max_z']:.1f}; "
                          f"{d['nearest']} {d['margin']:+.0f})" for s, d in det.items())
        wtext = f"; named {', '.join(f'{k}×{v}' for k, v in r['wrong'].items())}" if wrong else ""
        lines.append(f"  {name:<18} {r['trials']:>3} {r['right']:>6} {wrong:>6} "
                     f"{r['unnamed']:>8} {r['missed']:>7}  {dtext}{wtext}")
    undetectable = [n for n, r in record["mistakes"].items()
                    if not any(d["detectable"] for d in r["detectable"].values())]
    c = record["correct"]
    lines.append(f"  correct renders: {c['trials']}, biased {c['biased']}, blamed on a mistake "
                 f"{c['blamed']} (α = {record['alpha']})")
    lines.append(f"  undetectable at this spp: {', '.join(undetectable) or 'none'}")
    close = [f"{n} ({d['nearest']}, {s})" for n, r in record["mistakes"].items()
             for s, d in r["detectable"].items()
             if d["detectable"] and d["margin"] < CLEAR_MARGIN]
    lines.append(f"  detectable but within the naming margin ({CLEAR_MARGIN:.1f}) of another "
                 f"candidate: {', '.join(close) or 'none'}")
    lines.append(f"  goal (detectable mistakes named right in ≥ 90% of trials): "
                 f"{'met' if goal_met else 'NOT met'}")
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
    p.add_argument("--cache-dir", type=Path, default=caches.REFERENCE,
                   help="the grader's reference cache")
    p.add_argument("--json", type=Path, default=default_json(),
                   help=f"write the record as JSON here [{default_json()}, where the report "
                   "reads it]")
    args = p.parse_args(argv)
    size = SIZES[args.size or "quick"]
    names = args.mistakes.split(",") if args.mistakes else None
    for n in names or ():
        if n not in CATALOGUE:
            raise UserError(f"unknown mistake {n!r} (python -m renderer --mistake help)",
                            where="--mistakes")
    record = run(size, trials=args.trials or size.trials, cache_dir=args.cache_dir,
                 truth=args.truth, names=names)
    print(table(record))
    write_text(args.json, jsonio.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
