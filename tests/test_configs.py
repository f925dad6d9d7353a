"""Config ↔ command line, the Mitsuba meaning of a config, and what plan() leaves out."""

import numpy as np
import pytest

from harness.plan import has_interreflection, mitsuba_meaning, plan, reference_scene
from renderer.config import Config
from renderer.errors import UserError
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_POINT,
    MAT_DIFFUSE,
    CameraSpec,
    make_lights,
    make_materials,
    make_scene,
)

CAM = CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.1, 100.0)


def quad(z=0.0, s=1.0):
    a, b, c, d = ([-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z])
    return np.array([[a, b, c], [a, c, d]], float)


def scene_with(tris, lights):
    mats = make_materials([{"kind": MAT_DIFFUSE, "reflectance": (0.5, 0.5, 0.5)}])
    return make_scene(tri_vertices=tris, materials=mats, lights=make_lights(lights), camera=CAM)


POINT = {"kind": LIGHT_POINT, "radiance": (1, 1, 1), "position": (0, 0, 2)}
AREA = {"kind": LIGHT_AREA, "radiance": (1, 1, 1), "position": (0, 0, 2),
        "direction": (0, 0, -1), "dim_x": (0.5, 0, 0), "dim_y": (0, 0.5, 0)}


@pytest.mark.parametrize("text", [
    "-s 64 -l 4 -m 5 -r 120 90",
    "-s 16 -l 1 -m 3 -H -o 0 -r 32 24 --seed 7",
    "-s 1024 -l 1 -m 2 -a 64 0.05 --rr 0.35 -r 480 360",
])
def test_config_round_trips_through_the_command_line(text):
    cfg = Config.parse(text)
    assert Config.parse(str(cfg)) == cfg


def test_config_rejects_bad_flags_with_user_error():
    for bad in ("-s 0", "-m -1", "-a 64", "-a x 0.1", "--rr 1.5", "-q 3", "-r 10"):
        with pytest.raises(UserError):
            Config.parse(bad)


def test_mitsuba_meaning_follows_cs184_depth_convention():
    assert mitsuba_meaning(Config(max_depth=0)).depths == (1,)
    assert mitsuba_meaning(Config(max_depth=5)).depths == (6,)
    bounce = mitsuba_meaning(Config(max_depth=3, accumulate=False))
    assert bounce.depths == (4, 3) and bounce.is_difference
    assert mitsuba_meaning(Config(hemisphere=True)).hittable_lights_only


def test_hemisphere_reference_scene_keeps_only_hittable_lights():
    s = scene_with(quad(), [POINT, AREA])
    ref = reference_scene(s, Config(hemisphere=True))
    assert len(ref.lights) == 1 and ref.lights.kind[0] == LIGHT_AREA
    assert len(reference_scene(s, Config()).lights) == 2


def test_plan_leaves_out_what_a_lone_point_lit_plane_does_not_need():
    p = plan(scene_with(quad(), [POINT]))
    assert "light_sample_sweep" in p.left_out and "hemisphere_sweep" in p.left_out
    assert "multi_bounce_sweep" in p.left_out and "zero_bounce_sweep" in p.left_out
    assert "direct_hemisphere" in p.names() and "depth_3" not in p.names()


def test_plan_of_an_area_lit_box_has_every_family():
    box = np.concatenate([quad(0.0), quad(1.0)[:, ::-1]])  # two facing planes
    p = plan(scene_with(box, [AREA]), Config(spp=64))
    for name in ("zero_bounce", "direct_light", "direct_hemisphere", "light_samples_64",
                 "depth_5", "bounce_3", "depth_100_rr", "adaptive"):
        assert name in p.names()
    assert not {"light_sample_sweep", "multi_bounce_sweep", "zero_bounce_sweep"} & set(p.left_out)


def test_plan_of_a_scene_whose_lights_emit_nothing_is_zero_bounce_only():
    box = np.concatenate([quad(0.0), quad(1.0)[:, ::-1]])
    p = plan(scene_with(box, [{**AREA, "radiance": (0, 0, 0)}]), Config(spp=64))
    assert p.names() == ["zero_bounce"]
    assert "radiance is 0" in p.why_not("depth_5")
    assert "depth_5" in plan(scene_with(box, [AREA]), Config(spp=64)).names()


def test_interreflection_probe():
    assert not has_interreflection(scene_with(quad(), [POINT]))
    assert has_interreflection(scene_with(np.concatenate([quad(0.0), quad(1.0)]), [POINT]))


def test_plan_leaves_out_hemisphere_sampling_of_a_tiny_light():
    box = np.concatenate([quad(0.0), quad(1.0)[:, ::-1]])
    tiny = {**AREA, "dim_x": (0.01, 0, 0), "dim_y": (0, 0.01, 0)}
    p = plan(scene_with(box, [tiny]), Config(spp=64))
    assert "direct_hemisphere" not in p.names()
    assert "hits per pixel" in p.why_not("direct_hemisphere")
    assert "direct_hemisphere" in plan(scene_with(box, [AREA]), Config(spp=64)).names()
