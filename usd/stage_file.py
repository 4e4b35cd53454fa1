"""Opening a user's USD file with an error that says what is wrong with it.

`Usd.Stage.Open` raises `Tf.ErrorException` carrying every error USD posted, each wrapped in the C++ function,
source line and file that posted it; the one a user needs (the text parser's "file:line:column: what") comes
first and the generic "Failed to open layer" last. `open_stage` keeps only the user's part.
"""

from __future__ import annotations

import os
import re

# one posted error: Error in '<function>' at line <n> in file <source> : '<message>'
_POSTED = re.compile(r"Error in '[^']*' at line \d+ in file [^:]* : '(.*?)'\s*(?=\n\s*Error in |\Z)", re.S)


def usd_error_reason(exc: BaseException, path: str) -> str:
    """The user-facing reason in a pxr exception: the first posted message that is not the generic "Failed to
    open layer", with a leading "<path>:<line>:<column>: " turned into "line L, column C: "."""
    messages = [m.strip() for m in _POSTED.findall(str(exc))] or [str(exc).strip()]
    specific = [m for m in messages if not m.startswith("Failed to open layer")]
    reason = (specific or messages)[0]
    loc = re.match(r"(?P<file>.*?):(?P<line>\d+):(?P<col>\d+):\s*(?P<what>.*)", reason, re.S)
    if loc and os.path.basename(loc["file"]) == os.path.basename(path):
        reason = f"line {loc['line']}, column {loc['col']}: {loc['what']}"
    reason = re.sub(r"pxrInternal_v\d+_\d+_\d+__pxrReserved__::", "", reason)  # USD's versioned C++ namespace
    return " ".join(reason.split())


def open_stage(path: str | os.PathLike, error: type[Exception] = ValueError):
    """`Usd.Stage.Open(path)`, or `error("<path>: ...")` naming the file and what is wrong with it.

    Raises:
        error: the file is missing, or USD cannot open it (a syntax error, not a USD file, ...).
    """
    from pxr import Usd

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise error(f"{path}: no such file")
    try:
        stage = Usd.Stage.Open(path)
    except Exception as e:  # noqa: BLE001 - pxr raises Tf.ErrorException
        raise error(f"{path}: cannot open USD stage ({usd_error_reason(e, path)})") from None
    if stage is None:
        raise error(f"{path}: cannot open USD stage")
    return stage
