"""The course's estimator, in expectation, as a Mitsuba integrator: the `course` truth.

The staff solution (`est_radiance_global_illumination` and its helpers, libpt31.so) traces
one path per sample and, at its vertices j = 1 … m (m = max_ray_depth):

* adds the emission the camera ray sees (zero bounce), kept when accumulating or m = 0;
* at a non-delta vertex adds β·direct light, by light sampling (`sample_L` of every light)
  or with -H by uniform hemisphere rays that add the emission they hit (estimated here by
  sampling the area lights, see `CS184Course.direct`), kept when accumulating or j = m
  (-o 0 keeps only bounce m);
* continues by BSDF sampling, and after a delta BSDF adds the emission of the next hit;
* never adds the emission an indirect ray finds after a non-delta vertex (the direct
  estimate counted it), and stops at an area light.

What the rays and samples see is the starter code's (renderer.semantics): light-sampled
area light is weighted by the distance d to the sampled point (AreaLight::sample_L's pdf is
a factor d too small), and an area light that a camera, delta-bounce or hemisphere ray hits
shows (L/A)·cos θ (its triangles' EmissionBSDF).  Emissive meshes emit nothing: the course
export gives them no emitter.  Delta lights are as in physics.  One emitter is sampled per
vertex, its weight scaled by the emitter count (Mitsuba's `sample_emitter_direction`), which
has the expectation of the course's sum over lights; Russian roulette after five vertices
is divided out; neither changes the expectation, only the noise.

The per-pixel second moments of each RGB channel and the luminance's second and third
moments are written as AOVs m2.R/G/B, Y2, Y3, as cs184_moment does for `path`, so the course
reference carries its variance and skewness too.  With `physical`, the same paths also give
the physical truth (AOVs P, p2 and PY2, PY3): the grader needs
both truths' expected images, and this costs one pass instead of this plus `path`, whose
MIS traces a second ray per vertex (harness.mitsuba.reference, "joint").

Imported only by `harness.mitsuba.plugins.register`, after the variant is set.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from harness.mitsuba.plugins.common import MOMENT_AOVS, moments

RR_DEPTH = 5  # vertices before roulette starts (Mitsuba's default rr_depth)


def _seen(scene, si, active):
    """What a ray that hit si sees of an emitter there: (course, physics).  The course's
    area-light triangles show (L/A)·cos θ from the front; physics sees the emitter's
    radiance (an area light's from its front).  No ray sees the CS184 sky or a delta light
    (cs184_hemisphere: eval 0)."""
    emitter = si.emitter(scene, active)
    value = emitter.eval(si, active)
    cos = mi.Frame3f.cos_theta(si.wi)
    area = si.shape.surface_area()
    course = dr.select(active & (cos > 0) & (area > 0), value * cos / area, 0.0)
    return course, dr.select(active, value, 0.0)


class CS184Course(mi.SamplingIntegrator):
    """Properties: `depth` (CS184's max ray depth m), `accumulate` (false: only bounce m,
    as -o 0), `hemisphere` (true: direct light by uniform hemisphere sampling, as -H),
    `physical` (true: also the physical truth from the same paths, see `aov_names`)."""

    def __init__(self, props):
        mi.SamplingIntegrator.__init__(self, props)
        self.depth = int(props.get("depth", 1))
        self.accumulate = bool(props.get("accumulate", True))
        self.hemisphere = bool(props.get("hemisphere", False))
        self.physical = bool(props.get("physical", False))

    @dr.syntax
    def sample(self, scene, sampler, ray, medium=None, active=True):
        """One path, two estimates: L with the course's weights and P with physics' (the
        same vertices, the same light samples).  Both are the course estimator's structure;
        P is unbiased for physics wherever the two truths see the same scene
        (harness.mitsuba.export.joint_gap says where they do not)."""
        ctx = mi.BSDFContext()
        m = self.depth
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        si = scene.ray_intersect(ray, active)
        keep0 = active & (self.accumulate or m == 0)
        course, physics = _seen(scene, si, active)
        L = dr.select(keep0, course, mi.Color3f(0.0))
        P = dr.select(keep0, physics, mi.Color3f(0.0))
        beta = mi.Color3f(1.0)        # path throughput
        j = mi.UInt32(1)              # the vertex about to be shaded
        active &= si.is_valid() & ~si.shape.is_emitter() & (m > 0)

        while dr.hint(active, label="cs184_course"):
            bsdf = si.bsdf(ray)
            delta = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta)
            keep = mi.Bool(self.accumulate) | (j == m)
            shade = active & ~delta & keep

            course, physics = self.direct(scene, sampler, ctx, si, bsdf, shade)
            L += beta * course
            P += beta * physics

            # continue by BSDF sampling; the last vertex continues only through a delta BSDF
            active &= (j < m) | delta
            bs, w = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active),
                                active)
            beta *= w
            active &= (bs.pdf > 0) & dr.any(beta != 0.0)
            ray = si.spawn_ray(si.to_world(bs.wo))
            si = scene.ray_intersect(ray, active)
            course, physics = _seen(scene, si, active)
            L += dr.select(active & delta & keep, beta * course, 0.0)
            P += dr.select(active & delta & keep, beta * physics, 0.0)
            active &= si.is_valid() & ~si.shape.is_emitter()
            j += 1

            rr = active & (j > RR_DEPTH)
            q = dr.minimum(dr.max(beta), 0.95)
            survive = sampler.next_1d(rr) < q
            beta = dr.select(rr, beta / q, beta)
            active &= ~rr | survive

        aovs = moments(L)
        if self.physical:
            aovs += [P[0], P[1], P[2], *moments(P)]
        return L, mi.Bool(True), aovs

    def direct(self, scene, sampler, ctx, si, bsdf, active):
        """One sample of the direct light at si, (course, physics): light sampling, the
        course's area-light weight a factor d larger; or, for hemisphere sampling, the
        integral a uniform hemisphere ray estimates — f·cos θ times what the ray first hits,
        over the hemisphere — by sampling the lights instead (same expectation, far less
        noise, so that the reference is not as heavy-tailed as the estimator it judges): a
        direction towards light e counts only where e is what the ray hits first, since any
        other light in front of it has its own samples, and a delta light, which no ray
        hits, not at all."""
        if self.hemisphere:
            ds, _ = scene.sample_emitter_direction(si, sampler.next_2d(active), False, active)
            area = active & ~ds.delta & (ds.pdf > 0)
            hit = scene.ray_intersect(si.spawn_ray(ds.d), area)
            area &= hit.emitter(scene, area) == ds.emitter
            f = bsdf.eval(ctx, si, si.to_local(ds.d), area)   # f·cos θ
            course, physics = _seen(scene, hit, area)
            return (dr.select(area, f * course / ds.pdf, 0.0),
                    dr.select(area, f * physics / ds.pdf, 0.0))
        ds, weight = scene.sample_emitter_direction(si, sampler.next_2d(active), True, active)
        f = bsdf.eval(ctx, si, si.to_local(ds.d), active)
        lit = active & (ds.pdf > 0)
        physics = dr.select(lit, f * weight, 0.0)
        course = dr.select(ds.delta, 1.0, ds.dist)  # AreaLight::sample_L's pdf: × d
        return dr.select(lit, physics * course, 0.0), physics

    def aov_names(self):
        """m2, Y2, Y3: the course estimate's moments (`common.moments`); with `physical`,
        P: the physical estimate, p2, PY2, PY3: its moments (the film's AOV is a per-pixel
        mean)."""
        names = list(MOMENT_AOVS)
        if self.physical:
            names += ["P.R", "P.G", "P.B", "p2.R", "p2.G", "p2.B", "PY2", "PY3"]
        return names

    def to_string(self):
        return (f"CS184Course[depth={self.depth}, accumulate={self.accumulate}, "
                f"hemisphere={self.hemisphere}, physical={self.physical}]")


PLUGIN = ("integrator", "cs184_course", CS184Course)
