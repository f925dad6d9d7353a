"""What a job may ask for: the bounds of every numeric flag, and the memory it may take.

Bounds.  `BOUNDS` is the one table of every numeric option of every tool: its type and
range.  A flag's argparse `type=` is `flag(NAME)`, a value parsed some other way goes
through `check(NAME, value)`, and both refuse with one line (`argument -s: must be an
integer from 1 to 1048576, got '99999999999999999999'`), so no value reaches a numba
kernel (int64), Mitsuba (uint32 sample counts) or an allocation unchecked.  The ranges are
what the consumers take (the seed is an int64, as renderer.rng keys it) or far past any job
that finishes (a million samples per pixel at 480×360 is months of CPU); options whose
range depends on another (a block side at most the image's) are checked where both are
known.

Memory.  Before a tool allocates what a job needs, it estimates the bytes from what it was
asked — pixels times the per-pixel buffers of a render, triangles after instancing, the
decoded size of an image from its header (channels and bit depth), K calibration
replicates, the reference's Mitsuba wavefront and chunk list, a scene's XML tree or a
manifest's rows — and `require` refuses with one line when that exceeds the limit.  The
limit is a share (1/DEFAULT_SHARE) of the machine's physical memory, or of the cgroup's
limit when that is lower; `--memory-limit SIZE` on any tool's command line (taken by
renderer.cli.run_cli) or the environment variable CS184_MEMORY_LIMIT=SIZE overrides it
(SIZE: bytes, or a number with K, M, G or T).  The option sets the variable, so worker
processes inherit it.  The default share is small on purpose: the largest jobs this
project runs (a 480×360 report with its Mitsuba references, grading at K = 16, the
100k-triangle scene) stay under 1 GB, so a job that asks for more than an eighth of the
machine is far more likely a mistake, or a hostile input, than a plan.

The per-unit costs are peak resident memory measured on this project's code (Linux,
CPython 3.11, numpy 2), rounded up: e.g. `python -m renderer -r 2048 2048 -s 1` grows by
179 bytes per pixel over a 16×12 render; a 6.2M-triangle scene (the 100k-triangle blob
instanced 60 times) peaks at 720 bytes per triangle in loading and the BVH build.  They are
estimates of the large arrays only, not of the interpreter's own ~200 MB.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from renderer.errors import UserError, shown

MAX_PIXELS = 1 << 26   # -r W H: W·H at most this (8192 × 8192)
MAX_SPP = 1 << 20      # -s and -a BATCH
MAX_REF_SPP = 1 << 24  # a reference's spp (the grader's default is 16 × -s)
INT64 = (-(1 << 63), (1 << 63) - 1)


@dataclass(frozen=True)
class Bound:
    """A closed range [lo, hi] of `kind` (int or float), either end open when asked;
    floats must also be finite."""

    kind: type
    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def __str__(self) -> str:
        if self.kind is int:
            return f"an integer from {self.lo} to {self.hi}"
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"a number in {left}{self.lo:g}, {self.hi:g}{right}"

    def admits(self, value: float) -> bool:
        if self.kind is float and not math.isfinite(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below


BOUNDS: dict[str, Bound] = {
    # the render flags (renderer.config.add_flags, renderer.collada's -r)
    "-s": Bound(int, 1, MAX_SPP),
    "-l": Bound(int, 1, 1 << 16),
    "-m": Bound(int, 0, 1 << 16),
    "-t": Bound(int, 1, 1 << 12),
    "-r": Bound(int, 1, MAX_PIXELS),            # each side; W·H is checked by check_size
    "-a BATCH": Bound(int, 1, MAX_SPP),
    "-a TOL": Bound(float, 0.0, 1.0),           # a relative error: 1 is 100%
    "--rr": Bound(float, 0.0, 1.0, hi_open=True),
    "--seed": Bound(int, *INT64),
    # the harness (compare, grade, report, bench)
    "--k": Bound(int, 3, 1024),
    "--ref-spp": Bound(int, 1, MAX_REF_SPP),
    "--block": Bound(int, 1, MAX_PIXELS),       # and at most the image's side: check_block
    "--alpha": Bound(float, 0.0, 1.0, lo_open=True, hi_open=True),
    "--resolution": Bound(float, 0.0, 1.0, lo_open=True),
    "--workers": Bound(int, 1, 1024),
    "--rays": Bound(int, 1, 1 << 30),
    "--repeat": Bound(int, 1, 1000),
    "--brute-budget": Bound(float, 1.0, 1e15),
    "--big": Bound(int, 0, 1 << 26),            # 0: no build-time scene
    "--trials": Bound(int, 1, 100_000),
    "--course-power": Bound(int, 1, 10_000),
    "--calibrations": Bound(int, 1, 1000),
    "--submissions": Bound(int, 1, 10_000),
    "--examples": Bound(int, 1, 1 << 20),       # hypothesis examples per unit of share
}


def _convert(name: str, text: str | int | float) -> int | float:
    """text (a flag's word, or a value already read) as BOUNDS[name] takes it; ValueError
    with the reason otherwise."""
    bound = BOUNDS[name]
    try:
        value = bound.kind(text.strip()) if isinstance(text, str) else text
    except (TypeError, ValueError, OverflowError):  # int('1e5'), > 4300 digits, 'x'
        value = None
    if not isinstance(value, (int, float)) or (bound.kind is int and isinstance(value, float)) \
            or not bound.admits(value):
        raise ValueError(f"must be {bound}, got '{shown(text)}'")
    return value


def flag(name: str) -> Callable[[str], int | float]:
    """The argparse `type=` of flag `name`: its text as BOUNDS[name]'s kind, in range."""
    def convert(text: str) -> int | float:
        try:
            return _convert(name, text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return convert


def check(name: str, value: str | int | float) -> int | float:
    """A value of flag `name` read some other way (e.g. -a's two words), as `flag` would
    take it; one UserError line otherwise."""
    try:
        return _convert(name, value)
    except ValueError as err:
        raise UserError(f"{name} {err}", where="command line") from None


def check_size(width: int, height: int) -> None:
    """-r W H: each side in range (flag) and W·H at most MAX_PIXELS."""
    if width * height > MAX_PIXELS:
        raise UserError(f"-r {width} {height} is too large: {width * height:,} pixels, at "
                        f"most {MAX_PIXELS:,} (8192×8192)", where="command line")


def check_block(block: int, width: int, height: int) -> None:
    """--block: at least 1 pixel (flag) and at most the image's shorter side."""
    if block > min(width, height):
        raise UserError(f"--block {block} is larger than the {width}×{height} image; it "
                        f"must be from 1 to {min(width, height)}", where="command line")


# -- memory ---------------------------------------------------------------------------------

ENV = "CS184_MEMORY_LIMIT"
OPTION = "--memory-limit"
DEFAULT_SHARE = 8  # the default limit: 1/DEFAULT_SHARE of the machine's memory

RENDER_PIXEL = 192       # a render's sums, counts and stats, and the PNG/EXR encoding
TRIANGLE = 768           # loading (the file's arrays, welding) and the BVH build, at peak
PARSED_BYTE = 16         # an XML tree or CSV rows per byte of the file (tiny elements: 12)
DECODE_PIXEL = 32        # an image's decoder buffers and RGB conversion, beside its samples
SUBMISSION_PIXEL = 96    # a decoded submission's radiance values (R, G, B, Y) and display
GROUP_PIXEL = 400        # a grading group's reference, null models and images, kept
REPLICATE_KEPT = 12      # a calibration replicate as kept (float32 RGB), per K and pixel
REPLICATE_PIXEL = 112    # a replicate while the null model is built (per K, per pixel)
REFERENCE_PIXEL = 160    # a reference's moment sums, its EXR entry and RenderResult
LANE = 48                # one sample in flight in one mi.render call (Mitsuba's wavefront)
CHUNK = 96               # one entry of a reference's chunk list (in memory and its key)
COMPARE_PIXEL = 400      # Welch maps, metrics (SSIM, FLIP) and the error-map figures
RAY = 128                # a benchmark ray: origin, direction, hit record, Mitsuba's copy

_SIZE = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([KMGT]?)(?:i?B)?\s*", re.IGNORECASE)


def parse_size(text: str) -> int:
    """'4G', '512M', '1.5 GiB', '2000000000' → bytes (K, M, G, T are powers of 1024)."""
    m = _SIZE.fullmatch(str(text))
    value = float(m[1]) * 1024 ** "_KMGT".index(m[2].upper() or "_") if m else 0.0
    if not 0 < value < 1 << 62:
        raise UserError(f"{OPTION} and {ENV} take a size such as 4G, 512M or a number of "
                        f"bytes, got '{shown(text)}'", where="command line")
    return int(value)


def set_memory_limit(text: str) -> None:
    """--memory-limit SIZE: checked now, kept in the environment (worker processes and
    subprocesses inherit it)."""
    parse_size(text)
    os.environ[ENV] = str(text)


def _machine_memory() -> int:
    """Physical memory, or the cgroup's memory limit when that is lower (a container)."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def memory_limit() -> tuple[int, str]:
    """(bytes, where the limit comes from, in words)."""
    if os.environ.get(ENV):
        return parse_size(os.environ[ENV]), f"set by {OPTION} or {ENV}"
    total = _machine_memory()
    return total // DEFAULT_SHARE, f"1/{DEFAULT_SHARE} of this machine's {size(total)}"


def size(n: float) -> str:
    """Bytes in words: '12.3 GiB'."""
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def require(need: float, what: str, *, path: str | os.PathLike | None = None,
            where: str | None = None) -> None:
    """Refuse a job whose estimated memory `need` (bytes) exceeds the limit, before it
    allocates anything: one UserError line saying what needs how much, the limit, where
    the limit comes from and how to raise it."""
    limit, origin = memory_limit()
    if need > limit:
        raise UserError(f"{what} needs about {size(need)} of memory, more than the limit of "
                        f"{size(limit)} ({origin}); raise it with {OPTION} SIZE or "
                        f"{ENV}=SIZE", path=None if path is None else str(path), where=where)


def render_bytes(width: int, height: int) -> int:
    """A render of W×H pixels, written as PNG and EXR (renderer.render, renderer.imageio)."""
    return RENDER_PIXEL * width * height


def scene_bytes(triangles: int) -> int:
    """A scene of this many triangles after instancing, loaded and with its BVH built."""
    return TRIANGLE * triangles


def parsed_bytes(file_size: int) -> int:
    """A text file of file_size bytes parsed into Python objects (a scene's XML tree, a
    manifest's rows)."""
    return PARSED_BYTE * file_size


def image_bytes(width: int, height: int, channels: int, bits: int) -> int:
    """Decoding an image file of channels samples per pixel, bits each (PNG: 1 to 16,
    EXR: 16 or 32), to RGB."""
    return width * height * (channels * math.ceil(bits / 8) + DECODE_PIXEL)


def grade_bytes(width: int, height: int, k: int, ref_spp: int, lanes: int,
                groups: int = 1) -> tuple[int, int]:
    """Grading submissions of one scene and config against `groups` truths, as (kept,
    transient): the submission and each group's calibration and null models are kept until
    the end; building a null model from K replicates and rendering a reference happen one
    group at a time (see reference_bytes), so a job needs the sum of its groups' kept bytes
    and the largest transient."""
    pixels = width * height
    kept = pixels * (SUBMISSION_PIXEL + groups * (k * REPLICATE_KEPT + GROUP_PIXEL))
    return kept, pixels * k * REPLICATE_PIXEL + reference_bytes(width, height, ref_spp, lanes)


def reference_bytes(width: int, height: int, spp: int, lanes: int) -> int:
    """A Mitsuba reference at spp, rendered in chunks of at most `lanes` samples (the
    chunk list is also part of its cache key)."""
    pixels = width * height
    per = max(1, min(spp, lanes // max(1, pixels)))
    chunks = -(-spp // per)
    return pixels * REFERENCE_PIXEL + min(spp * pixels, lanes) * LANE + chunks * CHUNK


def ray_bytes(rays: int) -> int:
    """A batch of rays traced at once (harness.bench bvh)."""
    return RAY * rays


def compare_bytes(width: int, height: int, ref_spp: int, lanes: int) -> int:
    """harness.compare: our render, the reference and the comparison's maps."""
    return (render_bytes(width, height) + width * height * COMPARE_PIXEL
            + reference_bytes(width, height, ref_spp, lanes))
