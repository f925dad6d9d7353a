"""Polygon meshes welded and shaded the way the CS184 binary's half-edge mesh does it.

The binary (`GLScene::Mesh` → `HalfedgeMesh::build` → `Vertex::computeNormal`,
src/util/halfEdgeMesh.cpp and halfEdgeMesh.h:492) welds by vertex *index*, refuses any input
that is not an oriented 2-manifold (`build` exits), ignores the file's normals and gives
every vertex one normal:

* interior vertex v: the normalized sum over its corners of cross(p_next − p_v,
  p_nextnext − p_v) — for triangles the area-weighted face normal, oriented by the
  right-hand rule of the file's winding (counter-clockwise seen from the side it points to),
  computed after the node transform, so a mirroring transform flips it with the geometry;
* boundary vertex v: the loop in computeNormal walks `h = h->next()->twin()` from v's
  boundary half-edge, which circles the *neighbouring* boundary vertex u instead of v.  It
  sums cross(p_u − p_v, p_w − p_v) over the faces around u (w = the vertex after u in each
  face, the boundary loop included).  On a flat open mesh that is exactly the *negated*
  right-hand normal: every Cornell-box wall (two triangles, all vertices on the boundary)
  gets the normal opposite to its winding, which is what points it into the box.

Shading in the binary depends on that normal, not on the winding and not on the viewer's
side: `Triangle::intersect` (libs/x64_linux/libpt31.so, 0x88b0) interpolates the vertex
normals without turning them towards the ray, `estimate_direct_lighting_importance`
(0x111bf) drops light samples with w_in.z < 0 in the shading frame, and hemisphere and BSDF
sampling draw w_in from the normal's side only; nothing tests w_out.  A point is lit by
light arriving on the side its shading normal points to, whichever side it is seen from.
An export to Mitsuba must carry these normals (its `diffuse` is one-sided in the shading
frame) rather than trust the file's winding; `twosided` would light sides the binary leaves
dark.  The two still differ for a surface seen from behind its normal: Mitsuba shows black,
the binary shows the front's lighting.

`SceneObjects::Mesh` (src/scene/object.cpp) hands the renderer only the first three
vertices of every face, so a polygon with more than three vertices loses the rest of its
area in the binary; that is evidently unintended and we fan-triangulate instead (the
normals still follow the binary).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from renderer.errors import UserError


def build(positions: np.ndarray, counts: np.ndarray, indices: np.ndarray, *,
          path: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Weld polygons into the binary's half-edge mesh; return (tri_vertices, tri_normals),
    both float64 (T,3,3), with per-corner smooth normals.

    positions: (V,3) world-space vertices; counts: (F,) polygon sizes; indices: (sum
    counts,) vertex indices.  Raises UserError (naming `path` and `where`) wherever
    HalfedgeMesh::build exits.
    """
    positions = np.asarray(positions, dtype=np.float64)
    counts = np.asarray(counts, dtype=np.int64)
    idx = np.asarray(indices, dtype=np.int64)
    n_vert = len(positions)
    _check_indices(counts, idx, n_vert, path, where)
    nxt = _next_corner(counts)
    twin = _twins(counts, idx, nxt, n_vert, path, where)
    _check_manifold(idx, nxt, twin, n_vert, path, where)
    normals = vertex_normals(positions, idx, nxt, twin)
    tris = fan_triangles(counts, idx)
    return positions[tris], normals[tris]


def vertex_normals(p: np.ndarray, idx: np.ndarray, nxt: np.ndarray,
                   twin: np.ndarray) -> np.ndarray:
    """Vertex::computeNormal for every vertex of a checked mesh (see the module docstring).

    A vertex whose sum vanishes (degenerate faces) would get NaN in the binary; it gets the
    zero vector here, which renderers treat as "no shading normal"."""
    n_vert = len(p)
    a, b, c = idx, idx[nxt], idx[nxt[nxt]]
    corner = np.cross(p[b] - p[a], p[c] - p[a])
    normal = np.stack([np.bincount(a, corner[:, k], n_vert) for k in range(3)], axis=1)

    open_edge = twin < 0
    if open_edge.any():
        # succ[x] = start of the twinless half-edge that ends at x: the boundary half-edge
        # leaving x in the binary's boundary loop points to succ[x].
        succ = np.full(n_vert, -1, np.int64)
        succ[b[open_edge]] = a[open_edge]
        s = np.stack([np.bincount(a, p[b][:, k], n_vert) for k in range(3)], axis=1)
        k = np.bincount(a, minlength=n_vert).astype(np.float64)
        v = np.flatnonzero(succ >= 0)
        u = succ[v]
        w_sum = s[u] + p[succ[u]] - (k[u] + 1.0)[:, None] * p[v]
        normal[v] = np.cross(p[u] - p[v], w_sum)

    length = np.linalg.norm(normal, axis=1, keepdims=True)
    return np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)


def fan_triangles(counts: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(T,3) vertex indices: polygon i becomes (v0, vj, vj+1) for j = 1 … n−2."""
    counts = np.asarray(counts, dtype=np.int64)
    start = np.cumsum(counts) - counts
    n_tri = counts - 2
    first = np.repeat(start, n_tri)
    j = np.arange(int(n_tri.sum())) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    return np.stack([idx[first], idx[first + j], idx[first + j + 1]], axis=1)


def _next_corner(counts: np.ndarray) -> np.ndarray:
    n = int(counts.sum())
    start = np.cumsum(counts) - counts
    nxt = np.arange(1, n + 1, dtype=np.int64)
    nxt[start + counts - 1] = start
    return nxt


def _check_indices(counts, idx, n_vert, path, where) -> None:
    small = np.flatnonzero(counts < 3)
    if small.size:
        raise UserError(f"polygon {small[0]} has {counts[small[0]]} vertices; the CS184 "
                        "binary needs at least 3", path=path, where=where)
    bad = np.flatnonzero((idx < 0) | (idx >= n_vert))
    if bad.size:
        raise UserError(f"vertex index {idx[bad[0]]} is outside its source of {n_vert} positions",
                        path=path, where=where)
    poly = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
    key = np.sort(poly * n_vert + idx)
    dup = np.flatnonzero(key[1:] == key[:-1])
    if dup.size:
        raise UserError(f"polygon {key[dup[0]] // n_vert} repeats vertex {key[dup[0]] % n_vert}",
                        path=path, where=where)
    used = np.zeros(n_vert, bool)
    used[idx] = True
    if not used.all():
        raise UserError(f"{n_vert - int(used.sum())} of {n_vert} positions are used by no "
                        "polygon; the CS184 binary refuses such meshes", path=path, where=where)


def _twins(counts, idx, nxt, n_vert, path, where) -> np.ndarray:
    """Index of the opposite half-edge of every corner's outgoing half-edge, or −1."""
    key = idx * n_vert + idx[nxt]
    order = np.argsort(key, kind="stable")
    sk = key[order]
    dup = np.flatnonzero(sk[1:] == sk[:-1])
    if dup.size:
        e = sk[dup[0]]
        raise UserError(f"edge ({e // n_vert}, {e % n_vert}) appears twice with the same "
                        "orientation (non-manifold or inconsistently wound); the CS184 "
                        "binary refuses such meshes", path=path, where=where)
    rev = idx[nxt] * n_vert + idx
    pos = np.minimum(np.searchsorted(sk, rev), len(sk) - 1)
    found = sk[pos] == rev
    return np.where(found, order[pos], -1)


def _check_manifold(idx, nxt, twin, n_vert, path, where) -> None:
    """Each vertex's corners must form one fan (HalfedgeMesh::build's vertex check)."""
    has = twin >= 0
    src = np.flatnonzero(has)
    dst = nxt[twin[has]]
    n = len(idx)
    graph = coo_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=True, connection="weak")
    if n_comp != n_vert:
        fans = np.bincount(idx[np.unique(label, return_index=True)[1]], minlength=n_vert)
        v = int(np.flatnonzero(fans > 1)[0])
        raise UserError(f"vertex {v} is non-manifold (its faces form {fans[v]} separate "
                        "fans); the CS184 binary refuses such meshes", path=path, where=where)
