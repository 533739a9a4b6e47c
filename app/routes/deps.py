"""What the routers share: the service state on `app.state.service` and the dependencies that
guard POST bodies (API key, JSON content type, hole count)."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPBearer

from app.config import Settings
from app.errors import NotReadyError, UnsupportedMediaTypeError, check_authorized
from app.schemas import Error
from app.store import Store
from dynamics import vibration_map
from dynamics.errors import MapFileError
from dynamics.robot import RobotModel
from dynamics.robot_file import RobotFile, builtin_robot
from planner.pattern import pattern_from_dict

logger = logging.getLogger(__name__)

MAP_WAIT_S = 10.0  # a request that needs the map waits this long for it at start-up


class MapHolder:
    """The vibration map, loaded in a background thread at start-up (readiness)."""

    def __init__(self, map_file, robot: RobotModel) -> None:
        self._map_file = map_file
        self._robot = robot
        self._map: Any = None
        self._error: MapFileError | None = None
        self._loaded = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._load, name="map-loader", daemon=True)
        self._thread.start()

    def _load(self) -> None:
        try:
            if self._map_file is None:
                self._map = vibration_map.default_map()
            else:
                self._map = vibration_map.VibrationMap.load(self._map_file, robot=self._robot)
            logger.info("vibration map loaded (%s)", self._map_file or "shipped")
        except MapFileError as exc:
            self._error = exc
            logger.error("cannot load the vibration map %s: %s", self._map_file, exc.message)
        except Exception as exc:  # a broken install is a server problem, reported the same way
            self._error = MapFileError(f"cannot load the vibration map: {exc!r}")
            logger.exception("cannot load the vibration map %s", self._map_file)
        finally:
            self._loaded.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._loaded.wait(timeout)

    def get(self, wait_s: float = MAP_WAIT_S):
        """The map, waiting up to `wait_s` for it to load; NotReadyError (503) if it is still
        loading then, MapFileError (503) when it could not be loaded."""
        if not self._loaded.wait(wait_s):
            raise NotReadyError("the vibration map is still loading; retry shortly",
                                [{"resource": "vibration_map"}])
        if self._error is not None:
            raise self._error
        return self._map


@dataclass
class ServiceState:
    settings: Settings
    store: Store
    robot: RobotModel
    maps: MapHolder
    runner: Any  # app.routes.plan_runner.PlanRunner
    workers_ready: threading.Event = field(default_factory=threading.Event)  # warm-up done
    robot_file: RobotFile = field(default_factory=builtin_robot)  # robot, zeta, fingerprint

    @property
    def damping_ratio(self) -> float:
        """The robot's modal damping: the default of every request's gun."""
        return self.robot_file.damping_ratio


def service(request: Request) -> ServiceState:
    return request.app.state.service


State = Annotated[ServiceState, Depends(service)]


bearer = HTTPBearer(auto_error=False, description="RIVETPLAN_API_KEY, when one is configured")


async def guard_post(request: Request, _credentials: Annotated[Any, Depends(bearer)]) -> None:
    """Runs before the body is validated: API key (401), JSON content type (415), and more
    holes than allowed (413, judged by the core before any hole is read)."""
    state = service(request)
    check_authorized(request, state.settings.api_key)
    ctype = request.headers.get("content-type", "")
    main = ctype.split(";")[0].strip().lower()
    if not (main == "application/json" or (main.startswith("application/")
                                            and main.endswith("+json"))):
        raise UnsupportedMediaTypeError(
            f"the body must be JSON (Content-Type: application/json), got {ctype or 'none'!r}",
            [{"field": "Content-Type", "location": "header", "value": ctype}])
    if not await request.body():
        return  # "field required" comes from the body's validation
    body = await request.json()  # already parsed (and cached) by FastAPI
    holes = body.get("holes") if isinstance(body, dict) else None
    if isinstance(holes, list) and len(holes) > state.settings.max_holes:
        pattern_from_dict({"holes": holes}, state.settings.max_holes)  # raises TooLargeError


ERROR_DESCRIPTIONS = {
    401: "unauthorized: an API key is configured and the request lacks it",
    404: "not_found: no such plan",
    409: "not_done: the plan is still running or has failed",
    413: "too_large: body over the size limit, or more holes (or ring-down records, or samples "
         "in one record) than allowed",
    415: "unsupported_media_type: the body is not JSON",
    422: "invalid_request (the body or a parameter does not validate; one detail per field), "
         "or unreachable / infeasible (nothing can be planned)",
    503: "not_ready (the vibration map is loading or failed to load; on /readyz also while "
         "the planner's worker processes start), or timeout (the plan ran past its time limit)",
}
POST_ERRORS = (401, 413, 415, 422, 503)


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI `responses` entries with the Error model for `statuses`."""
    return {s: {"model": Error, "description": ERROR_DESCRIPTIONS[s]} for s in statuses}
