"""renderer.mesh against a literal, loop-by-loop port of the binary's HalfedgeMesh::build and
Vertex::computeNormal (src/util/halfEdgeMesh.cpp, halfEdgeMesh.h:492), the independent
oracle for the vectorised normals, plus the inputs `build` refuses."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cs184_scene

from renderer import mesh
from renderer.errors import UserError


def halfedge_port(polys: list[list[int]], p: np.ndarray) -> np.ndarray:
    """Vertex normals exactly as the C++ computes them, pointer walk for pointer walk."""
    vertex, nxt, twin, face = [], [], [], []  # per half-edge; face < 0: boundary loop
    out: dict[int, int] = {}
    pair: dict[tuple[int, int], int] = {}
    for f, poly in enumerate(polys):
        hs = []
        for i, a in enumerate(poly):
            b = poly[(i + 1) % len(poly)]
            h = len(vertex)
            vertex.append(a), nxt.append(-1), twin.append(-1), face.append(f)
            pair[a, b] = h
            out[a] = h
            hs.append(h)
            if (b, a) in pair:
                twin[h], twin[pair[b, a]] = pair[b, a], h
        for i, h in enumerate(hs):
            nxt[h] = hs[(i + 1) % len(hs)]
    for v, start in out.items():  # boundary vertices point to a twinless half-edge
        h = start
        while True:
            if twin[h] < 0:
                out[v] = h
                break
            h = nxt[twin[h]]
            if h == start:
                break
    for h in range(len(vertex)):  # boundary loops
        if twin[h] < 0:
            loop, i = [], h
            while True:
                t = len(vertex)
                vertex.append(vertex[nxt[i]]), nxt.append(-1), twin.append(i), face.append(-1)
                twin[i] = t
                loop.append(t)
                i = nxt[i]
                while i != h and twin[i] >= 0:
                    i = nxt[twin[i]]
                if i == h:
                    break
            for k, t in enumerate(loop):
                nxt[t] = loop[k - 1]
    normals = np.zeros((len(p), 3))
    for v in out:
        out[v] = nxt[twin[out[v]]]
        h, boundary = out[v], False
        while True:
            boundary |= face[h] < 0
            h = nxt[twin[h]]
            if h == out[v]:
                break
        n, h = np.zeros(3), out[v]
        while True:
            pj, pk = p[vertex[nxt[h]]], p[vertex[nxt[nxt[h]]]]
            n += np.cross(pj - p[v], pk - p[v])
            h = twin[nxt[h]] if boundary else nxt[twin[h]]
            if h == out[v]:
                break
        normals[v] = n / np.linalg.norm(n)
    return normals


def vectorised(polys, p):
    counts = np.array([len(q) for q in polys])
    idx = np.concatenate([np.asarray(q) for q in polys])
    nxt = mesh._next_corner(counts)
    twin = mesh._twins(counts, idx, nxt, len(p), "t", "t")
    return mesh.vertex_normals(p, idx, nxt, twin)


def grid(n: int, rng, holes=(), quads=False):
    """An open, bumpy n×n grid (optionally with cells left out, or as quads)."""
    y, x = np.mgrid[0:n + 1, 0:n + 1]
    p = np.stack([x.ravel(), y.ravel(), 0.3 * rng.standard_normal(x.size)], axis=1)
    polys = []
    for i in range(n):
        for j in range(n):
            if (i, j) in holes:
                continue
            a, b, c, d = i * (n + 1) + j, i * (n + 1) + j + 1, (i + 1) * (n + 1) + j + 1, \
                (i + 1) * (n + 1) + j
            polys += [[a, b, c, d]] if quads else [[a, b, c], [a, c, d]]
    used = sorted({v for q in polys for v in q})
    remap = {v: k for k, v in enumerate(used)}
    return [[remap[v] for v in q] for q in polys], p[used]


def icosphere():
    t = (1 + 5 ** 0.5) / 2
    p = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                 float)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    return f, p


@pytest.mark.parametrize("case", ["triangle", "quad", "grid", "holes", "quads", "ico"])
def test_normals_match_the_halfedge_port(case):
    rng = np.random.default_rng(7)
    polys, p = {
        "triangle": lambda: ([[0, 1, 2]], np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.]]) ),
        "quad": lambda: ([[0, 1, 2], [0, 2, 3]],
                         np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]])),
        "grid": lambda: grid(6, rng),
        "holes": lambda: grid(7, rng, holes={(2, 2), (2, 3), (5, 1)}),
        "quads": lambda: grid(5, rng, quads=True),
        "ico": icosphere,
    }[case]()
    np.testing.assert_allclose(vectorised(polys, p), halfedge_port(polys, p), atol=1e-12)


def test_flat_open_mesh_gets_the_negated_winding_normal():
    """The binary's boundary loop flips a flat wall's normal against its winding."""
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]])
    n = vectorised([[0, 1, 2], [0, 2, 3]], p)
    np.testing.assert_allclose(n, np.tile([0, 0, -1.0], (4, 1)))


def test_closed_mesh_gets_area_weighted_outward_normals():
    polys, p = icosphere()
    n = vectorised(polys, p)
    np.testing.assert_allclose(n, p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-12)


def test_beetle_boundary_normals_match_the_port():
    """A real open mesh from the course (586 boundary vertices, curved boundary)."""
    from renderer import collada

    scene = collada.load(cs184_scene("meshedit/beetle.dae"))
    v = scene.tri_vertices.reshape(-1, 3)
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    polys = inverse.reshape(-1, 3).tolist()
    np.testing.assert_allclose(scene.tri_normals.reshape(-1, 3),
                               halfedge_port(polys, uniq)[inverse.ravel()], atol=1e-9)


def test_build_fan_triangulates_and_keeps_smooth_normals():
    polys, p = grid(3, np.random.default_rng(1), quads=True)
    counts = np.full(len(polys), 4)
    tv, tn = mesh.build(p, counts, np.concatenate(polys), path="f", where="w")
    assert tv.shape == tn.shape == (2 * len(polys), 3, 3)
    np.testing.assert_allclose(tv[0], p[[polys[0][0], polys[0][1], polys[0][2]]])
    np.testing.assert_allclose(tv[1], p[[polys[0][0], polys[0][2], polys[0][3]]])
    np.testing.assert_allclose(np.linalg.norm(tn, axis=2), 1.0)


BAD_MESHES = {
    "two-vertex polygon": ([[0, 1]], 2, "at least 3"),
    "index past source": ([[0, 1, 5]], 3, "outside its source"),
    "repeated vertex": ([[0, 1, 1]], 3, "repeats vertex"),
    "unused position": ([[0, 1, 2]], 4, "used by no polygon"),
    "inconsistent winding": ([[0, 1, 2], [0, 1, 3]], 4, "same orientation"),
    "edge in three faces": ([[0, 1, 2], [1, 0, 3], [0, 1, 4]], 5, "same orientation"),
    "bowtie vertex": ([[0, 1, 2], [0, 3, 4]], 5, "non-manifold"),
}


@pytest.mark.parametrize("name", sorted(BAD_MESHES))
def test_build_refuses_what_halfedgemesh_build_refuses(name):
    polys, n_vert, message = BAD_MESHES[name]
    p = np.random.default_rng(0).standard_normal((n_vert, 3))
    with pytest.raises(UserError, match=message) as err:
        mesh.build(p, [len(q) for q in polys], np.concatenate(polys), path="x.dae",
                   where='<polylist> in geometry "g"')
    assert str(err.value).startswith('x.dae: <polylist> in geometry "g": ')


def test_build_refuses_two_closed_fans_at_one_vertex():
    """Two tetrahedra sharing a single vertex: every edge has its twin, the vertex has two
    fans, and the binary's vertex check fails."""
    tet = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    second = [[0 if v == 0 else v + 3 for v in f] for f in tet]
    polys = tet + second
    p = np.random.default_rng(3).standard_normal((7, 3))
    with pytest.raises(UserError, match="vertex 0 is non-manifold"):
        mesh.build(p, [3] * 8, np.concatenate(polys), path="x", where="w")
