"""Part 2's BVH tables in the report: the homework's render seconds with and without the
BVH on the course's large meshes (`render_table`), and harness.bench.bvh's build and
M rays/s on the report's largest scenes (`run_bench`).

Their figures are kept in the output cache with everything else, so a warm run shows the
figures measured with the same code; any code change measures again.
"""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from harness import identity
from harness.bench import bvh
from harness.pipeline import SceneRun
from harness.plan import Preset
from harness.report.outputs import OutputCache
from harness.report.text import number
from renderer import collada
from renderer.accel import build_accel
from renderer.config import Config
from scenes.make_scenes import SCENES_DIR, course_scenes_dir

BENCH_COLUMNS = ("scene", "primitives", "method", "build ms", "nodes", "depth",
                 "primary M rays/s", "random M rays/s", "tests / ray", "× brute force",
                 "÷ Mitsuba")
BENCH_SCENES = 4  # the largest scenes of at least BENCH_MIN_PRIMS, plus the smallest one
BENCH_MIN_PRIMS = 1000


def bench_params(preset: Preset) -> dict:
    """The BVH bench's size: the bench's own defaults for --full, a fraction otherwise."""
    if preset.name == "full":
        return {"n_rays": 2_000_000, "brute_budget": 3e8, "repeat": 3}
    return {"n_rays": 200_000, "brute_budget": 1.2e8, "repeat": 1}


def bench_rows(results: list[dict]) -> list[list[str]]:
    """The homework's "no BVH vs BVH" table, one row per scene and method plus Mitsuba."""
    rows = []
    for res in results:
        prims = f"{res['triangles'] + res['spheres']:,}"
        none = next((m for m in res["methods"] if m["method"] == "none"), None)
        mit = res.get("mitsuba")
        for m in res["methods"]:
            speed = (m["random_mrays"] / none["random_mrays"]) if none else None
            ratio = m["random_mrays"] / mit["random_preliminary_mrays"] if mit else None
            rows.append([res["scene"], prims, m["method"], number(m["build_s"] * 1e3, ".1f"),
                         f"{m['nodes']:,}", str(m["depth"]), number(m["primary_mrays"]),
                         number(m["random_mrays"]), number(m["tests_per_ray"], ".1f"),
                         number(speed, ".1f") + ("×" if speed else ""),
                         number(ratio) + ("×" if ratio else "")])
        for method, why in res["skipped"].items():
            rows.append([res["scene"], prims, method, f"skipped: {why}"])
        if mit:
            rows.append([res["scene"], prims, "Mitsuba",
                         "", "", "", number(mit["primary_preliminary_mrays"]),
                         number(mit["random_preliminary_mrays"]), "", "", "1×"])
    return rows


def bench_scenes(runs: list[SceneRun]) -> list[SceneRun]:
    """The scenes a BVH matters on (the largest few), and the smallest for contrast."""
    def prims(r: SceneRun) -> int:
        return r.scene.n_triangles + r.scene.n_spheres

    ordered = sorted(runs, key=prims, reverse=True)
    big = [r for r in ordered if prims(r) >= BENCH_MIN_PRIMS][:BENCH_SCENES]
    return big + [r for r in ordered[-1:] if r not in big]


def bench_key(runs: list[SceneRun], preset: Preset, outputs: OutputCache) -> str:
    """The output-cache key of the bench on `runs` (already the bench's scenes)."""
    return outputs.key({"item": "bench", **bench_params(preset),
                        "scenes": [[r.name, identity.scene_digest(r.scene)] for r in runs]},
                       code="harness.bench.bvh")


def run_bench(runs: list[SceneRun], preset: Preset, outputs: OutputCache) -> dict:
    """Part 2's tables: the M rays/s bench on this report's scenes and, under "renders",
    the homework's render seconds (`render_table`), each through the output cache."""
    return {**ray_bench(runs, preset, outputs), "renders": render_table(preset, outputs)}


def ray_bench(runs: list[SceneRun], preset: Preset, outputs: OutputCache) -> dict:
    """harness.bench.bvh's build and M rays/s table on this report's largest scenes."""
    params = bench_params(preset)
    runs = bench_scenes(runs)
    key = bench_key(runs, preset, outputs)
    cached = outputs.load(key, Path("."))  # a bench entry has no files
    if cached is not None:
        return {**cached, "cache": "hit"}
    build_accel(bvh.displaced_icosphere(2), "sah")  # load the compiled build first
    results = [bvh.bench_scene(r.name, r.scene, mitsuba=True, **params)
               for r in tqdm(runs, desc="BVH bench", leave=False)]
    out = {"columns": list(BENCH_COLUMNS), "rows": bench_rows(results), "scenes": results,
           "params": params,
           "note": f"{params['n_rays']:,} random rays (origins in the bounding box, uniform "
                   f"directions) and 480×360 primary rays per scene; best of "
                   f"{params['repeat']} after a warm-up; wall-clock rates on all threads. "
                   "Brute force runs on fewer rays where it would be slow, and is skipped "
                   "where even 1,000 rays would be. Mitsuba: ray_intersect_preliminary "
                   f"({results[0]['mitsuba']['variant'] if results else ''}, Embree). "
                   f"Scenes: the {BENCH_SCENES} largest with at least {BENCH_MIN_PRIMS:,} "
                   "primitives and the smallest."}
    outputs.store(key, out, [], Path("."))
    return {**out, "cache": "miss"}


# -- the homework's table: render seconds with and without the BVH --------------------------

# the course's large meshes (below course_scenes_dir) and the bundled CBlucy-sized blob
RENDER_SCENES = ("meshedit/cow", "meshedit/maxplanck", "sky/CBbunny")
RENDER_BLOB = SCENES_DIR / "generated" / "cornell_blob.dae"
RENDER_SIZE = (480, 360)  # the homework's -r 480 360
RENDER_COLUMNS = ("scene", "triangles", "BVH build s", "render s with BVH",
                  "render s without BVH", "speed-up")


def render_params(preset: Preset) -> dict:
    """Renders with the BVH timed (median); the brute-force seconds above which a render
    is extrapolated from fewer pixels (the homework's minute at --full)."""
    if preset.name == "full":
        return {"repeat": 5, "brute_limit": 60.0}
    return {"repeat": 3, "brute_limit": 8.0 if preset.name == "quick" else 2.0}


def render_scenes() -> list[tuple[str, Path]]:
    """(name, path) of the table's scenes that are here."""
    root = course_scenes_dir()
    found = [(Path(rel).name, root / f"{rel}.dae") for rel in RENDER_SCENES]
    return [(n, p) for n, p in found if p.is_file()] + [(RENDER_BLOB.stem, RENDER_BLOB)]


def render_rows(results: list[dict]) -> list[list[str]]:
    rows = []
    for res in results:
        measured = res["brute_measured"]
        brute = number(res["brute_s"], ".3g")
        if measured:
            brute = (f"≈ {brute} (extrapolated from {measured['width']}×"
                     f"{measured['height']}: {number(measured['seconds'], '.3g')} s)")
        rows.append([res["scene"], f"{res['triangles']:,}", number(res["build_s"], ".3g"),
                     number(res["bvh_s"], ".3g"), brute, number(res["speedup"], ".3g") + "×"])
    return rows


def render_table(preset: Preset, outputs: OutputCache) -> dict:
    """The homework's Part 2 table (harness.bench.bvh.render_seconds) at RENDER_SIZE, one
    sample per pixel, normal shading, through the output cache."""
    params = render_params(preset)
    loaded = [(name, collada.load(path)) for name, path in render_scenes()]
    key = outputs.key({"item": "bvh-renders", **params, "size": RENDER_SIZE,
                       "scenes": [[n, identity.scene_digest(s)] for n, s in loaded]},
                      code="harness.bench.bvh")
    cached = outputs.load(key, Path("."))
    if cached is not None:
        return {**cached, "cache": "hit"}
    config = Config(spp=1, width=RENDER_SIZE[0], height=RENDER_SIZE[1])
    results = []
    for name, scene in tqdm(loaded, desc="BVH render table", leave=False):
        camera = SceneRun(name, Path(name), scene, view=RENDER_SIZE).camera(config)
        results.append({"scene": name, "triangles": scene.n_triangles,
                        **bvh.render_seconds(scene, camera, config, **params)})
    missing = len(RENDER_SCENES) + 1 - len(results)
    out = {"columns": list(RENDER_COLUMNS), "rows": render_rows(results), "scenes": results,
           "params": params,
           "note": f"Normal shading at {RENDER_SIZE[0]}×{RENDER_SIZE[1]}, one ray per pixel "
                   "centre, on all threads. Render seconds exclude the scene's load, the BVH "
                   "build (its own column) and the kernels' compilation (a warm-up render "
                   f"runs first); with the BVH, the median of {params['repeat']} renders. "
                   "Without it every ray tests every triangle; a brute-force render "
                   f"estimated to take more than {params['brute_limit']:g} s is rendered at "
                   "fewer pixels of the same view and scaled by the pixel count (≈)."
                   + (f" {missing} of the course's scenes ({', '.join(RENDER_SCENES)}) are "
                      "not here ($CS184_SCENES)." if missing else "")}
    outputs.store(key, out, [], Path("."))
    return {**out, "cache": "miss"}
