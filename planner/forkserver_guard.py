"""Imported only by the planner's fork server (its preload list, planner.plan): the fork server
exits as soon as the process that started it is gone, kill -9 included, and its worker
processes follow it (planner.workers.die_with_parent). A thread polls the parent's pid: the
kernel's parent-death signal would fire when the *thread* that started the fork server ends,
which in a service is a short-lived warm-up thread.
"""

from __future__ import annotations

import os
import sys
import threading
import time

POLL_S = 0.2


def _watch(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(0)
        time.sleep(POLL_S)


def start() -> bool:
    """Start the watch thread, in a fork server only (python -c ... forkserver main)."""
    if "multiprocessing.forkserver" not in sys.modules or sys.argv[:1] != ["-c"]:
        return False
    threading.Thread(target=_watch, args=(os.getppid(),), daemon=True,
                     name="parent-watch").start()
    return True


start()
