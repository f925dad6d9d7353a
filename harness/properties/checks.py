"""The checks of the intersection properties: each takes a kernel (or the BVH) and one
generated case and raises AssertionError naming the case as exact numbers.

Tolerances.  A float64 kernel may differ from the exact reference (harness.properties.
exact) only inside a band that follows the kernel's rounding error: C_EXACT ulps
(ε = 2⁻⁵³) times the problem's size and condition number.  Triangle: distance band
C·ε·κ·L from the edges, L = |o − v0| + |e1| + |e2| and κ = |e1||e2||d| / |det|, which grows
for grazing rays and slivers; t within the band over |d|.  Sphere: tangency band
|r² − h²| ≤ C·ε·Λ·r with Λ = |o| + |c| + r, the accuracy the stable discriminant of Haines
et al. keeps (the textbook b² − 4ac has C·ε·Λ² and fails for small spheres seen from
afar); t within C·ε·Λ·(1 + r/√|r² − h²|)/|d|.  Outside the bands hit/miss must agree and t
must agree within its bound.  Mitsuba (llvm_ad_rgb) intersects in float32, so the cases
sent to it have float32 inputs, unit directions and tmin = 0 (Mitsuba's rays have no
tmin), sizes 1e-2…1e3 within 1e3 of the origin, and agreement is required outside a band
of C_MITSUBA float32 ulps (ε = 2⁻²⁴): within C_MITSUBA·2⁻²⁴·κ·L of an edge of a triangle,
and for spheres see `check_sphere_mitsuba`.

The kernel is an argument so that the tests can hand a check a planted bug and show it
is caught (tests/test_properties.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.mitsuba import import_mitsuba
from harness.properties.cases import (
    EdgeCase,
    PacketCase,
    Ray,
    Soup,
    SphereCase,
    TriangleCase,
    norm,
    sub,
)
from harness.properties.exact import (
    barycentric_gap,
    exact_sphere,
    exact_triangle,
    expected_root,
    plane_distance,
    sphere_residual,
    triangle_distance,
)
from renderer.accel import _tri4, any_hit, build_accel, closest_hit
from renderer.intersect import ray_sphere, ray_triangle, sphere_rows, triangle_rows
from renderer.scene import CameraSpec, empty_materials, make_lights, make_scene
from renderer.watertight import ray_triangle_watertight, vertex_rows

EPS64 = 2.0 ** -53
EPS32 = 2.0 ** -24
# Slack of the error bands, in units of the bounds below.  Calibrated on random cases
# (2000 per exact property, 3000 per Mitsuba one): the renderer's kernels needed at most
# 1.1 (triangles) and 1.7 (spheres) against the exact reference, Mitsuba at most 2.6
# (triangles) and 0.6 (spheres); the constants leave a margin of about 10.
C_EXACT = 16
C_MITSUBA = 32


# ---------------------------------------------------------------------- exact checks

def _call_triangle(kernel, v, ray: Ray, tmin: float | None = None):
    rows = triangle_rows(np.asarray(v, np.float64)[None])
    hit, t, b1, b2 = kernel(rows, 0, *ray.o, *ray.d, ray.tmin if tmin is None else tmin,
                            ray.tmax)
    return bool(hit), float(t), float(b1), float(b2)


def check_triangle(kernel, case: TriangleCase) -> None:
    """Against the exact reference: a hit has a finite t in [tmin, tmax] and lies on the
    plane and inside the triangle within the error band; outside the band hit/miss and t
    agree.  For rays parallel to the plane and
    for degenerate triangles (det = 0 exactly) a hit must have a finite t and lie on the
    triangle (within C·ε·(L + |t·d|) of it as a point set)."""
    ray = case.ray
    hit, t, b1, b2 = _call_triangle(kernel, case.v, ray)
    ex = exact_triangle(case.v, ray)
    tol_d = C_EXACT * EPS64 * ex.kappa * ex.size
    tol_t = tol_d / norm(ray.d)
    what = (f"{case!r}: kernel (hit, t, b1, b2) = {(hit, t, b1, b2)!r}; exact t = {ex.t!r}, "
            f"edge distances {ex.edge_dist!r}, band {tol_d:.3g}")
    if hit:
        assert math.isfinite(t) and ray.tmin <= t <= ray.tmax, f"t out of range: {what}"
    if ex.parallel:  # parallel or degenerate: a hit may only be a point of the triangle
        if hit:
            dist = triangle_distance(case.v, ray, t)
            tol = C_EXACT * EPS64 * (ex.size + abs(t) * norm(ray.d))
            assert dist <= tol, f"hit {dist:.3g} away from the triangle: {what}"
        return
    if hit:
        pd = plane_distance(case.v, ray, t)
        assert pd <= C_EXACT * EPS64 * ex.size * ex.shape, f"hit {pd:.3g} off the plane: {what}"
        assert min(ex.edge_dist) >= -tol_d, f"hit outside the triangle: {what}"
    inside = min(ex.edge_dist) > tol_d
    outside = min(ex.edge_dist) < -tol_d
    in_range = ray.tmin + tol_t < ex.t < ray.tmax - tol_t
    out_of_range = ex.t < ray.tmin - tol_t or ex.t > ray.tmax + tol_t
    if inside and in_range:
        assert hit, f"missed a hit: {what}"
        assert abs(t - ex.t) <= tol_t, f"t off by {abs(t - ex.t):.3g} > {tol_t:.3g}: {what}"
    if outside or out_of_range:
        assert not hit, f"reported a hit that is not there: {what}"


def check_barycentrics(kernel, case: TriangleCase) -> None:
    """A hit's barycentric weights (b1, b2), which shading interpolates normals with,
    locate the point o + t·d it returned: v0 + b1·e1 + b2·e2 lies within the error band of
    it, exactly measured.  (Parallel and degenerate triangles have no weights to check.)"""
    ray = case.ray
    hit, t, b1, b2 = _call_triangle(kernel, case.v, ray)
    ex = exact_triangle(case.v, ray)
    if not hit or ex.parallel:
        return
    tol_d = C_EXACT * EPS64 * ex.kappa * ex.size
    gap = barycentric_gap(case.v, ray, t, b1, b2)
    assert gap <= tol_d, (f"barycentrics {gap:.3g} away from the hit point (band "
                          f"{tol_d:.3g}): {case!r}: kernel (hit, t, b1, b2) = "
                          f"{(hit, t, b1, b2)!r}")


def _call_sphere(kernel, c, r, ray: Ray, tmin: float | None = None):
    rows = sphere_rows(np.asarray(c, np.float64)[None], np.asarray([r], np.float64))
    hit, t = kernel(rows, 0, *ray.o, *ray.d, ray.tmin if tmin is None else tmin, ray.tmax)
    return bool(hit), float(t)


def check_sphere(kernel, case: SphereCase) -> None:
    """Against the exact reference: a hit has a finite t in [tmin, tmax] and lies on the
    sphere within C·ε·(Λ + |t·d|); outside the tangency band C·ε·Λ·r (and away from the
    ends of [tmin, tmax]) hit/miss agree and t agrees within its error bound."""
    ray, r = case.ray, case.r
    hit, t = _call_sphere(kernel, case.c, r, ray)
    ex = exact_sphere(case.c, r, ray)
    band = C_EXACT * EPS64 * ex.scale * r
    nd = norm(ray.d)
    tol_t = C_EXACT * EPS64 * ex.scale * (1 + r / math.sqrt(max(abs(ex.r2_minus_h2), band))) / nd
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}; exact roots {ex.roots!r}, "
            f"r²−h² = {ex.r2_minus_h2!r}, band {band:.3g}")
    if hit:
        assert math.isfinite(t) and ray.tmin <= t <= ray.tmax, f"t out of range: {what}"
        res = sphere_residual(case.c, r, ray, t)
        tol_res = C_EXACT * EPS64 * (ex.scale + abs(t) * nd)
        assert abs(res) <= tol_res, f"hit {res:.3g} off the surface: {what}"
    if abs(ex.r2_minus_h2) <= band:
        return
    want = expected_root(ex.roots, ray.tmin, ray.tmax, tol_t)
    if want is None:
        assert not hit, f"reported a hit that is not there: {what}"
    elif want != "ambiguous":
        assert hit, f"missed a hit: {what}"
        assert abs(t - want) <= tol_t, f"t off by {abs(t - want):.3g} > {tol_t:.3g}: {what}"


# --------------------------------------------------------------------- Mitsuba side

def _drjit():
    import_mitsuba()  # Dr.Jit's LLVM is set up by Mitsuba's import first
    import drjit  # deferred with Mitsuba: the exact properties run without loading it

    return drjit


def mitsuba_intersect(shape, ray: Ray) -> tuple[bool, float]:
    """Mitsuba's scene.ray_intersect of the ray (maxt = tmax) with one shape: (valid, t)."""
    mi, dr = import_mitsuba(), _drjit()
    scene = mi.load_dict({"type": "scene", "shape": shape})
    o, d = (float(x) for x in np.float32(ray.o)), (float(x) for x in np.float32(ray.d))
    mray = mi.Ray3f(mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d)), float(np.float32(ray.tmax)))
    si = scene.ray_intersect(mray)
    valid, t = si.is_valid(), si.t
    dr.eval(valid, t)  # one kernel launch for both
    return bool(np.asarray(valid).reshape(-1)[0]), float(np.asarray(t).reshape(-1)[0])


def mitsuba_triangle(v):
    """A one-triangle mi.Mesh with the corners v (float32)."""
    mi = import_mitsuba()
    mesh = mi.Mesh("triangle", 3, 1)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.asarray(v, np.float32).ravel())
    params["faces"] = mi.UInt32([0, 1, 2])
    params.update()
    return mesh


def check_triangle_mitsuba(kernel, case: TriangleCase) -> None:
    """Hit/miss and t agree with Mitsuba's ray_intersect except within C_MITSUBA float32
    ulps (scaled by κ·L) of an edge, of t = 0 or of tmax; parallel rays are not compared."""
    ray = case.ray
    ex = exact_triangle(case.v, ray)
    if ex.parallel:
        return
    mv, mt = mitsuba_intersect(mitsuba_triangle(case.v), ray)
    hit, t, _, _ = _call_triangle(kernel, case.v, ray)
    band = C_MITSUBA * EPS32 * ex.kappa * ex.size
    tol_t = band / norm(ray.d)
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}, Mitsuba {(mv, mt)!r}; exact t = "
            f"{ex.t!r}, edge distances {ex.edge_dist!r}, band {band:.3g}")
    if (min(abs(x) for x in ex.edge_dist) <= band or abs(ex.t) <= tol_t
            or abs(ex.t - ray.tmax) <= tol_t):
        return
    assert hit == mv, f"hit/miss disagree with Mitsuba: {what}"
    if hit:
        assert abs(t - mt) <= tol_t, f"t differs from Mitsuba's by {abs(t - mt):.3g}: {what}"


def check_sphere_mitsuba(kernel, case: SphereCase) -> None:
    """Hit/miss and t agree with Mitsuba's sphere shape except where float32 cannot decide.
    Mitsuba solves b² − 4ac for f = o − c in float32 and its t carries the rounding of
    world coordinates (measured: an error of about one float32 ulp of |c|), so r² − h² is
    known to about 2⁻²⁴·(|f|² + r² + Λ·(|f| + r)) and t to 2⁻²⁴·Λ plus the square-root
    amplification near tangency; within C_MITSUBA times that band, or with a root that
    close to 0 or tmax, the two are not compared."""
    ray, r = case.ray, case.r
    mv, mt = mitsuba_intersect({"type": "sphere", "center": list(case.c), "radius": r}, ray)
    hit, t = _call_sphere(kernel, case.c, r, ray)
    ex = exact_sphere(case.c, r, ray)
    f = norm(sub(ray.o, case.c))
    spread = f * f + r * r + ex.scale * (f + r)
    band = C_MITSUBA * EPS32 * spread
    tol_t = C_MITSUBA * EPS32 * (ex.scale + spread / math.sqrt(
        max(abs(ex.r2_minus_h2), band))) / norm(ray.d)
    what = (f"{case!r}: kernel (hit, t) = {(hit, t)!r}, Mitsuba {(mv, mt)!r}; exact roots "
            f"{ex.roots!r}, r²−h² = {ex.r2_minus_h2!r}, band {band:.3g}")
    if abs(ex.r2_minus_h2) <= band or expected_root(ex.roots, 0.0, ray.tmax,
                                                    tol_t) == "ambiguous":
        return
    assert hit == mv, f"hit/miss disagree with Mitsuba: {what}"
    if hit:
        assert abs(t - mt) <= tol_t, f"t differs from Mitsuba's by {abs(t - mt):.3g}: {what}"



def soup_scene(soup: Soup):
    camera = CameraSpec(np.array([0.0, 0.0, -1.0]), 50.0, 40.0, 1e-3, 1e3)
    return make_scene(tri_vertices=soup.tris, sphere_center=soup.centers,
                      sphere_radius=soup.radii, materials=empty_materials(),
                      lights=make_lights([]), camera=camera)


@njit(cache=True)
def brute_force(tri, sph, origins, dirs, tmin, tmax):
    """Closest hit by testing every primitive in id order: (t, prim); ties keep the
    smaller id, as the BVH promises."""
    n = origins.shape[0]
    t_out = np.full(n, np.inf)
    p_out = np.full(n, -1, np.int32)
    n_tri = tri.shape[0]
    for i in range(n):
        o, d = origins[i], dirs[i]
        best, prim = tmax, -1
        for k in range(n_tri):
            h, t, _, _ = ray_triangle(tri, k, o[0], o[1], o[2], d[0], d[1], d[2], tmin, best)
            if h and (prim < 0 or t < best):
                best, prim = t, k
        for k in range(sph.shape[0]):
            h, t = ray_sphere(sph, k, o[0], o[1], o[2], d[0], d[1], d[2], tmin, best)
            if h and (prim < 0 or t < best):
                best, prim = t, n_tri + k
        if prim >= 0:
            t_out[i], p_out[i] = best, prim
    return t_out, p_out


@njit(cache=True)
def _closest_rays(acc, origins, dirs, tmin, tmax):
    """closest_hit and any_hit for each ray, serially (tiny batches: no thread start-up)."""
    n = origins.shape[0]
    t_out = np.empty(n)
    p_out = np.empty(n, np.int32)
    any_out = np.empty(n, np.bool_)
    for i in range(n):
        o, d = origins[i], dirs[i]
        t, p, _, _ = closest_hit(acc, o[0], o[1], o[2], d[0], d[1], d[2], tmin, tmax)
        t_out[i], p_out[i] = t, p
        any_out[i] = any_hit(acc, o[0], o[1], o[2], d[0], d[1], d[2], tmin, tmax)
    return t_out, p_out, any_out


def bvh_closest(soup: Soup, method: str):
    """(t, prim, any_hit) of the renderer's BVH for the soup's rays."""
    acc = build_accel(soup_scene(soup), method, soup.leaf)
    return _closest_rays(acc, soup.origins, soup.dirs, 0.0, soup.tmax)


def _prim_t(soup: Soup, prim: int, i: int) -> float:
    """t at which ray i hits primitive prim on its own (inf on a miss)."""
    o, d = soup.origins[i], soup.dirs[i]
    n_tri = len(soup.tris)
    if prim < n_tri:
        h, t, _, _ = ray_triangle(triangle_rows(soup.tris[prim:prim + 1]), 0, *o, *d, 0.0,
                                  soup.tmax)
    else:
        k = prim - n_tri
        h, t = ray_sphere(sphere_rows(soup.centers[k:k + 1], soup.radii[k:k + 1]), 0, *o, *d,
                          0.0, soup.tmax)
    return t if h else math.inf


def _t_tolerance(soup: Soup, prim: int, i: int) -> float:
    """The error bound of the t at which ray i hits primitive prim (check_triangle's or
    check_sphere's, from the exact reference)."""
    ray = Ray(tuple(soup.origins[i]), tuple(soup.dirs[i]), 0.0, soup.tmax)
    n_tri = len(soup.tris)
    if prim < n_tri:
        ex = exact_triangle(tuple(map(tuple, soup.tris[prim])), ray)
        return C_EXACT * EPS64 * ex.kappa * ex.size / norm(ray.d)
    c, r = tuple(soup.centers[prim - n_tri]), float(soup.radii[prim - n_tri])
    ex = exact_sphere(c, r, ray)
    band = C_EXACT * EPS64 * ex.scale * r
    return C_EXACT * EPS64 * ex.scale * (1 + r / math.sqrt(max(abs(ex.r2_minus_h2), band)))


def check_bvh(closest, soup: Soup, *, exact: bool = False) -> None:
    """For both split rules: the BVH hits what brute force hits, its any-hit (shadow)
    answer agrees, its primitive is hit at exactly the t it returns, and no primitive is
    nearer: its t is brute force's, or farther only within the error bound of brute
    force's own t (a box test that rounds past a primitive's t cannot be told from that
    primitive's rounding).  exact: bit-identical t and the same primitive, ties to the
    smaller id, as renderer.accel promises."""
    want_t, want_p = brute_force(triangle_rows(soup.tris),
                                 sphere_rows(soup.centers, soup.radii), soup.origins,
                                 soup.dirs, 0.0, soup.tmax)
    for method in ("sah", "homework"):
        t, p, hit = closest(soup, method)
        bad = (hit != (want_p >= 0)) | ((p >= 0) != (want_p >= 0)) | (t < want_t)
        for i in np.flatnonzero(~bad & (p >= 0) & ((p != want_p) | (t != want_t))):
            bad[i] = exact or _prim_t(soup, int(p[i]), int(i)) != t[i] or \
                t[i] - want_t[i] > _t_tolerance(soup, int(want_p[i]), int(i))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise AssertionError(
                f"{method} BVH: ray o={soup.origins[i].tolist()!r} d={soup.dirs[i].tolist()!r} "
                f"hits prim {int(p[i])} at t={float(t[i])!r} (any_hit {bool(hit[i])}), brute "
                f"force prim {int(want_p[i])} at t={float(want_t[i])!r}; {soup!r}")



# ---------------------------------------------------------------- watertightness

def check_watertight(kernel, case: EdgeCase) -> None:
    """Where the ray crosses the two triangles' closed union exactly (not folded over the
    edge as seen along the ray: both face it the same way), at least one of them reports
    a hit: no ray leaks between neighbours.  kernel: (rows of one triangle's corners,
    ray) → hit, as `triangle_hit`."""
    ray = case.ray
    exact = [exact_triangle(tri, ray) for tri in case.triangles]
    if any(ex.parallel for ex in exact) or (exact[0].det > 0) != (exact[1].det > 0):
        return
    if not any(min(ex.edge_dist) >= 0 and ex.t > 0 for ex in exact):
        return
    hits = [kernel(tri, ray) for tri in case.triangles]
    assert any(hits), (f"the ray leaks between the two triangles: neither reports a hit; "
                       f"exact t {[ex.t for ex in exact]!r}, edge distances "
                       f"{[ex.edge_dist for ex in exact]!r}; {case!r}")


def moller_trumbore_hit(tri, ray: Ray) -> bool:
    """renderer.intersect.ray_triangle, the renderer's own test, on one triangle."""
    return _call_triangle(ray_triangle, tri, ray)[0]


def watertight_hit(tri, ray: Ray) -> bool:
    """renderer.watertight's Woop–Benthin–Wald test in float64 on one triangle."""
    rows = vertex_rows(np.asarray(tri, np.float64)[None])
    return bool(ray_triangle_watertight(rows, 0, *ray.o, *ray.d, ray.tmin, ray.tmax, 1.0)[0])


# -------------------------------------------------------------- the leaf packet

@njit(cache=True)
def _packet_test(packet, ox, oy, oz, dx, dy, dz, tmin, tmax):
    mask, ts, b1s, b2s = _tri4(packet, 0, ox, oy, oz, dx, dy, dz, tmin, tmax)
    return mask, np.array(ts), np.array(b1s), np.array(b2s)


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.int64))


def check_packet(case: PacketCase) -> None:
    """renderer.accel's four-lane Möller–Trumbore is, lane for lane, ray_triangle: the
    same hits, with t, b1, b2 equal to the last bit (−0 included), on one case's ray
    against up to four triangles; unused lanes (NaN) never hit."""
    ray = case.ray
    rows = triangle_rows(np.array([c.v for c in case.triangles], np.float64))
    packet = np.full((1, 9, 4), np.nan)
    packet[0, :, :len(case.triangles)] = rows.T
    mask, ts, b1s, b2s = _packet_test(packet, *ray.o, *ray.d, ray.tmin, ray.tmax)
    for j in range(4):
        lane = (bool(mask >> j & 1),)
        if lane[0]:
            lane += tuple(_bits(x[j]) for x in (ts, b1s, b2s))
        want = (False,)
        if j < len(case.triangles):
            hit, t, b1, b2 = ray_triangle(rows, j, *ray.o, *ray.d, ray.tmin, ray.tmax)
            want = (True, _bits(t), _bits(b1), _bits(b2)) if hit else (False,)
        assert lane == want, f"lane {j}: packet {lane!r}, scalar {want!r}; {case!r}"
