"""Keeping the results' writers' resident memory bounded: glibc's allocator made to give large
blocks back, pyarrow on the system allocator, free pages handed back between stages.

Used by :mod:`quadcosim.results.finish` and :mod:`quadcosim.results.logs_worker`; nothing here
changes a byte of what they write.
"""

from __future__ import annotations

import contextlib

#: allocations at least this large [bytes] get pages of their own, returned when freed (see :func:`bound_allocator`)
MMAP_THRESHOLD = 1 << 20
_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter
_bounded = False


def bound_allocator() -> bool:
    """Keep this process's resident memory from creeping up while it writes results (glibc only;
    elsewhere nothing happens); True if set.

    The results are written block by block, so each stage holds a few blocks and one row group;
    but glibc's malloc raises its mmap threshold to the size of every large block freed (up to
    32 MB), after which blocks of that size are carved from the heap and their pages kept when
    freed: a row group (23 MB) and the blocks of the merge and the writers then stay resident,
    and the process grows by one more such heap per stage and thread. A fixed threshold (setting
    it turns glibc's adjustment off) gives every block of a megabyte or more its own mapping,
    unmapped when the block is freed; smaller allocations are unchanged. Measured on the spools
    of a 1500 s three-vehicle flight: the results' peak 30-60 MB lower, no measurable cost in time.
    """
    global _bounded
    if not _bounded and _LIBC is not None:
        _bounded = bool(_LIBC.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    return _bounded


def _glibc():
    """The C library when it is glibc (``mallopt``, ``malloc_trim``), else None."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        libc.malloc_trim.argtypes = (ctypes.c_size_t,)
    except (OSError, AttributeError):
        return None
    return libc


_LIBC = _glibc()


@contextlib.contextmanager
def bounded_memory():
    """While the results are written: glibc's large blocks unmapped when freed
    (:func:`bound_allocator`), and pyarrow allocating from the system allocator.

    pyarrow's default pool (mimalloc) keeps the pages of what was decoded from each file it
    read, after the arrays are freed and ``release_unused()``: every telemetry file the writers
    read left ~10 MB resident at 1500 s of flight (none with the system pool, measured). The
    previous default pool is restored after; the files written do not depend on the pool.
    """
    import pyarrow as pa

    bound_allocator()
    previous = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        yield
    finally:
        pa.set_memory_pool(previous)


def release_memory() -> None:
    """Hand the heap's free pages back to the system between two stages of the results (glibc's
    ``malloc_trim``; nothing elsewhere): what one stage freed in small pieces is not kept
    resident while the next runs, so the peak is that of the largest stage, not their sum."""
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
