"""The one render configuration, with the CS184 binary's command line as its text form.

`Config.parse("-s 64 -l 4 -m 5 -r 480 360")` reads the flags the CS184 binary takes (plus
ours: `--rr P` Russian-roulette termination probability, `--seed N`); `str(config)` writes
them back, so a config round-trips through the command line a student would type.

Flags (binary defaults in brackets): -s samples per pixel [1], -l samples per area light
[1], -m max ray depth [1], -t threads [1 in the binary; here all cores], -r W H [480 360
here], -H hemisphere sampling for direct light, -a BATCH TOL adaptive sampling, -o 0|1
accumulate bounces [1], and ours: --semantics physical|course (renderer.semantics),
--mistake NAME a known homework mistake switched on (renderer.mistakes).

Defaults follow the semantics.  The binary always runs adaptive sampling (batch 32,
tolerance 0.05, even without -a), and under `course` a command line means what the binary
makes of it: no -a is -a 32 0.05, and `-a N 0` (tolerance 0: no pixel stops early) asks for
fixed samples.  Under `physical` (the default) -s is a fixed sample count unless -a is
given.  In a Config object itself adaptive_batch = 0 always means fixed samples.
"""

from __future__ import annotations

import argparse
import shlex
from dataclasses import asdict, dataclass, replace

from renderer import limits
from renderer.cli import ArgumentParser
from renderer.errors import UserError, shown
from renderer.mistakes import CATALOGUE
from renderer.semantics import COURSE, COURSE_ADAPTIVE_DEFAULT, DESCRIPTIONS, PHYSICAL, SEMANTICS


@dataclass(frozen=True)
class Config:
    spp: int = 1
    light_samples: int = 1
    max_depth: int = 1
    accumulate: bool = True
    roulette: float = 0.0  # termination probability; 0 = no roulette
    hemisphere: bool = False
    adaptive_batch: int = 0  # 0 = adaptive sampling off
    adaptive_tol: float = 0.05
    width: int = 480
    height: int = 360
    seed: int = 0
    threads: int = 0  # 0 = all cores; never changes the image
    semantics: str = PHYSICAL  # which ground truth the estimator converges to
    mistake: str = ""  # a known homework mistake switched on (renderer.mistakes); "" = none

    @property
    def adaptive(self) -> bool:
        return self.adaptive_batch > 0

    def with_(self, **changes) -> Config:
        return replace(self, **changes)

    def args(self, *, with_threads: bool = False) -> list[str]:
        """The CS184-style flags for this config (only non-default extras)."""
        out = ["-s", str(self.spp), "-l", str(self.light_samples), "-m", str(self.max_depth)]
        if self.hemisphere:
            out.append("-H")
        if self.adaptive:
            out += ["-a", str(self.adaptive_batch), repr(self.adaptive_tol)]
        elif self.semantics == COURSE:  # the binary's default would be adaptive
            out += ["-a", str(COURSE_ADAPTIVE_DEFAULT[0]), "0.0"]
        if not self.accumulate:
            out += ["-o", "0"]
        if self.roulette:
            out += ["--rr", repr(self.roulette)]
        out += ["-r", str(self.width), str(self.height)]
        if self.seed:
            out += ["--seed", str(self.seed)]
        if self.semantics != PHYSICAL:
            out += ["--semantics", self.semantics]
        if self.mistake:
            out += ["--mistake", self.mistake]
        if with_threads and self.threads:
            out += ["-t", str(self.threads)]
        return out

    def __str__(self) -> str:
        return shlex.join(self.args())

    def key(self) -> dict:
        """Everything that changes the expected image or its noise (not threads)."""
        d = asdict(self)
        d.pop("threads")
        return d

    @classmethod
    def parse(cls, text: str | list[str], base: Config | None = None) -> Config:
        """Read CS184 flags; unknown flags or bad values raise UserError."""
        try:
            argv = shlex.split(text) if isinstance(text, str) else list(text)
        except ValueError as err:  # an unclosed quotation, a trailing backslash
            raise UserError(f"cannot split '{shown(text)}' into words ({err})",
                            where="config") from None
        parser = ArgumentParser(add_help=False)
        add_flags(parser)
        ns, rest = parser.parse_known_args(argv)
        if rest:
            raise UserError(f"unknown option(s) '{shown(' '.join(rest))}'", where="config")
        return from_namespace(ns, base)


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The CS184 binary's render flags; shared by Config.parse and the CLIs."""
    parser.add_argument("-s", dest="spp", type=limits.flag("-s"), help="camera rays per pixel")
    parser.add_argument("-l", dest="light_samples", type=limits.flag("-l"),
                        help="samples per area light")
    parser.add_argument("-m", dest="max_depth", type=limits.flag("-m"), help="maximum ray depth")
    parser.add_argument("-t", dest="threads", type=limits.flag("-t"), help="render threads")
    parser.add_argument("-r", dest="size", type=limits.flag("-r"), nargs=2,
                        metavar=("W", "H"), help="output width and height")
    parser.add_argument("-H", dest="hemisphere", action="store_true", default=None,
                        help="uniform hemisphere sampling for direct light")
    parser.add_argument("-a", dest="adaptive", nargs=2, metavar=("BATCH", "TOL"),
                        help="adaptive sampling: samples per batch, max tolerance")
    parser.add_argument("-o", dest="accumulate", type=int, choices=(0, 1),
                        help="1: accumulate all bounces, 0: only bounce m")
    parser.add_argument("--rr", dest="roulette", type=limits.flag("--rr"),
                        help="Russian-roulette termination probability (0 = off)")
    parser.add_argument("--seed", dest="seed", type=limits.flag("--seed"), help="random seed")
    parser.add_argument("--semantics", dest="semantics", choices=SEMANTICS,
                        help="; ".join(f"{k}: {v}" for k, v in DESCRIPTIONS.items())
                        + f" [default {PHYSICAL}]")
    parser.add_argument("--mistake", dest="mistake", metavar="NAME",
                        help="render with a known homework mistake (renderer.mistakes); "
                        "'--mistake help' lists them")


def from_namespace(ns: argparse.Namespace, base: Config | None = None) -> Config:
    """Turn parsed flags into a Config, starting from `base` (default Config())."""
    cfg = base or Config()
    changes = {}
    for name in ("spp", "light_samples", "max_depth", "threads", "roulette", "seed",
                 "semantics", "mistake"):
        v = getattr(ns, name, None)
        if v is not None:
            changes[name] = v
    if getattr(ns, "size", None):
        changes["width"], changes["height"] = ns.size
    if getattr(ns, "hemisphere", None):
        changes["hemisphere"] = True
    if getattr(ns, "accumulate", None) is not None:
        changes["accumulate"] = bool(ns.accumulate)
    if getattr(ns, "adaptive", None):
        try:
            batch, tol = int(ns.adaptive[0]), float(ns.adaptive[1])
        except ValueError:
            raise UserError(f"-a takes BATCH TOL (an integer and a number), got "
                            f"'{shown(' '.join(ns.adaptive))}'", where="command line") from None
        if batch <= 0 or not tol >= 0:
            raise UserError("-a BATCH TOL: BATCH must be > 0 and TOL >= 0",
                            where="command line")
        changes["adaptive_batch"], changes["adaptive_tol"] = batch, tol
        if tol == 0:  # no pixel stops early: fixed samples, as the binary renders them
            changes["adaptive_batch"], changes["adaptive_tol"] = 0, Config.adaptive_tol
    elif changes.get("semantics", cfg.semantics) == COURSE:
        changes["adaptive_batch"], changes["adaptive_tol"] = COURSE_ADAPTIVE_DEFAULT
    cfg = replace(cfg, **changes)
    if cfg.adaptive:  # -a's two words are read above; the other flags by their types
        limits.check("-a BATCH", cfg.adaptive_batch)
        limits.check("-a TOL", cfg.adaptive_tol)
    if cfg.roulette and cfg.semantics == COURSE:
        raise UserError("--rr is not the course binary's: under --semantics course Russian "
                        "roulette follows the staff solution's rule", where="command line")
    if cfg.mistake and cfg.mistake not in CATALOGUE:
        raise UserError(f"unknown mistake '{shown(cfg.mistake)}' (--mistake help lists them)",
                        where="--mistake")
    limits.check_size(cfg.width, cfg.height)
    return cfg
