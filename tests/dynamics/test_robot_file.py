"""The robot file: round trip, fingerprint (the same for a map built for the robot), refusals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from dynamics.errors import MapFileError
from dynamics.impact import Gun
from dynamics.robot import paper_robot
from dynamics.robot_file import (
    RobotFile,
    RobotFileError,
    RobotMapMismatchError,
    builtin_robot,
    check_map_matches,
    map_fingerprint,
    read_robot_file,
    shipped_map_path,
    write_robot_file,
)
from dynamics.vibration_map import MapGrid, build_map, default_map


def test_round_trip_keeps_robot_damping_and_fingerprint(tmp_path):
    robot = replace(paper_robot(), name="cell7", stiffness=[70_000.0, 81_000.0, 79_500.0])
    rf = RobotFile(robot=robot, damping_ratio=0.031, identification={"band": {"x": 1}})
    write_robot_file(tmp_path / "r.json", rf)
    back = read_robot_file(tmp_path / "r.json")
    assert back.fingerprint == rf.fingerprint and back.damping_ratio == 0.031
    assert back.robot.same_dynamics(robot) and back.band == {"x": 1}
    assert back.source == str(tmp_path / "r.json")


def test_fingerprint_depends_on_dynamics_and_damping_not_name_or_limits():
    a = builtin_robot()
    assert RobotFile(replace(a.robot, name="x",
                             limits=a.robot.limits.scaled(0.5))).fingerprint == a.fingerprint
    assert RobotFile(a.robot, damping_ratio=0.021).fingerprint != a.fingerprint
    k = np.array(a.robot.stiffness) * [1, 1, 1.0001]
    assert RobotFile(replace(a.robot, stiffness=k)).fingerprint != a.fingerprint


def test_edited_file_is_refused_naming_both_fingerprints(tmp_path):
    rf = builtin_robot()
    d = rf.to_dict()
    d["robot"]["stiffness"][0] = 70_000.0
    (tmp_path / "r.json").write_text(json.dumps(d))
    with pytest.raises(RobotFileError, match=f"says fingerprint {rf.fingerprint} but"):
        read_robot_file(tmp_path / "r.json")
    del d["fingerprint"]
    (tmp_path / "r.json").write_text(json.dumps(d))
    assert read_robot_file(tmp_path / "r.json").robot.stiffness[0] == 70_000.0


def test_not_a_robot_file(tmp_path):
    (tmp_path / "x.json").write_text('{"format": "other"}')
    with pytest.raises(RobotFileError, match="is not a rivetplan robot file"):
        read_robot_file(tmp_path / "x.json")
    with pytest.raises(RobotFileError, match="does not exist"):
        read_robot_file(tmp_path / "missing.json")


def test_shipped_map_has_the_builtin_robots_fingerprint():
    assert map_fingerprint(shipped_map_path()) == builtin_robot().fingerprint
    assert default_map().robot.same_dynamics(builtin_robot().robot)


def test_map_of_another_robot_is_a_mismatch_naming_both(tmp_path):
    rf = RobotFile(replace(paper_robot(), stiffness=[70_000.0] * 3), damping_ratio=0.03,
                   source="cell.json")
    path = tmp_path / "m.npz"
    build_map(rf.robot, Gun(damping_ratio=0.03), MapGrid.from_step_deg(90.0), workers=1).save(path)
    check_map_matches(rf, path)  # built for it: passes
    other = builtin_robot()
    with pytest.raises(RobotMapMismatchError) as err:
        check_map_matches(other, path)
    msg = err.value.message
    assert other.fingerprint in msg and rf.fingerprint in msg and "\n" not in msg
    with pytest.raises(MapFileError):
        map_fingerprint(tmp_path / "none.npz")
