"""Benchmarks: `python -m harness.bench {bvh,render,executor,mistakes,all} [ARGS…]`.

    python -m harness.bench bvh [SCENES…] [--json PATH]   BVH build and ray throughput
                                                           (harness.bench.bvh)
    python -m harness.bench render [SCENE] [--json PATH]  whole renders, ours vs Mitsuba
                                                           (harness.bench.render)
    python -m harness.bench executor [--workers N …]      the quick report on 1 and N
                                                           local worker processes
    python -m harness.bench calibration [--quick]          measured false-alarm rates and
                                                           power (harness.bench.calibration)
    python -m harness.bench mistakes [--quick|--full|--tiny] does the grader name the
                                                           homework's known mistakes
                                                           (harness.bench.mistakes)
    python -m harness.bench injected [--scenes …]          would the report see a known
                                                           bias (harness.bench.injected)
    python -m harness.bench all                            bvh and render, with defaults
"""

from __future__ import annotations

import sys

from harness.bench import bvh, calibration, executor, injected, mistakes, render
from renderer.cli import run_cli
from renderer.errors import UserError

USAGE = ("usage: python -m harness.bench "
         "{bvh,render,executor,calibration,mistakes,injected,all} "
         "[ARGS...]  "
         "(-h after one for help)")


def _bvh(argv: list[str]) -> int:
    return bvh.main(argv)


def _render(argv: list[str]) -> int:
    return render.main(argv)


def _all(argv: list[str]) -> int:
    if argv:
        raise UserError(f"`all` takes no arguments (got {' '.join(argv)!r}); run `bvh` or "
                        "`render` with them instead", where="bench")
    return max(_bvh([]), _render([]))


def _executor(argv: list[str]) -> int:
    return executor.main(argv)


COMMANDS = {"bvh": _bvh, "render": _render, "executor": _executor,
            "calibration": calibration.main, "mistakes": mistakes.main,
            "injected": injected.main, "all": _all}


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--help"):
        print(USAGE)
        print(__doc__.split("\n\n")[1])
        return 0
    if not argv:
        raise UserError(f"no benchmark given; choose one of {', '.join(COMMANDS)} "
                        "(--help says what each measures)", where="bench")
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        raise UserError(f"unknown benchmark {command!r}; choose one of "
                        f"{', '.join(COMMANDS)}", where="bench")
    return COMMANDS[command](rest)


if __name__ == "__main__":
    sys.exit(run_cli(main))
