"""The BVH builds return exactly what brute force returns.

Brute force is `build_accel(scene, "none")`: one leaf holding every primitive, traced by
the same kernel.  The homework and SAH trees must give bit-identical t and the same
primitive id on every ray: a box that culls a primitive it should not, a leaf that loses
a primitive, or an order-dependent tie would all show up as a mismatch.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import cs184_scene
from numba import njit, prange

from renderer import accel
from renderer.accel import (
    INTERPRETED_MAX,
    MAX_DEPTH,
    METHODS,
    any_hit,
    any_hit4,
    build_accel,
    closest_hit,
    geometric_normal,
    hit_normal,
    occluded,
    prim_material,
    trace_rays,
    trace_rays_counted,
)
from renderer.scene import CameraSpec, make_lights, make_materials, make_scene

N_RAYS = 100_000
TREES = [("homework", 4), ("sah", 4), ("sah", 1), ("homework", 7)]


def _scene(tri=None, centers=None, radii=None, tri_material=None):
    mats = make_materials([{"kind": 0}, {"kind": 0, "reflectance": (0.5, 0.5, 0.5)}])
    cam = CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.01, 100.0)
    return make_scene(tri_vertices=tri, tri_material=tri_material, sphere_center=centers,
                      sphere_radius=radii, materials=mats, lights=make_lights([]), camera=cam)


def random_rays(scene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Origins uniform in the (slightly grown) scene box, directions uniform on the sphere;
    one ray in ten has one or two direction components exactly zero (the 0·inf slabs)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bbox()
    if not np.all(np.isfinite(lo)):
        lo, hi = -np.ones(3), np.ones(3)
    pad = 0.05 * (hi - lo) + 1e-3
    o = lo - pad + (hi - lo + 2 * pad) * rng.random((n, 3))
    d = rng.normal(size=(n, 3))
    k = n // 10
    d[np.arange(k), rng.integers(0, 3, k)] = 0.0
    d[k:k + k // 2, :2] = 0.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def soup(n_tri: int, n_sph: int, seed: int = 0):
    """Triangles of sizes spread over two decades, some long and thin, plus spheres."""
    rng = np.random.default_rng(seed)
    c = rng.random((n_tri, 1, 3))
    size = 10 ** rng.uniform(-2.5, -0.5, (n_tri, 1, 1))
    tri = c + size * rng.normal(size=(n_tri, 3, 3)) * rng.choice([1.0, 0.05], (n_tri, 1, 3))
    centers = rng.random((n_sph, 3))
    radii = 10 ** rng.uniform(-2.5, -1, n_sph)
    return _scene(tri, centers, radii, tri_material=rng.integers(0, 2, n_tri))


def coincident_centroids():
    """Every primitive's box centroid is exactly the origin: scaled copies of a triangle
    symmetric about it, in the six axis-aligned orientations, and concentric spheres.
    Neither split rule can separate them; both must fall back to halving."""
    base = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    perms = [(0, 1, 2), (1, 2, 0), (2, 0, 1), (1, 0, 2), (0, 2, 1), (2, 1, 0)]
    tris = [base[:, p] * s for s in (0.25, 0.5, 1.0, 2.0) for p in perms]
    tris += [base] * 5  # identical triangles: equal t, the smaller id must win
    return _scene(np.array(tris), np.zeros((6, 3)), np.array([0.1, 0.3, 0.7, 1.3, 1.7, 2.5]))


def assert_matches_brute_force(scene, n_rays=N_RAYS, seed=1, trees=TREES, tmin=0.0,
                               tmax=np.inf):
    o, d = random_rays(scene, n_rays, seed)
    brute = build_accel(scene, "none")
    t_ref, p_ref = trace_rays(brute, o, d, tmin, tmax)
    for method, leaf in trees:
        acc = build_accel(scene, method, leaf)
        t, p = trace_rays(acc, o, d, tmin, tmax)
        bad = np.flatnonzero((t != t_ref) | (p != p_ref))
        assert bad.size == 0, (f"{method}/{leaf}: {bad.size} of {n_rays} rays differ, e.g. "
                               f"ray {bad[0]}: t {t[bad[0]]!r} vs {t_ref[bad[0]]!r}, "
                               f"prim {p[bad[0]]} vs {p_ref[bad[0]]}")
        assert np.array_equal(occluded(acc, o, d, tmin, tmax), p_ref >= 0)
        assert_shadow_packets_match(acc, brute, o, d, tmin, tmax, seed)
    return t_ref, p_ref


@njit(parallel=True)
def _occluded4(acc, origins, dirs, tmin, tmaxs, live):
    """any_hit4 on groups of four: ray 4i+r starts at origins[i], goes along dirs[4i+r]
    up to tmaxs[4i+r], and is traced if bit r of live[i] is set."""
    out = np.zeros(dirs.shape[0], np.bool_)
    for i in prange(origins.shape[0]):
        k = 4 * i
        hit = any_hit4(acc, origins[i, 0], origins[i, 1], origins[i, 2],
                       (dirs[k, 0], dirs[k + 1, 0], dirs[k + 2, 0], dirs[k + 3, 0]),
                       (dirs[k, 1], dirs[k + 1, 1], dirs[k + 2, 1], dirs[k + 3, 1]),
                       (dirs[k, 2], dirs[k + 1, 2], dirs[k + 2, 2], dirs[k + 3, 2]), tmin,
                       (tmaxs[k], tmaxs[k + 1], tmaxs[k + 2], tmaxs[k + 3]), live[i])
        for r in range(4):
            out[k + r] = hit >> r & 1
    return out


def assert_shadow_packets_match(acc, brute, o, d, tmin, tmax, seed):
    """any_hit4 (four rays from one origin, each with its own tmax, some not live) says
    occluded exactly where the closest hit of brute force is within [tmin, tmax_r]."""
    rng = np.random.default_rng(seed)
    n = o.shape[0] // 4
    origins = np.repeat(o[:n], 4, axis=0)
    t_ref, _ = trace_rays(brute, origins, d[:4 * n], tmin, np.inf)
    finite = np.isfinite(t_ref)
    # tmax: where brute force hits (just before or at it), random, or the caller's
    tmaxs = np.where(rng.random(4 * n) < 0.5, tmax, tmin + rng.exponential(1.0, 4 * n))
    at_hit = finite & (rng.random(4 * n) < 0.3)
    tmaxs[at_hit] = t_ref[at_hit]
    live = rng.integers(0, 16, n)
    got = _occluded4(acc, o[:n], d[:4 * n], tmin, tmaxs, live)
    want = finite & (t_ref <= tmaxs) & ((np.repeat(live, 4) >> np.tile(np.arange(4), n)) & 1 == 1)
    bad = np.flatnonzero(got != want)
    assert bad.size == 0, (f"any_hit4: {bad.size} of {4 * n} rays differ, e.g. ray {bad[0]} "
                           f"(tmax {tmaxs[bad[0]]!r}, brute-force t {t_ref[bad[0]]!r})")


def test_soup_with_spheres_matches_brute_force():
    t, p = assert_matches_brute_force(soup(1500, 40))
    n_tri = 1500
    assert (p >= 0).mean() > 0.2 and (p >= n_tri).sum() > 100  # both kinds get hit


def test_interval_is_honoured():
    scene = soup(600, 20, seed=3)
    t_all, _ = assert_matches_brute_force(scene, n_rays=20_000, seed=4)
    t_cut, p_cut = assert_matches_brute_force(scene, n_rays=20_000, seed=4, tmin=0.05,
                                              tmax=0.3)
    hit = p_cut >= 0
    assert np.all((t_cut[hit] >= 0.05) & (t_cut[hit] <= 0.3))
    assert np.all(t_cut[hit] >= t_all[hit])  # the closest hit beyond tmin


def test_coincident_centroids():
    scene = coincident_centroids()
    assert_matches_brute_force(scene, trees=TREES + [("sah", 2), ("homework", 1)])
    # every leaf stays within max_leaf_size even when no split rule can separate them
    acc = build_accel(scene, "sah", 2)
    counts = acc.node_link[:, 7, :]
    assert counts.max() <= 2


def test_degenerate_primitives():
    """Points, segments and axis-aligned flat triangles (boxes without volume or area)
    among ordinary ones; zero-radius spheres.  Nothing may crash and nothing may differ."""
    rng = np.random.default_rng(8)
    point = np.repeat(rng.random((20, 1, 3)), 3, axis=1)
    seg = np.repeat(rng.random((20, 1, 3)), 3, axis=1)
    seg[:, 1, 0] += 0.1
    flat = rng.random((20, 3, 3))
    flat[:, :, 2] = 0.5
    normal = rng.random((40, 1, 3)) + 0.05 * rng.normal(size=(40, 3, 3))
    tri = np.concatenate([point, seg, flat, normal])
    scene = _scene(tri, rng.random((5, 3)), np.array([0.0, 0.0, 0.05, 0.1, 0.2]))
    assert_matches_brute_force(scene, n_rays=20_000, trees=TREES + [("sah", 2)])
    two = _scene(np.array([[[0.0, 0.25, 0.25], [0.25, 0.25, 0.25], [0.25, 0.25, 0.25]],
                           [[0.25, 0.25, 0.25]] * 3]))
    build_accel(two, "sah", 2)  # a node box that is a line: the SAH leaf test has no area


def test_interpreted_build_is_the_compiled_one():
    """Small scenes are built by the build's Python source in the interpreter
    (accel._interpreted): it must make the compiled build's arrays, byte for byte, for
    every split rule, including the inputs where the rules fall back to halving."""
    rng = np.random.default_rng(5)
    flat = rng.random((12, 3, 3))
    flat[:, :, 1] = 0.25  # boxes without volume
    scenes = [coincident_centroids(), soup(INTERPRETED_MAX - 4, 4, seed=6), _scene(flat),
              _scene(centers=np.array([[0.3, -0.2, 0.1]]), radii=np.array([0.4])), _scene()]
    for scene, (method, leaf) in itertools.product(scenes, TREES + [("none", 4), ("sah", 2)]):
        want = accel._assemble(scene, METHODS[method], leaf)
        got = accel._interpreted()["_assemble"](scene, METHODS[method], leaf)
        for name, w, g in zip(want._fields, want, got, strict=True):
            if isinstance(w, np.ndarray):
                assert g.dtype == w.dtype and g.tobytes() == w.tobytes(), (method, leaf, name)
            else:
                assert g == w, (method, leaf, name)


def test_identical_triangles_tie_to_smallest_id():
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]] * 9)
    scene = _scene(tri)
    for method in ("none", "homework", "sah"):
        acc = build_accel(scene, method, 2)
        t, prim, _, _ = closest_hit(acc, 0.2, 0.2, 1.0, 0.0, 0.0, -1.0, 0.0, np.inf)
        assert (t, prim) == (1.0, 0)


@pytest.mark.parametrize("which", ["triangle", "sphere"])
def test_one_primitive(which):
    if which == "triangle":
        scene = _scene(np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.2], [0.0, 1.0, -0.3]]]))
    else:
        scene = _scene(centers=np.array([[0.3, -0.2, 0.1]]), radii=np.array([0.4]))
    t, p = assert_matches_brute_force(scene, n_rays=20_000)
    assert 0.05 < (p == 0).mean() < 0.95


def test_empty_scene_misses_everything():
    scene = _scene()
    o, d = random_rays(scene, 1000, 0)
    for method in ("none", "homework", "sah"):
        acc = build_accel(scene, method)
        t, p = trace_rays(acc, o, d, 0.0, np.inf)
        assert np.all(p == -1) and np.all(np.isinf(t))
        assert not occluded(acc, o, d, 0.0, np.inf).any()


def test_counted_variant_agrees_and_counts():
    scene = soup(800, 10, seed=5)
    o, d = random_rays(scene, 5000, 6)
    sah, brute = build_accel(scene, "sah"), build_accel(scene, "none")
    t, p = trace_rays(sah, o, d, 0.0, np.inf)
    t2, p2, counts = trace_rays_counted(sah, o, d, 0.0, np.inf)
    assert np.array_equal(t, t2) and np.array_equal(p, p2)
    _, _, brute_counts = trace_rays_counted(brute, o, d, 0.0, np.inf)
    # brute force tests every primitive, unless the ray misses the scene's box
    assert set(np.unique(brute_counts[:, 1])) == {0, 810}
    assert np.all(p[brute_counts[:, 1] == 0] == -1)
    assert counts[:, 1].mean() < 0.05 * 810
    assert np.all(counts[:, 0] >= 1)


def test_depth_is_bounded_on_a_pathological_input():
    """Primitives at x = e^(k/10), sizes growing with x: both split rules peel a few
    primitives per level, and SAH would go past the traversal stack without the build's
    fallback to halving near MAX_DEPTH.  (Beyond 3.4e38 the float32 boxes become
    infinite: looser, still correct.)"""
    x = np.exp(np.arange(2000) / 10.0)
    tri = np.zeros((x.size, 3, 3))
    tri[:, :, 0] = x[:, None]
    tri[:, 1, 0] *= 1.001
    tri[:, 2, 1] = 1e-3 * x
    normals = np.tile([0.0, 0.0, 1.0], (x.size, 3, 1))
    mats = make_materials([{"kind": 0}])
    cam = CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.01, 100.0)
    scene = make_scene(tri_vertices=tri, tri_normals=normals, materials=mats,
                       lights=make_lights([]), camera=cam)
    acc = build_accel(scene, "sah", 1)
    assert MAX_DEPTH - 8 <= acc.depth <= MAX_DEPTH  # the fallback was needed and held
    # one ray straight down onto each triangle
    o = np.stack([x * 1.0002, x * 1e-4, x], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (x.size, 1))
    ref_t, ref_p = trace_rays(build_accel(scene, "none"), o, d, 0.0, np.inf)
    assert np.array_equal(ref_p, np.arange(x.size))
    for method in ("homework", "sah"):
        t, p = trace_rays(build_accel(scene, method, 1), o, d, 0.0, np.inf)
        assert np.array_equal(t, ref_t) and np.array_equal(p, ref_p)


def test_normals_and_materials():
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    normals = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    mats = make_materials([{"kind": 0}, {"kind": 0}, {"kind": 0}])
    cam = CameraSpec(np.array([0.0, 0.0, 1.0]), 50.0, 40.0, 0.01, 100.0)
    scene = make_scene(tri_vertices=tri, tri_normals=normals, tri_material=np.array([2]),
                       sphere_center=np.array([[5.0, 0.0, 0.0]]), sphere_radius=[2.0],
                       sphere_material=np.array([1]), materials=mats,
                       lights=make_lights([]), camera=cam)
    acc = build_accel(scene)
    t, prim, b1, b2 = closest_hit(acc, 0.25, 0.5, 2.0, 0.0, 0.0, -1.0, 0.0, np.inf)
    assert prim == 0 and prim_material(acc, prim) == 2
    assert (b1, b2) == (0.25, 0.5)
    n = np.array(hit_normal(acc, prim, b1, b2, 0.25, 0.5, 0.0))
    np.testing.assert_allclose(n, np.array([0.25, 0.5, 0.25]) / np.sqrt(0.375), atol=1e-15)
    np.testing.assert_allclose(geometric_normal(acc, prim, 0.0, 0.0, 0.0), (0, 0, 1))
    t, prim, _, _ = closest_hit(acc, 5.0, 10.0, 0.0, 0.0, -1.0, 0.0, 0.0, np.inf)
    assert prim == 1 and t == 8.0 and prim_material(acc, prim) == 1
    np.testing.assert_allclose(hit_normal(acc, prim, 0.0, 0.0, 5.0, 2.0, 0.0), (0, 1, 0))
    assert any_hit(acc, 5.0, 10.0, 0.0, 0.0, -1.0, 0.0, 0.0, 8.0)
    assert not any_hit(acc, 5.0, 10.0, 0.0, 0.0, -1.0, 0.0, 0.0, 7.999)


def test_cbbunny():
    """The course's CBbunny (28.6k triangles): homework and SAH trees agree with each other
    on 100k rays and with brute force on the first 3,000 (brute force on all of them would
    take minutes)."""
    collada = pytest.importorskip("renderer.collada")
    scene = collada.load(cs184_scene("CBbunny"))
    o, d = random_rays(scene, N_RAYS, 7)
    t_h, p_h = trace_rays(build_accel(scene, "homework"), o, d, 0.0, np.inf)
    t_s, p_s = trace_rays(build_accel(scene, "sah"), o, d, 0.0, np.inf)
    assert np.array_equal(t_h, t_s) and np.array_equal(p_h, p_s)
    m = 3000
    t_b, p_b = trace_rays(build_accel(scene, "none"), o[:m], d[:m], 0.0, np.inf)
    assert np.array_equal(t_s[:m], t_b) and np.array_equal(p_s[:m], p_b)
    assert (p_s >= 0).mean() > 0.5
