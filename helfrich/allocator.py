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

What the library does on its own, at import, is milder (:func:`adapt_malloc_thresholds`): glibc
raises both thresholds by itself the first time a program frees a large mapped block (the mmap
threshold to the block's size, up to 32 MiB, and the trim threshold to twice that), and
``import helfrich`` frees one untouched 30 MiB block so that this happens at once. Arrays below
30 MiB then come from the heap, and up to 60 MiB of freed heap stay with the process instead of
being handed back after every call: a bound, unlike :func:`keep_freed_memory`. Measured on the
2-core VM (benchmarks/RESULTS.md): the page faults of an energy + gradient at 20k and 82k faces
fall from 1-10 MiB per call to none, and its time to that with freed memory kept. Larger meshes
need more than 60 MiB per call and still fault. ``HELFRICH_KEEP_FREED_MEMORY=0`` leaves the
allocator alone at import as well.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["keep_freed_memory", "adapt_malloc_thresholds", "ENV_VARIABLE"]

ENV_VARIABLE = "HELFRICH_KEEP_FREED_MEMORY"
"""Set to 0 to keep the command-line tools from calling :func:`keep_freed_memory` and the import
from calling :func:`adapt_malloc_thresholds`: glibc's allocator then runs as the process set it."""

ADAPT_BYTES = 30 * 2**20
"""The block :func:`adapt_malloc_thresholds` frees: below glibc's 32 MiB cap on the adaptive mmap threshold
(``DEFAULT_MMAP_THRESHOLD_MAX`` on 64-bit), which a larger block would not move."""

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
    libc = _glibc()
    if libc is None:
        return False
    mallopt = libc.mallopt
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _applied = mallopt(_M_MMAP_MAX, 0) == 1 and mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    return _applied


def _is_glibc() -> bool:
    """Linux with glibc, asked of the C library's configuration (no library lookup, no subprocess)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc")
    except (AttributeError, ValueError, OSError):
        return False


def _glibc():
    """The C library through ctypes when it is glibc on Linux (:func:`_is_glibc`), else None."""
    if not _is_glibc():
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # glibc only: other C libraries read these parameters differently
    except (OSError, AttributeError):
        return None
    return libc


def adapt_malloc_thresholds() -> bool:
    """Free one untouched :data:`ADAPT_BYTES` block, which moves glibc's adaptive mmap threshold to
    30 MiB and its trim threshold to 60 MiB, as glibc does on its own after a program frees such
    a block (see the module notes). Nothing is written into the block, so it costs two system
    calls and no page faults. A process whose thresholds were set by ``mallopt`` or
    ``GLIBC_TUNABLES`` keeps them: glibc stops adapting once they are set.

    Returns
    -------
    bool
        True on Linux with glibc (where the block was freed), False elsewhere.

    Examples
    --------
    >>> import helfrich.allocator
    >>> helfrich.allocator.adapt_malloc_thresholds() in (True, False)
    True
    """
    if not _is_glibc():
        return False
    import numpy as np  # numpy's data allocations go through malloc

    block = np.empty(ADAPT_BYTES // 8)
    del block
    return True


def _disabled() -> bool:
    """The environment sets ``HELFRICH_KEEP_FREED_MEMORY=0``: leave the allocator alone."""
    return os.environ.get(ENV_VARIABLE, "1").strip() == "0"


def adapt_malloc_thresholds_unless_disabled() -> bool:
    """:func:`adapt_malloc_thresholds` unless ``HELFRICH_KEEP_FREED_MEMORY=0`` (what the import calls)."""
    if _disabled():
        return False
    return adapt_malloc_thresholds()


def keep_freed_memory_unless_disabled() -> bool:
    """:func:`keep_freed_memory` unless the environment sets ``HELFRICH_KEEP_FREED_MEMORY=0``
    (what the command-line tools call at start-up)."""
    if _disabled():
        return False
    return keep_freed_memory()
