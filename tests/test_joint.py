"""One pass, several configs (renderer.render.render_joint): each result is bit for bit
what `render` makes of its config alone.

The grader leans on this: it calibrates a submission against both truths, and an adaptive
one together with the fixed-spp replicates its stopping bias comes from, in one pass, and
caches each result under its own config's key as if it had been rendered alone.  The scene
has everything the two semantics weight differently: an area light (the starter code's
pdf, its (L/A)·cos θ to rays that hit it), a point light, an emissive triangle (which the
course's code does not light with), a mirror and a glass sphere (delta bounces, the
course's refraction scale), and depths where the staff roulette and the stopping rules act.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_analytic import SPEC, box_walls, look_at, quad

from renderer.accel import build_accel
from renderer.config import Config
from renderer.render import pass_key, render, render_joint
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_POINT,
    MAT_DIFFUSE,
    MAT_EMISSION,
    MAT_GLASS,
    MAT_MIRROR,
    make_lights,
    make_materials,
    make_scene,
)
from renderer.semantics import COURSE, PHYSICAL

CAMERA = look_at((0, 0, 3.2), (0, 0, 0), 24, 18, hfov=45)


@pytest.fixture(scope="module")
def box():
    tris, mat = box_walls(right=0)
    tris.append(quad((0.99, 0.3, 0.0), (0, 0, 0.2), (0, 0.2, 0))[0])  # on the right wall
    mat.append(2)
    mats = make_materials([
        {"kind": MAT_DIFFUSE, "reflectance": (0.7, 0.7, 0.7)},
        {"kind": MAT_DIFFUSE, "reflectance": (0.7, 0.2, 0.2)},
        {"kind": MAT_EMISSION, "emission": (3.0, 2.0, 1.0)},
        {"kind": MAT_MIRROR, "reflectance": (0.9, 0.9, 0.9)},
        {"kind": MAT_GLASS, "reflectance": (1.0, 1.0, 1.0),
         "transmittance": (1.0, 1.0, 1.0), "ior": 1.5}])
    lights = make_lights([
        {"kind": LIGHT_AREA, "radiance": (4.0,) * 3, "position": (0, 0.98, 0),
         "direction": (0, -1, 0), "dim_x": (0.6, 0, 0), "dim_y": (0, 0, 0.5)},
        {"kind": LIGHT_POINT, "radiance": (0.3,) * 3, "position": (-0.5, 0.5, 0.5)}])
    scene = make_scene(tri_vertices=np.array(tris), tri_material=np.array(mat),
                       sphere_center=np.array([[0.4, -0.6, 0.1], [-0.4, -0.6, -0.3]]),
                       sphere_radius=np.array([0.35, 0.35]),
                       sphere_material=np.array([3, 4]), materials=mats, lights=lights,
                       camera=SPEC)
    return scene, build_accel(scene)


def _members(base: Config) -> list[Config]:
    """Every semantics with and without adaptive sampling (course first: its estimator
    is then the kernel's estimator 0, physical's estimator 1)."""
    adaptive = {"adaptive_batch": 4, "adaptive_tol": 0.2}
    return [base.with_(semantics=COURSE, **adaptive), base.with_(semantics=COURSE),
            base.with_(semantics=PHYSICAL), base.with_(semantics=PHYSICAL, **adaptive)]


BASE = Config(width=24, height=18, spp=24, light_samples=2, seed=3)


@pytest.mark.parametrize("changes", [
    {"max_depth": 1}, {"max_depth": 5}, {"max_depth": 3, "accumulate": False},
    {"max_depth": 2, "hemisphere": True}, {"max_depth": 0},
    {"max_depth": 4, "mistake": "rr_not_divided"}],
    ids=["m1", "m5", "o0_m3", "H_m2", "m0", "rr_not_divided"])
def test_joint_pass_is_each_render_alone(box, changes):
    scene, acc = box
    configs = _members(BASE.with_(**changes))
    joint = render_joint(scene, configs, accel=acc, camera=CAMERA)
    for cfg, got in zip(configs, joint, strict=True):
        alone = render(scene, cfg, accel=acc, camera=CAMERA)
        np.testing.assert_array_equal(got.sum, alone.sum, err_msg=str(cfg))
        np.testing.assert_array_equal(got.sum_sq, alone.sum_sq, err_msg=str(cfg))
        np.testing.assert_array_equal(got.count, alone.count, err_msg=str(cfg))
        assert got.extra.keys() == alone.extra.keys()
        for name, image in alone.extra.items():
            np.testing.assert_array_equal(got.extra[name], image, err_msg=f"{cfg}: {name}")
    # the members really differ: the truths (area light, emissive mesh) and the early stop
    course_ad, course, physical, physical_ad = (r.mean for r in joint)
    assert not np.array_equal(course, physical)
    if changes["max_depth"] >= 1:
        assert not np.array_equal(course_ad, course)
        assert not np.array_equal(physical_ad, physical)


def test_joint_pass_costs_little_more_than_one(box):
    """The second semantics shares every ray: the pass traces what the longer of the two
    estimators' paths needs, never the rays of two renders."""
    scene, acc = box
    cfg = BASE.with_(max_depth=1)
    one = render(scene, cfg, accel=acc, camera=CAMERA).stats
    both = render_joint(scene, [cfg, cfg.with_(semantics=COURSE)], accel=acc,
                        camera=CAMERA)[0].stats
    for rays in ("camera_rays", "shadow_rays", "bounce_rays"):
        assert both[rays] == one[rays]
    assert both["joint"] == 2


def test_configs_that_differ_elsewhere_are_refused(box):
    scene, acc = box
    with pytest.raises(ValueError, match="only in semantics and adaptive"):
        render_joint(scene, [BASE, BASE.with_(spp=8)], accel=acc, camera=CAMERA)
    assert pass_key(BASE.with_(semantics=COURSE, adaptive_batch=32)) == pass_key(BASE)
