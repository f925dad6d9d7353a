"""A compact CS184-style path tracer in Python + numba (Parts 1–5 of the homework).

numba's on-disk cache (`cache=True`) revalidates a kernel only against its own file, so a
kernel that inlines code from another module would keep stale machine code after that
module changes.  The cache therefore lives in a folder named by a hash of every source
file of this package: any edit starts a fresh cache.  NUMBA_CACHE_DIR set by the user wins.
"""

import hashlib
import os
import sys
from pathlib import Path


def _numba_cache_dir() -> Path:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode())
        digest.update(src.read_bytes())
    return here.parent / ".cache" / "numba" / digest.hexdigest()[:16]


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(_numba_cache_dir())
    if "numba" in sys.modules:  # imported before us: its config has already been read
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]
