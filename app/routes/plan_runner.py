"""Runs plans: synchronously (the request waits) or in the background (202, then progress).

Plans run one at a time per server process, on one plan thread, in order of arrival: a burst
of requests queues instead of starving the machine, and the planner's solvers (CasADi's, which
are not safe to call from two threads at once) are only ever used from that thread. Large
plans still use every core through the planner's own process pool; more server processes
(`rivetplan serve --workers N`) plan side by side.

A plan's time limit counts from when it was accepted, queueing included: the planner gets
what is left of it, and the progress callback the planner calls between its stages refuses to
go on past it (or once the server is stopping), which is how a plan is stopped from outside.
A synchronous request awaits its plan (no thread is held while it waits: a hundred waiting
requests leave every thread free for /healthz and the reads) at most until the deadline plus a
short grace, then answers 503 timeout; the plan is told to stop (`abandoned`) and stops at its
next check, within one move (planner.plan ends the worker processes of a move that runs on).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime

from app.errors import InterruptedPlanError, error_body
from app.store import Store, check_storable, encode_trajectory
from dynamics.errors import RivetplanError
from dynamics.robot import RobotModel
from planner.errors import PlanTimeoutError
from planner.export import plan_result_to_dict
from planner.plan import plan
from planner.request import PlanRequest

logger = logging.getLogger(__name__)

SYNC_GRACE_S = 0.5  # a synchronous request waits this long past the deadline before 503
PROGRESS_EVERY_S = 0.25  # the store's progress of a background plan is this fresh


@dataclass
class Job:
    id: str
    created: datetime
    request: PlanRequest
    echo: dict
    vmap: object
    background: bool
    deadline: float  # time.monotonic()
    abandoned: threading.Event = field(default_factory=threading.Event)
    last_write: float = 0.0


def _error_dict(exc: RivetplanError) -> dict:
    return error_body(exc.code, exc.message, exc.details)["error"]


class PlanRunner:
    def __init__(self, store: Store, robot: RobotModel) -> None:
        self.store = store
        self.robot = robot
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="plan")
        self._stopping = threading.Event()
        self._queued: dict[str, Future] = {}
        self._lock = threading.Lock()

    # -- entry points ----------------------------------------------------------------------
    def new_job(self, request: PlanRequest, echo: dict, vmap, background: bool) -> Job:
        return Job(id=str(uuid.uuid4()), created=datetime.now(UTC), request=request, echo=echo,
                   vmap=vmap, background=background,
                   deadline=time.monotonic() + request.options.time_limit_s)

    async def run_sync(self, job: Job) -> dict:
        """Plan, store, return the stored result; raises the core's typed errors (503 on
        timeout). Awaits the plan thread: the caller holds no thread while it waits."""
        future = self._pool.submit(self._compute, job)
        wait_s = max(job.deadline - time.monotonic(), 0.0) + SYNC_GRACE_S
        try:
            result, trajectory = await asyncio.wait_for(asyncio.wrap_future(future), wait_s)
        except (TimeoutError, asyncio.CancelledError):
            job.abandoned.set()  # the plan stops at its next check
            future.cancel()
            raise PlanTimeoutError(
                f"the plan ran past its time limit of {job.request.options.time_limit_s:g} s",
                [{"time_limit_s": job.request.options.time_limit_s}]) from None
        await asyncio.to_thread(self.store.add_done, job.id, job.created, job.echo,
                                len(job.request.pattern), job.request.options.time_limit_s,
                                result, trajectory)
        return result

    def start_background(self, job: Job) -> None:
        self.store.add_running(job.id, job.created, job.echo, len(job.request.pattern),
                               job.request.options.time_limit_s)
        with self._lock:
            self._queued[job.id] = self._pool.submit(self._run_background, job)

    def shutdown(self) -> None:
        """Stop: running plans stop at their next progress report, queued ones are failed."""
        self._stopping.set()
        with self._lock:
            cancelled = [jid for jid, fut in self._queued.items() if fut.cancel()]
        err = _error_dict(InterruptedPlanError("the server stopped before the plan ran"))
        for jid in cancelled:
            self.store.fail(jid, err)
        self._pool.shutdown(wait=True, cancel_futures=True)

    # -- work ------------------------------------------------------------------------------
    def _progress(self, job: Job):
        def report(fraction: float) -> None:
            if self._stopping.is_set():
                raise InterruptedPlanError("the server stopped while the plan ran")
            now = time.monotonic()
            if job.abandoned.is_set() or now > job.deadline:
                raise PlanTimeoutError(
                    f"the plan ran past its time limit of {job.request.options.time_limit_s:g}"
                    " s", [{"time_limit_s": job.request.options.time_limit_s}])
            if job.background and now - job.last_write >= PROGRESS_EVERY_S:
                job.last_write = now
                self.store.set_progress(job.id, min(max(float(fraction), 0.0), 1.0))
        return report

    def _compute(self, job: Job) -> tuple[dict, bytes]:
        left = job.deadline - time.monotonic()
        if left <= 0:
            raise PlanTimeoutError("the plan waited in the queue past its time limit",
                                   [{"time_limit_s": job.request.options.time_limit_s}])
        if job.abandoned.is_set():
            raise PlanTimeoutError("the plan's request gave up waiting before it started",
                                   [{"time_limit_s": job.request.options.time_limit_s}])
        request = replace(job.request, options=replace(job.request.options, time_limit_s=left))
        result = plan(request, self.robot, job.vmap, self._progress(job))
        out = plan_result_to_dict(result)
        check_storable(out, "result")  # nothing stored may fail to read back
        return out, encode_trajectory(result.trajectory, request.limits)

    def _run_background(self, job: Job) -> None:
        with self._lock:
            self._queued.pop(job.id, None)
        try:
            result, trajectory = self._compute(job)
        except RivetplanError as exc:
            logger.info("background plan %s failed: %s %s", job.id, exc.code, exc.message)
            self._fail(job.id, _error_dict(exc))
            return
        except Exception as exc:
            logger.exception("background plan %s failed unexpectedly", job.id)
            self._fail(job.id, error_body("internal_error", "an unexpected error occurred: "
                                                            f"{type(exc).__name__}")["error"])
            return
        try:
            self.store.finish(job.id, result, trajectory)
        except RivetplanError as exc:  # disk full, read-only store: the plan fails, typed
            logger.error("background plan %s computed but not stored: %s", job.id, exc.message)
            self._fail(job.id, _error_dict(exc))
            return
        logger.info("background plan %s done", job.id)

    def _fail(self, plan_id: str, error: dict) -> None:
        try:
            self.store.fail(plan_id, error)
        except RivetplanError as exc:  # the store is gone too: start-up marks it interrupted
            logger.error("cannot record the failure of plan %s: %s", plan_id, exc.message)
