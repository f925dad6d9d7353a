"""`python -m harness.grade`: grade submitted renders (see harness.grade)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from harness import caches
from harness.executor import add_arguments as add_executor_arguments
from harness.executor import from_args, prefetch
from harness.grade import (
    DOC,
    TRUTHS,
    Grade,
    Group,
    build_group,
    exit_code,
    grade_tasks,
    one_line,
)
from harness.grade.calibrate import DEFAULT_K
from harness.grade.manifest import Spec, read_manifest
from harness.grade.outputs import GRADES_CSV, GRADES_JSON, IMAGES, INDEX_HTML, write_report
from harness.grade.submission import read_submission
from harness.mitsuba.reference import CHUNK_LANES
from harness.plan import reference_spp
from harness.stats import RESOLUTION
from renderer import fsutil, limits
from renderer.cli import ArgumentParser, run_cli
from renderer.config import Config
from renderer.errors import UserError, printable, shown
from renderer.semantics import COURSE, PHYSICAL


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m harness.grade", description=DOC.split("\n\n")[0])
    p.add_argument("submissions", nargs="*", type=Path, help="PNG or EXR renders")
    p.add_argument("--scene", help="the COLLADA scene the submissions render")
    p.add_argument("--config", help='the CS184 flags they were rendered with, e.g. '
                   '"-s 64 -l 4 -m 5 -r 480 360"')
    p.add_argument("--manifest", type=Path, help="CSV or TOML: file, scene, config, student")
    p.add_argument("--out", type=Path, help="write grades.json, grades.csv, index.html here")
    p.add_argument("--alpha", type=limits.flag("--alpha"), default=0.01,
                   help="family-wise error rate [0.01]")
    p.add_argument("--resolution", type=limits.flag("--resolution"), default=RESOLUTION,
                   help="smallest relative bias a verdict must be able to see [0.05]")
    p.add_argument("--block", type=limits.flag("--block"),
                   help="block side in pixels [16 at 480×360]")
    p.add_argument("--k", type=limits.flag("--k"), default=DEFAULT_K,
                   help="calibration renders [16; at least 3, the null model's third moment]")
    p.add_argument("--ref-spp", type=limits.flag("--ref-spp"),
                   help="reference spp [max(1024, 16·spp)]")
    p.add_argument("--cache-dir", type=Path, default=caches.REFERENCE,
                   help="reference cache; calibrations go to its calibration/ folder")
    p.add_argument("--refresh", action="store_true", help="recompute cached entries")
    p.add_argument("--truth", choices=(*TRUTHS, "both"), default="both",
                   help="the ground truth: course (what the course's code computes, its "
                        "defaults included: no -a is -a 32 0.05), physical (physics), or "
                        "both (default); the exit code follows course unless --truth "
                        "physical")
    add_executor_arguments(p)
    return p


def truths_of(choice: str) -> list[str]:
    """The truths a run grades against, the one its exit code follows first."""
    return [COURSE, PHYSICAL] if choice == "both" else [choice]


def parse_config(text: str, truth: str) -> Config:
    """A submission's command line as the truth reads it (under course, what the binary
    makes of it: no -a is -a 32 0.05)."""
    config = Config.parse(text, Config(semantics=truth))
    if config.semantics != truth:
        raise UserError(f"config '{shown(text)}' names --semantics; choose the ground truth "
                        "with --truth instead", where="config")
    return config


def check_job(args: argparse.Namespace, specs: list[Spec], configs: dict[str, Config],
              truths: list[str]) -> None:
    """Refuse, before anything is decoded or rendered, a job that cannot end well: an
    output over an input (the manifest, a submission, a scene), a block larger than an
    image, or more memory than the limit (renderer.limits) for the groups it keeps."""
    inputs = {"a submission": [s.file for s in specs], "a scene": [s.scene for s in specs]}
    if args.manifest:
        inputs["the manifest"] = args.manifest
    if args.out is not None:
        out = fsutil.output_folder(args.out, "--out")
        fsutil.distinct_outputs({name: out / name for name in (GRADES_JSON, GRADES_CSV,
                                                               INDEX_HTML)}, inputs)
        fsutil.inputs_outside(out / IMAGES, inputs, "--out")
    kept = transient = 0
    for _, text in {(s.scene, s.config) for s in specs}:  # one group per scene and config
        config = configs[text]
        if args.block is not None:
            limits.check_block(args.block, config.width, config.height)
        spp = reference_spp(config.spp, args.ref_spp, grading=True)
        k, t = limits.grade_bytes(config.width, config.height, args.k, spp, CHUNK_LANES,
                                  groups=len(truths))
        kept, transient = kept + k, max(transient, t)
    limits.require(kept + transient, f"grading {len(specs)} submission(s) with K = {args.k}",
                   where="command line")


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    truths = truths_of(args.truth)
    specs = []
    if args.manifest:
        specs += read_manifest(args.manifest, args.scene, args.config)
    if args.submissions:
        if not args.scene or not args.config:
            raise UserError("submissions on the command line need --scene and --config",
                            where="command line")
        specs += [Spec(p, Path(args.scene), args.config) for p in args.submissions]
    if not specs:
        raise UserError("nothing to grade: give SUBMISSION files or --manifest",
                        where="command line")

    # Check every input before any rendering: a bad file fails fast, with one line.
    configs: dict[tuple[str, str], Config] = {}
    for s in specs:
        for truth in TRUTHS:
            if (s.config, truth) not in configs:
                configs[s.config, truth] = parse_config(s.config, truth)
        fsutil.regular_file(s.scene, "scene file")
    size = {s.config: (configs[s.config, PHYSICAL].width, configs[s.config, PHYSICAL].height)
            for s in specs}
    check_job(args, specs, {s.config: configs[s.config, PHYSICAL] for s in specs}, truths)
    subs = [read_submission(s.file, *size[s.config]) for s in specs]

    t_start = time.perf_counter()
    with from_args(args) as executor:  # elsewhere: fill the caches first (not with --refresh)
        wanted = {(str(s.scene.resolve()), s.config, t): (s.scene, configs[s.config, t])
                  for s in specs for t in truths}
        if not args.refresh:
            prefetch(executor, grade_tasks(wanted.values(), k=args.k, ref_spp=args.ref_spp,
                                           cache_dir=args.cache_dir), "renders")
    groups: dict[tuple[str, str, str], Group] = {}

    def group(s: Spec, truth: str) -> Group:
        key = (str(s.scene.resolve()), s.config, truth)
        if key not in groups:
            other_truth = COURSE if truth == PHYSICAL else PHYSICAL
            groups[key] = build_group(
                s.scene, configs[s.config, truth], k=args.k, ref_spp=args.ref_spp,
                cache_dir=args.cache_dir, refresh=args.refresh, alpha=args.alpha,
                block=args.block, resolution=args.resolution,
                other=(configs[s.config, other_truth],
                       lambda: group(s, other_truth).grader),
                # the other graded truth's calibrations in the same passes (with --refresh
                # each group recomputes its own anyway)
                together=() if args.refresh else
                [configs[s.config, t] for t in truths if t != truth])
        return groups[key]

    entries: list[tuple[Spec, dict[str, tuple[Grade, int]]]] = []
    t_grading = 0.0
    for s, sub in zip(specs, subs, strict=True):
        graded = {}
        for truth in truths:
            grp = group(s, truth)
            t0 = time.perf_counter()
            graded[truth] = (grp.grader.grade(sub), list(groups.values()).index(grp))
            t_grading += time.perf_counter() - t0
        entries.append((s, graded))
        print(printable(one_line(s, {t: g for t, (g, _) in graded.items()})))
    if args.out:
        write_report(args.out, entries, list(groups.values()), truths[0])
    total = time.perf_counter() - t_start
    print(f"harness.grade: {len(specs)} submission(s) in {total:.1f} s "
          f"({t_grading:.2f} s grading after set-up)", file=sys.stderr)
    return exit_code([graded[truths[0]][0] for _, graded in entries])


if __name__ == "__main__":
    sys.exit(run_cli(main))
