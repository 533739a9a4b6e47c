"""Pinocchio built from the same parameters: the peer library for cross-checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from dynamics.robot import RobotModel


def pinocchio_model(robot: RobotModel) -> pin.Model:
    model = pin.Model()
    model.gravity.linear = np.array([0.0, 0.0, -robot.gravity])
    joints = (pin.JointModelRZ(), pin.JointModelRY(), pin.JointModelRY())
    parent = 0
    for i, joint in enumerate(joints):
        placement = pin.SE3(np.eye(3), np.array(robot.joint_offsets[i]))
        parent = model.addJoint(parent, joint, placement, f"j{i + 1}")
        inertia = pin.Inertia(robot.masses[i], np.array(robot.com[i]), np.array(robot.inertia[i]))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    return model


def pin_dynamics(robot: RobotModel, q, qd, qdd):
    """(M, H, G, tau, tool position) from Pinocchio at one state."""
    model = pinocchio_model(robot)
    data = model.createData()
    tau = pin.rnea(model, data, q, qd, qdd).copy()
    m = pin.crba(model, data, q).copy()
    m = np.triu(m) + np.triu(m, 1).T
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    h = pin.nonLinearEffects(model, data, q, qd).copy() - g
    pin.forwardKinematics(model, data, q)
    tool = data.oMi[3].act(np.array(robot.tool_offset))
    return m, h, g, tau, tool
