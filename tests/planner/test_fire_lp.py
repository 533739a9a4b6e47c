"""The fine LP (planner/motion/fire_lp.py) against an independent formulation of the same LP."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linprog

from dynamics.robot import paper_robot
from planner.motion import OcpBackend, fire_lp
from planner.motion.ocp_problem import MoveProblem
from planner.motion.ruckig_backend import ruckig_profile
from planner.motion.samples import ringing_hops

ROBOT = paper_robot()


def _problem(req):
    lim = req.limits
    warm = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration, lim.jerk)
    return MoveProblem(replace(OcpBackend(), n_intervals=fire_lp.FINE_INTERVALS), req, warm)


def _reference(problem, t_scaled, weights):
    """The same LP over the knot accelerations a~ (bounded by the acceleration limits) with
    the jerk limits as rows, written out here and solved by scipy's linprog -> the optimum,
    or None where the LP is infeasible."""
    n, nv = problem.n, 3 * (problem.n - 1)
    h = t_scaled / n
    gain, carried = (x[0] for x in problem.modal_map(np.array([t_scaled])))
    a_ub, b_ub = [], []
    for j in range(3):  # |a~_{k+1} - a~_k| <= kappa_j h, a~_0 = a~_n = 0
        for k in range(n):
            row = np.zeros(nv + 3)
            if k < n - 1:
                row[3 * k + j] = 1.0
            if k > 0:
                row[3 * (k - 1) + j] = -1.0
            a_ub += [row, -row]
            b_ub += [problem.kappa[j] * h] * 2
    for i in range(3):  # Re(u z_i) <= cos(pi / D) t_i
        for u in np.exp(-2j * np.pi * np.arange(fire_lp.DIRECTIONS) / fire_lp.DIRECTIONS):
            row = np.zeros(nv + 3)
            row[:nv] = (u * gain[:, i]).real
            row[nv + i] = -math.cos(math.pi / fire_lp.DIRECTIONS)
            a_ub.append(row)
            b_ub.append(-(u * carried[i]).real)
    a_eq, b_eq = np.zeros((6, nv + 3)), np.zeros(6)
    for j in range(3):  # at rest on target
        a_eq[2 * j, j:nv:3] = 1.0
        a_eq[2 * j + 1, j:nv:3] = h**2 * (n - np.arange(1, n))
        b_eq[2 * j + 1] = problem.delta_scaled[j]
    a_max = np.tile(problem.request.limits.acceleration * problem.a_scale, n - 1)
    bounds = [(-a, a) for a in a_max] + [(0, None)] * 3
    res = linprog(np.r_[np.zeros(nv), weights], A_ub=np.array(a_ub), b_ub=b_ub, A_eq=a_eq,
                  b_eq=b_eq, bounds=bounds, method="highs")
    assert res.status in (0, 2)
    return res.fun if res.status == 0 else None


@pytest.mark.parametrize("acc_scale", [1.0, 0.25])
def test_the_lp_in_jerk_variables_has_the_optimum_of_the_knot_acceleration_lp(acc_scale):
    """Jerk as bounded variables, the acceleration rows added only when a move breaks them:
    the same optimum as the LP written over the knot accelerations with jerk rows, and a move
    within every limit. A quarter of the acceleration limit makes the rows join."""
    hops = ringing_hops(ROBOT, 3, seed=11)
    checked = joined = positive = 0
    for req in hops:
        lim = req.limits
        req = replace(req, limits=replace(lim, acceleration=lim.acceleration * acc_scale))
        problem = _problem(req)
        tm, zeta = problem.tm, req.options.zeta
        weights = tm.mode_tip / (tm.omega * math.sqrt(1 - zeta**2))
        for t_scaled in (1.05, 1.2, 1.6, 2.2):
            best = _reference(problem, t_scaled, weights)
            cache, lp = {}, fire_lp._Lp()
            a = fire_lp._solve(problem, t_scaled, weights, cache, lp)
            if best is None:  # infeasible at this time
                assert a is None
                continue
            assert a is not None
            optimum = lp.highs.getInfo().objective_function_value
            assert optimum == pytest.approx(best, rel=1e-6, abs=1e-12)
            full = np.vstack([np.zeros(3), a, np.zeros(3)])
            h = t_scaled / problem.n
            assert np.all(np.abs(np.diff(full, axis=0)) <= problem.kappa * h * (1 + 1e-7) + 1e-9)
            a_max = req.limits.acceleration * problem.a_scale
            assert np.all(np.abs(a) <= a_max * (1 + 1e-7) + 1e-9)
            z = problem.modal_map(np.array([t_scaled]))
            amp = np.abs(z[1][0] + a.ravel() @ z[0][0])
            # the optimum bounds sum_i w_i |z_i| from above, within the projections' slack
            cos = math.cos(math.pi / fire_lp.DIRECTIONS)
            total = float(weights @ amp)
            assert best * cos * (1 - 1e-6) - 1e-12 <= total <= best * (1 + 1e-6) + 1e-12
            joined += cache[t_scaled][1]
            positive += best > 1e-9
            checked += 1
    assert checked >= 6 and positive >= 1  # some times cannot cancel everything
    assert (joined > 0) == (acc_scale < 1.0)  # the acceleration rows joined where needed
