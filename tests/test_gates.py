"""The correctness gates: for every bundled scene, each ground truth (physical and course,
renderer.semantics) and every config in its plan, our renderer converges to the same image
as Mitsuba 3 (Welch's block test): `path` for physics, cs184_course for the course's code.

False alarms are controlled for the whole suite, not per gate: with N planned gates each
runs at α_gate = 1 − (1 − α_suite)^(1/N) (Šidák), so the chance that any gate of a correct
renderer fails is α_suite = 0.01.  Within a gate, Holm's correction across blocks keeps the
gate's own family-wise rate at α_gate.  Seeds are fixed, so the outcome is deterministic.
Every gate sees the view of `-r 480 360` at the ci preset's 48×36 pixels (Preset.view): the
whole scene is under test, not the 3° crop the binary's field of view gives at `-r 48 36`.

The companion tests below run the same machinery at the same α_gate on images with a
known bias and require a rejection where the bias is.
"""

from __future__ import annotations

import numpy as np
import pytest
from bias_injection import direct_without_cosine, scaled

from harness.compare import compare
from harness.mitsuba.reference import reference
from harness.pipeline import SceneRun, judge, render_ours, render_reference, run_config
from harness.plan import DEPTHS, LIGHT_SWEEP, PRESETS, reference_config
from renderer.semantics import COURSE, PHYSICAL, SEMANTICS
from scenes.make_scenes import bundled_scenes, course_scenes_dir

SUITE_ALPHA = 0.01
PRESET = PRESETS["ci"]
CONFIG_NAMES = (
    ["zero_bounce", "direct_light", "direct_hemisphere"]
    + [f"light_samples_{n}" for n in LIGHT_SWEEP]
    + [f"depth_{m}" for m in DEPTHS] + [f"bounce_{m}" for m in DEPTHS]
    + ["depth_5_rr", "depth_100_rr", "adaptive"]
)
SCENES = {p.stem: p for p in bundled_scenes()}
# Heavy-tailed estimators: light sampling of glossy spheres without MIS (a bounce off the
# floor finds the light's reflection only through a rare light sample), and uniform
# hemisphere sampling of glossy lobes.  A course scene, read where it lies.
GLOSSY = course_scenes_dir() / "sky" / "CBspheres_microfacet_al_ag.dae"
GLOSSY_CONFIGS = ("direct_light", "direct_hemisphere", "depth_2", "depth_5")
# The grader's physical truth comes from the pass that renders both truths
# (harness.mitsuba.reference, joint): its physical part is gated against `path`.
JOINT_CONFIGS = ("zero_bounce", "direct_hemisphere", "depth_5", "bounce_2")


@pytest.fixture(scope="session")
def scene_runs(tmp_path_factory):
    return {name: SceneRun.load(path, view=PRESET.view) for name, path in SCENES.items()}


@pytest.fixture(scope="session")
def plans(scene_runs):
    return {(name, sem): run.plan(PRESET, semantics=sem) for name, run in scene_runs.items()
            for sem in SEMANTICS}


@pytest.fixture(scope="session")
def gate_alpha(plans) -> float:
    n = (sum(len(p.configs) for p in plans.values()) + len(GLOSSY_CONFIGS)
         + len(SCENES) * len(JOINT_CONFIGS))
    return 1.0 - (1.0 - SUITE_ALPHA) ** (1.0 / n)


@pytest.fixture(scope="session")
def glossy_run():
    if not GLOSSY.is_file():
        pytest.skip(f"the course scenes are not at {GLOSSY.parent} (set CS184_SCENES)")
    return SceneRun.load(GLOSSY, view=PRESET.view)


def _glossy(run, name):
    return {p.name: p for p in run.plan(PRESET).configs}[name]


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("reference-cache")


@pytest.mark.parametrize("config_name", CONFIG_NAMES)
@pytest.mark.parametrize("scene_name", sorted(SCENES))
@pytest.mark.parametrize("semantics", SEMANTICS)
def test_gate(semantics, scene_name, config_name, scene_runs, plans, gate_alpha, cache_dir):
    plan = plans[scene_name, semantics]
    planned = {p.name: p for p in plan.configs}.get(config_name)
    if planned is None:
        pytest.skip(f"{scene_name} ({semantics}): {plan.why_not(config_name)}")
    out = run_config(scene_runs[scene_name], planned, PRESET, cache_dir=cache_dir,
                     alpha=gate_alpha)
    assert out.ours.stats.get("nan_count", 0) == 0
    assert out.passed, f"{scene_name} {planned.config}: {out.comparison.summary()}"


@pytest.mark.parametrize("config_name", GLOSSY_CONFIGS)
def test_glossy_gate(config_name, glossy_run, gate_alpha, cache_dir):
    """A heavy-tailed estimator is never called biased: the first rejection is confirmed at
    16× the samples, and a confirmation made only of blocks too skewed for the t-test says
    `cannot tell` (harness.pipeline.judge)."""
    out = run_config(glossy_run, _glossy(glossy_run, config_name), PRESET,
                     cache_dir=cache_dir, alpha=gate_alpha)
    assert out.comparison.verdict != "biased", out.comparison.summary()


def _joint_part(run, config, semantics, cache_dir):
    """The part `semantics` of the joint pass of `config`'s reference, under a seed of its
    own (independent of the `path` reference it is checked against)."""
    cfg = reference_config(config, PRESET.ref_spp)
    cfg = cfg.with_(seed=cfg.seed + 1, semantics=semantics)
    return reference(run.scene, run.camera(cfg), cfg, joint=True, cache_dir=cache_dir)


@pytest.mark.parametrize("config_name", JOINT_CONFIGS)
@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_joint_physical_truth_matches_path(scene_name, config_name, scene_runs, plans,
                                           gate_alpha, cache_dir):
    """Mitsuba's cs184_course, with the physical weights, converges to Mitsuba's `path`."""
    planned = {p.name: p for p in plans[scene_name, PHYSICAL].configs}.get(config_name)
    if planned is None:
        pytest.skip(f"{scene_name}: {plans[scene_name, PHYSICAL].why_not(config_name)}")
    run = scene_runs[scene_name]
    joint = _joint_part(run, planned.config, PHYSICAL, cache_dir)
    path = render_reference(run, planned.config, PRESET.ref_spp, cache_dir=cache_dir)
    cmp = compare(joint, path, block=PRESET.block, alpha=gate_alpha)
    assert not cmp.welch.reject, f"{scene_name} {planned.config}: {cmp.summary()}"


# -- companions: each gate must be able to fail -------------------------------------------

def _gate(run, config, buggy, gate_alpha, cache_dir):
    """The gate's two-stage verdict on a buggy renderer: `buggy` renders a config (the
    confirmation asks it for more samples under another seed)."""
    return judge(run, config, PRESET.ref_spp, buggy, block=PRESET.block, alpha=gate_alpha,
                 cache_dir=cache_dir)[2]


def _direct(run):
    return run.plan(PRESET).configs[1].config  # direct_light


def test_gate_rejects_a_3_percent_darker_image(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run)
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), 0.97), gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    bias, _ = cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)
    assert bias < 0  # too dark, where it was made dark (everywhere lit)


def test_gate_rejects_a_region_made_darker_only_there(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run)
    h, w = cfg.height, cfg.width
    region = np.zeros((h, w), bool)
    region[h // 2:, : w // 2] = True  # bottom-left quarter
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), 0.9, where=region),
                gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    x0, y0, x1, y1 = cmp.final.welch.bbox(cmp.final.welch.rejected_blocks)
    assert y0 >= h // 2 - PRESET.block and x1 <= w // 2 + PRESET.block


def test_gate_rejects_an_image_missing_the_cosine_term(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_empty"]
    cfg = _direct(run)
    cmp = _gate(run, cfg, lambda c: direct_without_cosine(run.scene, c, run.accel,
                                                          run.camera(c)),
                gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    # Dropping cos θ at the receiver brightens grazing light most: the walls, not the floor
    # under the light.  The rejected blocks must carry a positive bias.
    bias, _ = cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)
    assert bias > 0


def test_gate_rejects_one_bounce_too_few(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_spheres"]
    planned = {p.name: p for p in run.plan(PRESET).configs}
    cfg = planned["depth_3"].config
    cmp = _gate(run, cfg, lambda c: render_ours(run, c.with_(max_depth=2)), gate_alpha,
                cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    assert cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)[0] < 0


def test_gate_rejects_hemisphere_sampling_with_pdf_one_over_pi(scene_runs, gate_alpha,
                                                               cache_dir):
    """Dividing by pdf 1/π instead of 1/(2π) halves every hemisphere sample's weight: the
    buggy estimator's image is exactly the correct one times ½, sample by sample."""
    run = scene_runs["cornell_empty"]
    cfg = {p.name: p for p in run.plan(PRESET).configs}["direct_hemisphere"].config
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), 0.5), gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()


def test_adaptive_gate_rejects_a_3_percent_darker_image(scene_runs, gate_alpha, cache_dir):
    """The adaptive gate weights pixels by their counts (Wald's identity makes that exact
    under the stopping rule), so it needs no allowance for the rule's own bias: an
    adaptive render 3% too dark must be rejected."""
    run = scene_runs["point_lit"]
    cfg = {p.name: p for p in run.plan(PRESET).configs}["adaptive"].config
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), 0.97), gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    assert cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)[0] < 0


def test_gate_rejects_physics_against_the_course_truth(scene_runs, gate_alpha, cache_dir):
    """On an area-lit scene the two truths differ (the starter code's 1/d falloff and
    (L/A)·cos θ light): ours rendering physics is biased against the course reference."""
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run)
    course = cfg.with_(semantics=COURSE)
    cmp = _gate(run, course, lambda c: render_ours(run, c.with_(semantics=PHYSICAL)),
                gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()


def test_gate_rejects_the_course_estimator_against_physics(scene_runs, gate_alpha,
                                                           cache_dir):
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run)
    assert cfg.semantics == PHYSICAL
    cmp = _gate(run, cfg, lambda c: render_ours(run, c.with_(semantics=COURSE)), gate_alpha,
                cache_dir)
    assert cmp.verdict == "biased", cmp.summary()


@pytest.mark.parametrize("semantics, factor", [(COURSE, 1.0), (PHYSICAL, 0.97)])
def test_joint_gate_rejects_the_wrong_truth_or_a_darker_one(semantics, factor, scene_runs,
                                                            gate_alpha, cache_dir):
    """The joint pass's check against `path` can fail: its course part (the starter code's
    1/d falloff), and its physical part made 3% darker, are rejected."""
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run)
    joint = scaled(_joint_part(run, cfg, semantics, cache_dir), factor)
    path = render_reference(run, cfg, PRESET.ref_spp, cache_dir=cache_dir)
    cmp = compare(joint, path, block=PRESET.block, alpha=gate_alpha)
    assert cmp.welch.reject, cmp.summary()


def test_course_gate_rejects_a_3_percent_darker_image(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_spheres"]
    cfg = _direct(run).with_(semantics=COURSE)
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), 0.97), gate_alpha, cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    assert cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)[0] < 0


def test_course_gate_rejects_one_bounce_too_few(scene_runs, gate_alpha, cache_dir):
    run = scene_runs["cornell_spheres"]
    planned = {p.name: p for p in run.plan(PRESET, semantics=COURSE).configs}
    cfg = planned["depth_3"].config
    cmp = _gate(run, cfg, lambda c: render_ours(run, c.with_(max_depth=2)), gate_alpha,
                cache_dir)
    assert cmp.verdict == "biased", cmp.summary()


@pytest.mark.parametrize(("config_name", "factor"), [("depth_2", 0.97),
                                                     ("direct_hemisphere", 0.85)])
def test_glossy_gate_rejects_a_darker_image(config_name, factor, glossy_run, gate_alpha,
                                            cache_dir):
    """The skewness rule must not hide a real bias: an image too dark everywhere is found in
    the blocks whose means are near normal.  Hemisphere sampling of the glossy lobes is so
    noisy (whole image ± 2.5% at the confirmation's 1024 spp) that 3% is below its power;
    15% is not."""
    run = glossy_run
    cfg = _glossy(run, config_name).config
    cmp = _gate(run, cfg, lambda c: scaled(render_ours(run, c), factor), gate_alpha,
                cache_dir)
    assert cmp.verdict == "biased", cmp.summary()
    assert cmp.final.welch.region_bias(cmp.final.welch.rejected_blocks)[0] < 0
