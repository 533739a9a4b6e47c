"""GET /v1/robot: the robot model in use, which robot file it is and its fingerprint."""

from __future__ import annotations

from fastapi import APIRouter

from app.routes.deps import State
from app.schemas import Robot, robot_to_dict

router = APIRouter(tags=["robot"])


@router.get("/v1/robot", response_model=Robot)
def get_robot(state: State) -> dict:
    return robot_to_dict(state.robot, state.robot_file)
