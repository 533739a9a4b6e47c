"""A client nobody here wrote: openapi-python-client generates one from the live server's
/openapi.json, and with it (raise_on_unexpected_status=True) we plan, read a typed `Plan`,
list plans and download every format. A missing `Plan` model, an untyped success, or a
download the client cannot parse fails the test."""

from __future__ import annotations

import importlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from dynamics.vibration_map import MapGrid, build_map
from planner import export
from tests.app.live import Server

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
GENERATOR = shutil.which("openapi-python-client") or str(
    Path(sys.executable).with_name("openapi-python-client"))
CONFIG = "content_type_overrides:\n  image/png: application/octet-stream\n"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    map_file = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(map_file)
    srv = Server(tmp_path_factory.mktemp("data"), map_file, warm_pool="false")
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def client_package(server, tmp_path_factory):
    """The generated package `rivetplan_client`, importable."""
    root = tmp_path_factory.mktemp("client")
    spec = httpx.get(f"{server.url}/openapi.json", timeout=30).json()
    (root / "openapi.json").write_text(json.dumps(spec))
    (root / "config.yml").write_text(CONFIG)
    run = subprocess.run([GENERATOR, "generate", "--path", str(root / "openapi.json"),
                          "--meta", "none", "--output-path", str(root / "rivetplan_client"),
                          "--config", str(root / "config.yml")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Warning" not in run.stdout, run.stdout[-3000:]  # nothing left out of the client
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("rivetplan_client")
    finally:
        sys.path.remove(str(root))


def test_the_generated_client_plans_reads_lists_and_downloads(server, client_package):
    from rivetplan_client import Client
    from rivetplan_client.api.plans import (
        create_plan,
        download_trajectory,
        download_trajectory_csv,
        get_plan,
        list_plans,
        plot_plan,
    )
    from rivetplan_client.models import (
        DownloadTrajectoryEffort,
        DownloadTrajectoryFormat,
        JointTrajectory,
        Plan,
        PlanList,
        PlanRequest,
        TrajectoryColumns,
    )

    body = json.loads((EXAMPLES / "curved_panel.json").read_text())
    body["holes"] = body["holes"][:4]
    body["options"] = {"timing": "toppra"}
    client = Client(base_url=server.url, raise_on_unexpected_status=True,
                    timeout=httpx.Timeout(120.0))

    created = create_plan.sync_detailed(client=client, body=PlanRequest.from_dict(body))
    assert created.status_code == 201 and created.headers["location"].startswith("/v1/plans/")
    plan = created.parsed
    assert isinstance(plan, Plan), type(plan)
    assert plan.status.value == "done" and len(plan.order) + len(plan.rejected) == 4
    assert plan.order
    s = plan.summary
    assert s.cycle_time_s == pytest.approx(s.motion_time_s + s.settling_time_s
                                           + s.riveting_time_s, rel=1e-12)

    again = get_plan.sync(plan.id, client=client)
    assert isinstance(again, Plan) and again.to_dict() == plan.to_dict()

    listed = list_plans.sync(client=client, limit=10)
    assert isinstance(listed, PlanList) and plan.id in [p.id for p in listed.plans]

    columns = download_trajectory.sync(plan.id, client=client,
                                       format_=DownloadTrajectoryFormat.JSON, rate_hz=50.0)
    assert isinstance(columns, TrajectoryColumns)
    assert len(columns.t) == len(columns.q) == len(columns.phase) > 50
    assert [e.id for e in columns.events] == plan.order

    ros = download_trajectory.sync(plan.id, client=client,
                                   format_=DownloadTrajectoryFormat.JOINT_TRAJECTORY,
                                   rate_hz=50.0, effort=DownloadTrajectoryEffort.RIGID,
                                   joint_names=["a", "b", "c"])
    assert isinstance(ros, JointTrajectory)
    assert ros.header.frame_id == "base_link" and ros.joint_names == ["a", "b", "c"]
    assert all(len(p.effort) == 3 for p in ros.points)
    np.testing.assert_array_equal([p.positions for p in ros.points],
                                  np.array(columns.q)[export.ros_points(np.array(columns.t))])

    text = download_trajectory_csv.sync(plan.id, client=client, rate_hz=50.0)
    assert isinstance(text, str)
    traj = export.read_csv(text, 50.0)
    np.testing.assert_array_equal(traj.q, columns.q)

    png = plot_plan.sync_detailed(plan.id, client=client)
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"

    missing = get_plan.sync_detailed("no-such-plan", client=httpx_client_without_raise(
        client_package, server))
    assert missing.status_code == 404 and missing.parsed.error.code == "not_found"


def httpx_client_without_raise(package, server):
    return package.Client(base_url=server.url, raise_on_unexpected_status=False)
