"""Forward and inverse kinematics, Jacobian and its derivative (the paper's Eq. 3-8), batched.

Every function takes one pose, shape (3,), or a stack, shape (..., 3), and keeps the leading
shape. The chain is walked generically from the model's joint axes and offsets, so FK, J and
J-dot all come from the same kinematic description.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamics.errors import InvalidParameterError, UnreachableError
from dynamics.robot import RobotModel

BRANCHES = ("front_up", "front_down", "back_up", "back_down")
AXIS_TOLERANCE = 1e-9  # [m] a point closer than this to the joint-1 axis is "on" it


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis, shape (..., 3); np.cross without its per-call overhead
    (it dominates for the small stacks of single-pose calls)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about a fixed unit axis (Rodrigues).

    axis : ndarray, shape (3,); angle : ndarray, shape (...), [rad] -> shape (..., 3, 3)
    """
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


@dataclass(frozen=True)
class ChainState:
    """World-frame geometry of every link at a stack of poses.

    rotation : shape (..., 3, 3, 3) -- R_i, link i's frame in the base frame
    origin : shape (..., 3, 3), [m] -- joint i's origin
    axis : shape (..., 3, 3) -- joint i's unit axis
    com : shape (..., 3, 3), [m] -- link i's centroid
    tool : shape (..., 3), [m] -- the tool point
    """

    rotation: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    com: np.ndarray
    tool: np.ndarray


def _as_poses(q, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (3,):
        raise InvalidParameterError(
            f"{name} must have shape (3,) or (n, 3), got {q.shape}", [{"field": name}]
        )
    return q


def chain(robot: RobotModel, q) -> ChainState:
    """Walk the chain at poses q, shape (..., 3), [rad]."""
    q = _as_poses(q)
    lead = q.shape[:-1]
    rot = np.broadcast_to(np.eye(3), lead + (3, 3))
    pos = np.zeros(lead + (3,))
    rotations, origins, axes, coms = [], [], [], []
    for i in range(3):
        pos = pos + rot @ robot.joint_offsets[i]
        axes.append(rot @ robot.joint_axes[i])
        rot = rot @ axis_rotation(robot.joint_axes[i], q[..., i])
        origins.append(pos)
        rotations.append(rot)
        coms.append(pos + rot @ robot.com[i])
    tool = pos + rot @ robot.tool_offset
    return ChainState(
        rotation=np.stack(rotations, axis=-3),
        origin=np.stack(origins, axis=-2),
        axis=np.stack(axes, axis=-2),
        com=np.stack(coms, axis=-2),
        tool=tool,
    )


def chain_rows(robot: RobotModel, q) -> ChainState:
    """`chain`'s walk, component-major: the stack's index last, each array contiguous, for
    stacks operated on row by row (Newton-Euler). Equal to `chain` to rounding (tests).

    q : shape (..., 3), [rad], n poses in all -> rotation (3, 3, 3, n), origin, axis,
    com (3, 3, n) (link or joint, xyz, pose), tool (3, n)
    """
    q = _as_poses(q)
    q_rows = q.reshape(-1, 3).T
    n = q_rows.shape[1]
    rot = None  # the base frame
    pos = np.zeros((3, n))
    rotations, origins, axes, coms = [], [], [], []
    for i in range(3):
        ax = robot.joint_axes[i]
        if rot is None:
            pos = pos + robot.joint_offsets[i][:, None]
            axes.append(np.broadcast_to(ax[:, None], (3, n)))
        else:
            pos = pos + np.einsum("abn,b->an", rot, robot.joint_offsets[i])
            axes.append(np.einsum("abn,b->an", rot, ax))
        k = np.array([[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]])
        turn = (np.eye(3)[:, :, None] + np.sin(q_rows[i]) * k[:, :, None]
                + (1.0 - np.cos(q_rows[i])) * (k @ k)[:, :, None])  # Rodrigues, (3, 3, n)
        rot = turn if rot is None else np.einsum("abn,bcn->acn", rot, turn)
        origins.append(pos)
        rotations.append(rot)
        coms.append(pos + np.einsum("abn,b->an", rot, robot.com[i]))
    return ChainState(
        rotation=np.stack(rotations),
        origin=np.stack(origins),
        axis=np.stack(axes),
        com=np.stack(coms),
        tool=pos + np.einsum("abn,b->an", rot, robot.tool_offset),
    )


def fk(robot: RobotModel, q) -> np.ndarray:
    """Tool-point position, shape (..., 3), [m], for q, shape (..., 3), [rad] (Eq. 4)."""
    return chain(robot, q).tool


def jacobian(robot: RobotModel, q) -> np.ndarray:
    """Linear Jacobian of the tool point (Eq. 7), shape (..., 3, 3): column j = z_j x (p - o_j)."""
    st = chain(robot, q)
    cols = cross(st.axis, st.tool[..., None, :] - st.origin)  # (..., joint, xyz)
    return np.swapaxes(cols, -1, -2)


def jacobian_dot(robot: RobotModel, q, qd) -> np.ndarray:
    """Time derivative of the Jacobian along qd, shape (..., 3, 3) (Eq. 8: pdd = J qdd + Jd qd).

    d/dt [z_j x (p - o_j)] = (w_{j-1} x z_j) x (p - o_j) + z_j x (pd - od_j), where w_{j-1} is
    the angular velocity of the link that carries joint j.
    """
    q = _as_poses(q)
    qd = np.broadcast_to(_as_poses(qd, "qd"), q.shape)
    st = chain(robot, q)
    ang = np.cumsum(st.axis * qd[..., :, None], axis=-2)  # w_i, angular velocity of link i
    ang_parent = np.concatenate([np.zeros_like(ang[..., :1, :]), ang[..., :-1, :]], axis=-2)

    # velocity of each joint origin and of the tool: sum over the joints before it
    def point_velocity(point, upto):
        v = np.zeros_like(point)
        for j in range(upto):
            v = v + cross(st.axis[..., j, :], point - st.origin[..., j, :]) * qd[..., j, None]
        return v

    tool_v = point_velocity(st.tool, 3)
    cols = []
    for j in range(3):
        rel = st.tool - st.origin[..., j, :]
        rel_v = tool_v - point_velocity(st.origin[..., j, :], j)
        zdot = cross(ang_parent[..., j, :], st.axis[..., j, :])
        cols.append(cross(zdot, rel) + cross(st.axis[..., j, :], rel_v))
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class IKSolution:
    """Every IK branch of a stack of points.

    q : ndarray, shape (n, 4, 3), [rad] -- branches in BRANCHES order, angles in (-pi, pi]
    reachable : ndarray, shape (n, 4), bool -- inside the reach (joint range not applied)
    on_axis : ndarray, shape (n,), bool -- point on the joint-1 axis (q1 taken from q1_ref)
    branches : tuple of str -- the labels, BRANCHES
    """

    q: np.ndarray
    reachable: np.ndarray
    on_axis: np.ndarray
    branches: tuple[str, ...] = BRANCHES


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into (-pi, pi]."""
    return math.pi - np.mod(math.pi - angle, 2 * math.pi)


def ik_all(robot: RobotModel, p, q1_ref: float = 0.0) -> IKSolution:
    """All four branches for points p, shape (n, 3) or (3,), [m]; no error for unreachable ones.

    Shoulder front: q1 = atan2(y, x); back: q1 + pi. Elbow up: the elbow lies above the
    shoulder-tool line (q3 > 0 in front, q3 < 0 behind). On the joint-1 axis (horizontal distance
    below AXIS_TOLERANCE) q1 is free: front takes q1_ref, back q1_ref + pi.
    """
    p = np.atleast_2d(np.asarray(p, dtype=float))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidParameterError(f"p must have shape (n, 3), got {p.shape}", [{"field": "p"}])
    a1, a2, a3 = robot.lengths
    r = np.hypot(p[:, 0], p[:, 1])
    on_axis = r < AXIS_TOLERANCE
    q1_front = np.where(on_axis, q1_ref, np.arctan2(p[:, 1], p[:, 0]))
    w = -p[:, 2]  # height below the shoulder, so that u = a2 c2 + a3 c23, w = a2 s2 + a3 s23
    qs, ok = [], []
    for shoulder, q1, u in (("front", q1_front, r - a1), ("back", q1_front + math.pi, -r - a1)):
        c3 = (u**2 + w**2 - a2**2 - a3**2) / (2 * a2 * a3)
        inside = np.abs(c3) <= 1.0 + 1e-12
        c3 = np.clip(c3, -1.0, 1.0)
        for elbow in ("up", "down"):
            up_sign = 1.0 if (shoulder == "front") == (elbow == "up") else -1.0
            q3 = up_sign * np.arccos(c3)
            q2 = np.arctan2(w, u) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
            qs.append(np.stack([_wrap(q1), _wrap(q2), _wrap(q3)], axis=-1))
            ok.append(inside)
    return IKSolution(q=np.stack(qs, axis=1), reachable=np.stack(ok, axis=1), on_axis=on_axis)


def ik(robot: RobotModel, p, q1_ref: float = 0.0) -> IKSolution:
    """Like `ik_all`, but raises UnreachableError naming every point outside the reach."""
    sol = ik_all(robot, p, q1_ref)
    bad = np.flatnonzero(~sol.reachable.any(axis=1))
    if bad.size:
        pts = np.atleast_2d(np.asarray(p, dtype=float))
        inner, outer = robot.reach
        shoulder = np.array([robot.lengths[0], 0.0, 0.0])
        first = pts[bad[0]]
        raise UnreachableError(
            f"point {first.tolist()} m is out of reach: its distance from the shoulder must lie "
            f"in [{inner:g}, {outer:g}] m ({bad.size} point(s) out of reach)",
            [
                {
                    "index": int(i),
                    "point": pts[i].tolist(),
                    "reach_m": [inner, outer],
                    "distance_m": float(np.linalg.norm(pts[i] - shoulder)),
                }
                for i in bad
            ],
        )
    return sol
