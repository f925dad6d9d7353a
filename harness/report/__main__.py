"""`python -m harness.report`: the comparison write-up (see harness.report.generate)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from harness import caches
from harness.executor import add_arguments as add_executor_arguments
from harness.executor import from_args
from harness.plan import PRESETS
from harness.report.generate import default_out, generate, portable, resolve_scenes
from harness.report.text import duration
from renderer import fsutil, limits
from renderer.cli import ArgumentParser, run_cli
from renderer.errors import printable


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = ArgumentParser(prog="python -m harness.report",
                        description="Render every bundled (or given) scene in both "
                                    "renderers and write an HTML comparison report.")
    ap.add_argument("--scenes", nargs="+", metavar="DIR_OR_FILE",
                    help="scene files or folders of .dae files (default: the bundled scenes)")
    ap.add_argument("--out", type=Path, help="report folder (default reports/<preset>)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--quick", dest="preset", action="store_const", const="quick",
                       help="the quick preset (default)")
    group.add_argument("--full", dest="preset", action="store_const", const="full",
                       help="the publication preset")
    group.add_argument("--preset", choices=sorted(PRESETS), help="any named preset")
    ap.add_argument("--cache", type=Path, default=caches.ROOT,
                    help="cache root (ours/ and reference/ below it; default .cache)")
    ap.add_argument("--no-bench", dest="bench", action="store_false",
                    help="leave out Part 2's BVH benchmark")
    ap.add_argument("--no-stability", dest="stability", action="store_false",
                    help="leave out harness.stability's stiff and extreme cases")
    ap.add_argument("--no-properties", dest="properties", action="store_false",
                    help="leave out the hypothesis intersection properties")
    ap.add_argument("--configs", nargs="+", metavar="NAME",
                    help="only these planned configs (e.g. direct_light depth_5)")
    ap.add_argument("--target-bias", type=limits.flag("--alpha"), metavar="B",
                    help="a stage that does not reject but cannot see a transport bias B "
                    "(a fraction) with 90%% power goes on to the next stage, as a "
                    "rejection does (more samples; default: it decides)")
    add_executor_arguments(ap)
    return ap.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    preset = dataclasses.replace(PRESETS[args.preset or "quick"],
                                 target_bias=args.target_bias)
    paths = resolve_scenes(args.scenes)
    out = fsutil.output_folder(args.out or default_out(preset, args.scenes), "--out")
    # the report replaces `out` as a whole: nothing it reads may lie inside
    fsutil.inputs_outside(out, {"the scene": paths, "the cache": args.cache}, "--out")
    with from_args(args) as executor:
        report = generate(paths, preset, out, cache=args.cache, bench=args.bench,
                          stability=args.stability, properties=args.properties,
                          configs=args.configs, executor=executor,
                          command=" ".join(["python -m harness.report",
                                            *map(portable, argv)]))
    s = report["summary"]
    print(f"harness.report: wrote {printable((out / 'index.html').resolve())}")
    cached = s["estimate"]["ours_renders"] + s["estimate"]["mitsuba_renders"] == 0
    print(f"{s['scenes']} scenes, {s['configs']} configs: {s['passed']} passed, "
          f"{s['failed']} failed"
          + (f", {s['undecided']} cannot tell" if s["undecided"] else "")
          + (f", {s['errors']} errors" if s["errors"] else "")
          + f" in {duration(s['seconds'])} "
          + ("(every render from the caches)" if cached else
             f"(estimated {duration(s['estimate_seconds'])})"))
    if s["properties_failed"]:
        print(f"harness.report: {s['properties_failed']} property tests fail (see the "
              "report's \"Property tests\" section)")
    return 1 if s["properties_failed"] else 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
