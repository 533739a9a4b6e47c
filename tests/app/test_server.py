"""The real server: `rivetplan serve` (uvicorn) in a subprocess on a free loopback port.

Plan, get, list, download over real HTTP (gzip on the wire); restart the server on the same
data directory and the plan is still there, byte for byte; a streamed 6 MB body is refused
with 413 while it arrives.
"""

from __future__ import annotations

import gzip
import json
import socket
from pathlib import Path

import httpx
import pytest

from dynamics.vibration_map import MapGrid, build_map
from tests.app.live import Server

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    map_file = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(map_file)
    srv = Server(tmp_path_factory.mktemp("data"), map_file)
    srv.start()
    yield srv
    srv.stop()


def pattern(n: int) -> dict:
    body = json.loads((EXAMPLES / "curved_panel.json").read_text())
    body["holes"] = body["holes"][:n]
    body["options"] = {"timing": "toppra"}
    return body


def test_plan_survives_a_restart(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        r = c.post("/v1/plans", json=pattern(5))
        assert r.status_code == 201, r.text
        plan = r.json()
        assert c.get(r.headers["location"]).json() == plan
        downloads = {}
        for fmt in ("json", "csv", "joint_trajectory"):
            d = c.get(f"/v1/plans/{plan['id']}/trajectory", params={"format": fmt,
                                                                    "rate_hz": 50})
            assert d.status_code == 200 and d.headers["content-encoding"] == "gzip"
            downloads[fmt] = d.content
    server.stop()
    server.start()
    with httpx.Client(base_url=server.url, timeout=60) as c:
        assert c.get(f"/v1/plans/{plan['id']}").json() == plan
        assert plan["id"] in [p["id"] for p in c.get("/v1/plans").json()["plans"]]
        for fmt, content in downloads.items():
            d = c.get(f"/v1/plans/{plan['id']}/trajectory", params={"format": fmt,
                                                                    "rate_hz": 50})
            assert d.content == content, fmt


def test_gzip_is_on_the_wire(server):
    r = pattern(3)
    with httpx.Client(base_url=server.url, timeout=60) as c:
        plan = c.post("/v1/plans", json=r).json()
        with c.stream("GET", f"/v1/plans/{plan['id']}/trajectory",
                      headers={"accept-encoding": "gzip"}) as resp:
            raw = b"".join(resp.iter_raw())
    doc = json.loads(gzip.decompress(raw))
    assert doc["rate_hz"] == 250.0 and len(doc["t"]) == len(doc["q"])


def test_a_streamed_body_over_the_limit_is_refused_while_it_arrives(server):
    """Chunked transfer (no Content-Length): the server answers 413 after about 5 MB and
    never waits for the rest."""
    head = (f"POST /v1/plans HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            "Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n").encode()
    chunk = b" " * 100_000
    sent = 0
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        s.sendall(head)
        try:
            for _ in range(60):  # 6 MB
                s.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                sent += len(chunk)
            s.sendall(b"0\r\n\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass
        data = b""
        try:
            while b"\r\n\r\n" not in data or not data.rstrip().endswith(b"}"):
                more = s.recv(65536)
                if not more:
                    break
                data += more
        except ConnectionResetError:
            pass
    status_line, _, rest = data.partition(b"\r\n")
    assert status_line.split()[1] == b"413", data[:500]
    body = rest.split(b"\r\n\r\n", 1)[1]
    assert b'"too_large"' in body


def test_health_and_errors_over_http(server):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        assert c.get("/healthz").json() == {"status": "ok"}
        r = c.post("/v1/suitability", content=b'{"holes": [NaN]}',
                   headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request"
        assert c.get("/v1/plans/unknown").status_code == 404
