"""rivetplan, the public Python API: every name documented, a plan from a dict or a file, the
summary that adds up, the downloads written to files, and the check that refuses a foreign
`planner`/`dynamics`/`app` package."""

from __future__ import annotations

import inspect
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rivetplan
from planner import export

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ROOT = Path(rivetplan.__file__).resolve().parents[1]


def small(n: int = 5) -> dict:
    body = json.loads((EXAMPLES / "curved_panel.json").read_text())
    body["holes"] = body["holes"][:n]
    return body


@pytest.fixture(scope="module")
def result():
    return rivetplan.plan(small(), timing="toppra")


def test_every_public_name_exists_and_is_documented():
    assert sorted(rivetplan.__all__) == sorted(set(rivetplan.__all__))
    for name in rivetplan.__all__:
        obj = getattr(rivetplan, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert inspect.getdoc(obj), f"rivetplan.{name} has no docstring"
    assert {"plan", "read_pattern", "write_trajectory", "paper_robot", "PlanResult",
            "HolePattern", "Trajectory", "RobotModel", "Gun"} <= set(rivetplan.__all__)
    assert rivetplan.__doc__ and "import rivetplan" in rivetplan.__doc__


def test_the_summary_adds_up(result):
    s = result.summary
    assert s.n_planned == len(result.order) == len(result.holes) > 0
    assert math.isclose(s.cycle_time_s, s.motion_time_s + s.settling_time_s + s.riveting_time_s,
                        rel_tol=1e-12, abs_tol=1e-9)
    assert math.isclose(s.cycle_time_s, result.trajectory.duration, rel_tol=1e-12)
    assert s.settling_time_s == pytest.approx(sum(h.fire_s - h.arrival_s for h in result.holes))
    assert s.settling_time_s > 0  # toppra arrives ringing: the gun waits
    assert s.riveting_time_s == pytest.approx(
        len(result.holes) * result.request.pattern.gun.duration_s)


def test_plan_takes_a_file_a_dict_or_a_pattern_and_checks_its_options(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(small(3)))
    pattern = rivetplan.read_pattern(path)
    assert isinstance(pattern, rivetplan.HolePattern) and len(pattern) == 3
    a = rivetplan.plan(path, timing="ruckig", ordering="as_given")
    b = rivetplan.plan(pattern, options=rivetplan.PlanOptions(timing="ruckig",
                                                              ordering="as_given"))
    assert a.order == b.order and a.summary.cycle_time_s == b.summary.cycle_time_s
    with pytest.raises(rivetplan.InvalidParameterError, match="unknown plan option"):
        rivetplan.plan(pattern, speed=3)
    with pytest.raises(rivetplan.InvalidParameterError, match="options.timing must be one"):
        rivetplan.plan(pattern, timing="fast")
    with pytest.raises(rivetplan.PatternError):
        rivetplan.read_pattern({"holes": [{"id": "a", "position": [1, 2]}]})
    with pytest.raises(rivetplan.UnreachableError):
        rivetplan.plan({"holes": [{"id": "far", "position": [9.0, 9.0, 9.0]}]})


@pytest.mark.parametrize("fmt", rivetplan.FORMATS)
def test_write_trajectory_writes_each_download(result, tmp_path, fmt):
    path = rivetplan.write_trajectory(result, tmp_path / f"t.{fmt}", fmt, rate_hz=50.0)
    want = result.trajectory.sample(50.0)
    data = path.read_bytes()
    assert data == export.write(want, fmt, events=export.events_of(result.holes))
    if fmt == "json":
        np.testing.assert_array_equal(export.read_json(data).q, want.q)
    elif fmt == "csv":
        np.testing.assert_array_equal(export.read_csv(data, 50.0).tau_total, want.tau_total)
    else:
        assert export.read_joint_trajectory(data)["effort"].shape == (len(want), 0)


def _import_rivetplan(tmp_path, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "import rivetplan"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={**os.environ, **env})


def test_import_refuses_a_foreign_planner_package(tmp_path):
    clean = _import_rivetplan(tmp_path)
    assert clean.returncode == 0 and "Foreign" not in clean.stderr, clean.stderr
    fake = tmp_path / "shadow" / "planner"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('"""PyPI\'s planner"""\n')
    run = _import_rivetplan(tmp_path, PYTHONPATH=str(fake.parent))
    assert run.returncode != 0
    assert "ForeignPackageError" in run.stderr and str(fake) in run.stderr, run.stderr[-2000:]


def test_import_warns_of_a_distribution_that_declares_our_names(tmp_path):
    info = tmp_path / "meta" / "planner-0.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: planner\nVersion: 0.3\n")
    (info / "top_level.txt").write_text("planner\n")
    run = _import_rivetplan(tmp_path, PYTHONPATH=str(info.parent))
    assert run.returncode == 0 and "ForeignDistributionWarning" in run.stderr
    assert "['planner'] also install a top-level 'planner'" in run.stderr, run.stderr[-2000:]


def test_the_readmes_five_lines_run(tmp_path):
    readme = (ROOT / "README.md").read_text()
    code = re.search(r"## As a Python library\n\n```python\n(.*?)```", readme, re.S).group(1)
    assert code.startswith("import rivetplan") and len(code.strip().splitlines()) <= 5
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    cycle, settling = (float(x) for x in run.stdout.split()[:2])
    assert cycle > settling > 0
    doc = json.loads((tmp_path / "traj.json").read_text())
    assert doc["header"]["frame_id"] == "base_link" and doc["points"][0]["effort"] == []
