"""/v1/plans: create (planner.plan), get, list, download the trajectory, draw the plan."""

from __future__ import annotations

import threading
from collections import OrderedDict
from datetime import UTC, datetime, timedelta
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.responses import StreamingResponse
from pydantic import StringConstraints
from starlette.concurrency import iterate_in_threadpool, run_in_threadpool

from app import plots, series
from app.errors import (
    BusyError,
    InterruptedPlanError,
    NotFoundError,
    PlanNotDoneError,
    error_body,
)
from app.routes.deps import POST_ERRORS, ServiceState, State, error_responses, guard_post
from app.schemas import (
    JointTrajectory,
    Plan,
    PlanArm,
    PlanList,
    PlanRequest,
    PlanSeries,
    TrajectoryColumns,
    plan_body,
    to_core_plan_request,
    with_robot_damping,
)
from app.store import STALE_GRACE_S, PlanRecord, decode_trajectory
from dynamics.errors import InvalidParameterError
from planner.budget import check_download, check_pattern
from planner.export import (
    EFFORTS,
    FORMATS,
    MEDIA_TYPES,
    SUFFIXES,
    events_of,
    iter_format,
    plan_request_to_dict,
    robot_joint_names,
)
from planner.trajectory import MAX_RATE_HZ, MIN_RATE_HZ, PlanTrajectory

router = APIRouter(tags=["plans"])

PlanId = Annotated[str, Path(description="the plan's id (from POST /v1/plans)", min_length=1,
                             max_length=64)]
Format = Literal[FORMATS]  # type: ignore[valid-type]
Effort = Literal[EFFORTS]  # type: ignore[valid-type]
JointName = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=r"^[!-~]+$")]
RateHz = Annotated[float, Query(ge=MIN_RATE_HZ, le=MAX_RATE_HZ, allow_inf_nan=False,
                                description="[Hz]")]
EffortQuery = Annotated[Effort, Query(
    description="joint_trajectory: what each point's effort holds, [N m]: none (empty, the "
                "default: a position/velocity controller refuses effort), rigid (tau_rigid = "
                "M qdd + H + G) or total (tau_rigid + the gun's impact torque)")]
JointNames = Annotated[list[JointName], Query(
    min_length=3, max_length=3, json_schema_extra={"uniqueItems": True},
    description="the names of j1, j2, j3 in the download (repeat the parameter three times); "
                "default RIVETPLAN_JOINT_NAMES, else the robot model's")]
PlotKind = Literal[plots.PLAN_PLOT_KINDS]  # type: ignore[valid-type]
MAX_OFFSET = 2**31 - 1  # every SQL backend's integer: a larger one could only be a mistake
PLOT_MAX_SAMPLES = 200_000  # plots sample a long plan more coarsely than 1 kHz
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
_sampled: OrderedDict[str, object] = OrderedDict()  # plan id -> its series' Trajectory
_sampled_lock = threading.Lock()
SAMPLED_CACHE = 2  # a sampled plan is up to SERIES_MAX_SAMPLES x 25 floats (~40 MB)


def _series_trajectory(state: ServiceState, record: PlanRecord):
    with _sampled_lock:
        if record.id in _sampled:
            _sampled.move_to_end(record.id)
            return _sampled[record.id]
    traj = _cache.get(state, record)
    sampled = traj.sample(series.series_rate(traj.duration))
    with _sampled_lock:
        _sampled[record.id] = sampled
        while len(_sampled) > SAMPLED_CACHE:
            _sampled.popitem(last=False)
    return sampled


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


PLAN_LINKS = {
    "get_plan": {"operationId": "get_plan", "parameters": {"plan_id": "$response.body#/id"},
                 "description": "the plan (GET its Location)"},
    "download_trajectory": {"operationId": "download_trajectory",
                            "parameters": {"plan_id": "$response.body#/id"},
                            "description": "the plan's trajectory, once done"},
    "plot_plan": {"operationId": "plot_plan", "parameters": {"plan_id": "$response.body#/id"},
                  "description": "the plan's pictures, once done"},
    "download_trajectory_csv": {"operationId": "download_trajectory_csv",
                                "parameters": {"plan_id": "$response.body#/id"},
                                "description": "the plan's trajectory as CSV, once done"},
}
LOCATION = {"Location": {"description": "/v1/plans/{id}", "schema": {"type": "string"}}}


@router.post("/v1/plans", status_code=201, response_model=Plan,
             response_description="created: the plan, done (Location: /v1/plans/{id})",
             responses={201: {"links": PLAN_LINKS, "headers": LOCATION},
                        202: {"model": Plan, "description": "accepted: the plan runs in the "
                              "background; GET its Location for progress",
                              "links": PLAN_LINKS, "headers": LOCATION},
                        **error_responses(*POST_ERRORS)},
             dependencies=[Depends(guard_post)])
async def create_plan(body: PlanRequest, response: Response, state: State) -> dict:
    """Checks the request's budget before any work, then awaits the plan (no thread held)."""
    s = state.settings
    body = with_robot_damping(body, state.damping_ratio)
    band = state.robot_file.band  # an identified robot: the default band of `robust`

    def accept():
        request = to_core_plan_request(body, state.robot, s.max_holes, s.time_limit_s, band,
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


def _ref(model) -> dict:
    return {"$ref": f"#/components/schemas/{model.__name__}"}


TRAJECTORY_CONTENT = {
    "application/json": {"schema": {"oneOf": [_ref(TrajectoryColumns), _ref(JointTrajectory)]}},
    "text/csv": {"schema": {"type": "string", "description": "t,q1,q2,q3,qd1,...,phase,hole,"
                            "hole_id,fire_s,departure_s; one header row"}},
}


@router.get(
    "/v1/plans/{plan_id}/trajectory",
    operation_id="download_trajectory",
    response_class=StreamingResponse,
    responses={200: {"description": "the trajectory, as an attachment: format=json "
                     "TrajectoryColumns, joint_trajectory JointTrajectory (both "
                     "application/json), csv text/csv",
                     "content": TRAJECTORY_CONTENT},
               **error_responses(404, 409, 422)},
)
def download_trajectory(
    plan_id: PlanId,
    state: State,
    format: Annotated[Format, Query(description="json | csv | joint_trajectory")] = "json",
    rate_hz: RateHz = 250.0,
    effort: EffortQuery = "none",
    joint_names: JointNames = None,  # type: ignore[assignment]
) -> StreamingResponse:
    return _download(state, plan_id, format, rate_hz, effort, joint_names)


@router.get(
    "/v1/plans/{plan_id}/trajectory.csv",
    operation_id="download_trajectory_csv",
    response_class=StreamingResponse,
    responses={200: {"description": "the trajectory as CSV, an attachment: the same as "
                     "/trajectory?format=csv (for clients generated from this document, "
                     "one content type per operation)",
                     "content": {"text/csv": TRAJECTORY_CONTENT["text/csv"]}},
               **error_responses(404, 409, 422)},
)
def download_trajectory_csv(plan_id: PlanId, state: State, rate_hz: RateHz = 250.0,
                            ) -> StreamingResponse:
    return _download(state, plan_id, "csv", rate_hz, "none", None)


def _download(state: ServiceState, plan_id: str, format: str, rate_hz: float, effort: str,
              joint_names: list[str] | None) -> StreamingResponse:
    """Streams: the rows are sampled PIECE_ROWS at a time as they are sent (memory independent
    of the plan's length); duration x rate_hz is bounded (413), and so is the number of
    downloads streaming at once (429). Up to RIVETPLAN_DOWNLOAD_SPOOL_SAMPLES rows, the plan
    is sampled once (`planner.export`'s spool: temporary files of about the download's
    size)."""
    record = _done(state, plan_id)
    names = tuple(joint_names) if joint_names else (state.settings.joint_names
                                                    or robot_joint_names(state.robot))
    plan_traj = _cache.get(state, record)
    check_download(plan_traj.duration, rate_hz, state.settings.budget())
    events = events_of((record.result or {}).get("holes", []))
    # a long download samples the plan once per column instead of filling the temp disk
    spool = plan_traj.duration * rate_hz <= state.settings.download_spool_samples
    chunks = iter_format(lambda: plan_traj.iter_sample(rate_hz, PIECE_ROWS), format,
                         events=events, joint_names=names, frame_id=state.settings.base_frame,
                         effort=effort, spool=spool)  # arguments checked (422) before a slot
    slots = _download_slots(state)
    slots.take()
    name = f"plan-{record.id}-{rate_hz:g}hz.{SUFFIXES[format]}"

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


@router.get("/v1/plans/{plan_id}/series", response_model=PlanSeries,
            responses=error_responses(404, 409, 422))
def plan_series(
    plan_id: PlanId,
    state: State,
    points: Annotated[int, Query(ge=series.MIN_POINTS, le=series.MAX_POINTS,
                                 description="at most this many rows")] = series.DEFAULT_POINTS,
    t_start: Annotated[float | None, Query(allow_inf_nan=False, description="[s]; default 0")]
    = None,
    t_end: Annotated[float | None, Query(allow_inf_nan=False,
                                         description="[s]; default the plan's end")] = None,
) -> dict:
    """The plan's channels between t_start and t_end, reduced to at most `points` rows by a
    min/max envelope, for plotting a plan of any length (the downloads carry every sample)."""
    record = _done(state, plan_id)
    traj = _cache.get(state, record)
    window = series.check_window(t_start, t_end, traj.duration)
    if window is None:
        raise InvalidParameterError(
            f"t_end must not be before t_start, both within the plan's 0 to {traj.duration:g} s",
            [{"field": "t_end", "location": "query", "t_start": t_start, "t_end": t_end}])
    return series.channel_series(state.robot, _series_trajectory(state, record), *window,
                                 points)


@router.get("/v1/plans/{plan_id}/arm", response_model=PlanArm,
            responses=error_responses(404, 409, 422))
def plan_arm(
    plan_id: PlanId,
    state: State,
    frames: Annotated[int, Query(ge=series.MIN_FRAMES, le=series.MAX_FRAMES,
                                 description="evenly spaced times")] = series.DEFAULT_FRAMES,
) -> dict:
    """The arm's joint origins and tool point at `frames` times, and the holes (base frame)."""
    record = _done(state, plan_id)
    return series.arm_frames(state.robot, _cache.get(state, record), record.request, frames)
