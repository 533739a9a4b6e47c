"""Patterns for a client that has no JSON at hand: the shipped examples (GET /v1/examples) and
a CSV pattern read by the core (POST /v1/patterns/csv -> the HolePattern JSON of API.md); and
GET /v1/service, what a client needs to know before it POSTs."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request
from fastapi import Path as PathParam

from app.errors import NotFoundError, UnsupportedMediaTypeError, check_authorized
from app.routes.deps import State, bearer, error_responses, service
from app.schemas import ExampleList, Gun, HolePattern, ServiceInfo
from planner.errors import PatternError
from planner.pattern import UNITS, pattern_from_csv, pattern_to_dict
from planner.request import TIMINGS

logger = logging.getLogger(__name__)
router = APIRouter(tags=["patterns"])

# the repository's examples/ (a source checkout, `pip install -e .`), else ./examples
EXAMPLE_DIRS = (Path(__file__).resolve().parents[2] / "examples", Path.cwd() / "examples")
CSV_TYPES = ("text/csv", "text/plain", "application/csv")


def example_files() -> dict[str, Path]:
    """name -> file of every shipped example pattern (the first directory that has any)."""
    for folder in EXAMPLE_DIRS:
        files = sorted(folder.glob("*.json")) if folder.is_dir() else []
        if files:
            return {f.stem: f for f in files}
    return {}


@router.get("/v1/service", response_model=ServiceInfo)
def service_info(state: State) -> dict:
    from app.main import API_VERSION

    s = state.settings
    return {"version": API_VERSION, "auth_required": bool(s.api_key),
            "max_body_bytes": s.max_body_bytes, "max_holes": s.max_holes,
            "background_above_holes": s.background_above_holes, "time_limit_s": s.time_limit_s,
            "timings": list(TIMINGS), "csv_units": list(UNITS),
            "gun_defaults": Gun().model_dump()}


@router.get("/v1/examples", response_model=ExampleList)
def list_examples() -> dict:
    out = []
    for name, path in example_files().items():
        try:
            n = len(json.loads(path.read_text())["holes"])
        except (OSError, ValueError, KeyError, TypeError):
            logger.warning("example %s is not a pattern; skipped", path)
            continue
        out.append({"name": name, "n_holes": n})
    return {"examples": out}


@router.get("/v1/examples/{name}", response_model=HolePattern,
            responses=error_responses(404, 422))
def get_example(name: Annotated[str, PathParam(max_length=64)]) -> dict:
    files = example_files()
    if name not in files:
        raise NotFoundError(f"no example named {name!r}",
                            [{"field": "name", "value": name, "examples": sorted(files)}])
    return json.loads(files[name].read_text())


async def _guard_csv(request: Request, _credentials: Annotated[object, Depends(bearer)]) -> None:
    check_authorized(request, service(request).settings.api_key)
    ctype = request.headers.get("content-type", "")
    if ctype.split(";")[0].strip().lower() not in CSV_TYPES:
        raise UnsupportedMediaTypeError(
            f"the body must be CSV (Content-Type: text/csv), got {ctype or 'none'!r}",
            [{"field": "Content-Type", "location": "header", "value": ctype}])


@router.post("/v1/patterns/csv", response_model=HolePattern,
             responses=error_responses(401, 413, 415, 422),
             dependencies=[Depends(_guard_csv)],
             openapi_extra={"requestBody": {"required": True, "content": {"text/csv": {
                 "schema": {"type": "string"}}}}})
async def pattern_csv(request: Request, state: State,
                      unit: Annotated[Literal[tuple(UNITS)],  # type: ignore[valid-type]
                                      Query(description="unit of x, y, z")] = "m") -> dict:
    """A CSV pattern (`id,x,y,z[,nx,ny,nz]`, header optional, `#` comments) read by the core
    (its rules and messages, with line numbers), answered as the HolePattern JSON of API.md
    that POST /v1/plans takes (default frame and gun)."""
    raw = await request.body()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise PatternError("the CSV is not UTF-8 text", [{"field": "csv"}]) from None
    pattern = pattern_from_csv(text, unit, max_holes=state.settings.max_holes)
    return pattern_to_dict(pattern)
