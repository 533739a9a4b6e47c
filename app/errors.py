"""Every error the service answers, in one body: {"error": {"code", "message", "details"}}.

One table maps the core's typed errors (and the service's own) to an HTTP status; one set of
handlers turns them, request-validation errors, HTTP errors and anything unexpected into that
body. `BodyLimitMiddleware` refuses bodies over the size limit from their raw size, before any
parsing: at once from Content-Length, or while the body streams in.
"""

from __future__ import annotations

import hmac
import logging
import math
import re
from typing import Any

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from dynamics.errors import (
    InfeasibleMotionError,
    InvalidParameterError,
    MapFileError,
    RivetplanError,
    UnreachableError,
)
from planner.errors import PlanTimeoutError, TooLargeError

logger = logging.getLogger(__name__)


class NotFoundError(RivetplanError):
    """No such plan (or map)."""

    code = "not_found"


class UnauthorizedError(RivetplanError):
    """An API key is configured and the request does not carry it."""

    code = "unauthorized"


class UnsupportedMediaTypeError(RivetplanError):
    """A request body that is not JSON."""

    code = "unsupported_media_type"


class NotReadyError(RivetplanError):
    """The service is still loading (or could not load) what the request needs."""

    code = "not_ready"


class PlanNotDoneError(RivetplanError):
    """The plan is still running, or failed: it has no trajectory."""

    code = "not_done"


class InterruptedPlanError(RivetplanError):
    """The server stopped (or died) while a background plan ran."""

    code = "interrupted"


class StoreUnavailableError(RivetplanError):
    """The plan store cannot be written to (read-only, unreachable, failing writes)."""

    code = "store_unavailable"


class StoreFullError(StoreUnavailableError):
    """The plan store's disk is full: a computed plan could not be stored."""

    code = "insufficient_storage"


class BusyError(RivetplanError):
    """As many downloads as allowed are streaming; retry shortly."""

    code = "busy"


# The first matching class decides; order from specific to general.
STATUS_BY_TYPE: tuple[tuple[type[RivetplanError], int], ...] = (
    (TooLargeError, 413),
    (StoreFullError, 507),
    (StoreUnavailableError, 503),
    (BusyError, 429),
    (PlanTimeoutError, 503),
    (MapFileError, 503),
    (NotReadyError, 503),
    (UnreachableError, 422),
    (InfeasibleMotionError, 422),
    (InvalidParameterError, 422),
    (NotFoundError, 404),
    (UnauthorizedError, 401),
    (UnsupportedMediaTypeError, 415),
    (PlanNotDoneError, 409),
)

HTTP_CODES = {400: "bad_request", 401: "unauthorized", 404: "not_found",
              405: "method_not_allowed", 406: "not_acceptable", 409: "conflict", 413: "too_large",
              415: "unsupported_media_type", 422: "invalid_request", 429: "busy"}


def status_of(exc: RivetplanError) -> int:
    """The HTTP status of a typed error; 500 for one no client can cause."""
    for cls, status in STATUS_BY_TYPE:
        if isinstance(exc, cls):
            return status
    return 500


def jsonable(value: Any) -> Any:
    """`value` made safe for strict JSON: numpy to Python, non-finite floats as strings."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [jsonable(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if value is None or isinstance(value, str | int | bool):
        return value
    return repr(value)


def error_body(code: str, message: str, details: list | None = None) -> dict:
    return {"error": {"code": code, "message": message, "details": jsonable(details or [])}}


def error_response(status: int, code: str, message: str, details: list | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(error_body(code, message, details), status_code=status, headers=headers)


def rivetplan_error_response(exc: RivetplanError) -> JSONResponse:
    status = status_of(exc)
    if status >= 500 and not isinstance(exc, PlanTimeoutError | NotReadyError | BusyError):
        logger.error("server-side error %s: %s %s", exc.code, exc.message, exc.details)
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    if status in (429, 503, 507):
        headers = {"Retry-After": "5"}
    code = exc.code if status != 500 else "internal_error"
    return error_response(status, code, exc.message, exc.details, headers)


def authorized(request: Request, api_key: str | None) -> bool:
    """True when no key is configured or the request carries `Authorization: Bearer <key>`."""
    if not api_key:
        return True
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(token.strip().encode(),
                                                              api_key.encode())


def check_authorized(request: Request, api_key: str | None) -> None:
    if not authorized(request, api_key):
        raise UnauthorizedError("this endpoint needs the header Authorization: Bearer <api key>",
                                [{"field": "Authorization", "location": "header"}])


def _field(loc: tuple) -> str:
    """('body', 'holes', 0, 'position', 2) -> 'holes[0].position[2]' (the core's spelling)."""
    out = ""
    for part in loc[1:] if loc and loc[0] in ("body", "query", "path", "header") else loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or (str(loc[0]) if loc else "body")


def validation_details(exc: RequestValidationError) -> list[dict]:
    """One entry per offending field: its location, dotted path, path list, message, type."""
    details = []
    for err in exc.errors():
        loc = tuple(err.get("loc", ()))
        where = loc[0] if loc and loc[0] in ("body", "query", "path", "header") else "body"
        if err.get("type") == "json_invalid":
            ctx = err.get("ctx") or {}
            pos = loc[1] if len(loc) > 1 else None
            details.append({"location": "body", "field": "body", "path": [], "type": "json_invalid",
                            "message": f"invalid JSON at character {pos}: {ctx.get('error', '')}"})
            continue
        path = [p for p in (loc[1:] if loc and loc[0] == where else loc)]
        details.append({"location": where, "field": _field(loc), "path": path,
                        "type": err.get("type"), "message": err.get("msg")})
    return details


def allowed_methods(request: Request) -> list[str]:
    """The methods the OpenAPI document gives the request's path (a path served by two
    routes, GET and POST /v1/plans, allows both; Starlette's own Allow names one route's)."""
    methods: set[str] = set()
    for template, item in request.app.openapi().get("paths", {}).items():
        pattern = re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, request.url.path):
            methods |= {m.upper() for m in item if m.isalpha()}
    return sorted(methods)


def install_handlers(app: FastAPI, api_key: str | None) -> None:
    """Register the handlers that give every error the one body."""

    @app.exception_handler(RivetplanError)
    async def _rivetplan(request: Request, exc: RivetplanError):
        return rivetplan_error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        if request.method == "POST" and not authorized(request, api_key):
            return rivetplan_error_response(UnauthorizedError(
                "this endpoint needs the header Authorization: Bearer <api key>"))
        details = validation_details(exc)
        first = details[0] if details else {"field": "body", "message": "invalid"}
        message = f"the request is invalid: {first['field']}: {first['message']}"
        if len(details) > 1:
            message += f" (and {len(details) - 1} more)"
        return error_response(422, "invalid_request", message, details)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 400:  # FastAPI: a body it cannot decode (not UTF-8 JSON)
            return error_response(422, "invalid_request", "the body is not valid JSON text "
                                  "(UTF-8)", [{"location": "body", "field": "body", "path": [],
                                               "type": "json_invalid",
                                               "message": str(exc.detail)}])
        code = HTTP_CODES.get(exc.status_code, "http_error")
        message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405:  # every method of the path, not only the first route's
            allowed = allowed_methods(request)
            headers = {**(headers or {}), "Allow": ", ".join(allowed)}
            message = f"{request.method} is not allowed on {request.url.path}; allowed: " \
                      f"{', '.join(allowed)}"
        if exc.status_code == 404 and message == "Not Found":
            message = f"no such resource: {request.url.path}"
        return error_response(exc.status_code, code, message, [], headers)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        logger.exception("unexpected error on %s %s", request.method, request.url.path)
        return error_response(500, "internal_error", "an unexpected error occurred; see the log")


class _TooLarge(Exception):
    pass


class BodyLimitMiddleware:
    """413 too_large for request bodies over `max_bytes`, judged on the raw bytes.

    A Content-Length over the limit is refused before the body is read; a streamed body is
    counted as it arrives and refused as soon as it passes the limit, whatever the inner app
    was doing with it.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, size: str) -> None:
        response = error_response(
            413, "too_large", f"the request body is {size} bytes; the limit is "
            f"{self.max_bytes} bytes", [{"field": "body", "max_bytes": self.max_bytes}])
        await response(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and length.strip().isdigit() and int(length) > self.max_bytes:
            await self._refuse(scope, receive, send, length.decode().strip())
            return
        state = {"received": 0, "over": False, "started": False}

        async def limited_receive() -> Message:
            message = await receive()
            if message["type"] == "http.request":
                state["received"] += len(message.get("body", b""))
                if state["received"] > self.max_bytes:
                    state["over"] = True
                    raise _TooLarge
            return message

        async def guarded_send(message: Message) -> None:
            if state["over"]:
                return  # the inner app's answer to a truncated body is dropped
            if message["type"] == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except _TooLarge:
            pass
        except Exception:
            if not state["over"]:
                raise
        if state["over"] and not state["started"]:
            await self._refuse(scope, receive, send, f"more than {self.max_bytes}")
