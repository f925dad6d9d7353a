"""Part 1 debug image: pixel colours of `--shading normals` are n·½ + ½ of the true
normals, checked where the normal is known analytically (a sphere's centre pixel faces
the camera; the back wall's normal is +z)."""

import numpy as np

from renderer.camera import place
from renderer.collada import load
from renderer.config import Config
from renderer.render import render
from scenes.make_scenes import SCENES_DIR

W, H = 480, 360  # the -r the course uses; smaller sizes narrow the view (renderer.camera)


def _normals_image():
    scene = load(SCENES_DIR / "cornell_spheres.dae")
    result = render(scene, Config(spp=1, width=W, height=H), shading="normals")
    return scene, place(scene, W, H), result.mean * 2 - 1


def _pixel_of(camera, point):
    """Row (top first) and column of the pixel a world point projects into."""
    local = camera.c2w.T @ (np.asarray(point) - camera.position)
    th, tv = camera.tan_half()
    x = (local[0] / -local[2] / th + 1) / 2
    y = (local[1] / -local[2] / tv + 1) / 2
    return int((1 - y) * H), int(x * W)


def test_sphere_centre_pixel_faces_the_camera():
    scene, cam, n = _normals_image()
    for centre, radius in zip(scene.sphere_center, scene.sphere_radius, strict=True):
        row, col = _pixel_of(cam, centre)
        to_cam = cam.position - centre
        expected = to_cam / np.linalg.norm(to_cam)
        # the pixel's ray hits the sphere within a pixel's footprint of the centre line
        footprint = 2 * np.linalg.norm(to_cam) * cam.tan_half()[1] / H / radius
        assert np.linalg.norm(n[row, col] - expected) < 2 * footprint + 1e-3


def test_back_wall_pixel_faces_forward_and_floor_faces_up():
    _, cam, n = _normals_image()
    row, col = _pixel_of(cam, (0.0, 1.2, -1.0))  # back wall above the spheres
    assert np.allclose(n[row, col], (0, 0, 1), atol=1e-6)
    row, col = _pixel_of(cam, (0.0, 0.0, 0.8))  # floor near the open side
    assert np.allclose(n[row, col], (0, 1, 0), atol=1e-6)
