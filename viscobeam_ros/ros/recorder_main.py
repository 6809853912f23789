"""The ``recorder`` executable, safe to interrupt from its first instruction.

Importing the node (rclpy, rosbags, mcap: ~0.4 s) and starting rclpy happen before
:func:`~viscobeam_ros.ros.process.run_node` installs its SIGINT/SIGTERM handlers; a signal in
that window used to end the process with a ``KeyboardInterrupt`` traceback.  :func:`main`
holds (blocks) both signals before that import and releases them once the handlers are in
place (the node's ``on_start``), so a signal that came early stops the recorder cleanly
(exit 0, an empty complete bag).  docs/recording.md.
"""

from __future__ import annotations

import signal
import sys
from typing import Sequence

#: The signals that stop a node cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_stop_signals() -> None:
    """Block :data:`STOP_SIGNALS` in this thread (they stay pending until released)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


def release_stop_signals() -> None:
    """Unblock :data:`STOP_SIGNALS`: a pending one is handled now (a no-op if not held)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``recorder`` console script (and of ``python -m`` this module);
    ``args`` is the whole command line (default ``sys.argv``)."""
    hold_stop_signals()
    from .recorder_node import main as recorder_main  # slow: rclpy, rosbags, mcap
    return recorder_main(args, on_start=release_stop_signals, own_process=True)


if __name__ == "__main__":
    sys.exit(main())
