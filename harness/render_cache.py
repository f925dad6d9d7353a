"""An on-disk cache of OUR renders, so that a second report run re-renders nothing.

An entry is keyed by a sha256 of four things: the scene's arrays (what the renderer reads:
geometry, materials, lights, camera spec — not file names), the placed camera when one is
given, the config's key (`Config.key()`: everything that changes the expected image or its
noise) with the shading mode, and the bytes of every source file of the `renderer`
package.  Editing the renderer
therefore invalidates every entry; a cache can never serve an image the current code would
not render.

Entries are NPZ files (no pickles) written atomically through renderer.fsutil; each holds
sum, sum_sq, count, any extra images, the stats as JSON and a sha256 over all of it.  A
truncated, damaged or foreign entry reads as a miss and is rendered again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from pathlib import Path

import numpy as np

import renderer
from renderer import fsutil
from renderer.camera import Camera
from renderer.config import Config
from renderer.result import RenderResult
from renderer.scene import Scene

CACHE_FORMAT = 1
DEFAULT_DIR = Path(".cache") / "ours"
_ARRAYS = ("sum", "sum_sq", "count")


def _hash_value(h, value) -> None:
    """Feed the render-relevant content of a scene (arrays and numbers, recursively through
    dataclasses) into h; strings and lists of names are left out on purpose."""
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            _hash_value(h, getattr(value, f.name))
    elif isinstance(value, (int, float, bool)):
        h.update(repr(value).encode())


def scene_digest(scene: Scene) -> str:
    """sha256 of everything in the scene that can change a render."""
    h = hashlib.sha256(b"scene")
    _hash_value(h, scene)
    return h.hexdigest()


def camera_digest(camera: Camera | None) -> str | None:
    if camera is None:
        return None
    h = hashlib.sha256(b"camera")
    _hash_value(h, camera)
    return h.hexdigest()


def source_digest(package_dir: Path | None = None) -> str:
    """sha256 over the renderer package's Python sources (relative path and bytes)."""
    root = Path(package_dir or Path(renderer.__file__).resolve().parent)
    h = hashlib.sha256(b"renderer-source")
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class RenderCache:
    """get/put RenderResults by key; `render` is get-or-render-and-put.

    folder: where entries live.  enabled=False renders every time (and writes nothing)."""

    def __init__(self, folder: str | Path = DEFAULT_DIR, *, enabled: bool = True):
        self.folder = Path(folder)
        self.enabled = enabled
        self.source = source_digest()
        self._digests: dict[int, tuple[Scene, str]] = {}
        self.hits = 0
        self.misses = 0

    def scene_digest(self, scene: Scene) -> str:
        """scene_digest(scene), computed once per scene object."""
        known = self._digests.get(id(scene))
        if known is None or known[0] is not scene:
            known = (scene, scene_digest(scene))
            self._digests[id(scene)] = known
        return known[1]

    def key(self, scene: Scene, config: Config, shading: str = "radiance",
            camera: Camera | None = None) -> str:
        payload = {"format": CACHE_FORMAT, "scene": self.scene_digest(scene),
                   "camera": camera_digest(camera), "config": config.key(),
                   "shading": shading, "source": self.source}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def has(self, key: str) -> bool:
        return self.enabled and self.path(key).is_file()

    def get(self, key: str) -> RenderResult | None:
        """The cached result, or None if absent, unreadable or failing its checksum."""
        path = self.path(key)
        if not self.enabled or not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {name: z[name] for name in z.files if name != "checksum"}
                stored = str(z["checksum"])
            meta = json.loads(arrays["meta"].tobytes().decode())
            if stored != _checksum(arrays) or meta.get("key") != key:
                return None
        except Exception:  # truncated zip, missing member, bad JSON: all a miss
            return None
        extra = {name[6:]: arrays[name] for name in arrays if name.startswith("extra_")}
        return RenderResult(arrays["sum"], arrays["sum_sq"], arrays["count"],
                            dict(meta["stats"]), extra)

    def put(self, key: str, result: RenderResult) -> None:
        if not self.enabled:
            return
        stats = {k: v for k, v in result.stats.items() if k != "cache"}
        meta = json.dumps({"key": key, "stats": stats}, sort_keys=True).encode()
        arrays = {"sum": result.sum, "sum_sq": result.sum_sq, "count": result.count,
                  "meta": np.frombuffer(meta, dtype=np.uint8)}
        arrays.update({f"extra_{k}": np.asarray(v) for k, v in result.extra.items()})
        arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        buf = io.BytesIO()
        np.savez(buf, checksum=np.array(_checksum(arrays)), **arrays)
        fsutil.write_bytes(self.path(key), buf.getvalue())

    def render(self, scene: Scene, config: Config, *, accel=None, camera: Camera | None = None,
               shading: str = "radiance") -> RenderResult:
        """The render of `config` (seen by `camera`, default the binary's placement), from
        the cache when present.  stats["cache"] is "hit" or "miss"; stats["seconds"] is
        always the time the render took when it was made."""
        from renderer.render import render

        key = self.key(scene, config, shading, camera)
        result = self.get(key)
        if result is None:
            self.misses += 1
            result = render(scene, config, accel=accel, camera=camera, shading=shading)
            self.put(key, result)
            result.stats["cache"] = "miss"
        else:
            self.hits += 1
            result.stats["cache"] = "hit"
        return result
