"""The arm: robot model, kinematics, rigid-body dynamics, modes, impacts, responses, map."""
