"""What a grading run writes: grades.json, grades.csv, index.html and the images per
submission, all below the output folder, every file name made by `safe_name`."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from pathlib import Path

import jinja2
import numpy as np
from matplotlib import colormaps  # deferred by this module: only a run with --out loads it

from harness import jsonio
from harness.grade import Grade, Group
from harness.grade.manifest import Spec
from harness.stats import upsample
from renderer.fsutil import write_text
from renderer.imageio import encode_cs184, write_png8

TEMPLATES = Path(__file__).resolve().parent / "templates"
# What a run writes below --out: these files, and the folder IMAGES, every file of which
# it makes (harness.grade checks, before grading, that no input lies among them).
GRADES_JSON, GRADES_CSV, INDEX_HTML, IMAGES = "grades.json", "grades.csv", "index.html", "images"


_SAFE = re.compile(r"[^A-Za-z0-9_-]+")


def safe_name(index: int, path: Path) -> str:
    """A file-name-safe id for submission `index`: digits, letters, '-' and '_' only, so
    that no input name can become a path outside the output folder."""
    slug = _SAFE.sub("_", path.stem).strip("_-")[:40] or "submission"
    return f"{index:03d}-{slug}"


def _csv_cell(value) -> str:
    """Spreadsheet-safe text: a leading = + - @ would be read as a formula."""
    text = "" if value is None else str(value)
    return "'" + text if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text


def _num(value, spec: str) -> str:
    return "" if value is None else format(value, spec)


def _diverging(values: np.ndarray, lim: float) -> np.ndarray:
    t = np.clip(np.nan_to_num(values / lim, nan=0.0) * 0.5 + 0.5, 0.0, 1.0)
    rgb = (colormaps["RdBu_r"](t)[..., :3] * 255).astype(np.uint8)
    rgb[np.isnan(values)] = (128, 128, 128)
    return rgb


def _outlined(image: np.ndarray, blocks: np.ndarray, block: int, colour) -> np.ndarray:
    out = image.copy()
    h, w = out.shape[:2]
    for by, bx in np.argwhere(blocks):
        y0, x0 = by * block, bx * block
        y1, x1 = min(h, y0 + block) - 1, min(w, x0 + block) - 1
        out[y0, x0:x1 + 1] = out[y1, x0:x1 + 1] = colour
        out[y0:y1 + 1, x0] = out[y0:y1 + 1, x1] = colour
    return out


def write_images(folder: Path, name: str, g: Grade, submission: str) -> dict[str, str]:
    """The error map (per-block relative bias) and where-it-differs images of one grade,
    beside `submission`, the already written image of the submission itself."""
    bt = g.family.blocks
    shape = bt.shape
    lim = max(0.05, float(np.nanquantile(np.abs(g.block_bias), 0.95))
              if np.isfinite(g.block_bias).any() else 0.05)
    err = upsample(_diverging(g.block_bias, lim), bt.block, shape)
    dim = (g.display.astype(np.float64) * 0.45).astype(np.uint8)
    where = _outlined(dim, g.family.rejected_blocks, bt.block, (255, 40, 40))
    out = {"submission": submission}
    for kind, img in (("error", err), ("differs", where)):
        rel = f"{IMAGES}/{name}_{kind}.png"
        write_png8(folder / rel, img)
        out[kind] = rel
    out["error_scale"] = f"±{lim:.0%}"
    return out


def write_report(out: Path, entries: Sequence[tuple[Spec, dict[str, tuple[Grade, int]]]],
                 groups: Sequence[Group], primary: str) -> None:
    """Everything under `out`: per-submission images in out/images, the ground truth of each
    group, grades.json, grades.csv and index.html.  entries: per submission, its grade and
    group under each truth; `primary` is the truth the exit code follows, whose grade is
    each submission's "grade" in grades.json (all of them under "grades").  File names come
    from safe_name only."""
    gt_images, group_rows = {}, []
    for gid, grp in enumerate(groups):
        rel = f"{IMAGES}/ground_truth_{gid}.png"
        write_png8(out / rel, encode_cs184(grp.grader.centre.mean))
        gt_images[gid] = rel
        group_rows.append({"id": gid, "truth": grp.config.semantics, "scene": str(grp.scene_path),
                           "config": str(grp.config), "k": grp.grader.calibration.k,
                           "reference_spp": int(grp.grader.reference.count.max()),
                           "adaptive_centre": grp.grader.stopping is not None,
                           "block": grp.grader.block, "alpha": grp.grader.alpha,
                           "resolution": grp.grader.resolution,
                           "seconds": grp.seconds})
    rows = []
    for i, (s, graded) in enumerate(entries, start=1):
        name = safe_name(i, s.file)
        shown = f"{IMAGES}/{name}_submission.png"  # the same image under every truth
        write_png8(out / shown, next(iter(graded.values()))[0].display)
        per = {truth: {"group": gid, "grade": jsonio.plain(g.to_dict()),
                       "images": write_images(out, f"{name}_{truth}", g, shown)}
               for truth, (g, gid) in graded.items()}
        rows.append({"id": name, "student": s.student, "file": str(s.file),
                     "scene": str(s.scene), "config": s.config, "truth": primary,
                     **per[primary], "grades": per})
    write_outputs(out, rows, group_rows, gt_images)


def write_outputs(out: Path, rows: list[dict], groups: list[dict], gt_images: dict) -> None:
    """grades.json, grades.csv (a line per submission and truth) and index.html, each
    written atomically inside `out`."""
    meta = {"tool": "harness.grade", "groups": groups, "submissions": rows}
    write_text(out / GRADES_JSON, jsonio.dumps(meta, indent=2) + "\n")
    buf = io.StringIO()
    cols = ["id", "student", "file", "scene", "config", "truth", "verdict", "p_value",
            "relative_bias", "relative_bias_se", "cause", "reason", "radiance_bias",
            "radiance_bias_se", "min_detectable_bias"]
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(cols)
    for r in rows:
        for truth, per in r["grades"].items():
            gr = per["grade"]
            whole = (gr["regions"] or {}).get("whole") or {}
            cause = gr["cause"]["name"] if gr["cause"] else ""
            # the config is typed by a user: defused like every other text from the inputs
            wr.writerow([_csv_cell(r["id"]), _csv_cell(r["student"]), _csv_cell(r["file"]),
                         _csv_cell(r["scene"]), _csv_cell(r["config"]), truth, gr["verdict"],
                         _num(gr["p_value"], ".4g"), _num(whole.get("relative_bias"), ".5f"),
                         _num(whole.get("relative_bias_se"), ".5f"), cause,
                         _csv_cell(gr["reason"] or ""), _num(whole.get("radiance_bias"), ".5f"),
                         _num(whole.get("radiance_bias_se"), ".5f"),
                         _num(gr["min_detectable_bias"], ".5f")])
    write_text(out / GRADES_CSV, buf.getvalue())
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=True, undefined=jinja2.StrictUndefined)
    html = env.get_template("index.html.j2").render(rows=rows, groups=groups,
                                                     gt_images=gt_images)
    write_text(out / INDEX_HTML, html)
