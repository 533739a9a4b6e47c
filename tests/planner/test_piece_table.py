"""planner.piece_table: a plan's trajectory evaluated through one table of pieces is, bit for
bit, what each segment's own evaluation gives: at random times, on every breakpoint and
segment boundary and next to them, outside the plan, with left and right limits, on an OCP
plan of the flat example and on plans with a move that has no pieces."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dynamics.impact import Gun
from dynamics.robot import paper_robot
from planner.motion.move import Profile
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import RuckigBackend
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest
from planner.trajectory import DwellSegment, MoveSegment, PlanTrajectory, dwell_target

ROBOT = paper_robot()
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _segment_by_segment(traj: PlanTrajectory, t, left: bool):
    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, traj.duration)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    starts = np.array([s.t0 for s in traj.segments])
    edges = np.searchsorted(ts, starts, side="right" if left else "left")
    edges = np.r_[0, edges[1:], ts.size]
    return traj._evaluate_each(t, order, ts, edges, left)


def _old_breakpoints(traj: PlanTrajectory) -> np.ndarray:
    pts = [np.array([0.0, traj.duration])]
    for seg in traj.segments:
        pts.append(np.array([seg.t0, seg.t0 + seg.duration]))
        if isinstance(seg, MoveSegment):
            pts.append(seg.t0 + np.asarray(seg.move.knots))
    return np.unique(np.concatenate(pts))


def _times(traj: PlanTrajectory, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    bp = _old_breakpoints(traj)
    bounds = np.array([[s.t0, s.t0 + s.duration] for s in traj.segments]).ravel()
    return np.concatenate([rng.uniform(-0.5, traj.duration + 0.5, 3000), bp, bounds,
                           np.nextafter(bp, -np.inf), np.nextafter(bp, np.inf),
                           bp + 1e-13, bp - 1e-13, [-1.0, 0.0, traj.duration, 1e9]])


def _assert_same(traj: PlanTrajectory, seed: int = 0) -> None:
    assert traj.piece_table is not None
    t = _times(traj, seed)
    for left, fn in ((False, traj.evaluate), (True, traj.evaluate_left)):
        for name, a, b in zip(("q", "qd", "qdd", "jerk"), fn(t),
                              _segment_by_segment(traj, t, left), strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"{name}, left={left}")
    np.testing.assert_array_equal(traj.breakpoints, _old_breakpoints(traj))


@pytest.fixture(scope="module")
def flat_ocp_plan():
    doc = json.loads((EXAMPLES / "flat_panel.json").read_text())
    req = PlanRequest.for_robot(ROBOT, pattern_from_dict(doc), options=PlanOptions(timing="ocp"))
    return plan(req, ROBOT)


def test_the_flat_examples_ocp_plan_evaluates_as_its_segments_do(flat_ocp_plan):
    _assert_same(flat_ocp_plan.trajectory)


def test_a_move_without_pieces_and_moves_of_other_backends():
    q0, q1 = ROBOT.home, np.array([0.3, -0.2, 1.1])
    gun = Gun(direction=[1.0, 0.0, 0.0])
    m1 = RuckigBackend().plan(MoveRequest(ROBOT, q0, q1))
    m2 = RuckigBackend().plan(MoveRequest(ROBOT, q1, q0))
    still = replace(m1, profile=Profile(np.zeros(1), q1[None], np.zeros((1, 3)),
                                        np.zeros((1, 3)), np.zeros((0, 3))))
    tm1 = dwell_target(ROBOT, q1)
    d = DwellSegment(t0=m1.duration, hole=0, q=q1, e=np.array([1.0, 0.0, 0.0]), gun=gun,
                     settle_s=0.05, target=tm1)
    t2 = d.t0 + d.duration
    segs = (MoveSegment(0.0, m1, tm1), d, MoveSegment(t2, still, tm1),
            MoveSegment(t2, m2, dwell_target(ROBOT, q0)))
    _assert_same(PlanTrajectory(robot=ROBOT, segments=segs, zeta=gun.damping_ratio), seed=1)
    # a dwell alone, and no segment at all
    _assert_same(PlanTrajectory(robot=ROBOT, segments=(replace(d, t0=0.0),), zeta=0.02))
    empty = PlanTrajectory(robot=ROBOT, segments=(), zeta=0.02)
    assert all(a.shape == (2, 3) and not a.any() for a in empty.evaluate([0.0, 1.0]))
    np.testing.assert_array_equal(empty.breakpoints, [0.0])


def test_a_segment_whose_move_has_no_profile_goes_segment_by_segment(flat_ocp_plan):
    traj = flat_ocp_plan.trajectory

    class Bare:  # a move as MoveSegment documents it: duration, knots, evaluate
        def __init__(self, move):
            self.duration, self.knots, self.evaluate = move.duration, move.knots, move.evaluate

    segs = tuple(replace(s, move=Bare(s.move)) if isinstance(s, MoveSegment) else s
                 for s in traj.segments[:6])
    bare = PlanTrajectory(robot=ROBOT, segments=segs, zeta=traj.zeta)
    same = PlanTrajectory(robot=ROBOT, segments=traj.segments[:6], zeta=traj.zeta)
    assert bare.piece_table is None and same.piece_table is not None
    t = _times(same, 2)
    for a, b in zip(bare.evaluate(t), same.evaluate(t), strict=True):  # (no left limits)
        np.testing.assert_array_equal(a, b)


def test_every_moves_own_samples_at_once_are_its_own_evaluation(flat_ocp_plan):
    """`move_samples` + `at_local` (the plan summary's peak torques): each move's np.arange
    grid and knots, evaluated as the move itself does."""
    traj = flat_ocp_plan.trajectory
    t, seg = traj.piece_table.move_samples(2e-3)
    got = traj.piece_table.at_local(t, seg)
    moves = [s.move for s in traj.segments if isinstance(s, MoveSegment)]
    want = [m.evaluate(np.r_[np.arange(0.0, m.duration, 2e-3), m.knots]) for m in moves]
    counts = [len(np.arange(0.0, m.duration, 2e-3)) for m in moves]
    order = np.argsort(np.r_[np.repeat(np.arange(len(moves)), counts),
                             np.repeat(np.arange(len(moves)), [m.knots.size for m in moves])],
                       kind="stable")  # move by move: its grid, then its knots
    assert t.size == sum(w[0].shape[0] for w in want)
    for i in range(4):
        np.testing.assert_array_equal(got[i][order], np.concatenate([w[i] for w in want]))
