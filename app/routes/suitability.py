"""POST /v1/suitability: the verdict on every hole, without planning (planner.suitability)."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.routes.deps import POST_ERRORS, State, error_responses, guard_post
from app.schemas import (
    HolePattern,
    Suitability,
    to_core_pattern,
    verdicts_to_dict,
    with_robot_damping,
)
from planner.budget import check_pattern
from planner.suitability import assess_holes

router = APIRouter(tags=["suitability"])


@router.post("/v1/suitability", response_model=Suitability,
             responses=error_responses(*POST_ERRORS), dependencies=[Depends(guard_post)])
def assess_suitability(body: HolePattern, state: State) -> dict:
    body = with_robot_damping(body, state.damping_ratio)
    pattern = to_core_pattern(body, state.settings.max_holes)
    check_pattern(len(pattern), pattern.gun, state.robot, state.settings.budget())
    return verdicts_to_dict(assess_holes(state.robot, pattern, vmap=state.maps.get()))
