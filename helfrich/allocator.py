"""How the C allocator treats NumPy's large temporary arrays (Linux with glibc).

Every array expression allocates its result with ``malloc``. glibc serves large requests
(above its mmap threshold: 128 KiB, adapting up to 32 MiB) with fresh memory mappings, and
gives the top of its heap back to the kernel once enough of it is free. Each new temporary
then pays one page fault per 4 KiB page before a single value is written. At 1.3M faces a
gradient allocates a few hundred such arrays, and on virtual machines, where page faults are
expensive, the faults cost as much as the arithmetic: measured on a 2-core VM, interleaved in
one run, the lumped energy + gradient of 1.3M faces took 0.77-0.97 s with
:func:`keep_freed_memory` against 1.54-1.56 s without, the regularized one 6.0-6.7 s against
8.1-8.3 s, and at 20k faces 6 ms against 12 ms (benchmarks/RESULTS.md).

:func:`keep_freed_memory` asks glibc to keep freed memory for reuse instead: every allocation
from the heap (``M_MMAP_MAX`` = 0) and a heap that is never trimmed (``M_TRIM_THRESHOLD`` at its
maximum). The process's resident memory then stays near its peak until it exits, which is
what a batch run wants. It changes the whole process, so the library never calls it on its own:
the command-line tools do at start-up (unless ``HELFRICH_KEEP_FREED_MEMORY=0``), and scripts
can. Nothing changes on other platforms or C libraries, and no result changes anywhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["keep_freed_memory", "ENV_VARIABLE"]

ENV_VARIABLE = "HELFRICH_KEEP_FREED_MEMORY"
"""Set to 0 to keep the command-line tools from calling :func:`keep_freed_memory`."""

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_applied = False


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed memory for reuse in this process (see the module notes).

    Returns
    -------
    bool
        True if the settings are in effect (Linux with glibc), False where they do not apply.

    Examples
    --------
    >>> import helfrich
    >>> helfrich.keep_freed_memory() in (True, False)
    True
    """
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # glibc only: other C libraries read these parameters differently
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _applied = mallopt(_M_MMAP_MAX, 0) == 1 and mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    return _applied


def keep_freed_memory_unless_disabled() -> bool:
    """:func:`keep_freed_memory` unless the environment sets ``HELFRICH_KEEP_FREED_MEMORY=0``
    (what the command-line tools call at start-up)."""
    if os.environ.get(ENV_VARIABLE, "1").strip() == "0":
        return False
    return keep_freed_memory()
