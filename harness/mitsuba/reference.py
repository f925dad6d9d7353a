"""Mitsuba references with per-pixel moments, cached on disk as EXR.

`reference(scene, camera, config)` is the expected image of `config` on `scene` with its
noise: the `path` integrator wrapped in cs184_moment (harness.mitsuba.plugins.moment;
Mitsuba's own `moment` squares XYZ, not RGB), `max_depth = m + 1`, for bounce-m-only configs
the difference of depths m + 1 and m on one random stream, in one pass (harness.plan.
mitsuba_meaning; cs184_moment's `minus_depth`), and for hemisphere sampling the scene with
only the lights a ray can hit (`Scene.hittable_lights_only`).

Each reference is one Mitsuba render, cached on its own, keyed by a sha256 of the exported
scene (scene.xml + PLY bytes + export.json: camera, resolution and depth are in there),
spp, seed, chunking, Mitsuba's version and variant.  Light samples, roulette and adaptive
sampling change only *our* estimator, not the expectation, so configs that differ only in
those share one reference.  The key and the exported folder need no live mi.Scene, so a
task for another process can be built from them alone (`reference_tasks`).

The grader needs both truths' expected images of one config.  Where the two exports differ
only in their integrator (harness.mitsuba.export.joint_gap), `joint=True` renders them in one
pass: cs184_course with `physical`, whose paths give the course estimate and, with physics'
weights, the physical one.  Its two parts are cached as two entries under keys derived from
the pass's; `path` costs 2.2× this pass per sample (MIS traces a second ray per vertex), and
the gates check the physical part against `path` (tests/test_gates.py).

The moments are each RGB channel's second and the luminance's second and third (the
reference's share of a block's skewness, harness.compare.block_skewness); a bounce-only
pass's are those of its per-sample difference.

Large spp are rendered in chunks of at most CHUNK_LANES samples (bounded memory, progress);
chunk c uses its own seed, and the moments combine as spp-weighted means, exact because
every chunk gives every pixel the same number of samples.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import OpenEXR

from harness import caches
from harness.executor import Planner, Task, worker_threads
from harness.mitsuba import import_mitsuba, mitsuba_variant, mitsuba_version, render
from harness.mitsuba.export import EXPORT_FORMAT, Export, build_export, joint_gap, load_export
from harness.plan import mitsuba_meaning, reference_scene
from renderer import fsutil
from renderer.camera import Camera
from renderer.config import Config
from renderer.result import LUMINANCE_MOMENTS, RenderResult
from renderer.scene import Scene
from renderer.semantics import COURSE, PHYSICAL

CACHE_FORMAT = 2  # 2: the luminance's second and third moments (Y2, Y3)
CHUNK_LANES = 1 << 21  # samples per mi.render call: memory stays near 1 GiB
CHANNELS = ("R", "G", "B", "m2.R", "m2.G", "m2.B", "Y2", "Y3")
PER_PART = len(CHANNELS)  # a film's channels per truth: mean, then the AOVs of its moments
PARTS = (COURSE, PHYSICAL)  # a joint pass's parts, in the order of its film's channels

Progress = Callable[[int, int], None]  # (samples per pixel done, total)


def _seed32(*parts) -> int:
    digest = hashlib.sha256(json.dumps(parts).encode()).digest()
    return int.from_bytes(digest[:4], "little")


def chunk_plan(spp: int, width: int, height: int) -> list[int]:
    """Samples per pixel of each mi.render call."""
    per = max(1, min(int(spp), CHUNK_LANES // max(1, width * height)))
    full, rest = divmod(int(spp), per)
    return [per] * full + ([rest] if rest else [])


def cache_key(export: Export, spp: int, seed: int, width: int, height: int) -> str:
    """sha256 naming one cached reference render; computable without Mitsuba running."""
    payload = {"cache_format": CACHE_FORMAT, "export_format": EXPORT_FORMAT,
               "scene": export.digest(), "spp": int(spp), "seed": int(seed),
               "chunks": chunk_plan(spp, width, height), "mitsuba": mitsuba_version(),
               "variant": mitsuba_variant()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def reference_export(scene: Scene, camera: Camera, config: Config, *, joint: bool = False
                     ) -> tuple[Export, int, str]:
    """(export, seed, cache key) of the one Mitsuba render behind `config`'s reference,
    under the config's seed: a bounce-only one renders both depths in one pass
    (cs184_moment's `minus_depth`).  joint: where joint_gap allows, the one pass that
    renders both truths of the config (its key is the pass's; `entry_key` names the part
    `config` reads)."""
    seed = int(config.seed)
    if joint and joint_gap(scene) is None:
        ex = build_export(scene, camera, max_depth=config.max_depth, integrator="moment",
                          spp=config.spp, seed=seed, semantics=COURSE,
                          accumulate=config.accumulate, hemisphere=config.hemisphere,
                          physical_too=True)
    else:
        meaning = mitsuba_meaning(config)
        ex = build_export(reference_scene(scene, config), camera,
                          max_depth=meaning.depths[0] - 1, integrator="moment",
                          spp=config.spp, seed=seed, semantics=config.semantics,
                          accumulate=config.accumulate, hemisphere=config.hemisphere,
                          minus_depth=meaning.depths[1] - 1 if meaning.is_difference else None)
    return ex, seed, cache_key(ex, config.spp, seed, camera.width, camera.height)


def _parts(export: Export) -> tuple[str, ...] | None:
    """The truths a joint pass renders, or None for a render of one."""
    return PARTS if export.meta["integrator"].get("physical_too") else None


def entry_key(export: Export, key: str, semantics: str) -> str:
    """The cache entry holding what `semantics` reads of the render (export, key): the
    render's own, or the part of a joint pass."""
    if _parts(export) is None:
        return key
    return hashlib.sha256(f"{key}:{semantics}".encode()).hexdigest()


def _checksum(arrays: dict[str, np.ndarray], meta: str) -> str:
    h = hashlib.sha256(meta.encode())
    for name in CHANNELS:
        h.update(np.ascontiguousarray(arrays[name], dtype="<f4").tobytes())
    return h.hexdigest()


def write_entry(path: Path, m1: np.ndarray, m2: np.ndarray, ym: np.ndarray, meta: dict
                ) -> None:
    """EXR with channels R,G,B (mean), m2.R/G/B (mean of squares) and Y2, Y3 (means of
    the luminance squared and cubed, ym (H,W,2)); the header holds the metadata and a
    sha256 of pixels + metadata."""
    planes = [*np.moveaxis(m1, -1, 0), *np.moveaxis(m2, -1, 0), *np.moveaxis(ym, -1, 0)]
    arrays = {name: np.ascontiguousarray(a, dtype=np.float32)
              for name, a in zip(CHANNELS, planes, strict=True)}
    meta_text = json.dumps(meta, sort_keys=True)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "cs184_meta": meta_text, "cs184_checksum": _checksum(arrays, meta_text)}
    with fsutil.atomic_path(path) as tmp, OpenEXR.File(header, arrays) as f:
        f.write(str(tmp))


def read_entry(path: Path, key: str
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict] | None:
    """(m1, m2, ym, meta) of a cache entry (see `write_entry`), or None when it is
    missing, unreadable, for another key, or fails its checksum."""
    if not path.is_file():
        return None
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:  # header dies with f
            meta_text, stored = str(f.header()["cs184_meta"]), str(f.header()["cs184_checksum"])
            arrays = {name: np.array(f.channels()[name].pixels, dtype=np.float32)
                      for name in CHANNELS}
        ok = stored == _checksum(arrays, meta_text)
        meta = json.loads(meta_text)
    except Exception:  # any damage (truncation, bad zip stream, missing attribute) is a miss
        return None
    if not ok or meta.get("key") != key:
        return None
    m1, m2, ym = (np.stack([arrays[c] for c in group], axis=-1)
                  for group in (CHANNELS[:3], CHANNELS[3:6], CHANNELS[6:]))
    return m1, m2, ym, meta


def render_moments(folder: Path, spp: int, seed: int, width: int, height: int,
                   progress: Progress | None = None, parts: int = 1
                   ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Render an exported scene with moments in chunks; returns float64 (m1, m2, ym) per
    part (a joint pass has two: its film's channels are CHANNELS of each part in turn)."""
    mi_scene = load_export(folder)
    s = np.zeros((height, width, parts, PER_PART))
    done = 0
    for c, n in enumerate(chunk_plan(spp, width, height)):
        image = np.asarray(render(mi_scene, spp=n, seed=_seed32("chunk", seed, c)),
                           dtype=np.float64)
        s += n * image[..., :PER_PART * parts].reshape(height, width, parts, PER_PART)
        done += n
        if progress:
            progress(done, spp)
    s /= spp
    return [(s[:, :, i, :3], s[:, :, i, 3:6], s[:, :, i, 6:]) for i in range(parts)]


def _entry(export: Export, seed: int, key: str, config: Config, cache_dir: Path,
           refresh: bool, progress: Progress | None) -> tuple[RenderResult, bool]:
    own = entry_key(export, key, config.semantics)
    path = cache_dir / f"{own}.exr"
    entry = None if refresh else read_entry(path, own)
    hit = entry is not None
    if entry is None:
        if path.exists() and not refresh:
            print(f"harness.mitsuba.reference: cache entry {path.name} is damaged; re-rendering",
                  file=sys.stderr)
        folder = caches.export_dir(cache_dir, export.digest())
        if refresh or not (folder / "export.json").is_file():
            export.write(folder)
        parts = _parts(export)
        t0 = time.perf_counter()
        moments = render_moments(folder, config.spp, seed, config.width, config.height,
                                 progress, len(parts) if parts else 1)
        seconds = time.perf_counter() - t0
        for semantics, (m1, m2, ym) in zip(parts or (config.semantics,), moments,
                                           strict=True):
            part = entry_key(export, key, semantics)
            meta = {"key": part, "spp": config.spp, "seed": seed, "seconds": seconds,
                    "variant": mitsuba_variant(), "mitsuba": mitsuba_version(),
                    "scene_folder": folder.name, "config": config.key(),
                    "max_depth": export.meta["integrator"]["max_depth"],
                    "semantics": semantics, "joint": parts is not None}
            write_entry(cache_dir / f"{part}.exr", m1, m2, ym, meta)
        entry = read_entry(path, own)  # what later hits will see: float32, checksummed
        if entry is None:
            raise OSError(f"{path}: cache entry unreadable right after writing it")
    m1, m2, ym, meta = entry
    stats = {"seconds": float(meta["seconds"]), "cache_file": str(path),
             "variant": meta["variant"], "spp": int(meta["spp"])}
    result = RenderResult.from_moments(m1, m2, int(meta["spp"]), stats)
    result.extra[LUMINANCE_MOMENTS] = np.asarray(ym, np.float64) * int(meta["spp"])
    return result, hit


def render_entry(export: Export, seed: int, key: str, config: Config,
                 cache_dir: str | Path) -> bool:
    """Make sure one reference render (from `reference_export`) is in the cache: the task
    unit of harness.executor, needing no live mi.Scene to be sent.  True when it rendered."""
    return not _entry(export, seed, key, config, Path(cache_dir), False, None)[1]


def reference_task(export: Export, seed: int, key: str, config: Config,
                   cache_dir: str) -> str:
    """One reference render into the cache (an executor task); returns its key."""
    threads = worker_threads()
    if threads:
        import drjit  # deferred with Mitsuba: only a worker that renders loads it

        import_mitsuba()  # sets up Dr.Jit's LLVM first
        drjit.set_thread_count(threads)
    render_entry(export, seed, key, config, Path(cache_dir))
    return key


def reference_tasks(plan: Planner, label: str, scene: Scene, camera: Camera, config: Config,
                    cache_dir: Path, *, joint: bool = False) -> None:
    """Add to `plan` the task of rendering `config`'s reference when it is not yet cached
    (a joint pass once, whichever truth asks for it)."""
    export, seed, key = reference_export(scene, camera, config, joint=joint)
    both = ", both truths" if _parts(export) else ""
    own = entry_key(export, key, config.semantics)
    plan.add(key, (Path(cache_dir) / f"{own}.exr").is_file(),
             Task(f"{label} (Mitsuba {config.spp} spp{both})", reference_task,
                  (export, seed, key, config, str(cache_dir))))


def reference(scene: Scene, camera: Camera, config: Config, *,
              cache_dir: str | Path = caches.REFERENCE, refresh: bool = False,
              progress: Progress | None = None, joint: bool = False) -> RenderResult:
    """The Mitsuba reference of `config`: mean and per-pixel moments at config.spp.
    joint: from the pass that renders both truths, where the scene allows
    (`reference_export`).

    stats: "cache" ("hit" when nothing was rendered), "seconds" (Mitsuba render time, as
    measured when it was rendered), "cache_file", "variant"."""
    if (camera.width, camera.height) != (config.width, config.height):
        raise ValueError(f"camera is {camera.width}×{camera.height}, config says "
                         f"{config.width}×{config.height}")
    export, seed, key = reference_export(scene, camera, config, joint=joint)
    result, hit = _entry(export, seed, key, config, Path(cache_dir), refresh, progress)
    result.stats = {**result.stats, "cache": "hit" if hit else "miss", "spp": config.spp,
                    "renderer": "mitsuba " + mitsuba_version()}
    return result
