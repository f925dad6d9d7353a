"""The BVH bench's big-mesh figures: build times, and the peak RSS it prints."""

import sys

import pytest

from harness.bench.bvh import bench_big_build, format_report


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")
def test_big_build_prints_peak_rss():
    b = bench_big_build(2000, 1000)
    assert b["triangles"] >= 1000 and b["sah_build_s"] > 0 and b["random_mrays"] > 0
    assert b["peak_rss_mib"] >= b["held_mib"] > 0
    text = format_report({"threads": 1, "repeat": 1, "scenes": [], "big_build": b})
    assert f"peak RSS of the SAH build and the trace: {b['peak_rss_mib']:.0f} MiB" in text
