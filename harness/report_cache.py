"""A cache of finished report items: each item's record and the files it wrote.

A config's comparison, its error and p-value maps and its PNGs are a deterministic
function of the two renders and the preset; so is a convergence plot.  Re-deriving them
costs more than the renders' cache lookups (FLIP, SSIM, three matplotlib figures per
config), so a warm run copies them instead.  An entry is keyed by the item's own inputs
(scene and camera digests, config key, preset, α) together with a digest of the renderer's
and the harness's sources and Mitsuba's version and variant: any code change re-derives
every item.  Entries are written file by file through renderer.fsutil, record last, with a
sha256 per file; a damaged entry is a miss.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import harness
import renderer
from renderer import fsutil

CACHE_FORMAT = 1


def code_digest() -> str:
    """sha256 over the Python sources and templates of the renderer and harness packages."""
    h = hashlib.sha256(b"report-code")
    for pkg in (renderer, harness):
        root = Path(pkg.__file__).resolve().parent
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".j2", ".css")):
            h.update(str(path.relative_to(root.parent)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _inside(rel: str) -> bool:
    """A stored relative path that stays below the folder it is copied into."""
    parts = Path(rel).parts
    return bool(parts) and not Path(rel).is_absolute() and ".." not in parts


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class OutputCache:
    """load/store item records with their files; folder None disables it."""

    def __init__(self, folder: str | Path | None, salt: dict):
        self.folder = Path(folder) if folder is not None else None
        self._salt = json.dumps({"format": CACHE_FORMAT, "code": code_digest(), **salt},
                                sort_keys=True)

    def key(self, payload: dict) -> str:
        text = json.dumps(payload, sort_keys=True) + self._salt
        return _sha(text.encode())

    def _dir(self, key: str) -> Path:
        assert self.folder is not None
        return self.folder / key[:2] / key

    def has(self, key: str) -> bool:
        return self.folder is not None and (self._dir(key) / "record.json").is_file()

    def load(self, key: str, dest: Path) -> dict | None:
        """The record, with its files copied below dest; None on a miss or any damage."""
        if not self.has(key):
            return None
        entry = self._dir(key)
        try:
            meta = json.loads((entry / "record.json").read_text())
            blobs = {rel: (entry / "files" / rel).read_bytes() for rel in meta["files"]}
        except (OSError, ValueError, KeyError):
            return None
        if any(_sha(data) != meta["files"][rel] or not _inside(rel)
               for rel, data in blobs.items()):
            return None
        for rel, data in blobs.items():
            fsutil.write_bytes(dest / rel, data)
        return meta["record"]

    def store(self, key: str, record: dict, files: list[Path], base: Path) -> None:
        """Keep record and files (paths below base, stored relative to it)."""
        if self.folder is None:
            return
        entry = self._dir(key)
        sums = {}
        for path in files:
            rel = Path(path).relative_to(base).as_posix()
            data = Path(path).read_bytes()
            fsutil.write_bytes(entry / "files" / rel, data)
            sums[rel] = _sha(data)
        fsutil.write_text(entry / "record.json",
                          json.dumps({"record": record, "files": sums}, allow_nan=True))
