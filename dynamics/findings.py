"""The paper's findings (MODEL.md (i)-(iii)), recomputed from the model, with their numbers.

(i)   Without the impact force, gravity dominates the joint driving torques: along time-optimal
      rest-to-rest moves (ruckig, the default velocity, acceleration and jerk limits; slowed
      uniformly where the torque limit needs it) between random poses of the joint range,
      |G_j| is compared with the rest of the rigid-body torque, |M qdd + H|_j.
(ii)  The impact torque J^T e F0 dominates the total torque: while riveting the arm is at rest,
      so the total is G + J^T e F(t); compared at every grid pose of the map.
(iii) The slices theta1 = 30, 80, 90, 100, 150 deg: cells above the map-wide 90th percentile of
      each joint's peak |delta_j| (and of the tip's), where they lie, and for which push
      directions slices near theta1 = 90 deg have few of them.

`paper_findings` computes them; `format_findings` states them, also where the model disagrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from dynamics.errors import InfeasibleMotionError
from dynamics.kinematics import jacobian
from dynamics.response import impact_response
from dynamics.rigid_body import gravity, inverse_dynamics, mass_matrix
from dynamics.robot import RobotModel
from dynamics.vibration_map import MapGrid, VibrationMap, build_map, default_map

SLICES_DEG = (30.0, 80.0, 90.0, 100.0, 150.0)
LARGE_PERCENTILE = 90.0
QUANTITIES = (
    "peak_deflection_j1",
    "peak_deflection_j2",
    "peak_deflection_j3",
    "peak_tip_deflection",
)
CORNER_HALF_WIDTH_DEG = 45.0  # a cell within this of a corner of the plotted square, both axes
SAMPLES_PER_MOVE = 400


# -- (i) gravity against the rest of the rigid-body torque -------------------------------------


@dataclass(frozen=True, eq=False)
class GravityFinding:
    """Finding (i) over `n_moves` moves; arrays shape (3,) per joint, [N m] unless noted.

    rms_gravity, rms_dynamic : RMS over all move samples of |G_j| and |M qdd + H|_j
    peak_gravity, peak_dynamic : median over moves of each move's max |G_j|, max |M qdd + H|_j
    gravity_share : fraction of samples with |G_j| > |M qdd + H|_j
    slowed_moves : moves slowed uniformly below the time-optimal one to hold the torque limit
    durations : ndarray, shape (n_moves,), [s]
    """

    n_moves: int
    rms_gravity: np.ndarray
    rms_dynamic: np.ndarray
    peak_gravity: np.ndarray
    peak_dynamic: np.ndarray
    gravity_share: np.ndarray
    slowed_moves: int
    durations: np.ndarray

    @property
    def holds(self) -> np.ndarray:
        """Per joint: gravity is the larger part of the torque (RMS over the moves)."""
        return self.rms_gravity > self.rms_dynamic


def rest_to_rest_move(robot: RobotModel, q_from, q_to, n_samples: int = SAMPLES_PER_MOVE):
    """A time-optimal synchronised jerk-limited move (ruckig) at the robot's limits, slowed
    uniformly (t -> k t) just enough that |M qdd + H + G| holds the torque limit.

    q_from, q_to : ndarray, shape (3,), [rad]
    -> t (m,) [s], q (m, 3) [rad], qd (m, 3) [rad/s], qdd (m, 3) [rad/s^2], slowdown k >= 1
    """
    lim = robot.limits
    q_from, q_to = [float(x) for x in q_from], [float(x) for x in q_to]
    inp = InputParameter(3)
    inp.current_position, inp.target_position = q_from, q_to
    inp.max_velocity, inp.max_acceleration = list(lim.velocity), list(lim.acceleration)
    inp.max_jerk = list(lim.jerk)
    traj = Trajectory(3)
    result = Ruckig(3).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise InfeasibleMotionError(
            f"ruckig found no move ({result}) from {q_from} to {q_to} rad",
            [{"q_from": q_from, "q_to": q_to, "result": str(result)}],
        )
    t = np.linspace(0.0, traj.duration, n_samples)
    state = np.array([np.concatenate(traj.at_time(float(x))) for x in t])
    q, qd, qdd = state[:, :3], state[:, 3:6], state[:, 6:]
    g = gravity(robot, q)
    dyn = inverse_dynamics(robot, q, qd, qdd) - g  # scales as 1/k^2 when slowed by k

    def ratio(k):
        return float((np.abs(g + dyn / k**2) / lim.torque).max())

    k = 1.0
    if ratio(1.0) > 1.0:
        if float((np.abs(g) / lim.torque).max()) >= 1.0:
            raise InfeasibleMotionError(
                f"gravity alone passes the torque limit along the move from {q_from} to {q_to} rad",
                [{"q_from": q_from, "q_to": q_to}],
            )
        hi = 2.0
        while ratio(hi) > 1.0:
            hi *= 2.0
        lo = hi / 2.0 if hi > 2.0 else 1.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ratio(mid) > 1.0 else (lo, mid)
        k = hi
    return t * k, q, qd / k, qdd / k**2, k


def gravity_finding(robot: RobotModel, n_moves: int = 20, seed: int = 0) -> GravityFinding:
    """Finding (i) on `n_moves` moves between uniformly random poses of the joint range."""
    rng = np.random.default_rng(seed)
    g_all, d_all, pg, pd, durations, slowed = [], [], [], [], [], 0
    for _ in range(n_moves):
        a, b = rng.uniform(robot.joint_min, robot.joint_max, (2, 3))
        t, q, qd, qdd, k = rest_to_rest_move(robot, a, b)
        g = np.abs(gravity(robot, q))
        d = np.abs(inverse_dynamics(robot, q, qd, qdd) - gravity(robot, q))
        g_all.append(g)
        d_all.append(d)
        pg.append(g.max(0))
        pd.append(d.max(0))
        durations.append(t[-1])
        slowed += k > 1.0
    g, d = np.concatenate(g_all), np.concatenate(d_all)
    return GravityFinding(
        n_moves=n_moves,
        rms_gravity=np.sqrt((g**2).mean(0)),
        rms_dynamic=np.sqrt((d**2).mean(0)),
        peak_gravity=np.median(pg, axis=0),
        peak_dynamic=np.median(pd, axis=0),
        gravity_share=(g > d).mean(0),
        slowed_moves=int(slowed),
        durations=np.array(durations),
    )


# -- (ii) impact torque against gravity while riveting ----------------------------------------


@dataclass(frozen=True, eq=False)
class ImpactTorqueFinding:
    """Finding (ii) over the map's grid poses; arrays shape (3,) per joint.

    median_impact, median_gravity : median |J^T e F0|_j and |G_j| [N m]
    impact_share : fraction of poses with |J^T e F0|_j > |G_j|
    median_impact_fraction : median of |J^T e F0|_j / (|J^T e F0|_j + |G_j|)
    median_spring : median K_j max|delta_j| [N m], the torque the joint spring carries
    median_spring_ratio : median of K_j max|delta_j| / |J^T e F0|_j where the latter exceeds
        1 N m (dynamic amplification of the impact torque in the joint spring)
    spring_share : fraction of poses with K_j max|delta_j| > |G_j|
    force_n : float, [N]; direction : ndarray, shape (3,)
    """

    median_impact: np.ndarray
    median_gravity: np.ndarray
    impact_share: np.ndarray
    median_impact_fraction: np.ndarray
    median_spring: np.ndarray
    median_spring_ratio: np.ndarray
    spring_share: np.ndarray
    force_n: float
    direction: np.ndarray

    @property
    def holds(self) -> np.ndarray:
        """Per joint: the impact torque exceeds gravity at most poses."""
        return self.impact_share > 0.5


def impact_torque(robot: RobotModel, q, direction, force_n: float) -> np.ndarray:
    """Peak impact torque J^T e F0, shape (n, 3), [N m], at poses q (n, 3) [rad]."""
    return np.einsum("nij,i->nj", jacobian(robot, q), np.asarray(direction, float)) * force_n


def impact_torque_finding(vmap: VibrationMap) -> ImpactTorqueFinding:
    q = vmap.grid.poses().reshape(-1, 3)
    e = vmap.gun.push_direction()
    imp = np.abs(impact_torque(vmap.robot, q, e, vmap.gun.force_n))
    g = np.abs(gravity(vmap.robot, q))
    spring = vmap.robot.stiffness * vmap.peak_deflection.reshape(-1, 3)
    loaded = imp > 1.0
    ratio = [np.median(spring[loaded[:, j], j] / imp[loaded[:, j], j]) for j in range(3)]
    total = imp + g
    return ImpactTorqueFinding(
        median_impact=np.median(imp, 0),
        median_gravity=np.median(g, 0),
        impact_share=(imp > g).mean(0),
        median_impact_fraction=np.median(
            np.where(total > 0, imp / np.where(total > 0, total, 1), 0), 0
        ),
        median_spring=np.median(spring, 0),
        median_spring_ratio=np.array(ratio),
        spring_share=(spring > g).mean(0),
        force_n=vmap.gun.force_n,
        direction=e,
    )


# -- (iii) the slices ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SliceCounts:
    """Cells of each theta1 slice above each quantity's map-wide LARGE_PERCENTILE.

    direction : ndarray, shape (3,) -- the push direction of the map counted
    theta1_deg : tuple of float, [deg]; cells : int -- cells per slice
    thresholds : dict quantity -> float (rad or m); counts : dict quantity -> ndarray (k,) int
    corner_share : dict quantity -> ndarray (k, 2): share of the large cells within
        CORNER_HALF_WIDTH_DEG of a corner of the theta2-theta3 square, for axes over
        [0, 360) and over [-180, 180) (each corner region covers `corner_area` of the plane)
    folded_share, stretched_share : dict quantity -> ndarray (k,): share with theta3 within
        30 deg of 180 deg (elbow folded back) and of 0 deg (arm stretched)
    upright_share : dict quantity -> ndarray (k,): share with theta2 within 30 deg of 90 or
        270 deg (link 2 vertical)
    corner_area, band_area : float -- share of the plane of one corner region and of one
        theta3 band (the theta2 band covers twice band_area)
    """

    direction: np.ndarray
    theta1_deg: tuple[float, ...]
    cells: int
    thresholds: dict[str, float]
    counts: dict[str, np.ndarray]
    corner_share: dict[str, np.ndarray]
    folded_share: dict[str, np.ndarray]
    stretched_share: dict[str, np.ndarray]
    upright_share: dict[str, np.ndarray]
    corner_area: float
    band_area: float


def slice_counts(vmap: VibrationMap, theta1_deg=SLICES_DEG, shift_deg: float = 0.0) -> SliceCounts:
    """Finding (iii)'s counts on `vmap`; with shift_deg the slices theta1 - shift_deg are
    counted (the map of a push direction turned by shift_deg about Z, see `turned_direction`)."""
    t2, t3 = np.meshgrid(
        vmap.grid.step_deg[1] * np.arange(vmap.grid.counts[1]),
        vmap.grid.step_deg[2] * np.arange(vmap.grid.counts[2]),
        indexing="ij",
    )
    h = CORNER_HALF_WIDTH_DEG
    corner_0 = (_circ(t2, 0) < h) & (_circ(t3, 0) < h)
    corner_180 = (_circ(t2, 180) < h) & (_circ(t3, 180) < h)
    folded, stretched = _circ(t3, 180) <= 30, _circ(t3, 0) <= 30
    upright = (_circ(t2, 90) <= 30) | (_circ(t2, 270) <= 30)
    thresholds, counts, corners, fold, stretch, up = {}, {}, {}, {}, {}, {}
    for name in QUANTITIES:
        field = vmap.field(name)
        thr = float(np.percentile(field, LARGE_PERCENTILE))
        big = np.stack(
            [vmap.slice(math.radians(a - shift_deg), name).values > thr for a in theta1_deg]
        )
        n = big.sum(axis=(1, 2))
        share = lambda region, big=big, n=n: (big & region).sum(axis=(1, 2)) / np.maximum(n, 1)  # noqa: E731
        thresholds[name], counts[name] = thr, n
        corners[name] = np.stack([share(corner_0), share(corner_180)], -1)
        fold[name], stretch[name] = share(folded), share(stretched)
        up[name] = share(upright)
    d = vmap.gun.push_direction()
    return SliceCounts(
        direction=turned_direction(d, shift_deg),
        theta1_deg=tuple(float(a) for a in theta1_deg),
        cells=int(t2.size),
        thresholds=thresholds,
        counts=counts,
        corner_share=corners,
        folded_share=fold,
        stretched_share=stretch,
        upright_share=up,
        corner_area=float(corner_0.mean()),
        band_area=float(folded.mean()),
    )


def turned_direction(direction, angle_deg: float) -> np.ndarray:
    """Rz(angle) direction, shape (3,). The map of Rz(a) e at theta1 is that of e at theta1 - a."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x, y, z = direction
    return np.round(np.array([c * x - s * y, s * x + c * y, z]), 15) + 0.0


def _circ(a, centre):
    return np.abs((a - centre + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True, eq=False)
class SliceFinding:
    """Finding (iii): the default direction, the same map turned 90 deg, and a vertical push.

    along_x, along_y, along_z : SliceCounts of the pushes e, Rz(90 deg) e (None unless the
        theta1 grid has a point every 90 deg) and +Z
    turn_check : float -- max relative difference, at sampled grid poses, between the exact
        response to Rz(90 deg) e and the map of e read at theta1 - 90 deg (the symmetry used)
    block_coupling : float -- max |M_1j| / M_11, j = 2, 3, over the grid (joint 1 decoupled)
    cos_scaling : float -- max relative deviation of peak |delta_2,3|(theta1) from
        |cos(theta1)| peak |delta_2,3|(0) over the map (joints 2, 3 see e's in-plane part only)
    """

    along_x: SliceCounts
    along_y: SliceCounts | None
    along_z: SliceCounts
    turn_check: float
    block_coupling: float
    cos_scaling: float


def slice_finding(vmap: VibrationMap, sample: int = 200, seed: int = 0) -> SliceFinding:
    robot, gun, grid = vmap.robot, vmap.gun, vmap.grid
    e = gun.push_direction()
    rng = np.random.default_rng(seed)
    quarter = grid.counts[0] // 4
    turn_check = math.nan
    if grid.counts[0] % 4 == 0:  # theta1 - 90 deg is a grid angle
        idx = rng.integers(0, grid.counts, (sample, 3))
        q = idx * grid.step_rad
        exact = impact_response(robot, q, gun, direction=turned_direction(e, 90.0))
        back = (idx[:, 0] - quarter) % grid.counts[0]
        stored = vmap.peak_deflection[back, idx[:, 1], idx[:, 2]]
        scale = np.maximum(exact.peak_deflection.max(1, keepdims=True), 1e-300)
        turn_check = float((np.abs(stored - exact.peak_deflection) / scale).max())
    vertical = build_map(
        robot, replace(gun, direction=(0.0, 0.0, 1.0)), MapGrid((1,) + grid.counts[1:]), workers=1
    )
    m = mass_matrix(robot, grid.poses()[0].reshape(-1, 3))
    coupling = float((np.abs(m[:, 0, 1:]).max(1) / m[:, 0, 0]).max())
    return SliceFinding(
        along_x=slice_counts(vmap),
        along_y=slice_counts(vmap, shift_deg=90.0) if grid.counts[0] % 4 == 0 else None,
        along_z=slice_counts(vertical),
        turn_check=turn_check,
        block_coupling=coupling,
        cos_scaling=_cos_scaling(vmap),
    )


def _cos_scaling(vmap: VibrationMap) -> float:
    """How far peak |delta_2,3| is from |cos(theta1 - phi)| times its largest-load value."""
    e = vmap.gun.push_direction()
    phi = math.atan2(e[1], e[0])
    horizontal = math.hypot(e[0], e[1])
    if horizontal < 1e-12 or abs(e[2]) > 1e-12:
        return math.nan  # the scaling is for horizontal pushes
    c = np.abs(np.cos(vmap.grid.angles(0) - phi))[:, None, None, None]
    i0 = int(np.argmax(c[:, 0, 0, 0]))
    ref = vmap.peak_deflection[i0 : i0 + 1, :, :, 1:] / c[i0]
    dev = np.abs(vmap.peak_deflection[..., 1:] - c * ref) / np.maximum(ref.max(), 1e-300)
    return float(dev.max())


# -- all three --------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Findings:
    gravity: GravityFinding
    impact: ImpactTorqueFinding
    slices: SliceFinding


def paper_findings(vmap: VibrationMap | None = None, n_moves: int = 20, seed: int = 0) -> Findings:
    """Findings (i)-(iii) for the map's robot and gun (default: the shipped map)."""
    vmap = vmap or default_map()
    return Findings(
        gravity=gravity_finding(vmap.robot, n_moves, seed),
        impact=impact_torque_finding(vmap),
        slices=slice_finding(vmap, seed=seed),
    )


# -- the statements -----------------------------------------------------------------------------


def _row(label: str, values, fmt: str) -> str:
    return f"    {label:<40}" + "".join(format(v, fmt).rjust(10) for v in values)


def _direction(d) -> str:
    return "(" + ", ".join(f"{x:g}" for x in np.round(d, 3) + 0.0) + ")"


def _joints(mask) -> str:
    names = [f"{j + 1}" for j in range(3) if mask[j]]
    if not names:
        return "no joint"
    return ("joint " if len(names) == 1 else "joints ") + ", ".join(names)


def _holds(mask, why: str) -> str:
    text = f"  -> holds for {_joints(mask)} ({why})"
    return text + (f"; not for {_joints(~mask)}." if not np.all(mask) else ".")


def few_near_90(counts: np.ndarray, theta1_deg) -> bool:
    """Slices within 10 deg of 90 deg have at most a quarter of the large cells (on average)
    of the others, and the others have some."""
    near = np.array([abs(a - 90.0) <= 10.0 for a in theta1_deg])
    far = counts[~near].mean() if (~near).any() else 0.0
    return bool(far > 0 and counts[near].mean() <= 0.25 * far)


def format_findings(f: Findings) -> str:
    """The three findings stated, checked, with the numbers behind them (plain text)."""
    g, i, s = f.gravity, f.impact, f.slices
    out = ["Finding (i): without the impact force, gravity dominates the joint driving torques."]
    out.append(
        f"  {g.n_moves} time-optimal rest-to-rest moves between random poses (ruckig at the "
        f"default velocity/acceleration/jerk limits, {g.slowed_moves} slowed uniformly to hold "
        f"the torque limit), {g.durations.min():.2f}-{g.durations.max():.2f} s long"
    )
    out.append(_row("joint", (1, 2, 3), "d"))
    out.append(_row("RMS |G| [N m]", g.rms_gravity, ".1f"))
    out.append(_row("RMS |M qdd + H| [N m]", g.rms_dynamic, ".1f"))
    out.append(_row("median of peak |G| [N m]", g.peak_gravity, ".1f"))
    out.append(_row("median of peak |M qdd + H| [N m]", g.peak_dynamic, ".1f"))
    out.append(_row("samples with |G| > |M qdd + H| [%]", 100 * g.gravity_share, ".0f"))
    out.append(_holds(g.holds, "gravity the larger part of the torque, by RMS over the moves"))
    if not g.holds[0] and g.rms_gravity[0] == 0:
        out.append(
            "     The model disagrees with the paper for joint 1: its axis is vertical, so G_1 = 0"
            " at every pose and its driving torque is all inertial."
        )
    peaks = (g.peak_dynamic > g.peak_gravity) & (g.rms_gravity > 0)
    if np.any(peaks):
        out.append(
            f"     At the peaks of a move the inertial part exceeds gravity for "
            f"{_joints(peaks)} (median over moves): gravity dominates on average, not at "
            "every instant."
        )

    out.append("")
    out.append("Finding (ii): the impact torque J^T e F dominates the total torque.")
    out.append(
        f"  every grid pose of the map, F0 = {i.force_n:g} N along {_direction(i.direction)}; "
        "while riveting the arm is at rest, so the total is G + J^T e F(t)"
    )
    out.append(_row("joint", (1, 2, 3), "d"))
    out.append(_row("median |J^T e F0| [N m]", i.median_impact, ".1f"))
    out.append(_row("median |G| [N m]", i.median_gravity, ".1f"))
    out.append(_row("poses with |J^T e F0| > |G| [%]", 100 * i.impact_share, ".0f"))
    out.append(_row("median |J^T e F0| / (|J^T e F0|+|G|)", i.median_impact_fraction, ".2f"))
    out.append(_row("median K max|delta| [N m]", i.median_spring, ".1f"))
    out.append(_row("median K max|delta| / |J^T e F0|", i.median_spring_ratio, ".2f"))
    out.append(_row("poses with K max|delta| > |G| [%]", 100 * i.spring_share, ".0f"))
    out.append(_holds(i.holds, "the quasi-static impact torque above gravity at most poses"))
    weaker = i.spring_share <= 0.5
    out.append(
        "     The joint springs carry K max|delta|, "
        + ("less than" if np.all(i.median_spring_ratio < 1) else "not the same as")
        + " J^T e F0: the pulses are short against the arm's periods. "
        + (
            f"Measured by that torque the impact dominates gravity only for "
            f"{_joints(~weaker)}: the model qualifies the paper's finding for {_joints(weaker)}."
            if np.any(weaker)
            else "Measured by it too the impact dominates gravity."
        )
    )

    out.append("")
    out.append(
        "Finding (iii): in the slices theta1 = 30, 80, 90, 100, 150 deg the large values lie at "
        "the corners of the theta2-theta3 plane; slices near theta1 = 90 deg have few of them."
    )
    out.append(
        f"  'large': above the map-wide {LARGE_PERCENTILE:g}th percentile of the quantity; "
        f"counts of {s.along_x.cells} cells per slice"
    )
    cases = [(s.along_x, "the map's gun")]
    if s.along_y is not None:
        cases.append((s.along_y, "the map turned 90 deg about Z"))
    cases.append((s.along_z, "a vertical push, theta1-invariant"))
    labels = {
        "peak_deflection_j1": "joint 1",
        "peak_deflection_j2": "joint 2",
        "peak_deflection_j3": "joint 3",
        "peak_tip_deflection": "tip",
    }
    for counts, what in cases:
        out.append(f"  push along {_direction(counts.direction)} ({what}):")
        out.append(_row("theta1 [deg]", counts.theta1_deg, "g"))
        verdicts = []
        for name in QUANTITIES:
            thr = counts.thresholds[name]
            unit = "mm" if name == "peak_tip_deflection" else "mrad"
            out.append(_row(f"{labels[name]} (> {thr * 1e3:.3g} {unit})", counts.counts[name], "d"))
            if few_near_90(counts.counts[name], counts.theta1_deg):
                verdicts.append(labels[name])
        out.append(
            "    -> few large values near theta1 = 90 deg for: "
            + (", ".join(verdicts) if verdicts else "none")
        )
    x = s.along_x
    regions = ("corners 0..360", "corners +-180", "th3~180", "th3~0", "th2~90/270")
    out.append(
        f"  where the large cells lie, push along {_direction(x.direction)}: % of them in each "
        "region, mean over the slices that have any (regions within 45 deg of a corner of the "
        "square in both angles, or within 30 deg of the angle named)"
    )
    out.append("    " + "".ljust(40) + "".join(r.rjust(15) for r in regions))
    area = (x.corner_area, x.corner_area, x.band_area, x.band_area, 2 * x.band_area)
    out.append("    " + "share of the plane".ljust(40) + "".join(f"{100 * a:15.0f}" for a in area))
    where = {}
    for name in QUANTITIES:
        has = x.counts[name] > 0
        if not has.any():
            continue
        shares = np.stack(
            [
                x.corner_share[name][:, 0],
                x.corner_share[name][:, 1],
                x.folded_share[name],
                x.stretched_share[name],
                x.upright_share[name],
            ]
        )[:, has].mean(axis=1)
        where[name] = shares
        out.append("    " + labels[name].ljust(40) + "".join(f"{100 * v:15.0f}" for v in shares))
    corner = max(float(max(v[0], v[1])) for v in where.values()) if where else 0.0
    densest = {
        labels[n]: regions[2 + int(np.argmax(v[2:] / np.array(area[2:])))] for n, v in where.items()
    }
    out.append(
        "  -> corners: "
        + (
            "the large values concentrate at the corners"
            if corner > 2 * x.corner_area
            else f"not reproduced: at most {100 * corner:.0f}% of a quantity's large cells lie "
            f"at the corners ({100 * x.corner_area:.0f}% of the plane)"
        )
        + "; densest region (share over area): "
        + ", ".join(f"{k} {v}" for k, v in densest.items())
        + " (th3~180: elbow folded back; th3~0: arm stretched; th2~90/270: link 2 vertical)"
    )
    out.append(
        f"  mechanism: joint 1 is decoupled from joints 2-3 (max |M_1j|/M_11 = "
        f"{s.block_coupling:.1e}), so joints 2-3 feel only the push component in the arm's "
        "plane and joint 1 only the one across it; peak |delta_2,3| follows |cos(theta1 - "
        f"push azimuth)| to {s.cos_scaling:.1e} (relative to its largest value)."
    )
    if s.along_y is not None:
        out.append(
            "  the turned map equals the exact response to the turned push to "
            f"{s.turn_check:.1e} (relative, at sampled grid poses)."
        )
    summary = []
    for counts, _ in cases:
        few = [labels[n] for n in QUANTITIES if few_near_90(counts.counts[n], counts.theta1_deg)]
        summary.append(f"push {_direction(counts.direction)}: {', '.join(few) or 'no quantity'}")
    out.append(
        "  -> 'few large values near theta1 = 90 deg' (near-90 slices with at most a quarter of "
        "the others' large cells) holds for " + "; ".join(summary) + "."
    )
    return "\n".join(out)
