"""Bounding volume hierarchy over triangles and spheres, as flat arrays for numba.

Build (`build_accel`) runs in numba over per-primitive boxes (in the interpreter for a
scene of a few dozen primitives: `_interpreted`); three split rules:

- "sah": binned surface-area heuristic (Wald, "On fast construction of SAH-based bounding
  volume hierarchies", 2007), the default;
- "homework": the CS184 Part 2 rule: the longest axis of the centroid box, split at the
  mean centroid, halve the range when one side would be empty (all centroids equal);
- "none": one leaf holding everything (brute force, the reference the tests compare to).

No leaf holds more than `max_leaf_size` primitives (the homework's rule stops exactly
there); SAH also splits a smaller node when its cost model says that pays, which keeps
far-apart primitives (a Cornell box's floor and ceiling) out of one leaf.  The binary tree
the rule builds is then collapsed into a WIDTH-wide (8) one for traversal (each record
opens its largest interior children until it has eight), stored as 256-byte records
holding the eight child boxes in float32 (rounded outwards, so they still contain their
primitives) next to the child links.  Traversal tests the eight boxes at once with
explicit <8 x double> vector code and visits the hit children front to back in an order
fixed at build time for each of the ray direction's eight octants (`node_order`): the
split axes of the binary nodes a record replaced decide it, as a binary BVH's traversal
takes the near child first.  On CBbunny that traced 1.12–1.15× the rays per second of
sorting the hit children by entry distance at every record (4-wide then; the ranking and
its scattered stores were a quarter of the traversal's samples); the distances still
cull pending nodes beyond the closest hit.  Eight-wide records traced 1.04–1.15× the
rays per second of four-wide ones on CBbunny and cornell_blob (one thread, loaded
machine), the same hits.

Primitive ids are 0..T−1 for the scene's triangles (Scene.tri_* order) and T..T+S−1 for its
spheres.  A leaf's primitives are re-stored next to each other as *packets* of `LANES`,
structure-of-arrays (a packet is nine rows of four lanes), its triangles first and then
its spheres, never both in one packet.  Traversal tests a triangle packet with explicit
<4 x double> Möller–Trumbore code, lane for lane the scalar `ray_triangle`: one division
and no data-dependent branch for four triangles.  Spheres are tested one by one.

Traversal (`closest_hit`, `any_hit`) is iterative with a fixed stack on the native
stack; the build keeps the binary tree within `MAX_DEPTH` levels by switching to halving
splits near that depth (only pathological inputs ever get there).  Primitive tests run
in float64 and equal-t hits go to the smaller primitive id, so every tree returns
exactly the brute-force answer, bit for bit.
"""

from __future__ import annotations

import functools
import math
from types import FunctionType
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import carray, njit, prange, types
from numba.core import cgutils
from numba.core.registry import CPUDispatcher
from numba.extending import intrinsic

from renderer.intersect import SPHERE_WIDTH, TRI_WIDTH, ray_sphere_at
from renderer.scene import Scene

MAX_DEPTH = 64  # the build never makes a deeper binary tree
LANES = 4  # primitives per packet
WIDTH = 8  # children per record of the collapsed tree
RANK_BITS = WIDTH.bit_length() - 1  # bits of one child slot in node_order
# traversal stack: ≤ WIDTH − 1 pending siblings per record level, + 8 spare
STACK = (WIDTH - 1) * MAX_DEPTH + 8
SAH_BINS = 32
# scenes of at most this many primitives are built in the interpreter (`_interpreted`)
INTERPRETED_MAX = 64
# SAH cost of visiting a node, in units of one primitive test, for deciding whether a
# node of at most max_leaf_size primitives is worth splitting (2 measured fastest of
# 1, 2, 3, 4 on CBbunny and cornell_blob)
SAH_TRAVERSAL_COST = 2.0
METHODS = {"none": 0, "homework": 1, "sah": 2}
# The slab test's far distance is scaled up by 1 + 2·γ₃ (Pharr, Jakob, Humphreys, PBRT 3e
# §3.9.2) so that rounding never culls a box the ray really enters.  Its entry distance
# is scaled down by 64 ulps: a primitive's own t (Möller–Trumbore rounds differently) can
# fall a few ulps short of its box's entry distance, most visibly for coplanar triangles
# in a flat box, and an equal-t tie must still reach the smaller id in another box.
_FAR_PAD = 1.0 + 2.0 * (3 * 2.0**-53) / (1 - 3 * 2.0**-53)
_NEAR_PAD = 1.0 - 64 * 2.0**-53


class Accel(NamedTuple):
    """A built BVH and the primitive data traversal reads.  P primitives, N nodes.

    prim_data: float64 (G,9,4), G packets of LANES primitives: rows v0, e1, e2 (x, y, z
    each) of a triangle packet, rows c, r of a sphere packet; unused lanes are NaN (every
    test misses them).  prim_index: int32 (G,4) primitive id of each lane, −1 if unused.
    prim_slot: int32 (P,) where primitive id p is stored: packet·LANES + lane.
    tri_normals: float64 (T,9) per-corner unit normals n0, n1, n2 by triangle id.
    material: int32 (P,) material id by primitive id.
    node_box: float32 (R,8,WIDTH), one record of 32·WIDTH bytes per WIDTH-wide node:
    planes 0–5 (lo x, y, z, hi x, y, z) of its children's boxes, rounded outwards; an
    unused child has an empty box (lo = +inf, hi = −inf).  node_link: int32
    (R,8,WIDTH), the same memory: [r, 6, j] is child j's record (or its leaf's first
    packet), [r, 7, j] is −1 for a record or the leaf's packet count.  Record 0 is the
    root.  node_order: int32 (R,8), [r, o] for direction octant o (bit a set when the
    ray goes the negative way along axis a): the record's child slots front to back,
    RANK_BITS each, the slot of rank p at bit RANK_BITS·p.
    n_tri: T.  n_nodes, depth: nodes and levels below the root of the binary tree the
    split rule built (the records are that tree collapsed).
    """

    prim_data: np.ndarray
    prim_index: np.ndarray
    prim_slot: np.ndarray
    tri_normals: np.ndarray
    material: np.ndarray
    node_box: np.ndarray
    node_link: np.ndarray
    node_order: np.ndarray
    n_tri: int
    n_nodes: int
    depth: int

    @property
    def n_prims(self) -> int:
        return int(self.prim_slot.shape[0])

    @property
    def n_records(self) -> int:
        return int(self.node_box.shape[0])


# ----------------------------------------------------------------------------- build


@njit(cache=True, inline="always")
def _half_area(lx, ly, lz, hx, hy, hz):
    ex, ey, ez = hx - lx, hy - ly, hz - lz
    if ex < 0.0:  # empty box
        return 0.0
    return ex * ey + ey * ez + ez * ex


# columns of the build's per-primitive rows: box lo (x, y, z), box hi, centroid
P_LO, P_HI, P_C, P_COLS = 0, 3, 6, 9


@njit(cache=True, inline="always")
def _range_bounds(prims, start, end, out):
    """out[0:6] = box of the primitives, out[6:12] = box of their centroids."""
    for j in range(3):
        out[j] = out[6 + j] = math.inf
        out[3 + j] = out[9 + j] = -math.inf
    for i in range(start, end):
        for j in range(3):
            out[j] = min(out[j], prims[i, P_LO + j])
            out[3 + j] = max(out[3 + j], prims[i, P_HI + j])
            out[6 + j] = min(out[6 + j], prims[i, P_C + j])
            out[9 + j] = max(out[9 + j], prims[i, P_C + j])


@njit(cache=True, inline="always")
def _bin(c, lo, scale):
    """SAH bin of centroid coordinate c (the same expression for binning and partition)."""
    return int(min((c - lo) * scale, SAH_BINS - 1.0))


@njit(cache=True, inline="always")
def _swap(order, prims, i, j):
    """Exchange primitives i and j of the range being partitioned: ids and rows."""
    order[i], order[j] = order[j], order[i]
    for k in range(P_COLS):
        prims[i, k], prims[j, k] = prims[j, k], prims[i, k]


@njit(cache=True, inline="always")
def _partition_mean(order, prims, start, end, axis, split):
    """Move primitives with centroid < split to the front; return the split point."""
    i, j = start, end - 1
    while i <= j:
        if prims[i, P_C + axis] < split:
            i += 1
        else:
            _swap(order, prims, i, j)
            j -= 1
    return i


@njit(cache=True, inline="always")
def _partition_bin(order, prims, start, end, axis, lo, scale, split_bin):
    """Move primitives in SAH bins below split_bin to the front; return the split point."""
    i, j = start, end - 1
    while i <= j:
        if _bin(prims[i, P_C + axis], lo, scale) < split_bin:
            i += 1
        else:
            _swap(order, prims, i, j)
            j -= 1
    return i


@njit(cache=True)
def _sah_split(prims, start, end, cb, counts, boxes, right_area, right_count, acc):
    """Binned SAH over the three axes; returns (axis, lo, scale, bin, cost) of the
    cheapest split, cost = n_L·A_L + n_R·A_R (half areas), or axis −1 when every
    centroid coincides.

    One pass over the primitives bins them along all three axes (counts, boxes: a row
    per axis), so each primitive's row is read once, not once per axis."""
    best_cost, best_axis, best_bin = math.inf, -1, 0
    best_lo, best_scale = 0.0, 0.0
    los, scales = acc[6:9], acc[9:12]
    for axis in range(3):
        los[axis], ext = cb[6 + axis], cb[9 + axis] - cb[6 + axis]
        scales[axis] = SAH_BINS / ext if ext > 0.0 else 0.0
        for b in range(SAH_BINS):
            counts[axis, b] = 0
            for j in range(3):
                boxes[axis, b, j] = math.inf
                boxes[axis, b, 3 + j] = -math.inf
    for i in range(start, end):
        for axis in range(3):
            if scales[axis] == 0.0:  # every centroid in one plane: nothing to split
                continue
            b = _bin(prims[i, P_C + axis], los[axis], scales[axis])
            counts[axis, b] += 1
            for j in range(3):
                boxes[axis, b, j] = min(boxes[axis, b, j], prims[i, P_LO + j])
                boxes[axis, b, 3 + j] = max(boxes[axis, b, 3 + j], prims[i, P_HI + j])
    for axis in range(3):
        if scales[axis] == 0.0:
            continue
        # right-to-left sweep: suffix areas and counts
        for j in range(3):
            acc[j] = math.inf
            acc[3 + j] = -math.inf
        n = 0
        for b in range(SAH_BINS - 1, 0, -1):
            for j in range(3):
                acc[j] = min(acc[j], boxes[axis, b, j])
                acc[3 + j] = max(acc[3 + j], boxes[axis, b, 3 + j])
            n += counts[axis, b]
            right_area[b] = _half_area(acc[0], acc[1], acc[2], acc[3], acc[4], acc[5])
            right_count[b] = n
        for j in range(3):
            acc[j] = math.inf
            acc[3 + j] = -math.inf
        n = 0
        for b in range(1, SAH_BINS):  # split between bins b−1 and b
            for j in range(3):
                acc[j] = min(acc[j], boxes[axis, b - 1, j])
                acc[3 + j] = max(acc[3 + j], boxes[axis, b - 1, 3 + j])
            n += counts[axis, b - 1]
            if n == 0 or right_count[b] == 0:
                continue
            cost = n * _half_area(acc[0], acc[1], acc[2], acc[3], acc[4], acc[5]) \
                + right_count[b] * right_area[b]
            if cost < best_cost:
                best_cost, best_axis, best_bin = cost, axis, b
                best_lo, best_scale = los[axis], scales[axis]
    return best_axis, best_lo, best_scale, best_bin, best_cost


@njit(cache=True)
def _choose_split(order, prims, start, end, cb, method, depth, max_leaf, scratch):
    """Split point of order[start:end] (sorted in place, with its rows of prims), by the
    homework rule or SAH; −1 for "make a leaf" (SAH only, for n ≤ max_leaf, when
    splitting would not pay).

    Falls back to halving when a side would be empty (all centroids coincide) and near
    MAX_DEPTH, where halving bounds the levels still to come by log2(n)."""
    n = end - start
    mid = start
    if depth + math.ceil(math.log2(n)) + 2 >= MAX_DEPTH:
        if n <= max_leaf:
            return -1
    elif method == 1:
        axis = 0
        for j in range(1, 3):
            if cb[9 + j] - cb[6 + j] > cb[9 + axis] - cb[6 + axis]:
                axis = j
        mean = 0.0
        for i in range(start, end):
            mean += prims[i, P_C + axis]
        mid = _partition_mean(order, prims, start, end, axis, mean / n)
    else:
        counts, boxes, right_area, right_count, box_acc = scratch
        axis, lo, scale, b, cost = _sah_split(prims, start, end, cb, counts, boxes,
                                              right_area, right_count, box_acc)
        if n <= max_leaf:  # a leaf is allowed: split only where SAH says it pays
            area = _half_area(cb[0], cb[1], cb[2], cb[3], cb[4], cb[5])
            if axis < 0 or not (area > 0.0 and SAH_TRAVERSAL_COST + cost / area < n):
                return -1  # (a box without area, a line or a point, is never worth it)
        if axis >= 0:
            mid = _partition_bin(order, prims, start, end, axis, lo, scale, b)
    if mid in (start, end):
        mid = start + n // 2
    return mid


@njit(cache=True, inline="always")
def _f32_down(x):
    """The largest float32 ≤ x (boxes stored in float32 must still contain the prims)."""
    y = np.float32(x)
    return np.nextafter(y, np.float32(-np.inf)) if y > x else y


@njit(cache=True, inline="always")
def _f32_up(x):
    y = np.float32(x)
    return np.nextafter(y, np.float32(np.inf)) if y < x else y


@njit(cache=True)
def _build(prims, method, max_leaf):
    """Binary BVH over P primitives, nodes depth first with siblings side by side.

    prims: float64 (P, P_COLS), each primitive's box and centroid, reordered in place
    with the primitive ids, so that every pass over a node's range reads its rows one
    after another (through `order` they were gathered from all over the array, and
    those reads were most of the build's time).
    Returns (order, bounds (N,6), child (N,), count (N,), depth): an interior node has
    count −1 and children child, child+1; a leaf holds order[child:child+count]."""
    n_prim = prims.shape[0]
    order = np.arange(n_prim).astype(np.int32)
    cap = max(2 * n_prim - 1, 1)
    bounds = np.empty((cap, 6))
    child = np.zeros(cap, np.int32)
    count = np.zeros(cap, np.int32)
    cb = np.empty(12)
    scratch = (np.zeros((3, SAH_BINS), np.int64), np.empty((3, SAH_BINS, 6)),
               np.empty(SAH_BINS), np.empty(SAH_BINS, np.int64), np.empty(12))
    # work items (node, start, end, depth); depth first, so the stack never holds more
    # than one pending sibling per level
    stack = np.empty((2 * MAX_DEPTH + 4, 4), np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, 0, n_prim, 0
    sp, n_nodes, max_depth = 1, 1, 0
    while sp > 0:
        sp -= 1
        node, start, end, depth = stack[sp]
        max_depth = max(max_depth, depth)
        _range_bounds(prims, start, end, cb)
        for j in range(6):  # (not a slice assignment: see the stack's stores below)
            bounds[node, j] = cb[j]
        n = end - start
        # the homework stops at max_leaf_size; SAH may still split a small node that
        # mixes far-apart primitives (two walls in one leaf would be tested by every ray)
        mid = -1
        if method == 2 and n > 1 or method == 1 and n > max_leaf:
            mid = _choose_split(order, prims, start, end, cb, method, depth, max_leaf,
                                scratch)
        if mid < 0:
            child[node], count[node] = start, n
            continue
        c = n_nodes
        n_nodes += 2
        child[node], count[node] = c, -1
        # (element stores: storing a tuple into a row, like a slice assignment, compiles
        # numba's shape-mismatch message formatting, seconds of a cold start)
        stack[sp, 0], stack[sp, 1], stack[sp, 2], stack[sp, 3] = c + 1, mid, end, depth + 1
        stack[sp + 1, 0], stack[sp + 1, 1] = c, start
        stack[sp + 1, 2], stack[sp + 1, 3] = mid, depth + 1
        sp += 2
    return order, bounds[:n_nodes], child[:n_nodes], count[:n_nodes], max_depth


@njit(cache=True, inline="always")
def _set_child(box, link, rec, j, bounds, b, ref, cnt):
    """Store child j of record rec: binary node b's box (rounded outwards to float32,
    structure-of-arrays) and its link (ref, cnt)."""
    for a in range(3):
        box[rec, a, j] = _f32_down(bounds[b, a])
        box[rec, 3 + a, j] = _f32_up(bounds[b, 3 + a])
    link[rec, 6, j] = ref
    link[rec, 7, j] = cnt


@njit(cache=True, inline="always")
def _split_keys(keys, depth, lo, hi, bounds, c):
    """A record being collapsed puts sibling binary nodes c and c + 1 in slots lo and
    hi, where their parent was (slot lo).  Both inherit the parent's front-to-back key
    (keys[lo, octant], depth[lo] bits so far, most significant first) and get one more
    bit: 0 for the sibling a ray of that direction octant reaches first along the axis
    their box centres differ most along."""
    axis, gap, ahead = 0, -1.0, 0.0
    for a in range(3):
        d = (bounds[c + 1, a] + bounds[c + 1, 3 + a]) - (bounds[c, a] + bounds[c, 3 + a])
        if abs(d) > gap:
            axis, gap, ahead = a, abs(d), d
    bit = 1 << (WIDTH - 2 - depth[lo])  # a slot is opened at most WIDTH − 2 times
    for octant in range(8):
        # c is the farther one when c + 1 lies ahead along the axis and the ray goes
        # the negative way, or the other way round
        c_far = (ahead >= 0.0) == (octant >> axis & 1 == 1)
        keys[hi, octant] = keys[lo, octant] | (0 if c_far else bit)
        keys[lo, octant] |= bit if c_far else 0
    depth[lo] += 1
    depth[hi] = depth[lo]


@njit(cache=True, inline="always")
def _octant_orders(keys, nk, out):
    """out[octant] = the record's child slots in front-to-back order for that direction
    octant: the slot of rank p (RANK_BITS bits) at bit RANK_BITS·p; unused slots
    (nk…WIDTH − 1) rank last."""
    for octant in range(8):
        rank = 0
        for j in range(nk):
            p = 0
            for i in range(nk):
                p += keys[i, octant] < keys[j, octant]
            rank |= j << RANK_BITS * p
        for j in range(nk, WIDTH):
            rank |= j << RANK_BITS * j
        out[octant] = rank


@njit(cache=True, inline="always")
def _clear_record(box, link, rec):
    """Record rec with every child slot unused: empty boxes, zero links."""
    box[rec, :3] = np.inf
    box[rec, 3:6] = -np.inf
    link[rec, 6:] = 0


@njit(cache=True)
def _collapse(bounds, child, count, box, link, order):
    """Turn the binary tree into a WIDTH-wide one: each record takes a node's children
    and keeps opening its largest interior child until it has WIDTH.  order[r] gets
    record r's child orders by direction octant (`_octant_orders`).  Returns the number of
    records.  Unused child slots get an empty box (lo = +inf, hi = −inf: never hit).
    Only the records made are written: box is allocated for the most the tree could need
    (several times what it does need at WIDTH 8), and its untouched pages never become
    resident."""
    _clear_record(box, link, 0)
    if count[0] >= 0:  # the root is a leaf
        _set_child(box, link, 0, 0, bounds, 0, 0, count[0])
        _octant_orders(np.zeros((WIDTH, 8), np.int64), 1, order[0])
        return 1
    kids = np.empty(WIDTH, np.int64)
    keys = np.empty((WIDTH, 8), np.int64)
    depth = np.empty(WIDTH, np.int64)
    stack = np.empty(((WIDTH - 1) * MAX_DEPTH + 4, 2), np.int64)  # (binary node, record)
    stack[0, 0], stack[0, 1] = 0, 0
    sp, n_rec = 1, 1
    while sp > 0:
        sp -= 1
        b, rec = stack[sp]
        kids[0], kids[1] = child[b], child[b] + 1
        keys[0, :] = 0
        depth[0] = 0
        _split_keys(keys, depth, 0, 1, bounds, child[b])
        nk = 2
        while nk < WIDTH:
            best, best_area = -1, -1.0
            for j in range(nk):
                k = kids[j]
                if count[k] < 0:
                    area = _half_area(bounds[k, 0], bounds[k, 1], bounds[k, 2],
                                      bounds[k, 3], bounds[k, 4], bounds[k, 5])
                    if area > best_area:
                        best, best_area = j, area
            if best < 0:
                break
            k = kids[best]
            kids[best], kids[nk] = child[k], child[k] + 1
            _split_keys(keys, depth, best, nk, bounds, child[k])
            nk += 1
        _octant_orders(keys, nk, order[rec])
        for j in range(nk):
            k = kids[j]
            if count[k] >= 0:
                _set_child(box, link, rec, j, bounds, k, k, count[k])
            else:
                _set_child(box, link, rec, j, bounds, k, n_rec, -1)
                _clear_record(box, link, n_rec)
                stack[sp, 0], stack[sp, 1] = k, n_rec
                sp += 1
                n_rec += 1
    return n_rec


@njit(cache=True)
def _packet_count(order, child, count, n_tri):
    """How many packets `_pack` makes: per leaf, its triangles and its spheres each
    rounded up to whole packets (allocated exactly: a packet is 288 bytes, and one per
    primitive would be 4× what a 1M-triangle SAH tree needs)."""
    n = 0
    for node in range(child.shape[0]):
        if count[node] >= 0:
            tris = 0
            for i in range(child[node], child[node] + count[node]):
                tris += order[i] < n_tri
            n += -(-tris // LANES) - (-(count[node] - tris) // LANES)
    return n


@njit(cache=True)
def _link_leaves(link, n_rec, child, count):
    """Point the records' leaf children at their packets: `_collapse` runs before
    `_pack` (so the binary tree's float64 boxes are freed before the packets exist) and
    links a leaf child to its binary node; `_pack` has since set that node's (first
    packet, packet count).  Only a leaf with primitives has a positive count there:
    unused slots keep their zero links, as does an empty scene's root leaf (0 packets
    from packet 0, what `_pack` gives it)."""
    for rec in range(n_rec):
        for j in range(WIDTH):
            if link[rec, 7, j] > 0:
                k = link[rec, 6, j]
                link[rec, 6, j], link[rec, 7, j] = child[k], count[k]


@njit(cache=True)
def _pack(order, child, count, tv, sphere_c, sphere_r, data, index, slot):
    """Store each leaf's primitives (order[child:child+count]) as packets in data/index,
    triangles first, and make its link (first packet, packet count).

    The rows are computed here from the scene's arrays, the same float64 expressions as
    renderer.intersect's `triangle_rows` (v0, v1 − v0, v2 − v0) and `sphere_rows`
    (centre, radius), rather than copied from a (P, 9) table made first: at 1M
    triangles that table would add 69 MiB to the build's peak memory."""
    n_tri = tv.shape[0]
    g = 0
    for node in range(child.shape[0]):
        if count[node] < 0:
            continue
        start, end, first = child[node], child[node] + count[node], g
        for spheres in (False, True):
            lane = LANES
            for i in range(start, end):
                p = order[i]
                if (p >= n_tri) != spheres:
                    continue
                if lane == LANES:
                    g, lane = g + 1, 0
                if spheres:
                    for a in range(3):
                        data[g - 1, a, lane] = sphere_c[p - n_tri, a]
                    data[g - 1, 3, lane] = sphere_r[p - n_tri]
                    for r in range(SPHERE_WIDTH, TRI_WIDTH):  # as the table's zero fill
                        data[g - 1, r, lane] = 0.0
                else:
                    for a in range(3):
                        data[g - 1, a, lane] = tv[p, 0, a]
                        data[g - 1, 3 + a, lane] = tv[p, 1, a] - tv[p, 0, a]
                        data[g - 1, 6 + a, lane] = tv[p, 2, a] - tv[p, 0, a]
                index[g - 1, lane] = p
                slot[p] = (g - 1) * LANES + lane
                lane += 1
        child[node], count[node] = first, g - first


def _aligned(shape: tuple[int, ...], dtype) -> np.ndarray:
    """An empty array starting on a 64-byte boundary (a cache line)."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape))
    raw = np.empty(n + 64 // dtype.itemsize, dtype)
    skip = (-raw.ctypes.data % 64) // dtype.itemsize
    return raw[skip:skip + n].reshape(shape)


def build_accel(scene: Scene, method: str = "sah", max_leaf_size: int = 4) -> Accel:
    """Build the BVH of all of `scene`'s triangles and spheres.

    A scene of at most INTERPRETED_MAX primitives (a Cornell box with a few spheres) is
    built by the build's own Python source run by the interpreter (`_interpreted`),
    unless this process already has the compiled build (then it is faster); a larger
    one by numba.  The two make the same arrays, byte for byte."""
    if method not in METHODS:
        raise ValueError(f"unknown BVH method {method!r}; choose one of {sorted(METHODS)}")
    if max_leaf_size < 1:
        raise ValueError(f"max_leaf_size must be >= 1, got {max_leaf_size}")
    small = scene.n_triangles + scene.n_spheres <= INTERPRETED_MAX and not _pack.signatures
    assemble = _interpreted()["_assemble"] if small else _assemble
    return assemble(scene, METHODS[method], int(max_leaf_size))


def _assemble(scene: Scene, method: int, max_leaf: int) -> Accel:
    """`build_accel` after its checks: method is a METHODS code."""
    tv = np.ascontiguousarray(scene.tri_vertices, np.float64)
    n_tri = scene.n_triangles
    r = scene.sphere_radius[:, None]
    prims = np.empty((n_tri + scene.n_spheres, P_COLS))
    lo, hi, c = prims[:, P_LO:P_LO + 3], prims[:, P_HI:P_HI + 3], prims[:, P_C:P_C + 3]
    np.concatenate([tv.min(axis=1), scene.sphere_center - r], out=lo)
    np.concatenate([tv.max(axis=1), scene.sphere_center + r], out=hi)
    np.multiply(0.5, lo + hi, out=c)
    order, bounds, child, count, depth = _build(prims, method, max_leaf)
    del prims, lo, hi, c  # (P, P_COLS): free before the packets are made
    box = _aligned((max(bounds.shape[0] // 2, 1), 8, WIDTH), np.float32)  # 32·WIDTH bytes
    link = box.view(np.int32)
    octant_order = np.empty((box.shape[0], 8), np.int32)
    n_rec = _collapse(bounds, child, count, box, link, octant_order)
    n_nodes = int(bounds.shape[0])
    del bounds  # (N, 6) float64: free before the packets are made
    n_packets = _packet_count(order, child, count, n_tri)
    packets = _aligned((max(n_packets, 1), TRI_WIDTH, LANES), np.float64)
    packets[:] = np.nan
    index = np.full((max(n_packets, 1), LANES), -1, np.int32)
    slot = np.empty(order.shape[0], np.int32)
    _pack(order, child, count, tv, np.ascontiguousarray(scene.sphere_center, np.float64),
          np.ascontiguousarray(scene.sphere_radius, np.float64), packets, index, slot)
    _link_leaves(link, n_rec, child, count)
    return Accel(
        prim_data=packets[:n_packets],
        prim_index=index[:n_packets],
        prim_slot=slot,
        tri_normals=np.ascontiguousarray(scene.tri_normals.reshape(n_tri, 9), np.float64),
        material=np.ascontiguousarray(
            np.concatenate([scene.tri_material, scene.sphere_material]), np.int32),
        node_box=box[:n_rec],
        node_link=link[:n_rec],
        node_order=octant_order[:n_rec],
        n_tri=n_tri,
        n_nodes=n_nodes,
        depth=int(depth),
    )


@functools.cache
def _interpreted() -> dict:
    """This module's namespace with every numba function in it (and `_assemble`) replaced
    by its Python source, bound to that namespace, so that calls among them stay in the
    interpreter.

    Why: compiling the build's functions is about 9 CPU s of a cold start, and a small
    scene's build takes the interpreter about a millisecond a primitive (CBgems' 250
    triangles: 0.25 s); the operations are the same IEEE float64 and float32 ones, so the
    arrays are the same (tests/test_bvh.py compares them)."""
    namespace = dict(globals())
    for name, value in globals().items():
        if isinstance(value, CPUDispatcher):
            value = value.py_func
        elif name != "_assemble":
            continue
        namespace[name] = FunctionType(value.__code__, namespace, name, value.__defaults__)
    return namespace


# ------------------------------------------------------------------------- traversal


@intrinsic
def stack_array(typingctx, dtype, size):
    """A fixed-size scratch array on the native stack: a pointer to `size` (a literal)
    items of `dtype`, for `carray`.  Saves a heap allocation per ray."""
    if not isinstance(size, types.IntegerLiteral):
        return None
    item = dtype.dtype

    def codegen(context, builder, sig, args):
        return cgutils.alloca_once(builder, context.get_value_type(item),
                                   size=size.literal_value)

    return types.CPointer(item)(dtype, size), codegen


@njit(cache=True, inline="always")
def _inverse(x):
    """1/x with ±0 → ±inf, written so that no caller's error model adds a raise path."""
    return 1.0 / x if x != 0.0 else math.copysign(math.inf, x)


def _splat(builder: ir.IRBuilder, vec_type: ir.VectorType, x: ir.Value) -> ir.Value:
    """x in every lane of a vec_type."""
    vec = ir.Constant(vec_type, ir.Undefined)
    for lane in range(vec_type.count):
        vec = builder.insert_element(vec, x, ir.Constant(ir.IntType(32), lane))
    return vec


def _plane_loader(context, builder, aryty, ary_value, cur):
    """A function of a plane index p (an intp ir.Value, 0–5: lo x, y, z, hi x, y, z)
    giving record `cur`'s WIDTH child boxes' plane p: a <WIDTH x float> load widened to
    <WIDTH x double>."""
    ary = context.make_array(aryty)(context, builder, value=ary_value)
    shape = cgutils.unpack_tuple(builder, ary.shape)
    strides = cgutils.unpack_tuple(builder, ary.strides)
    intp = context.get_value_type(types.intp)
    fw = ir.VectorType(ir.FloatType(), WIDTH)
    dw = ir.VectorType(ir.DoubleType(), WIDTH)

    def plane(p):
        ptr = cgutils.get_item_pointer2(context, builder, ary.data, shape, strides,
                                        aryty.layout, [cur, p, ir.Constant(intp, 0)])
        return builder.fpext(builder.load(ptr, typ=fw, align=4), dw)

    return plane


def _slab_from(builder, near, far, inv, tmin, tmax):
    """The slab test of a record's WIDTH boxes given, per axis, (near plane − origin) and
    (far plane − origin) as <WIDTH x double>, the ray's 1/d (scalars) and its [tmin,
    tmax]: (padded entry distances, hit) as <WIDTH x double> and <WIDTH x i1>.  The one
    slab expression of `_slab` and `_slab_shadow`."""
    dw = ir.VectorType(ir.DoubleType(), WIDTH)

    def splat(x):
        return _splat(builder, dw, x)

    tn = splat(tmin)
    tf = splat(ir.Constant(ir.DoubleType(), math.inf))
    for a in range(3):
        i = splat(inv[a])
        t = builder.fmul(near[a], i)
        tn = builder.select(builder.fcmp_ordered(">", t, tn), t, tn)
        t = builder.fmul(far[a], i)
        tf = builder.select(builder.fcmp_ordered("<", t, tf), t, tf)
    tf = builder.fmul(tf, splat(ir.Constant(ir.DoubleType(), _FAR_PAD)))
    tmax_v = splat(tmax)
    tf = builder.select(builder.fcmp_ordered("<", tmax_v, tf), tmax_v, tf)
    tn = builder.fmul(tn, splat(ir.Constant(ir.DoubleType(), _NEAR_PAD)))
    return tn, builder.fcmp_ordered("<=", tn, tf)


def _mask_bits(builder, hit):
    """A <WIDTH x i1> as an int64 with lane j at bit j."""
    return builder.zext(builder.bitcast(hit, ir.IntType(WIDTH)), ir.IntType(64))


@intrinsic
def _slab(typingctx, nb, cur, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tmax):
    """Slab test of the WIDTH children of record `cur`, as vector code.

    numba leaves LLVM's SLP vectorizer off (it has miscompiled), so the boxes are tested
    with explicit <WIDTH x double> instructions: each plane is one <WIDTH x float> load,
    widened to double.  nx, ny, nz are the planes (0–5: lo x, y, z, hi x, y, z) the ray
    enters through.  Per lane this computes exactly what the scalar slab test would,
    including the NaN rule: a NaN slab distance (the ray in a slab's plane, 0·inf) loses
    every comparison and so is ignored, which only makes the test conservative; the
    entry distance is padded by _NEAR_PAD.  Returns (hit mask, entry distances, a
    WIDTH-tuple): bit j is set when the ray enters child j's box."""
    sig = types.Tuple((types.int64, types.UniTuple(types.float64, WIDTH)))(
        nb, cur, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tmax)

    def codegen(context, builder, sig, args):
        intp = context.get_value_type(types.intp)

        def index(k):
            return context.cast(builder, args[k], sig.args[k], types.intp)

        plane = _plane_loader(context, builder, sig.args[0], args[0], index(1))
        dw = ir.VectorType(ir.DoubleType(), WIDTH)
        near, far = [], []
        for a in range(3):
            org = _splat(builder, dw, args[5 + a])
            p = index(2 + a)
            near.append(builder.fsub(plane(p), org))
            far.append(builder.fsub(plane(builder.sub(ir.Constant(intp, 3 + 2 * a), p)),
                                    org))
        tn, hit = _slab_from(builder, near, far, args[8:11], args[11], args[12])
        dists = [builder.extract_element(tn, ir.Constant(ir.IntType(32), j))
                 for j in range(WIDTH)]
        return context.make_tuple(builder, sig.return_type, [
            _mask_bits(builder, hit), context.make_tuple(builder, sig.return_type[1], dists)])

    return sig, codegen


@intrinsic
def _slab_shadow(typingctx, nb, cur, ox, oy, oz, ixs, iys, izs, tmin, tmaxs):
    """`_slab`'s hit mask for four rays from one origin (ray r: 1/d = ixs[r], iys[r],
    izs[r], interval [tmin, tmaxs[r]]), the planes loaded and the origin subtracted once
    for all four: bits WIDTH·r… are ray r's child mask, exactly what `_slab` returns for
    it alone."""
    sig = types.int64(nb, cur, ox, oy, oz, ixs, iys, izs, tmin, tmaxs)

    def codegen(context, builder, sig, args):
        intp = context.get_value_type(types.intp)
        plane = _plane_loader(context, builder, sig.args[0], args[0],
                              context.cast(builder, args[1], sig.args[1], types.intp))
        dw = ir.VectorType(ir.DoubleType(), WIDTH)
        lo, hi = [], []
        for a in range(3):
            org = _splat(builder, dw, args[2 + a])
            lo.append(builder.fsub(plane(ir.Constant(intp, a)), org))
            hi.append(builder.fsub(plane(ir.Constant(intp, 3 + a)), org))
        i64 = ir.IntType(64)
        zero = ir.Constant(ir.DoubleType(), 0.0)
        mask = ir.Constant(i64, 0)
        for r in range(4):
            inv = [builder.extract_value(args[5 + a], r) for a in range(3)]
            near, far = [], []
            for a in range(3):  # a negative direction enters through the hi plane
                neg = builder.fcmp_ordered("<", inv[a], zero)
                near.append(builder.select(neg, hi[a], lo[a]))
                far.append(builder.select(neg, lo[a], hi[a]))
            hit = _slab_from(builder, near, far, inv, args[8],
                             builder.extract_value(args[9], r))[1]
            mask = builder.or_(mask, builder.shl(_mask_bits(builder, hit),
                                                 ir.Constant(i64, WIDTH * r)))
        return mask

    return sig, codegen


@intrinsic
def _lowest_bit(typingctx, x):
    """The index of x's lowest set bit (x ≠ 0), as one instruction (tzcnt)."""
    sig = types.int64(x)

    def codegen(context, builder, sig, args):
        i64 = ir.IntType(64)
        v = context.cast(builder, args[0], sig.args[0], types.int64)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i64, [i64, ir.IntType(1)]), "llvm.cttz.i64")
        return builder.call(fn, [v, ir.Constant(ir.IntType(1), 1)])

    return sig, codegen


def _packet_rows(context, builder, aryty, ary_value, g_value, g_type):
    """The nine rows (v0, e1, e2; x, y, z each) of packet g as <4 x double> loads."""
    ary = context.make_array(aryty)(context, builder, value=ary_value)
    shape = cgutils.unpack_tuple(builder, ary.shape)
    strides = cgutils.unpack_tuple(builder, ary.strides)
    intp = context.get_value_type(types.intp)
    g_i = context.cast(builder, g_value, g_type, types.intp)
    d4 = ir.VectorType(ir.DoubleType(), LANES)

    def row(r):
        ptr = cgutils.get_item_pointer2(context, builder, ary.data, shape, strides,
                                        aryty.layout, [g_i, ir.Constant(intp, r),
                                                       ir.Constant(intp, 0)])
        return builder.load(builder.bitcast(ptr, d4.as_pointer()), align=8)

    return [row(r) for r in range(9)]


def _mt_lanes(builder, rows, origin, rays, tmin):
    """Möller–Trumbore of a packet's four triangles (rows: `_packet_rows`) against rays
    from one origin (three scalars), each ray (dx, dy, dz, tmax) scalars: per ray (ok,
    t, b1, b2), <4 x i1> and three <4 x double>.

    Each lane evaluates exactly the expressions of renderer.intersect.ray_triangle, in
    the same order and with the same comparisons (ordered, so that NaN fails them), so a
    lane hits where the scalar test hits, with the same t, b1, b2 bit for bit
    (tests/test_bvh.py checks this).  The scalar test's early exits become one mask.
    What depends only on the origin (o − v0, its cross product with e1, and t's
    numerator) is computed once for all the rays."""
    d4 = ir.VectorType(ir.DoubleType(), LANES)

    def splat(x):
        return _splat(builder, d4, x)

    mul, sub, add = builder.fmul, builder.fsub, builder.fadd

    def cmp(op, a, b):
        return builder.fcmp_ordered(op, a, b)

    def dot(ax, ay, az, bx, by, bz):
        return add(add(mul(ax, bx), mul(ay, by)), mul(az, bz))

    v0x, v0y, v0z, e1x, e1y, e1z, e2x, e2y, e2z = rows
    ox_, oy_, oz_ = (splat(a) for a in origin)
    tmin_ = splat(tmin)
    zero = ir.Constant(d4, [0.0] * LANES)
    one = ir.Constant(d4, [1.0] * LANES)
    inf = ir.Constant(d4, [math.inf] * LANES)
    fabs = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d4, [d4]),
                                          f"llvm.fabs.v{LANES}f64")
    tx, ty, tz = sub(ox_, v0x), sub(oy_, v0y), sub(oz_, v0z)
    qx = sub(mul(ty, e1z), mul(tz, e1y))
    qy = sub(mul(tz, e1x), mul(tx, e1z))
    qz = sub(mul(tx, e1y), mul(ty, e1x))
    t_num = dot(e2x, e2y, e2z, qx, qy, qz)
    out = []
    for dx, dy, dz, tmax in rays:
        dx_, dy_, dz_, tmax_ = splat(dx), splat(dy), splat(dz), splat(tmax)
        px = sub(mul(dy_, e2z), mul(dz_, e2y))
        py = sub(mul(dz_, e2x), mul(dx_, e2z))
        pz = sub(mul(dx_, e2y), mul(dy_, e2x))
        det = dot(e1x, e1y, e1z, px, py, pz)
        ok = builder.fcmp_unordered("!=", det, zero)  # the scalar test's `det == 0.0` exit
        inv = builder.fdiv(one, det)
        ok = builder.and_(ok, cmp("<", builder.call(fabs, [inv]), inf))
        b1 = mul(dot(tx, ty, tz, px, py, pz), inv)
        ok = builder.and_(ok, builder.and_(cmp(">=", b1, zero), cmp("<=", b1, one)))
        b2 = mul(dot(dx_, dy_, dz_, qx, qy, qz), inv)
        ok = builder.and_(ok, builder.and_(cmp(">=", b2, zero), cmp("<=", add(b1, b2), one)))
        t = mul(t_num, inv)
        ok = builder.and_(ok, builder.and_(cmp(">=", t, tmin_), cmp("<=", t, tmax_)))
        ok = builder.and_(ok, cmp("<", t, inf))
        out.append((ok, t, b1, b2))
    return out


@intrinsic
def _tri4(typingctx, data, g, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Möller–Trumbore of packet g's four triangles, as <4 x double> vector code
    (`_mt_lanes`): lane for lane renderer.intersect.ray_triangle, bit for bit.
    Returns (mask, (t0…t3), (b1 of each lane), (b2 of each lane)): bit j of mask is set
    when lane j hits within [tmin, tmax]; the other lanes' values are meaningless."""
    f64, i64 = types.float64, types.int64
    quad = types.UniTuple(f64, LANES)
    sig = types.Tuple((i64, quad, quad, quad))(data, g, ox, oy, oz, dx, dy, dz, tmin, tmax)

    def codegen(context, builder, sig, args):
        rows = _packet_rows(context, builder, sig.args[0], args[0], args[1], sig.args[1])
        ok, t, b1, b2 = _mt_lanes(builder, rows, args[2:5], [(*args[5:8], args[9])],
                                  args[8])[0]
        mask = builder.zext(builder.bitcast(ok, ir.IntType(LANES)), ir.IntType(64))

        def lanes(v):
            items = [builder.extract_element(v, ir.Constant(ir.IntType(32), j))
                     for j in range(LANES)]
            return context.make_tuple(builder, quad, items)

        return context.make_tuple(builder, sig.return_type,
                                  [mask, lanes(t), lanes(b1), lanes(b2)])

    return sig, codegen


@intrinsic
def _tri4_shadow(typingctx, data, g, ox, oy, oz, dxs, dys, dzs, tmin, tmaxs):
    """Whether each of four rays from one origin (ray r: direction dxs[r], dys[r],
    dzs[r], interval [tmin, tmaxs[r]]) hits any of packet g's four triangles: bit r set
    when `_tri4` of ray r would return a nonzero mask.  The origin's share of
    Möller–Trumbore is computed once for the four (`_mt_lanes`)."""
    sig = types.int64(data, g, ox, oy, oz, dxs, dys, dzs, tmin, tmaxs)

    def codegen(context, builder, sig, args):
        rows = _packet_rows(context, builder, sig.args[0], args[0], args[1], sig.args[1])
        rays = [tuple(builder.extract_value(args[k], r) for k in (5, 6, 7, 9))
                for r in range(4)]
        i64 = ir.IntType(64)
        mask = ir.Constant(i64, 0)
        for r, (ok, _, _, _) in enumerate(_mt_lanes(builder, rows, args[2:5], rays,
                                                    args[8])):
            any_lane = builder.icmp_unsigned("!=", builder.bitcast(ok, ir.IntType(LANES)),
                                             ir.Constant(ir.IntType(LANES), 0))
            mask = builder.or_(mask, builder.shl(builder.zext(any_lane, i64),
                                                 ir.Constant(i64, r)))
        return mask

    return sig, codegen


@intrinsic
def _prefetch_child(typingctx, nb, data, ref, cnt):
    """Ask the cache for a pushed child: record `ref` of nb when cnt < 0, else packet `ref`
    of data (the record's 32·WIDTH bytes, as many of the packet's), so it is on its way
    from memory while nearer nodes are visited.  Branch-free, and a hint only: it never
    faults."""
    def codegen(context, builder, sig, args):
        intp = context.get_value_type(types.intp)

        def row_address(k):
            ary = context.make_array(sig.args[k])(context, builder, value=args[k])
            stride = cgutils.unpack_tuple(builder, ary.strides)[0]
            idx = context.cast(builder, args[2], sig.args[2], types.intp)
            return builder.add(builder.ptrtoint(ary.data, intp), builder.mul(idx, stride))

        is_record = builder.icmp_signed("<", args[3], ir.Constant(args[3].type, 0))
        addr = builder.select(is_record, row_address(0), row_address(1))
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [ir.PointerType(), i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        for offset in range(0, 32 * WIDTH, 64):  # a record's lines; a packet's first
            ptr = builder.inttoptr(builder.add(addr, ir.Constant(intp, offset)),
                                   ir.PointerType())
            builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3),
                              ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.none(nb, data, ref, cnt), codegen


@njit(cache=True, inline="always")
def _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, shadow, counters):
    """Closest (or, with shadow, any) hit in [tmin, tmax]; returns (t, prim, b1, b2).

    `cur` is the node being visited: a record (cnt −1) or a leaf's first packet (cnt
    its packet count).  At a record all four child boxes are slab-tested; the hit ones are
    pushed in the record's front-to-back order for the ray's octant, so the nearest is
    popped first, and a pending node whose entry distance is beyond the closest hit so
    far is dropped when popped.  counters is None (that
    compiled variant has no counting code) or an int64 array to which (nodes visited,
    primitive tests) are added."""
    nb, links, orders = acc.node_box, acc.node_link, acc.node_order
    data, index, n_tri = acc.prim_data, acc.prim_index, acc.n_tri
    ix, iy, iz = _inverse(dx), _inverse(dy), _inverse(dz)
    octant = (ix < 0) | (iy < 0) << 1 | (iz < 0) << 2
    # columns of the near planes (lo for a positive direction, hi for a negative one)
    nx = 3 if ix < 0 else 0
    ny = 4 if iy < 0 else 1
    nz = 5 if iz < 0 else 2
    best_t, best_prim, best_b1, best_b2 = tmax, -1, 0.0, 0.0
    stack_ref = carray(stack_array(np.int32, STACK), STACK)
    stack_cnt = carray(stack_array(np.int32, STACK), STACK)
    stack_t = carray(stack_array(np.float64, STACK), STACK)
    sp, cur, cnt = 0, 0, -1
    while True:
        if counters is not None:
            counters[0] += 1
        if cnt >= 0:
            if counters is not None:
                for g in range(cur, cur + cnt):
                    for j in range(LANES):
                        counters[1] += index[g, j] >= 0
            for g in range(cur, cur + cnt):
                if index[g, 0] < n_tri:
                    mask, ts, b1s, b2s = _tri4(data, g, ox, oy, oz, dx, dy, dz, tmin, best_t)
                    if mask == 0:
                        continue
                    # the lanes in order, as the scalar test would take them one by one
                    # with tmax = best_t: the nearest hit, equal t to the smaller id
                    for j in range(LANES):
                        pid, t = index[g, j], ts[j]
                        if mask >> j & 1 and (t < best_t or t == best_t and (
                                best_prim < 0 or pid < best_prim)):
                            best_t, best_prim, best_b1, best_b2 = t, pid, b1s[j], b2s[j]
                else:
                    for j in range(LANES):
                        pid = index[g, j]
                        if pid < 0:
                            break
                        h, t = ray_sphere_at(data[g, 0, j], data[g, 1, j], data[g, 2, j],
                                             data[g, 3, j], ox, oy, oz, dx, dy, dz, tmin,
                                             best_t)
                        if h and (t < best_t or best_prim < 0 or pid < best_prim):
                            best_t, best_prim, best_b1, best_b2 = t, pid, 0.0, 0.0
                if shadow and best_prim >= 0:
                    return best_t, best_prim, best_b1, best_b2
        else:
            hits, dists = _slab(nb, cur, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, best_t)
            if hits != 0 and hits & (hits - 1) == 0:
                # one child entered (the commonest case): go straight to it, no push
                j = _lowest_bit(hits)
                cur, cnt = links[cur, 6, j], links[cur, 7, j]
                continue
            if hits != 0:
                # the hit children in the record's order for this octant, farthest first,
                # so the nearest ends on top.  Written out here, not in a helper taking
                # the arrays: passing arrays into an inlined function can leave
                # reference-count updates here.
                perm = orders[cur, octant]
                for p in range(WIDTH - 1, -1, -1):
                    j = perm >> RANK_BITS * p & (WIDTH - 1)
                    if hits >> j & 1:
                        ref, cnt_j = links[cur, 6, j], links[cur, 7, j]
                        stack_ref[sp], stack_cnt[sp], stack_t[sp] = ref, cnt_j, dists[j]
                        _prefetch_child(nb, data, ref, cnt_j)
                        sp += 1
                sp -= 1  # the nearest hit child, on top, needs no distance check
                cur, cnt = stack_ref[sp], stack_cnt[sp]
                continue
        # pop the nearest pending node that can still hold a hit no farther than best_t
        while sp > 0:
            sp -= 1
            if stack_t[sp] <= best_t:
                cur, cnt = stack_ref[sp], stack_cnt[sp]
                break
        else:
            break
    if best_prim < 0:
        return math.inf, -1, 0.0, 0.0
    return best_t, best_prim, best_b1, best_b2


_CHILDREN = (1 << WIDTH) - 1  # a record's child mask with every child set
_RAY_BITS = 1 | 1 << WIDTH | 1 << 2 * WIDTH | 1 << 3 * WIDTH  # bit 0 of each ray's mask


@njit(cache=True, inline="always")
def _ray_mask(hits, j):
    """Bit r set when bit j of ray r's child mask is set (hits = ray r's mask at bits
    WIDTH·r…, as `_slab_shadow` returns them): the rays that enter child j."""
    x = hits >> j & _RAY_BITS
    return (x | x >> (WIDTH - 1) | x >> 2 * (WIDTH - 1) | x >> 3 * (WIDTH - 1)) & 0xF


@njit(cache=True, inline="always")
def _ray_fields(rays):
    """Every child bit of each ray r (a bit of `rays`): the mask that keeps the child
    masks of those rays in `_slab_shadow`'s result."""
    return ((rays & 1) | (rays & 2) << (WIDTH - 1) | (rays & 4) << 2 * (WIDTH - 1)
            | (rays & 8) << 3 * (WIDTH - 1)) * _CHILDREN


@njit(cache=True, inline="always")
def any_hit4(acc, ox, oy, oz, dxs, dys, dzs, tmin, tmaxs, live):
    """Shadow rays from one origin in up to four directions (dxs[r], dys[r], dzs[r]) with
    their own tmax: bit r of the result is set when ray r (a bit of `live`) hits
    anything in [tmin, tmaxs[r]] — `any_hit` of each, exactly.

    The rays go down the tree together: a record's children are entered by the rays
    whose slab test they pass (each child carries that mask on the stack; a record only
    one child of which is entered goes straight to it), and a leaf's triangle packets
    are tested against its live rays.  Testing a ray against a primitive its own
    traversal would have culled never changes whether it is occluded, and no primitive
    it hits is culled, so the answer is the single-ray one.  What one shadow ray costs,
    mostly latency (divisions, the slab test, the stack), is spread over the four, and
    what depends only on the shared origin (a box plane minus the origin; o − v0 and its
    cross product with e1 in Möller–Trumbore) is computed once for the four."""
    nb, links = acc.node_box, acc.node_link
    data, index, n_tri = acc.prim_data, acc.prim_index, acc.n_tri
    ixs = (_inverse(dxs[0]), _inverse(dxs[1]), _inverse(dxs[2]), _inverse(dxs[3]))
    iys = (_inverse(dys[0]), _inverse(dys[1]), _inverse(dys[2]), _inverse(dys[3]))
    izs = (_inverse(dzs[0]), _inverse(dzs[1]), _inverse(dzs[2]), _inverse(dzs[3]))
    stack_ref = carray(stack_array(np.int32, STACK), STACK)
    stack_cnt = carray(stack_array(np.int32, STACK), STACK)
    stack_rays = carray(stack_array(np.int32, STACK), STACK)
    hit = 0
    sp, cur, cnt, rays = 0, 0, -1, live
    while True:
        rays &= ~hit
        if rays != 0 and cnt >= 0:
            for g in range(cur, cur + cnt):
                if index[g, 0] < n_tri:
                    hit |= _tri4_shadow(data, g, ox, oy, oz, dxs, dys, dzs, tmin,
                                        tmaxs) & rays
                else:
                    for j in range(LANES):
                        if index[g, j] < 0:
                            break
                        for r in range(4):
                            if rays >> r & 1 and ray_sphere_at(
                                    data[g, 0, j], data[g, 1, j], data[g, 2, j],
                                    data[g, 3, j], ox, oy, oz, dxs[r], dys[r], dzs[r],
                                    tmin, tmaxs[r])[0]:
                                hit |= 1 << r
                rays &= ~hit
                if rays == 0:
                    break
            if live & ~hit == 0:
                return hit
        elif rays != 0:
            hits = _slab_shadow(nb, cur, ox, oy, oz, ixs, iys, izs, tmin, tmaxs) \
                & _ray_fields(rays)
            entered = (hits | hits >> WIDTH | hits >> 2 * WIDTH | hits >> 3 * WIDTH) \
                & _CHILDREN
            if entered != 0 and entered & (entered - 1) == 0:
                j = _lowest_bit(entered)
                cur, cnt, rays = links[cur, 6, j], links[cur, 7, j], _ray_mask(hits, j)
                continue
            for j in range(WIDTH):
                if entered >> j & 1:
                    stack_ref[sp], stack_cnt[sp] = links[cur, 6, j], links[cur, 7, j]
                    stack_rays[sp] = _ray_mask(hits, j)
                    sp += 1
        if sp == 0:
            return hit
        sp -= 1
        cur, cnt, rays = stack_ref[sp], stack_cnt[sp], stack_rays[sp]


@njit(cache=True, inline="always")
def closest_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Closest hit in [tmin, tmax]: (t, prim, b1, b2); a miss is (inf, −1, 0, 0)."""
    return _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, False, None)


@njit(cache=True, inline="always")
def any_hit(acc, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Whether anything is hit in [tmin, tmax] (shadow rays: stops at the first hit)."""
    return _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, True, None)[1] >= 0


@njit(cache=True, inline="always")
def closest_hit_counted(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, counters):
    """`closest_hit` that also adds (nodes visited, primitive tests) into counters."""
    return _traverse(acc, ox, oy, oz, dx, dy, dz, tmin, tmax, False, counters)


@njit(cache=True)
def prim_material(acc, prim):
    return acc.material[prim]


@njit(cache=True)
def hit_normal(acc, prim, b1, b2, px, py, pz):
    """Unit shading normal at a hit: the barycentric blend of the triangle's corner
    normals, or the sphere's outward (p − c)/r."""
    if prim < acc.n_tri:
        n = acc.tri_normals
        b0 = 1.0 - b1 - b2
        nx = b0 * n[prim, 0] + b1 * n[prim, 3] + b2 * n[prim, 6]
        ny = b0 * n[prim, 1] + b1 * n[prim, 4] + b2 * n[prim, 7]
        nz = b0 * n[prim, 2] + b1 * n[prim, 5] + b2 * n[prim, 8]
    else:
        k = acc.prim_slot[prim]
        g, j = k // LANES, k % LANES
        d = acc.prim_data
        nx, ny, nz = px - d[g, 0, j], py - d[g, 1, j], pz - d[g, 2, j]
    ln = math.sqrt(nx * nx + ny * ny + nz * nz)
    if ln == 0.0:
        return 0.0, 0.0, 0.0
    inv = 1.0 / ln
    return nx * inv, ny * inv, nz * inv


@njit(cache=True)
def geometric_normal(acc, prim, px, py, pz):
    """Unit geometric normal: e1 × e2 of the triangle (its winding decides the side), or
    the sphere's outward normal."""
    k = acc.prim_slot[prim]
    g, j = k // LANES, k % LANES
    d = acc.prim_data
    if prim < acc.n_tri:
        nx = d[g, 4, j] * d[g, 8, j] - d[g, 5, j] * d[g, 7, j]
        ny = d[g, 5, j] * d[g, 6, j] - d[g, 3, j] * d[g, 8, j]
        nz = d[g, 3, j] * d[g, 7, j] - d[g, 4, j] * d[g, 6, j]
    else:
        nx, ny, nz = px - d[g, 0, j], py - d[g, 1, j], pz - d[g, 2, j]
    ln = math.sqrt(nx * nx + ny * ny + nz * nz)
    if ln == 0.0:
        return 0.0, 0.0, 0.0
    inv = 1.0 / ln
    return nx * inv, ny * inv, nz * inv


# ------------------------------------------------------------------- batch functions


@njit(cache=True, parallel=True)
def trace_rays(acc, origins, dirs, tmin, tmax):
    """Closest hits of N rays in parallel: (t (N,), prim (N,))."""
    n = origins.shape[0]
    t_out = np.empty(n)
    p_out = np.empty(n, np.int32)
    for i in prange(n):
        t, p, _, _ = closest_hit(acc, origins[i, 0], origins[i, 1], origins[i, 2],
                                 dirs[i, 0], dirs[i, 1], dirs[i, 2], tmin, tmax)
        t_out[i], p_out[i] = t, p
    return t_out, p_out


@njit(cache=True, parallel=True)
def occluded(acc, origins, dirs, tmin, tmax):
    """`any_hit` for N rays in parallel: bool (N,)."""
    n = origins.shape[0]
    out = np.empty(n, np.bool_)
    for i in prange(n):
        out[i] = any_hit(acc, origins[i, 0], origins[i, 1], origins[i, 2],
                         dirs[i, 0], dirs[i, 1], dirs[i, 2], tmin, tmax)
    return out


@njit(cache=True, parallel=True)
def trace_rays_counted(acc, origins, dirs, tmin, tmax):
    """`trace_rays` plus per-ray (nodes visited, primitive tests): int64 (N,2)."""
    n = origins.shape[0]
    t_out = np.empty(n)
    p_out = np.empty(n, np.int32)
    counts = np.zeros((n, 2), np.int64)
    for i in prange(n):
        t, p, _, _ = closest_hit_counted(acc, origins[i, 0], origins[i, 1], origins[i, 2],
                                         dirs[i, 0], dirs[i, 1], dirs[i, 2], tmin, tmax,
                                         counts[i])
        t_out[i], p_out[i] = t, p
    return t_out, p_out, counts
