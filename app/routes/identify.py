"""POST /v1/robot/identify: calibrate the arm from ring-down records (dynamics.identify);
POST /v1/robot/identify/plot.png: one record's spectrum, fitted and model modes (PNG)."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from app.routes.deps import POST_ERRORS, State, error_responses, guard_post
from app.schemas import (
    Identification,
    IdentifyRequest,
    RecordPlotRequest,
    RingDownRecordIn,
    to_core_record,
)
from dynamics.identify import calibrate
from dynamics.modal_fit import fit_record
from dynamics.robot_file import robot_file_from_calibration
from planner.errors import TooLargeError

router = APIRouter(tags=["robot"])


def _check_budget(records: list[RingDownRecordIn], max_records: int, max_samples: int) -> None:
    if len(records) > max_records:
        raise TooLargeError(f"{len(records)} records is more than the {max_records} allowed "
                            "(RIVETPLAN_MAX_RECORDS)",
                            [{"field": "records", "count": len(records), "max": max_records}])
    for i, r in enumerate(records):
        if len(r.samples_m_s2) > max_samples:
            raise TooLargeError(
                f"record {r.name!r} has {len(r.samples_m_s2)} samples, more than the "
                f"{max_samples} allowed (RIVETPLAN_MAX_RECORD_SAMPLES)",
                [{"record": r.name, "index": i, "field": "samples_m_s2",
                  "count": len(r.samples_m_s2), "max": max_samples}])


@router.post("/v1/robot/identify", response_model=Identification,
             responses=error_responses(*POST_ERRORS), dependencies=[Depends(guard_post)])
def identify(body: IdentifyRequest, state: State) -> dict:
    """Fit every record's modes and calibrate stiffness per joint, zeta (and a tool mass) from
    the service's robot; answers the calibrated parameters, their 95 % intervals, the per-record
    fit and the robot file to run the service with."""
    s = state.settings
    _check_budget(body.records, s.max_records, s.max_record_samples)
    records = [to_core_record(r) for r in body.records]
    fits = tuple(fit_record(r) for r in records)
    cal = calibrate(records, state.robot, fit_tool_mass=body.fit_tool_mass, fits=fits,
                    zeta0=state.damping_ratio)
    rf = robot_file_from_calibration(cal, records)
    return {"fingerprint": rf.fingerprint, "calibration": rf.identification,
            "robot_file": rf.to_dict()}


@router.post("/v1/robot/identify/plot.png", response_class=Response,
             responses={200: {"content": {"image/png": {}}, "description": "PNG"},
                        **error_responses(*POST_ERRORS)},
             dependencies=[Depends(guard_post)])
def record_plot(body: RecordPlotRequest, state: State) -> Response:
    """The record's spectrum with its fitted modes and the service robot's modes marked."""
    from app.identify_plots import record_png

    s = state.settings
    _check_budget([body.record], s.max_records, s.max_record_samples)
    record = to_core_record(body.record)
    png = record_png(record, fit_record(record), state.robot_file)
    return Response(png, media_type="image/png")
