"""The homework's known mistakes, each a named variant of the correct estimator.

A grader that only says "biased +12%, lower-left" leaves the student to guess; one that says
"this looks like the cosine term missing from the direct-lighting estimate" names the bug.
To name it, the grader needs what each bug renders, so each is implemented here as a switch
of the one estimator: `python -m renderer … --mistake NAME` (`--mistake help` lists them),
`Config.mistake` in code, so a mistake is part of every config's key and every cache keeps
it apart from the correct render.

Each mistake is registered by a function whose docstring says which homework function it
belongs to and what it does to the image, and which returns whether it changes the expected
image of `config` on `scene`, seen through a camera, at all (the grader fits only those).
A mistake that is a correct render of another config (max depth off by one) says which
(`equivalent`), so the grader can take that config's Mitsuba reference instead of
rendering the mistake.

The kernels (renderer.integrator, renderer.render) test the integer `code` of the one
mistake switched on, 0 when none: a compare of a register per site, with no extra memory
traffic, and the correct estimator's arithmetic unchanged: a correct render is bit for
bit what it was before the catalogue existed, in the same time (README, "Known
mistakes").  Depth mistakes change only the depth the kernel is given.  This module is
the catalogue only (no numba), so that Config can check a name without loading kernels.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from renderer.camera import Camera, place
from renderer.scene import LIGHT_AREA, Scene
from renderer.semantics import COURSE


class Config(Protocol):
    """What the catalogue reads of a renderer.config.Config (which imports this module to
    check a name, so it cannot import that class back)."""

    spp: int
    light_samples: int
    max_depth: int
    accumulate: bool
    roulette: float
    hemisphere: bool
    width: int
    height: int
    semantics: str

    def with_(self, **changes) -> Config: ...

NONE = 0
NO_COS = 1
NO_PDF = 2
HEMISPHERE_PDF_PI = 3
NO_NS_AREA = 4
DIVIDE_BY_LIGHTS = 5
DOUBLE_EMISSION = 6
RR_NOT_DIVIDED = 7
DEPTH_MINUS_ONE = 8
DEPTH_PLUS_ONE = 9
NO_ZERO_BOUNCE = 10
NO_JITTER = 11
FLIPPED = 12
BVH_FIRST_HIT = 13
NO_SHADOW_EPS = 14


@dataclass(frozen=True)
class Mistake:
    """One catalogued mistake: its name and kernel code, the homework function it sits
    in, what it does to the image (the registering function's docstring), where it changes
    the expected image, and the correct config it equals, if any."""

    name: str
    code: int
    function: str
    doc: str
    changes: Callable[[Scene, Config, Camera], bool]
    equivalent: Callable[[Config], Config] | None = None

    def applies(self, scene: Scene, config: Config, camera: Camera | None = None) -> bool:
        """Whether the mistake changes the expected image of `config` on `scene` seen
        through `camera`: the one the render actually uses, which is the binary's for that
        -r (renderer.camera.place, the default) for a submission, but a preset's view
        (harness.plan.Preset.view: the 480×360 field of view at fewer pixels) in the
        report and the gates, and the two differ in what is in view."""
        return self.changes(scene, config,
                            camera or place(scene, config.width, config.height))

    @property
    def summary(self) -> str:
        """The docstring's first sentence: what `--mistake help` and the grader print."""
        return self.doc.split("\n\n")[0].replace("\n", " ")


CATALOGUE: dict[str, Mistake] = {}


def _register(code: int, function: str, equivalent: Callable[[Config], Config] | None = None):
    def register(changes: Callable[[Scene, Config, Camera], bool]
                 ) -> Callable[[Scene, Config, Camera], bool]:
        CATALOGUE[changes.__name__] = Mistake(changes.__name__, code, function,
                                              inspect.cleandoc(changes.__doc__), changes,
                                              equivalent)
        return changes
    return register


def _direct(config: Config) -> bool:
    """Whether a direct-light estimate is added somewhere (m ≥ 1, and -o 0 keeps one)."""
    return config.max_depth >= 1


def _area_like(scene: Scene) -> bool:
    return scene.has_light(LIGHT_AREA)


def _emitters_in_view(scene: Scene, config: Config, camera: Camera) -> bool:
    """Whether a camera ray of `config` can hit something that emits: an area light's
    parallelogram, or (physical semantics only: the course's code gives emissive meshes no
    emission) an emissive triangle, projected into the view of `camera` (the render's own,
    Mistake.applies).

    Conservative: occlusion is ignored, an emitter is in view when the bounding box of its
    projected corners overlaps the image (a convex polygon in front of the camera projects
    inside that box), and one with a corner on or behind the camera plane counts as in
    view.  The binary's -r narrows the view about its centre, so a small view can leave
    the ceiling light out (the quick mistakes bench's -r 120 90 of the Cornell scenes),
    and then a mistake in what the camera ray sees of an emitter changes no pixel; the
    presets' view (480×360's field of view at 128×96) keeps it in."""
    polygons = []
    lights = scene.lights
    for i in np.flatnonzero(lights.kind == LIGHT_AREA):
        c, dx, dy = lights.position[i], lights.dim_x[i], lights.dim_y[i]
        polygons.append(np.array([c + sx * dx + sy * dy
                                  for sx in (-0.5, 0.5) for sy in (-0.5, 0.5)]))
    if config.semantics != COURSE and scene.n_triangles:
        emissive = np.isin(scene.tri_material, scene.emissive_material_ids())
        polygons.extend(scene.tri_vertices[emissive])
    if not polygons:
        return False
    th, tv = camera.tan_half()
    for corners in polygons:
        local = (corners - camera.position) @ camera.c2w  # camera space: x right, y up, −z ahead
        depth = -local[:, 2]
        if (depth <= 0).any():
            return True
        x, y = local[:, 0] / depth, local[:, 1] / depth
        if x.min() <= th and x.max() >= -th and y.min() <= tv and y.max() >= -tv:
            return True
    return False


@_register(NO_COS, "estimate_direct_lighting_importance / _hemisphere")
def no_cos(scene: Scene, config: Config, camera: Camera) -> bool:
    """The cos θ of the incoming direction is missing from the direct-lighting sum.

    Each light sample adds f·L/pdf instead of f·L·cos θ/pdf, so direct light is too bright
    by 1/cos θ: little where the light is overhead, most on surfaces it grazes (the walls
    beside a ceiling light, the floor's far corners)."""
    return _direct(config) and len(scene.lights) > 0


@_register(NO_PDF, "estimate_direct_lighting_importance / _hemisphere")
def no_pdf(scene: Scene, config: Config, camera: Camera) -> bool:
    """The light sample is not divided by its pdf.

    With light sampling an area light's sample adds f·L·cos θ without the
    A·cos θ_l/d² its pdf would bring (point and directional lights have pdf 1 and are
    unchanged): direct light changes by a large factor (×13 on the bundled
    cornell_spheres, most of it clipped white in a PNG).  With -H each
    hemisphere sample lacks the 2π of its pdf: direct light 2π times too dark."""
    return _direct(config) and _area_like(scene)


@_register(HEMISPHERE_PDF_PI, "estimate_direct_lighting_hemisphere")
def hemisphere_pdf_pi(scene: Scene, config: Config, camera: Camera) -> bool:
    """The uniform hemisphere's pdf taken as 1/π (the cosine-weighted one's normaliser)
    instead of 1/(2π).

    Only with -H: every hemisphere-sampled direct-light sample is divided by 1/π, so the
    direct light is half as bright; indirect light (cosine-sampled bounces) is right."""
    return config.hemisphere and _direct(config) and _area_like(scene)


@_register(NO_NS_AREA, "estimate_direct_lighting_importance / _hemisphere")
def no_ns_area(scene: Scene, config: Config, camera: Camera) -> bool:
    """The area light's samples are summed but not divided by ns_area_light (-l).

    Direct light from area lights is -l times too bright (with -H the sum is divided by the
    number of lights only); point and directional lights, sampled once, are right."""
    return config.light_samples > 1 and _direct(config) and _area_like(scene)


@_register(DIVIDE_BY_LIGHTS, "estimate_direct_lighting_importance")
def divide_by_lights(scene: Scene, config: Config, camera: Camera) -> bool:
    """The direct-light sum over the lights is divided by the number of lights
    (`return L_out / num_samples` after the loop over lights).

    Direct light is as many times too dark as the scene has lights; each light's own
    average over its samples is right.  Light sampling only (-H divides by lights × -l by
    design)."""
    return not config.hemisphere and _direct(config) and len(scene.lights) > 1


@_register(DOUBLE_EMISSION, "at_least_one_bounce_radiance")
def double_emission(scene: Scene, config: Config, camera: Camera) -> bool:
    """The emission of every bounce ray's hit is added on top of light sampling.

    The light a bounce ray reaches directly was already counted by the direct estimate at
    the vertex it left, so it is counted twice: surfaces that see the light read brighter
    (one-bounce light about doubled), with extra noise.  Needs -m 2 or more (at -m 1 no
    bounce ray is traced) and something that emits where a ray can hit it."""
    emits = _area_like(scene) or bool(len(scene.emissive_material_ids()))
    return config.max_depth >= 2 and emits and not config.hemisphere


@_register(RR_NOT_DIVIDED, "at_least_one_bounce_radiance")
def rr_not_divided(scene: Scene, config: Config, camera: Camera) -> bool:
    """Russian roulette terminates paths but the survivors are not divided by the
    continuation probability.

    Indirect light is too dark, more with every bounce that rolls: the image loses the
    share of its light carried by long paths (corners, shadows lit by bounces).  Needs
    roulette: --rr under physics, the staff's rule (always on) under course, and -m 2 or
    more."""
    rolls = config.roulette > 0 or config.semantics == COURSE
    return rolls and config.max_depth >= 2


@_register(DEPTH_MINUS_ONE, "est_radiance_global_illumination / at_least_one_bounce_radiance",
           equivalent=lambda c: c.with_(max_depth=c.max_depth - 1))
def depth_minus_one(scene: Scene, config: Config, camera: Camera) -> bool:
    """Max ray depth off by one, one bounce too few (`depth > 1` where `depth > 0` is
    meant).

    The image is that of -m m−1: the last bounce's light is missing, darkest in corners
    and shadows lit only indirectly (at -m 1, direct light is missing altogether)."""
    return config.max_depth >= 1 and config.accumulate


@_register(DEPTH_PLUS_ONE, "est_radiance_global_illumination / at_least_one_bounce_radiance",
           equivalent=lambda c: c.with_(max_depth=c.max_depth + 1))
def depth_plus_one(scene: Scene, config: Config, camera: Camera) -> bool:
    """Max ray depth off by one, one bounce too many.

    The image is that of -m m+1: one more bounce of indirect light, brighter in corners and
    shadows (at -m 0, direct light appears)."""
    return config.accumulate


@_register(NO_ZERO_BOUNCE, "est_radiance_global_illumination")
def no_zero_bounce(scene: Scene, config: Config, camera: Camera) -> bool:
    """The zero-bounce radiance (emission seen by the camera ray) is not added.

    The light itself, and any emissive surface, appears black; everything it lights is
    right.  Only where the camera sees an emitter (`_emitters_in_view`): elsewhere the
    image is bit for bit the correct one."""
    return (config.accumulate or config.max_depth == 0) and _emitters_in_view(scene, config, camera)


@_register(NO_JITTER, "raytrace_pixel")
def no_jitter(scene: Scene, config: Config, camera: Camera) -> bool:
    """No anti-aliasing jitter: every camera ray goes through the pixel centre.

    The image point-samples the scene: edges (object silhouettes, the light's rim, shadow
    boundaries) are stair-stepped and pixels on them take the value at their centre rather
    than the pixel's average; smooth regions are right."""
    return config.spp > 1


@_register(FLIPPED, "raytrace_pixel / Camera::generate_ray")
def flipped(scene: Scene, config: Config, camera: Camera) -> bool:
    """The image flipped vertically (y taken from the top instead of the bottom).

    The scene renders upside down: the ceiling light at the bottom of the image."""
    return config.height > 1


@_register(BVH_FIRST_HIT, "BVHAccel::intersect")
def bvh_first_hit(scene: Scene, config: Config, camera: Camera) -> bool:
    """The BVH returns the first hit it finds, not the closest (the closest-hit test ignores
    the max_t updates of the hits before it).

    Where two boxes a ray enters overlap, a farther surface can win: speckles and patches of
    a wall showing through an object in front of it, varying from pixel to pixel."""
    return scene.n_triangles + scene.n_spheres > 1


@_register(NO_SHADOW_EPS, "estimate_direct_lighting_importance / _hemisphere")
def no_shadow_eps(scene: Scene, config: Config, camera: Camera) -> bool:
    """Shadow rays start at the surface (min_t = 0) instead of ε above it.

    Many of them hit the surface they leave (its rounding error puts the origin on either
    side of it), so direct light loses much of its strength in a fine per-sample noise:
    shadow acne (the bundled cornell_spheres at -m 1 comes out 80% darker)."""
    return _direct(config) and len(scene.lights) > 0


def code_of(name: str) -> int:
    """The kernel code of a mistake name ("" = none)."""
    return CATALOGUE[name].code if name else NONE


def describe() -> str:
    """What `--mistake help` prints: a line per mistake, its homework function and effect."""
    lines = ["the homework's known mistakes (python -m renderer … --mistake NAME):"]
    for m in CATALOGUE.values():
        lines.append(f"  {m.name:<18} {m.function}: {m.summary}")
    return "\n".join(lines)

