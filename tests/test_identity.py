"""One content-only identity for every cache (harness.identity): a scene copied to another
folder, under another name, is the same scene to our render cache, the Mitsuba reference
cache, the grader's calibrations and the report's output cache; a change of content is
not."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from harness import identity
from harness.grade.calibrate import calibrate, calibration_key, replicate_seeds
from harness.mitsuba.reference import reference, reference_export
from harness.plan import reference_config
from harness.render_cache import RenderCache
from harness.report.outputs import OutputCache
from renderer.camera import place
from renderer.collada import load
from renderer.config import Config
from scenes.make_scenes import SCENES_DIR

SCENE = SCENES_DIR / "point_lit.dae"
CONFIG = Config(spp=4, max_depth=1, width=8, height=6)


@pytest.fixture
def two_copies(tmp_path) -> tuple[Path, Path]:
    a, b = tmp_path / "one" / "scene.dae", tmp_path / "elsewhere" / "deeper" / "copy.dae"
    for p in (a, b):
        p.parent.mkdir(parents=True)
        shutil.copyfile(SCENE, p)
    return a, b


def test_every_cache_key_ignores_where_the_scene_lies(two_copies, tmp_path):
    sa, sb = (load(p) for p in two_copies)
    assert sa.source != sb.source
    assert identity.scene_digest(sa) == identity.scene_digest(sb)
    cam_a, cam_b = place(sa, 8, 6), place(sb, 8, 6)
    ours = RenderCache(tmp_path / "ours")
    assert ours.key(sa, CONFIG, camera=cam_a) == ours.key(sb, CONFIG, camera=cam_b)
    rc = reference_config(CONFIG, 16)
    assert reference_export(sa, cam_a, rc)[2] == reference_export(sb, cam_b, rc)[2]
    seeds = replicate_seeds(3)
    assert calibration_key(sa, CONFIG, seeds) == calibration_key(sb, CONFIG, seeds)
    outputs = OutputCache(tmp_path / "report", {"salt": 0})
    payload = {"scene": identity.scene_digest(sa)}
    assert outputs.key(payload) == outputs.key({"scene": identity.scene_digest(sb)})


def test_a_reference_and_a_calibration_made_from_one_copy_are_found_from_the_other(
        two_copies, tmp_path):
    sa, sb = (load(p) for p in two_copies)
    cache = tmp_path / "reference"
    rc = reference_config(CONFIG, 8)
    first = reference(sa, place(sa, 8, 6), rc, cache_dir=cache)
    again = reference(sb, place(sb, 8, 6), rc, cache_dir=cache)
    assert first.stats["cache"] == "miss" and again.stats["cache"] == "hit"
    assert np.array_equal(first.mean, again.mean)
    made = calibrate(sa, CONFIG, k=3, cache_dir=cache)
    found = calibrate(sb, CONFIG, k=3, cache_dir=cache)
    assert made.cache == "miss" and found.cache == "hit"
    assert np.array_equal(made.replicates, found.replicates)


def test_content_changes_the_identity(two_copies):
    scene = load(two_copies[0])
    brighter = dataclasses.replace(scene, lights=dataclasses.replace(
        scene.lights, radiance=scene.lights.radiance * 1.01))
    moved = dataclasses.replace(scene, tri_vertices=scene.tri_vertices + 1e-9)
    renamed = dataclasses.replace(scene, mesh_names=[f"{n}_" for n in scene.mesh_names])
    digests = {identity.scene_digest(s) for s in (scene, brighter, moved, renamed)}
    assert len(digests) == 4
