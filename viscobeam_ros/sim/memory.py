"""Large result arrays whose pages are mapped in one system call (``MAP_POPULATE``).

A batch's results (``simulate_batch``: 440 MB for 1,000 arms of 5 s) are fresh memory on
every call: malloc maps arrays this large anew each time, and numpy asks for transparent
huge pages for them, so the kernel's first write of each page either faults on it (a 4 kB
page at a time) or waits while the kernel compacts memory for a huge page.  Mapped with
``MAP_POPULATE`` the pages are allocated in one call instead.  Measured on the project's
2-core VM (docs/model.md, "Compiled core"): 440 MB written once after ``np.empty`` took
0.07-0.83 s (the first time in a process: 0.83 s), after a populated map 0.15 s every time.
"""

from __future__ import annotations

import math
import mmap

import numpy as np
from numpy.typing import DTypeLike

#: Arrays from this size on are populated maps (bytes): glibc's largest mmap threshold
#: (32 MiB on 64-bit), above which malloc maps fresh pages for every array anyway.
POPULATE_MIN_BYTES = 32 * 2 ** 20
#: The map's flags where the platform has MAP_POPULATE (Linux), else ``None`` (np.empty).
_FLAGS = (mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE
          if hasattr(mmap, "MAP_POPULATE") else None)


def populated_empty(shape: tuple[int, ...],
                    dtype: DTypeLike = np.float64) -> np.ndarray:
    """``np.empty(shape, dtype)`` whose pages are already mapped (zeros) if it is large.

    Parameters
    ----------
    shape : tuple of int
        Array shape.
    dtype : numpy dtype, optional
        Element type (default float64).

    Returns
    -------
    ndarray
        C-ordered, writable; backed by an anonymous private map (freed with the last view
        of it) when at least :data:`POPULATE_MIN_BYTES` and the platform has
        ``MAP_POPULATE``, else by ``np.empty``.
    """
    dtype = np.dtype(dtype)
    size = math.prod(shape) * dtype.itemsize
    if _FLAGS is None or size < POPULATE_MIN_BYTES:
        return np.empty(shape, dtype)
    try:
        buffer = mmap.mmap(-1, size, flags=_FLAGS)
    except OSError:            # no memory to map all at once: let numpy fault them in
        return np.empty(shape, dtype)
    return np.frombuffer(buffer, dtype=dtype).reshape(shape)
