"""Mitsuba's `path` with per-pixel second moments per RGB channel and third moments of
luminance; or the difference of two `path` depths on one random stream, with its moments.

Imported only by `harness.mitsuba.plugins.register`, after the variant is set: the class
subclasses the variant's own.
"""

from __future__ import annotations

import mitsuba as mi

from harness.mitsuba.plugins.common import MOMENT_AOVS, moments


class CS184Moment(mi.SamplingIntegrator):
    """`path` plus per-pixel second moments *per RGB channel* as AOVs m2.R/G/B, and the
    luminance's second and third moments as Y2, Y3 (`common.moments`).

    Mitsuba's own `moment` integrator squares the sample's XYZ values
    (src/integrators/moment.cpp: srgb_to_xyz, then dr::square), from which the
    per-channel RGB variance cannot be recovered.  With a box filter every sample
    has weight 1, so the film's AOV is the mean of the squared samples.

    With `minus_depth` d (a bounce-only reference): each sample is path at max_depth
    minus path at max_depth d, the second run on a clone of the sampler, so both draw the
    same random numbers.  Both are unbiased whatever they draw, so their difference is
    unbiased for the difference of the expectations; and `path` draws its numbers vertex by
    vertex, so the two share every vertex before the last and the sample is just the light
    of the last bounce, with the variance of that light alone.  Two independent renders
    would give the same mean with the variance of both whole images added: on the course's
    CBspheres_lambertian `-m 5 -o 0` (128×96, 256 spp) 600× our own render's."""

    def __init__(self, props):
        mi.SamplingIntegrator.__init__(self, props)
        self.nested = self._path(props, int(props.get("max_depth", -1)))
        self.minus = (self._path(props, int(props["minus_depth"]))
                      if "minus_depth" in props else None)

    @staticmethod
    def _path(props, depth: int):
        return mi.load_dict({
            "type": "path",
            "max_depth": depth,
            "rr_depth": int(props.get("rr_depth", 5)),
            "hide_emitters": bool(props.get("hide_emitters", False)),
        }, parallel=False)  # nested in the scene's own parse (export.load_export)

    def sample(self, scene, sampler, ray, medium=None, active=True):
        twin = None if self.minus is None else sampler.clone()
        value, valid, _ = self.nested.sample(scene, sampler, ray, medium, active)
        if twin is not None:
            less, _, _ = self.minus.sample(scene, twin, ray, medium, active)
            value = value - less
        return value, valid, moments(value)

    def aov_names(self):
        return list(MOMENT_AOVS)

    def to_string(self):
        less = "" if self.minus is None else f" minus {self.minus}"
        return f"CS184Moment[{self.nested}{less}]"


PLUGIN = ("integrator", "cs184_moment", CS184Moment)
