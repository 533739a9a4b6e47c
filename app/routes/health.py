"""GET /healthz (the process answers) and GET /readyz (the vibration map is loaded, the
planner's worker processes have started, RIVETPLAN_WARM_POOL, and the plan store can be
written). Both run on the event loop itself: no thread pool, no database round trip, so they
answer at once however many plans are waiting."""

from __future__ import annotations

from fastapi import APIRouter

from app.errors import NotReadyError, StoreUnavailableError
from app.routes.deps import State, error_responses
from app.schemas import Health, Ready

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def get_health() -> dict:
    return {"status": "ok"}


@router.get("/readyz", response_model=Ready, responses=error_responses(503))
async def get_readiness(state: State) -> dict:
    state.maps.get(wait_s=0.0)  # NotReadyError / MapFileError -> 503
    problem = state.store.problem()  # cached file checks, no write
    if problem is not None:
        raise StoreUnavailableError(problem.message, problem.details)
    if not state.workers_ready.is_set():
        raise NotReadyError("the planner's worker processes are starting; retry shortly",
                            [{"resource": "planner_workers"}])
    return {"status": "ready"}
