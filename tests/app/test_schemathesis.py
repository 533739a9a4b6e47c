"""A bounded schemathesis run against /openapi.json: no 5xx, no response outside the schema.

Creating plans is left out (each example would plan; tests/app/test_plans_api.py covers it);
every other operation gets a few dozen generated requests, valid and invalid. The full run,
every check against the live server with and without an API key, is README's (schemathesis.toml).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis import checks

from app.config import Settings
from app.main import create_app
from dynamics.vibration_map import MapGrid, build_map

CHECKS = [checks.not_a_server_error, checks.status_code_conformance,
          checks.content_type_conformance, checks.response_schema_conformance,
          checks.response_headers_conformance, checks.negative_data_rejection,
          checks.missing_required_header, checks.unsupported_method,
          checks.allow_header_conformance]

_DIR = Path(tempfile.mkdtemp(prefix="rivetplan-schemathesis-"))
APP = create_app(Settings(data_dir=_DIR / "data", map_file=_DIR / "map30.npz", max_holes=50,
                          warm_pool=False))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP).exclude(method="POST",
                                                                     path="/v1/plans")


@pytest.fixture(scope="module", autouse=True)
def map_file():
    """A coarse map for the app (schemathesis runs the app's lifespan around each test)."""
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(_DIR / "map30.npz")
    yield
    shutil.rmtree(_DIR, ignore_errors=True)


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    # /readyz answers its documented 503 until the map (loading in a thread) is ready
    used = [c for c in CHECKS if not (case.path == "/readyz" and c is checks.not_a_server_error)]
    case.call_and_validate(checks=used)
