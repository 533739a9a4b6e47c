"""What the planner's worker processes share with the process that plans: they die with it,
and they stop a cancelled plan's legs between two moves.

- `die_with_parent()` runs first in every worker (the pool's initializer): Linux's
  prctl(PR_SET_PDEATHSIG, SIGKILL) ends the worker when its parent dies, however it dies
  (kill -9 included); the parent of a worker is the fork server, which itself exits when the
  planning process is gone. Elsewhere it does nothing.
- A cancellation generation, one shared integer per pool: every plan's legs carry the plan's
  generation, and `cancel(gen)` makes every leg of that plan (and of any earlier one) that has
  not started return at once, so a timed-out plan frees the workers within one move.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import os
import signal
import sys

logger = logging.getLogger(__name__)

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_GENERATIONS = itertools.count(1)
_SHARED = None  # the pool's shared generation (multiprocessing.Value), in every process


def die_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; True where it could."""
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    return True


def shared_generation(ctx):
    """A new pool's shared cancellation integer (pass it to `init_worker` in every worker)."""
    global _SHARED
    _SHARED = ctx.Value("q", 0, lock=False)  # one writer (the plan thread): no semaphore
    return _SHARED


def init_worker(shared) -> None:
    """A worker's first steps: die with the parent, keep the pool's cancellation integer."""
    global _SHARED
    die_with_parent()
    _SHARED = shared


def next_generation() -> int:
    """The generation of a new plan's legs."""
    return next(_GENERATIONS)


def cancel(gen: int) -> None:
    """Cancel every leg of generation `gen` and earlier that has not started."""
    if _SHARED is not None:
        _SHARED.value = max(_SHARED.value, gen)


def cancelled(gen: int) -> bool:
    """True in a worker once the plan of generation `gen` was cancelled."""
    return _SHARED is not None and _SHARED.value >= gen
