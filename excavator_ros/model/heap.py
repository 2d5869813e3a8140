"""Keep freed heap memory for the next vectorised run instead of handing it back to the kernel.

A dig through the vectorised model allocates a few dozen arrays of N samples (180 kB each at 7,501
samples) and frees them at the end. glibc trims the top of the heap once more than ``M_TRIM_THRESHOLD``
is free there, so the next dig gets fresh pages from the kernel and faults on each of them: about 1,450
page faults per standard dig, a third of its time (measured: 4.7 -> 3.1 ms per dig, 0 faults, with the
pad below; docs/benchmarks.md). ``M_TOP_PAD`` makes glibc keep ``TOP_PAD_BYTES`` of slack above the heap
when it grows or trims it, so a run's arrays reuse the pages of the run before. The cost is up to that
much resident memory kept after a large run.

:func:`keep_heap` is called once per process by the entry points that run the model (the ``excavator``
command, every node, sweep workers, the benchmark); a library user can call it too. No-op where the C
library is not glibc. Setting the variable ``MALLOC_TOP_PAD_`` before Python starts does the same.
"""
from __future__ import annotations

import ctypes
import platform

#: Slack glibc keeps above the heap (bytes): a standard dig needs ~6 MB of arrays, a 600 s run ~0.3 GB.
TOP_PAD_BYTES = 64 << 20
#: glibc's mallopt parameter number of M_TOP_PAD (malloc.h).
M_TOP_PAD = -2

_applied: int | None = None


def _mallopt(param: int, value: int) -> bool:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        return bool(ctypes.CDLL("libc.so.6").mallopt(param, value))
    except (OSError, AttributeError):
        return False


def keep_heap(top_pad_bytes: int = TOP_PAD_BYTES) -> bool:
    """Set glibc's M_TOP_PAD to ``top_pad_bytes`` for this process (see module doc); True if applied."""
    global _applied
    if _applied == top_pad_bytes:
        return True
    ok = _mallopt(M_TOP_PAD, top_pad_bytes)
    _applied = top_pad_bytes if ok else None
    return ok

