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
runs that rule (`staff_roulette`), so its noise is the staff binary's.  Both are unbiased.

Random numbers: rand01(seed, pixel, sample, dim), evaluated as `draw(stream, dim)`, with
dim 0, 1 the position in the pixel and dims from 2 up drawn in a fixed order along the
path, so the image does not depend on threads.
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
    sample_light,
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
def first_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """The mistake `bvh_first_hit` (renderer.mistakes): the hit of the first leaf that has
    one, nearest box first, as the shadow-ray traversal stops, not the closest."""
    return _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, True, None)


@njit(cache=True)
def trace(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax, mistake=0):
    """Closest hit among the BVH's primitives and the area lights.

    Returns (t, prim, b1, b2, light): prim ≥ 0 for a primitive, light ≥ 0 for an area
    light (then prim = −1); both −1 on a miss."""
    t, prim, b1, b2 = INF, -1, 0.0, 0.0
    if has_prims:
        if mistake == BVH_FIRST_HIT:
            t, prim, b1, b2 = first_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax)
        else:
            t, prim, b1, b2 = closest_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax)
    light = -1
    far = t if prim >= 0 else tmax
    for k in range(area_idx.shape[0]):
        i = area_idx[k]
        tl = hit_area_light(lt, i, ox, oy, oz, dx, dy, dz, tmin, far)
        if tl >= 0.0:
            t, far, light, prim = tl, tl, i, -1
    return t, prim, b1, b2, light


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


@njit(cache=True)
def direct_importance(acc, has_prims, mt, lt, area_idx, ns_area, eps, m,
                      px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz,
                      wox, woy, woz, stream, dim, mistake):
    """`estimate_direct_lighting_importance`: ns_area samples of every non-delta light,
    one of every delta light, each weighted f·L·cos θ/pdf and kept if its shadow ray
    (tmin = eps, tmax = dist − eps) is clear.  Returns (r, g, b, shadow_rays, dim).

    The samples of a light go in groups of four: four are drawn, then their shadow rays
    are traced together (`occluded`), then the unoccluded ones are added in sample order,
    so the sums are those of one sample at a time, bit for bit.  mistake: the code of a
    renderer.mistakes entry switched on (0 = none)."""
    lr = lg = lb = 0.0
    t0 = 0.0 if mistake == NO_SHADOW_EPS else eps
    shadow = 0
    # per sample of a group: direction, tmax, contribution if unoccluded
    wxs, wys, wzs, tms, crs, cgs, cbs = carray(stack_array(np.float64, 28), (7, 4))
    wxs[:], wys[:], wzs[:], tms[:] = 0.0, 0.0, 0.0, 0.0
    for i in range(lt.shape[0]):
        ns = 1 if is_delta_light(int(lt[i, 0])) else ns_area
        sr = sg = sb = 0.0
        for first in range(0, ns, 4):
            live = 0
            for r in range(min(4, ns - first)):
                u1 = draw(stream, dim)
                u2 = draw(stream, dim + 1)
                dim += 2
                wx, wy, wz, dist, pdf, er, eg, eb = sample_light(lt, i, px, py, pz, u1, u2)
                if pdf <= 0.0 or (er == 0.0 and eg == 0.0 and eb == 0.0):
                    continue
                wix, wiy, wiz = to_local(wx, wy, wz, tx, ty, tz, bx, by, bz, nx, ny, nz)
                if wiz <= 0.0:
                    continue
                fr, fg, fb = bsdf_f(mt, m, wox, woy, woz, wix, wiy, wiz)
                if fr == 0.0 and fg == 0.0 and fb == 0.0:
                    continue
                s = _weight(wiz, pdf, mistake, False)
                live |= 1 << r
                wxs[r], wys[r], wzs[r], tms[r] = wx, wy, wz, dist - eps
                crs[r], cgs[r], cbs[r] = fr * er * s, fg * eg * s, fb * eb * s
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
                        sr += crs[r]
                        sg += cgs[r]
                        sb += cbs[r]
        if mistake == NO_NS_AREA:
            ns = 1
        lr += sr / ns
        lg += sg / ns
        lb += sb / ns
    if mistake == DIVIDE_BY_LIGHTS:
        lr, lg, lb = lr / lt.shape[0], lg / lt.shape[0], lb / lt.shape[0]
    return lr, lg, lb, shadow, dim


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
def direct_hemisphere(acc, has_prims, mt, lt, area_idx, ns_area, eps, m,
                      px, py, pz, tx, ty, tz, bx, by, bz, nx, ny, nz,
                      wox, woy, woz, stream, dim, mistake):
    """`estimate_direct_lighting_hemisphere`: lights × ns_area uniform hemisphere rays
    (the homework's count), each adding the emission it hits times f·cos θ/(1/2π).
    Returns (r, g, b, rays, dim)."""
    n = lt.shape[0] * ns_area
    lr = lg = lb = 0.0
    for _ in range(n):
        u1 = draw(stream, dim)
        u2 = draw(stream, dim + 1)
        dim += 2
        wix, wiy, wiz = uniform_hemisphere(u1, u2)
        wx, wy, wz = to_world(wix, wiy, wiz, tx, ty, tz, bx, by, bz, nx, ny, nz)
        t, prim, b1, b2, light = trace(acc, has_prims, lt, area_idx, px, py, pz, wx, wy, wz,
                                       0.0 if mistake == NO_SHADOW_EPS else eps, INF,
                                       mistake)
        if prim < 0 and light < 0:
            continue
        er, eg, eb = emitted(acc, mt, lt, prim, light, b1, b2, px + t * wx, py + t * wy,
                             pz + t * wz, wx, wy, wz)
        if er == 0.0 and eg == 0.0 and eb == 0.0:
            continue
        fr, fg, fb = bsdf_f(mt, m, wox, woy, woz, wix, wiy, wiz)
        s = _weight(wiz, INV_2PI, mistake, True)
        lr += fr * er * s
        lg += fg * eg * s
        lb += fb * eb * s
    d = lt.shape[0] if mistake == NO_NS_AREA else n
    if d > 0:
        lr, lg, lb = lr / d, lg / d, lb / d
    return lr, lg, lb, n, dim


@njit(cache=True)
def path_radiance(acc, has_prims, mt, lt, area_idx, max_depth, accumulate, roulette,
                  hemisphere, ns_area, eps, stream, ox, oy, oz, dx, dy, dz, tmin, tmax,
                  staff_roulette=False, mistake=0):
    """Radiance along one camera ray: (r, g, b, shadow_rays, bounce_rays).

    staff_roulette: the staff solution's Russian roulette (the course semantics) instead
    of the fixed `roulette`: continue with p = clamp(10·Y(f), 0, 1) of the sampled BSDF
    value f, β /= p, at every bounce but the first when max_depth > 1.
    mistake: the code of a renderer.mistakes entry switched on (0 = none)."""
    t, prim, b1, b2, light = trace(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz,
                                   tmin, tmax, mistake)
    if prim < 0 and light < 0:
        return 0.0, 0.0, 0.0, 0, 0
    lr = lg = lb = 0.0
    if (accumulate or max_depth == 0) and mistake != NO_ZERO_BOUNCE:
        lr, lg, lb = emitted(acc, mt, lt, prim, light, b1, b2, ox + t * dx, oy + t * dy,
                             oz + t * dz, dx, dy, dz)
    shadow = bounce = 0
    br = bg = bb = 1.0
    dim = 2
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
                er, eg, eb, n, dim = direct_hemisphere(
                    acc, has_prims, mt, lt, area_idx, ns_area, eps, m, px, py, pz,
                    tx, ty, tz, bx, by, bz, nx, ny, nz, wox, woy, woz,
                    stream, dim, mistake)
            else:
                er, eg, eb, n, dim = direct_importance(
                    acc, has_prims, mt, lt, area_idx, ns_area, eps, m, px, py, pz,
                    tx, ty, tz, bx, by, bz, nx, ny, nz, wox, woy, woz,
                    stream, dim, mistake)
            shadow += n
            lr += br * er
            lg += bg * eg
            lb += bb * eb
        if j == max_depth and not delta:
            break
        if j >= 2 and roulette > 0.0 and not staff_roulette:
            u = draw(stream, dim)
            dim += 1
            if u < roulette:
                break
            if mistake != RR_NOT_DIVIDED:
                q = 1.0 / (1.0 - roulette)
                br, bg, bb = br * q, bg * q, bb * q
        u1 = draw(stream, dim)
        u2 = draw(stream, dim + 1)
        u3 = draw(stream, dim + 2)
        dim += 3
        wix, wiy, wiz, pdf, fr, fg, fb = bsdf_sample(mt, m, wox, woy, woz, u1, u2, u3)
        if pdf <= 0.0:
            break
        w = abs(wiz) / pdf
        if staff_roulette and not (j == 1 and max_depth > 1):
            p = min(max(10.0 * (0.2126 * fr + 0.7152 * fg + 0.0722 * fb), 0.0), 1.0)
            u = draw(stream, dim)
            dim += 1
            if u >= p:
                break
            if mistake != RR_NOT_DIVIDED:
                w /= p
        br, bg, bb = br * fr * w, bg * fg * w, bb * fb * w
        if br == 0.0 and bg == 0.0 and bb == 0.0:
            break
        dx, dy, dz = to_world(wix, wiy, wiz, tx, ty, tz, bx, by, bz, nx, ny, nz)
        ox, oy, oz = px, py, pz
        bounce += 1
        t, prim, b1, b2, light = trace(acc, has_prims, lt, area_idx, ox, oy, oz,
                                       dx, dy, dz, eps, INF, mistake)
        if prim < 0 and light < 0:
            break
        if (delta or mistake == DOUBLE_EMISSION) and keep:
            er, eg, eb = emitted(acc, mt, lt, prim, light, b1, b2, ox + t * dx, oy + t * dy,
                                 oz + t * dz, dx, dy, dz)
            lr += br * er
            lg += bg * eg
            lb += bb * eb
        j += 1
    return lr, lg, lb, shadow, bounce


@njit(cache=True)
def normal_color(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz, tmin, tmax,
                 mistake=0):
    """The homework's Part 1 debug view: n·0.5 + 0.5 of the shading normal as stored
    (not turned towards the camera); black on a miss."""
    t, prim, b1, b2, light = trace(acc, has_prims, lt, area_idx, ox, oy, oz, dx, dy, dz,
                                   tmin, tmax, mistake)
    if light >= 0:
        return (lt[light, L_N] * 0.5 + 0.5, lt[light, L_N + 1] * 0.5 + 0.5,
                lt[light, L_N + 2] * 0.5 + 0.5)
    if prim < 0:
        return 0.0, 0.0, 0.0
    nx, ny, nz = hit_normal(acc, prim, b1, b2, ox + t * dx, oy + t * dy, oz + t * dz)
    return nx * 0.5 + 0.5, ny * 0.5 + 0.5, nz * 0.5 + 0.5
