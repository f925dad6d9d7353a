"""Our samplers against their own pdfs under Mitsuba's chi-square goodness-of-fit test.

Each sampler (cosine and uniform hemisphere, area-light solid angle, Beckmann microfacet,
the glass lobe choice) is wrapped as `mitsuba.chi2.ChiSquareTest` expects: uniform variates
in, directions out, and a pdf evaluated independently of the sampling code path.  Every
test runs at significance α = 0.01 with Šidák's correction over the tests of its family,
so the whole file has a false-alarm rate of about 1% per family.  The companion tests feed
a deliberately wrong pdf (a missing cosine, another roughness, swapped lobe weights) and
require rejection.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from numba import njit

from renderer.bsdf import (
    C_ALPHA,
    bsdf_sample,
    material_table,
    microfacet_pdf,
    microfacet_sample,
    schlick,
)
from renderer.lights import (
    L_N,
    L_POS,
    L_UX,
    L_UY,
    area_light_pdf,
    hit_area_light,
    light_table,
    sample_light,
)
from renderer.sampling import cosine_hemisphere, uniform_hemisphere
from renderer.scene import LIGHT_AREA, MAT_GLASS, MAT_MICROFACET, make_lights, make_materials

ALPHA = 0.01
SAMPLES = 400_000


def _mitsuba():
    """Mitsuba with a vectorized variant (mitsuba.chi2 does not run on scalar ones)."""
    try:
        from harness.mitsuba import import_mitsuba
    except ImportError:
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")
        mi = pytest.importorskip("mitsuba")
        mi.set_variant("llvm_ad_rgb")
        return mi
    mi = import_mitsuba()
    if mi.variant().startswith("scalar"):
        pytest.skip(f"mitsuba.chi2 needs a vectorized variant, harness.mitsuba chose "
                    f"{mi.variant()}", allow_module_level=True)
    return mi


mi = _mitsuba()
from mitsuba import chi2  # noqa: E402  (needs the variant set above)


def _np(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _run(sample_fn, pdf_fn, *, domain=None, res=101, tests=1, sample_dim=2) -> bool:
    """One chi-square test; ires=8 integrates the pdf finely."""
    test = chi2.ChiSquareTest(domain=domain or chi2.SphericalDomain(), sample_func=sample_fn,
                              pdf_func=pdf_fn, sample_dim=sample_dim, sample_count=SAMPLES,
                              res=res, ires=8, seed=7)
    ok = test.run(significance_level=ALPHA, test_count=tests, quiet=True)
    if not ok:
        print(test.messages)
    return ok


def _dirs(v: np.ndarray):
    return mi.Vector3f(v.astype(np.float32))


# --- batch wrappers (test scaffolding around the scalar kernels) ------------------------

@njit(cache=True)
def _cosine_batch(u):
    out = np.empty((3, u.shape[1]))
    for i in range(u.shape[1]):
        out[0, i], out[1, i], out[2, i], _ = cosine_hemisphere(u[0, i], u[1, i])
    return out


@njit(cache=True)
def _uniform_batch(u):
    out = np.empty((3, u.shape[1]))
    for i in range(u.shape[1]):
        out[0, i], out[1, i], out[2, i] = uniform_hemisphere(u[0, i], u[1, i])
    return out


@njit(cache=True)
def _light_batch(lt, p, u):
    """Directions to the light, each kept with probability (1 − 4a²)(1 − 4b²) of the sampled
    point's light coordinates (a, b) ∈ [−½, ½]² (third variate): the target density then
    tapers to zero at the light's outline, where a jump would defeat the numerical
    integration of the pdf, and the histogram stays a plain count."""
    out = np.empty((3, u.shape[1]))
    weight = np.empty(u.shape[1])
    for i in range(u.shape[1]):
        x, y, z, _, pdf, _, _, _ = sample_light(lt, 0, p[0], p[1], p[2], u[0, i], u[1, i])
        out[0, i], out[1, i], out[2, i] = x, y, z
        a, b = u[0, i] - 0.5, u[1, i] - 0.5
        keep = pdf > 0 and u[2, i] < (1 - 4 * a * a) * (1 - 4 * b * b)
        weight[i] = 1.0 if keep else 0.0
    return out, weight


@njit(cache=True)
def _light_pdf_batch(lt, p, w):
    """area_light_pdf times the same taper, found from where the direction meets the
    light (an independent path: ray–parallelogram intersection, not the sampler)."""
    out = np.empty(w.shape[1])
    for i in range(w.shape[1]):
        pdf = area_light_pdf(lt, 0, p[0], p[1], p[2], w[0, i], w[1, i], w[2, i])
        if pdf > 0:
            t = hit_area_light(lt, 0, p[0], p[1], p[2], w[0, i], w[1, i], w[2, i],
                               0.0, np.inf)
            q = p + t * w[:, i] - lt[0, L_POS:L_POS + 3]
            a, b = q @ lt[0, L_UX:L_UX + 3], q @ lt[0, L_UY:L_UY + 3]
            pdf *= (1 - 4 * a * a) * (1 - 4 * b * b)
        out[i] = pdf
    return out


@njit(cache=True)
def _microfacet_batch(alpha, wo, u):
    """Sampled directions, each kept with probability cos θi (third variate), so that the
    target density goes to zero at the horizon instead of jumping there."""
    out = np.empty((3, u.shape[1]))
    weight = np.empty(u.shape[1])
    for i in range(u.shape[1]):
        x, y, z, pdf = microfacet_sample(alpha, wo[0], wo[1], wo[2], u[0, i], u[1, i])
        out[0, i], out[1, i], out[2, i] = x, y, z
        weight[i] = 1.0 if pdf > 0 and u[2, i] < z else 0.0
    return out, weight


@njit(cache=True)
def _microfacet_pdf_batch(alpha, wo, w):
    out = np.empty(w.shape[1])
    for i in range(w.shape[1]):
        out[i] = microfacet_pdf(alpha, wo[0], wo[1], wo[2], w[0, i], w[1, i], w[2, i]) * \
            max(w[2, i], 0.0)
    return out


@njit(cache=True)
def _glass_lobes(mt, wo, u):
    """The sampled lobe (0 reflect, 1 refract) spread over [lobe, lobe + 1) by a second
    variate, so a 1-D histogram on [0, 2] measures the lobe probabilities."""
    out = np.empty(u.shape[1])
    for i in range(u.shape[1]):
        _, _, z, _, _, _, _ = bsdf_sample(mt, 0, wo[0], wo[1], wo[2], 0.5, 0.5, u[0, i])
        out[i] = (0.0 if z * wo[2] > 0 else 1.0) + u[1, i]
    return out


# --- hemispheres ------------------------------------------------------------------------

def _cos_pdf(w):
    return mi.Float(np.maximum(_np(w)[2], 0.0) / math.pi)


def _uniform_pdf(w):
    return mi.Float(np.where(_np(w)[2] > 0, 1.0 / (2 * math.pi), 0.0))


def test_cosine_hemisphere():
    assert _run(lambda u: _dirs(_cosine_batch(_np(u))), _cos_pdf, tests=2)


def test_uniform_hemisphere():
    assert _run(lambda u: _dirs(_uniform_batch(_np(u))), _uniform_pdf, tests=2)


def test_wrong_hemisphere_pdf_is_rejected():
    assert not _run(lambda u: _dirs(_cosine_batch(_np(u))), _uniform_pdf)


# --- area light ---------------------------------------------------------------------------

LIGHTS = {
    "rectangle": dict(position=(0.2, 1.0, -0.1), direction=(0, -1, 0), dim_x=(0.6, 0, 0),
                      dim_y=(0, 0, 0.8)),
    "sheared": dict(position=(-0.3, 0.8, 0.2), direction=(0, -1, 0), dim_x=(0.7, 0, 0.2),
                    dim_y=(0.3, 0, 0.5)),
    "tilted": dict(position=(0.5, 0.4, 0.0), direction=(-1, -1, 0), dim_x=(0.3, -0.3, 0),
                   dim_y=(0, 0, 0.9)),
}
P = np.array([0.1, 0.4, 0.15])  # close: the lights subtend a large solid angle


def _light(name):
    return light_table(make_lights([{"kind": LIGHT_AREA, "radiance": (1, 1, 1),
                                     **LIGHTS[name]}]))


def _light_sampler(lt):
    def sample(u):
        w, weight = _light_batch(lt, P, _np(u))
        return _dirs(w), mi.Float(weight.astype(np.float32))
    return sample


@pytest.mark.parametrize("name", sorted(LIGHTS))
def test_area_light_solid_angle(name):
    lt = _light(name)
    assert _run(_light_sampler(lt), lambda w: mi.Float(_light_pdf_batch(lt, P, _np(w))),
                res=201, tests=len(LIGHTS), sample_dim=3)


def test_area_light_without_cosine_is_rejected():
    lt = _light("tilted")

    def area_pdf(w):  # d²/A: the cos θ_light factor dropped
        pdf = _light_pdf_batch(lt, P, _np(w))
        cos = np.abs(_np(w).T @ lt[0, L_N:L_N + 3])
        return mi.Float(pdf * cos)

    assert not _run(_light_sampler(lt), area_pdf, res=201, sample_dim=3)


# --- microfacet ---------------------------------------------------------------------------

CASES = [(0.1, 0.0), (0.3, 40.0), (0.3, 75.0), (0.7, 60.0)]


def _wo(theta_deg):
    t = math.radians(theta_deg)
    return np.array([math.sin(t), 0.0, math.cos(t)])


def _mf_sampler(alpha, wo):
    def sample(u):
        w, weight = _microfacet_batch(alpha, wo, _np(u))
        return _dirs(w), mi.Float(weight.astype(np.float32))
    return sample


@pytest.mark.parametrize("alpha,theta", CASES)
def test_microfacet_sampling(alpha, theta):
    wo = _wo(theta)
    assert _run(_mf_sampler(alpha, wo),
                lambda w: mi.Float(_microfacet_pdf_batch(alpha, wo, _np(w))),
                res=151, tests=len(CASES), sample_dim=3)


def test_microfacet_material_samples_its_alpha():
    mt = material_table(make_materials([{"kind": MAT_MICROFACET, "alpha": 0.25}]))
    assert mt[0, C_ALPHA] == 0.25
    wo = _wo(30.0)
    x = bsdf_sample(mt, 0, *wo, 0.3, 0.7, 0.0)
    assert x[:4] == microfacet_sample(0.25, *wo, 0.3, 0.7)


def test_wrong_microfacet_pdf_is_rejected():
    wo = _wo(40.0)
    assert not _run(_mf_sampler(0.3, wo),
                    lambda w: mi.Float(_microfacet_pdf_batch(0.36, wo, _np(w))), res=151,
                    sample_dim=3)


# --- glass ---------------------------------------------------------------------------------

IOR = 1.5
GLASS_ANGLES = [0.0, 50.0, 80.0, 130.0, 150.0]  # > 90°: wo inside (130°: total reflection)


def _glass():
    return material_table(make_materials([{"kind": MAT_GLASS, "ior": IOR,
                                           "reflectance": (1, 1, 1),
                                           "transmittance": (1, 1, 1)}]))


def _lobe_sampler(mt, wo):
    return lambda u: mi.Vector1f(_glass_lobes(mt, wo, _np(u))[None].astype(np.float32))


def _lobe_pdf(r):
    return lambda x: mi.Float(np.where(_np(x) < 1.0, r, 1.0 - r))


def _reflect_probability(wo):
    """Schlick's R at θo, or 1 under total internal reflection (independent of bsdf.py)."""
    eta = 1 / IOR if wo[2] >= 0 else IOR
    if eta * eta * (1 - wo[2] ** 2) > 1:
        return 1.0
    r0 = ((1 - IOR) / (1 + IOR)) ** 2
    return r0 + (1 - r0) * (1 - abs(wo[2])) ** 5


@pytest.mark.parametrize("theta", GLASS_ANGLES)
def test_glass_lobe_probabilities(theta):
    mt, wo = _glass(), _wo(theta)
    r = _reflect_probability(wo)
    assert _run(_lobe_sampler(mt, wo), _lobe_pdf(r),
                domain=chi2.LineDomain([0.0, 2.0]), res=100, tests=len(GLASS_ANGLES))


def test_glass_with_swapped_lobes_is_rejected():
    mt, wo = _glass(), _wo(80.0)
    r = _reflect_probability(wo)
    assert not _run(_lobe_sampler(mt, wo), _lobe_pdf(1.0 - r),
                    domain=chi2.LineDomain([0.0, 2.0]), res=100)


@pytest.mark.parametrize("theta", GLASS_ANGLES)
def test_glass_directions_and_weights(theta):
    """Each lobe's direction obeys the mirror law or Snell's law, and its path weight
    f·|cos θi|/pdf is the reflectance, or the transmittance times (η_wo/η_wi)²."""
    mt, wo = _glass(), _wo(theta)
    r = _reflect_probability(wo)
    eta = 1 / IOR if wo[2] >= 0 else IOR
    for u in (0.0, 0.999999):
        x, y, z, pdf, f, _, _ = bsdf_sample(mt, 0, *wo, 0.5, 0.5, u)
        weight = f * abs(z) / pdf
        if z * wo[2] > 0:  # reflected
            np.testing.assert_allclose([x, y, z], [-wo[0], -wo[1], wo[2]], atol=1e-12)
            assert pdf == pytest.approx(r if u < r else 1.0)
            assert weight == pytest.approx(1.0)
        else:
            assert u >= r
            sin_i = math.hypot(x, y)
            assert sin_i == pytest.approx(eta * math.hypot(wo[0], wo[1]))
            assert pdf == pytest.approx(1 - r)
            assert weight == pytest.approx(eta * eta)
    assert schlick(1.0, IOR) == pytest.approx(0.04)
