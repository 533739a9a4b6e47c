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
from fastapi_offline import FastAPIOffline
from starlette.middleware.gzip import GZipMiddleware

from app.config import Settings
from app.errors import BodyLimitMiddleware, InterruptedPlanError, error_body, install_handlers
from app.routes import advice, analysis, health, maps, plans, robot, suitability
from app.routes.deps import MapHolder, ServiceState
from app.routes.plan_runner import PlanRunner
from app.store import Store
from dynamics.robot import paper_robot
from planner import plan as planner_plan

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
        planner_plan.start_pool(robot)
        logger.info("planner worker processes ready")
    except Exception:  # a cold pool only costs the first large plan time
        logger.exception("could not start the planner's worker processes ahead of time")
    finally:
        done.set()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for `settings` (default: from the environment)."""
    settings = settings or Settings()
    _configure_logging(settings.log_level)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.resolved_database_url(), settings.min_free_bytes)
        store.fail_stale(error_body(InterruptedPlanError.code,
                                    "the server stopped while the plan ran")["error"])
        robot_ = paper_robot()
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
                                         maps=maps_, runner=runner, workers_ready=workers_ready)
        logger.info("rivetplan service up: store %s", store.engine.url.render_as_string())
        try:
            yield
        finally:
            runner.shutdown()
            if warmer.is_alive():  # let it finish, or it starts a pool after the stop
                warmer.join(timeout=60)
            planner_plan.shutdown_pool()
            store.close()

    app = FastAPIOffline(  # /docs and /redoc with the assets the package ships: no CDN
        title="rivetplan",
        version=API_VERSION,
        summary="Vibration-aware trajectory planning for robotic percussive riveting",
        description="SI units everywhere; arrays of joints ordered j1, j2, j3. Every error is "
                    '{"error": {"code", "message", "details"}}.',
        lifespan=lifespan,
    )
    app.add_middleware(GZipMiddleware, minimum_size=settings.gzip_min_bytes,
                       compresslevel=GZIP_LEVEL)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    install_handlers(app, settings.api_key)
    for module in (health, robot, analysis, suitability, advice, plans, maps):
        app.include_router(module.router)
    return app
