"""Worker processes that never outlive their parent and leave Ctrl-C to it.

Every process pool of the project (shard writing) and every DataLoader worker runs `init_worker`:

* on Linux the kernel sends the worker SIGKILL when its parent dies (``PR_SET_PDEATHSIG``), so a
  parent killed with SIGKILL or SIGTERM leaves no worker behind, writing shards or holding memory;
* workers ignore SIGINT: Ctrl-C reaches the whole foreground process group, and only the parent may
  act on it (it stops its pool, `terminate_pool`, and removes the workers' partial files), instead of
  every worker raising KeyboardInterrupt into a pool that keeps feeding them work.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGKILL, parent: int | None = None) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent exits (Linux); returns whether it could.

    ``parent``: the parent's pid as the parent saw it before starting this process; if the parent is
    already gone when this runs (this process then has another parent), it kills itself with ``sig``.
    """
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid() if parent is None else parent
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died between fork and prctl
        os.kill(os.getpid(), sig)
    return True


def init_worker(*_: Any, parent: int | None = None) -> None:
    """Initializer of worker processes (see the module docstring); bind ``parent`` with `worker_initializer`."""
    die_with_parent(parent=parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_initializer() -> functools.partial:
    """`init_worker` bound to this process's pid: the initializer to give a pool or a DataLoader it starts."""
    return functools.partial(init_worker, parent=os.getpid())


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold a Ctrl-C back while the block runs and deliver it at its end.

    Around a pool's forking: a KeyboardInterrupt raised inside an at-fork handler is printed and dropped,
    and the pool would go on. The SIGINT handler is swapped for one that only records the signal (a mask
    would not do: the kernel may hand the signal to another thread); only the main thread can do this.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending and callable(previous):  # Python's handler raises KeyboardInterrupt here
            previous(signal.SIGINT, None)


def terminate_pool(pool: Any) -> None:
    """Stop a ``multiprocessing`` pool at once (its running tasks are lost) and wait for its workers."""
    pool.terminate()
    pool.join()
