"""The BVH bench's big-mesh figures: build times, and the peak RSS it prints."""

import sys

import pytest

from harness.bench.bvh import bench_big_build, format_report, image_passes


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")
def test_big_build_prints_peak_rss():
    b = bench_big_build(2000, 1000)
    assert b["triangles"] >= 1000 and b["sah_build_s"] > 0 and b["random_mrays"] > 0
    assert b["peak_rss_mib"] >= b["held_mib"] > 0
    text = format_report({"threads": 1, "repeat": 1, "scenes": [], "big_build": b})
    assert f"peak RSS of the SAH build and the trace: {b['peak_rss_mib']:.0f} MiB" in text


def test_primary_image_is_traced_as_often_as_there_are_random_rays():
    assert image_passes(172_800, 2_000_000) == 12  # 2,073,600 primary rays
    assert image_passes(172_800, 1000) == 1
    assert image_passes(100, 100) == 1 and image_passes(100, 101) == 2
