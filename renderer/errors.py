"""The one error type for user errors (bad scene, bad image, bad flag).

Every CLI catches `UserError` and prints `str(err)` as one line on stderr with exit code 2;
anything else is a bug and keeps its traceback.  The message names the file, the element
or pixel, what is wrong and, where it helps, what to do.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input, reported as one line and exit code 2."""

    def __init__(self, what: str, *, path: str | None = None, where: str | None = None):
        self.path = path
        self.where = where
        self.what = what
        parts = [_printable(p) for p in (path, where, what) if p]
        super().__init__(": ".join(parts))


def _printable(text: str) -> str:
    """The text with control characters escaped, so a message stays on one line even when
    a file name holds a newline."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
