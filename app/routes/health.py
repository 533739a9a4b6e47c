"""GET /healthz (the process answers) and GET /readyz (the vibration map is loaded and the
planner's worker processes have started, RIVETPLAN_WARM_POOL)."""

from __future__ import annotations

from fastapi import APIRouter

from app.errors import NotReadyError
from app.routes.deps import State, error_responses
from app.schemas import Health, Ready

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def get_health() -> dict:
    return {"status": "ok"}


@router.get("/readyz", response_model=Ready, responses=error_responses(503))
def get_readiness(state: State) -> dict:
    state.maps.get(wait_s=0.0)  # NotReadyError / MapFileError -> 503
    if not state.workers_ready.is_set():
        raise NotReadyError("the planner's worker processes are starting; retry shortly",
                            [{"resource": "planner_workers"}])
    return {"status": "ready"}
