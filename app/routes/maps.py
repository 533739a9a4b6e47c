"""/v1/maps/default: the vibration map's metadata and slices of it (dynamics.vibration_map)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from app.routes.deps import State, error_responses
from app.schemas import MapInfo, MapSliceData, map_slice_to_dict, map_to_dict
from dynamics.vibration_map import FIELDS

router = APIRouter(tags=["maps"])

Quantity = Literal[tuple(FIELDS)]  # type: ignore[valid-type]
PNG = {200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
             "description": "a PNG heat map over theta2 (x) and theta3 (y)"}}


@router.get("/v1/maps/default", response_model=MapInfo, responses=error_responses(503))
def get_map(state: State) -> dict:
    return map_to_dict(state.maps.get(), FIELDS)


@router.get("/v1/maps/default/slice.png", response_class=Response,
            responses={**PNG, **error_responses(422, 503)})
def get_map_slice(state: State,
              theta1_deg: Annotated[float, Query(allow_inf_nan=False,
                                                 description="the slice's joint-1 angle [deg]")]
              = 90.0,
              quantity: Annotated[Quantity, Query(description="the mapped quantity")]
              = "peak_tip_deflection") -> Response:
    from app.plots import map_slice_png

    return Response(map_slice_png(state.maps.get(), theta1_deg, quantity),
                    media_type="image/png")


@router.get("/v1/maps/default/slice", response_model=MapSliceData,
            responses=error_responses(422, 503))
def map_slice_data(state: State,
                   theta1_deg: Annotated[float, Query(allow_inf_nan=False,
                                                      description="joint-1 angle [deg]")] = 90.0,
                   quantity: Annotated[Quantity, Query(description="the mapped quantity")]
                   = "peak_tip_deflection") -> dict:
    """The numbers of slice.png: the map's grid over theta2 and theta3 at theta1 (at most the
    map's grid, 72 x 72 values for a 5-degree map)."""
    return map_slice_to_dict(state.maps.get(), theta1_deg, quantity)
