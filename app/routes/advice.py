"""POST /v1/advice/placement and POST /v1/advice/blow-rate (planner.advice): JSON, or with
`?format=png` the picture (placement: the objective over `x_axis`, `y_axis`; blow rate: peak
against rate for the worst holes)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Response

from app.routes.deps import POST_ERRORS, State, error_responses, guard_post
from app.schemas import (
    BlowRateAdvice,
    BlowRateRequest,
    PlacementAdvice,
    PlacementRequest,
    blow_rate_to_dict,
    placement_to_dict,
    to_core_limits,
    to_core_pattern,
    to_core_region,
)
from planner.advice.blow_rate import RateSweep, advise_blow_rate
from planner.advice.placement import PlacementWeights, advise_placement
from planner.advice.region import AXES

router = APIRouter(tags=["advice"])

Axis = Literal[AXES]  # type: ignore[valid-type]
Format = Literal["json", "png"]
PNG = {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}


@router.post("/v1/advice/placement", response_model=PlacementAdvice,
             operation_id="advise_placement",
             responses={200: {**PNG, "description": "the advice (JSON), or with format=png a "
                              "heat map of the objective"}, **error_responses(*POST_ERRORS)},
             dependencies=[Depends(guard_post)])
def placement(body: PlacementRequest, state: State,
              format: Annotated[Format, Query(description="json or png")] = "json",
              x_axis: Annotated[Axis, Query(description="the picture's x axis")] = "x",
              y_axis: Annotated[Axis, Query(description="the picture's y axis")] = "z"):
    pattern = to_core_pattern(body, state.settings.max_holes)
    region = to_core_region(body.region)
    region.check_size(state.settings.max_candidates)
    advice = advise_placement(
        state.robot, pattern, region, state.maps.get(),
        limits=to_core_limits(body.limits, state.robot), start_q=body.start_q,
        weights=PlacementWeights(**body.weights.model_dump()), n_confirm=body.n_confirm,
        n_ranked=body.n_ranked, max_candidates=state.settings.max_candidates)
    if format == "png":
        from app.advice_plots import placement_png

        return Response(placement_png(advice, x_axis, y_axis), media_type="image/png")
    return placement_to_dict(advice)


@router.post("/v1/advice/blow-rate", response_model=BlowRateAdvice, operation_id="advise_blow_rate",
             responses={200: {**PNG, "description": "the sweep (JSON), or with format=png the "
                              "peak against the rate for the worst holes"},
                        **error_responses(*POST_ERRORS)},
             dependencies=[Depends(guard_post)])
def blow_rate(body: BlowRateRequest, state: State,
              format: Annotated[Format, Query(description="json or png")] = "json"):
    pattern = to_core_pattern(body, state.settings.max_holes)
    sweep = RateSweep(**body.rates.model_dump())
    advice = advise_blow_rate(state.robot, pattern, sweep, state.maps.get(), n_worst=body.n_worst)
    if format == "png":
        from app.advice_plots import blow_rate_png

        return Response(blow_rate_png(advice), media_type="image/png")
    return blow_rate_to_dict(advice)
