"""The render driver: pixels in parallel, per-pixel moments out (RenderResult).

`render(scene, config)` places the camera as the CS184 binary does, builds the BVH, and
runs one numba kernel over the pixels (`prange`, dynamically scheduled in small chunks so
that expensive pixels do not stall a thread).  Each pixel takes `spp` camera rays at
uniformly random positions in the pixel; with one ray it goes through the pixel centre, as
the staff solution's `raytrace_pixel` does (libs/x64_linux/libpt31.so 0x121c7: ns_aa ≤ 1
uses the offset (0.5, 0.5), else `gridSampler->get_sample()`).  With adaptive sampling
(Part 5) the rays come in batches of `adaptive_batch`, and after every full batch the pixel
stops if 1.96·σ/√n ≤ tol·μ on luminance, or at spp.  (The staff solution tests after
samples batch+1, 2·batch+1, … and then stores n−1 as the count and divides the sum of n
samples by n−1: pixels that stop early come out brighter by n/(n−1), 3% at the first test
with its default batch of 32.)

A sample that comes out NaN or infinite is dropped (not counted in the pixel) and
counted in stats["nan_count"], so it can never reach the image.

`render_joint(scene, configs)` renders configs that differ only in semantics and adaptive
sampling from one set of paths, each result bit for bit its config's render alone: what
lets the grader calibrate against both truths for about the price of one.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from renderer import limits, mistakes
from renderer.accel import Accel, build_accel
from renderer.bsdf import material_table
from renderer.camera import Camera, place
from renderer.cli import stop_flag, stop_requested
from renderer.config import Config
from renderer.integrator import draw, normal_color, path_radiance, sample_stream
from renderer.lights import light_table
from renderer.mistakes import FLIPPED, NO_JITTER
from renderer.raygen import camera_array, camera_ray
from renderer.result import LUMINANCE_MOMENTS, RenderResult
from renderer.sampling import luminance
from renderer.scene import LIGHT_AREA, Scene
from renderer.semantics import COURSE, PHYSICAL

EPS_REL = 1e-6  # ray-offset ε as a fraction of the scene's size (bounce and shadow rays)
CHUNK = 16  # pixels per dynamically scheduled work item (one launch covers the image)
STAT_CAMERA, STAT_SHADOW, STAT_BOUNCE, STAT_NAN = 0, 1, 2, 3
SHADINGS = ("radiance", "normals")


@intrinsic
def _flag_set(typingctx, flag):
    """flag[0] (a uint8 array), read from memory at every call: an atomic load, which LLVM
    may not hoist out of a loop.  A plain `flag[0]` it hoists — nothing in the kernel
    writes the flag — and a stop would wait for the pixels in flight to finish."""
    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.load_atomic(array.data, "monotonic", 1)
    return types.uint8(flag), codegen


@njit(cache=True, parallel=True, nogil=True)
def _render_pixels(acc, has_prims, mt, lt, mt1, lt1, area_idx, cam, width, npix,
                   spp, members, tols, max_depth, accumulate, roulette, hemisphere, ns_area,
                   eps, seed, normals, staff, mistake, out_sum, out_sq, out_ymom, out_count,
                   out_stats, stop):
    """Render pixels 0 … npix−1 (row-major, top row first) of every member config into
    out_*[member] (see `render_joint`).

    members: a row per config, (estimator, batch, course): which of path_radiance's two
    estimators it takes (0: tables mt, lt; 1: mt1, lt1), its adaptive batch (0: fixed
    spp) with tolerance tols[row], and whether it follows the staff's stopping rule
    (`_checks`, and a stop keeping n samples' sum over n − 1).  staff: the estimators
    that run the staff's roulette (bit e for estimator e).  A pixel's samples go on while
    a member takes them; a member's sums are exactly those of its config rendered alone.

    out_ymom: each pixel's Σ Y² and Σ Y³ of its samples' luminance, from which the tests
    estimate how skewed a block mean is (harness.compare.block_skewness).
    stop: renderer.cli.stop_flag(); once it is set every pixel stops at its next sample,
    so a stop signal ends the launch within a sample's time (the result is thrown away).
    mistake: the code of a renderer.mistakes entry switched on (0 = none)."""
    tmin, tmax = cam[-2], cam[-1]
    height = npix // width
    nm = members.shape[0]
    for pix in prange(npix):
        row, col = pix // width, pix % width
        if mistake == FLIPPED:
            row = height - 1 - row
        sums = np.zeros((nm, 9))  # per member: Σ of r, g, b, r², g², b², Y, Y², Y³
        n = np.zeros(nm, np.int64)
        sampling = np.ones(nm, np.bool_)
        traced = shadow = bounce = bad = 0
        for s in range(spp):
            if _flag_set(stop):
                break
            # an int64 from the start: the literal 0 would have type inference compile
            # path_radiance (and all it calls) once more for that literal's type
            alive = np.int64(0)
            for k in range(nm):
                if sampling[k]:
                    alive |= 1 << members[k, 0]
            if alive == 0:
                break
            stream = sample_stream(seed, pix, s)
            if spp == 1 or mistake == NO_JITTER:
                u, v = 0.5, 0.5
            else:
                u, v = draw(stream, 0), draw(stream, 1)
            ox, oy, oz, dx, dy, dz = camera_ray(cam, row, col, u, v)
            if normals:
                r0, g0, b0 = normal_color(acc, has_prims, lt, area_idx, ox, oy, oz,
                                          dx, dy, dz, tmin, tmax, mistake)
                r1, g1, b1 = r0, g0, b0
            else:
                r0, g0, b0, r1, g1, b1, ns, nb = path_radiance(
                    acc, has_prims, mt, lt, mt1, lt1, alive, staff, area_idx, max_depth,
                    accumulate, roulette, hemisphere, ns_area, eps, stream,
                    ox, oy, oz, dx, dy, dz, tmin, tmax, mistake)
                shadow += ns
                bounce += nb
            traced += 1
            ok0 = math.isfinite(r0) and math.isfinite(g0) and math.isfinite(b0)
            ok1 = math.isfinite(r1) and math.isfinite(g1) and math.isfinite(b1)
            if (alive & 1 and not ok0) or (alive & 2 and not ok1):
                bad += 1
            for k in range(nm):
                if not sampling[k]:
                    continue
                if members[k, 0] == 0:
                    r, g, b, ok = r0, g0, b0, ok0
                else:
                    r, g, b, ok = r1, g1, b1, ok1
                if not ok:
                    continue
                y = luminance(r, g, b)
                sums[k, 0] += r
                sums[k, 1] += g
                sums[k, 2] += b
                sums[k, 3] += r * r
                sums[k, 4] += g * g
                sums[k, 5] += b * b
                sums[k, 6] += y
                sums[k, 7] += y * y
                sums[k, 8] += y * y * y
                n[k] += 1
                batch, nk = members[k, 1], n[k]
                if batch > 0 and _checks(nk, batch, members[k, 2] != 0):
                    mu = sums[k, 6] / nk
                    var = max(0.0, (sums[k, 7] - sums[k, 6] * sums[k, 6] / nk) / (nk - 1))
                    if 1.96 * math.sqrt(var / nk) <= tols[k] * mu:
                        sampling[k] = False
        for k in range(nm):
            stored = n[k]
            if members[k, 2] != 0 and members[k, 1] > 0 and 1 < n[k] < spp:
                stored = n[k] - 1  # the staff's early stop: the sum of n samples over n − 1
            for c in range(3):
                out_sum[k, pix, c] = sums[k, c]
                out_sq[k, pix, c] = sums[k, 3 + c]
            out_ymom[k, pix, 0], out_ymom[k, pix, 1] = sums[k, 7], sums[k, 8]
            out_count[k, pix] = stored
        out_stats[pix, STAT_CAMERA] = traced
        out_stats[pix, STAT_SHADOW] = shadow
        out_stats[pix, STAT_BOUNCE] = bounce
        out_stats[pix, STAT_NAN] = bad


@njit(cache=True, inline="always")
def _checks(n: int, batch: int, course: bool) -> bool:
    """Whether the stopping rule is tested after the n-th sample: after every full batch;
    in the staff's raytrace_pixel one sample later (i % batch == 0 for i = n − 1 ≥ 1, so
    after 33, 65, … at batch 32), which on a stop then keeps n samples' sum over n − 1."""
    if course:
        return (n - 1) % batch == 0 and n > 1
    return n % batch == 0 and n > 1


def scene_epsilon(scene: Scene) -> float:
    """The ray-offset ε: EPS_REL times the larger of the scene's diagonal and its
    largest coordinate (float64 rounding of hit points grows with both)."""
    lo, hi = scene.bbox()
    size = 0.0
    if np.all(np.isfinite(lo)):
        size = max(float(np.linalg.norm(hi - lo)), float(np.abs(np.concatenate([lo, hi])).max()))
    if len(scene.lights):
        size = max(size, float(np.abs(scene.lights.position).max()))
    return EPS_REL * (size if size > 0 else 1.0)


def render(scene: Scene, config: Config, *, accel: Accel | None = None,
           camera: Camera | None = None, shading: str = "radiance",
           progress: bool = False) -> RenderResult:
    """Render `scene` with `config`.

    accel: a prebuilt BVH of this scene (default: the SAH build).  camera: default
    `renderer.camera.place(scene, width, height)`, the binary's placement.  shading:
    "radiance" (light transport) or "normals" (the Part 1 debug image).  progress: a tqdm
    bar over image rows on stderr, shown once a render has run for a second."""
    return render_joint(scene, [config], accel=accel, camera=camera, shading=shading,
                        progress=progress)[0]


def pass_key(config: Config) -> Config:
    """What configs rendered together in one pass (`render_joint`) have in common: all
    but the semantics and the adaptive stopping rule."""
    return config.with_(semantics=PHYSICAL, adaptive_batch=0, adaptive_tol=Config.adaptive_tol)


def render_joint(scene: Scene, configs: Sequence[Config], *, accel: Accel | None = None,
                 camera: Camera | None = None, shading: str = "radiance",
                 progress: bool = False) -> list[RenderResult]:
    """Render `scene` with each of `configs`, which differ at most in semantics and
    adaptive sampling (`pass_key`), from one set of paths: each result is bit for bit
    what `render` makes of its config alone, for little more than the cost of one render.

    Why it holds: the two semantics weight a path's samples differently but choose every
    direction from the same random numbers (renderer.integrator.path_radiance follows
    both), and an adaptive render of a pixel is the fixed-spp one cut short, since sample
    s draws from the counter (seed, pixel, s, ·) whatever the stopping rule.  The grader
    calibrates a submission against both truths, and an adaptive one with the fixed-spp
    replicates its stopping bias is measured from, from one pass (harness.grade.calibrate).
    Options as for `render`."""
    if shading not in SHADINGS:
        raise ValueError(f"unknown shading {shading!r}; choose one of {SHADINGS}")
    if not configs:
        return []
    config = configs[0]
    if any(pass_key(c) != pass_key(config) for c in configs):
        raise ValueError("configs rendered in one pass may differ only in semantics and "
                         f"adaptive sampling: {', '.join(map(str, configs))}")
    start = time.perf_counter()
    cam_obj = camera or place(scene, config.width, config.height)
    width, height = cam_obj.width, cam_obj.height
    limits.require(len(configs) * limits.render_bytes(width, height)
                   + (limits.scene_bytes(scene.n_triangles) if accel is None else 0),
                   f"rendering {width}×{height} pixels", where="-r")
    acc = accel if accel is not None else build_accel(scene)
    semantics = list(dict.fromkeys(c.semantics for c in configs))  # estimator 0, 1
    mts = [material_table(scene.materials, sem) for sem in semantics]
    lts = [light_table(scene.lights, sem) for sem in semantics]
    lt = lts[0]
    area_idx = np.flatnonzero(lt[:, 0] == LIGHT_AREA).astype(np.int64) if len(lt) else \
        np.zeros(0, np.int64)
    members = np.array([(semantics.index(c.semantics), c.adaptive_batch if c.adaptive else 0,
                         c.semantics == COURSE) for c in configs], np.int64)
    tols = np.array([float(c.adaptive_tol) for c in configs])
    staff = sum(1 << e for e, sem in enumerate(semantics) if sem == COURSE)
    npix, nm = width * height, len(configs)
    out_sum = np.zeros((nm, npix, 3))
    out_sq = np.zeros((nm, npix, 3))
    out_ymom = np.zeros((nm, npix, 2))
    out_count = np.zeros((nm, npix), np.int64)
    out_stats = np.zeros((npix, 4), np.int64)
    mistake = mistakes.code_of(config.mistake)
    depth = config.max_depth + {mistakes.DEPTH_MINUS_ONE: -1,
                                mistakes.DEPTH_PLUS_ONE: 1}.get(mistake, 0)
    args = (acc, acc.n_prims > 0, mts[0], lt, mts[-1], lts[-1], area_idx, camera_array(cam_obj),
            width, npix, config.spp, members, tols, max(depth, 0), config.accumulate,
            float(config.roulette), config.hemisphere, config.light_samples,
            scene_epsilon(scene), config.seed, shading == "normals", staff, mistake,
            out_sum, out_sq, out_ymom, out_count, out_stats, stop_flag())

    threads_before = numba.get_num_threads()
    if config.threads:
        numba.set_num_threads(min(config.threads, numba.config.NUMBA_NUM_THREADS))
    try:
        with numba.parallel_chunksize(CHUNK), _Progress(out_stats, width, height, progress):
            _render_pixels(*args)
    finally:
        numba.set_num_threads(threads_before)
    if stop_flag()[0]:  # the signal's handler raises first; never return a partial image
        raise (stop_requested() or KeyboardInterrupt)()
    seconds = time.perf_counter() - start

    totals = out_stats.sum(axis=0)
    rays = int(totals[STAT_CAMERA] + totals[STAT_SHADOW] + totals[STAT_BOUNCE])
    stats = {
        "seconds": seconds,
        "camera_rays": int(totals[STAT_CAMERA]),
        "shadow_rays": int(totals[STAT_SHADOW]),
        "bounce_rays": int(totals[STAT_BOUNCE]),
        "mrays_per_s": rays / seconds / 1e6 if seconds > 0 else 0.0,
        "nan_count": int(totals[STAT_NAN]),
        "threads": numba.get_num_threads() if not config.threads else
        min(config.threads, numba.config.NUMBA_NUM_THREADS),
    }
    if nm > 1:
        stats["joint"] = nm  # the pass's figures, shared by its configs
    results = []
    for k, cfg in enumerate(configs):
        count = out_count[k].reshape(height, width)
        extra = {} if shading == "normals" else {
            LUMINANCE_MOMENTS: out_ymom[k].reshape(height, width, 2)}
        if cfg.adaptive:
            extra["rate"] = count / float(cfg.spp)
        results.append(RenderResult(out_sum[k].reshape(height, width, 3),
                                    out_sq[k].reshape(height, width, 3), count, dict(stats),
                                    extra))
    return results


class _Progress:
    """A tqdm bar of image rows done, for renders that run longer than a second.

    The kernel runs as one parallel launch (one barrier, so a descheduled thread costs
    nothing until the very end) with the GIL released; this thread polls how many pixels
    have written their camera-ray count."""

    def __init__(self, out_stats: np.ndarray, width: int, height: int, enabled: bool):
        self.stats, self.width, self.height, self.enabled = out_stats, width, height, enabled
        self.stop = threading.Event()

    def __enter__(self):
        if self.enabled:
            self.thread = threading.Thread(target=self._run, daemon=True)
            self.thread.start()
        return self

    def _run(self) -> None:
        from tqdm import tqdm

        with tqdm(total=self.height, unit="row", delay=1.0, leave=False, desc="render") as bar:
            while not self.stop.wait(0.25):
                bar.update(self._rows() - bar.n)
            bar.update(self._rows() - bar.n)

    def _rows(self) -> int:
        return int(np.count_nonzero(self.stats[:, STAT_CAMERA])) // self.width

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.stop.set()
            self.thread.join()
