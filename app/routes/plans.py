"""/v1/plans: create (planner.plan), get, list, download the trajectory, draw the plan."""

from __future__ import annotations

import threading
from collections import OrderedDict
from datetime import UTC, datetime, timedelta
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import iterate_in_threadpool, run_in_threadpool

from app import plots
from app.errors import (
    BusyError,
    InterruptedPlanError,
    NotFoundError,
    PlanNotDoneError,
    error_body,
)
from app.formats import FORMATS, MEDIA_TYPES, SUFFIXES, iter_format, plan_request_to_dict
from app.routes.deps import POST_ERRORS, ServiceState, State, error_responses, guard_post
from app.schemas import (
    Plan,
    PlanList,
    PlanRequest,
    TrajectoryDownload,
    plan_body,
    to_core_plan_request,
)
from app.store import STALE_GRACE_S, PlanRecord, decode_trajectory
from planner.budget import check_download, check_pattern
from planner.trajectory import MAX_RATE_HZ, MIN_RATE_HZ, PlanTrajectory

router = APIRouter(tags=["plans"])

PlanId = Annotated[str, Path(description="the plan's id (from POST /v1/plans)", max_length=64)]
Format = Literal[FORMATS]  # type: ignore[valid-type]
PlotKind = Literal[plots.PLAN_PLOT_KINDS]  # type: ignore[valid-type]
PLOT_MAX_SAMPLES = 200_000  # plots sample a long plan more coarsely than 1 kHz
MAX_OFFSET = 1_000_000_000  # GET /v1/plans?offset: far beyond any store, within SQL's integers
PIECE_ROWS = 16_384  # a download samples this many rows at a time


class DownloadSlots:
    """At most `n` downloads stream at once; one more gets 429 busy at once."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.used = 0
        self._lock = threading.Lock()

    def take(self) -> None:
        with self._lock:
            if self.used >= self.n:
                raise BusyError(f"{self.used} downloads are streaming, the most allowed "
                                "(RIVETPLAN_MAX_DOWNLOADS); retry shortly",
                                [{"downloads": self.used, "limit": self.n,
                                  "setting": "RIVETPLAN_MAX_DOWNLOADS"}])
            self.used += 1

    def give(self) -> None:
        with self._lock:
            self.used -= 1


_slots: dict[int, DownloadSlots] = {}


def _download_slots(state: ServiceState) -> DownloadSlots:
    return _slots.setdefault(id(state), DownloadSlots(state.settings.max_downloads))


class _TrajectoryCache:
    """The last few decoded trajectories (decoding is cheap; this saves repeated downloads)."""

    def __init__(self, size: int = 8) -> None:
        self._items: OrderedDict[str, PlanTrajectory] = OrderedDict()
        self._size = size
        self._lock = threading.Lock()

    def get(self, state: ServiceState, record: PlanRecord) -> PlanTrajectory:
        with self._lock:
            if record.id in self._items:
                self._items.move_to_end(record.id)
                return self._items[record.id]
        data = state.store.trajectory(record.id)
        if data is None:
            raise PlanNotDoneError(f"plan {record.id} has no trajectory")
        traj = decode_trajectory(data)
        with self._lock:
            self._items[record.id] = traj
            while len(self._items) > self._size:
                self._items.popitem(last=False)
        return traj


_cache = _TrajectoryCache()


def _record(state: ServiceState, plan_id: str) -> PlanRecord:
    record = state.store.get(plan_id)
    if record is None:
        raise NotFoundError(f"no plan with id {plan_id!r}", [{"field": "plan_id",
                                                             "value": plan_id}])
    if record.status == "running" and _stale(record):
        state.store.fail(plan_id, error_body(
            InterruptedPlanError.code, "the server stopped while the plan ran")["error"])
        record = state.store.get(plan_id) or record
    return record


def _stale(record: PlanRecord) -> bool:
    limit = float(record.request.get("options", {}).get("time_limit_s", 0.0))
    return datetime.now(UTC) > record.created + timedelta(seconds=limit + STALE_GRACE_S)


def _done(state: ServiceState, plan_id: str) -> PlanRecord:
    record = _record(state, plan_id)
    if record.status != "done":
        raise PlanNotDoneError(f"plan {plan_id} is {record.status}; it has no trajectory yet"
                               if record.status == "running" else
                               f"plan {plan_id} failed; it has no trajectory",
                               [{"status": record.status}])
    return record


@router.post("/v1/plans", status_code=201, response_model=Plan,
             response_description="created: the plan, done (Location: /v1/plans/{id})",
             responses={202: {"model": Plan, "description": "accepted: the plan runs in the "
                              "background; GET its Location for progress"},
                        **error_responses(*POST_ERRORS)},
             dependencies=[Depends(guard_post)])
async def create_plan(body: PlanRequest, response: Response, state: State) -> dict:
    """Checks the request's budget before any work, then awaits the plan (no thread held)."""
    s = state.settings

    def accept():
        request = to_core_plan_request(body, state.robot, s.max_holes, s.time_limit_s,
                                       s.budget())
        check_pattern(len(request.pattern), request.pattern.gun, state.robot, request.budget)
        problem = state.store.problem()  # a plan the store cannot keep is not started
        if problem is not None:
            raise problem
        return request, plan_request_to_dict(request), state.maps.get()

    request, echo, vmap = await run_in_threadpool(accept)
    background = not request.options.wait or len(request.pattern) > s.background_above_holes
    job = state.runner.new_job(request, echo, vmap, background)
    if background:
        await run_in_threadpool(state.runner.start_background, job)
        response.status_code = 202
        body_out = plan_body(job.id, job.created, "running", 0.0, echo, None, None)
    else:
        result = await state.runner.run_sync(job)
        body_out = plan_body(job.id, job.created, "done", 1.0, echo, result, None)
    response.headers["Location"] = f"/v1/plans/{job.id}"
    return body_out


@router.get("/v1/plans", response_model=PlanList, responses=error_responses(422))
def list_plans(state: State,
               limit: Annotated[int, Query(ge=1, le=1000, description="at most this many")] = 100,
               offset: Annotated[int, Query(ge=0, le=MAX_OFFSET,
                                            description="skip this many (newest first)")]
               = 0) -> dict:
    return {"plans": state.store.list(limit, offset)}


@router.get("/v1/plans/{plan_id}", response_model=Plan, responses=error_responses(404, 422))
def get_plan(plan_id: PlanId, state: State) -> dict:
    r = _record(state, plan_id)
    return plan_body(r.id, r.created, r.status, r.progress, r.request, r.result, r.error)


@router.get(
    "/v1/plans/{plan_id}/trajectory",
    response_class=StreamingResponse,
    responses={200: {"description": "the trajectory, as an attachment (format=json: "
                     "TrajectoryColumns, joint_trajectory: JointTrajectory, csv: text)",
                     "model": TrajectoryDownload,
                     "content": {"text/csv": {"schema": {"type": "string"}}}},
               **error_responses(404, 409, 422)},
)
def download_trajectory(
    plan_id: PlanId,
    state: State,
    format: Annotated[Format, Query(description="json | csv | joint_trajectory")] = "json",
    rate_hz: Annotated[float, Query(ge=MIN_RATE_HZ, le=MAX_RATE_HZ, allow_inf_nan=False,
                                    description="[Hz]")] = 250.0,
) -> StreamingResponse:
    """Streams: the rows are sampled PIECE_ROWS at a time as they are sent (memory independent
    of the plan's length); duration x rate_hz is bounded (413), and so is the number of
    downloads streaming at once (429)."""
    record = _done(state, plan_id)
    plan_traj = _cache.get(state, record)
    check_download(plan_traj.duration, rate_hz, state.settings.budget())
    slots = _download_slots(state)
    slots.take()
    name = f"plan-{record.id}-{rate_hz:g}hz.{SUFFIXES[format]}"
    chunks = iter_format(lambda: plan_traj.iter_sample(rate_hz, PIECE_ROWS), format)

    async def body():
        try:
            async for chunk in iterate_in_threadpool(chunks):
                yield chunk
        finally:
            slots.give()

    return StreamingResponse(body(), media_type=MEDIA_TYPES[format],
                             headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/v1/plans/{plan_id}/plot.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string",
                                                                  "format": "binary"}}},
                             "description": "a PNG"},
                       **error_responses(404, 409, 422)})
def plot_plan(plan_id: PlanId, state: State,
              kind: Annotated[PlotKind, Query(description="order | torques | deflection")]
              = "order") -> Response:
    record = _done(state, plan_id)
    if kind == "order":
        png = plots.order_png(record.request, record.result or {})
    else:
        traj = _cache.get(state, record)
        rate = min(MAX_RATE_HZ, max(MIN_RATE_HZ, PLOT_MAX_SAMPLES / max(traj.duration, 1e-9)))
        sampled = traj.sample(float(rate))
        png = (plots.torques_png if kind == "torques" else plots.deflection_png)(
            sampled, record.result or {})
    return Response(png, media_type="image/png")
