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
"""

from __future__ import annotations

import math
import threading
import time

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
from renderer.semantics import COURSE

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
def _render_pixels(acc, has_prims, mt, lt, area_idx, cam, width, npix,
                   spp, batch, tol, max_depth, accumulate, roulette, hemisphere, ns_area,
                   eps, seed, normals, course, mistake, out_sum, out_sq, out_ymom, out_count,
                   out_stats,
                   stop):
    """Render pixels 0 … npix−1 (row-major, top row first) into the output arrays.

    out_ymom: each pixel's Σ Y² and Σ Y³ of its samples' luminance, from which the tests
    estimate how skewed a block mean is (harness.compare.block_skewness).

    course: the staff solution's roulette and stopping rule (`_checks` says when it tests).
    stop: renderer.cli.stop_flag(); once it is set every pixel stops at its next sample,
    so a stop signal ends the launch within a sample's time (the result is thrown away).
    mistake: the code of a renderer.mistakes entry switched on (0 = none)."""
    tmin, tmax = cam[-2], cam[-1]
    height = npix // width
    for pix in prange(npix):
        row, col = pix // width, pix % width
        if mistake == FLIPPED:
            row = height - 1 - row
        sr = sg = sb = qr = qg = qb = 0.0
        s1 = s2 = s3 = 0.0
        n = shadow = bounce = bad = 0
        for s in range(spp):
            if _flag_set(stop):
                break
            stream = sample_stream(seed, pix, s)
            if spp == 1 or mistake == NO_JITTER:
                u, v = 0.5, 0.5
            else:
                u, v = draw(stream, 0), draw(stream, 1)
            ox, oy, oz, dx, dy, dz = camera_ray(cam, row, col, u, v)
            if normals:
                r, g, b = normal_color(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz,
                                       tmin, tmax, mistake)
            else:
                r, g, b, ns, nb = path_radiance(
                    acc, has_prims, mt, lt, area_idx, max_depth, accumulate, roulette,
                    hemisphere, ns_area, eps, stream, ox, oy, oz, dx, dy, dz, tmin, tmax,
                    course, mistake)
                shadow += ns
                bounce += nb
            if not (math.isfinite(r) and math.isfinite(g) and math.isfinite(b)):
                bad += 1
                continue
            sr += r
            sg += g
            sb += b
            qr += r * r
            qg += g * g
            qb += b * b
            n += 1
            y = luminance(r, g, b)
            s1 += y
            s2 += y * y
            s3 += y * y * y
            if batch > 0 and _checks(n, batch, course):
                mu = s1 / n
                var = max(0.0, (s2 - s1 * s1 / n) / (n - 1))
                if 1.96 * math.sqrt(var / n) <= tol * mu:
                    break
        stored = n
        if course and batch > 0 and n < spp and n > 1:
            stored = n - 1  # the staff's early stop: the sum of n samples over n − 1
        out_sum[pix, 0], out_sum[pix, 1], out_sum[pix, 2] = sr, sg, sb
        out_sq[pix, 0], out_sq[pix, 1], out_sq[pix, 2] = qr, qg, qb
        out_ymom[pix, 0], out_ymom[pix, 1] = s2, s3
        out_count[pix] = stored
        out_stats[pix, STAT_CAMERA] = n + bad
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
    if shading not in SHADINGS:
        raise ValueError(f"unknown shading {shading!r}; choose one of {SHADINGS}")
    start = time.perf_counter()
    cam_obj = camera or place(scene, config.width, config.height)
    width, height = cam_obj.width, cam_obj.height
    limits.require(limits.render_bytes(width, height)
                   + (limits.scene_bytes(scene.n_triangles) if accel is None else 0),
                   f"rendering {width}×{height} pixels", where="-r")
    acc = accel if accel is not None else build_accel(scene)
    mt = material_table(scene.materials, config.semantics)
    lt = light_table(scene.lights, config.semantics)
    area_idx = np.flatnonzero(lt[:, 0] == LIGHT_AREA).astype(np.int64) if len(lt) else \
        np.zeros(0, np.int64)
    cam = camera_array(cam_obj)
    npix = width * height
    out_sum = np.zeros((npix, 3))
    out_sq = np.zeros((npix, 3))
    out_ymom = np.zeros((npix, 2))
    out_count = np.zeros(npix, np.int64)
    out_stats = np.zeros((npix, 4), np.int64)
    batch = config.adaptive_batch if config.adaptive else 0
    args = (acc, acc.n_prims > 0, mt, lt, area_idx, cam, width)
    mistake = mistakes.code_of(config.mistake)
    depth = config.max_depth + {mistakes.DEPTH_MINUS_ONE: -1,
                                mistakes.DEPTH_PLUS_ONE: 1}.get(mistake, 0)
    params = (config.spp, batch, float(config.adaptive_tol), max(depth, 0),
              config.accumulate, float(config.roulette), config.hemisphere,
              config.light_samples, scene_epsilon(scene), config.seed, shading == "normals",
              config.semantics == COURSE, mistake, out_sum, out_sq, out_ymom, out_count,
              out_stats,
              stop_flag())

    threads_before = numba.get_num_threads()
    if config.threads:
        numba.set_num_threads(min(config.threads, numba.config.NUMBA_NUM_THREADS))
    try:
        with numba.parallel_chunksize(CHUNK), _Progress(out_stats, width, height, progress):
            _render_pixels(*args, npix, *params)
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
    count = out_count.reshape(height, width)
    extra = {} if shading == "normals" else {
        LUMINANCE_MOMENTS: out_ymom.reshape(height, width, 2)}
    if config.adaptive:
        extra["rate"] = count / float(config.spp)
    return RenderResult(out_sum.reshape(height, width, 3), out_sq.reshape(height, width, 3),
                        count, stats, extra)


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
