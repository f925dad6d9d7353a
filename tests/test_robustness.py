"""Robustness on untrusted input and interrupted runs, across every command.

* Every CLI maps a user error to one stderr line and exit 2, with no traceback.
* The grader's image inputs: what is refused (one line naming the file or pixel) and what
  is legitimate and decoded (grey, palette, RGBA, 16-bit PNG).
* Outputs: every write in the project goes through renderer.fsutil (checked on the source);
  SIGINT inside an atomic write leaves no trace, SIGTERM leaves the target whole and a
  `.NAME.*.tmp*` temporary that readers ignore; damaged cache entries are misses.
* Resources: every numeric flag is bounded (renderer.limits.BOUNDS) and every job's memory
  is estimated and refused above the limit before anything is allocated; a render stops
  within a second of SIGINT/SIGTERM.  Special files (FIFOs, devices, sockets, folders) are
  refused without blocking wherever a file is read or written; no output may land on an
  input; text from the inputs is escaped on its way to a terminal, on success paths too.
* Interrupted reports and injection through names (slow: real renders).
* docs/robustness.md: every row names a test that exists here or in test_bad_scenes.py,
  and its scene rows are the messages the importer gives today.
"""

from __future__ import annotations

import ast
import functools
import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from renderer.cli import run_cli
from renderer.errors import UserError
from renderer.imageio import write_exr

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "robustness.md"
SCENE = ROOT / "scenes" / "point_lit.dae"
W, H = 12, 9
CONFIG = f"-s 1 -r {W} {H}"


def one_line(capsys, code: int, expected: int = 2) -> str:
    """The single stderr line of a CLI call that exited `expected`."""
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == expected, captured.err
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    return lines[0]


def run_main(main, argv: list[str]) -> int:
    """run_cli(main, argv), with argparse's own sys.exit turned into its exit code."""
    try:
        return run_cli(main, argv)
    except SystemExit as done:
        return int(done.code or 0)


# ----------------------------------------------------------------------------- CLIs

def _mains():
    from harness.bench import __main__ as bench
    from harness.compare import __main__ as compare_cli
    from harness.grade import __main__ as grade
    from harness.properties import __main__ as properties
    from harness.report import __main__ as report
    from renderer import __main__ as renderer_main
    from renderer import collada
    from scenes import make_scenes

    return {"renderer": renderer_main.main, "renderer.collada": collada.main,
            "harness.compare": compare_cli.main, "harness.grade": grade.main,
            "harness.report": report.main, "harness.bench": bench.main,
            "harness.properties": properties.main, "scenes.make_scenes": make_scenes.main}


def _cli_id(cli: str, argv: list[str]) -> str:
    return " ".join([cli, *argv]).replace(f"{ROOT}/", "")


# (cli, argv, fragment of the one line); the files are those of make_cli_files: BAD.dae is
# not XML, A_FILE a regular file, FIFO.* named pipes, SELF.dae a copy of the scene.
S = str(SCENE)
GRADE = ["--scene", S, "--config", CONFIG, "A_FILE"]
CLI_CASES = [
    ("renderer", [], "the following arguments are required: scene"),
    ("renderer", ["MISSING.dae"], "MISSING.dae: no such scene file"),
    ("renderer", ["BAD.dae"], "not well-formed XML"),
    ("renderer", [str(SCENE), "-s", "0"], "argument -s: must be an integer from 1"),
    ("renderer", [str(SCENE), "-r", "100000", "100000"], "is too large"),
    ("renderer", [str(SCENE), "--bogus"], "unrecognized arguments: --bogus"),
    ("renderer.collada", [], "the following arguments are required"),
    ("renderer.collada", ["BAD.dae"], "not well-formed XML"),
    ("harness.compare", ["MISSING.dae"], "no such scene file"),
    ("harness.compare", ["BAD.dae"], "not well-formed XML"),
    ("harness.compare", [str(SCENE), "--config", "-s x"], "argument -s"),
    ("harness.compare", [str(SCENE), "--alpha", "nan"], "argument --alpha: must be a number "
     "in (0, 1)"),
    ("harness.compare", [], "the following arguments are required: scene"),
    ("harness.grade", [], "nothing to grade"),
    ("harness.grade", ["--bogus"], "unrecognized arguments: --bogus"),
    ("harness.grade", ["--scene", str(SCENE), "--config", CONFIG, "A_FILE"],
     "A_FILE: is not an image"),
    ("harness.grade", ["--alpha", "2", "A_FILE"], "argument --alpha: must be a number in (0, 1)"),
    ("harness.grade", ["--manifest", "MISSING.csv"], "no such manifest"),
    ("harness.grade", ["--manifest", "A_FILE"], "needs a CSV header"),
    ("harness.report", ["--scenes", "MISSING.dae"], "no such scene file or folder"),
    ("harness.report", ["--scenes", "EMPTY_DIR"], "folder holds no .dae scene files"),
    ("harness.report", ["--bogus"], "unrecognized arguments: --bogus"),
    ("harness.properties", ["--only", "nope"], "--only: no property nope; choose from"),
    ("harness.properties", ["--examples", "0"], "argument --examples: must be an integer "
     "from 1"),
    ("harness.properties", ["--out", "EMPTY_DIR"], "is a folder; an output must be a "
     "regular file"),
    ("harness.bench", [], "no benchmark given"),
    ("harness.bench", ["nope"], "unknown benchmark 'nope'"),
    ("harness.bench", ["all", "x"], "`all` takes no arguments"),
    ("harness.bench", ["render", "--bogus"], "unrecognized arguments: --bogus"),
    ("harness.bench", ["bvh", "--bogus"], "unrecognized arguments: --bogus"),
    ("scenes.make_scenes", ["nope"], "unknown scene(s) nope"),
    ("scenes.make_scenes", ["--out", "A_FILE", "point_lit"], "--out names a file, not a folder"),
    # numbers checked for what they cost: every flag within renderer.limits.BOUNDS
    ("renderer", [S, "-s", "99999999999999999999"], "argument -s: must be an integer from 1 "
     "to 1048576, got '99999999999999999999'"),
    ("renderer", [S, "--seed", "99999999999999999999999"], "argument --seed: must be an "
     "integer from -9223372036854775808 to 9223372036854775807"),
    ("renderer", [S, "--seed", "-9223372036854775809"], "argument --seed"),
    ("renderer", [S, "-m", "99999999999999999999"], "argument -m: must be an integer from 0"),
    ("renderer", [S, "-l", "1e3"], "argument -l: must be an integer from 1"),
    ("renderer", [S, "-t", "100000"], "argument -t: must be an integer from 1 to 4096"),
    ("renderer", [S, "--rr", "nan"], "argument --rr: must be a number in [0, 1), got 'nan'"),
    ("renderer", [S, "--mistake", "no_such_bug"], "unknown mistake 'no_such_bug' (--mistake "
     "help lists them)"),
    ("renderer", [S, "-a", "99999999999999999999", "0.05"], "-a BATCH must be an integer"),
    ("renderer", [S, "-a", "32", "inf"], "-a TOL must be a number in [0, 1], got 'inf'"),
    ("renderer", [S, "-r", "0", "9"], "argument -r: must be an integer from 1"),
    ("renderer", [S, "-r", "8193", "8192"], "-r 8193 8192 is too large: 67,117,056 pixels"),
    ("renderer.collada", [S, "-r", "-3", "2"], "argument -r: must be an integer from 1"),
    ("harness.compare", [S, "--config", "-s 99999999999999999999"], "argument -s: must be"),
    ("harness.compare", [S, "--config", CONFIG, "--block", "0"], "argument --block: must be "
     "an integer from 1"),
    ("harness.compare", [S, "--config", CONFIG, "--block", "100"], "--block 100 is larger "
     "than the 12×9 image; it must be from 1 to 9"),
    ("harness.compare", [S, "--ref-spp", "0"], "argument --ref-spp: must be an integer"),
    ("harness.compare", [S, "--config", '-s "4'], "cannot split '-s \"4' into words"),
    ("harness.grade", ["--block", "-1", *GRADE], "argument --block: must be an integer from 1"),
    ("harness.grade", ["--block", "0", *GRADE], "argument --block: must be an integer from 1"),
    ("harness.grade", ["--block", "100000", *GRADE], "--block 100000 is larger than the 12×9 "
     "image"),
    ("harness.grade", ["--ref-spp", "-5", *GRADE], "argument --ref-spp: must be an integer"),
    ("harness.grade", ["--ref-spp", "0", *GRADE], "argument --ref-spp: must be an integer"),
    ("harness.grade", ["--k", "99999999999999999999", *GRADE], "argument --k: must be an "
     "integer from 3 to 1024"),
    ("harness.grade", ["--k", "2", *GRADE], "argument --k: must be an integer from 3"),
    ("harness.grade", ["--resolution", "inf", *GRADE], "argument --resolution: must be a "
     "number in (0, 1]"),
    ("harness.grade", ["--manifest", "E20.csv"], "E20.csv: row 1: config: argument -s: must "
     "be an integer from 1 to 1048576, got '1e20'"),
    ("harness.grade", ["--manifest", "HUGE_SPP.csv"], "HUGE_SPP.csv: row 1: config: "
     "argument -s"),
    ("harness.grade", ["--manifest", "QUOTE.csv"], "QUOTE.csv: row 1: config: cannot split"),
    ("harness.grade", ["--manifest", "TABLE.toml"], "TABLE.toml: row 1: config: unknown "
     "option(s)"),
    ("harness.report", ["--workers", "0"], "argument --workers: must be an integer from 1"),
    ("harness.bench", ["bvh", "--rays", "0"], "argument --rays: must be an integer from 1"),
    ("harness.bench", ["executor", "--workers", "2", "-1"], "argument --workers"),
    # memory, estimated before anything is allocated (a fixed limit: the default depends on
    # the machine)
    ("renderer", [S, "-r", "8192", "8192", "-s", "1", "-m", "0", "--memory-limit", "2G"],
     "rendering 8192×8192 pixels needs about 12.0 GiB of memory, more than the limit of "
     "2.0 GiB (set by --memory-limit or CS184_MEMORY_LIMIT); raise it with --memory-limit "
     "SIZE or CS184_MEMORY_LIMIT=SIZE"),
    ("renderer", ["INSTANCED.dae", "--memory-limit", "64M"], "INSTANCED.dae: a scene of "
     "1,500,000 triangles (after instancing) needs about 1.1 GiB of memory"),
    ("renderer", [S, "--memory-limit", "lots"], "--memory-limit and CS184_MEMORY_LIMIT take "
     "a size such as 4G"),
    ("renderer.collada", [S, "--memory-limit=64K"], "the XML tree of this scene file needs "
     "about"),
    ("harness.compare", [S, "--config", "-s 4 -r 4096 4096", "--memory-limit", "2G"],
     "comparing 4096×4096 renders at 16 reference spp needs about"),
    ("harness.grade", ["--scene", S, "--config", "-s 1 -r 480 360", "--k", "1024",
                       "--memory-limit", "2G", "A_FILE"], "grading 1 submission(s) with K = "
     "1024 needs about"),
    ("harness.grade", ["--manifest", "BOM.csv", "--memory-limit", "256"], "BOM.csv: reading "
     "this manifest needs about"),
    ("harness.bench", ["bvh", "--rays", "1073741824", "--memory-limit", "2G"], "1,073,741,824 "
     "random and as many primary rays and a 1,000,000-triangle build needs about 256.7 GiB"),
    # only regular files, refused before they are opened
    ("renderer", ["FIFO.dae"], "FIFO.dae: is a FIFO (named pipe), not a regular scene file"),
    ("renderer", ["SOCKET.dae"], "SOCKET.dae: is a socket, not a regular scene file"),
    ("renderer", ["/dev/zero"], "/dev/zero: is a character device, not a regular scene file"),
    ("renderer", ["EMPTY_DIR"], "EMPTY_DIR: is a folder, not a regular scene file"),
    ("renderer", [S, "-f", "PIPE.png"], "PIPE.png: is a FIFO (named pipe); an output must be "
     "a regular file, and this one is not replaced"),
    ("renderer", [S, "--exr", "EMPTY_DIR"], "EMPTY_DIR: is a folder; an output must be"),
    ("renderer.collada", ["FIFO.dae"], "FIFO.dae: is a FIFO (named pipe)"),
    ("harness.compare", ["FIFO.dae"], "FIFO.dae: is a FIFO (named pipe), not a regular scene"),
    ("harness.grade", ["--scene", "FIFO.dae", "--config", CONFIG, "A_FILE"], "FIFO.dae: is a "
     "FIFO (named pipe), not a regular scene file"),
    ("harness.grade", ["--manifest", "FIFO.csv"], "FIFO.csv: is a FIFO (named pipe), not a "
     "regular manifest"),
    ("harness.grade", ["--manifest", "FIFO_ROW.csv"], "FIFO.png: is a FIFO (named pipe), not "
     "a regular file"),
    ("harness.report", ["--scenes", "FIFO.dae"], "FIFO.dae: is a FIFO (named pipe), not a "
     "regular scene file or folder"),
    # no output over an input, nor over another output
    ("renderer", ["SELF.dae", "-f", "SELF.dae"], "SELF.dae: -f would write over the scene, "
     "which this run reads; give the output another name"),
    ("renderer", ["SELF.dae", "-f", "SYMLINK.png"], "SYMLINK.png: -f would write over the "
     "scene"),
    ("renderer", ["SELF.dae", "--exr", "HARDLINK.exr"], "HARDLINK.exr: --exr would write "
     "over the scene"),
    ("renderer", ["R_rate.png", "-s", "8", "-a", "4", "0.5", "-f", "R.png"], "R_rate.png: the "
     "rate image would write over the scene"),
    ("renderer", [S, "-f", "X.png", "--exr", "X.png"], "X.png: --exr and -f name the same "
     "file; each output needs its own"),
    ("renderer", [S, "-f", ""], "-f: the output file name is empty"),
    ("renderer", [S, "--exr", ""], "--exr: the output file name is empty"),
    ("harness.compare", [S, "--config", CONFIG, "--out", "A_FILE"], "A_FILE: --out names a "
     "file, not a folder; it would not be replaced"),
    ("harness.compare", ["OUT/rel_error.png", "--config", CONFIG, "--out", "OUT"],
     "OUT/rel_error.png: --out's rel_error.png would write over the scene"),
    ("harness.grade", ["--manifest", "OUT/grades.csv", "--out", "OUT"], "OUT/grades.csv: "
     "grades.csv would write over the manifest"),
    ("harness.grade", ["--scene", S, "--config", CONFIG, "--out", "OUT", "OUT/images/a.png"],
     "OUT/images: --out would write over a submission OUT/images/a.png"),
    ("harness.grade", ["--manifest", "BOM.csv", "--out", "A_FILE"], "A_FILE: --out names a "
     "file, not a folder"),
    ("harness.report", ["--out", "A_FILE"], "A_FILE: --out names a file, not a folder; it "
     "would not be replaced"),
    ("harness.report", ["--scenes", "OUT/x.dae", "--out", "OUT"], "OUT: --out would write "
     "over the scene OUT/x.dae"),
    ("harness.report", ["--cache", "OUT/cache", "--out", "OUT"], "OUT: --out would write over "
     "the cache OUT/cache"),
    # honest messages
    ("harness.grade", ["--manifest", "BOM.csv"], "A_FILE: is not an image"),
    ("harness.grade", ["--manifest", "NUL.csv"], "NUL.csv: row 1: its file name holds a NUL "
     "byte"),
    ("harness.grade", ["--manifest", "DEEP.toml"], "DEEP.toml: not valid TOML here: its "
     "arrays or tables nest deeper than the TOML reader can follow"),
    ("harness.grade", ["--manifest", "WIDE.csv"], "A_FILE: is not an image"),
    ("harness.grade", ["--manifest", "HUGE_FIELD.csv"], "HUGE_FIELD.csv: not readable CSV "
     "after line 1 (field larger than field limit"),
]


def make_cli_files(folder: Path) -> None:
    """The files CLI_CASES name, in `folder` (their working directory)."""
    import socket

    from cs184_dae import geometry_instance, mesh_geometry, minimal, node

    from renderer import fsutil

    (folder / "BAD.dae").write_text("not xml")
    (folder / "A_FILE").write_text("plain text")
    (folder / "EMPTY_DIR").mkdir()
    for name in ("FIFO.dae", "FIFO.png", "FIFO.csv", "PIPE.png"):
        os.mkfifo(folder / name)
    with socket.socket(socket.AF_UNIX) as sock:  # a socket file stays after closing
        sock.bind(str(folder / "SOCKET.dae"))
    for name in ("SELF.dae", "R_rate.png", "OUT/x.dae", "OUT/rel_error.png"):
        fsutil.write_bytes(folder / name, SCENE.read_bytes())
    (folder / "SYMLINK.png").symlink_to("SELF.dae")
    os.link(folder / "SELF.dae", folder / "HARDLINK.exr")
    fsutil.write_bytes(folder / "OUT/images/a.png", b"")
    # a 50×50 grid of quads (5,000 triangles, a 53 KB file) instanced 300 times
    side = 51
    grid = mesh_geometry("grid", [(i % side, i // side, 0) for i in range(side * side)],
                         [(i, i + 1, i + side + 1, i + side) for i in range(side * (side - 1))
                          if i % side < side - 1], normals=False)
    copies = "".join(node(f"n{i}", geometry_instance("#grid")) for i in range(300))
    (folder / "INSTANCED.dae").write_text(minimal(geometries=grid, nodes=copies + node(
        "Camera", '<instance_camera url="#cam"/>')))
    row = f"A_FILE,{SCENE},{CONFIG}"
    # BOM.csv names its scene relative to itself: its size (which one message quotes) must
    # not depend on where the checkout lies
    manifests = {"BOM.csv": f"\ufefffile,scene,config\nA_FILE,SELF.dae,{CONFIG}\n",
                 "WIDE.csv": f"file,scene,config\n{row},extra,cells\n",
                 "OUT/grades.csv": f"file,scene,config\n{row}\n",
                 "NUL.csv": f"file,scene,config\nA\0FILE,{SCENE},{CONFIG}\n",
                 "E20.csv": f"file,scene,config\nA_FILE,{SCENE},-s 1e20 -r 12 9\n",
                 "HUGE_SPP.csv": f"file,scene,config\nA_FILE,{SCENE},-s {10**20} -r 12 9\n",
                 "QUOTE.csv": f'file,scene,config\nA_FILE,{SCENE},"-s ""4"\n',
                 "HUGE_FIELD.csv": f'file,scene,config\nA_FILE,{SCENE},"{"x" * 200_000}"\n',
                 "FIFO_ROW.csv": f"file,scene,config\nFIFO.png,{SCENE},{CONFIG}\n",
                 "TABLE.toml": f'[[submission]]\nfile = "A_FILE"\nscene = "{SCENE}"\n'
                               + "config = { s = 4 }\n",
                 "DEEP.toml": "submission = " + "[" * 100_000 + "]" * 100_000 + "\n"}
    for name, text in manifests.items():
        fsutil.write_text(folder / name, text)


@pytest.fixture
def cli_files(tmp_path):
    make_cli_files(tmp_path)
    return tmp_path


@pytest.fixture
def no_hang():
    """A SIGALRM bound: a reader that blocks on a FIFO fails the test instead of hanging."""
    def on_alarm(signum, frame):
        raise TimeoutError("blocked for 60 s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, 60)
    yield
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize(("cli", "argv", "fragment"), CLI_CASES,
                         ids=[c.id if hasattr(c, "id") else _cli_id(*c[:2])
                              for c in CLI_CASES])
def test_cli_user_error_is_one_line_exit_2(cli_files, capsys, monkeypatch, no_hang, cli,
                                           argv, fragment):
    monkeypatch.chdir(cli_files)
    monkeypatch.delenv("CS184_MEMORY_LIMIT", raising=False)
    line = one_line(capsys, run_main(_mains()[cli], argv))
    assert "error: " in line and fragment in line, line


def test_debug_keeps_the_traceback(cli_files, capsys):
    from renderer import collada

    assert run_cli(collada.main, [str(cli_files / "BAD.dae"), "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and ": error: " in err.splitlines()[-1]


def test_real_process_exit_code_and_stderr(cli_files):
    """`python -m harness.grade` as a user runs it: exit 2, one line, nothing on stdout."""
    proc = subprocess.run([sys.executable, "-m", "harness.grade", "--scene", str(SCENE),
                           "--config", CONFIG, str(cli_files / "A_FILE")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [f"harness.grade: error: {cli_files / 'A_FILE'}: is "
                                        "not an image (neither PNG nor OpenEXR)"]


# ----------------------------------------------------------------------------- grader inputs

def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png_header_only(w: int, h: int) -> bytes:
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(b"\0" * 64)) + _chunk(b"IEND", b""))


def _png16(samples: np.ndarray, colour_type: int) -> bytes:
    h, w = samples.shape[:2]
    rows = b"".join(b"\0" + samples[y].astype(">u2").tobytes() for y in range(h))
    return (b"\x89PNG\r\n\x1a\n"
            + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(rows)) + _chunk(b"IEND", b""))


def _codes(h: int = H, w: int = W) -> np.ndarray:
    return np.random.default_rng(5).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _save(path: Path, image: Image.Image, **params) -> None:
    image.save(path, format=params.pop("format", "PNG"), **params)


def _rgb_png(path: Path, h: int = H, w: int = W) -> None:
    _save(path, Image.fromarray(_codes(h, w), "RGB"))


def _exr(path: Path, value: float | None = None, layer: str = "RGB") -> None:
    rgb = np.ones((H, W, 3), np.float32)
    if value is not None:
        rgb[4, 7, 1] = value
    write_exr(path, {layer: rgb if layer == "RGB" else rgb[..., 0]})


def _truncated_png(path: Path) -> None:
    _rgb_png(path)
    path.write_bytes(path.read_bytes()[:60])


def _no_plte(path: Path) -> None:
    im = Image.fromarray((_codes()[..., 0] % 4).astype(np.uint8), "P")
    im.putpalette([0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255])
    _save(path, im)
    data = path.read_bytes()
    start = data.index(b"PLTE") - 4
    (length,) = struct.unpack(">I", data[start:start + 4])
    path.write_bytes(data[:start] + data[start + 12 + length:])


def _bad_crc(path: Path) -> None:
    """A PNG whose IDAT data has one byte flipped and its CRC left as it was: Pillow
    decodes it to wrong pixels without a word."""
    _rgb_png(path)
    data = bytearray(path.read_bytes())
    data[data.index(b"IDAT") + 10] ^= 0x01
    path.write_bytes(bytes(data))


@functools.cache
def _zero_png(side: int) -> bytes:
    """A 16-bit RGBA PNG of side × side pixels, all zero: 0.5 MB at 8192 × 8192, 1.2 GB
    decoded (compressed row by row, never held in memory)."""
    z = zlib.compressobj(9)
    row = b"\0" * (1 + 8 * side)
    body = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    return (b"\x89PNG\r\n\x1a\n"
            + _chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 16, 6, 0, 0, 0))
            + _chunk(b"IDAT", body) + _chunk(b"IEND", b""))


def _truncated_exr(path: Path) -> None:
    _exr(path)
    path.write_bytes(path.read_bytes()[:-40])


# name: (file name, writer, fragments of the one line)
GRADER_BAD = {
    "not an image": ("sub.png", lambda p: p.write_text("hello"),
                     ["sub.png: is not an image (neither PNG nor OpenEXR)"]),
    "empty file": ("sub.png", lambda p: p.write_bytes(b""), ["is not an image"]),
    "JPEG named .png": ("sub.png", lambda p: _save(p, Image.fromarray(_codes()), format="JPEG"),
                        ["is not an image"]),
    "truncated PNG": ("sub.png", _truncated_png, ["sub.png: not a readable PNG image (the "
                                                  "file ends inside chunk"]),
    "PNG with a bad CRC": ("sub.png", _bad_crc, ["sub.png: not a readable PNG image (chunk "
                                                 "IDAT fails its CRC check: the file is "
                                                 "damaged)"]),
    "0.5 MB PNG of 8192×8192 16-bit RGBA": ("sub.png",
                                            lambda p: p.write_bytes(_zero_png(8192)),
                                            [f"image is 8192×8192, but the config renders "
                                             f"{W}×{H} (-r)"]),
    "a FIFO": ("sub.png", os.mkfifo, ["sub.png: is a FIFO (named pipe), not a regular file"]),
    "PNG claiming 9000×9000": ("sub.png", lambda p: p.write_bytes(_png_header_only(9000, 9000)),
                               ["claims 9000×9000 pixels, more than any render"]),
    "PNG claiming 10^5×10^5": ("sub.png",
                               lambda p: p.write_bytes(_png_header_only(10**5, 10**5)),
                               ["claims 100000×100000 pixels, more than any render"]),
    "palette PNG without PLTE": ("sub.png", _no_plte, ["palette PNG without its PLTE chunk"]),
    "wrong size": ("sub.png", lambda p: _rgb_png(p, 10, 16),
                   [f"image is 16×10, but the config renders {W}×{H} (-r)"]),
    "NaN in EXR": ("sub.exr", lambda p: _exr(p, np.nan),
                   ["sub.exr: layer RGB has a non-finite value (nan) at pixel x=7, y=4"]),
    "Inf in EXR": ("sub.exr", lambda p: _exr(p, np.inf), ["non-finite value (inf) at pixel"]),
    "negative EXR": ("sub.exr", lambda p: _exr(p, -1.0),
                     ["negative radiance at pixel x=7, y=4 (row 0 = top)"]),
    "EXR without RGB or Y": ("sub.exr", lambda p: _exr(p, layer="Z"),
                             ["has no RGB or Y layer (layers: Z)"]),
    "truncated EXR": ("sub.exr", _truncated_exr, ["not a readable EXR image"]),
    "missing file": ("absent.png", lambda p: None, ["absent.png: no such file"]),
    "a folder": ("folder.png", lambda p: p.mkdir(), ["folder.png: is a folder, not a regular "
                                                     "file"]),
    "HTML in the name": ("<img src=x onerror=alert(1)>.png", lambda p: p.write_text("x"),
                         ["<img src=x onerror=alert(1)>.png: is not an image"]),
}


@pytest.mark.parametrize("name", sorted(GRADER_BAD))
def test_bad_submission_is_one_line_exit_2(tmp_path, capsys, no_hang, name):
    from harness.grade import __main__ as grade

    file_name, make, fragments = GRADER_BAD[name]
    path = tmp_path / file_name
    make(path)
    line = one_line(capsys, run_cli(grade.main, ["--scene", str(SCENE), "--config", CONFIG,
                                                 str(path)]))
    for fragment in fragments:
        assert fragment in line, (fragment, line)


def _palette(path: Path, bits: int, transparency: bool = False) -> np.ndarray:
    rng = np.random.default_rng(bits)
    colours = rng.integers(0, 256, (2 ** bits, 3), dtype=np.uint8)
    index = (np.arange(H * W) % 2 ** bits).astype(np.uint8).reshape(H, W)
    im = Image.fromarray(index, "P")
    im.putpalette(colours.ravel().tolist())
    _save(path, im, bits=bits, **({"transparency": 0} if transparency else {}))
    return colours[index]


def _grey(codes: np.ndarray) -> np.ndarray:
    return np.repeat(codes[..., :1], 3, axis=-1)


def _legit(kind: str, path: Path) -> np.ndarray:
    """Write a legitimate PNG of `kind`; return the RGB codes it must decode to."""
    c = _codes()
    alpha = np.full((H, W, 1), 255, np.uint8)
    if kind == "grey":
        _save(path, Image.fromarray(c[..., 0], "L"))
        return _grey(c)
    if kind == "grey+alpha":
        _save(path, Image.fromarray(np.dstack([c[..., 0], alpha[..., 0]]), "LA"))
        return _grey(c)
    if kind == "RGBA":
        _save(path, Image.fromarray(np.dstack([c, alpha]), "RGBA"))
        return c
    if kind.startswith("palette"):
        return _palette(path, int(kind.split()[1]), transparency="tRNS" in kind)
    wide = c.astype(np.uint16) * 257
    if kind == "16-bit RGB":
        path.write_bytes(_png16(wide, 2))
        return c
    if kind == "16-bit RGBA":
        path.write_bytes(_png16(np.dstack([wide, np.full((H, W, 1), 65535, np.uint16)]), 6))
        return c
    assert kind == "16-bit grey"
    _save(path, Image.fromarray(wide[..., 0]))
    return _grey(c)


LEGIT = ["grey", "grey+alpha", "RGBA", "palette 2", "palette 8", "palette 8 with tRNS",
         "16-bit RGB", "16-bit RGBA", "16-bit grey"]


@pytest.mark.parametrize("kind", LEGIT)
def test_legitimate_pngs_are_decoded(tmp_path, kind):
    from harness.grade.submission import read_submission

    path = tmp_path / "sub.png"
    expected = _legit(kind, path)
    sub = read_submission(path, W, H)
    assert sub.encoding == "png" and np.array_equal(sub.display, expected)
    assert sub.values.shape == (H, W, 4) and np.isfinite(sub.values[..., :3][expected < 255]).all()


# ----------------------------------------------------------------------------- outputs

_WRITERS = {"save", "savefig", "savez", "savez_compressed"}


def _write_sites(tree: ast.AST) -> list[tuple[int, str]]:
    """Writes in a module that do not go through renderer.fsutil: (line, what)."""
    safe: set[str] = set()
    from_fsutil: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "renderer.fsutil":
            from_fsutil.update(a.asname or a.name for a in node.names)
        if isinstance(node, ast.With):
            for item in node.items:
                call = item.context_expr
                if (isinstance(call, ast.Call) and ast.unparse(call.func).endswith("atomic_path")
                        and isinstance(item.optional_vars, ast.Name)):
                    safe.add(item.optional_vars.id)
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call) \
                and ast.unparse(node.value.func).endswith(("BytesIO", "StringIO")):
            safe.update(t.id for t in node.targets if isinstance(t, ast.Name))

    def is_safe(arg: ast.AST) -> bool:
        if isinstance(arg, ast.Call) and ast.unparse(arg.func) == "str" and arg.args:
            arg = arg.args[0]
        return isinstance(arg, ast.Name) and arg.id in safe

    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = ast.unparse(node.func)
        attr = node.func.attr if isinstance(node.func, ast.Attribute) else func
        if func == "open":
            mode = node.args[1] if len(node.args) > 1 else next(
                (k.value for k in node.keywords if k.arg == "mode"), None)
            target = node.args[0] if node.args else None
            kernel = (isinstance(target, ast.Constant)  # a /proc control file, not an output
                      and str(target.value).startswith("/proc/"))
            if isinstance(mode, ast.Constant) and set(str(mode.value)) & set("wax+") \
                    and not kernel:
                bad.append((node.lineno, ast.unparse(node)))
        elif attr in ("write_text", "write_bytes"):
            if isinstance(node.func, ast.Name):
                ok = func in from_fsutil
            else:
                ok = func.startswith("fsutil.") or is_safe(node.func.value)
            if not ok:
                bad.append((node.lineno, ast.unparse(node)))
        elif attr in _WRITERS or (attr == "write" and node.args
                                  and isinstance(node.args[0], ast.Call)
                                  and ast.unparse(node.args[0].func) == "str"):
            if not node.args or not is_safe(node.args[0]):
                bad.append((node.lineno, ast.unparse(node)))
        elif func in ("os.rename", "shutil.copy", "shutil.copyfile", "shutil.copy2",
                      "shutil.move") or attr in ("rename", "touch"):
            bad.append((node.lineno, ast.unparse(node)))
    return bad


def _project_modules() -> list[Path]:
    return [p for d in ("renderer", "harness", "scenes") for p in sorted((ROOT / d).rglob("*.py"))
            if p != ROOT / "renderer" / "fsutil.py"]


def test_every_write_goes_through_fsutil():
    """Outputs are written to a temporary name and renamed (renderer.fsutil): no module
    opens a file for writing, or writes or saves to a path, any other way."""
    bad = {str(p.relative_to(ROOT)): sites for p in _project_modules()
           if (sites := _write_sites(ast.parse(p.read_text(), str(p))))}
    assert not bad, bad


def test_the_write_scan_sees_direct_writes():
    """The scan above flags each way of writing around fsutil (so its silence means it)."""
    code = ("open(p, 'w')\nopen(p, mode='ab')\nPath(p).write_text('x')\nnp.save(p, a)\n"
            "img.save(p)\nfig.savefig(p)\nf.write(str(p))\nos.rename(a, b)\np.touch()\n"
            "with atomic_path(p) as tmp:\n    tmp.write_bytes(b'')\n    img.save(tmp)\n"
            "buf = io.BytesIO()\nnp.savez(buf, a=a)\nfsutil.write_text(p, 'x')\n"
            "from renderer.fsutil import write_text\nwrite_text(p, 'x')\nwrite_bytes(p, b'')\n")
    assert [line for line, _ in _write_sites(ast.parse(code))] == [*range(1, 10), 18]


ATOMIC_SCRIPT = """
import os, signal, sys, time
from renderer import fsutil
from renderer.cli import run_cli

def main(argv):
    with fsutil.atomic_path(argv[0]) as tmp:
        tmp.write_bytes(b"half a file")
        os.kill(os.getpid(), getattr(signal, argv[1]))
        time.sleep(60)

sys.exit(run_cli(main))
"""


def _signals(sigint=signal.SIG_DFL):
    """A preexec_fn giving the child SIGINT `sigint` and SIGTERM at its default, whatever
    this process inherited: a test run as a background job or under nohup has SIGINT
    ignored, and Python then installs no KeyboardInterrupt handler in its children."""
    def reset() -> None:
        signal.signal(signal.SIGINT, sigint)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return reset


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_inside_an_atomic_write_keeps_the_old_file(tmp_path, sig):
    """SIGINT: KeyboardInterrupt, exit 130; SIGTERM: run_cli's Terminated, exit 143.  Both
    unwind, so the temporary is removed and the target is still the old file."""
    target = tmp_path / "entry.exr"
    target.write_bytes(b"the previous complete file")
    proc = subprocess.run([sys.executable, "-c", ATOMIC_SCRIPT, str(target), sig], cwd=ROOT,
                          capture_output=True, text=True, timeout=60, preexec_fn=_signals())
    assert target.read_bytes() == b"the previous complete file"
    litter = sorted(p.name for p in tmp_path.iterdir() if p != target)
    code, word = (130, "interrupted") if sig == "SIGINT" else (143, "terminated")
    assert proc.returncode == code and proc.stderr.strip().endswith(f": {word}")
    assert litter == []


IGNORED_SIGINT_SCRIPT = """
import os, signal, sys, time
from renderer import fsutil
from renderer.cli import run_cli

def main(argv):
    with fsutil.atomic_path(argv[0]) as tmp:
        tmp.write_bytes(b"half a file")
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
        print("still running", flush=True)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)

sys.exit(run_cli(main))
"""


def test_a_tool_started_with_sigint_ignored_ignores_it_and_stops_on_sigterm(tmp_path):
    """Started with SIGINT ignored (a background job, nohup), a tool keeps ignoring it, as
    the shell asked: Ctrl-C in the terminal is not for it.  SIGTERM still stops it cleanly:
    exit 143, the temporary removed, the old file whole."""
    target = tmp_path / "entry.exr"
    target.write_bytes(b"the previous complete file")
    proc = subprocess.run([sys.executable, "-c", IGNORED_SIGINT_SCRIPT, str(target)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60,
                          preexec_fn=_signals(signal.SIG_IGN))
    assert proc.stdout == "still running\n"
    assert proc.returncode == 143 and proc.stderr.strip().endswith(": terminated")
    assert target.read_bytes() == b"the previous complete file"
    assert [p.name for p in tmp_path.iterdir()] == ["entry.exr"]


def test_temporary_litter_is_ignored_by_the_caches(tmp_path):
    """A `.KEY.npz.*.tmp.npz` left by a killed run never stands for KEY."""
    from harness.render_cache import RenderCache
    from renderer.result import RenderResult

    cache = RenderCache(tmp_path)
    key = "0" * 64
    (tmp_path / f".{key}.npz.abc123.tmp.npz").write_bytes(b"half an entry")
    assert cache.get(key) is None
    result = RenderResult(np.ones((2, 3, 3)), np.ones((2, 3, 3)), np.ones((2, 3)), {})
    cache.put(key, result)
    got = cache.get(key)
    assert got is not None and np.array_equal(got.sum, result.sum)


def _flip_middle(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["flip", "truncate", "foreign"])
def test_damaged_calibration_entry_is_recomputed(tmp_path, damage):
    """harness.grade.calibrate's NPZ: a damaged or foreign entry is a miss, never trusted."""
    from harness.grade.calibrate import calibrate
    from renderer import collada
    from renderer.config import Config

    scene = collada.load(SCENE)
    config = Config.parse(CONFIG)
    calls = []

    def fake(cfg):
        calls.append(cfg.seed)
        return np.full((H, W, 3), 0.5, np.float32)

    first = calibrate(scene, config, k=2, cache_dir=tmp_path, render_fn=fake)
    (entry,) = (tmp_path / "calibration").glob("*.npz")
    assert calibrate(scene, config, k=2, cache_dir=tmp_path, render_fn=fake).cache == "hit"
    if damage == "flip":
        _flip_middle(entry)
    elif damage == "truncate":
        entry.write_bytes(entry.read_bytes()[:100])
    else:
        other = calibrate(scene, config.with_(spp=2), k=2, cache_dir=tmp_path, render_fn=fake)
        (tmp_path / "calibration" / f"{other.key}.npz").replace(entry)
    again = calibrate(scene, config, k=2, cache_dir=tmp_path, render_fn=fake)
    assert again.cache == "miss" and len(calls) == (4 if damage != "foreign" else 6)
    assert np.array_equal(again.replicates, first.replicates)


@pytest.mark.parametrize("damage", ["flip", "truncate", "swap"])
def test_damaged_render_cache_entry_is_a_miss(tmp_path, damage):
    """harness.render_cache: checksum over every array, key inside; damage is a miss."""
    from harness.render_cache import RenderCache
    from renderer.result import RenderResult

    cache = RenderCache(tmp_path)
    rng = np.random.default_rng(1)
    a, b = ("a" * 64, "b" * 64)
    for key in (a, b):
        s = rng.random((H, W, 3))
        cache.put(key, RenderResult(s, s * s, np.full((H, W), 4), {"seconds": 1.0}))
    path = cache.path(a)
    if damage == "flip":
        _flip_middle(path)
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:-100])
    else:
        cache.path(b).replace(path)
    assert cache.get(a) is None


# ----------------------------------------------------------------------------- resources

RENDER_FOREVER = [sys.executable, "-m", "renderer", str(SCENE), "-s", "1000000", "-m", "2",
                  "-r", "16", "12"]


@pytest.mark.parametrize(("sig", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_render_stops_within_a_second_of_a_signal(tmp_path, sig, code):
    """A render many seconds long (10^6 samples per pixel) stops within a second of the
    signal, mid-kernel: renderer.cli's stop watch sets the flag the kernel polls per sample
    (measured 0.18–0.21 s to exit; it took 10 s before).  Nothing is written.  The bound
    is 2 s, room for the interpreter's exit on a loaded 2-core machine.  (The numba cache
    is warmed first, so the signal lands in the kernel, not in its compilation.)"""
    from renderer import collada
    from renderer.config import Config
    from renderer.render import render

    render(collada.load(SCENE), Config.parse("-s 2 -m 2 -r 4 3"))
    out = tmp_path / "out.png"
    proc = subprocess.Popen([*RENDER_FOREVER, "-f", str(out)], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=_signals())
    try:
        seen = ""
        while "render:" not in seen:  # its progress bar: the kernel runs
            seen += proc.stderr.read(1) or pytest.fail(f"no progress bar: {seen!r}")
        time.sleep(1.0)
        assert proc.poll() is None
        sent = time.monotonic()
        proc.send_signal(getattr(signal, sig))
        assert proc.wait(timeout=30) == code
        took = time.monotonic() - sent
    finally:
        proc.kill()
    assert took < 2.0, f"{took:.2f} s from {sig} to exit"
    assert proc.stderr.read().strip().endswith(("interrupted", "terminated"))
    assert list(tmp_path.iterdir()) == []


def test_killed_report_swap_is_recovered(tmp_path, monkeypatch):
    """harness.report replaces its --out folder by two renames.  A kill between them leaves
    the previous report aside as .NAME.old-PID: the next run puts it back (or removes it
    once a report is in place), and a stop signal between them puts it back at once."""
    from harness.report import generate

    out = tmp_path / "report"
    (tmp_path / ".report.old-1").mkdir()
    (tmp_path / ".report.old-1" / "index.html").write_text("previous")
    generate._recover(out)  # killed after the first rename: the old report returns
    assert (out / "index.html").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    (tmp_path / ".report.old-2").mkdir()
    (tmp_path / ".report.partial-3").mkdir()
    generate._recover(out)  # killed after both renames: the litter goes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]

    new = tmp_path / ".report.partial-4"
    new.mkdir()
    real_replace = os.replace

    def stop_on_second(src, dst):
        if Path(src) == new:
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(generate.os, "replace", stop_on_second)
    with pytest.raises(KeyboardInterrupt):
        generate._swap_into_place(new, out)
    assert (out / "index.html").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".report.partial-4", "report"]


def test_memory_limit_sources(monkeypatch, capsys):
    """The limit: 1/DEFAULT_SHARE of the machine unless CS184_MEMORY_LIMIT says otherwise;
    --memory-limit sets the variable for one run (and its workers) and is taken out of
    argv by run_cli for every tool."""
    from renderer import limits

    monkeypatch.delenv(limits.ENV, raising=False)
    monkeypatch.setattr(limits, "_machine_memory", lambda: 64 << 30)
    assert limits.memory_limit() == (8 << 30, "1/8 of this machine's 64.0 GiB")
    monkeypatch.setenv(limits.ENV, "1.5G")
    assert limits.memory_limit()[0] == 3 << 29
    for text in ("0", "-1G", "1X", "", "1e9", "nan"):
        with pytest.raises(UserError, match="take a size such as 4G"):
            limits.parse_size(text)
    seen = []
    assert run_cli(lambda argv: seen.append((argv, os.environ[limits.ENV])),
                   ["a", "--memory-limit", "300M", "b"]) == 0
    assert seen == [(["a", "b"], "300M")] and os.environ[limits.ENV] == "1.5G"
    with pytest.raises(UserError, match=r"needs about 2\.0 GiB of memory, more than the "
                       r"limit of 1\.5 GiB \(set by --memory-limit or CS184_MEMORY_LIMIT\)"):
        limits.require(2 << 30, "a job")


def test_png_decode_is_budgeted_by_channels_and_bit_depth(tmp_path, monkeypatch):
    """The same 8192×8192 header costs what its colour type and bit depth decode to: a
    16-bit RGBA image needs more than an 8-bit grey one.  Refused before decoding."""
    from renderer import limits
    from renderer.imageio import read_png

    path = tmp_path / "big.png"
    path.write_bytes(_zero_png(8192))
    monkeypatch.setenv(limits.ENV, "1G")
    with pytest.raises(UserError, match=r"decoding this 8192×8192 PNG \(4 channel\(s\) of 16 "
                       r"bits\) needs about 2\.5 GiB"):
        read_png(path)
    assert limits.image_bytes(8192, 8192, 1, 8) < limits.image_bytes(8192, 8192, 4, 16)


def test_special_files_are_refused_by_every_reader(tmp_path, no_hang):
    """Each reader of a file (scene, submission PNG/EXR, manifest, cache entries) refuses a
    FIFO with one line, without opening it for a writer that never comes; the caches read
    it as a miss."""
    from harness.caches import read_npz
    from harness.grade.manifest import read_manifest
    from harness.grade.submission import read_submission
    from harness.report.outputs import OutputCache
    from renderer import collada
    from renderer.imageio import read_exr, read_png

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for read in (collada.load, read_png, read_exr, lambda p: read_submission(p, W, H),
                 lambda p: read_manifest(p, None, None)):
        with pytest.raises(UserError, match="is a FIFO"):
            read(fifo)
    assert read_npz(fifo, "key") is None
    cache = OutputCache(tmp_path / "cache", {})
    entry = tmp_path / "cache" / "ke" / "key"
    (entry / "files").mkdir(parents=True)
    (entry / "record.json").write_text('{"record": {}, "files": {"a.png": "0"}}')
    os.mkfifo(entry / "files" / "a.png")
    assert cache.load("key", tmp_path / "dest") is None


HOSTILE_TERM = "x\x1b]0;pwned\x07\x1b[31m\n[forged] line\u202e\x9b"


def _clean(text: str) -> bool:
    """No control character but the newline ends a line (the terminal sees only text)."""
    return all(c.isprintable() for line in text.splitlines() for c in line)


def test_names_from_inputs_are_escaped_on_success_paths(tmp_path, capsys, monkeypatch):
    """A file name with an OSC title sequence, a colour escape, a newline, a bidi override
    and a C1 CSI: the renderer's summary, renderer.collada's summary, a SceneWarning line,
    make_scenes' listing and the executor's failure line all show it escaped, on one
    line."""
    from cs184_dae import write
    from test_bad_scenes import WARN

    from harness.executor import Executor, Task
    from renderer import __main__ as renderer_main
    from renderer import collada, fsutil
    from scenes import make_scenes

    scene = tmp_path / f"{HOSTILE_TERM}.dae"
    fsutil.write_bytes(scene, SCENE.read_bytes())
    out = tmp_path / f"{HOSTILE_TERM}.png"
    dark = write(tmp_path, WARN["no light"][0], f"{HOSTILE_TERM}-dark.dae")
    folder = tmp_path / HOSTILE_TERM
    runs = [(renderer_main.main, [str(scene), "-r", "4", "3", "-f", str(out)]),
            (collada.main, [str(scene)]),
            (collada.main, [str(dark)]),
            (make_scenes.main, ["--out", str(folder), "point_lit"])]
    for main, argv in runs:
        assert run_cli(main, argv) == 0
        captured = capsys.readouterr()
        for text in (captured.out, captured.err):
            assert _clean(text) and "[forged]" not in text.split("\n", 1)[-1], repr(text)
        assert "\\x1b]0;pwned\\x07" in captured.out + captured.err
    assert out.is_file() and (folder / "point_lit.dae").is_file()

    def fail():
        raise ValueError(HOSTILE_TERM)

    list(Executor().map([Task(HOSTILE_TERM, fail)]))
    err = capsys.readouterr().err
    assert _clean(err.replace("\r", "")) and "\\x1b[31m" in err, repr(err)


# ----------------------------------------------------------------------------- docs/robustness.md

# Rows about behaviour rather than one message: (input, what the user sees, exit, test).
BEHAVIOUR = [
    ("any CLI, a user error, with `--debug`", "the traceback, then the one error line", "2",
     "test_robustness.py::test_debug_keeps_the_traceback"),
    ("SIGINT (Ctrl-C) during an atomic write", "`PROG: interrupted`; the temporary is "
     "removed, the old file is untouched", "130",
     "test_robustness.py::test_signal_inside_an_atomic_write_keeps_the_old_file[SIGINT]"),
    ("SIGTERM during an atomic write", "`PROG: terminated`; the temporary is removed, the "
     "old file is untouched", "143",
     "test_robustness.py::test_signal_inside_an_atomic_write_keeps_the_old_file[SIGTERM]"),
    ("a tool started with SIGINT ignored (a background job, `nohup`), then SIGINT and "
     "SIGTERM", "SIGINT is ignored, as the shell asked; SIGTERM: `PROG: terminated`, the "
     "temporary removed", "143",
     "test_robustness.py::test_a_tool_started_with_sigint_ignored_ignores_it_and_stops_on_"
     "sigterm"),
    ("SIGTERM or SIGINT while any tool renders a Mitsuba reference (Dr.Jit hands the "
     "signal's exception back inside a RuntimeError; seen as a traceback from `harness.bench "
     "injected`)", "`PROG: terminated` / `interrupted`: `harness.mitsuba.render` re-raises "
     "the stop itself", "143 / 130",
     "test_robustness.py::test_a_stop_inside_a_mitsuba_render_stops_as_itself"),
    ("SIGTERM while a report item runs inside Mitsuba or numba (which may turn it into an "
     "ordinary exception)", "`harness.report: terminated`, never an error record; the "
     "previous report is whole", "143",
     "test_robustness.py::test_report_killed_midway_resumes_from_the_cache"),
    ("a `.NAME.*.tmp.SUFFIX` temporary left in a cache folder by a killed run (SIGKILL)",
     "nothing: no reader looks it up; the entry is "
     "rendered and written as if it were absent", "—",
     "test_robustness.py::test_temporary_litter_is_ignored_by_the_caches"),
    ("a flipped, truncated or foreign calibration entry (harness.grade.calibrate NPZ)",
     "nothing: a cache miss, the replicates are rendered again", "—",
     "test_robustness.py::test_damaged_calibration_entry_is_recomputed"),
    ("a flipped, truncated or swapped render-cache entry (harness.render_cache)",
     "nothing: its sha256 fails, a cache miss, rendered again", "—",
     "test_robustness.py::test_damaged_render_cache_entry_is_a_miss"),
    ("a damaged reference-cache entry (harness.mitsuba.reference EXR)",
     "`harness.mitsuba.reference: cache entry KEY.exr is damaged; re-rendering`", "—",
     "test_reference.py::test_damaged_cache_entry_is_detected_and_rerendered"),
    ("a report run killed by SIGTERM midway", "the previous report is still in place, "
     "every cache entry whole; the next run takes what was cached and renders the rest",
     "-15, then 0", "test_robustness.py::test_report_killed_midway_resumes_from_the_cache"),
    ("a submission `<img src=x onerror=alert(1)>.png` and a scene `../../etc/x.dae` "
     "through harness.grade and harness.report", "the names as text in the HTML "
     "(`&lt;img …&gt;`); every file inside `--out` and the cache", "0/1/3 (the verdict)",
     "test_robustness.py::test_names_from_inputs_stay_text_and_inside_out"),
    ("any write to disk in renderer/, harness/, scenes/", "written to a temporary name and "
     "renamed (renderer.fsutil), checked on the source", "—",
     "test_robustness.py::test_every_write_goes_through_fsutil"),
    ("mutated COLLADA files (tree and byte mutations of the bundled and small course "
     "scenes)", "a loaded scene the kernels can trust, or one UserError line", "0 or 2",
     "test_fuzz.py::test_mutated_scenes"),
    ("mutated PNGs (IHDR fields, chunks, scanlines, bytes)", "a decoded image, or one "
     "UserError line", "— or 2", "test_fuzz.py::test_mutated_pngs"),
    ("mutated EXRs (bytes)", "a decoded image, or one UserError line", "— or 2",
     "test_fuzz.py::test_mutated_exrs"),
    ("SIGINT during a render of 10^6 samples per pixel (the numba kernel running)",
     "`renderer: interrupted` within a second (the kernel polls a stop flag once per "
     "sample); nothing written", "130",
     "test_robustness.py::test_render_stops_within_a_second_of_a_signal[SIGINT-130]"),
    ("SIGTERM during a render of 10^6 samples per pixel (the numba kernel running)",
     "`renderer: terminated` within a second; nothing written", "143",
     "test_robustness.py::test_render_stops_within_a_second_of_a_signal[SIGTERM-143]"),
    ("harness.report killed between the two renames that replace `--out` (the previous "
     "report left as `.NAME.old-PID`), or stopped by a signal between them",
     "the next run puts the previous report back, or removes what was left once a report is "
     "in place; a stop puts it back at once; no `.NAME.old-*` stays behind", "—",
     "test_robustness.py::test_killed_report_swap_is_recovered"),
    ("`--memory-limit SIZE` on any tool, `CS184_MEMORY_LIMIT=SIZE`, or neither; a SIZE that "
     "is not one", "the limit for that run and its workers; by default 1/8 of the "
     "machine's memory (or of its cgroup's limit); `… take a size such as 4G, 512M or a "
     "number of bytes, got '…'`", "0 or 2", "test_robustness.py::test_memory_limit_sources"),
    ("a 0.5 MB PNG whose header claims 8192×8192 16-bit RGBA, read under a 1 GiB limit",
     "`big.png: decoding this 8192×8192 PNG (4 channel(s) of 16 bits) needs about 2.5 GiB "
     "of memory, …`, before a pixel is decoded (an 8-bit grey one costs less)", "2",
     "test_robustness.py::test_png_decode_is_budgeted_by_channels_and_bit_depth"),
    ("a FIFO given to every reader (scene, PNG, EXR, submission, manifest) and planted as a "
     "cache entry (NPZ, report item)", "one line, `…: is a FIFO (named pipe), not a "
     "regular …`, at once (never waiting for a writer); in a cache, a miss", "2 or —",
     "test_robustness.py::test_special_files_are_refused_by_every_reader"),
    ("file names holding an OSC title sequence, a colour escape, a newline, U+202E and a C1 "
     "CSI on the success paths of renderer, renderer.collada (and its SceneWarning), "
     "scenes.make_scenes and the executor's progress bar and failure line",
     "the names escaped (`x\\x1b]0;pwned\\x07\\x1b[31m\\n[forged] line\\u202e\\x9b`), each "
     "line one line", "0",
     "test_robustness.py::test_names_from_inputs_are_escaped_on_success_paths"),
    ("random command lines of python -m renderer (flag values: huge, negative, NaN, Inf, "
     "non-ASCII digits, empty; sizes; -f and --exr among the scene, a FIFO, a folder, \"\")",
     "the files written, or one error line; the scene untouched", "0 or 2",
     "test_fuzz.py::test_fuzzed_render_command_lines"),
    ("random option values and configs of harness.grade and harness.compare (--k, --block, "
     "--ref-spp, --alpha, --resolution, --workers, --config)", "every check passed, or "
     "one error line", "— or 2", "test_fuzz.py::test_fuzzed_harness_command_lines"),
    ("mutated CSV and TOML manifests (bytes; cells of NULs, BOMs, quotes, 200 KB, absurd "
     "configs; arrays nested 10^5 deep)", "rows whose configs parse, or one UserError line "
     "naming the manifest", "— or 2", "test_fuzz.py::test_mutated_manifests"),
]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _short(text: str, folder: Path) -> str:
    return text.replace(f"{folder}/", "").replace(f"{ROOT}/", "")


def _scene_rows(folder: Path) -> list[tuple[str, str, str, str]]:
    import warnings

    import test_bad_scenes as bad
    from cs184_dae import write

    from renderer import collada

    rows = []
    for name in sorted(bad.BAD):
        path = write(folder, bad.BAD[name][0], "bad.dae")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", collada.SceneWarning)
                collada.load(path)
            seen = "(loads)"
        except UserError as err:
            seen = f"`{_short(str(err), folder)}`"
        rows.append((f"scene: {name}", seen, "2",
                     f"test_bad_scenes.py::test_bad_scene_gives_one_clear_user_error[{name}]"))
    for name in sorted(bad.WARN):
        path = write(folder, bad.WARN[name][0], "dubious.dae")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            collada.load(path)
        seen = "; ".join(f"`{_short(w.filename, folder)}:0: SceneWarning: {w.message}`"
                         for w in caught)
        rows.append((f"scene (renders): {name}", seen, "0",
                     f"test_bad_scenes.py::test_dubious_scene_loads_with_one_warning[{name}]"))
    return rows


def _line_of(main, argv: list[str], prog: str, folder: Path) -> tuple[str, str]:
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = run_main(main, argv)
    line = err.getvalue().strip().splitlines()[-1]
    return f"`{prog}: error: {_short(line.split(': error: ', 1)[1], folder)}`", str(code)


def _grader_rows(folder: Path) -> list[tuple[str, str, str, str]]:
    from harness.grade import __main__ as grade

    rows = []
    for name in sorted(GRADER_BAD):
        file_name, make, _ = GRADER_BAD[name]
        path = folder / "grader" / name / file_name
        path.parent.mkdir(parents=True)
        make(path)
        seen, code = _line_of(grade.main, ["--scene", str(SCENE), "--config", CONFIG,
                                           str(path)], "harness.grade", path.parent)
        rows.append((f"submission: {name}", seen, code,
                     f"test_robustness.py::test_bad_submission_is_one_line_exit_2[{name}]"))
    for kind in LEGIT:
        rows.append((f"submission: {kind} PNG", "decoded as RGB codes and graded", "0/1/3",
                     f"test_robustness.py::test_legitimate_pngs_are_decoded[{kind}]"))
    return rows


def _cli_rows(folder: Path) -> list[tuple[str, str, str, str]]:
    import contextlib

    make_cli_files(folder)
    rows = []
    cwd = Path.cwd()
    os.chdir(folder)
    with contextlib.ExitStack() as undo:
        undo.callback(os.chdir, cwd)
        for case in CLI_CASES:
            cli, argv, _ = case.values if hasattr(case, "values") else case
            shown = f"`python -m {_short(' '.join([cli, *argv]), folder)}`"
            test = f"test_robustness.py::test_cli_user_error_is_one_line_exit_2" \
                   f"[{_cli_id(cli, argv)}]"
            if hasattr(case, "marks"):
                rows.append((shown, f"known bug, reported: {case.marks[0].kwargs['reason']}",
                             "2 or 1", test))
                continue
            seen, code = _line_of(_mains()[cli], argv, cli, folder)
            rows.append((shown, seen, code, test))
    return rows


def render_doc() -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "cli").mkdir()
        sections = [("Scene files", _scene_rows(folder)),
                    ("Grader inputs", _grader_rows(folder)),
                    ("Command lines", _cli_rows(folder / "cli")),
                    ("Interruptions, caches, names, fuzzing", BEHAVIOUR)]
    out = ["# Robustness: each bad input, what the user sees, the exit code", "",
           "Generated by `.venv/bin/python tests/test_robustness.py --write-doc` from the "
           "cases the tests run (messages as they are today; temporary folders left out); "
           "`test_doc_is_current` fails when it is stale, `test_every_doc_row_names_a_test` "
           "when a row names no test.  A user error is one line on stderr, "
           "`PROG: error: FILE: ELEMENT: what is wrong`, with exit code 2 and no traceback "
           "(`--debug` keeps it).", ""]
    for title, rows in sections:
        out += [f"## {title}", "", "| input | what the user sees | exit | test |",
                "|---|---|---|---|"]
        out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
        out.append("")
    return "\n".join(out)


def test_doc_is_current():
    assert DOC.is_file(), "run: .venv/bin/python tests/test_robustness.py --write-doc"
    assert DOC.read_text() == render_doc(), \
        "docs/robustness.md is stale: run .venv/bin/python tests/test_robustness.py --write-doc"


def test_every_doc_row_names_a_test():
    rows = [line for line in DOC.read_text().splitlines()
            if line.startswith("| ") and not line.startswith("| input")]
    assert len(rows) > 100
    for row in rows:
        ref = row.rstrip(" |").rsplit("| ", 1)[1]
        file_name, test = ref.split("::")
        function = test.split("[")[0]
        source = (ROOT / "tests" / file_name).read_text()
        assert re.search(rf"^def {function}\(", source, re.M), row


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-doc"]:
        sys.exit("usage: python tests/test_robustness.py --write-doc")
    from renderer import fsutil

    fsutil.write_text(DOC, render_doc())
    print(f"wrote {DOC}")


# ----------------------------------------------------------------------------- slow: real runs

HOSTILE = "<img src=x onerror=alert(1)>"


def _files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


def _hostile_layout(tmp_path: Path) -> tuple[Path, Path]:
    """tmp/etc/x.dae and tmp/etc/<img …>.dae (copies of a bundled scene); the work folder
    tmp/a/b, from where the scene is `../../etc/x.dae`."""
    from renderer import fsutil

    etc = tmp_path / "etc"
    for name in ("x.dae", f"{HOSTILE}.dae"):
        fsutil.write_bytes(etc / name, SCENE.read_bytes())
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    return etc, work


@pytest.mark.slow
def test_names_from_inputs_stay_text_and_inside_out(tmp_path):
    """A submission `<img src=x onerror=alert(1)>.png` of the scene `../../etc/x.dae`,
    graded from a manifest, and both hostile names through harness.report: every file
    written lies under --out or the cache, and the HTML shows the names as text.  The
    student's name also holds a terminal title sequence: the verdict line shows it
    escaped."""
    from renderer.imageio import write_png8

    _, work = _hostile_layout(tmp_path)
    write_png8(work / f"{HOSTILE}.png", np.full((H, W, 3), 90, np.uint8))
    student = f"{HOSTILE}\x1b]0;pwned\x07"
    (work / "manifest.csv").write_text(f"file,scene,config,student\n{HOSTILE}.png,"
                                       f"../../etc/x.dae,{CONFIG} -m 1,{student}\n")
    before = _files(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "harness.grade", "--manifest", "manifest.csv",
                           "--out", "out", "--cache-dir", "../../cache", "--k", "3",
                           "--ref-spp", "16"], cwd=work, capture_output=True, text=True,
                          timeout=1800)
    assert proc.returncode in (0, 1, 3), proc.stderr
    assert _clean(proc.stdout) and "\\x1b]0;pwned\\x07" in proc.stdout, proc.stdout
    new = _files(tmp_path) - before
    assert new and all(p.is_relative_to(work / "out") or p.is_relative_to(tmp_path / "cache")
                       for p in new), sorted(map(str, new))
    assert all(p.resolve().is_relative_to(work / "out") for p in _files(work / "out"))
    html = (work / "out" / "index.html").read_text()
    assert HOSTILE not in html and "&lt;img src=x onerror=alert(1)&gt;" in html
    assert "../../etc/x.dae" in html
    row = json.loads((work / "out" / "grades.json").read_text())["submissions"][0]
    assert row["student"] == student and row["file"].endswith(f"{HOSTILE}.png")

    report = subprocess.run([sys.executable, "-m", "harness.report", "--preset", "ci",
                             "--scenes", "../../etc/x.dae", f"../../etc/{HOSTILE}.dae",
                             "--out", "report", "--cache", "../../cache", "--no-bench"],
                            cwd=work, capture_output=True, text=True, timeout=3600)
    assert report.returncode == 0, report.stderr[-2000:]
    new = _files(tmp_path) - before
    assert all(p.is_relative_to(work / "out") or p.is_relative_to(work / "report")
               or p.is_relative_to(tmp_path / "cache") for p in new), sorted(map(str, new))
    html = (work / "report" / "index.html").read_text()
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    for page in [*(work / "report").rglob("*.html"), *(work / "report").rglob("*.svg")]:
        assert HOSTILE not in page.read_text(), page
    assert not [p for p in new if set(p.name) & set("<>")], "a file is named after the input"


def _entries(cache: Path) -> dict[Path, int]:
    """Every cache entry (ours: NPZ, Mitsuba: EXR) with its inode."""
    return {p: p.stat().st_ino for p in [*cache.glob("ours/*.npz"),
                                         *cache.glob("reference/*.exr")]}


def _entries_whole(cache: Path) -> bool:
    from harness.mitsuba.reference import read_entry
    from harness.render_cache import RenderCache

    ours = RenderCache(cache / "ours")
    return (all(ours.get(p.stem) is not None for p in cache.glob("ours/*.npz"))
            and all(read_entry(p, p.stem) is not None for p in cache.glob("reference/*.exr")))


@pytest.mark.slow
def test_report_killed_midway_resumes_from_the_cache(tmp_path):
    """Report A; then A + B killed by SIGTERM once B's first entry is cached; then A + B
    again.  The kill leaves report A as it was and every cache entry whole; the last run
    re-renders nothing that was cached (every entry keeps its inode: read, not rewritten)
    and clears the killed run's partial folder."""
    from renderer import fsutil

    scenes = [tmp_path / "a.dae", tmp_path / "b.dae"]
    fsutil.write_bytes(scenes[0], SCENE.read_bytes())
    fsutil.write_bytes(scenes[1], (ROOT / "scenes" / "sun_lit.dae").read_bytes())
    cache, out = tmp_path / "cache", tmp_path / "report"
    cmd = [sys.executable, "-m", "harness.report", "--preset", "ci", "--cache", str(cache),
           "--out", str(out), "--no-bench", "--scenes"]
    first = subprocess.run(cmd + [str(scenes[0])], cwd=ROOT, capture_output=True, text=True,
                           timeout=3600, preexec_fn=_signals())
    assert first.returncode == 0, first.stderr[-2000:]
    report_a = {p: p.read_bytes() for p in _files(out)}
    entries_a = _entries(cache)

    proc = subprocess.Popen(cmd + [str(s) for s in scenes], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_signals())
    try:
        deadline = time.monotonic() + 3600
        while len(_entries(cache)) == len(entries_a) and proc.poll() is None:
            assert time.monotonic() < deadline, "the second run cached nothing"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) in (-signal.SIGTERM, 143)
    finally:
        proc.kill()
    assert {p: p.read_bytes() for p in _files(out)} == report_a
    assert _entries_whole(cache)
    killed = _entries(cache)
    assert len(killed) > len(entries_a)

    last = subprocess.run(cmd + [str(s) for s in scenes], cwd=ROOT, capture_output=True,
                          text=True, timeout=3600)
    assert last.returncode == 0, last.stderr[-2000:]
    after = _entries(cache)
    assert all(after.get(p) == ino for p, ino in killed.items()), "a cached entry was redone"
    assert not list(tmp_path.glob(".report.partial-*"))
    assert json.loads((out / "report.json").read_text())["summary"]["scenes"] == 2


@pytest.mark.parametrize("stop", [KeyboardInterrupt, "Terminated"])
def test_a_stop_inside_a_mitsuba_render_stops_as_itself(monkeypatch, stop):
    """Dr.Jit hands an exception raised in our Python integrator (a stop signal's, among
    them) back as the cause of a RuntimeError; harness.mitsuba.render re-raises the stop
    itself, so run_cli exits 130 or 143 instead of printing a traceback."""
    import harness.mitsuba as hm
    from renderer.cli import Terminated

    stop = Terminated if stop == "Terminated" else stop

    class FakeMitsuba:
        @staticmethod
        def render(scene, **kwargs):
            try:
                raise stop()
            except BaseException as err:
                raise RuntimeError("drjit.custom(...): error while performing a custom "
                                   "differentiable operation") from err

    monkeypatch.setattr(hm, "import_mitsuba", lambda: FakeMitsuba)
    with pytest.raises(stop):
        hm.render(None, spp=1)

    def other(scene, **kwargs):
        raise RuntimeError("a real error")

    monkeypatch.setattr(FakeMitsuba, "render", staticmethod(other))
    with pytest.raises(RuntimeError, match="a real error"):
        hm.render(None, spp=1)
