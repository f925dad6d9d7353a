"""What names a scene, a camera and the renderer in every cache key: their content only.

A cache entry must be found again wherever the same scene is rendered: from a second
checkout at another path, from a copy of the scene file in another folder, or from two
machines of a cluster whose home folders differ but share one cache.  So an identity is a
sha256 of what a render reads — geometry, materials, lights, the camera spec, the names the
file gives them — and never a file path, a modification time or the process that loaded it.
Every cache (our renders, the Mitsuba references through their export, the grader's
calibrations, the report's outputs) takes its scene identity from `scene_digest` here.

The renderer's identity is the bytes of its Python sources (`renderer_digest`): editing a
kernel invalidates every render and calibration made with the old one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

import renderer
from renderer.camera import Camera
from renderer.scene import Scene

# Scene fields that say where a scene came from, not what it is.
NOT_CONTENT = frozenset({"source"})


def _feed(h, value) -> None:
    """Feed `value` into h, recursively through dataclasses, lists and dicts; arrays by
    dtype, shape and bytes.  Every value is tagged with its type, so no two different
    contents can feed the same bytes."""
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"array{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"record {type(value).__name__}".encode())
        for f in dataclasses.fields(value):
            if f.name not in NOT_CONTENT:
                h.update(f"field {f.name}".encode())
                _feed(h, getattr(value, f.name))
    elif isinstance(value, (list, tuple)):
        h.update(f"seq{len(value)}".encode())
        for v in value:
            _feed(h, v)
    elif isinstance(value, dict):
        h.update(f"map{len(value)}".encode())
        for k in sorted(value, key=str):
            _feed(h, str(k))
            _feed(h, value[k])
    elif isinstance(value, (str, bool, int, float, np.generic)) or value is None:
        h.update(f"{type(value).__name__}:{value!r}".encode())
    else:
        raise TypeError(f"no content identity for {type(value).__name__}")


def scene_digest(scene: Scene) -> str:
    """sha256 of the scene's content (every field but where it was loaded from)."""
    h = hashlib.sha256(b"scene-content-1")
    _feed(h, scene)
    return h.hexdigest()


def camera_digest(camera: Camera | None) -> str | None:
    """sha256 of a placed camera (None: the binary's own placement for the config)."""
    if camera is None:
        return None
    h = hashlib.sha256(b"camera-1")
    _feed(h, camera)
    return h.hexdigest()


def renderer_digest(package_dir: Path | None = None) -> str:
    """sha256 over a package's Python sources (relative path and bytes): the renderer's
    unless package_dir names another."""
    root = Path(package_dir or Path(renderer.__file__).resolve().parent)
    h = hashlib.sha256(b"renderer-source")
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root).as_posix()).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def key(payload: dict) -> str:
    """A cache key: sha256 of the payload as canonical JSON."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
