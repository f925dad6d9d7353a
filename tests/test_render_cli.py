"""`python -m renderer`: the files it writes, and one-line errors with exit status 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from renderer.__main__ import main, rate_path
from renderer.cli import run_cli
from renderer.imageio import read_exr, read_png

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "cornell_spheres.dae"
ROOT = Path(__file__).resolve().parents[1]


def _run(argv, capsys):
    code = run_cli(main, argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_writes_png_exr_and_summary(tmp_path, capsys):
    png, exr = tmp_path / "out.png", tmp_path / "out.exr"
    code, out, err = _run([str(SCENE), "-s", "2", "-m", "1", "-r", "32", "24", "-f", str(png),
                           "--exr", str(exr), "--seed", "3"], capsys)
    assert code == 0, err
    assert read_png(png).shape == (24, 32, 3)
    hdr = read_exr(exr)
    assert hdr.shape[:2] == (24, 32) and np.all(np.isfinite(hdr))
    assert not rate_path(png).exists()  # no adaptive sampling, no rate image
    lines = out.strip().splitlines()
    assert len(lines) == 1 and "M rays/s" in lines[0] and str(png) in lines[0]


def test_adaptive_writes_the_rate_image(tmp_path, capsys):
    png = tmp_path / "a.png"
    code, _, err = _run([str(SCENE), "-s", "8", "-a", "4", "0.5", "-r", "16", "12",
                         "-f", str(png)], capsys)
    assert code == 0, err
    rate = read_png(tmp_path / "a_rate.png")
    assert rate.shape == (12, 16, 3)
    assert rate[..., 1].max() > 0 or rate[..., 0].max() > 0  # not all blue: some went on


def test_normal_shading(tmp_path, capsys):
    png = tmp_path / "n.png"
    code, _, err = _run([str(SCENE), "--shading", "normals", "-r", "16", "12", "-f", str(png)],
                        capsys)
    assert code == 0, err
    assert read_png(png).std() > 0


@pytest.mark.parametrize("argv", [
    ["-s", "0"],
    ["-m", "-1"],
    ["-a", "32"],
    ["--rr", "1.5"],
    ["--bogus"],
    ["--shading", "depth"],
])
def test_bad_flags_are_one_line_and_exit_2(argv, capsys):
    code, out, err = _run([str(SCENE), *argv], capsys)
    assert code == 2
    assert out == "" and len(err.strip().splitlines()) == 1 and "error" in err


def test_missing_scene_is_one_line_and_exit_2(tmp_path, capsys):
    code, _, err = _run([str(tmp_path / "nope.dae"), "-f", str(tmp_path / "x.png")], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


def test_module_entry_point(tmp_path):
    """The real `python -m renderer` process: a bad flag gives one line and status 2."""
    p = subprocess.run([sys.executable, "-m", "renderer", str(SCENE), "-s", "zero"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("renderer: error")
