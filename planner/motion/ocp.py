"""The vibration-aware OCP: trade a little move time for an arm that arrives settled.

Jerk is the control of a triple integrator per joint on N equal intervals of free length
(`ocp_model`: the knot accelerations are the unknowns, jerk their differences). Every limit is
a constraint: jerk and acceleration exactly, velocity exactly between the knots, torque at the
knots and interval midpoints (with a margin) through the CasADi rigid-body dynamics, the joint
range at the knots. The residual tip amplitude at arrival (modes at the target pose, MODEL.md)
is bounded by `residual_fraction` of the settle tolerance (a hard bound with a priced slack, so
that the NLP stays feasible), and the objective is

    T + w_vib E / E_tol + w_jerk int (j / j_max)^2 dt  (+ the slack's price)

(E the residual modal energy at arrival, E_tol the energy of a first-mode residual at the
tolerance). The NLP variants are built once per robot and grid size and cached per process;
each move only changes their parameters and bounds. The warm start is ruckig's time-optimal
move on the grid, slowed to the smallest time at which the least change of its jerk gives an
exact, residual-free arrival within the limits.

Torque and joint range are added lazily (`ocp_problem.MoveProblem.solve_lazy_torque`): most
moves never come near them, and their rows are most of the cost. After IPOPT the jerks are
projected (least change) onto the exact arrival state, so the move ends at rest on the target
to rounding, and the result goes through the validator. If IPOPT fails (after a retry with
other options), or no stage's move holds the limits, the backend falls back to ruckig
(torque-safe by time scaling) and the move's status says why ("ocp_fallback (...)").

A robust move (`MoveRequest.band`) bounds the residual in the band's edge models too
(`ocp_model`'s n_models, `band_models`), each from its own departure state, and falls back to
ZVD on modes 1 and 2 rather than ruckig. A nominal move that still waits over 50 ms for a
ringing (a mode too fast for the 16 intervals: mode 3 near the blows' second harmonic) is
refined on a finer grid by linear programming (`fire_lp`) when that fires sooner; the LP runs
before the validator sees the NLP's move, which is never validated when the LP's fires sooner.

When ruckig's own move already satisfies the residual bound and its objective exceeds the
smallest possible one (T >= ruckig's time) by less than `skip_gap` of its time, it is optimal to
within that gap and is returned as is (status "warm_start_optimal").
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

from dynamics.compiled_code import is_compiled, load_function
from dynamics.errors import RivetplanError
from dynamics.rigid_body import compiled_functions
from dynamics.robot import RobotModel
from planner.motion import compiled, ocp_model
from planner.motion.base import begin, finish, infeasible
from planner.motion.fire_lp import fire_sooner
from planner.motion.move import Move
from planner.motion.ocp_problem import (  # noqa: F401 -- re-exported for callers and tests
    _MODELS,
    SMOOTHING,
    TORQUE_MODES,
    MoveProblem,
    compiled_variant,
    get_model,
    integrate,
    project_terminal,
)
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import RuckigBackend, ruckig_profile
from planner.motion.shaping import ZvdBackend

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class OcpBackend:
    """The OCP backend. Holds only its configuration: picklable; the solvers are per process.

    n_intervals : int -- grid size N
    torque_margin : float -- torque limits are enforced at the knots this far (relative) below
        the limit, so that the dense samples between knots hold them
    skip_gap : float -- see the module docstring
    ipopt : tuple of (name, value) -- IPOPT options over the defaults of `ocp_model.build`
    retry_ipopt : tuple of (name, value) -- the options of a second try when IPOPT fails
        (the exact Hessian of the torque rows, the jerk limit as two linear rows, MUMPS with
        IPOPT's default scaling and refinement), before falling back to ruckig
    robust_ipopt : tuple of (name, value) -- options added for a robust move (a band's
        models): their residual rows are nearly parallel, and IPOPT's adaptive barrier with
        the probing oracle converges where the monotone one crawls (bench/ready_to_fire.py's
        ocp_robust: 2 of 20 jumps fall back with it, 5 with the monotone barrier), and MUMPS
        with IPOPT's default scaling and refinement
    fire_lp : bool -- a move that waits for a ringing is refined on a finer grid by linear
        programming when that fires sooner (`fire_lp`)
    robust_fallback : the robust move's fallback: ZVD on modes 1 and 2 (input shaping is
        robust by construction), where a nominal move falls back to ruckig
    """

    n_intervals: int = 16
    torque_margin: float = 0.02
    skip_gap: float = 2e-3
    name: str = "ocp"
    ipopt: tuple = ()
    retry_ipopt: tuple = (("exact_torque_hessian", True), ("two_row_jerk", True),
                          *ocp_model.MUMPS_CAREFUL)
    robust_ipopt: tuple = (("ipopt.mu_strategy", "adaptive"), ("ipopt.mu_oracle", "probing"),
                           ("ipopt.max_iter", 500), *ocp_model.MUMPS_CAREFUL)
    fire_lp: bool = True
    fallback: RuckigBackend = field(default_factory=RuckigBackend)
    robust_fallback: ZvdBackend = field(default_factory=lambda: ZvdBackend(kind="zvd_two"))

    def prepare(self, robot: RobotModel) -> None:
        """Build (or fetch) every NLP variant for this robot now, e.g. in a worker's
        initialiser, so that no move pays for a build."""
        for velocity in (False, True):
            for torque in TORQUE_MODES:
                for opts in (self.ipopt, self.ipopt + self.retry_ipopt):
                    get_model(robot, self.n_intervals, velocity, torque, opts)

    def compiled_variants(self) -> list[tuple[bool, str]]:
        """(velocity rows, torque mode) of the NLPs that load a compiled library when there
        is one (`ocp_problem.compiled_variant`)."""
        return [(v, t) for v in (False, True) for t in TORQUE_MODES
                if compiled_variant(t, self.ipopt)]

    def compiled_summary(self, robot: RobotModel) -> str:
        """One line for benches and logs: how many of `compiled_variants` and of the
        rigid-body functions (`dynamics.rigid_body.compiled_functions`) load a library."""
        done = sum(compiled.is_compiled(get_model(robot, self.n_intervals, v, t, self.ipopt).solver)
                   for v, t in self.compiled_variants())
        fns = compiled_functions(robot)
        loaded = sum(is_compiled(load_function(fn)) for fn in fns)
        return (f"OCP NLPs compiled: {done} of {len(self.compiled_variants())}, rigid-body "
                f"functions {loaded} of {len(fns)} ({compiled.solver_dir()})")

    def compile(self, robot: RobotModel, directory=None, jobs: int = 1) -> list[tuple]:
        """Compile every NLP of `compiled_variants` into the solver directory (those already
        there are kept; `planner.motion.compiled`), `jobs` gcc at once;
        -> [(velocity, torque, library path)]."""
        from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415 -- this use only

        solvers = [(v, t, get_model(robot, self.n_intervals, v, t, self.ipopt,
                                    interpreted=True).solver)
                   for v, t in self.compiled_variants()]
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:  # gcc runs outside the GIL
            paths = list(pool.map(lambda s: compiled.compile_solver(s[2], directory), solvers))
        _MODELS.clear()  # built again on next use, from the libraries
        return [(v, t, path) for (v, t, _), path in zip(solvers, paths, strict=True)]

    def plan(self, request: MoveRequest) -> Move:
        started, rest = begin(request, self.name)
        if rest is not None:
            return rest
        lim = request.limits
        try:
            warm = ruckig_profile(request.current_q, request.target_q, lim.velocity,
                                  lim.acceleration, lim.jerk)
        except ValueError as exc:
            raise infeasible(request, self.name, f"warm start: {exc}") from exc
        robust = request.band is not None
        problem = MoveProblem(replace(self, ipopt=self.ipopt + self.robust_ipopt) if robust
                              else self, request, warm)
        gap = problem.warm_start_gap()
        if gap is not None:
            try:
                return problem.band_info(finish(request, warm, self.name, "warm_start_optimal",
                                                started, {"objective_gap": gap}, problem.tm))
            except RivetplanError:
                pass  # e.g. ruckig breaks a torque limit: solve the OCP
        def refine(move: Move) -> Move | None:  # the fine LP's move, if it fires sooner
            fine = fire_sooner(self, move, started, warm, problem.tm)
            return None if fine is move else fine

        try:
            return problem.solve_lazy_torque(started, refine if self.fire_lp and not robust
                                             else None)
        except RivetplanError as exc:
            reason = exc.message
        fallback = self.robust_fallback if robust else self.fallback
        move = fallback.plan(request)
        logger.warning("ocp fell back to %s: %s; request %s", fallback.name, reason,
                       request.to_json())
        return problem.band_info(Move(
            request=move.request,
            profile=move.profile,
            backend=fallback.name,
            status=f"ocp_fallback ({reason}); {fallback.name} {move.status}",
            residual=move.residual,
            solve_time_s=time.perf_counter() - started,
            info={**move.info, "ocp_failure": reason},
        ))
