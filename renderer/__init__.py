"""A compact CS184-style path tracer in Python + numba (Parts 1–5 of the homework).

numba's on-disk cache (`cache=True`) revalidates a kernel only against its own file, so a
kernel that inlines code from another module would keep stale machine code after that
module changes.  The cache therefore lives in a folder named by a hash of every source
file of this package: any edit starts a fresh cache.  NUMBA_CACHE_DIR set by the user wins.

A call between two numba functions that LLVM leaves out of line passes every field of
every array argument (the BVH alone is seven arrays, some sixty words) and checks an
error status on return; the integrator makes some twenty such calls per sample.  LLVM's
default inlining threshold (275 at -O3) keeps trace, occluded and the direct-lighting
estimators out of line, so it is raised for this process: LLVM then inlines them into the
pixel kernel, which renders CBspheres_lambertian 1.9× faster on one thread and compiles
no slower.  (numba's own `inline="always"` does the same at its IR level, but made the
first compile of the kernel five to ten times slower.)
"""

import hashlib
import os
import sys
from pathlib import Path

import llvmlite.binding

LLVM_INLINE_THRESHOLD = 100_000  # in LLVM's cost units: inline every numba callee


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

llvmlite.binding.set_option("renderer", f"-inline-threshold={LLVM_INLINE_THRESHOLD}")
