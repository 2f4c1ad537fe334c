"""Giving LLVM's code pages back after the kernels are loaded (colorglove.runtime.compiler_pages)."""

import subprocess
import sys
import textwrap

import pytest

from colorglove.runtime.compiler_pages import releasable_mappings

SMAPS = """\
7f0000000000-7f0000100000 r--p 00000000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Size:               1024 kB
Rss:                 512 kB
Anonymous:             0 kB
7f0000100000-7f0004000000 r-xp 00100000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Size:              64512 kB
Anonymous:             0 kB
7f0004000000-7f0004200000 r--p 04000000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Size:               2048 kB
Anonymous:           128 kB
7f0004200000-7f0004300000 rw-p 04200000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Size:               1024 kB
Anonymous:             0 kB
7f0005000000-7f0005100000 r-xp 00000000 08:01 12 /usr/lib/libc.so.6
Size:               1024 kB
Anonymous:             0 kB
7f0006000000-7f0006100000 rw-p 00000000 00:00 0
Size:               1024 kB
Anonymous:          1024 kB
"""


def test_only_the_libraries_unwritten_read_only_mappings_are_released():
    # the relocated read-only part (private pages: Anonymous > 0), the writable data, another
    # library and anonymous memory stay
    assert releasable_mappings(SMAPS) == [(0x7F0000000000, 0x7F0000100000), (0x7F0000100000, 0x7F0004000000)]
    assert releasable_mappings(SMAPS, library="libc") == [(0x7F0005000000, 0x7F0005100000)]
    assert releasable_mappings("") == []


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="madvise on /proc/self/smaps: Linux only")
def test_compiling_after_the_release_still_works():
    """The released pages come back from the file when LLVM runs again: a function compiled
    after the release (and one compiled before) give the right answers."""
    script = textwrap.dedent("""
        import numba, numpy as np
        from colorglove.runtime.compiler_pages import release_compiler_pages

        def llvmlite_rss_kb():
            kb, lib = 0, False
            for line in open("/proc/self/smaps"):
                if "-" in line.split()[0] and ":" not in line.split()[0]:
                    lib = "libllvmlite" in line
                elif lib and line.startswith("Rss:"):
                    kb += int(line.split()[1])
            return kb

        before = numba.njit(lambda a: (a * a).sum())
        assert before(np.arange(4.0)) == 14.0
        resident = llvmlite_rss_kb()
        released = release_compiler_pages()
        assert released > 0, released
        after_release = llvmlite_rss_kb()
        assert after_release < resident / 2, (resident, after_release)
        later = numba.njit(lambda a, b: (a + b).max())
        assert later(np.arange(3.0), np.ones(3)) == 3.0
        assert before(np.arange(5.0)) == 30.0
        print("ok", resident, after_release)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("ok")
