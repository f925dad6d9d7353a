"""The two ground truths in the grader (`--truth course|physical|both`): the course binary's
own renders are consistent with the course truth and biased against physics, with the cause
named; a correct physical render is the reverse; under the course truth a depth-4 render
submitted as depth 5 and a 3% darker copy are biased.

The staff renders are the course's files in ../shared/cs184-staff-renders (real outputs of
the staff binary at its default flags, i.e. adaptively sampled); a test skips where they are
absent.  The rest renders its submissions with our renderer on a bundled area-lit scene.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import CS184_DIR

from harness.grade.__main__ import main, parse_config
from renderer.cli import run_cli
from renderer.collada import load
from renderer.config import Config
from renderer.errors import UserError
from renderer.imageio import write_png
from renderer.render import render
from scenes.make_scenes import SCENES_DIR

STAFF = Path(__file__).resolve().parents[2] / "shared" / "cs184-staff-renders"
# (file, scene below CS184_DIR, the flags it was rendered with), one per kind of light
STAFF_CASES = {
    "point": ("CBempty_s64_l16_m1.png", "sky/CBempty.dae", "-s 64 -l 16 -m 1 -r 480 360"),
    "directional": ("cow_s64_l1_m1.png", "meshedit/cow.dae", "-s 64 -l 1 -m 1 -r 480 360"),
}
SCENE = SCENES_DIR / "cornell_spheres.dae"
FLAGS = "-s 16 -l 2 -m 5 -r 64 48"


def _grade(tmp_path: Path, capsys, files: list[Path], scene: Path, flags: str,
           cache: Path, *extra: str) -> tuple[int, list[dict], str]:
    out = tmp_path / "out"
    rc = run_cli(main, ["--scene", str(scene), "--config", flags, "--cache-dir", str(cache),
                        "--out", str(out), *extra, *map(str, files)])
    lines = capsys.readouterr().out
    data = json.loads((out / "grades.json").read_text())
    return rc, data["submissions"], lines


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("truth-cache")


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(STAFF_CASES))
def test_staff_render_is_the_course_truth_and_not_physics(case, tmp_path, capsys, cache):
    name, scene, flags = STAFF_CASES[case]
    png, path = STAFF / name, CS184_DIR / scene
    if not (png.is_file() and path.is_file()):
        pytest.skip(f"the staff render {png} or its scene {path} is not here")
    rc, (row,), line = _grade(tmp_path, capsys, [png], path, flags, cache, "--k", "8")
    course, physical = row["grades"]["course"]["grade"], row["grades"]["physical"]["grade"]
    assert course["verdict"] == "consistent", course["summary"]
    assert physical["verdict"] == "biased", physical["summary"]
    # the binary's default adaptive sampling: +3% flat in radiance (the clipped image shows
    # less: a clipped pixel cannot be brighter), and the grader says so
    whole = physical["regions"]["whole"]
    assert 0.02 < whole["radiance_bias"] < 0.045, physical["summary"]
    assert whole["relative_bias"] <= whole["radiance_bias"]
    assert physical["cause"]["name"] == "course_code"
    assert "adaptive sampling" in physical["cause"]["text"]
    assert rc == 0 and row["grade"] == course  # the exit code follows the course truth
    assert "course: consistent" in line and "physical: biased" in line


@pytest.fixture(scope="module")
def renders():
    """Our renders of the bundled area-lit scene: the course estimator as the binary runs
    it (adaptive by default), the course estimator one bounce short, and physics."""
    scene = load(SCENE)
    course = parse_config(FLAGS, "course")
    assert course.adaptive  # no -a: the binary's default
    physical = parse_config(FLAGS, "physical")
    return {"course": render(scene, course.with_(seed=77)).mean,
            "course_m4": render(scene, course.with_(max_depth=4, seed=78)).mean,
            "physical": render(scene, physical.with_(seed=79)).mean}


def test_course_render_of_an_area_lit_scene_names_the_starter_code(renders, tmp_path,
                                                                    capsys, cache):
    write_png(tmp_path / "course.png", renders["course"])
    rc, (row,), _ = _grade(tmp_path, capsys, [tmp_path / "course.png"], SCENE, FLAGS, cache,
                           "--k", "8")
    physical = row["grades"]["physical"]["grade"]
    assert row["grades"]["course"]["grade"]["verdict"] == "consistent"
    assert physical["verdict"] == "biased" and physical["cause"]["name"] == "course_code"
    assert "area-light pdf" in physical["cause"]["text"]
    assert rc == 0


def test_physical_render_is_biased_under_course_with_the_pdf_corrected(renders, tmp_path,
                                                                       capsys, cache):
    write_png(tmp_path / "physical.png", renders["physical"])
    rc, (row,), _ = _grade(tmp_path, capsys, [tmp_path / "physical.png"], SCENE, FLAGS,
                           cache, "--k", "8")
    course = row["grades"]["course"]["grade"]
    assert course["verdict"] == "biased" and course["cause"]["name"] == "physical"
    assert "corrected" in course["cause"]["text"]
    assert row["grades"]["physical"]["grade"]["verdict"] == "consistent"
    assert rc == 1  # biased against the course truth, which the exit code follows
    rc, (row,), _ = _grade(tmp_path, capsys, [tmp_path / "physical.png"], SCENE, FLAGS,
                           cache, "--k", "8", "--truth", "physical")
    assert rc == 0 and set(row["grades"]) == {"physical"}


def test_course_truth_rejects_one_bounce_too_few_and_a_darker_copy(renders, tmp_path,
                                                                    capsys, cache):
    write_png(tmp_path / "m4.png", renders["course_m4"])
    write_png(tmp_path / "dark.png", 0.97 * renders["course"])
    rc, rows, _ = _grade(tmp_path, capsys, [tmp_path / "m4.png", tmp_path / "dark.png"],
                         SCENE, FLAGS, cache, "--k", "8", "--truth", "course")
    m4, dark = (r["grades"]["course"]["grade"] for r in rows)
    assert m4["verdict"] == "biased" and m4["regions"]["whole"]["relative_bias"] < 0
    assert dark["verdict"] == "biased" and dark["regions"]["whole"]["relative_bias"] < 0
    assert rc == 1


def test_a_config_naming_its_own_semantics_is_refused():
    with pytest.raises(UserError, match="--truth"):
        parse_config("-s 4 --semantics physical", "course")
    assert parse_config("-s 64 -a 64 0", "course") == Config(spp=64, semantics="course")


def test_unknown_truth_is_one_line_exit_2(tmp_path, capsys):
    rc = run_cli(main, ["--truth", "staff", "--scene", str(SCENE), "--config", FLAGS, "x.png"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--truth" in err[0] and "invalid choice" in err[0]
