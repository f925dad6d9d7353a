"""Mitsuba's `path` with per-pixel second moments per RGB channel and third moments of
luminance.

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
    has weight 1, so the film's AOV is the mean of the squared samples."""

    def __init__(self, props):
        mi.SamplingIntegrator.__init__(self, props)
        self.nested = mi.load_dict({
            "type": "path",
            "max_depth": int(props.get("max_depth", -1)),
            "rr_depth": int(props.get("rr_depth", 5)),
            "hide_emitters": bool(props.get("hide_emitters", False)),
        })

    def sample(self, scene, sampler, ray, medium=None, active=True):
        value, valid, _ = self.nested.sample(scene, sampler, ray, medium, active)
        return value, valid, moments(value)

    def aov_names(self):
        return list(MOMENT_AOVS)

    def to_string(self):
        return f"CS184Moment[{self.nested}]"


PLUGIN = ("integrator", "cs184_moment", CS184Moment)
