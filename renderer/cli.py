"""What every command-line entry point shares: user errors become one line and exit 2."""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable, Sequence

from renderer.errors import UserError


def run_cli(main: Callable[[list[str]], int | None], argv: Sequence[str] | None = None) -> int:
    """Run `main(argv)`; a UserError prints `prog: error: <message>` on stderr and returns 2.

    `--debug` anywhere in argv keeps the traceback for user errors too.  KeyboardInterrupt
    returns 130 without a traceback (outputs are written atomically, nothing half-done).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    if debug:
        args.remove("--debug")
    prog = _prog_name()
    try:
        return int(main(args) or 0)
    except UserError as err:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def _prog_name() -> str:
    main_mod = sys.modules.get("__main__")
    spec = getattr(main_mod, "__spec__", None)
    name = getattr(spec, "name", None) or "renderer"
    return name.removesuffix(".__main__")
