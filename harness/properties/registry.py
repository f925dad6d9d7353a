"""The intersection properties, each written once: what it asserts, its oracle, the cases
it draws, its check, and whether it is an open finding.

The tests (tests/test_properties.py) run every entry under the active hypothesis profile;
the runner (harness.properties.runner) runs them under an example budget and a seed and
records each outcome for the report.  An open finding is a property known to fail on the
current renderer (the tests mark it a strict xfail, so a fix is noticed): it is reported
with its counterexample, not hidden, and does not count as a failure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

from hypothesis import strategies as st

from harness.properties.cases import (
    MIXED_PACKET,
    MT_EDGE_LEAK,
    SEGMENT_BOX_SOUP,
    SUBNORMAL_SLIVER,
    TIE_AT_BOX_CORNER_SOUP,
    ZERO_NUMERATOR_CASES,
    edge_cases,
    packet_cases,
    soups,
    sphere_cases,
    triangle_cases,
)
from harness.properties.checks import (
    bvh_closest,
    check_barycentrics,
    check_bvh,
    check_packet,
    check_sphere,
    check_sphere_mitsuba,
    check_triangle,
    check_triangle_mitsuba,
    check_watertight,
    moller_trumbore_hit,
    watertight_hit,
)
from renderer.intersect import ray_sphere, ray_triangle

EXACT = "the same geometry in exact rational arithmetic (harness.properties.exact)"
UNION = "whether the ray crosses the two triangles' closed union, in exact arithmetic"
WATERTIGHT = ("a ray aimed at the edge two triangles share (wound alike, not folded over "
              "it as the ray sees them) that crosses their union is reported by at least "
              "one of them: nothing leaks between neighbours")
MITSUBA = "Mitsuba 3's ray_intersect on the same primitive (float32, Embree in LLVM variants)"


@dataclass(frozen=True)
class Property:
    """name: a short id; share: this property's examples per unit of budget (its cost
    relative to the others, as the tests' profiles scale it); examples: recorded cases
    replayed first on every run; finding: why it is expected to fail (an open finding)."""

    name: str
    title: str
    asserts: str
    oracle: str
    strategy: Callable[[], st.SearchStrategy]
    check: Callable[[object], None]
    share: float = 1.0
    examples: tuple = field(default=(), repr=False)
    finding: str | None = None


PROPERTIES = (
    Property("triangle_exact", "ray–triangle against exact arithmetic",
             "Möller–Trumbore (renderer.intersect.ray_triangle) hits exactly where the exact "
             "line–plane crossing lies inside the triangle and within [tmin, tmax], with t "
             "within its rounding bound, except inside a band of C·ε·κ·L around the edges "
             "(κ the condition number): slivers, grazing rays, far origins, edges and "
             "vertices, parallel rays and degenerate triangles included",
             EXACT, triangle_cases, partial(check_triangle, ray_triangle), share=4,
             examples=(SUBNORMAL_SLIVER,)),
    Property("barycentric_consistency", "barycentric consistency",
             "a hit's barycentric weights (b1, b2), which shading interpolates normals with, "
             "locate the point o + t·d it returned, within the same band",
             EXACT, triangle_cases, partial(check_barycentrics, ray_triangle), share=2,
             examples=(SUBNORMAL_SLIVER,)),
    Property("triangle_zero_numerators", "ray–triangle where every numerator rounds to 0",
             "no hit is reported away from the triangle when Möller–Trumbore's numerators "
             "round to exactly 0 and its determinant to a tiny nonzero value",
             EXACT, lambda: st.sampled_from(ZERO_NUMERATOR_CASES),
             partial(check_triangle, ray_triangle), share=0,
             examples=tuple(ZERO_NUMERATOR_CASES),
             finding="issue 8: Möller–Trumbore reports a hit at t = −0, away from the "
                     "triangle (a degenerate triangle, a ray along an edge's line)"),
    Property("packet_is_scalar", "four-lane leaf packet against the scalar test",
             "renderer.accel's four-lane Möller–Trumbore returns, lane for lane, what "
             "ray_triangle returns: the same hits, t, b1 and b2 equal to the last bit "
             "(−0 included); unused lanes never hit",
             "renderer.intersect.ray_triangle on each triangle alone", packet_cases,
             check_packet, share=2, examples=(MIXED_PACKET,)),
    Property("sphere_exact", "ray–sphere against exact arithmetic",
             "the stable quadratic (renderer.intersect.ray_sphere) hits where the exact "
             "roots lie in [tmin, tmax], t within its bound, outside the tangency band "
             "C·ε·Λ·r; rays from inside, from the surface and from 10⁶ radii away, at the "
             "silhouette and past it", EXACT, sphere_cases,
             partial(check_sphere, ray_sphere), share=4),
    Property("triangle_mitsuba", "ray–triangle against Mitsuba",
             "hit/miss and t agree with Mitsuba's intersector except within C·2⁻²⁴·κ·L of an "
             "edge, of t = 0 or of tmax (float32 cases)", MITSUBA,
             partial(triangle_cases, mitsuba=True),
             partial(check_triangle_mitsuba, ray_triangle), share=1),
    Property("sphere_mitsuba", "ray–sphere against Mitsuba",
             "hit/miss and t agree with Mitsuba's sphere shape except where float32 cannot "
             "decide (its tangency and t bands)", MITSUBA,
             partial(sphere_cases, mitsuba=True), partial(check_sphere_mitsuba, ray_sphere),
             share=1),
    Property("watertight_shared_edges", "watertightness of the watertight test",
             WATERTIGHT + " (renderer.watertight, Woop–Benthin–Wald in float64)", UNION,
             edge_cases, partial(check_watertight, watertight_hit), share=2),
    Property("moller_trumbore_shared_edges", "watertightness of Möller–Trumbore",
             WATERTIGHT + " (renderer.intersect.ray_triangle, the renderer's test)", UNION,
             edge_cases, partial(check_watertight, moller_trumbore_hit), share=2,
             examples=(MT_EDGE_LEAK,),
             finding="by design: the renderer keeps Möller–Trumbore, the homework's "
                     "algorithm, which decides each triangle alone, so rounding can reject "
                     "a ray at a shared edge on both sides (the Stability section measures "
                     "how often on closed meshes)"),
    Property("bvh_brute_force", "BVH against brute force",
             "for both split rules (SAH, the homework's), the BVH's closest hit is brute "
             "force's primitive and t, or one as near within brute force's own rounding "
             "bound, and its any-hit (shadow) answer agrees; soups of duplicates, zero-area, "
             "thin and axis-aligned triangles, spheres, shared centroids, ties",
             "every primitive tested in id order (brute force)", soups,
             partial(check_bvh, bvh_closest), share=2, examples=(SEGMENT_BOX_SOUP,)),
    Property("bvh_bit_identical", "BVH bit-identical to brute force",
             "renderer.accel's stronger promise: bit-identical t and ties to the smaller id",
             "every primitive tested in id order (brute force)", soups,
             partial(check_bvh, bvh_closest, exact=True), share=2,
             examples=(TIE_AT_BOX_CORNER_SOUP,),
             finding="issue 8: where a primitive is hit at a corner or edge of its box, the "
                     "box entry can round past the primitive's t (93 ulps on the recorded "
                     "soup, beyond renderer.accel's 64-ulp pad), so a tie goes to a larger id"),
)
