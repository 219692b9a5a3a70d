"""Worker processes that never outlive their parent and leave Ctrl-C to it.

Every process pool of the project (shard writing) and every DataLoader worker runs `init_worker`:

* on Linux the kernel sends the worker SIGKILL when its parent dies (``PR_SET_PDEATHSIG``), so a
  parent killed with SIGKILL or SIGTERM leaves no worker behind, writing shards or holding memory;
* workers ignore SIGINT: Ctrl-C reaches the whole foreground process group, and only the parent may
  act on it (it stops its pool, `terminate_pool`, and removes the workers' partial files), instead of
  every worker raising KeyboardInterrupt into a pool that keeps feeding them work.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
from typing import Any

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent exits (Linux); returns whether it could.

    If the parent is already gone when this runs, the process kills itself with ``sig``.
    """
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died between fork and prctl
        os.kill(os.getpid(), sig)
    return True


def init_worker(*_: Any) -> None:
    """Initializer of worker processes (process pools, DataLoader ``worker_init_fn``): see the module docstring."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def terminate_pool(pool: Any) -> None:
    """Stop a ``multiprocessing`` pool at once (its running tasks are lost) and wait for its workers."""
    pool.terminate()
    pool.join()
