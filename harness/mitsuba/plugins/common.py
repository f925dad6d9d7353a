"""What the CS184 plugins share: property access, and the sample records that Mitsuba's
Python bindings build differently in JIT and scalar variants.

Imported only after the variant is set (harness.mitsuba.import_mitsuba): `mi.Float` and the
record types are the variant's.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

JIT = dr.is_jit_v(mi.Float)
# Rec. 709 luminance, harness.compare.LUMINANCE_WEIGHTS (not imported: that module loads
# the image metrics' libraries into every Mitsuba worker); tests/test_reference.py checks
# that the two agree.
LUMINANCE = (0.2126, 0.7152, 0.0722)
MOMENT_AOVS = ["m2.R", "m2.G", "m2.B", "Y2", "Y3"]  # what `moments` returns, in order


def moments(value) -> list:
    """The per-sample moments every moment integrator writes as AOVs (the film averages
    them per pixel): each RGB channel squared, for the variance of each channel, and the
    luminance squared and cubed, for the skewness of the pixel's luminance
    (harness.compare.block_skewness); RGB second moments alone give no third cumulant."""
    y = LUMINANCE[0] * value[0] + LUMINANCE[1] * value[1] + LUMINANCE[2] * value[2]
    return [value[0] * value[0], value[1] * value[1], value[2] * value[2], y * y, y * y * y]


def rgb(props, name: str, default=(0.0, 0.0, 0.0)):
    """An RGB property as the variant's Color3f."""
    return mi.Color3f(props.get(name, mi.ScalarColor3d(*default)))


def direction_sample(emitter, it, p, d, dist, pdf):
    """A delta-style DirectionSample3f (built field by field: dr.zeros cannot build this
    struct in scalar variants)."""
    return mi.DirectionSample3f(p=p, n=-d, uv=mi.Point2f(0.0), time=it.time, pdf=pdf,
                                delta=mi.Bool(True), d=d, dist=dist,
                                emitter=mi.EmitterPtr(emitter) if JIT else emitter)


def bsdf_sample(wo, pdf, eta, component, sampled_type):
    """A BSDFSample3f with the given fields, zero elsewhere."""
    bs = dr.zeros(mi.BSDFSample3f) if JIT else mi.BSDFSample3f()
    bs.wo, bs.pdf, bs.eta = wo, pdf, eta
    bs.sampled_component, bs.sampled_type = component, sampled_type
    return bs


def fmt(c) -> str:
    """An RGB value as "r, g, b" for to_string."""
    return ", ".join(f"{float(x):g}" for x in (c[0], c[1], c[2]))


def refract_cs184(wi, ior):
    """CS184 BSDF::refract in the local frame (wi is towards the viewer): the index
    ratio η = n_from/n_to, the refracted direction, and whether TIR happens."""
    cos_o = mi.Frame3f.cos_theta(wi)
    eta = dr.select(cos_o >= 0, 1.0 / ior, ior)
    k = 1.0 - eta * eta * (1.0 - cos_o * cos_o)
    tir = k < 0
    z = dr.sqrt(dr.maximum(k, 0.0))
    wt = mi.Vector3f(-eta * wi.x, -eta * wi.y, dr.select(cos_o > 0, -z, z))
    return eta, wt, tir


DELTA_R = mi.BSDFFlags.DeltaReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
DELTA_T = (mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.FrontSide
           | mi.BSDFFlags.BackSide | mi.BSDFFlags.NonSymmetric)


class Delta(mi.BSDF):
    """Shared parts of the two delta BSDFs (glass, refraction): no density to evaluate."""

    def eval(self, ctx, si, wo, active=True):
        return mi.Color3f(0.0)

    def pdf(self, ctx, si, wo, active=True):
        return mi.Float(0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        return mi.Color3f(0.0), mi.Float(0.0)
