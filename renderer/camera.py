"""The CS184 binary's camera: placement, field of view, and the sensor convention.

Run headless with `-r W H`, the binary ignores where the COLLADA camera node sits.  It
configures the camera for an 800×600 window, places it on the objects' bounding box
(`Application::load` → `Camera::place`), then resizes the screen to W×H
(`Camera::set_screen_size`), which keeps screenDist and so narrows or widens the view.
This module is the one place that knows that; every renderer and the Mitsuba export call it.

Sensor convention (`Camera::generate_ray`): for normalized image coordinates (x, y) in
[0,1]², y growing upward (buffer row 0 is the bottom row of the PNG), the camera-space
direction is ((2x−1)·tan(hFov/2), (2y−1)·tan(vFov/2), −1), then c2w, then normalized.
Our images are stored top row first (renderer.result), so image row i, column j with an
in-pixel offset (u, v) ∈ [0,1)² maps to x = (j + u)/W, y = (H − 1 − i + v)/H.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from renderer.scene import CameraSpec, Scene

CONFIG_WIDTH, CONFIG_HEIGHT = 800, 600  # the window the binary configures the camera for
EPS_F = 0.00001  # CGL's EPS_F, nudging phi off the poles


@dataclass(frozen=True)
class Camera:
    """A placed camera for a W×H image.

    c2w columns are the camera's x (right), y (up) and z (towards the viewer; the camera
    looks along −z).  hfov/vfov in degrees.
    """

    position: np.ndarray
    c2w: np.ndarray
    hfov: float
    vfov: float
    nclip: float
    fclip: float
    width: int
    height: int
    target: np.ndarray

    @property
    def forward(self) -> np.ndarray:
        return -self.c2w[:, 2]

    @property
    def up(self) -> np.ndarray:
        return self.c2w[:, 1]

    def tan_half(self) -> tuple[float, float]:
        return math.tan(math.radians(self.hfov) / 2), math.tan(math.radians(self.vfov) / 2)

    def ray_directions(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """World-space unit ray directions for normalized image coordinates (y up)."""
        th, tv = self.tan_half()
        d = np.stack([(2 * x - 1) * th, (2 * y - 1) * tv, -np.ones_like(x)], axis=-1)
        w = d @ self.c2w.T
        return w / np.linalg.norm(w, axis=-1, keepdims=True)


def configured_fov(spec: CameraSpec, width: int, height: int) -> tuple[float, float, float]:
    """`Camera::configure`: widen whichever fov is too narrow for width/height; returns
    (hfov, vfov, screenDist) in degrees and pixels."""
    hfov, vfov = spec.hfov, spec.vfov
    ar1 = math.tan(math.radians(hfov) / 2) / math.tan(math.radians(vfov) / 2)
    ar = width / height
    if ar1 < ar:
        hfov = 2 * math.degrees(math.atan(math.tan(math.radians(vfov) / 2) * ar))
    elif ar1 > ar:
        vfov = 2 * math.degrees(math.atan(math.tan(math.radians(hfov) / 2) / ar))
    screen_dist = height / (2.0 * math.tan(math.radians(vfov) / 2))
    return hfov, vfov, screen_dist


def place(scene: Scene, width: int, height: int) -> Camera:
    """The camera the binary renders `scene` with at `-r width height`."""
    spec = scene.camera
    _, _, screen_dist = configured_fov(spec, CONFIG_WIDTH, CONFIG_HEIGHT)
    hfov = 2 * math.degrees(math.atan(width / (2 * screen_dist)))
    vfov = 2 * math.degrees(math.atan(height / (2 * screen_dist)))

    lo, hi = scene.bbox()
    target = (lo + hi) / 2
    extent = hi - lo
    canonical = float(np.linalg.norm(extent)) / 2 * 1.5
    r = min(max(canonical * 2, canonical / 10), canonical * 20)  # Camera::place clamps r

    c = np.asarray(spec.view_dir, dtype=np.float64)
    phi = math.acos(max(-1.0, min(1.0, c[1])))
    theta = math.atan2(c[0], c[2])
    if math.sin(phi) == 0:
        phi += EPS_F
    sin_phi = math.sin(phi)
    to_cam = np.array([r * sin_phi * math.sin(theta), r * math.cos(phi),
                       r * sin_phi * math.cos(theta)])
    up = np.array([0.0, 1.0 if sin_phi > 0 else -1.0, 0.0])
    x_dir = np.cross(up, to_cam)
    x_dir /= np.linalg.norm(x_dir)
    y_dir = np.cross(to_cam, x_dir)
    y_dir /= np.linalg.norm(y_dir)
    c2w = np.stack([x_dir, y_dir, to_cam / np.linalg.norm(to_cam)], axis=1)
    return Camera(
        position=target + to_cam, c2w=c2w, hfov=hfov, vfov=vfov,
        nclip=float(spec.nclip), fclip=float(spec.fclip),
        width=int(width), height=int(height), target=target,
    )
