"""Light transport: the homework's Parts 3–4 as one iterative numba path tracer.

The homework writes it recursively (`est_radiance_global_illumination` →
`zero_bounce_radiance` + `at_least_one_bounce_radiance`); here the same estimator is a loop
over path vertices j = 1 … m (m = `max_ray_depth`) carrying the throughput β:

* j = 0: the emission the camera ray sees (`zero_bounce_radiance`), kept when
  accumulating or when m = 0.
* at vertex j of a non-delta BSDF: β · direct light (`one_bounce_radiance`: light
  sampling, or uniform hemisphere sampling with `-H`), kept when accumulating or j = m
  (`-o 0` keeps only the light that took exactly m bounces).
* then a BSDF sample continues the path (always to vertex 2, later with Russian roulette
  of termination probability q, β /= 1 − q).  The emission an indirect ray hits is NOT
  added (the direct estimate at the previous vertex already counted it), except after a
  delta BSDF (mirror, glass), whose direct estimate is zero: there the emission of the
  next hit is added as this vertex's j-bounce light, as the homework does for Part 3-2.

So m = 0 is emission only, m = 1 adds direct light, m = k has the paths of up to k
bounces: Mitsuba's `path` with max_depth = m + 1.

What emits: area lights (hit as geometry, see renderer.lights) and any material with a
nonzero emission column (towards its shading normal's side), both one-sided.  The course's
code differs here, and `--semantics course` renders it its way through the packed tables
(renderer.semantics): its meshes of emission material emit nothing (material_table zeroes
their emission), and its area-light triangles show (L/A)·cos θ to camera rays,
delta-bounce rays and hemisphere samples (light_table).
Hemisphere-sampled direct light sees exactly those emitters; light sampling sees the
scene's lights.  Neither sees a miss: a ray that leaves the scene returns black (the
infinite hemisphere light is reached by light sampling only).

Russian roulette here has the fixed termination probability of Config.roulette (the
homework write-ups use 0.35).  The staff solution (libpt31.so, at_least_one_bounce_radiance)
continues with probability clamp(10·Y(f), 0, 1) of the sampled BSDF value f instead, always
on, divided out, and never on the first bounce when max depth > 1; the course semantics
runs that rule (`_survival`), so its noise is the staff binary's.  Both are unbiased.

Two estimators, one walk: `path_radiance` follows a camera ray for the physical and the
course estimator at once when asked (renderer.render.render_joint).  The semantics change
what a sample weighs, never where it goes, so each keeps its own throughput and its own
roulette, and the walk goes on while either is alive; either one computed alone gets the
same numbers bit for bit.

Random numbers: rand01(seed, pixel, sample, dim), evaluated as `draw(stream, dim)`, with
dim 0, 1 the position in the pixel and dims from 2 up drawn in a fixed order along the
path: at each vertex the direct-light samples (a fixed count), then three for the BSDF
sample and one for the roulette, kept whether or not a rule draws it.  So the image does
not depend on threads, and the two semantics read the same number at each step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit, uint64

from renderer.accel import (
    _traverse,  # bvh_first_hit's traversal, outside accel.py
    any_hit,
    any_hit4,
    closest_hit,
    hit_normal,
    prim_material,
    stack_array,
)
from renderer.bsdf import C_EMIT, C_KIND, bsdf_f, bsdf_sample, is_delta
from renderer.lights import (
    L_HIT,
    L_HIT_COS,
    L_N,
    L_RAD,
    hit_area_light,
    is_delta_light,
    sample_light_pair,
)
from renderer.mistakes import (
    BVH_FIRST_HIT,
    DIVIDE_BY_LIGHTS,
    DOUBLE_EMISSION,
    HEMISPHERE_PDF_PI,
    NO_COS,
    NO_NS_AREA,
    NO_PDF,
    NO_SHADOW_EPS,
    NO_ZERO_BOUNCE,
    RR_NOT_DIVIDED,
)
from renderer.rng import _INV_2_53, _K_DIM, _K_PIXEL, _K_SAMPLE, _K_SEED, _S11, _mix
from renderer.sampling import INV_2PI, INV_PI, onb, to_local, to_world, uniform_hemisphere
from renderer.scene import MAT_EMISSION

INF = math.inf


@njit(cache=True, inline="always")
def sample_stream(seed, pixel, sample):
    """renderer.rng.hash4's key chain up to the dimension: computed once per camera
    sample, so that `draw(stream, dim)` == rand01(seed, pixel, sample, dim) costs one mix
    instead of four (tests/test_integrator.py checks the equality bit for bit)."""
    h = _mix(uint64(seed) * _K_SEED + _K_PIXEL)
    h = _mix(h + uint64(pixel) * _K_PIXEL)
    return _mix(h + uint64(sample) * _K_SAMPLE)


@njit(cache=True, inline="always")
def draw(stream, dim):
    """rand01(seed, pixel, sample, dim) for stream = sample_stream(seed, pixel, sample)."""
    return float(_mix(stream + uint64(dim) * _K_DIM) >> _S11) * _INV_2_53


@njit(cache=True, inline="always")
def _nearer_light(lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax, t, prim, b1, b2):
    """(t, prim, b1, b2, light) of `trace` given the BVH's hit (t, prim, b1, b2): an area
    light in front of it, or before tmax on a miss, wins."""
    light = -1
    far = t if prim >= 0 else tmax
    for k in range(area_idx.shape[0]):
        i = area_idx[k]
        tl = hit_area_light(lt, i, ox, oy, oz, dx, dy, dz, tmin, far)
        if tl >= 0.0:
            t, far, light, prim = tl, tl, i, -1
    return t, prim, b1, b2, light


@njit(cache=True)
def trace(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Closest hit among the BVH's primitives and the area lights.

    Returns (t, prim, b1, b2, light): prim ≥ 0 for a primitive, light ≥ 0 for an area
    light (then prim = −1); both −1 on a miss."""
    t, prim, b1, b2 = INF, -1, 0.0, 0.0
    if has_prims:
        t, prim, b1, b2 = closest_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax)
    return _nearer_light(lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax, t, prim, b1, b2)


@njit(cache=True)
def trace_first_hit(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """`trace` with the mistake `bvh_first_hit` (renderer.mistakes): the BVH's hit is
    that of the first leaf that has one, nearest box first, as the shadow-ray traversal
    stops, not the closest.

    A function of its own, so that `trace` holds one traversal, the correct one: with
    both inlined there, every compile of `trace` compiled two (seconds of a cold
    start)."""
    t, prim, b1, b2 = INF, -1, 0.0, 0.0
    if has_prims:
        t, prim, b1, b2 = _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, True, None)
    return _nearer_light(lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax, t, prim, b1, b2)


@njit(cache=True, inline="always")
def trace_as(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax, mistake):
    """`trace`, or `trace_first_hit` when that is the mistake switched on."""
    if mistake == BVH_FIRST_HIT:
        return trace_first_hit(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin,
                               tmax)
    return trace(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax)


@njit(cache=True)
def occluded(acc, has_prims, lt, area_idx, ox, oy, oz, dxs, dys, dzs, tmin, tmaxs, live):
    """Shadow rays from one point: bit r is set when ray r of `live` (direction dxs[r],
    dys[r], dzs[r]) has anything, primitive or area light, in [tmin, tmaxs[r]]."""
    hit = 0
    for r in range(4):
        if live >> r & 1:
            for k in range(area_idx.shape[0]):
                if hit_area_light(lt, area_idx[k], ox, oy, oz, dxs[r], dys[r], dzs[r],
                                  tmin, tmaxs[r]) >= 0.0:
                    hit |= 1 << r
                    break
    live &= ~hit
    if live == 0 or not has_prims:
        return hit
    if live & (live - 1) == 0:  # one ray: the single-ray traversal is cheaper
        r = 0 if live == 1 else 1 if live == 2 else 2 if live == 4 else 3
        if any_hit(acc, ox, oy, oz, dxs[r], dys[r], dzs[r], tmin, tmaxs[r]):
            hit |= live
        return hit
    return hit | any_hit4(acc, ox, oy, oz, dxs, dys, dzs, tmin, tmaxs, live)


@njit(cache=True)
def emitted(acc, mt, lt, prim, light, b1, b2, px, py, pz, dx, dy, dz):
    """Radiance emitted towards −d by what a ray of direction d hit at p: an area light's
    radiance on its front side, or a material's emission on the side its shading normal
    faces (both one-sided, like Mitsuba's area emitter); an area light's as its table
    row says (the course semantics' (L/A)·cos θ, see renderer.lights)."""
    if light >= 0:
        cos = -(dx * lt[light, L_N] + dy * lt[light, L_N + 1] + dz * lt[light, L_N + 2])
        if cos > 0.0:
            s = lt[light, L_HIT] * (cos if lt[light, L_HIT_COS] != 0.0 else 1.0)
            return lt[light, L_RAD] * s, lt[light, L_RAD + 1] * s, lt[light, L_RAD + 2] * s
        return 0.0, 0.0, 0.0
    if prim >= 0:
        m = prim_material(acc, prim)
        er, eg, eb = mt[m, C_EMIT], mt[m, C_EMIT + 1], mt[m, C_EMIT + 2]
        if er == 0.0 and eg == 0.0 and eb == 0.0:
            return 0.0, 0.0, 0.0
        nx, ny, nz = hit_normal(acc, prim, b1, b2, px, py, pz)
        if dx * nx + dy * ny + dz * nz < 0.0:
            return er, eg, eb
    return 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def _black(r, g, b) -> bool:
    return r == 0.0 and g == 0.0 and b == 0.0


@njit(cache=True)
def direct_importance(acc, has_prims, mt, lt, lt1, alive, area_idx, ns_area, eps, m,
                      px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz,
                      wox, woy, woz, stream, dim, mistake):
    """`estimate_direct_lighting_importance`: ns_area samples of every non-delta light,
    one of every delta light, each weighted f·L·cos θ/pdf and kept if its shadow ray
    (tmin = eps, tmax = dist − eps) is clear.  Estimator 0 reads the lights' formulas from
    lt, estimator 1 from lt1 (the other semantics), each where `alive` has its bit: both
    share every sample and shadow ray, since the semantics change a sample's pdf, never
    its direction or radiance (renderer.lights.sample_light_pair).
    Returns (r0, g0, b0, r1, g1, b1, shadow_rays, dim).

    The samples of a light go in groups of four: four are drawn, then their shadow rays
    are traced together (`occluded`), then the unoccluded ones are added in sample order,
    so the sums are those of one sample at a time, bit for bit.  mistake: the code of a
    renderer.mistakes entry switched on (0 = none)."""
    l0r = l0g = l0b = l1r = l1g = l1b = 0.0
    t0 = 0.0 if mistake == NO_SHADOW_EPS else eps
    shadow = 0
    # per sample of a group: direction, tmax, each estimator's contribution if unoccluded
    wxs, wys, wzs, tms, c0r, c0g, c0b, c1r, c1g, c1b = carray(stack_array(np.float64, 40),
                                                              (10, 4))
    wxs[:], wys[:], wzs[:], tms[:] = 0.0, 0.0, 0.0, 0.0
    for i in range(lt.shape[0]):
        ns = 1 if is_delta_light(int(lt[i, 0])) else ns_area
        s0r = s0g = s0b = s1r = s1g = s1b = 0.0
        for first in range(0, ns, 4):
            live0 = live1 = 0
            for r in range(min(4, ns - first)):
                u1 = draw(stream, dim)
                u2 = draw(stream, dim + 1)
                dim += 2
                wx, wy, wz, dist, pdf, pdf1, er, eg, eb = sample_light_pair(
                    lt, lt1, i, px, py, pz, u1, u2)
                if _black(er, eg, eb):
                    continue
                ok0 = (alive & 1) != 0 and pdf > 0.0
                ok1 = (alive & 2) != 0 and pdf1 > 0.0
                if not (ok0 or ok1):
                    continue
                wix, wiy, wiz = to_local(wx, wy, wz, tx, ty, tz, bx, by, bz, nx, ny, nz)
                if wiz <= 0.0:
                    continue
                fr, fg, fb = bsdf_f(mt, m, wox, woy, woz, wix, wiy, wiz)
                if _black(fr, fg, fb):
                    continue
                if ok0:
                    s = _weight(wiz, pdf, mistake, False)
                    live0 |= 1 << r
                    c0r[r], c0g[r], c0b[r] = fr * er * s, fg * eg * s, fb * eb * s
                if ok1:
                    s = _weight(wiz, pdf1, mistake, False)
                    live1 |= 1 << r
                    c1r[r], c1g[r], c1b[r] = fr * er * s, fg * eg * s, fb * eb * s
                wxs[r], wys[r], wzs[r], tms[r] = wx, wy, wz, dist - eps
            live = live0 | live1
            if live == 0:
                continue
            blocked = occluded(acc, has_prims, lt, area_idx, px, py, pz,
                               (wxs[0], wxs[1], wxs[2], wxs[3]),
                               (wys[0], wys[1], wys[2], wys[3]),
                               (wzs[0], wzs[1], wzs[2], wzs[3]), t0,
                               (tms[0], tms[1], tms[2], tms[3]), live)
            for r in range(4):
                if live >> r & 1:
                    shadow += 1
                    if not blocked >> r & 1:
                        if live0 >> r & 1:
                            s0r += c0r[r]
                            s0g += c0g[r]
                            s0b += c0b[r]
                        if live1 >> r & 1:
                            s1r += c1r[r]
                            s1g += c1g[r]
                            s1b += c1b[r]
        if mistake == NO_NS_AREA:
            ns = 1
        l0r, l0g, l0b = l0r + s0r / ns, l0g + s0g / ns, l0b + s0b / ns
        l1r, l1g, l1b = l1r + s1r / ns, l1g + s1g / ns, l1b + s1b / ns
    if mistake == DIVIDE_BY_LIGHTS:
        k = lt.shape[0]
        l0r, l0g, l0b, l1r, l1g, l1b = l0r / k, l0g / k, l0b / k, l1r / k, l1g / k, l1b / k
    return l0r, l0g, l0b, l1r, l1g, l1b, shadow, dim


@njit(cache=True, inline="always")
def _weight(cos, pdf, mistake, uniform):
    """cos θ/pdf of a direct-light sample, or what the mistakes no_cos, no_pdf and (for a
    `uniform` hemisphere sample) hemisphere_pdf_pi make of it; `pdf` is the true one."""
    if mistake == NO_COS:
        cos = 1.0
    if mistake == NO_PDF:
        return cos
    if uniform and mistake == HEMISPHERE_PDF_PI:
        return cos / INV_PI
    return cos / pdf


@njit(cache=True)
def direct_hemisphere(acc, has_prims, mt, lt, mt1, lt1, alive, area_idx, ns_area, eps, m,
                      px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz,
                      wox, woy, woz, stream, dim, mistake):
    """`estimate_direct_lighting_hemisphere`: lights × ns_area uniform hemisphere rays
    (the homework's count), each adding the emission it hits times f·cos θ/(1/2π), that
    emission as (mt, lt) say for estimator 0 and as (mt1, lt1) for estimator 1, each where
    `alive` has its bit.  Returns (r0, g0, b0, r1, g1, b1, rays, dim)."""
    n = lt.shape[0] * ns_area
    l0r = l0g = l0b = l1r = l1g = l1b = 0.0
    for _ in range(n):
        u1 = draw(stream, dim)
        u2 = draw(stream, dim + 1)
        dim += 2
        wix, wiy, wiz = uniform_hemisphere(u1, u2)
        wx, wy, wz = to_world(wix, wiy, wiz, tx, ty, tz, bx, by, bz, nx, ny, nz)
        t, prim, b1, b2, light = trace_as(acc, has_prims, lt, area_idx, px, py, pz, wx, wy, wz,
                                       0.0 if mistake == NO_SHADOW_EPS else eps, INF,
                                       mistake)
        if prim < 0 and light < 0:
            continue
        hx, hy, hz = px + t * wx, py + t * wy, pz + t * wz
        e0r = e0g = e0b = e1r = e1g = e1b = 0.0
        if alive & 1:
            e0r, e0g, e0b = emitted(acc, mt, lt, prim, light, b1, b2, hx, hy, hz, wx, wy, wz)
        if alive & 2:
            e1r, e1g, e1b = emitted(acc, mt1, lt1, prim, light, b1, b2, hx, hy, hz,
                                    wx, wy, wz)
        if _black(e0r, e0g, e0b) and _black(e1r, e1g, e1b):
            continue
        fr, fg, fb = bsdf_f(mt, m, wox, woy, woz, wix, wiy, wiz)
        s = _weight(wiz, INV_2PI, mistake, True)
        if not _black(e0r, e0g, e0b):
            l0r, l0g, l0b = l0r + fr * e0r * s, l0g + fg * e0g * s, l0b + fb * e0b * s
        if not _black(e1r, e1g, e1b):
            l1r, l1g, l1b = l1r + fr * e1r * s, l1g + fg * e1g * s, l1b + fb * e1b * s
    d = lt.shape[0] if mistake == NO_NS_AREA else n
    if d > 0:
        l0r, l0g, l0b, l1r, l1g, l1b = l0r / d, l0g / d, l0b / d, l1r / d, l1g / d, l1b / d
    return l0r, l0g, l0b, l1r, l1g, l1b, n, dim


@njit(cache=True, inline="always")
def _survival(fr, fg, fb, w, stream, dim, j, max_depth, roulette, staff, mistake):
    """The weight |cos θ|/pdf `w` of a BSDF sample after Russian roulette, 0 where the
    path ends.  staff: the staff solution's rule (the course semantics): continue with
    p = clamp(10·Y(f), 0, 1) of the sampled BSDF value f, w /= p, at every bounce but the
    first when max_depth > 1; else the fixed termination probability `roulette` from the
    second bounce on.  The roulette's number is draw(stream, dim), one dimension kept for
    it at every vertex whether or not a rule uses it, so that the two semantics follow a
    path with the same numbers (render_joint)."""
    if staff:
        if j == 1 and max_depth > 1:
            return w
        p = min(max(10.0 * (0.2126 * fr + 0.7152 * fg + 0.0722 * fb), 0.0), 1.0)
        if draw(stream, dim) >= p:
            return 0.0
        return w if mistake == RR_NOT_DIVIDED else w / p
    if j >= 2 and roulette > 0.0:
        if draw(stream, dim) < roulette:
            return 0.0
        return w if mistake == RR_NOT_DIVIDED else w / (1.0 - roulette)
    return w


@njit(cache=True)
def path_radiance(acc, has_prims, mt, lt, mt1, lt1, alive, staff, area_idx, max_depth,
                  accumulate, roulette, hemisphere, ns_area, eps, stream, ox, oy, oz,
                  dx, dy, dz, tmin, tmax, mistake=0):
    """Radiance along one camera ray for up to two estimators that share the path:
    (r0, g0, b0, r1, g1, b1, shadow_rays, bounce_rays).

    Estimator 0 reads the material and light tables (mt, lt), estimator 1 (mt1, lt1); bit
    e of `alive` says whether estimator e is computed, bit e of `staff` whether it runs
    the staff solution's roulette (`_survival`).  The two semantics weight a path's
    samples differently but choose the same directions from the same numbers, so one walk
    serves both: each keeps its own throughput and stops where its roulette or a zero
    throughput ends it, and the walk goes on while either is alive.  An estimator
    computed alone gets what it would get beside the other, bit for bit.
    mistake: the code of a renderer.mistakes entry switched on (0 = none)."""
    t, prim, b1, b2, light = trace_as(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz,
                                   tmin, tmax, mistake)
    if prim < 0 and light < 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0
    l0r = l0g = l0b = l1r = l1g = l1b = 0.0
    if (accumulate or max_depth == 0) and mistake != NO_ZERO_BOUNCE:
        hx, hy, hz = ox + t * dx, oy + t * dy, oz + t * dz
        if alive & 1:
            l0r, l0g, l0b = emitted(acc, mt, lt, prim, light, b1, b2, hx, hy, hz, dx, dy, dz)
        if alive & 2:
            l1r, l1g, l1b = emitted(acc, mt1, lt1, prim, light, b1, b2, hx, hy, hz,
                                    dx, dy, dz)
    shadow = bounce = 0
    t0r = t0g = t0b = t1r = t1g = t1b = 1.0  # each estimator's throughput β
    dim = np.int64(2)  # (not the literal 2: that would compile the estimators twice)
    j = 1
    while j <= max_depth and light < 0:
        m = prim_material(acc, prim)
        kind = int(mt[m, C_KIND])
        if kind == MAT_EMISSION:
            break
        px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
        nx, ny, nz = hit_normal(acc, prim, b1, b2, px, py, pz)
        tx, ty, tz, bx, by, bz = onb(nx, ny, nz)
        wox, woy, woz = to_local(-dx, -dy, -dz, tx, ty, tz, bx, by, bz, nx, ny, nz)
        delta = is_delta(kind)
        keep = accumulate or j == max_depth
        if not delta and keep:
            if hemisphere:
                e0r, e0g, e0b, e1r, e1g, e1b, n, dim = direct_hemisphere(
                    acc, has_prims, mt, lt, mt1, lt1, alive, area_idx, ns_area, eps, m,
                    px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz, wox, woy, woz,
                    stream, dim, mistake)
            else:
                e0r, e0g, e0b, e1r, e1g, e1b, n, dim = direct_importance(
                    acc, has_prims, mt, lt, lt1, alive, area_idx, ns_area, eps, m,
                    px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz, wox, woy, woz,
                    stream, dim, mistake)
            shadow += n
            l0r, l0g, l0b = l0r + t0r * e0r, l0g + t0g * e0g, l0b + t0b * e0b
            l1r, l1g, l1b = l1r + t1r * e1r, l1g + t1g * e1g, l1b + t1b * e1b
        if j == max_depth and not delta:
            break
        u1 = draw(stream, dim)
        u2 = draw(stream, dim + 1)
        u3 = draw(stream, dim + 2)
        wix, wiy, wiz, pdf, fr, fg, fb = bsdf_sample(mt, m, wox, woy, woz, u1, u2, u3)
        if pdf <= 0.0:
            break
        w = abs(wiz) / pdf
        if alive & 1:
            s = _survival(fr, fg, fb, w, stream, dim + 3, j, max_depth, roulette,
                          staff & 1, mistake)
            t0r, t0g, t0b = t0r * fr * s, t0g * fg * s, t0b * fb * s
            if _black(t0r, t0g, t0b):
                alive &= ~1
        if alive & 2:
            _, _, _, _, fr, fg, fb = bsdf_sample(mt1, m, wox, woy, woz, u1, u2, u3)
            s = _survival(fr, fg, fb, w, stream, dim + 3, j, max_depth, roulette,
                          staff & 2, mistake)
            t1r, t1g, t1b = t1r * fr * s, t1g * fg * s, t1b * fb * s
            if _black(t1r, t1g, t1b):
                alive &= ~2
        if alive == 0:
            break
        dim += 4
        dx, dy, dz = to_world(wix, wiy, wiz, tx, ty, tz, bx, by, bz, nx, ny, nz)
        ox, oy, oz = px, py, pz
        bounce += 1
        t, prim, b1, b2, light = trace_as(acc, has_prims, lt, area_idx, ox, oy, oz,
                                       dx, dy, dz, eps, INF, mistake)
        if prim < 0 and light < 0:
            break
        if (delta or mistake == DOUBLE_EMISSION) and keep:
            hx, hy, hz = ox + t * dx, oy + t * dy, oz + t * dz
            if alive & 1:
                er, eg, eb = emitted(acc, mt, lt, prim, light, b1, b2, hx, hy, hz, dx, dy, dz)
                l0r, l0g, l0b = l0r + t0r * er, l0g + t0g * eg, l0b + t0b * eb
            if alive & 2:
                er, eg, eb = emitted(acc, mt1, lt1, prim, light, b1, b2, hx, hy, hz,
                                     dx, dy, dz)
                l1r, l1g, l1b = l1r + t1r * er, l1g + t1g * eg, l1b + t1b * eb
        j += 1
    return l0r, l0g, l0b, l1r, l1g, l1b, shadow, bounce


@njit(cache=True)
def normal_color(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax,
                 mistake=0):
    """The homework's Part 1 debug view: n·0.5 + 0.5 of the shading normal as stored
    (not turned towards the camera); black on a miss."""
    t, prim, b1, b2, light = trace_as(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz,
                                   tmin, tmax, mistake)
    if light >= 0:
        return (lt[light, L_N] * 0.5 + 0.5, lt[light, L_N + 1] * 0.5 + 0.5,
                lt[light, L_N + 2] * 0.5 + 0.5)
    if prim < 0:
        return 0.0, 0.0, 0.0
    nx, ny, nz = hit_normal(acc, prim, b1, b2, ox + t * dx, oy + t * dy, oz + t * dz)
    return nx * 0.5 + 0.5, ny * 0.5 + 0.5, nz * 0.5 + 0.5
