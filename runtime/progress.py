"""Progress bars that behave both on a terminal and in a log file.

On a terminal: an ordinary tqdm bar redrawn in place.  Anywhere else (a log
file, CI, a pipe): one plain line at most every ``LOG_INTERVAL_S`` seconds and
one at the end, with no carriage returns or cursor movements, so a log reads
top to bottom.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, TextIO

#: Seconds between two progress lines in a log file.
LOG_INTERVAL_S = 15.0


class _Lines:
    """A text stream that turns tqdm's in-place redraws into whole lines."""

    def __init__(self, stream: TextIO):
        self._stream = stream

    def write(self, text: str) -> int:
        for part in text.replace("\r", "\n").split("\n"):
            part = part.strip()
            if part:
                self._stream.write(part + "\n")
        return len(text)

    def flush(self) -> None:
        self._stream.flush()


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "", unit: str = "it",
             leave: bool = True) -> Any:
    """A tqdm bar over ``iterable`` (or a manual one with ``total``), shaped for where stderr goes."""
    from tqdm import tqdm

    if sys.stderr.isatty():
        return tqdm(iterable, total=total, desc=desc, unit=unit, leave=leave)
    return tqdm(iterable, total=total, desc=desc, unit=unit, leave=True, file=_Lines(sys.stderr),
                mininterval=LOG_INTERVAL_S, maxinterval=LOG_INTERVAL_S, ascii=True, ncols=100, dynamic_ncols=False)
