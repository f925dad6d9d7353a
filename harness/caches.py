"""Where the harness keeps what it has computed, and how an entry proves it is whole.

    .cache/                   the root (`--cache` of harness.report)
      ours/KEY.npz            our renders                       harness.render_cache
      reference/KEY.exr       Mitsuba components with moments   harness.mitsuba.reference
      reference/scenes/ID/    the exported scenes they render   harness.mitsuba.export
      reference/calibration/  the grader's replicate renders    harness.grade.calibrate
      report/               finished report items             harness.report.outputs

`harness.compare` and `harness.grade` take the reference folder itself (`--cache`,
`--cache-dir`); the report takes the root.  Keys come from harness.identity: content, never
a path, so every machine and checkout that sees the same folder shares its entries.

An NPZ entry (`write_npz`/`read_npz`) holds its arrays, its metadata as JSON (with its own
key inside) and a sha256 over both.  An entry that is missing, truncated, flipped, for
another key or failing its checksum reads as a miss and is computed again; a cache never
serves what it cannot vouch for.  Entries are written to a temporary name and renamed.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from renderer import fsutil

ROOT = Path(".cache")


def ours_dir(root: Path = ROOT) -> Path:
    return Path(root) / "ours"


def reference_dir(root: Path = ROOT) -> Path:
    return Path(root) / "reference"


def report_dir(root: Path = ROOT) -> Path:
    return Path(root) / "report"


def calibration_dir(reference: Path) -> Path:
    """The calibrations live beside the references they are centred on."""
    return Path(reference) / "calibration"


def bench_dir(root: Path = ROOT) -> Path:
    """Benchmark records a report shows (harness.bench mistakes)."""
    return Path(root) / "bench"


def export_dir(reference: Path, export_digest: str) -> Path:
    return Path(reference) / "scenes" / export_digest[:24]


OURS = ours_dir()            # the defaults below the default root
REFERENCE = reference_dir()


def _checksum(arrays: dict[str, np.ndarray], meta: str) -> str:
    h = hashlib.sha256(b"npz-entry")
    h.update(meta.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict, *,
              compress: bool = False) -> None:
    """Write arrays and meta (which must hold the entry's "key") atomically, checksummed."""
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    text = json.dumps(meta, sort_keys=True)
    buf = io.BytesIO()
    save = np.savez_compressed if compress else np.savez
    save(buf, meta=np.array(text), checksum=np.array(_checksum(arrays, text)), **arrays)
    fsutil.write_bytes(path, buf.getvalue())


def read_npz(path: Path, key: str) -> tuple[dict[str, np.ndarray], dict] | None:
    """(arrays, meta) of the entry at path, or None when it is missing, unreadable, for
    another key or fails its checksum."""
    try:  # missing, or not a regular file (a FIFO would block np.load): a miss
        with fsutil.open_regular(path) as f, np.load(f, allow_pickle=False) as z:
            arrays = {n: np.array(z[n]) for n in z.files if n not in ("meta", "checksum")}
            text, stored = str(z["meta"]), str(z["checksum"])
        meta = json.loads(text)
    except Exception:  # absent, truncated zip, missing member, bad JSON: all a miss
        return None
    if stored != _checksum(arrays, text) or not isinstance(meta, dict) \
            or meta.get("key") != key:
        return None
    return arrays, meta
