"""Legs planned ahead, while the ordering runs.

The ordering's TSP spends a time budget (`planner.ordering.plan_budget_s`: 1 s for 1000
holes) on one core, and a plan's legs can only be planned once its tour is known: the other
core idled through it. Here the TSP runs in a pool worker instead, while the planning process
finds a quick tour (QUICK_SHARE of the budget) and sends that tour's legs from its start, a
few at a time, each edge both ways (`_both_ways`), to the other worker until the full tour is
in. A leg of the final tour whose request is exactly one planned ahead (the same poses and
departure states, bit for bit: `leg_key`) takes that move. It is the move the pool would have
planned from the same request, so a plan is the same with or without this
(tests/planner/test_ahead.py); a leg the final tour does not have was planned in vain, on a
core that had nothing else to do.

On the 1000-hole grid of bench/plan.py (scratch runs, loaded machine) 20-40 legs were planned
ahead and 9-26 of them taken: about half, as each edge is sent both ways and the tours of a
grid, many of one cost, share most edges but not their direction.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import replace

from planner import workers
from planner.errors import PlanTimeoutError, RivetplanError

logger = logging.getLogger(__name__)

QUICK_SHARE = 0.1  # the quick tour's budget, of the ordering's
CHUNK_LEGS = 2  # legs per task: the leg running when the full tour comes in is the waste
IN_FLIGHT = 2  # tasks sent ahead of the one running


def leg_key(request) -> bytes:
    """What tells two legs of one plan apart: the poses and the departure states (every
    other field of a plan's move requests is the plan's own)."""
    parts = [request.current_q, request.target_q, request.current_state]
    if request.band_states is not None:
        parts.append(request.band_states)
    return b"".join(part.tobytes() for part in parts)


def order_planning_ahead(full: Future, quick: Callable, leg_requests: Callable,
                         submit: Callable, deadline: float) -> tuple:
    """The full tour, and the legs planned ahead while it was found.

    full : Future of the full tour (`planner.ordering.order_holes`, in a pool worker)
    quick : callable() -> a quick tour (HoleOrder), run here meanwhile
    leg_requests : callable(HoleOrder) -> the tour's leg requests, in order
    submit : callable(requests, generation) -> Future of their moves (a pool task that stops
        at its next leg once the generation is cancelled, then returns None)
    deadline : time.monotonic() of the plan's time limit
    -> (HoleOrder, {leg_key: Move})
    """
    requests = _both_ways(quick(), leg_requests) if not full.done() else []
    gen = workers.next_generation()
    planned: dict = {}
    running: dict = {}  # future -> its requests
    sent = 0
    try:
        while not full.done():
            while sent < len(requests) and len(running) < IN_FLIGHT:
                part = requests[sent: sent + CHUNK_LEGS]
                running[submit(part, gen)] = part
                sent += len(part)
            left = deadline - time.monotonic()
            if left <= 0:
                raise PlanTimeoutError("the plan ran past its time limit while ordering the holes",
                                       [{"stage": "ordering"}])
            done, _ = wait([full, *running], timeout=left, return_when=FIRST_COMPLETED)
            for fut in done:
                if fut is not full:
                    _collect(fut, running.pop(fut), planned)
    finally:
        workers.cancel(gen)  # the legs not started return at once
        for fut in running:
            fut.cancel()
    for fut in [f for f in running if f.done() and not f.cancelled()]:
        _collect(fut, running[fut], planned)
    order = full.result()
    logger.debug("planned %d legs ahead of the ordering, %d done", sent, len(planned))
    return order, planned


def _both_ways(tour, leg_requests) -> list:
    """The tour's legs from its start, each followed by the same edge the other way: a tour
    nearly as short runs much of the same path backwards (the 1000-hole grid's start has two
    equal first holes, and a third of the full tours took the other)."""
    forward = leg_requests(tour)
    back = leg_requests(replace(tour, order=tour.order[::-1]))
    n = len(tour.order)
    # back[0]: the start to the last hole; back[n - j]: the reverse of forward[j] (j in 1..n-1)
    pairs = [(forward[j], back[n - j]) for j in range(1, n)]
    return [forward[0], back[0], *(leg for pair in pairs for leg in pair)]


def _collect(fut: Future, requests: list, planned: dict) -> None:
    try:
        moves = fut.result()
    except RivetplanError:  # the leg may not be in the final tour; if it is, it fails there
        return
    for req, move in zip(requests, moves or [], strict=False):
        planned[leg_key(req)] = move
