"""`python -m harness.properties`: run the intersection properties and write their
outcomes as JSON (the report's "Property tests" section runs the same through
harness.report.properties).  Exit 0 when every property holds or is an open finding,
1 when one fails, 2 on bad input."""

from __future__ import annotations

import sys

from harness import jsonio
from harness.plan import PRESETS
from harness.properties.runner import BUDGETS, DEFAULT_SEED, run_properties, select
from renderer import limits
from renderer.cli import ArgumentParser, run_cli
from renderer.errors import printable
from renderer.fsutil import distinct_outputs, write_text


def _line(rec: dict) -> str:
    lines = [f"{rec['outcome']:<24}{rec['name']:<26}{rec['examples']:>6} examples "
             f"{rec['seconds']:6.1f} s"]
    if rec["counterexample"]:
        lines += [f"    counterexample: {rec['counterexample']}", f"    {rec['message']}"]
    return "\n".join(printable(line) for line in lines)


def main(argv: list[str]) -> int:
    ap = ArgumentParser(prog="python -m harness.properties",
                        description="Run the hypothesis intersection properties.")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                    help="the example budget of this report preset [quick]")
    ap.add_argument("--examples", type=limits.flag("--examples"),
                    help="examples per unit of a property's share (overrides --preset)")
    ap.add_argument("--seed", type=limits.flag("--seed"), default=DEFAULT_SEED,
                    help=f"hypothesis's seed [{DEFAULT_SEED}]")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these properties")
    ap.add_argument("--out", help="write the outcomes here as JSON")
    args = ap.parse_args(argv)
    props = select(args.only)
    if args.out:
        distinct_outputs({"--out": args.out}, {})  # a FIFO or a folder fails now, not later
    budget = args.examples or BUDGETS[args.preset]
    result = run_properties(budget, args.seed, props,
                            progress=lambda rec: print(_line(rec), flush=True))
    print(f"{result['held']} hold, {result['open_findings']} open findings, "
          f"{result['failed']} fail (budget {budget}, seed {args.seed})")
    if args.out:
        write_text(args.out, jsonio.dumps(result, indent=1) + "\n")
    return 1 if result["failed"] else 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
