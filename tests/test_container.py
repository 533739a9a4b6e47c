"""The container: the Dockerfile read as a reviewer reads it (dependencies in a layer before
the sources, a pinned base, the constraints file the README uses too, a numeric USER, a
health check on the configured port, no reference to a file that is not there), and, where a
container engine and an image registry are reachable, the image built, started, asked for a
small plan and its download.

The build test looks for `docker` (with a daemon) or `podman`; it skips when neither can
pull the base image (no registry reachable), unless RIVETPLAN_REQUIRE_CONTAINER=1.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = (ROOT / "Dockerfile").read_text()
LINES = [ln.strip() for ln in DOCKERFILE.splitlines()]
INSTRUCTIONS = [ln for ln in LINES if ln and not ln.startswith("#")]


def _index(prefix: str) -> int:
    return next(i for i, ln in enumerate(INSTRUCTIONS) if ln.startswith(prefix))


def test_dependencies_are_installed_before_the_sources_are_copied():
    deps_copy = _index("COPY pyproject.toml constraints.txt")
    deps_run = next(i for i, ln in enumerate(INSTRUCTIONS)
                    if ln.startswith("RUN") and i > deps_copy)
    assert "-c constraints.txt" in " ".join(INSTRUCTIONS[deps_run:deps_run + 4])
    for package in ("rivetplan", "dynamics", "planner", "app"):
        assert _index(f"COPY {package} ") > deps_run, package
    final = next(i for i, ln in enumerate(INSTRUCTIONS) if "pip install" in ln and
                 "--no-deps" in ln)
    assert final > _index("COPY app ")


def test_the_base_and_the_dependencies_are_pinned():
    base = re.search(r"^ARG PYTHON_IMAGE=(\S+)$", DOCKERFILE, re.M).group(1)
    assert re.fullmatch(r"[\w./-]+/python:\d+\.\d+\.\d+-slim-\w+", base), base
    assert "FROM ${PYTHON_IMAGE}" in INSTRUCTIONS
    pins = [ln for ln in (ROOT / "constraints.txt").read_text().splitlines()
            if ln and not ln.startswith("#")]
    assert pins and all(re.fullmatch(r"[A-Za-z0-9_.\-\[\]]+==[\w.+!-]+", p) for p in pins), pins
    names = {p.split("==")[0].lower().replace("_", "-") for p in pins}
    assert {"numpy", "scipy", "casadi", "fastapi", "sqlalchemy", "psycopg"} <= names
    readme = (ROOT / "README.md").read_text()
    assert "pip install -q -c constraints.txt -e ." in readme
    assert "-c constraints.txt" in (ROOT / ".ci" / "run").read_text()


def test_user_is_numeric_and_the_health_check_probes_readiness_on_the_configured_port():
    users = [ln.split(None, 1)[1] for ln in INSTRUCTIONS if ln.startswith("USER ")]
    assert users and all(re.fullmatch(r"\d+(:\d+)?", u) for u in users), users
    health = " ".join(LINES[_index_raw("HEALTHCHECK"):])
    assert "/readyz" in health and "RIVETPLAN_PORT" in health and ":8000/" not in health
    assert "ENV" in DOCKERFILE and "RIVETPLAN_PORT=8000" in DOCKERFILE
    assert INSTRUCTIONS[-1] == 'CMD ["rivetplan", "serve"]'  # host and port from the env


def _index_raw(prefix: str) -> int:
    return next(i for i, ln in enumerate(LINES) if ln.startswith(prefix))


def test_the_image_ships_the_compiled_nlps_where_plans_look_for_them():
    """`rivetplan solvers compile --dir D` runs at build time (with gcc, removed in the same
    layer) and RIVETPLAN_SOLVER_DIR is D."""
    run = next(ln for ln in INSTRUCTIONS if "rivetplan solvers compile" in ln)
    where = re.search(r"rivetplan solvers compile --dir (\S+)", run).group(1)
    env = re.search(r"RIVETPLAN_SOLVER_DIR=(\S+)", DOCKERFILE)
    assert env is not None and env.group(1) == where
    layer = DOCKERFILE[DOCKERFILE.index("pip install -q --no-deps ."):]
    layer = layer[: layer.index("groupadd")]
    assert "install -y -qq --no-install-recommends gcc" in layer and "purge -y -qq gcc" in layer


def test_no_stale_references():
    for ln in INSTRUCTIONS:
        if ln.startswith("COPY "):
            for src in ln.split()[1:-1]:
                assert (ROOT / src).exists(), f"COPY of a missing {src}"
    for path in re.findall(r"(?<![/\w])(\w[\w/]*\.(?:md|txt|toml|py))\b", DOCKERFILE):
        assert (ROOT / path).exists(), f"the Dockerfile cites {path}, which does not exist"
    ignored = (ROOT / ".dockerignore").read_text().split()
    for needed in ("constraints.txt", "rivetplan", "README.md", "pyproject.toml"):
        assert needed not in ignored, needed


# -- build and run, where an engine and a registry are reachable -------------------------------
def _engine() -> str | None:
    if shutil.which("docker"):
        ok = subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode == 0
        if ok:
            return "docker"
    return "podman" if shutil.which("podman") else None


def _unavailable(why: str):
    if os.environ.get("RIVETPLAN_REQUIRE_CONTAINER") == "1":
        pytest.fail(why)
    pytest.skip(why)


def test_the_image_builds_starts_plans_and_downloads(tmp_path):
    engine = _engine()
    if engine is None:
        _unavailable("no container engine (docker with a daemon, or podman)")
    base = re.search(r"^ARG PYTHON_IMAGE=(\S+)$", DOCKERFILE, re.M).group(1)
    pull = subprocess.run([engine, "pull", base], capture_output=True, text=True, timeout=600)
    if pull.returncode != 0:
        _unavailable(f"cannot pull {base}: {pull.stderr.strip()[-300:]}")
    tag = f"rivetplan-test:{uuid.uuid4().hex[:8]}"
    build = subprocess.run([engine, "build", "-t", tag, str(ROOT)], capture_output=True,
                           text=True, timeout=1800)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    name = f"rivetplan-test-{uuid.uuid4().hex[:8]}"
    run = subprocess.run([engine, "run", "-d", "--name", name, "-p", "127.0.0.1::9000",
                          "-e", "RIVETPLAN_PORT=9000", "-e", "RIVETPLAN_WARM_POOL=false", tag],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    try:
        port = subprocess.run([engine, "port", name, "9000"], capture_output=True, text=True,
                              timeout=30).stdout.split(":")[-1].strip()
        url = f"http://127.0.0.1:{port}"
        end = time.monotonic() + 120
        while time.monotonic() < end:
            try:
                if httpx.get(f"{url}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            time.sleep(1)
        else:
            pytest.fail("the container did not become ready in 120 s")
        body = json.loads((ROOT / "examples" / "curved_panel.json").read_text())
        body["holes"] = body["holes"][:3]
        body["options"] = {"timing": "toppra"}
        r = httpx.post(f"{url}/v1/plans", json=body, timeout=120)
        assert r.status_code == 201, r.text
        d = httpx.get(f"{url}/v1/plans/{r.json()['id']}/trajectory",
                      params={"format": "joint_trajectory", "rate_hz": 50}, timeout=60)
        assert d.status_code == 200 and d.json()["header"]["frame_id"] == "base_link"
        user = subprocess.run([engine, "exec", name, "id", "-u"], capture_output=True,
                              text=True, timeout=30).stdout.strip()
        assert user == "10001"
    finally:
        subprocess.run([engine, "rm", "-f", name], capture_output=True, timeout=60)
        subprocess.run([engine, "rmi", "-f", tag], capture_output=True, timeout=120)
