"""The report's section "How often is this harness wrong?", from the latest calibration.json.

`python -m harness.bench calibration` measures the gates' and the grader's false-alarm rates
and power on seeds nothing was tuned on (harness.bench.calibration); this module reads what
it wrote, turns it into tables, and draws the block p-values' QQ plot under the null and the
power curves.  The report never runs the benchmark itself (it takes minutes to hours): with
no file, the section says how to make one.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from harness.report.text import percent
from renderer.fsutil import atomic_path

SOURCE = Path("reports") / "calibration.json"  # where the benchmark writes by default
# harness.bench.injected's record, in the cache root's bench folder
INJECTED_SOURCE = "injected.json"


def _rate(v: dict, n: int, fmt: str = ".1f") -> str:
    return f"{v['biased']}/{n} (≤ {percent(v['upper_95'], fmt, '%')})"


def _qq_plot(path: Path, configs: list[dict]) -> None:
    """Observed against expected block p-values on log axes: per config its first stage
    (solid, every trial) and its last (dashed, the trials that reached it, the blocks the
    skewness rule trusts), with the widest pointwise 95% band among them.  The procedure
    is valid where one of its stages is (harness.bench.calibration.stage_pvalues): a
    heavy-tailed config's first stage falls below its band, its last must not."""
    fig = Figure(figsize=(6.4, 4.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lines = [(c, st) for c in configs for st in (c["stages"][0], c["stages"][-1])
             if st["qq"]["expected"]]
    band = max((st["qq"] for _, st in lines), key=lambda q: len(q["expected"]), default=None)
    if band:
        ax.fill_between(band["expected"], band["low"], band["high"], color="0.85",
                        label="95% band (uniform p)")
    for c, st in lines:
        q = st["qq"]
        ax.plot(q["expected"], np.maximum(q["observed"], 1e-12), lw=1.0, alpha=0.8,
                ls="--" if st["stage"] else "-",
                label=f"{c['scene']} · {c['config']} · stage {st['stage'] + 1}")
    lo = min((q for _, st in lines for q in st["qq"]["expected"]), default=1e-4)
    ax.plot([lo, 1], [lo, 1], color="black", lw=0.8)
    ax.set(xscale="log", yscale="log", xlabel="expected p (uniform order statistic)",
           ylabel="observed block p", title="Block p-values of correct renders, by stage")
    ax.legend(fontsize=6.5, ncol=2, loc="upper left")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="svg", metadata={"Date": None})


def _power_plot(path: Path, configs: list[dict], alpha: str) -> None:
    fig = Figure(figsize=(6.4, 4.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for c in configs:
        rates = c["power"][alpha]["rates"]
        pts = [(float(b), r) for b, r in rates.items() if r is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), marker="o", ms=3, lw=1.0,
                    label=f"{c['scene']} · {c['config']}")
    ax.axhline(0.9, color="0.5", lw=0.8, ls="--")
    ax.axhline(0.5, color="0.5", lw=0.8, ls=":")
    ax.set(xscale="log", xlabel="transport-only bias b (pixels not seeing a light × (1 − b))",
           ylabel="P(biased)", ylim=(-0.02, 1.02), title=f"Gate power at α = {alpha}")
    ax.legend(fontsize=6.5, ncol=2, loc="upper left")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="svg", metadata={"Date": None})


def calibration_section(folder: Path, source: Path = SOURCE) -> dict:
    """The section's tables and figures (written into `folder`), or a note when there is
    no calibration.json to read."""
    if not source.is_file():
        return {"available": False, "source": str(source), "error": None}
    try:
        return {"available": True, "source": str(source),
                **_section(json.loads(source.read_text()), folder)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        return {"available": False, "source": str(source),
                "error": f"{type(err).__name__}: {err}"}


def _section(data: dict, folder: Path) -> dict:
    """The section from calibration.json's content; KeyError or TypeError where it is
    shaped differently."""
    configs = data["configs"]
    alphas = [f"{a:g}" for a in data["alphas"]]
    rows = []
    for c in configs:
        fa = c["false_alarms"]
        p90 = c["power"][alphas[0]]["bias_90"]
        p50 = c["power"][alphas[0]]["bias_50"]
        rows.append([c["scene"], c["config"], str(c["trials"]),
                     *(_rate(fa[a], c["trials"]) for a in alphas),
                     str(fa[alphas[0]]["cannot_tell"]), percent(p50, ".1f", "%"),
                     percent(p90, ".1f", "%")])
    pool = data.get("pooled")   # records before it have no pooled figure
    if pool:
        rows.append([f"all {pool['configs']} distinct configs, pooled", "", str(pool["trials"]),
                     *(_rate(pool["false_alarms"][a], pool["trials"]) for a in alphas),
                     "", "", ""])
    _qq_plot(folder / "calibration-qq.svg", configs)
    _power_plot(folder / "calibration-power.svg", configs, alphas[0])
    grader, course = data.get("grader"), data.get("course_power")
    return {"size": data.get("size", "?"),
            "preset": data["preset"], "seconds": data.get("seconds"),
            "trial_seed": data["trial_seed"], "alphas": alphas,
            "columns": ["scene", "config", "trials",
                        *(f"biased at α = {a} (95% bound)" for a in alphas),
                        f"cannot tell at α = {alphas[0]}", "50% power", "90% power"],
            "rows": rows, "qq": "calibration-qq.svg", "power": "calibration-power.svg",
            "grader": grader, "grader_rows": _grader_rows(grader),
            "course": course, "course_rows": _grader_rows(course)}


def _grader_rows(grader: dict | None) -> list[list[str]]:
    if not grader:
        return []
    def at(v: dict, a: str) -> str:   # records before biased_at have only α = 0.01
        if a not in v.get("biased_at", {}):
            return "—"
        return _rate({"biased": v["biased_at"][a], "upper_95": v["upper_95_at"][a]}, v["n"],
                     ".2f")   # a bound near 0.15% must not read as 0.1% or 0.2%
    return [[kind, str(v["n"]), _rate(v, v["n"]), at(v, "0.001"), str(v["cannot tell"])]
            for kind, v in grader["kinds"].items()]


def injected_section(source: Path, display: str | None = None) -> dict | None:
    """The injected-bias bench's last record (harness.bench.injected) as the section's
    table: would the report's own procedure have seen a real bias?  None without a
    readable record.  display: the record's path as the page names it; its scenes are
    named by their folders, since the record need not be of this report's scenes."""
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
        folders = sorted({Path(p).parent.name or "." for p in data["scenes"]})
        rows = [[r["scene"], r["config"], r["correct"]["verdict"], r["injected"]["verdict"],
                 str(r["injected"]["stages"]),
                 _seen(r["correct"]["detectable_bias"]) if r["transport"] else "no transport"]
                for r in data["rows"]]
        return {"source": display or str(source), "scenes": len(data["scenes"]),
                "folders": folders, "bias": data["bias"], "preset": data["preset"],
                "power": data["power"], "alpha": data["alpha_report"],
                "configs_planned": data["configs_planned"], "done": data["done"],
                "summary": data["summary"], "seconds": data["seconds"], "rows": rows}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _seen(bias: float | None) -> str:
    return "> 100%" if bias is None else percent(bias, ".1f", "%")
