"""Shared test helpers: where the CS184 course scenes live, and a clear skip without them.

    from conftest import CS184_DIR, cs184_scene
    path = cs184_scene("CBspheres_lambertian")      # or "sky/CBempty.dae"
"""

from __future__ import annotations

import os
from pathlib import Path

import hypothesis_profiles  # noqa: F401  (registers and loads the profiles)
import pytest

CS184_DIR = Path(os.environ.get("CS184_SCENES")
                 or Path(__file__).resolve().parents[2] / "shared" / "cs184-scenes")


def cs184_scene(name: str) -> Path:
    """The course scene `name` (a stem such as "CBbunny" or a path relative to CS184_DIR);
    skips the calling test when it is not there."""
    if not CS184_DIR.is_dir():
        pytest.skip(f"CS184 course scenes not found at {CS184_DIR} (set CS184_SCENES)")
    rel = name if name.endswith(".dae") else f"{name}.dae"
    hits = [CS184_DIR / rel] if "/" in rel else sorted(CS184_DIR.glob(f"*/{rel}"))
    hits = [h for h in hits if h.is_file()]
    if not hits:
        pytest.skip(f"CS184 course scene {name!r} not found under {CS184_DIR}")
    return hits[0]


def cs184_files() -> list[Path]:
    """Every course scene file (empty when the folder is absent), for parametrize."""
    return sorted(CS184_DIR.glob("*/*.dae")) if CS184_DIR.is_dir() else []
