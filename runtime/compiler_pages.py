"""Give the JIT compiler's code pages back to the kernel once the tracker's kernels are loaded.

The tracker's compiled kernels (numba, ``cache=True``) are loaded when a ``Tracker`` is made
(its warm-up).  Loading them runs LLVM, whose shared library (``libllvmlite.so``, about 150 MB
of code) then stays mapped: the pages that loading touched, 70-90 MB, count in the process's
resident memory for as long as it runs, although tracking never runs a line of LLVM again.
Python cannot unload a shared library, so ``release_compiler_pages`` tells the kernel that the
process no longer needs those pages (``madvise(MADV_DONTNEED)`` on the library's read-only,
file-backed mappings).  Nothing is lost: they are the file's own bytes, and should anything
compile later (a kernel first used later, a new argument type), the kernel maps them in again
from the file, at the cost of a few page faults.

Only mappings that hold no private copy of a page (smaps ``Anonymous: 0``: never written, so
identical to the file) and are not writable are released, so relocated or written data is never
touched.  Linux only; elsewhere, or if /proc is unreadable, it releases nothing.
"""

from __future__ import annotations

import ctypes
import re
import sys
from pathlib import Path

#: Linux's madvise advice: drop this process's mappings of the pages (file pages are re-read on access)
MADV_DONTNEED = 4

#: The shared library whose pages are released: llvmlite's build of LLVM (numba's compiler)
COMPILER_LIBRARY = "libllvmlite"

_HEADER = re.compile(r"^([0-9a-f]+)-([0-9a-f]+) (\S+) \S+ \S+ \S+\s*(.*)$")


def releasable_mappings(smaps: str, library: str = COMPILER_LIBRARY) -> list[tuple[int, int]]:
    """(start, end) of the mappings in ``smaps`` (the text of /proc/PID/smaps) of a file whose name
    starts with ``library``, that are not writable and hold no private (anonymous) page."""
    found: list[list] = []
    current: list | None = None
    for line in smaps.splitlines():
        m = _HEADER.match(line)
        if m:
            start, end, perms, path = m.groups()
            current = None
            if path and Path(path).name.startswith(library) and "w" not in perms:
                current = [int(start, 16), int(end, 16), 0]
                found.append(current)
        elif current is not None and line.startswith("Anonymous:"):
            current[2] = int(line.split()[1])
    return [(start, end) for start, end, anonymous_kb in found if anonymous_kb == 0]


def release_compiler_pages() -> int:
    """Release this process's resident pages of the compiler's library (see the module's
    docstring); returns the bytes of mappings released (0 where this is not Linux or not possible)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        smaps = Path("/proc/self/smaps").read_text()
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return 0
    madvise = libc.madvise
    madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    madvise.restype = ctypes.c_int
    released = 0
    for start, end in releasable_mappings(smaps):
        if madvise(start, end - start, MADV_DONTNEED) == 0:
            released += end - start
    return released
