"""Which configurations a scene needs, what each one means on the Mitsuba side, and the
settings every comparison of them shares.

One `renderer.config.Config` drives both renderers.  `mitsuba_meaning` spells out the
translation (docs/design.md, "CS184 semantics"): CS184 depth m is Mitsuba's
`max_depth = m + 1`; "only bounce m" has no Mitsuba switch and is the difference of two
references; hemisphere sampling cannot see delta lights, so its reference is the scene
without them.  `reference_config` is the one rule for what Mitsuba renders as a config's
reference (its seed and spp), `reference_spp` and `welch_block` the one rule each for the
reference's samples and the test's block size where no preset fixes them.

`plan(scene)` returns the matrix of configs the homework's write-up shows for a scene, and
for each family it leaves out, the reason, so the report can say why it is not there.  A
config's name says its family (`FAMILIES`): the report's labels and its left-out reasons
are read from that one table.

A `Preset` fixes a whole comparison run: resolution, spp on both sides, block size, α,
the view whose field of view the camera takes and the bias a `consistent` must have been
able to see.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from renderer.accel import build_accel, trace_rays
from renderer.config import Config
from renderer.scene import (
    DELTA_LIGHTS,
    LIGHT_AREA,
    MAT_DIFFUSE,
    MAT_EMISSION,
    MAT_MICROFACET,
    Scene,
)
from renderer.semantics import COURSE, PHYSICAL

ROULETTE = 0.35  # termination probability the course write-ups use
LIGHT_SWEEP = (1, 4, 16, 64)
DEPTHS = (1, 2, 3, 4, 5)
DEEP = 100


@dataclass(frozen=True)
class Planned:
    """One config of a plan: a stable name, the part of the homework it belongs to, and
    the Config itself (resolution and spp come from the preset, not the plan)."""

    name: str
    part: str
    config: Config
    title: str


@dataclass
class Plan:
    configs: list[Planned] = field(default_factory=list)
    left_out: dict[str, str] = field(default_factory=dict)  # family → why

    def names(self) -> list[str]:
        return [p.name for p in self.configs]

    def why_not(self, name: str) -> str:
        """Why config `name` is not in this plan (it must not be)."""
        return (self.left_out.get(family_of(name)) or self.left_out.get(ANY_CONFIG)
                or "not planned for this scene")


# Config-name prefix → (the left-out family that covers it, the overview table's label);
# a name ending in ROULETTE_SUFFIX belongs to "roulette" whatever its prefix.  ANY_CONFIG:
# the reason for every config a plan leaves out that no family names.
FAMILIES = (("light_samples_", "light_sample_sweep", "-l "),
            ("depth_", "multi_bounce_sweep", "m "),
            ("bounce_", "bounce_only", "only "),
            ("adaptive", "adaptive", None),
            ("direct_hemisphere", "hemisphere_power", None))
ROULETTE_SUFFIX = "_rr"
ANY_CONFIG = "*"
SHORT_NAMES = {"zero_bounce": "m 0", "direct_light": "direct",
               "direct_hemisphere": "hemisphere", "adaptive": "adaptive"}


def family_of(name: str) -> str | None:
    """The family a config name belongs to (what `Plan.left_out` is keyed by)."""
    if name.endswith(ROULETTE_SUFFIX):
        return "roulette"
    return next((fam for prefix, fam, _ in FAMILIES if name.startswith(prefix)), None)


def short_name(name: str) -> str:
    """A config's column label in the report's overview table."""
    if name in SHORT_NAMES:
        return SHORT_NAMES[name]
    for prefix, _, label in FAMILIES:
        if label and name.startswith(prefix):
            return label + name[len(prefix):].replace(ROULETTE_SUFFIX, " rr")
    return name


def light_samples_name(n: int) -> str:
    return f"light_samples_{n}"


def depth_name(m: int) -> str:
    return f"depth_{m}"


def bounce_name(m: int) -> str:
    return f"bounce_{m}"


@dataclass(frozen=True)
class MitsubaMeaning:
    """How one Config is rendered as a Mitsuba reference.

    depths: the `path` max_depth of each path the reference traces; with two entries the
    expected image is path(depths[0]) − path(depths[1]) (bounce-k-only), rendered as one
    pass on one random stream (harness.mitsuba.reference).  hittable_lights_only: render the scene
    with only the lights a ray can hit (hemisphere sampling sees nothing else)."""

    depths: tuple[int, ...]
    hittable_lights_only: bool

    @property
    def is_difference(self) -> bool:
        return len(self.depths) == 2


def mitsuba_meaning(config: Config) -> MitsubaMeaning:
    """Under the course semantics one cs184_course render is the whole reference (its
    integrator keeps only bounce m and samples the hemisphere itself)."""
    m = config.max_depth
    if config.accumulate or m == 0 or config.semantics == COURSE:
        depths: tuple[int, ...] = (m + 1,)
    else:
        depths = (m + 1, m)
    return MitsubaMeaning(depths=depths, hittable_lights_only=config.hemisphere
                          and config.semantics == PHYSICAL)


def reference_scene(scene: Scene, config: Config) -> Scene:
    """The scene whose correct image (under the config's semantics) the estimator
    converges to: for physical hemisphere sampling, the one without its delta lights."""
    return scene.hittable_lights_only() if mitsuba_meaning(config).hittable_lights_only \
        else scene


REFERENCE_SEED = 1_000_003  # a reference's seed is its config's plus this: never the same
REFERENCE_FACTOR = 4  # reference spp per spp of ours, in a two-sample test
GRADE_FACTOR, GRADE_MIN_SPP = 16, 1024  # …and for the centre of the grader's one-sample test


def reference_config(config: Config, spp: int) -> Config:
    """What Mitsuba renders as the reference of `config`: the same expected image at `spp`
    fixed samples (adaptive sampling only stops early, see harness.compare), under its own
    seed, so that it is independent of every render of ours."""
    return config.with_(spp=spp, adaptive_batch=0, seed=config.seed + REFERENCE_SEED)


# The confirmation stages of a two-sample test (harness.pipeline.judge): a rejection is
# re-tested at CONFIRM_FACTOR × our samples (and CONFIRM_FACTOR × the reference's spp) under
# fresh seeds, up to CONFIRM_STAGES times, and the last stage decides.  Unless both renders
# of a stage together would exceed CONFIRM_BUDGET samples: then the verdict is `cannot
# tell`, with the spp that would decide.  Two confirmations, because one was measured not to
# be enough: on CBspheres_microfacet_al_ag `-m 2` (the gates' preset) a floor block lit
# through the light's reflection in the metal spheres still misses 1.2% of its light at
# 1,024 spp in about a third of the renders, with its mean's skewness underestimated below
# 0.2, while at 16,384 spp the skewness shows (≈ 0.4) and the block agrees.
CONFIRM_FACTOR = 16
CONFIRM_STAGES = 2
CONFIRM_SEED = 2_000_029
CONFIRM_BUDGET = 10**9


def confirm_config(config: Config) -> Config:
    """Our render that confirms a first-stage rejection of `config`: CONFIRM_FACTOR × its
    samples (the adaptive batch too, so the stopping rule keeps its shape) under a seed no
    first stage uses, so the second stage is independent of the first on our side."""
    return config.with_(spp=config.spp * CONFIRM_FACTOR,
                        adaptive_batch=config.adaptive_batch * CONFIRM_FACTOR,
                        seed=config.seed + CONFIRM_SEED)


def reference_spp(spp: int, requested: int | None = None, *, grading: bool = False) -> int:
    """The reference's samples per pixel for a render of `spp`, unless `requested`.

    In a two-sample test (gates, the report, harness.compare) both sides' noise counts,
    and REFERENCE_FACTOR × spp keeps the reference's share of the variance at a fifth.  The
    grader's submission has no variance of its own: the reference is the centre its
    calibrated noise is placed on, so it gets GRADE_FACTOR × spp, at least GRADE_MIN_SPP."""
    if requested:
        return int(requested)
    if grading:
        return max(GRADE_MIN_SPP, GRADE_FACTOR * spp)
    return REFERENCE_FACTOR * spp


def welch_block(width: int) -> int:
    """Welch block side for an image `width` pixels wide: a quarter of the width, so the
    same 120×120 pixels of a 480×360 view whatever size a preset renders it at.  See
    `Preset` for why blocks this large."""
    return max(1, width // 4)


def grade_block(width: int, height: int) -> int:
    """The grader's block side: 16 at the course's 480×360, smaller for small test images.
    Its variance comes from K calibration renders per pixel, not from the two renders'
    sample variances, so rare paths do not empty a block's variance estimate and smaller
    blocks can locate a bias more finely."""
    side = min(width, height)
    return 16 if side >= 240 else 8 if side >= 48 else 4


@dataclass(frozen=True)
class Preset:
    """name; image size; our spp; the reference's spp (more: a sharper test); Welch block
    size in pixels; family-wise α of one comparison; view: the -r W H whose field of view
    the camera takes (None: width × height itself); target_bias: the transport-only bias
    a stage's test must see with stats.POWER for its `consistent` to stand, or the next
    stage runs as after a rejection (harness.pipeline.judge; None: a stage that does not
    reject decides).  No preset sets one: the report's `--target-bias` does.  At 3% the
    bundled quick report's cold run took 30 min 12 s, against its 10-minute budget
    (docs/measurements.md).

    The binary's field of view narrows with -r (docs/design.md, "Field of view"): at 96×72
    it is a 6° crop of the scene.  With view = (480, 360) a small preset shows what
    `-r 480 360` shows, at fewer pixels: each pixel's expectation is the mean of the
    480×360 pixels it covers.

    Blocks: Welch's test needs each block mean of our render close to normal, with a
    sample variance that sees the estimator's spread.  Rare paths break that where a block
    is too small to draw them: uniform hemisphere sampling finds the Cornell light at
    grazing angles beside it about once per 3,000 samples (each worth ~8), and at `quick`
    with 8-pixel blocks (4,096 samples) whole blocks there drew no hit, so their sample
    variance was 0 and a correct render was rejected at p < 10⁻¹⁰⁰ (the cow's shadowed
    side, lit by rare indirect paths, does the same at `-r 120 90` with 8-pixel blocks).
    So a block must also hold well-sampled surfaces.  `ci`, `tiny` and `quick` use
    `welch_block`, the same 120×120 pixels of the 480×360 view (`quick` fails at 8 and 16,
    seeds 0–3); `full`, with 4× the samples per pixel, passes at 40 and fails at 16 and 24
    (seeds 0–2), and its reference has 8× its spp.  With these blocks no planned config
    falsely rejects in 111 × 7 `ci` (seeds 0–6), 111 × 4 `quick` and 108 × 4 `tiny` runs
    (seeds 0–3; `quick` was 96×72 then, and at its 128×96 one run, seed 0, has passed)."""

    name: str
    width: int
    height: int
    spp: int
    ref_spp: int
    block: int = 8
    alpha: float = 0.01
    view: tuple[int, int] | None = None
    target_bias: float | None = None

    def base(self, seed: int = 0) -> Config:
        return Config(spp=self.spp, light_samples=1, width=self.width, height=self.height,
                      seed=seed)


def _preset(name: str, width: int, height: int, spp: int) -> Preset:
    return Preset(name, width, height, spp, reference_spp(spp),
                  block=welch_block(width), view=(480, 360))


PRESETS = {
    "ci": _preset("ci", 48, 36, 64),
    "tiny": _preset("tiny", 32, 24, 16),  # report tests
    "quick": _preset("quick", 128, 96, 64),
    "full": Preset("full", 480, 360, 256, reference_spp(256, 8 * 256), block=40),
}


def has_interreflection(scene: Scene, samples: int = 4096, seed: int = 1) -> bool:
    """Can light bounce twice?  True when some reflecting surface sees another reflecting
    surface: rays in random directions from random points on reflecting primitives (both
    sides of triangles, the outside of spheres) are traced and any hit on a non-emissive
    primitive counts.  A lone plane or a single convex object under a light has nothing
    to bounce off, so a multi-bounce sweep would show the same image five times."""
    reflects = scene.materials.kind != MAT_EMISSION
    prim_mat = np.concatenate([scene.tri_material, scene.sphere_material])
    candidates = np.flatnonzero(reflects[prim_mat])
    if len(candidates) == 0:
        return False
    rng = np.random.default_rng(seed)
    pick = candidates[rng.integers(0, len(candidates), samples)]
    tri = pick[pick < scene.n_triangles]
    sph = pick[pick >= scene.n_triangles] - scene.n_triangles
    v = scene.tri_vertices[tri]
    a, b = rng.random((2, len(tri), 1))
    a, b = np.where(a + b > 1, 1 - a, a), np.where(a + b > 1, 1 - b, b)
    n_tri = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n_sph = rng.normal(size=(len(sph), 3))
    n = np.concatenate([n_tri, n_sph])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    o = np.concatenate([v[:, 0] + a * (v[:, 1] - v[:, 0]) + b * (v[:, 2] - v[:, 0]),
                        scene.sphere_center[sph] + n[len(tri):] * scene.sphere_radius[sph, None]])
    n[: len(tri)][::2] *= -1  # both sides of triangles; spheres only from outside
    d = rng.normal(size=o.shape)
    d = np.where((d * n).sum(1, keepdims=True) < 0, -d, d)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    eps = 1e-4 * max(scene.diagonal(), 1e-12)
    _, prim = trace_rays(build_accel(scene), o + eps * n, d, eps, np.inf)
    return bool(reflects[prim_mat[prim[prim >= 0]]].any())


def hemisphere_hits_per_pixel(scene: Scene, spp: int) -> float:
    """Expected uniform-hemisphere rays per pixel that hit an area light, at spp samples
    and one ray per light per sample: Σ A/(2π d²) over the lights, d the distance from
    the centre of the objects' bounding box (a typical receiver) to the light."""
    lo, hi = scene.bbox()
    centre = (lo + hi) / 2
    lights = scene.lights
    area = np.flatnonzero(lights.kind == LIGHT_AREA)
    p = 0.0
    for i in area:
        a = np.linalg.norm(lights.dim_x[i]) * np.linalg.norm(lights.dim_y[i])
        d2 = max(float(np.sum((lights.position[i] - centre) ** 2)), a)
        p += a / (2 * np.pi * d2)
    return spp * len(area) * p


def plan(scene: Scene, base: Config | None = None) -> Plan:
    """The configs a write-up of this scene needs, and why any family is left out.

    `base` supplies resolution, spp, seed and the semantics; the plan sets only what each
    config is about.  A scene whose lights all emit nothing (the course's `_unlit` scenes)
    renders black under every config, and a comparison
    of black with black proves nothing, so only -m 0 is planned there.  Each truth leaves
    out what it cannot judge: under physical, a scene
    with emissive meshes beyond zero bounce (our renderer, like the course's code, never
    lights with them); under course, the flags the course binary lacks (-o, --rr) and the
    adaptive gate (the staff's early stop keeps n samples' sum over n − 1 by design, and
    the gate tests unbiased sums; harness.grade models the rule instead).
    """
    base = base or Config()
    course = base.semantics == COURSE
    out = Plan()
    has_area = scene.has_light(LIGHT_AREA)
    n_delta = sum(scene.lights.count(k) for k in DELTA_LIGHTS)
    only_delta = n_delta > 0 and n_delta == len(scene.lights)
    emissive = bool(len(scene.emissive_material_ids())) and bool(
        np.isin(scene.tri_material, scene.emissive_material_ids()).any()
        or np.isin(scene.sphere_material, scene.emissive_material_ids()).any())
    bounces = has_interreflection(scene)
    shades = bool(np.isin(scene.materials.kind, (MAT_DIFFUSE, MAT_MICROFACET)).any())

    def add(name: str, part: str, title: str, **changes) -> None:
        out.configs.append(Planned(name, part, base.with_(**changes), title))

    add("zero_bounce", "3", "Zero-bounce (emission only, -m 0)", max_depth=0)
    if emissive and not course:
        out.left_out[ANY_CONFIG] = (
            "the scene has emissive meshes, and our renderer, like the course's code, never "
            "lights with them (no light is made for them): beyond zero bounce it does not "
            "converge to physics, so only -m 0 is judged here; the course truth, in which "
            "they emit nothing, judges the rest")
        return out
    if not emissive and not (scene.lights.radiance > 0).any():
        out.left_out[ANY_CONFIG] = (
            "no light of the scene emits (every light's radiance is 0) and no surface is "
            "emissive: every image is black whatever the flags, so beyond -m 0 there is "
            "nothing to judge")
        return out
    if not has_area and not emissive:  # camera rays that miss see black, sky light or not
        out.left_out["zero_bounce_sweep"] = (
            "no area light or emissive surface: the zero-bounce image is black; it is "
            "shown once")
    add("direct_light", "3", "Direct lighting, light sampling (-m 1)", max_depth=1)
    hits = hemisphere_hits_per_pixel(scene, base.spp)
    if has_area and hits < 1.0:
        out.left_out["hemisphere_power"] = (
            f"the area lights are too small to be found by uniform hemisphere sampling at "
            f"{base.spp} spp (about {hits:.2g} hits per pixel): most pixels would never see "
            f"a light, so the image is noise of unknown variance and no test can judge it; "
            f"light sampling is shown instead")
    else:
        add("direct_hemisphere", "3", "Direct lighting, uniform hemisphere (-H -m 1)",
            max_depth=1, hemisphere=True)
    if only_delta:
        out.left_out["hemisphere_sweep"] = (
            "only delta lights (point/directional): uniform hemisphere sampling can never "
            "hit them, so hemisphere direct lighting is black; shown once, not swept")
    if has_area:
        for n in LIGHT_SWEEP:
            add(light_samples_name(n), "3", f"Direct lighting with -l {n}", max_depth=1,
                light_samples=n)
    else:
        out.left_out["light_sample_sweep"] = (
            "no area light: -l only sets samples per area light; delta lights take one "
            "sample each, so every -l gives the same image")
    if bounces:
        for m in DEPTHS:
            add(depth_name(m), "4", f"Global illumination, accumulated, -m {m}", max_depth=m)
        if course:
            out.left_out["bounce_only"] = (
                "the course binary has no -o flag: it always sums every bounce")
            out.left_out["roulette"] = (
                "under the course truth Russian roulette is always the staff solution's "
                "rule (clamp(10·Y(f), 0, 1)), never --rr: every depth config already has it")
        else:
            for m in DEPTHS:
                add(bounce_name(m), "4", f"Only bounce {m} (-o 0 -m {m})", max_depth=m,
                    accumulate=False)
            add(f"{depth_name(DEEP)}{ROULETTE_SUFFIX}", "4",
                f"-m {DEEP} with Russian roulette (termination {ROULETTE})",
                max_depth=DEEP, roulette=ROULETTE)
            add(f"{depth_name(5)}{ROULETTE_SUFFIX}", "4",
                f"-m 5 with Russian roulette (termination {ROULETTE})",
                max_depth=5, roulette=ROULETTE)
    else:
        why = ("no surface sees another reflecting surface, so every path beyond the first "
               "bounce carries nothing: depths 2…5 would repeat the direct image")
        out.left_out.update(dict.fromkeys(("multi_bounce_sweep", "bounce_only", "roulette"),
                                          why))
    if course:
        out.left_out["adaptive"] = (
            "the staff's early stop keeps n samples' sum over n − 1 (renderer.semantics): "
            "the course image of an adaptive render is biased by design, and the gate "
            "tests unbiased sums; the grader models the rule from replicates instead")
    elif not shades:
        out.left_out["adaptive"] = "no diffuse or glossy surface: nothing to converge"
    else:
        # The example is -s 1024 -a 64 0.05: a budget 4× the preset's spp, batches
        # of a sixteenth of it, so converged pixels visibly stop early.
        depth = 2 if bounces else 1
        spp = base.spp * 4
        batch = max(1, spp // 16)
        add("adaptive", "5", f"Adaptive sampling (-s {spp} -a {batch} 0.05, -m {depth})",
            max_depth=depth, spp=spp, adaptive_batch=batch, adaptive_tol=0.05)
    return out
