"""`python -m renderer SCENE.dae [CS184 flags]`: render a scene the way the course binary
does from its command line, and write the PNG with the binary's encoding.

    python -m renderer scene.dae -s 64 -l 4 -m 5 -r 480 360 -f out.png
    python -m renderer scene.dae -s 1024 -a 64 0.05 -f out.png     # also out_rate.png
    python -m renderer scene.dae --shading normals -f normals.png  # Part 1 debug view
    python -m renderer scene.dae -s 16 --exr out.exr               # HDR radiance

Flags: those of the binary (-s -l -m -t -r -f -H -a -o, see renderer.config) plus --seed,
--rr P (Russian-roulette termination probability), --exr PATH, --shading
radiance|normals, --mistake NAME (a known homework mistake, renderer.mistakes; `--mistake
help` lists them).  Without -f and --exr the PNG goes to ./SCENE.png.  One summary line at
the end: time, rays, M rays/s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from renderer import fsutil, mistakes
from renderer.cli import run_cli
from renderer.config import add_flags, from_namespace
from renderer.errors import UserError, printable


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse would print its usage and exit(2)
        raise UserError(message, where="command line")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m renderer", description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="CS184 COLLADA scene (.dae)")
    add_flags(p)
    p.add_argument("-f", dest="output", help="PNG to write (CS184 encoding)")
    p.add_argument("--exr", help="also write the HDR radiance as OpenEXR")
    p.add_argument("--shading", choices=("radiance", "normals"), default="radiance",
                   help="normals: the Part 1 debug image n·0.5 + 0.5")
    return p


def rate_path(png: Path) -> Path:
    """NAME_rate.png next to NAME.png, as the binary names it."""
    return png.with_name(png.stem + "_rate.png")


def outputs(args: argparse.Namespace, adaptive: bool) -> dict[str, str]:
    """{flag: path} of every file the run writes: -f (./SCENE.png without -f and --exr),
    its NAME_rate.png with adaptive sampling, --exr."""
    out = {}
    if args.output is not None or args.exr is None:
        out["-f"] = args.output if args.output is not None else Path(args.scene).stem + ".png"
        if adaptive and args.shading == "radiance" and out["-f"]:
            out["the rate image"] = str(rate_path(Path(out["-f"])))
    if args.exr is not None:
        out["--exr"] = args.exr
    return out


def main(argv: list[str]) -> int:
    if "--mistake=help" in argv or any(a == "--mistake" and b == "help"
                                       for a, b in zip(argv, argv[1:], strict=False)):
        print(mistakes.describe())  # before parsing: the listing needs no scene
        return 0
    args = parser().parse_args(argv)
    config = from_namespace(args)
    from renderer import collada, imageio
    from renderer.render import render

    fsutil.regular_file(args.scene, "scene file")  # the input first, then the outputs
    files = outputs(args, config.adaptive)
    fsutil.distinct_outputs(files, {"the scene": args.scene})
    scene = collada.load(args.scene)
    png = Path(files["-f"]) if "-f" in files else None
    result = render(scene, config, shading=args.shading, progress=True)
    written = []
    if png is not None:
        imageio.write_png(png, result.mean)
        written.append(str(png))
        if "the rate image" in files:
            imageio.write_rate_png(files["the rate image"], result.count, config.spp)
            written.append(files["the rate image"])
    if args.exr is not None:
        imageio.write_exr(args.exr, result.radiance)
        written.append(args.exr)
    print(summary(args.scene, config, result.stats, written))
    return 0


def summary(scene: str, config, stats: dict, written: list[str]) -> str:
    rays = stats["camera_rays"] + stats["shadow_rays"] + stats["bounce_rays"]
    line = (f"{printable(Path(scene).name)} {config}: {stats['seconds']:.2f} s, "
            f"{rays / 1e6:.2f} M rays (camera {stats['camera_rays'] / 1e6:.2f}, "
            f"shadow {stats['shadow_rays'] / 1e6:.2f}, bounce {stats['bounce_rays'] / 1e6:.2f}), "
            f"{stats['mrays_per_s']:.2f} M rays/s")
    if stats["nan_count"]:
        line += f", {stats['nan_count']} non-finite samples dropped"
    return line + (f"; wrote {', '.join(map(printable, written))}" if written else "")


if __name__ == "__main__":
    sys.exit(run_cli(main))
