"""`rivetplan serve`: the HTTP service (API.md) under uvicorn; settings from RIVETPLAN_*.

The address and port default to RIVETPLAN_HOST and RIVETPLAN_PORT (127.0.0.1 and 8000), so
that a container's health check and its server read the port from one place.
"""

from __future__ import annotations

import os


def register(sub) -> None:
    host = os.environ.get("RIVETPLAN_HOST") or "127.0.0.1"
    port = os.environ.get("RIVETPLAN_PORT") or "8000"
    p = sub.add_parser("serve", help="run the HTTP service (settings: RIVETPLAN_* variables)")
    p.add_argument("--host", default=host, help=f"address to bind (default RIVETPLAN_HOST or "
                   f"127.0.0.1, now {host}; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=int(port),
                   help=f"port (default RIVETPLAN_PORT or 8000, now {port})")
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
