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


class StartupError(Exception):
    """A setting the service cannot start with; the message is one line naming it."""


def _fail(setting: str, value, why: str) -> StartupError:
    return StartupError(f"{setting}={value}: {why}")


def preflight(settings) -> None:
    """Check, before uvicorn starts, what would otherwise fail inside it as a traceback: the
    data directory (made if missing, writable), the store (opened, its table made), the map
    file (exists)."""
    from sqlalchemy.exc import SQLAlchemyError

    from app.store import Store
    from dynamics.errors import RivetplanError

    data_dir = settings.data_dir
    if not settings.database_url:
        try:
            data_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _fail("RIVETPLAN_DATA_DIR", data_dir, f"cannot create the directory "
                        f"({exc.strerror or exc})") from None
        if not data_dir.is_dir():
            raise _fail("RIVETPLAN_DATA_DIR", data_dir, "is not a directory")
        import os

        if not os.access(data_dir, os.W_OK | os.X_OK):
            raise _fail("RIVETPLAN_DATA_DIR", data_dir, "is not writable")
    url = settings.resolved_database_url()
    name = "RIVETPLAN_DATABASE_URL" if settings.database_url else "RIVETPLAN_DATA_DIR"
    shown = data_dir if not settings.database_url else url
    try:
        store = Store(url)
        try:
            with store.engine.begin() as conn:  # a write: a read-only store fails here
                conn.exec_driver_sql("CREATE TABLE IF NOT EXISTS _rivetplan_probe (x INTEGER)")
                conn.exec_driver_sql("DROP TABLE _rivetplan_probe")
        finally:
            store.close()
    except (SQLAlchemyError, OSError, RivetplanError) as exc:
        why = str(getattr(exc, "orig", None) or exc).splitlines()[0][:200]
        raise _fail(name, shown, f"cannot open the plan store for writing ({why})") from None
    if settings.map_file is not None and not settings.map_file.is_file():
        raise _fail("RIVETPLAN_MAP_FILE", settings.map_file, "no such file")


def run(args) -> int:
    import sys

    import uvicorn
    from pydantic import ValidationError

    from app.config import Settings
    from app.main import load_robot

    try:
        settings = Settings()  # read once here, so a bad variable fails before uvicorn starts
        preflight(settings)
        load_robot(settings)  # a robot file whose map does not match: one line, no server
    except ValidationError as exc:
        err = exc.errors()[0]
        field = "RIVETPLAN_" + str(err["loc"][0]).upper() if err.get("loc") else "setting"
        print(f"rivetplan: error: {field}={err.get('input')!r}: {err['msg']}", file=sys.stderr)
        return 2
    except StartupError as exc:
        print(f"rivetplan: error: {exc}", file=sys.stderr)
        return 2
    uvicorn.run("app.main:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers, log_level=settings.log_level.lower(),
                timeout_graceful_shutdown=int(settings.time_limit_s) + 5)
    return 0
