"""Mitsuba 3, set up once: the variant, the LLVM library it needs, and the Python plugins.

`import_mitsuba` picks the variant: `llvm_ad_rgb` when a probe in a subprocess renders
(Debian's libLLVM 15 aborts the whole process in code generation, so it is never tried
in-process), else `scalar_rgb` with one line on stderr.  It then registers the project's
Python plugins (harness.mitsuba.plugins), which need the variant set first.  Nothing else in
the harness imports `mitsuba` itself.

    harness.mitsuba.export     Scene → Mitsuba XML + PLY, with the CS184 semantics
    harness.mitsuba.reference  references with per-pixel moments, cached on disk
    harness.mitsuba.plugins    the Python emitters, BSDFs and the moment integrator
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import subprocess
import sys
import tempfile
from importlib import metadata

from renderer.cli import Terminated

VARIANT_ENV = "CS184_MITSUBA_VARIANT"  # the probe's answer, inherited by child processes
LLVM_DEFAULT = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
LLVM_MIN_MAJOR = 16

_STATE: dict = {}


def _llvm_candidates() -> list[str]:
    """libLLVM shared objects of major version ≥ 16, newest first."""
    found: dict[str, int] = {}
    patterns = ["/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/llvm-*/lib/libLLVM*.so*",
                "/usr/lib64/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*"]
    for pattern in patterns:
        for path in glob.glob(pattern):
            m = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
            if m and int(m.group(1)) >= LLVM_MIN_MAJOR:
                found[path] = int(m.group(1))
    return sorted(found, key=lambda p: (-found[p], p))


def _configure_llvm_path() -> None:
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return
    candidates = ([LLVM_DEFAULT] if os.path.exists(LLVM_DEFAULT) else []) + _llvm_candidates()
    if candidates:
        os.environ["DRJIT_LIBLLVM_PATH"] = candidates[0]


_PROBE = """
import drjit as dr, mitsuba as mi
mi.set_variant("llvm_ad_rgb")
scene = mi.load_dict({"type": "scene", "shape": {"type": "sphere"},
                      "integrator": {"type": "path"},
                      "emitter": {"type": "constant"},
                      "sensor": {"type": "perspective",
                                 "film": {"type": "hdrfilm", "width": 2, "height": 2}}})
image = mi.render(scene, spp=2)
dr.eval(image)
print("probe-ok")
"""


def _probe_llvm(timeout: float = 300.0) -> tuple[bool, str]:
    """Render a 2×2 image with llvm_ad_rgb in a child process: (works, reason if not)."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=timeout, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {timeout:.0f} s"
    if proc.returncode == 0 and "probe-ok" in proc.stdout:
        return True, ""
    lines = [ln.strip() for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
    return False, f"probe exited with {proc.returncode}: {lines[-1] if lines else 'no output'}"


def mitsuba_variant() -> str:
    """`llvm_ad_rgb` where it works here, else `scalar_rgb` (one notice on stderr).

    The answer is cached in-process and in the environment (CS184_MITSUBA_VARIANT) so
    worker processes started later do not probe again."""
    if "variant" in _STATE:
        return _STATE["variant"]
    _configure_llvm_path()
    variant = os.environ.get(VARIANT_ENV)
    if variant not in ("llvm_ad_rgb", "scalar_rgb"):
        ok, reason = _probe_llvm()
        variant = "llvm_ad_rgb" if ok else "scalar_rgb"
        if not ok:
            llvm = os.environ.get("DRJIT_LIBLLVM_PATH", "unset")
            print(f"harness.mitsuba: llvm_ad_rgb unusable (DRJIT_LIBLLVM_PATH={llvm}; "
                  f"{reason}); using scalar_rgb, which is much slower", file=sys.stderr)
        os.environ[VARIANT_ENV] = variant
    _STATE["variant"] = variant
    return variant


@contextlib.contextmanager
def _stderr_captured(active: bool):
    """Hold back what C libraries write to fd 2 (Dr.Jit reports its failed LLVM start on
    import); it is shown only if the block raises."""
    if not active:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        except BaseException:
            os.dup2(saved, 2)
            sink.seek(0)
            sys.stderr.write(sink.read().decode(errors="replace"))
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def import_mitsuba():
    """The `mitsuba` module with the variant set and our Python plugins registered."""
    if "mi" not in _STATE:
        variant = mitsuba_variant()
        # on the fallback, the notice above is the one line the user sees
        with _stderr_captured(variant == "scalar_rgb"):
            import mitsuba as mi  # deferred: loading Mitsuba costs seconds and an LLVM

            mi.set_variant(variant)
        from harness.mitsuba import plugins  # deferred: the plugins subclass the variant's

        plugins.register(mi)
        _STATE["mi"] = mi
    return _STATE["mi"]


def mitsuba_version() -> str:
    """Mitsuba's version without importing it (cache keys are made in any process)."""
    return metadata.version("mitsuba")


def render(scene, **kwargs):
    """`mi.render(scene, **kwargs)`, except that a stop signal arriving inside it stops
    the caller as itself.

    Why: our moment integrator is Python code run inside Dr.Jit, where renderer.cli's
    SIGTERM or SIGINT handler raises; Dr.Jit hands that exception back as the cause of a
    RuntimeError ("error while performing a custom differentiable operation"), which the
    tools' run_cli would print as a traceback instead of stopping with 143 or 130."""
    try:
        return import_mitsuba().render(scene, **kwargs)
    except RuntimeError as err:
        cause = err.__cause__
        while cause is not None:
            if isinstance(cause, (KeyboardInterrupt, Terminated)):
                raise cause from None
            cause = cause.__cause__
        raise
