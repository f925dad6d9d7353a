"""The report: it generates, its JSON validates, it loads in a browser without a broken
image or a console error, a warm second run renders nothing, inputs cannot inject markup
or paths, and an interrupted run leaves the previous report whole.

The run uses the "tiny" preset (32×24, 16 spp, Mitsuba 64) on two bundled scenes that
between them cover every part: cornell_spheres (area light: light-sample sweep, bounces,
roulette, adaptive) and point_lit (delta light: the left-out families).
"""

from __future__ import annotations

import html as html_lib
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness.identity import renderer_digest
from harness.plan import PRESETS, plan
from harness.render_cache import RenderCache
from harness.report import generate as report
from harness.report.__main__ import main as report_main
from harness.report.html import render_html
from harness.report.items import slugify
from harness.report.outputs import OutputCache, code_closure
from renderer.config import Config
from renderer.result import RenderResult
from scenes.make_scenes import SCENES_DIR

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "harness" / "report" / "schema.json"
SCENES = [SCENES_DIR / "cornell_spheres.dae", SCENES_DIR / "point_lit.dae"]
# one or two configs of every part (--configs), so the run stays short
CONFIGS = ["zero_bounce", "direct_light", "direct_hemisphere", "light_samples_1",
           "light_samples_4", "depth_2", "depth_5", "bounce_2", "depth_5_rr", "adaptive"]


def _run(out: Path, cache: Path, *extra: str) -> tuple[float, str]:
    cmd = [sys.executable, "-m", "harness.report", "--preset", "tiny", "--out", str(out),
           "--cache", str(cache), "--scenes", *map(str, SCENES), "--configs", *CONFIGS,
           *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    seconds = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    return seconds, proc.stdout


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """A cold run and a warm run into the same cache; their folders, times and output."""
    base = tmp_path_factory.mktemp("report")
    cache = base / "cache"
    cold_s, cold_out = _run(base / "cold", cache)
    warm_s, warm_out = _run(base / "warm", cache)
    print(f"\nreport, tiny preset, 2 scenes: cold {cold_s:.1f} s, warm {warm_s:.1f} s "
          f"({cold_s / warm_s:.1f}x)")
    return {"cold": base / "cold", "warm": base / "warm", "cache": cache, "base": base,
            "stdout": {"cold": cold_out, "warm": warm_out}}


def _load(folder: Path) -> dict:
    return json.loads((folder / "report.json").read_text())


def test_report_generates_and_its_json_validates(reports):
    jsonschema = pytest.importorskip("jsonschema")
    folder = reports["cold"]
    data = _load(folder)
    jsonschema.validate(data, json.loads(SCHEMA.read_text()))
    assert (folder / "index.html").is_file() and (folder / "style.css").is_file()
    s = data["summary"]
    from renderer.collada import load

    planned = sum(len(set(plan(load(p), PRESETS["tiny"].base()).names()) & set(CONFIGS))
                  for p in SCENES)
    assert s["scenes"] == 2 and s["configs"] == s["passed"] + s["failed"] + s["errors"]
    assert s["configs"] == planned > 10
    assert s["errors"] == 0, [c["error"] for sc in data["scenes"] for c in sc["configs"]
                              if c["verdict"] == "error"]
    out = reports["stdout"]["cold"]
    assert "estimated" in out and str(folder / "index.html") in out
    assert re.search(r"2 scenes, \d+ configs: \d+ passed, \d+ failed in ", out)
    names = {sc["name"]: sc for sc in data["scenes"]}
    assert "light_sample_sweep" in names["point_lit"]["plan"]["left_out"]
    assert names["cornell_spheres"]["parts"]["roulette"] is not None
    assert names["cornell_spheres"]["convergence"]["slopes"]["ours"] is not None
    assert data["bench"]["rows"] and data["stability"]["tables"]
    renders = data["bench"]["renders"]
    assert renders["rows"] and all(r["speedup"] > 1 for r in renders["scenes"])
    props = data["properties"]
    assert props["failed"] == 0 and props["held"] >= 5 and props["open_findings"] >= 1
    assert all(p["counterexample"] for p in props["properties"]
               if p["outcome"] == "open finding")
    figure = names["cornell_spheres"]["spp_figure"]
    assert [row["spp"] for row in figure["rows"]] == [1, 2, 4, 8, 16, 64, 1024]
    conv = names["cornell_spheres"]["convergence"]
    assert conv["repeat"] >= 1 and conv["one_off"]["mitsuba"]["scene_load_s"] > 0
    assert not data["stability"]["notes"], data["stability"]["notes"]
    # each config says what its test could see; -m 0 shows only emission
    configs = {(sc["name"], c["name"]): c for sc in data["scenes"] for c in sc["configs"]}
    assert not configs["cornell_spheres", "zero_bounce"]["transport_lit"]
    seen = configs["cornell_spheres", "direct_light"]["detectable_bias"]
    assert configs["cornell_spheres", "direct_light"]["transport_lit"] and 0 < seen < 1
    assert s["weak"]["configs"] == sum(s["weak"]["names"].values())
    assert "bias found 90%" in (folder / "index.html").read_text()
    # every file the page names exists and lies inside the report folder
    html = (folder / "index.html").read_text()
    for ref in re.findall(r'(?:src|href)="([^"#][^"]*)"', html):
        target = (folder / ref).resolve()
        assert target.is_relative_to(folder.resolve()) and target.is_file(), ref


def test_no_path_of_the_machine_in_the_report(reports):
    """The report was made from absolute paths (scenes, --out, --cache): none of them, nor
    the checkout's, may appear in any file it wrote."""
    machine = [re.compile(r"(?<![.\w])" + re.escape(str(p)))  # relative ../x/ is fine
               for p in (ROOT, reports["base"], SCENES[0].parent)]
    for path in reports["cold"].rglob("*"):
        if path.is_file() and path.suffix in (".html", ".json", ".css", ".svg"):
            text = path.read_text()
            assert not [m.pattern for m in machine if m.search(text)], path


def test_warm_run_renders_nothing(reports):
    data = _load(reports["warm"])
    configs = [c for sc in data["scenes"] for c in sc["configs"]]
    assert configs and all(c["mitsuba"]["cache"] == "hit" for c in configs)
    assert all(c["ours"]["cache"] == "hit" for c in configs)
    assert data["summary"]["estimate"]["mitsuba_renders"] == 0
    assert data["summary"]["estimate"]["ours_renders"] == 0
    assert data["summary"]["passed"] == _load(reports["cold"])["summary"]["passed"]


CHECK_SCRIPT = """<script>
window.__errors = [];
window.addEventListener("error", function (e) {
  var t = e.target || {};
  window.__errors.push(String(e.message || t.src || t.href || "error"));
}, true);
var __ce = console.error;
console.error = function () { window.__errors.push([].slice.call(arguments).join(" "));
  __ce.apply(console, arguments); };
window.addEventListener("load", function () {
  var imgs = [].slice.call(document.images);
  var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                   .map(function (i) { return i.getAttribute("src"); });
  var pre = document.createElement("pre");
  pre.id = "__check";
  var ids = [].slice.call(document.querySelectorAll("main > section"))
                .map(function (x) { return x.id; });
  pre.textContent = JSON.stringify({images: imgs.length, broken: broken,
    errors: window.__errors, sheets: document.styleSheets.length, sections: ids,
    part2_tables: document.querySelectorAll("#part2 table.bench").length,
    property_rows: document.querySelectorAll("#properties table.props tbody tr").length});
  document.body.appendChild(pre);
});
</script>"""


# sections the page must have (others may come and go)
SECTIONS = ["overview", "scenes", "part1", "part2", "part3", "part4", "part5", "course",
            "convergence", "stability", "properties", "details", "environment"]


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_loads_in_chromium_without_broken_images(reports, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it with "
                    "WITH_CHROMIUM=1)")
    folder = reports["cold"]
    html = (folder / "index.html").read_text()
    # every image loads eagerly in the check copy; the script reports what it saw
    check = folder / "check.html"
    check.write_text(html.replace(' loading="lazy"', "").replace("<head>",
                                                                  "<head>" + CHECK_SCRIPT, 1))
    flags = [browser, "--headless", "--no-sandbox", "--disable-gpu",
             "--allow-file-access-from-files", "--enable-logging=stderr", "--v=0"]
    proc = subprocess.run([*flags, "--virtual-time-budget=20000", "--dump-dom",
                           check.as_uri()], capture_output=True, text=True, timeout=180)
    check.unlink()
    found = re.search(r'<pre id="__check">(.*?)</pre>', proc.stdout, re.S)
    assert found, proc.stderr[-2000:]
    result = json.loads(html_lib.unescape(found.group(1)))
    assert result["images"] > 40 and result["broken"] == [], result
    assert set(SECTIONS) <= set(result["sections"]), result["sections"]
    assert result["part2_tables"] == 2 and result["property_rows"] >= 5, result
    assert result["errors"] == [] and result["sheets"] == 1, result
    console = [ln for ln in proc.stderr.splitlines() if "CONSOLE" in ln]
    assert console == [], console
    shot = tmp_path / "report.png"
    subprocess.run([*flags[:4], "--hide-scrollbars", f"--screenshot={shot}",
                    "--window-size=1400,3000", (folder / "index.html").as_uri()],
                   capture_output=True, timeout=180)
    assert shot.is_file() and shot.stat().st_size > 10_000
    print(f"\nscreenshot: {shot}")


def test_input_names_are_escaped_and_never_become_paths(reports):
    data = _load(reports["cold"])
    evil = '<script>alert(1)</script>"\'&../../etc/passwd'
    scene = data["scenes"][0]
    scene["name"], scene["file"] = evil, evil
    scene["contents"]["notes"].append(evil)
    html = render_html(data)
    assert "<script>" not in html and "&lt;script&gt;" in html
    slug = slugify(evil, set())
    assert re.fullmatch(r"[A-Za-z0-9_-]+", slug) and ".." not in slug
    taken: set[str] = set()
    assert slugify("a b", taken) != slugify("a/b", taken)  # collisions get a suffix


def test_a_failing_property_is_a_red_row_and_exit_status_1(reports, monkeypatch, capsys):
    """The page shows a failing property as a red row with its counterexample, and the
    report's command exits 1 (what it prints says why)."""
    data = _load(reports["cold"])
    prop = data["properties"]["properties"][0]
    prop.update(outcome="fails", counterexample="TriangleCase(v=((0.5, 1e-300, 2.0),))",
                message="missed a hit")
    data["properties"]["failed"] = 1
    html = render_html(data)
    assert 'class="biased-row"' in html and "TriangleCase(v=((0.5, 1e-300, 2.0),))" in html
    data["summary"]["properties_failed"] = 1
    monkeypatch.setattr("harness.report.__main__.generate", lambda *a, **k: data)
    out = reports["base"] / "exit"
    assert report_main(["--scenes", str(SCENES[0]), "--out", str(out)]) == 1
    assert "1 property tests fail" in capsys.readouterr().out


def test_bvh_rates_show_three_significant_figures():
    """A brute-force rate of 0.00123 M rays/s is printed as such, not as 0.00."""
    from harness.report.bench import bench_rows

    method = {"build_s": 0.0, "nodes": 1, "depth": 0, "primary_mrays": 0.00123,
              "random_mrays": 0.000456, "tests_per_ray": 5e4}
    rows = bench_rows([{"scene": "s", "triangles": 5, "spheres": 0, "skipped": {},
                        "methods": [{**method, "method": "none"}]}])
    assert rows[0][6:8] == ["0.00123", "0.000456"]


def test_an_interrupted_run_leaves_the_previous_report(reports, monkeypatch):
    out = reports["base"] / "kept"
    shutil.copytree(reports["warm"], out)
    before = (out / "report.json").read_bytes()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_report", interrupted)

    with pytest.raises(KeyboardInterrupt):
        report.generate(SCENES, PRESETS["tiny"], out, cache=reports["cache"], bench=False,
                        configs=CONFIGS)
    assert (out / "report.json").read_bytes() == before
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


def test_missing_scene_is_one_line_user_error(tmp_path, capsys):
    from renderer.cli import run_cli

    assert run_cli(report_main, ["--scenes", str(tmp_path / "nope.dae")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such scene file or folder" in err[0]
    (tmp_path / "empty").mkdir()
    assert run_cli(report_main, ["--scenes", str(tmp_path / "empty")]) == 2


# -- the caches ------------------------------------------------------------------------------

def _result(seed: int) -> RenderResult:
    rng = np.random.default_rng(seed)
    s = rng.random((4, 5, 3))
    return RenderResult(s, s * s, np.full((4, 5), 3), {"seconds": 0.5},
                        {"rate": rng.random((4, 5))})


def test_render_cache_round_trips_and_rejects_damage(tmp_path):
    from renderer.collada import load

    scene = load(SCENES[1])
    cache = RenderCache(tmp_path)
    cfg = Config(spp=3, width=5, height=4)
    key = cache.key(scene, cfg)
    assert cache.get(key) is None
    cache.put(key, _result(1))
    got = cache.get(key)
    assert np.array_equal(got.sum, _result(1).sum) and got.stats["seconds"] == 0.5
    assert np.array_equal(got.extra["rate"], _result(1).extra["rate"])
    assert key != cache.key(scene, cfg.with_(seed=1))
    assert key != cache.key(scene, cfg, "normals")
    path = cache.path(key)
    path.write_bytes(path.read_bytes()[:-40])  # truncated
    assert cache.get(key) is None


def test_render_cache_key_follows_the_renderer_source(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    before = renderer_digest(pkg)
    (pkg / "a.py").write_text("x = 2\n")
    assert renderer_digest(pkg) != before


def test_output_cache_checks_every_file(tmp_path):
    cache = OutputCache(tmp_path / "c", {"salt": 1})
    made = tmp_path / "made"
    (made / "img").mkdir(parents=True)
    (made / "img" / "a.png").write_bytes(b"png bytes")
    key = cache.key({"item": "x"})
    cache.store(key, {"name": "x"}, [made / "img" / "a.png"], made)
    dest = tmp_path / "dest"
    assert cache.load(key, dest) == {"name": "x"}
    assert (dest / "img" / "a.png").read_bytes() == b"png bytes"
    stored = next((tmp_path / "c").rglob("a.png"))
    stored.write_bytes(b"other bytes")
    assert cache.load(key, tmp_path / "dest2") is None
    assert key != OutputCache(tmp_path / "c", {"salt": 2}).key({"item": "x"})


def test_output_cache_keys_follow_the_code_that_makes_the_item():
    closure = code_closure("harness.report.items")
    # what the item renders and compares with, and the packages above them
    assert {"harness.compare", "harness.mitsuba.reference", "harness.mitsuba",
            "harness.mitsuba.plugins.moment", "renderer.render", "renderer.integrator",
            "harness", "harness.report"} <= set(closure)
    # a module the item never reaches does not invalidate it: the grader, the page, the
    # CLI of harness.compare (lazy imports count: the whole import graph is read)
    assert not {"harness.grade", "harness.report.html", "harness.report.generate",
                "harness.compare.__main__"} & set(closure)
