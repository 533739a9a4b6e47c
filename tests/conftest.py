"""What the whole suite shares: under pytest-xdist (the suite runs on every core), a test
marked `exclusive` runs while no other test does. Those tests time the service or the
planner's pool (a p99 latency, a pool freed within 1 s), and a neighbour's CPU load would
time them instead: /healthz's p99 reached 300-450 ms (the bound 250 ms) beside the budget
tests, and 5 ms at p50.

Every test holds a shared lock on a file in the session's temporary folder, which all workers
share; an exclusive test announces itself (so that no worker starts another test meanwhile),
then takes the lock exclusively, once the tests running finish."""

from __future__ import annotations

import fcntl
import os
import time

import pytest


@pytest.fixture(autouse=True)
def _exclusive_tests_run_alone(request, tmp_path_factory):
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:  # one process: every test runs alone anyway
        yield
        return
    shared = tmp_path_factory.getbasetemp().parent  # <session>/popen-gwN -> <session>
    exclusive = request.node.get_closest_marker("exclusive") is not None
    pending = shared / f"exclusive-pending-{worker}"
    with open(shared / "exclusive.lock", "a") as lock:
        if exclusive:
            pending.write_text(str(os.getpid()))
            fcntl.flock(lock, fcntl.LOCK_EX)
        else:
            while _announced(shared):
                time.sleep(0.05)
            fcntl.flock(lock, fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            if exclusive:
                pending.unlink(missing_ok=True)


def _announced(shared) -> bool:
    """Whether a live worker waits to run an exclusive test (a dead worker's note is removed:
    a crashed worker must not stop the others)."""
    for note in shared.glob("exclusive-pending-*"):
        try:
            os.kill(int(note.read_text() or 0), 0)
        except (ProcessLookupError, ValueError):
            note.unlink(missing_ok=True)
            continue
        except FileNotFoundError:  # its test ended meanwhile
            continue
        except PermissionError:  # alive, another user's
            pass
        return True
    return False
