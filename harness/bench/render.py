"""`python -m harness.bench render`: our path tracer against Mitsuba on the same run.

Default: CBspheres_lambertian at 480×360, `-s 64 -l 4 -m 5`, ours against Mitsuba 3's
`path` integrator (max_depth 6) in its `llvm_ad_rgb` variant on the same scene export
and camera.  Both sides are timed 1 + `--repeat` times in this process, taking turns (one
render each per round, so a change in a shared machine's speed lands on both sides of the
ratio alike): the first render includes the JIT (numba compiling or loading its cache;
Dr.Jit tracing and compiling its kernel), the best of the others (wall and CPU seconds
each) is warm.  Before them, unless `--no-cold`, the cold start of a fresh install: the
CLI in a child process with an empty numba cache (`COLD_FLAGS`, a tiny image, so the
figure is numba compiling every kernel the scene needs, not rendering), timed in wall and
the child's CPU seconds.  The ratios compare like with like, in wall time and in CPU
seconds (the latter barely moves when other processes share the cores).  The CS184 staff
binary's figure for the default scene and flags (42 s on 2 threads, measured on the
project VM's earlier Zen 3 CPU) is printed beside them.
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from harness import jsonio
from harness.bench.timing import least, take_turns
from harness.mitsuba import import_mitsuba
from harness.mitsuba import render as mitsuba_render
from harness.mitsuba.export import load_scene
from harness.plan import reference_scene
from renderer import collada, limits
from renderer.accel import build_accel
from renderer.camera import Camera, place
from renderer.cli import ArgumentParser, run_cli
from renderer.config import Config
from renderer.errors import UserError, printable
from renderer.fsutil import write_text
from renderer.render import render
from renderer.scene import Scene
from scenes.make_scenes import course_scenes_dir

STAFF_SECONDS = 42.0  # the CS184 staff binary, default scene and flags, 2 threads, on Zen 3
DEFAULT_FLAGS = "-s 64 -l 4 -m 5 -r 480 360"
COLD_FLAGS = "-t 2 -s 1 -r 64 48"
COLD_GOAL_S = 60.0


def default_scene() -> Path:
    return course_scenes_dir() / "sky" / "CBspheres_lambertian.dae"


def bench_cold(scene_path: Path, flags: str = COLD_FLAGS) -> dict:
    """The first render after a fresh install: `python -m renderer FLAGS` in a child whose
    NUMBA_CACHE_DIR is an empty folder, so every kernel compiles, as on a new clone.  The
    child's interpreter start and imports are in the figure too, as a user waits for them."""
    with tempfile.TemporaryDirectory(prefix="cold-numba-") as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        cmd = [sys.executable, "-m", "renderer", *flags.split(), "-f",
               str(Path(tmp) / "cold.png"), str(scene_path)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise UserError(f"the cold render failed (exit {done.returncode}): {tail}",
                        where="bench render")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"flags": flags, "cold_install_s": wall, "cold_install_cpu_s": cpu}


def our_side(scene, config: Config, camera: Camera) -> tuple[dict, Callable[[int], None]]:
    """Our renderer's figures and one timed render of round k (the BVH built in it)."""
    out: dict = {}

    def once(k: int) -> None:
        result = render(scene, config, accel=build_accel(scene), camera=camera)
        rays = sum(result.stats[f"{kind}_rays"] for kind in ("camera", "shadow", "bounce"))
        out.update(render_s=result.stats["seconds"], mrays_per_s=result.stats["mrays_per_s"],
                   rays=rays, mean=float(result.mean.mean()))
    return out, once


def mitsuba_side(scene, config: Config, camera: Camera) -> tuple[dict, Callable[[int], None]]:
    """Mitsuba's `path` figures (its scene loaded first) and one timed render of round k,
    seeded k."""
    mi = import_mitsuba()
    start = time.perf_counter()
    mi_scene = load_scene(scene, camera, max_depth=config.max_depth, spp=config.spp)
    out = {"variant": mi.variant(), "load_s": time.perf_counter() - start}

    def once(k: int) -> None:
        image = np.asarray(mitsuba_render(mi_scene, spp=config.spp, seed=k))  # forces eval
        out["mean"] = float(image[..., :3].mean())
    return out, once


def bench_sides(scene, config: Config, repeat: int, mitsuba: bool = True
                ) -> tuple[dict, dict | None]:
    """Ours and (unless not `mitsuba`) Mitsuba's timed in 1 + `repeat` rounds taken in
    turn (harness.bench.timing): round 0 is each side's first render (cold_s,
    cold_cpu_s), the least of the others its warm one (warm_s, warm_cpu_s)."""
    camera = place(scene, config.width, config.height)
    sides = {"ours": our_side(scene, config, camera)}
    if mitsuba:
        sides["mitsuba"] = mitsuba_side(scene, config, camera)
    times = take_turns({k: once for k, (_, once) in sides.items()}, 1 + repeat)
    for k, (out, _) in sides.items():
        (cold, cold_cpu), (warm, warm_cpu) = times[k][0], least(times[k][1:])
        out.update(repeat=repeat, cold_s=cold, cold_cpu_s=cold_cpu, warm_s=warm,
                   warm_cpu_s=warm_cpu)
    return sides["ours"][0], sides["mitsuba"][0] if mitsuba else None


def series_seconds(scene: Scene, camera: Camera, config: Config, spps: Sequence[int],
                   repeat: int) -> dict:
    """Render seconds of `config` at each spp of `spps`, ours and Mitsuba's `path` on the
    same scene and camera, measured alike and in turn (harness.bench.timing): per spp a
    first render of each (numba loading its kernels, Dr.Jit tracing and compiling one
    kernel per spp), then `repeat` rounds, whose median wall time is the point's time.
    The one-off costs are kept apart: our BVH build, Mitsuba's scene load, and each first
    render's excess over the median."""
    import_mitsuba()  # loaded before anything is timed
    t0 = time.perf_counter()
    accel = build_accel(scene)
    ours: dict = {"bvh_build_s": time.perf_counter() - t0, "seconds": [], "first_excess_s": []}
    t0 = time.perf_counter()
    mi_scene = load_scene(reference_scene(scene, config), camera, max_depth=config.max_depth,
                          semantics=config.semantics)
    mits: dict = {"load_s": time.perf_counter() - t0, "seconds": [], "first_excess_s": []}
    for n in spps:
        cfg = config.with_(spp=n)
        times = take_turns({
            "ours": lambda _k, cfg=cfg: render(scene, cfg, accel=accel, camera=camera),
            "mitsuba": lambda _k, n=n: np.asarray(  # np.asarray forces the evaluation
                mitsuba_render(mi_scene, spp=n, seed=config.seed)),
        }, 1 + repeat)
        for side, key in ((ours, "ours"), (mits, "mitsuba")):
            first, *rest = (wall for wall, _ in times[key])
            median = statistics.median(rest)
            side["seconds"].append(median)
            side["first_excess_s"].append(first - median)
    return {"spp": list(spps), "repeat": repeat, "ours": ours, "mitsuba": mits}


def report(config: Config, scene_path: Path, ours: dict, mits: dict | None,
           cold: dict | None = None) -> str:
    lines = [f"render bench: {printable(scene_path.name)} {config}"]
    if cold:
        lines.append(f"  ours     fresh install (empty numba cache, `python -m renderer "
                     f"{cold['flags']}`): {cold['cold_install_s']:.1f} s wall, "
                     f"{cold['cold_install_cpu_s']:.1f} CPU s (goal < {COLD_GOAL_S:.0f} s)")
    lines.append(f"  ours     first render (incl. JIT) {ours['cold_s']:7.2f} s   warm (best "
                 f"of {ours['repeat']}) "
                 f"{ours['warm_s']:7.2f} s   {ours['rays'] / 1e6:.1f} M rays, "
                 f"{ours['mrays_per_s']:.2f} M rays/s")
    if mits:
        lines.append(f"  mitsuba  first render (incl. JIT) {mits['cold_s']:7.2f} s   warm (best "
                     f"of {mits['repeat']}) "
                     f"{mits['warm_s']:7.2f} s   ({mits['variant']}, path max_depth "
                     f"{config.max_depth + 1}; scene load {mits['load_s']:.2f} s)")
        lines.append(f"  ratio ours/mitsuba: warm {ours['warm_s'] / mits['warm_s']:.2f}×, "
                     f"first {ours['cold_s'] / mits['cold_s']:.2f}× (goal: warm ≤ 1×); in CPU "
                     f"seconds (robust to a busy machine) warm "
                     f"{ours['warm_cpu_s'] / mits['warm_cpu_s']:.2f}× "
                     f"({ours['warm_cpu_s']:.1f} vs {mits['warm_cpu_s']:.1f} CPU s)")
        lines.append(f"  mean radiance: ours {ours['mean']:.4f}, mitsuba {mits['mean']:.4f}")
    if scene_path.name == default_scene().name and str(config) == str(Config.parse(DEFAULT_FLAGS)):
        lines.append(f"  CS184 staff binary: {STAFF_SECONDS:.0f} s (measured on the VM's Zen 3 "
                     f"CPU) → ours warm is {STAFF_SECONDS / ours['warm_s']:.1f}× faster")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = ArgumentParser(prog="python -m harness.bench render",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", help="scene (default: CBspheres_lambertian)")
    p.add_argument("--flags", default=DEFAULT_FLAGS, help=f"CS184 flags [{DEFAULT_FLAGS}]")
    p.add_argument("--repeat", type=limits.flag("--repeat"), default=3,
                   help="warm renders per side after the first, best kept [3]")
    p.add_argument("--no-mitsuba", action="store_true", help="time only our renderer")
    p.add_argument("--no-cold", action="store_true",
                   help="skip the fresh-install cold start (an empty numba cache)")
    p.add_argument("--json", help="also write the figures as JSON here")
    args = p.parse_args(argv)
    scene_path = Path(args.scene) if args.scene else default_scene()
    if not scene_path.is_file():
        raise UserError("scene not found (set CS184_SCENES or pass a path)",
                        path=str(scene_path))
    config = Config.parse(args.flags)
    scene = collada.load(scene_path)
    cold = None if args.no_cold else bench_cold(scene_path)
    ours, mits = bench_sides(scene, config, args.repeat, mitsuba=not args.no_mitsuba)
    print(report(config, scene_path, ours, mits, cold))
    if args.json:
        write_text(args.json, jsonio.dumps({"scene": str(scene_path), "config": str(config),
                                            "cold": cold, "ours": ours, "mitsuba": mits,
                                            "staff_s": STAFF_SECONDS}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
