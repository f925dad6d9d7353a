"""The binary's camera for CBspheres_lambertian, derived here by hand from the file's numbers
and compared with renderer.collada + renderer.camera.place."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import cs184_scene

from renderer import camera, collada

# From CBspheres_lambertian.dae, by hand:
#  * walls span Blender x, y ∈ [−1, 1], z ∈ [0, 1.5] (Z_UP) → Y-up box [−1,1]×[0,1.5]×[−1,1];
#    the spheres (radius .3) lie inside, so this is the objects' bbox;
#  * camera node matrix rows (−1 0 0 0)(0 0 1 3)(0 1 0 0): T·(0,0,−1,1) = (0, 2, 0), which
#    Z_UP turns into (0, 0, 2): the view direction is +z;
#  * xfov 49.13434°, aspect_ratio 1.333333.
XFOV, ASPECT = 49.13434, 1.333333
EXTENT = np.array([2.0, 1.5, 2.0])
CENTROID = np.array([0.0, 0.75, 0.0])
DISTANCE = 2 * 1.5 * np.linalg.norm(EXTENT) / 2  # Camera::place: 2 × canonical distance
T_V_FILE = math.tan(math.radians(XFOV / 2)) / ASPECT  # tan(vfov/2) from xfov and aspect
# 800×600 configuration: 4/3 > 1.333333, so vFov is kept and screenDist = 300 / tan(vfov/2).
SCREEN_DIST = 300 / T_V_FILE


def fov(pixels: float) -> float:
    return 2 * math.degrees(math.atan(pixels / 2 / SCREEN_DIST))


@pytest.fixture(scope="module")
def scene():
    return collada.load(cs184_scene("CBspheres_lambertian"))


def test_hand_derivation_gives_the_issue_numbers():
    assert abs(DISTANCE - 4.802) < 5e-4
    assert fov(360) == pytest.approx(23.25, abs=5e-3)


@pytest.mark.parametrize("width, height", [(480, 360), (360, 480)])
def test_camera_follows_the_binary(scene, width, height):
    cam = camera.place(scene, width, height)
    np.testing.assert_allclose(cam.position, CENTROID + [0, 0, DISTANCE], atol=1e-5)
    np.testing.assert_allclose(cam.forward, [0, 0, -1], atol=1e-7)
    np.testing.assert_allclose(cam.up, [0, 1, 0], atol=1e-7)
    assert cam.vfov == pytest.approx(fov(height), abs=1e-4)
    assert cam.hfov == pytest.approx(fov(width), abs=1e-4)


def test_landscape_numbers(scene):
    cam = camera.place(scene, 480, 360)
    np.testing.assert_allclose(cam.position, [0, 0.75, 4.802], atol=5e-4)
    assert cam.vfov == pytest.approx(23.25, abs=5e-3)


def test_portrait_swaps_the_fov_axes(scene):
    land, port = camera.place(scene, 480, 360), camera.place(scene, 360, 480)
    assert port.vfov == pytest.approx(land.hfov) and port.hfov == pytest.approx(land.vfov)
    np.testing.assert_allclose(port.position, land.position)
