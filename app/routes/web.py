"""The engineers' page: GET / serves app/web/index.html; /web/ its files; /web/vendor/ the
JavaScript library it uses, read from the installed `plotly` package (pinned in
pyproject.toml), with its licence. Nothing is fetched from the network, by the server or by
the page."""

from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, PlainTextResponse
from fastapi.staticfiles import StaticFiles

from app.errors import NotFoundError

WEB_DIR = Path(__file__).resolve().parents[1] / "web"
_PLOTLY = importlib.util.find_spec("plotly")  # located, not imported
PLOTLY_JS = Path(_PLOTLY.origin).parent / "package_data" / "plotly.min.js"
CACHE = {"Cache-Control": "public, max-age=86400"}

router = APIRouter(include_in_schema=False)


def plotly_licence() -> str:
    """The licence text shipped in the plotly distribution."""
    dist = importlib.metadata.distribution("plotly")
    for f in dist.files or ():
        if f.name.upper().startswith(("LICENSE", "LICENCE")):
            return f"plotly {dist.version} (plotly.js inside it)\n\n{f.read_text()}"
    return f"plotly {dist.version}: {dist.metadata.get('License', 'MIT')}"


@router.get("/")
def index() -> FileResponse:
    return FileResponse(WEB_DIR / "index.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache"})


@router.get("/web/vendor/plotly.min.js")
def plotly_js() -> FileResponse:
    if not PLOTLY_JS.is_file():
        raise NotFoundError(f"plotly.min.js is missing from the plotly package ({PLOTLY_JS})")
    return FileResponse(PLOTLY_JS, media_type="text/javascript", headers=CACHE)


@router.get("/web/vendor/plotly-LICENSE.txt")
def plotly_license() -> PlainTextResponse:
    return PlainTextResponse(plotly_licence())


def static_files() -> StaticFiles:
    return StaticFiles(directory=WEB_DIR)
