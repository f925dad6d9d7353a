"""`python -m harness.compare SCENE --config "-s 64 -l 4 -m 5 -r 120 90"`.

Renders the scene with our renderer, fetches the Mitsuba reference from the cache (or
renders it), and prints the verdict of Welch's block test, the metrics and where any
disagreement is.  A rejection is re-tested at 16× the samples on both sides under fresh
seeds before it counts (harness.pipeline.judge).  Exit 0 when consistent, 1 when biased,
3 when a rejection could not be confirmed within the sample budget, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from harness import caches, jsonio
from harness.compare import MAPS
from harness.mitsuba.reference import CHUNK_LANES
from harness.pipeline import SceneRun, judge, render_ours
from harness.plan import REFERENCE_FACTOR, reference_spp, welch_block
from renderer import fsutil, limits
from renderer.cli import ArgumentParser, run_cli
from renderer.config import Config
from renderer.errors import UserError, printable
from renderer.fsutil import write_text
from renderer.result import RenderResult
from renderer.semantics import COURSE


def main(argv: list[str]) -> int:
    ap = ArgumentParser(prog="python -m harness.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", type=Path, help="CS184 .dae scene")
    ap.add_argument("--config", default="-s 64 -l 4 -m 5 -r 120 90",
                    help="CS184 flags of the render to check (default: %(default)s)")
    ap.add_argument("--ref-spp", type=limits.flag("--ref-spp"),
                    help=f"reference samples per pixel (default: {REFERENCE_FACTOR} × the "
                         f"config's -s)")
    ap.add_argument("--block", type=limits.flag("--block"),
                    help="Welch block size in pixels (default: a quarter of the image width, "
                         "as the gates use: smaller blocks can hold too few of a rare path's "
                         "samples for the test, see harness.plan.Preset)")
    ap.add_argument("--alpha", type=limits.flag("--alpha"), default=0.01,
                    help="family-wise false-alarm rate")
    ap.add_argument("--cache", type=Path, default=caches.REFERENCE,
                    help="reference cache folder (default: %(default)s)")
    ap.add_argument("--refresh", action="store_true", help="re-render the reference")
    ap.add_argument("--out", type=Path, help="write error maps and compare.json here")
    args = ap.parse_args(argv)
    fsutil.regular_file(args.scene, "scene file")
    config = Config.parse(args.config)
    if config.adaptive and config.semantics == COURSE:
        raise UserError("the course binary's adaptive sampling is biased by design (an "
                        "early-stopped pixel keeps n samples' sum over n − 1), and this test "
                        "needs unbiased sums: add -a N 0 for fixed samples, or grade the "
                        "image with python -m harness.grade", where="--config")
    ref_spp = reference_spp(config.spp, args.ref_spp)
    block = args.block or welch_block(config.width)
    limits.check_block(block, config.width, config.height)
    if args.out is not None:
        out = fsutil.output_folder(args.out, "--out")
        fsutil.distinct_outputs({f"--out's {name}": out / name for name in
                                 [*(f"{m}.png" for m in MAPS), "compare.json"]},
                                {"the scene": args.scene})
    limits.require(limits.compare_bytes(config.width, config.height, ref_spp, CHUNK_LANES),
                   f"comparing {config.width}×{config.height} renders at {ref_spp} reference "
                   "spp", where="command line")

    run = SceneRun.load(args.scene)
    print(f"{printable(run.name)}: {run.scene.n_triangles} triangles, "
          f"{run.scene.n_spheres} spheres, {len(run.scene.lights)} lights; config {config}")
    seconds: dict[int, float] = {}

    def ours(cfg: Config) -> RenderResult:
        t0 = time.perf_counter()
        result = render_ours(run, cfg)
        seconds[cfg.spp] = time.perf_counter() - t0
        return result

    _, ref, cmp = judge(run, config, ref_spp, ours, block=block, alpha=args.alpha,
                        cache_dir=args.cache, refresh=args.refresh)
    if ref.stats.get("cache") == "hit":
        print(f"reference: cache hit at {ref_spp} spp, nothing rendered in Mitsuba")
    else:
        print(f"reference: rendered in Mitsuba at {ref_spp} spp in "
              f"{ref.stats.get('seconds', 0.0):.2f} s (now cached)")
    print("ours: " + ", ".join(f"{t:.2f} s at {spp} spp" for spp, t in seconds.items()))
    print(cmp.summary())
    if args.out:
        cmp.final.write_maps(args.out)
        write_text(args.out / "compare.json", jsonio.dumps(
            {"scene": str(args.scene), "config": str(config), "ref_spp": ref_spp,
             **cmp.to_dict()}, indent=2))
        print(f"maps and compare.json in {printable(args.out)}")
    return {"consistent": 0, "biased": 1, "cannot tell": 3}[cmp.verdict]


if __name__ == "__main__":
    sys.exit(run_cli(main))
