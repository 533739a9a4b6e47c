"""POST /v1/analysis/pose: everything the model says about one pose (dynamics.pose_analysis)."""

from __future__ import annotations

import math

from fastapi import APIRouter, Depends

from app.routes.deps import POST_ERRORS, State, error_responses, guard_post
from app.schemas import PoseAnalysis, PoseRequest, to_core_gun, with_robot_damping
from dynamics.errors import InvalidParameterError
from dynamics.pose_analysis import analyse_pose
from planner.budget import check_pattern

router = APIRouter(tags=["analysis"])


def _non_finite(value, path: str) -> str | None:
    """The path of the first non-finite number in nested dicts and lists, else None."""
    if isinstance(value, dict):
        parts = ((f"{path}.{k}" if path else k, v) for k, v in value.items())
    elif isinstance(value, list):
        parts = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return path if isinstance(value, float) and not math.isfinite(value) else None
    return next((p for p in (_non_finite(v, k) for k, v in parts) if p is not None), None)


@router.post("/v1/analysis/pose", response_model=PoseAnalysis, operation_id="analyse_pose",
             responses=error_responses(*POST_ERRORS), dependencies=[Depends(guard_post)])
def analyse(body: PoseRequest, state: State) -> dict:
    body = with_robot_damping(body, state.damping_ratio)
    check_pattern(1, to_core_gun(body.gun), state.robot, state.settings.budget())
    result = analyse_pose(state.robot, body.q, body.qd, body.qdd, to_core_gun(body.gun)).to_dict()
    where = _non_finite(result, "")
    if where is not None:
        raise InvalidParameterError(
            f"the analysis of this pose overflows ({where} is not finite); q, qd, qdd are too "
            "large", [{"field": "qd", "result": where}])
    return result
