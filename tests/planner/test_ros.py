"""The joint_trajectory download against ROS 2 itself: rosbags (ROS 2 Humble's message
definitions) builds a real `trajectory_msgs/msg/JointTrajectory` from it, serialises it to CDR
and back bit for bit, and writes it to a rosbag2 file; and the message passes the validation
a `joint_trajectory_controller` applies to every goal (ros2_controllers,
JointTrajectoryController::validate_trajectory_msg), mirrored rule by rule below.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

import rivetplan
from planner import export

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TS = get_typestore(Stores.ROS2_HUMBLE)
MSG = "trajectory_msgs/msg/JointTrajectory"
MESSAGE_FIELDS = {"header", "joint_names", "points"}
COMPANION = {"events", "phase", "hole"}  # the download's own keys, not message fields
CELL_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
FLOAT_EPS = float(np.finfo(np.float32).eps)  # std::numeric_limits<float>::epsilon()


@pytest.fixture(scope="module")
def result():
    body = json.loads((EXAMPLES / "curved_panel.json").read_text())
    body["holes"] = body["holes"][:4]
    return rivetplan.plan(body, timing="toppra")


def download(result, tmp_path, **options) -> dict:
    path = rivetplan.write_trajectory(result, tmp_path / "jt.json", "joint_trajectory",
                                      rate_hz=100.0, **options)
    return json.loads(path.read_text())


def to_message(doc: dict):
    """A rosbags JointTrajectory from the download's message fields (the companion keys
    dropped, as a client does); every array float64, as the message declares."""
    assert set(doc) == MESSAGE_FIELDS | COMPANION
    T = TS.types
    h = doc["header"]
    points = [T["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=np.array(p["positions"], dtype=np.float64),
        velocities=np.array(p["velocities"], dtype=np.float64),
        accelerations=np.array(p["accelerations"], dtype=np.float64),
        effort=np.array(p["effort"], dtype=np.float64),
        time_from_start=T["builtin_interfaces/msg/Duration"](**p["time_from_start"]))
        for p in doc["points"]]
    return T[MSG](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](**h["stamp"]), frame_id=h["frame_id"]),
        joint_names=list(doc["joint_names"]), points=points)


def seconds(d) -> float:
    return d.sec + d.nanosec * 1e-9


def controller_rejects(msg, joints, *, effort_interface=False, allow_partial=False,
                       allow_nonzero_velocity_at_end=False,
                       allow_integration=False) -> str | None:
    """Why a joint_trajectory_controller commanding `joints` refuses `msg`, or None.

    The checks of ros2_controllers' JointTrajectoryController::validate_trajectory_msg, in its
    order, with its messages (the header stamp of 0 means "start now", so the check for a
    trajectory ending in the past does not apply; a non-zero stamp is refused here).
    """
    names = list(msg.joint_names)
    if not allow_partial and len(names) != len(joints):
        return "Joints on incoming trajectory don't match the controller joints."
    if not names:
        return "Empty joint names on incoming trajectory."
    if not msg.points:
        return "Empty trajectory received."
    for name in names:
        if name not in joints:
            return f"Incoming joint {name} doesn't match the controller's joints."
    if not allow_nonzero_velocity_at_end:
        for name, v in zip(names, msg.points[-1].velocities, strict=False):
            if abs(v) > FLOAT_EPS:
                return f"Velocity of last trajectory point of joint {name} is not zero: {v:.15f}"
    if seconds(msg.header.stamp) != 0.0:
        return "non-zero start time: this mirror only accepts 'start now'"
    previous = None
    for i, p in enumerate(msg.points):
        at = p.time_from_start.sec * 10**9 + p.time_from_start.nanosec
        if i > 0 and at <= previous:
            return f"Time between points {i - 1} and {i} is not strictly increasing"
        previous = at
        n = len(names)
        fields = (("positions", p.positions, False), ("velocities", p.velocities, True),
                  ("accelerations", p.accelerations, True))
        if allow_integration:
            if not (len(p.positions) or len(p.velocities) or len(p.accelerations)):
                return "The given trajectory has no position, velocity, or acceleration points."
            fields = tuple((f, v, True) for f, v, _ in fields)
        for field, values, allow_empty in fields:
            if allow_empty and len(values) == 0:
                continue
            if len(values) != n:
                return (f"Mismatch between joint_names size ({n}) and {field} "
                        f"({len(values)}) at point #{i}.")
        if not effort_interface and len(p.effort):
            return ("Trajectories with effort fields are only supported for controllers "
                    "using the 'effort' command interface.")
    return None


def test_the_download_is_a_ros2_message_that_survives_cdr_bit_for_bit(result, tmp_path):
    doc = download(result, tmp_path, joint_names=CELL_JOINTS, frame_id="cell_base")
    msg = to_message(doc)
    cdr = TS.serialize_cdr(msg, MSG)
    back = TS.deserialize_cdr(cdr, MSG)
    assert back.header.frame_id == "cell_base" and seconds(back.header.stamp) == 0.0
    assert list(back.joint_names) == CELL_JOINTS
    assert len(back.points) == len(doc["points"]) == len(doc["phase"]) > 100
    for p, q in zip(back.points, doc["points"], strict=True):
        assert p.positions.tolist() == q["positions"]  # float64 both ways: the same bits
        assert p.velocities.tolist() == q["velocities"]
        assert p.accelerations.tolist() == q["accelerations"]
        assert p.effort.size == 0
        assert (p.time_from_start.sec, p.time_from_start.nanosec) == (
            q["time_from_start"]["sec"], q["time_from_start"]["nanosec"])
    assert TS.serialize_cdr(back, MSG) == cdr


def test_the_download_goes_into_a_rosbag2_file_and_back(result, tmp_path):
    doc = download(result, tmp_path, effort="rigid")
    cdr = TS.serialize_cdr(to_message(doc), MSG)
    bag = tmp_path / "bag"
    with Writer(bag, version=9) as w:
        conn = w.add_connection("/joint_trajectory_controller/joint_trajectory", MSG,
                                typestore=TS)
        w.write(conn, 1_000_000_000, cdr)
    assert (bag / "metadata.yaml").is_file()
    with Reader(bag) as r:
        got = [(c.topic, c.msgtype, ts, TS.deserialize_cdr(raw, c.msgtype))
               for c, ts, raw in r.messages()]
    assert len(got) == 1 and got[0][:3] == ("/joint_trajectory_controller/joint_trajectory",
                                            MSG, 1_000_000_000)
    msg = got[0][3]
    want = result.trajectory.sample(100.0)
    keep = export.ros_points(want.t)
    np.testing.assert_array_equal(np.array([p.effort for p in msg.points]),
                                  want.tau_rigid[keep])
    np.testing.assert_array_equal(np.array([p.positions for p in msg.points]), want.q[keep])


def test_a_position_controller_accepts_the_default_download(result, tmp_path):
    msg = TS.deserialize_cdr(TS.serialize_cdr(
        to_message(download(result, tmp_path, joint_names=CELL_JOINTS)), MSG), MSG)
    assert controller_rejects(msg, CELL_JOINTS) is None
    assert controller_rejects(msg, list(reversed(CELL_JOINTS))) is None  # any order


def test_the_controller_rules_refuse_what_a_controller_refuses(result, tmp_path):
    default = to_message(download(result, tmp_path))
    assert "doesn't match the controller's joints" in controller_rejects(default, CELL_JOINTS)
    assert controller_rejects(default, ["j1", "j2", "j3"]) is None
    rigid = to_message(download(result, tmp_path, effort="rigid"))
    assert "effort fields" in controller_rejects(rigid, ["j1", "j2", "j3"])
    assert controller_rejects(rigid, ["j1", "j2", "j3"], effort_interface=True) is None
    doc = download(result, tmp_path)
    doc["points"][5]["time_from_start"] = doc["points"][4]["time_from_start"]
    assert "not strictly increasing" in controller_rejects(to_message(doc), ["j1", "j2", "j3"])
    doc = download(result, tmp_path)
    doc["points"][7]["velocities"] = doc["points"][7]["velocities"][:2]
    assert "Mismatch between joint_names size (3) and velocities (2) at point #7." == \
        controller_rejects(to_message(doc), ["j1", "j2", "j3"])
    doc = download(result, tmp_path)
    doc["points"][-1]["velocities"] = [0.0, 1e-3, 0.0]
    assert "is not zero" in controller_rejects(to_message(doc), ["j1", "j2", "j3"])
    doc["joint_names"] = ["j1", "j2"]
    assert "don't match the controller joints" in controller_rejects(to_message(doc),
                                                                      ["j1", "j2", "j3"])


def test_events_say_when_the_gun_fires_at_each_hole(result, tmp_path):
    doc = download(result, tmp_path)
    events = doc["events"]
    assert [e["id"] for e in events] == list(result.order)
    t = np.array([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9
                  for p in doc["points"]])
    phase, hole = np.array(doc["phase"]), np.array(doc["hole"])
    for e, h in zip(events, result.holes, strict=True):
        assert (e["arrival_s"], e["fire_s"], e["departure_s"]) == (h.arrival_s, h.fire_s,
                                                                   h.departure_s)
        assert e["arrival_s"] <= e["fire_s"] < e["departure_s"]
        inside = (t > e["arrival_s"] + 1e-6) & (t < e["departure_s"] - 1e-6)
        assert inside.any() and (phase[inside] == "rivet").all()
        assert (hole[inside] == e["index"]).all()
