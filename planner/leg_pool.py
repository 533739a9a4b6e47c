"""The worker processes that plan a large plan's legs, and the legs planned over them.

One pool per process (`pool()`), kept warm between plans: its workers cache their solvers, and
a service starts it at start-up (`start_pool`). `leg_moves` plans a plan's legs in order: in
this process below PARALLEL_MIN_LEGS legs, else in chunks over the workers, with a check that
may ask for a leg again as the moves come in (planner.plan's re-plans) and the legs already
planned ahead (planner.ahead). A failed, timed-out or cancelled plan stops its legs between two
moves (planner.workers), and ends the workers when a move outlasts CANCEL_WAIT_S.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from dynamics.robot import RobotModel
from planner import workers
from planner.errors import PlanTimeoutError
from planner.motion import plan_move
from planner.motion.request import MoveRequest

logger = logging.getLogger(__name__)

PARALLEL_MIN_LEGS = 48  # below this the pool's start-up costs more than it saves
CANCEL_WAIT_S = 0.5  # a cancelled plan's running legs get this long before the pool is ended
AHEAD_CHUNKS = 4  # chunks in flight per worker: a re-plan waits behind at most these

_POOL: ProcessPoolExecutor | None = None
_POOL_LOCK = threading.Lock()  # a service may start the pool while a plan asks for it


def _prepare_worker(robot: RobotModel | None, shared=None) -> None:
    workers.init_worker(shared)  # dies with its parent; sees cancelled plans
    if robot is not None:
        from planner.motion.ocp import OcpBackend  # noqa: PLC0415 -- in the worker only

        OcpBackend().prepare(robot)


def pool(robot: RobotModel | None = None) -> ProcessPoolExecutor:
    """One pool per process, kept warm between plans (its workers cache their solvers).

    Workers start from a fork server where the platform has one: forking a process that runs
    threads (the service does) can copy a lock another thread holds and hang the child. The
    fork server imports the planner once, so a worker starts without importing it again.
    With `robot`, a new pool's workers build every OCP solver for it as they start.
    """
    with _POOL_LOCK:
        return _POOL or _new_pool(robot)


def _new_pool(robot: RobotModel | None) -> ProcessPoolExecutor:
    global _POOL
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else None)
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(["planner.forkserver_guard", "planner.plan"])
    _POOL = ProcessPoolExecutor(max_workers=max(1, min(os.cpu_count() or 1, 8)),
                                mp_context=ctx, initializer=_prepare_worker,
                                initargs=(robot, workers.shared_generation(ctx)))
    return _POOL


def start_pool(robot: RobotModel | None = None) -> None:
    """Start the worker processes now rather than at the first large plan (a service does
    this at start-up); with `robot`, each also builds its OCP solvers for it. Returns once
    every worker is up and ready."""
    executor = pool(robot)
    n = executor._max_workers or 1
    if n == 1:
        executor.submit(_meet, None).result()
        return
    with executor._mp_context.Manager() as manager:
        barrier = manager.Barrier(n)
        for f in [executor.submit(_meet, barrier) for _ in range(n)]:
            f.result()


def _meet(barrier) -> None:
    """Hold a worker until every worker holds one (so that each of n tasks starts its own)."""
    if barrier is not None:
        barrier.wait(timeout=600)


def shutdown_pool(kill: bool = False) -> None:
    """Stop the worker processes of large plans (a later plan starts them again); `kill`
    ends them at once instead of letting running legs finish."""
    global _POOL
    with _POOL_LOCK:
        executor, _POOL = _POOL, None
    if executor is None:
        return
    if kill:
        for proc in list((executor._processes or {}).values()):
            proc.kill()
    executor.shutdown(wait=not kill, cancel_futures=True)


def plan_legs(requests: list[MoveRequest], backend: str, gen: int = 0) -> list | None:
    """A pool task: the requests' Moves in order, or None once the plan of generation `gen`
    is cancelled (planner.workers)."""
    moves = []
    for r in requests:
        if gen and workers.cancelled(gen):
            return None  # the plan was cancelled: free the worker
        moves.append(plan_move(r, backend=backend))
    return moves


def leg_moves(requests, backend, deadline, progress, check=None, known=None) -> list:
    """Every leg's Move, in order; in parallel over the cores for a large plan.

    check : callable(k, Move) -> MoveRequest or None, optional -- called in leg order as the
        moves come in; a request it returns is planned in place of leg k (a re-plan, sent to
        the pool ahead of the legs not yet sent, while the pool goes on with the others), and
        check sees that move next
    known : {k: Move}, optional -- legs already planned from requests[k] (planner.ahead)
    """
    check = check or (lambda _k, _move: None)
    known = known or {}
    moves = []
    if len(requests) < PARALLEL_MIN_LEGS:
        for i, req in enumerate(requests):
            move = known.get(i)
            while True:
                if time.monotonic() > deadline:
                    raise PlanTimeoutError(
                        "the plan ran past its time limit while timing moves",
                        [{"stage": "moves", "legs_done": i}],
                    )
                move = plan_move(req, backend=backend) if move is None else move
                if (again := check(i, move)) is None:
                    break
                req, move = again, None
            moves.append(move)
            progress(0.2 + 0.7 * (i + 1) / len(requests))
        return moves
    executor = pool()
    n_workers = executor._max_workers or 1
    todo = [k for k in range(len(requests)) if k not in known]
    chunks = _chunks(todo, n_workers)
    gen = workers.next_generation()
    futures: list = []  # every future sent, chunks and re-plans (to cancel them)
    sent: list = []  # the chunks' futures, in order

    def top_up() -> None:
        # the window counts the chunks finished, consumed or not: while this process waits
        # for a re-plan (queued behind the window), the workers go on with the next chunks
        finished = sum(f.done() for f in sent)
        while len(sent) < len(chunks) and len(sent) - finished < AHEAD_CHUNKS * n_workers:
            legs = [requests[k] for k in chunks[len(sent)]]
            sent.append(executor.submit(plan_legs, legs, backend, gen))
            futures.append(sent[-1])

    def result(fut) -> list:
        while not fut.done():
            left = deadline - time.monotonic()
            if left <= 0:
                raise PlanTimeoutError(
                    "the plan ran past its time limit while timing moves",
                    [{"stage": "moves", "legs_done": len(moves)}],
                )
            wait([fut, *(f for f in sent if not f.done())], timeout=left,
                 return_when=FIRST_COMPLETED)
            top_up()
        return fut.result()

    def take(move) -> None:  # leg len(moves), as check accepts it
        while (again := check(len(moves), move)) is not None:
            futures.append(executor.submit(plan_legs, [again], backend, gen))
            move = result(futures[-1])[0]
        moves.append(move)

    try:
        top_up()
        for c in range(len(chunks)):
            legs = result(sent[c])
            top_up()
            for k, move in zip(chunks[c], legs, strict=True):
                while len(moves) < k:
                    take(known[len(moves)])
                take(move)
            progress(0.2 + 0.7 * (c + 1) / len(chunks))
        while len(moves) < len(requests):
            take(known[len(moves)])
    except BaseException:
        _cancel_legs(futures, gen)
        raise
    return moves


def _chunks(legs: list, n_workers: int) -> list:
    """The legs in chunks for the pool: 1/16 of a worker's share, or less near the end, where
    each is a quarter of what is left per worker (at least 2): the last ones finish close
    together (a move takes 10-50 ms; one more round trip to a worker well under one; the
    1000-hole grid's last chunk of 32 legs kept one core idle for 0.9-1.0 s)."""
    size = max(2, math.ceil(len(legs) / (16 * n_workers)))
    chunks, lo = [], 0
    while lo < len(legs):
        step = min(size, max(2, math.ceil((len(legs) - lo) / (4 * n_workers))))
        chunks.append(legs[lo : lo + step])
        lo += step
    return chunks


def _cancel_legs(futures, gen: int) -> None:
    """Stop a failed or timed-out plan's legs: queued ones are dropped, running ones return
    at their next leg; a leg still running CANCEL_WAIT_S later ends with its worker."""
    workers.cancel(gen)
    for f in futures:
        f.cancel()
    end = time.monotonic() + CANCEL_WAIT_S
    while any(f.running() for f in futures) and time.monotonic() < end:
        time.sleep(0.01)
    if any(f.running() for f in futures):
        logger.warning("ending the worker processes: a cancelled plan's move still runs")
        shutdown_pool(kill=True)
