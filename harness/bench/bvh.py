"""`python -m harness.bench bvh [SCENES…]`: BVH build and ray throughput, ours vs Mitsuba.

Per scene, for brute force ("none"), the CS184 homework BVH and the SAH BVH: build time,
binary nodes and depth, primary-ray and random-ray throughput (M rays/s, wall clock, all
numba threads), and primitive tests and nodes visited per random ray.  The same rays go
through Mitsuba's `ray_intersect_preliminary` and `ray_intersect` (Embree inside its CPU
variants) on the scene's Mitsuba export, and the table ends with ours (SAH) / Mitsuba.

Rays: primary rays through the pixel centres of the CS184 camera at 480×360, the image
traced over and over until there are about as many as random rays (172,800 rays alone
take a few hundredths of a second, and the ratio moved by 0.1 or more between runs), and
random rays with origins uniform in the objects' bounding box and directions uniform on
the sphere (seeded).  Each timing is the best of `--repeat` runs after a warm-up run (numba
compiles or loads its cache, Dr.Jit traces its kernel), so both sides are measured warm.
The SAH tree's and Mitsuba's runs alternate, one of each per round, so a change in the
machine's speed while the bench runs (a shared VM's neighbours) lands on both sides of
the ratio alike instead of on one.
Brute force runs on as many random rays as `--brute-budget` primitive tests allow, and
is skipped (with the reason) when that is under 1,000 rays.

Also times the SAH and homework builds of a generated 1M-triangle displaced icosphere
(`--big N` triangles, 0 to skip), and prints the peak resident memory (RSS) of its SAH
build and a trace of `--rays` random rays through it: Linux's VmHWM, restarted from the
resident size just before the build, so it is this process's peak while doing that.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from harness import jsonio
from harness.bench.timing import best_times
from harness.mitsuba import import_mitsuba, mitsuba_variant
from harness.mitsuba.export import load_scene
from renderer import collada, limits
from renderer.accel import build_accel, trace_rays, trace_rays_counted
from renderer.camera import Camera, place
from renderer.cli import ArgumentParser
from renderer.config import Config
from renderer.errors import UserError, printable, shown
from renderer.fsutil import write_text
from renderer.render import render
from renderer.scene import CameraSpec, Scene, make_lights, make_materials, make_scene
from scenes.make_scenes import bundled_scenes, course_scenes_dir

METHODS = ("none", "homework", "sah")
PRIMARY_SIZE = (480, 360)


def displaced_icosphere(frequency: int, seed: int = 0) -> Scene:
    """20·frequency² triangles: an icosahedron's faces split into frequency² triangles
    each, pushed onto a sphere whose radius is displaced by a few random waves.  A
    triangle soup (not welded) with flat normals, fast to make at any size."""
    t = (1 + 5 ** 0.5) / 2
    ico_v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                      [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]])
    ico_f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                      [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                      [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                      [8, 6, 7], [9, 8, 1]])
    n = int(frequency)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = i + j < n  # "upward" lattice triangles (i,j) (i+1,j) (i,j+1)
    down = i + j < n - 1  # "downward" ones (i+1,j) (i+1,j+1) (i,j+1)
    iu, ju, idn, jdn = i[up], j[up], i[down], j[down]
    corners = np.concatenate([
        np.stack([np.stack([iu, ju], -1), np.stack([iu + 1, ju], -1),
                  np.stack([iu, ju + 1], -1)], 1),
        np.stack([np.stack([idn + 1, jdn], -1), np.stack([idn + 1, jdn + 1], -1),
                  np.stack([idn, jdn + 1], -1)], 1),
    ]).astype(np.float64) / n  # (m, 3 corners, 2 weights)
    w1, w2 = corners[..., 0], corners[..., 1]
    a, b, c = (ico_v[ico_f[:, k]] for k in range(3))
    p = ((1 - w1 - w2)[None, ..., None] * a[:, None, None] + w1[None, ..., None] * b[:, None, None]
         + w2[None, ..., None] * c[:, None, None]).reshape(-1, 3, 3)
    u = p / np.linalg.norm(p, axis=-1, keepdims=True)
    rng = np.random.default_rng(seed)
    r = np.ones(u.shape[:2])
    for k in range(6):
        r += 0.12 / (k + 1) * np.sin(u @ (rng.normal(size=3) * (2 + 3 * k))
                                     + rng.uniform(0, 2 * np.pi))
    cam = CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.01, 1e4)
    return make_scene(tri_vertices=u * r[..., None], materials=make_materials([{"kind": 0}]),
                      lights=make_lights([]), camera=cam, source=f"icosphere{n}")


def random_rays(scene: Scene, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Origins uniform in the objects' bounding box, unit directions uniform on the sphere."""
    lo, hi = scene.bbox()
    rng = np.random.default_rng(seed)
    o = lo + (hi - lo) * rng.random((n, 3))
    d = rng.normal(size=(n, 3))
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def primary_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """One ray through each pixel centre, rows top first (renderer.camera's convention)."""
    w, h = camera.width, camera.height
    row, col = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    d = camera.ray_directions(((col + 0.5) / w).ravel(), ((h - 1 - row + 0.5) / h).ravel())
    return np.broadcast_to(camera.position, d.shape).copy(), np.ascontiguousarray(d)


def image_passes(one_image: int, n_rays: int) -> int:
    """How many times the primary-ray image is traced in one timed batch: enough passes
    for about n_rays rays, at least one."""
    return max(1, -(-n_rays // max(one_image, 1)))


def _rates(out: dict, key: str, n: int, seconds: tuple[float, float]) -> None:
    out[f"{key}_mrays"] = n / seconds[0] / 1e6
    out[f"{key}_mrays_per_cpu_s"] = n / seconds[1] / 1e6


def our_traces(scene: Scene, method: str, primary, rays) -> tuple[dict, dict]:
    """Our BVH of `method` built: its figures, and the primary- and random-ray traces to
    time."""
    t0 = time.perf_counter()
    acc = build_accel(scene, method)
    build_s = time.perf_counter() - t0
    (po, pd, tmin, tmax), (ro, rd) = primary, rays
    out = {"method": method, "build_s": build_s, "nodes": acc.n_nodes, "depth": acc.depth,
           "records": acc.n_records, "random_rays": int(len(ro))}
    m = min(len(ro), 200_000)
    _, prim, counts = trace_rays_counted(acc, ro[:m], rd[:m], 0.0, math.inf)
    out["nodes_per_ray"] = float(counts[:, 0].mean())
    out["tests_per_ray"] = float(counts[:, 1].mean())
    out["hit_fraction"] = float((prim >= 0).mean())
    return out, {"primary": (len(po), lambda: trace_rays(acc, po, pd, tmin, tmax)),
                 "random": (len(ro), lambda: trace_rays(acc, ro, rd, 0.0, math.inf))}


def mitsuba_traces(scene: Scene, camera: Camera, primary, rays) -> tuple[dict, dict]:
    """Mitsuba's intersection on the same rays (float32, as its variants trace): its
    figures, and `ray_intersect_preliminary` and `ray_intersect` of both batches to time."""
    import drjit as dr  # deferred with Mitsuba: --no-mitsuba runs without loading it

    if mitsuba_variant() != "llvm_ad_rgb":
        raise UserError(f"Mitsuba runs {mitsuba_variant()} here, not llvm_ad_rgb (see "
                        "harness.mitsuba); its per-ray figures would mean nothing: rerun "
                        "with --no-mitsuba", where="bench bvh")
    mi = import_mitsuba()
    t0 = time.perf_counter()
    mscene = load_scene(scene, camera)
    load_s = time.perf_counter() - t0

    def make(o, d, maxt):
        f = [mi.Float(np.ascontiguousarray(x, np.float32)) for x in (*o.T, *d.T)]
        ray = mi.Ray3f(mi.Point3f(*f[:3]), mi.Vector3f(*f[3:]))
        if math.isfinite(maxt):
            ray.maxt = maxt
        return ray

    def run(ray, full: bool):
        si = mscene.ray_intersect(ray) if full else mscene.ray_intersect_preliminary(ray)
        dr.eval(si.t)
        dr.sync_thread()
        return si

    (po, pd, _, tmax), (ro, rd) = primary, rays
    out = {"variant": mitsuba_variant(), "threads": dr.thread_count(), "load_s": load_s}
    timed = {}
    for name, o, d, maxt in (("primary", po, pd, tmax), ("random", ro, rd, math.inf)):
        ray = make(o, d, maxt)
        for kind, full in (("preliminary", False), ("full", True)):
            timed[f"{name}_{kind}"] = (len(o), lambda ray=ray, full=full: run(ray, full))
        out[f"{name}_hit_fraction"] = float(np.isfinite(np.asarray(run(ray, False).t)).mean())
    return out, timed


def time_rates(sides: list[tuple[dict, dict]], repeat: int) -> None:
    """Time every side's traces in alternating rounds (`best_times`) and write each one's
    M rays/s, wall and per CPU-second, into that side's figures."""
    fns = {(i, k): fn for i, (_, timed) in enumerate(sides) for k, (_, fn) in timed.items()}
    best = best_times(fns, repeat)
    for i, (out, timed) in enumerate(sides):
        for k, (n, _) in timed.items():
            _rates(out, k, n, best[i, k])


def bench_scene(name: str, scene: Scene, *, n_rays: int, brute_budget: float, repeat: int,
                mitsuba: bool, seed: int = 0) -> dict:
    camera = place(scene, *PRIMARY_SIZE)
    po, pd = primary_rays(camera)
    passes = image_passes(len(po), n_rays)
    primary = (np.tile(po, (passes, 1)), np.tile(pd, (passes, 1)), camera.nclip, camera.fclip)
    rays = random_rays(scene, n_rays, seed)
    n_prim = scene.n_triangles + scene.n_spheres
    res = {"scene": name, "triangles": scene.n_triangles, "spheres": scene.n_spheres,
           "primary_rays": int(len(primary[0])), "primary_passes": passes,
           "random_rays": n_rays, "methods": [], "skipped": {}}
    for method in METHODS:
        if method == "none":
            m = int(min(n_rays, brute_budget // max(n_prim, 1)))
            if m < 1000:
                res["skipped"]["none"] = (
                    f"brute force on {n_prim:,} primitives: even 1,000 rays need "
                    f"{1000 * n_prim:.2g} primitive tests (budget {brute_budget:.2g}; "
                    f"all {n_rays:,} rays: {n_rays * n_prim:.2g})")
                continue
            sub = (rays[0][:m], rays[1][:m])
            step = -(-len(po) // m)  # every step-th pixel of one pass: rows spread over it
            sides = [our_traces(scene, method, (po[::step], pd[::step], *primary[2:]), sub)]
            time_rates(sides, 1)
        else:
            sides = [our_traces(scene, method, primary, rays)]
            if method == "sah" and mitsuba:  # the ratio's other side, timed in alternation
                sides.append(mitsuba_traces(scene, camera, primary, rays))
                res["mitsuba"] = sides[1][0]
            time_rates(sides, repeat)
        res["methods"].append(sides[0][0])
    if mitsuba:
        sah = next(r for r in res["methods"] if r["method"] == "sah")
        mit = res["mitsuba"]
        res["ratio_sah_over_mitsuba"] = {
            k: sah[f"{k}_mrays"] / mit[f"{k}_preliminary_mrays"] for k in ("primary", "random")}
        res["ratio_sah_over_mitsuba_per_cpu_s"] = {
            k: sah[f"{k}_mrays_per_cpu_s"] / mit[f"{k}_preliminary_mrays_per_cpu_s"]
            for k in ("primary", "random")}
    return res


PROBE_SHARE = 1 / 64  # of the pixels, for the brute-force render's time estimate


def _fewer_pixels(camera: Camera, config: Config, share: float) -> tuple[Camera, Config]:
    """The same view at about `share` of the pixels (at least 8×6): each pixel centre
    ray is a ray of the full image's distribution, so seconds per pixel carry over."""
    scale = math.sqrt(share)
    w, h = max(8, round(camera.width * scale)), max(6, round(camera.height * scale))
    return dataclasses.replace(camera, width=w, height=h), config.with_(width=w, height=h)


def render_seconds(scene: Scene, camera: Camera, config: Config, *, repeat: int,
                   brute_limit: float) -> dict:
    """The homework's Part 2 figures on one scene: the SAH build's seconds, and the render
    seconds of `config` (normal shading) with the BVH and without it (brute force: one
    leaf holding every primitive).  Render seconds exclude the build and the kernels'
    compilation (a warm-up render runs first); with the BVH they are the median of
    `repeat` renders.  A brute-force render estimated (from PROBE_SHARE of the pixels) to
    take more than `brute_limit` seconds is extrapolated from a render of the same view at
    fewer pixels, sized to take about a quarter of the limit, and marked so."""
    t0 = time.perf_counter()
    acc = build_accel(scene, "sah")
    out = {"build_s": time.perf_counter() - t0, "width": camera.width,
           "height": camera.height, "spp": config.spp}

    def seconds(accel, cam: Camera, cfg: Config) -> float:
        return render(scene, cfg, accel=accel, camera=cam, shading="normals").stats["seconds"]

    seconds(acc, camera, config)  # warm-up: loads the compiled kernel
    runs = [seconds(acc, camera, config) for _ in range(repeat)]
    out.update(bvh_s=statistics.median(runs), bvh_runs=runs)
    brute = build_accel(scene, "none")
    pixels = camera.width * camera.height
    probe_cam, probe_cfg = _fewer_pixels(camera, config, PROBE_SHARE)
    guess = seconds(brute, probe_cam, probe_cfg) * pixels / (probe_cam.width * probe_cam.height)
    if guess <= brute_limit:
        out.update(brute_s=seconds(brute, camera, config), brute_measured=None)
    else:
        cam, cfg = _fewer_pixels(camera, config, 0.25 * brute_limit / guess)
        measured = seconds(brute, cam, cfg)
        out.update(brute_s=measured * pixels / (cam.width * cam.height),
                   brute_measured={"width": cam.width, "height": cam.height,
                                   "seconds": measured})
    out["speedup"] = out["brute_s"] / out["bvh_s"]
    return out


def _proc_status_kib(key: str) -> int | None:
    """A "kB" line of /proc/self/status (VmRSS: resident now; VmHWM: its peak), or None
    where there is no /proc (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Start VmHWM again from the resident size now (Linux ≥ 4.0: writing 5 to
    clear_refs), so the peak measured next is that of what runs next."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def bench_big_build(n_triangles: int, n_rays: int) -> dict:
    """SAH and homework build times for a generated displaced icosphere, and the peak
    resident memory of building its SAH BVH and tracing n_rays random rays through it."""
    freq = max(1, round(math.sqrt(n_triangles / 20)))
    t0 = time.perf_counter()
    scene = displaced_icosphere(freq, seed=1)
    out = {"triangles": scene.n_triangles, "generate_s": time.perf_counter() - t0}
    rays = random_rays(scene, n_rays, seed=1)
    held = _proc_status_kib("VmRSS") if _reset_peak_rss() else None
    for method in ("sah", "homework"):
        t0 = time.perf_counter()
        acc = build_accel(scene, method)
        out[f"{method}_build_s"] = time.perf_counter() - t0
        out[f"{method}_depth"] = acc.depth
        if method == "sah":
            wall = best_times({"": lambda acc=acc: trace_rays(acc, *rays, 0.0, math.inf)},
                              1)[""][0]
            out["random_mrays"] = n_rays / wall / 1e6
            peak = _proc_status_kib("VmHWM") if held is not None else None
            if peak is not None:
                out["held_mib"], out["peak_rss_mib"] = held / 1024, peak / 1024
        del acc
    return out


def resolve_scene(name: str) -> tuple[str, Path]:
    """A path, a bundled scene's name, or a CS184 course scene's stem."""
    p = Path(name)
    if p.suffix == ".dae" and p.is_file():
        return p.stem, p
    for path in bundled_scenes():
        if path.stem == name:
            return name, path
    root = course_scenes_dir()
    hits = sorted(root.glob(f"*/{name}.dae"))
    if hits:
        return name, hits[0]
    raise UserError(f"no scene '{shown(name)}': not a .dae file, a bundled scene or a course scene "
                    f"under {root}", where="bench bvh")


def default_scenes() -> list[str]:
    """The issue's three meshes: the course's CBbunny and maxplanck where the course scenes
    are there, and the bundled cornell_blob."""
    root = course_scenes_dir()
    course = [name for name, folder in (("CBbunny", "sky"), ("maxplanck", "meshedit"))
              if (root / folder / f"{name}.dae").is_file()]
    return course + ["cornell_blob"]


def _f(x: float, digits: int = 2) -> str:
    """Fixed point, or 3 significant digits for small rates (brute force)."""
    return f"{x:.{digits}f}" if x >= 0.1 else f"{x:.3g}"


def format_report(results: dict) -> str:
    lines = [f"BVH bench: {results['threads']} numba threads, best of {results['repeat']}; "
             "M rays/s wall-clock, and random rays per CPU-second (all threads; x threads "
             "= the figure on an unshared machine)"]
    for res in results["scenes"]:
        lines += ["", f"{printable(res['scene'])}: {res['triangles']:,} triangles, "
                      f"{res['spheres']} spheres; {res['primary_rays']:,} primary rays (480x360 "
                      f"traced {res['primary_passes']} times), "
                      f"{res['random_rays']:,} random rays",
                  f"  {'method':<22}{'build s':>9}{'nodes':>10}{'depth':>7}{'primary':>10}"
                  f"{'random':>10}{'rnd/cpu-s':>11}{'tests/ray':>11}{'nodes/ray':>11}"]
        for r in res["methods"]:
            note = f" ({r['random_rays']:,} rays)" if r["method"] == "none" else ""
            lines.append(f"  {r['method'] + note:<22}{_f(r['build_s'], 3):>9}{r['nodes']:>10,}"
                         f"{r['depth']:>7}{_f(r['primary_mrays']):>10}"
                         f"{_f(r['random_mrays']):>10}{_f(r['random_mrays_per_cpu_s']):>11}"
                         f"{_f(r['tests_per_ray'], 1):>11}"
                         f"{_f(r['nodes_per_ray'], 1):>11}")
        for method, why in res["skipped"].items():
            lines.append(f"  {method:<22}skipped: {why}")
        if "mitsuba" in res:
            m = res["mitsuba"]
            for kind in ("preliminary", "full"):
                label = f"mitsuba {kind}"
                lines.append(f"  {label:<22}{'':>9}{'':>10}{'':>7}"
                             f"{_f(m[f'primary_{kind}_mrays']):>10}"
                             f"{_f(m[f'random_{kind}_mrays']):>10}"
                             f"{_f(m[f'random_{kind}_mrays_per_cpu_s']):>11}")
            ratio = res["ratio_sah_over_mitsuba"]
            per_cpu = res["ratio_sah_over_mitsuba_per_cpu_s"]["random"]
            lines.append(f"  {'sah / mitsuba prelim.':<22}{'':>9}{'':>10}{'':>7}"
                         f"{_f(ratio['primary']):>10}{_f(ratio['random']):>10}"
                         f"{_f(per_cpu):>11}   ({m['variant']}, {m['threads']} threads)")
            sah = next(r for r in res["methods"] if r["method"] == "sah")
            lines.append(f"  hit fraction of the random rays: ours {sah['hit_fraction']:.4f}, "
                         f"mitsuba {m['random_hit_fraction']:.4f} (its export adds the "
                         "area-light quads)")
    if results.get("big_build"):
        b = results["big_build"]
        lines += ["", f"build of a {b['triangles']:,}-triangle displaced icosphere: "
                      f"SAH {b['sah_build_s']:.2f} s (depth {b['sah_depth']}), homework "
                      f"{b['homework_build_s']:.2f} s (depth {b['homework_depth']}); "
                      f"random rays through the SAH tree {_f(b['random_mrays'])} M rays/s"]
        if "peak_rss_mib" in b:
            lines.append(f"peak RSS of the SAH build and the trace: {b['peak_rss_mib']:.0f} MiB "
                         f"({b['held_mib']:.0f} MiB of it held before: the interpreter, the "
                         "libraries, the mesh and its rays)")
        else:
            lines.append("peak RSS: not measured (needs Linux's /proc/self/clear_refs)")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = ArgumentParser(prog="python -m harness.bench bvh",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("scenes", nargs="*", help="scene files or names (default: CBbunny and "
                   "maxplanck if the course scenes are there, and the bundled cornell_blob)")
    p.add_argument("--rays", type=limits.flag("--rays"), default=2_000_000,
                   help="random rays [2,000,000]")
    p.add_argument("--repeat", type=limits.flag("--repeat"), default=3,
                   help="timed runs, best kept [3]")
    p.add_argument("--brute-budget", type=limits.flag("--brute-budget"), default=3e8,
                   help="primitive tests allowed for brute force [3e8]")
    p.add_argument("--big", type=limits.flag("--big"), default=1_000_000,
                   help="triangles of the generated build-time scene, 0 to skip [1,000,000]")
    p.add_argument("--no-mitsuba", action="store_true", help="time only our BVH")
    p.add_argument("--json", help="also write the figures as JSON here")
    args = p.parse_args(argv)
    limits.require(2 * limits.ray_bytes(args.rays) + limits.scene_bytes(args.big),
                   f"{args.rays:,} random and as many primary rays and a {args.big:,}-triangle "
                   "build", where="command line")
    build_accel(displaced_icosphere(2), "sah")  # compile (or load) the build before timing
    results = {"threads": numba.get_num_threads(), "repeat": args.repeat, "scenes": []}
    for name in args.scenes or default_scenes():
        label, path = resolve_scene(name)
        scene = collada.load(path)
        results["scenes"].append(bench_scene(label, scene, n_rays=args.rays,
                                             brute_budget=args.brute_budget,
                                             repeat=args.repeat, mitsuba=not args.no_mitsuba))
        print(format_report({**results, "scenes": results["scenes"][-1:]}), flush=True)
    if args.big:
        results["big_build"] = bench_big_build(args.big, args.rays)
        print(format_report({**results, "scenes": []}).split("\n", 1)[1].strip(), flush=True)
    if args.json:
        write_text(args.json, jsonio.dumps(results, indent=2) + "\n")
    return 0
