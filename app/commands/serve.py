"""`rivetplan serve`: the HTTP service (API.md) under uvicorn; settings from RIVETPLAN_*."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the HTTP service (settings: RIVETPLAN_* variables)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; "
                                                       "0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--workers", type=int, default=1,
                   help="server processes (default 1); they share the plan store")
    p.set_defaults(run=run)


def run(args) -> int:
    import uvicorn

    from app.config import Settings
    from app.main import load_robot

    settings = Settings()  # read once here, so a bad variable fails before uvicorn starts
    load_robot(settings)  # a robot file whose map does not match: one line, no server
    uvicorn.run("app.main:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers, log_level=settings.log_level.lower(),
                timeout_graceful_shutdown=int(settings.time_limit_s) + 5)
    return 0
