"""Run the intersection properties through hypothesis's own API and record each outcome.

`hypothesis_test(prop, settings)` is the one way a property becomes a hypothesis test, for
the pytest suite and for this runner alike: `given` its strategy, its recorded cases as
explicit examples.  `run_property` wraps the check to see every case hypothesis tries:
the cases before the first failure are the examples run, the rest is shrinking, and the
last failing case is the minimal counterexample hypothesis reports (it replays that case
last).  Nothing is parsed from pytest's output.

The budget is examples per unit of a property's share (BUDGETS, per preset); the seed is
hypothesis's random seed, the same for every property of a run.  Hypothesis also mixes
numeric literals of the loaded modules into its draws, so the same seed on edited code
may draw other cases: the seed makes a run repeatable, not frozen across versions.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable

import hypothesis
from hypothesis import HealthCheck, example, given, settings
from hypothesis.configuration import set_hypothesis_home_dir

from harness.properties.registry import PROPERTIES, Property
from renderer.errors import UserError

# examples per unit of share (the ci test profile runs 100): quick takes about 15 s
BUDGETS = {"ci": 10, "tiny": 10, "quick": 100, "full": 1000}
DEFAULT_SEED = 0
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]


def max_examples(prop: Property, budget: float) -> int:
    return max(1, round(prop.share * budget))


def hypothesis_test(prop: Property, config: settings,
                    check: Callable[[object], None] | None = None) -> Callable[[], None]:
    """The property as a hypothesis test: calling it draws cases (recorded ones first)
    and raises the check's AssertionError on the shrunk minimal case."""
    run = check or prop.check

    def test(case) -> None:
        run(case)

    test = given(prop.strategy())(test)
    for case in reversed(prop.examples):
        test = example(case)(test)
    return config(test)


def run_property(prop: Property, budget: float, seed: int = DEFAULT_SEED) -> dict:
    """One property's record: what it asserts, its oracle, the examples it ran, the seed,
    the outcome (holds, fails, open finding, finding not reproduced, error) and, for a
    failure, the minimal counterexample and the check's message."""
    calls: list[tuple[object, str | None]] = []

    def check(case) -> None:
        try:
            prop.check(case)
        except AssertionError as err:
            calls.append((case, str(err)))
            raise
        calls.append((case, None))

    n = max_examples(prop, budget)
    config = settings(max_examples=n, database=None, deadline=None, derandomize=False,
                      report_multiple_bugs=False, suppress_health_check=SLOW_OK,
                      print_blob=False)
    test = hypothesis.seed(seed)(hypothesis_test(prop, config, check))
    t0 = time.perf_counter()
    error = None
    try:
        test()
    except AssertionError:
        pass
    except Exception as err:  # noqa: BLE001 - a property that crashes is shown, not lost
        error = f"{type(err).__name__}: {err}"
    seconds = time.perf_counter() - t0
    failures = [i for i, (_, msg) in enumerate(calls) if msg is not None]
    failed = bool(failures) and error is None
    record = {"name": prop.name, "title": prop.title, "asserts": prop.asserts,
              "oracle": prop.oracle, "finding": prop.finding, "max_examples": n,
              "examples": failures[0] + 1 if failed else len(calls),
              "shrink_calls": len(calls) - failures[0] - 1 if failed else 0,
              "seed": seed, "seconds": seconds, "counterexample": None, "message": None,
              "recorded": False}
    if error is not None:
        record.update(outcome="error", message=error)
    elif failed:
        case, message = calls[failures[-1]]
        record.update(outcome="open finding" if prop.finding else "fails",
                      counterexample=repr(case),
                      message=message.replace(repr(case), "the counterexample"),
                      recorded=any(repr(case) == repr(c) for c in prop.examples))
    else:
        record["outcome"] = "finding not reproduced" if prop.finding else "holds"
    return record


def select(names: list[str] | None) -> tuple[Property, ...]:
    """The properties named (all when None); an unknown name is a UserError."""
    if not names:
        return PROPERTIES
    known = {p.name: p for p in PROPERTIES}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UserError(f"no property {', '.join(unknown)}; choose from {', '.join(known)}",
                        where="--only")
    return tuple(known[n] for n in names)


def run_properties(budget: float, seed: int = DEFAULT_SEED,
                   properties: tuple[Property, ...] = PROPERTIES,
                   progress: Callable[[dict], None] | None = None) -> dict:
    """Every property's record and the counts: failed (a property that should hold and
    does not, or crashed), open findings, held."""
    records = []
    with tempfile.TemporaryDirectory(prefix="cs184-hypothesis-") as home:
        # hypothesis keeps files of its own (a cache of the constants it mixes into its
        # draws) below the working directory; a run writes only its outputs
        set_hypothesis_home_dir(home)
        try:
            for prop in properties:
                records.append(run_property(prop, budget, seed))
                if progress:
                    progress(records[-1])
        finally:
            set_hypothesis_home_dir(None)
    outcomes = [r["outcome"] for r in records]
    return {"budget": budget, "seed": seed, "hypothesis": hypothesis.__version__,
            "properties": records,
            "failed": sum(o in ("fails", "error") for o in outcomes),
            "open_findings": sum(o == "open finding" for o in outcomes),
            "not_reproduced": sum(o == "finding not reproduced" for o in outcomes),
            "held": sum(o == "holds" for o in outcomes),
            "seconds": sum(r["seconds"] for r in records)}
