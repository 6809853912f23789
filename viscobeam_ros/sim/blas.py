"""One BLAS thread for the small dense matrices of a step's set-up (docs/model.md, "Compiled
core").

OpenBLAS runs products of a step's matrices (tens of rows) on every core it may use, and its
threads then spin for about 0.1 s waiting for more work: one ``Simulator`` at n = 8 kept the
other core busy for 0.2 s, time a shared machine, a second thread of the same command or a
sweep's other worker then lacks.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Iterator

import threadpoolctl

_lock = threading.Lock()
_controller: threadpoolctl.ThreadpoolController | None = None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS (numpy's and scipy's OpenBLAS) on one thread;
    their thread counts are restored after it (20-40 us a call)."""
    global _controller
    with _lock:
        if _controller is None:
            import scipy.linalg  # noqa: F401 - loads scipy's own BLAS, so the controller sees it
            _controller = threadpoolctl.ThreadpoolController()
    with _controller.limit(limits=1, user_api="blas"):
        yield
