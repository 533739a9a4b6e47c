"""The FastAPI application: `create_app(settings)` wires settings, store, map, runner, routes.

Start-up opens the store (and fails the plans a dead server left running), starts loading the
vibration map in the background, starts the plan runner and, unless RIVETPLAN_WARM_POOL is
false, starts the planner's worker processes in the background (each builds its solvers: the
first large plan then waits for none). GET /readyz answers 200 once both are done. Shutdown
stops the runner (running plans stop at their next progress report and are stored as failed)
and the workers, and closes the store.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from fastapi_offline import FastAPIOffline
from pydantic.json_schema import models_json_schema
from starlette.middleware.gzip import GZipMiddleware

from app.config import Settings
from app.errors import BodyLimitMiddleware, InterruptedPlanError, error_body, install_handlers
from app.routes import (
    advice,
    analysis,
    health,
    identify,
    maps,
    patterns,
    plans,
    robot,
    suitability,
    web,
)
from app.routes.deps import MapHolder, ServiceState
from app.routes.plan_runner import PlanRunner
from app.schemas import JointTrajectory, TrajectoryColumns
from app.store import Store
from dynamics.robot_file import (
    RobotFile,
    builtin_robot,
    check_map_matches,
    read_robot_file,
    shipped_map_path,
)
from planner import leg_pool

logger = logging.getLogger(__name__)

API_VERSION = "1"
GZIP_LEVEL = 5  # a download of megabytes compresses about as well as at 9, several times faster


def _configure_logging(level: str) -> None:
    root = logging.getLogger()
    if not root.handlers:
        logging.basicConfig(format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    for name in ("app", "planner", "dynamics"):
        logging.getLogger(name).setLevel(level.upper())


def _warm_pool(robot, done: threading.Event) -> None:
    try:
        leg_pool.start_pool(robot)
        logger.info("planner worker processes ready")
    except Exception:  # a cold pool only costs the first large plan time
        logger.exception("could not start the planner's worker processes ahead of time")
    finally:
        done.set()


def load_robot(settings: Settings) -> RobotFile:
    """The robot the service runs: RIVETPLAN_ROBOT_FILE, else the paper's. With a robot file,
    the map (RIVETPLAN_MAP_FILE, else the shipped one) must have been built for it:
    RobotMapMismatchError (one line naming both fingerprints) otherwise."""
    if settings.robot_file is None:
        return builtin_robot()
    rf = read_robot_file(settings.robot_file)
    check_map_matches(rf, settings.map_file or shipped_map_path())
    return rf


DOWNLOAD_MODELS = (TrajectoryColumns, JointTrajectory)  # the download's JSON bodies


def _operation_id(route: APIRoute) -> str:
    """A route's operationId: its function's name (create_plan, get_plan, ...)."""
    return route.name


def _openapi(app: FastAPI, api_key: str | None) -> dict:
    """The OpenAPI document: FastAPI's, plus the download's models (a streamed response has
    no response_model), and the bearer scheme only where an API key is configured."""
    if app.openapi_schema is not None:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, summary=app.summary,
                      description=app.description, routes=app.routes,
                      separate_input_output_schemas=False)
    _, extra = models_json_schema([(m, "serialization") for m in DOWNLOAD_MODELS],
                                  ref_template="#/components/schemas/{model}")
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for name, schema in extra.get("$defs", {}).items():
        schemas.setdefault(name, schema)
    if api_key is None:
        doc["components"].pop("securitySchemes", None)
        for item in doc["paths"].values():
            for op in item.values():
                if isinstance(op, dict):
                    op.pop("security", None)
                    op.get("responses", {}).pop("401", None)
    app.openapi_schema = doc
    return doc


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for `settings` (default: from the environment). Refuses (raises
    RobotMapMismatchError) a robot file whose map does not match it."""
    settings = settings or Settings()
    _configure_logging(settings.log_level)
    robot_file = load_robot(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.resolved_database_url(), settings.min_free_bytes)
        store.fail_stale(error_body(InterruptedPlanError.code,
                                    "the server stopped while the plan ran")["error"])
        robot_ = robot_file.robot
        maps_ = MapHolder(settings.map_file, robot_)
        maps_.start()
        runner = PlanRunner(store, robot_)
        workers_ready = threading.Event()
        warmer = threading.Thread(target=_warm_pool, args=(robot_, workers_ready),
                                  name="pool-warmer", daemon=True)
        if settings.warm_pool:
            warmer.start()
        else:
            workers_ready.set()
        app.state.service = ServiceState(settings=settings, store=store, robot=robot_,
                                         maps=maps_, runner=runner, workers_ready=workers_ready,
                                         robot_file=robot_file)
        logger.info("rivetplan service up: store %s", store.engine.url.render_as_string())
        try:
            yield
        finally:
            runner.shutdown()
            if warmer.is_alive():  # let it finish, or it starts a pool after the stop
                warmer.join(timeout=60)
            leg_pool.shutdown_pool()
            store.close()

    app = FastAPIOffline(  # /docs and /redoc with the assets the package ships: no CDN
        title="rivetplan",
        version=API_VERSION,
        summary="Vibration-aware trajectory planning for robotic percussive riveting",
        description="SI units everywhere; arrays of joints ordered j1, j2, j3. Every error is "
                    '{"error": {"code", "message", "details"}}.',
        lifespan=lifespan,
        separate_input_output_schemas=False,
        generate_unique_id_function=_operation_id,
    )
    app.openapi = lambda: _openapi(app, settings.api_key)  # type: ignore[method-assign]
    app.add_middleware(GZipMiddleware, minimum_size=settings.gzip_min_bytes,
                       compresslevel=GZIP_LEVEL)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    install_handlers(app, settings.api_key)
    for module in (health, robot, identify, analysis, suitability, advice, plans, maps, patterns,
                   web):
        app.include_router(module.router)
    app.mount("/web", web.static_files(), name="web")
    return app
