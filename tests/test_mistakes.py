"""Each catalogued homework mistake (renderer.mistakes) changes the image the way its
docstring says.  The mistake and the correct render share their seed, so most effects are
exact per pixel (a scale, an inequality, an equality with another config), not statistical;
tiny images keep the file fast."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.pipeline import SceneRun
from renderer.collada import load
from renderer.config import Config
from renderer.errors import UserError
from renderer.mistakes import CATALOGUE, describe
from renderer.render import render

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SIZE = "-r 24 18"


@pytest.fixture(scope="module")
def box():
    return load(SCENES / "cornell_spheres.dae")


def _pair(scene, text: str, mistake: str, shading: str = "radiance"):
    cfg = Config.parse(f"{text} {SIZE}")
    ok = render(scene, cfg, shading=shading).mean
    bad = render(scene, cfg.with_(mistake=mistake), shading=shading).mean
    return ok, bad


def test_every_mistake_is_listed_and_named_in_the_config():
    text = describe()
    for name, m in CATALOGUE.items():
        assert name in text and m.function and m.doc
        cfg = Config.parse(f"-s 4 --mistake {name}")
        assert cfg.mistake == name and Config.parse(str(cfg)) == cfg
        assert cfg.key() != Config(spp=4).key()  # so every cache keeps it apart
    with pytest.raises(UserError, match="unknown mistake"):
        Config.parse("--mistake no_such_bug")


def test_no_cos_brightens_direct_light(box):
    ok, bad = _pair(box, "-s 8 -l 2 -m 1 -o 0", "no_cos")
    assert (bad >= ok - 1e-12).all() and bad.mean() > 1.1 * ok.mean()


def test_no_pdf_changes_area_light_by_orders(box):
    ok, bad = _pair(box, "-s 8 -l 2 -m 1 -o 0", "no_pdf")
    assert bad.mean() > 3 * ok.mean() or bad.mean() < ok.mean() / 3


def test_hemisphere_pdf_pi_halves_hemisphere_direct_light(box):
    ok, bad = _pair(box, "-s 8 -l 2 -m 1 -o 0 -H", "hemisphere_pdf_pi")
    np.testing.assert_allclose(bad, 0.5 * ok, rtol=1e-9, atol=1e-15)
    ok, same = _pair(box, "-s 8 -l 2 -m 1 -o 0", "hemisphere_pdf_pi")  # light sampling: none
    np.testing.assert_array_equal(same, ok)


def test_no_ns_area_multiplies_area_light_by_l(box):
    ok, bad = _pair(box, "-s 8 -l 4 -m 1 -o 0", "no_ns_area")
    np.testing.assert_allclose(bad, 4 * ok, rtol=1e-9, atol=1e-15)


def test_divide_by_lights_divides_by_the_light_count(box):
    lights = box.lights
    two = replace(lights, **{f: np.concatenate([getattr(lights, f)] * 2)
                             for f in ("kind", "radiance", "position", "direction", "dim_x",
                                       "dim_y")}, names=lights.names * 2)
    ok, bad = _pair(replace(box, lights=two), "-s 8 -m 1 -o 0", "divide_by_lights")
    np.testing.assert_allclose(bad, ok / 2, rtol=1e-9, atol=1e-15)


def test_double_emission_brightens_what_sees_the_light(box):
    ok, bad = _pair(box, "-s 8 -m 2", "double_emission")
    assert (bad >= ok - 1e-12).all() and bad.mean() > 1.2 * ok.mean()
    ok, same = _pair(box, "-s 8 -m 1", "double_emission")  # no bounce ray at -m 1
    np.testing.assert_array_equal(same, ok)


def test_rr_not_divided_darkens_indirect_light(box):
    ok, bad = _pair(box, "-s 8 -m 4 --rr 0.35", "rr_not_divided")
    assert (bad <= ok + 1e-12).all() and bad.mean() < 0.99 * ok.mean()


@pytest.mark.parametrize(("name", "step"), [("depth_minus_one", -1), ("depth_plus_one", 1)])
def test_depth_off_by_one_is_the_neighbouring_depth(box, name, step):
    cfg = Config.parse(f"-s 4 -m 2 {SIZE}")
    bad = render(box, cfg.with_(mistake=name)).mean
    np.testing.assert_array_equal(bad, render(box, cfg.with_(max_depth=2 + step)).mean)
    assert CATALOGUE[name].equivalent(cfg) == cfg.with_(max_depth=2 + step)


def test_no_zero_bounce_blacks_out_the_light(box):
    cfg = Config.parse("-s 2 -m 0 -r 8 400")  # a tall view: it reaches the ceiling light
    ok = render(box, cfg).mean
    assert ok.max() > 0 and not render(box, cfg.with_(mistake="no_zero_bounce")).mean.any()


def test_no_zero_bounce_applies_only_where_the_camera_sees_an_emitter(box):
    """The binary's -r narrows the view about its centre: at 24×18 the ceiling light is
    out of it, the mistake changes no pixel (same seed, bit for bit), and the grader is
    not asked to fit it; the tall view above sees the light."""
    small = Config.parse(f"-s 2 -m 2 {SIZE}")
    ok, bad = _pair(box, "-s 2 -m 2", "no_zero_bounce")
    np.testing.assert_array_equal(bad, ok)
    assert not CATALOGUE["no_zero_bounce"].applies(box, small)
    assert CATALOGUE["no_zero_bounce"].applies(box, Config.parse("-s 2 -m 0 -r 8 400"))


def test_no_zero_bounce_is_judged_through_the_camera_in_use(box):
    """The report and the gates render through a preset's view (Preset.view: 480×360's
    field of view at fewer pixels), which keeps the ceiling light that the binary's 24×18
    view leaves out: through that camera the mistake blacks out pixels, and applies says
    so, where the binary's camera would have dropped it."""
    small = Config.parse(f"-s 2 -m 2 {SIZE}")
    view = SceneRun("box", Path("box"), box, view=(480, 360)).camera(small)
    ok = render(box, small, camera=view).mean
    bad = render(box, small.with_(mistake="no_zero_bounce"), camera=view).mean
    assert (np.abs(bad - ok).max(axis=-1) > 0).any()
    assert CATALOGUE["no_zero_bounce"].applies(box, small, view)
    assert not CATALOGUE["no_zero_bounce"].applies(box, small)


@pytest.mark.parametrize("preset", ["tiny", "quick"])
def test_report_lists_no_zero_bounce_where_its_view_shows_the_light(box, preset):
    """The report's Known mistakes (harness.report.mistakes.applicable) at the tiny and
    quick presets: their 32×24 and 128×96 renders keep the 480×360 field of view, which
    shows cornell_spheres' ceiling light, so no_zero_bounce is listed; the binary's camera
    for that -r alone would have left it out."""
    from harness.plan import PRESETS
    from harness.report.mistakes import applicable

    p = PRESETS[preset]
    run = SceneRun("box", Path("box"), box, view=p.view)
    cfg = p.base().with_(max_depth=5)
    assert "no_zero_bounce" in applicable(run, cfg)
    assert not CATALOGUE["no_zero_bounce"].applies(box, cfg)


def test_no_jitter_point_samples_the_pixel_centre(box):
    cfg = Config.parse("-s 4 -r 96 72")
    bad = render(box, cfg.with_(mistake="no_jitter"), shading="normals").mean
    centre = render(box, cfg.with_(spp=1), shading="normals").mean
    np.testing.assert_allclose(bad, centre, rtol=1e-12)
    assert not np.allclose(render(box, cfg, shading="normals").mean, centre)


def test_flipped_turns_the_image_upside_down(box):
    ok, bad = _pair(box, "-s 1", "flipped", shading="normals")
    np.testing.assert_array_equal(bad, ok[::-1])


def test_bvh_first_hit_speckles_some_pixels(box):
    ok, bad = _pair(box, "-s 1 -m 3 -r 48 36", "bvh_first_hit")  # the bounce rays find them
    differs = np.abs(bad - ok).max(axis=-1) > 1e-9
    assert 0 < differs.mean() < 0.5, differs.mean()


def test_no_shadow_eps_is_acne(box):
    ok, bad = _pair(box, "-s 8 -m 1 -o 0", "no_shadow_eps")
    assert (bad <= ok + 1e-12).all() and bad.mean() < 0.8 * ok.mean()


def test_tiny_bench_names_mistakes_and_blames_no_correct_render(tmp_path):
    """harness.bench mistakes at its tiny size (a bundled scene, -r 32 24, 16 spp) on five
    mistakes the grader sees: each named right, the correct render not blamed.  no_pdf
    clips every pixel (a correct render's noise moved there expected a PNG brighter than
    the clip, and it was never named); depth_plus_one was named no_pdf while candidates
    were ranked by Σ z² alone (harness.grade.mistakes.deviance)."""
    pytest.importorskip("mitsuba", reason="Mitsuba 3 renders the ground truth")
    from harness.bench.mistakes import SIZES, run, table

    names = ["no_cos", "no_pdf", "no_ns_area", "depth_plus_one", "no_shadow_eps"]
    record = run(SIZES["tiny"], trials=1, cache_dir=tmp_path, truth="course", names=names,
                 log=lambda _: None)
    print(table(record))
    assert record["correct"]["blamed"] == 0
    for name in names:
        row = record["mistakes"][name]
        assert row["right"] == row["trials"] == 1, (name, row)


def test_an_all_white_candidate_does_not_take_the_blame_for_a_false_alarm(tmp_path):
    """The tiny bench's correct render of seed 0x3E00002D falsely alarms (p = 0.0016), and
    was blamed on no_pdf: at -r 32 24 no_pdf clips every pixel, its null model has almost
    no variance, and against it the submission's noise ratio came out 360 times the one
    against the truth, at which no test rejects.  A candidate now fits only near the
    truth's noise (harness.grade.mistakes.NOISE_SLACK): no mistake is blamed, and a real
    no_pdf render is still named, at its own noise."""
    pytest.importorskip("mitsuba", reason="Mitsuba 3 renders the ground truth")
    from harness.bench.mistakes import SIZES, scene_path
    from harness.grade import build_group
    from harness.grade.mistakes import NOISE_SLACK
    from harness.grade.submission import read_submission
    from renderer.imageio import write_png

    size = SIZES["tiny"]
    path = scene_path(size, size.scenes[0])
    config = Config.parse(size.flags, Config(semantics="course"))
    grader = build_group(path, config, k=size.k, ref_spp=None, cache_dir=tmp_path,
                         refresh=False, alpha=0.01, block=None, resolution=0.05).grader
    scene = load(path)

    def grade(cfg: Config):
        png = tmp_path / "submission.png"
        write_png(png, render(scene, cfg).mean)
        return grader.grade(read_submission(png, cfg.width, cfg.height))

    g = grade(config.with_(seed=0x3E00002D))
    assert g.verdict == "biased" and g.cause, g.summary
    white = next(r for r in g.cause["ranking"] if r["name"] == "no_pdf")
    assert white["p_value"] > 0.01 and white["noise"] > 100 * NOISE_SLACK, white
    assert not white["fits"] and g.cause["name"] not in CATALOGUE, g.cause
    g = grade(config.with_(seed=0x0D2B0001, mistake="no_pdf"))
    assert g.cause and g.cause["name"] == "no_pdf", g.summary


def test_a_fit_needing_far_more_noise_than_the_truth_does_not_fit():
    """harness.grade.mistakes.choose: a candidate whose family rejects nothing is still no
    fit when the submission's noise ratio against it is beyond NOISE_SLACK times the one
    against the truth; below it, the same family fits and is named."""
    from types import SimpleNamespace

    from harness.grade.mistakes import NOISE_SLACK, Fit, choose

    def family(reject: bool):
        blocks = SimpleNamespace(se=np.ones(4), tested=np.ones(4, dtype=bool),
                                 estimate=np.zeros(4))
        return SimpleNamespace(reject=reject, p_family=1e-9 if reject else 0.5, blocks=blocks,
                               all_blocks=blocks)

    far = Fit("white", "every pixel clips", family(False), 1.5 * NOISE_SLACK)
    other = Fit("other", "another mistake", family(True), 1.0)
    assert not far.fits and choose([far, other], None) is None
    near = Fit("white", "every pixel clips", family(False), 0.9 * NOISE_SLACK)
    assert near.fits and choose([near, other], None)["name"] == "white"


def test_bench_resumed_after_a_cut_counts_as_the_uninterrupted_run(tmp_path):
    """harness.bench mistakes --resume: a run stopped after its first round and resumed
    from the record it kept ends with the uninterrupted run's counts (every trial has its
    own seeds), and so does a run whose scenes' trials go to a pool of two processes; a
    record of another run (other planned trials: other seeds) is refused."""
    pytest.importorskip("mitsuba", reason="Mitsuba 3 renders the ground truth")
    from harness import jsonio
    from harness.bench.mistakes import SIZES, run
    from harness.executor import make_executor

    class Cut(Exception):
        pass

    kept = []

    def cut(record: dict) -> None:
        kept.append(json.loads(jsonio.dumps(record)))
        raise Cut

    def bench(**kw) -> dict:
        return run(SIZES["tiny"], cache_dir=tmp_path, truth="course", names=["no_cos"],
                   log=lambda _: None, **kw)

    with pytest.raises(Cut):
        bench(trials=2, keep=cut)
    assert kept[0]["trials"] == 1
    resumed, whole = bench(trials=2, resume=kept[0]), bench(trials=2)
    with make_executor("local", workers=2) as pool:
        pooled = bench(trials=2, executor=pool)
    for key in ("trials", "mistakes", "correct"):
        assert resumed[key] == whole[key] == pooled[key], key
    with pytest.raises(UserError, match="seeds"):
        bench(trials=3, resume=kept[0])


def test_bench_counts_only_a_tie_within_the_margin_as_indistinguishable():
    """harness.bench mistakes: an `ambiguous` cause is "indistinguishable here" only when
    every other tied candidate's expected image is within the naming margin of the true
    mistake's (close); a tie with a candidate far apart is a failure to name it, and
    naming the look-alike is still a wrong name."""
    from types import SimpleNamespace

    from harness.bench.mistakes import outcome

    def graded(name, also=()):
        return SimpleNamespace(verdict="biased", cause={"name": name, "also": list(also)})

    close = {"no_ns_area": 0.0}
    tie = graded("ambiguous", ["no_pdf", "no_ns_area"])
    assert outcome(tie, "no_pdf", close) == "indistinguishable"
    assert outcome(tie, "no_pdf", {}) == "unnamed"
    assert outcome(graded("ambiguous", ["no_pdf", "no_ns_area", "no_cos"]), "no_pdf",
                   close) == "unnamed"
    assert outcome(graded("ambiguous", ["no_cos", "no_ns_area"]), "no_pdf", close) == "unnamed"
    assert outcome(graded("no_ns_area"), "no_pdf", close) == "wrong:no_ns_area"
    assert outcome(graded("no_pdf"), "no_pdf", close) == "right"
    assert outcome(SimpleNamespace(verdict="consistent", cause=None), "no_pdf") == "missed"
