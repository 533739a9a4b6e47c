"""The vibration map: build against the exact response and RK45, file checks, look-up."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from dynamics import map_build, map_file
from dynamics.errors import InvalidParameterError, MapFileError
from dynamics.impact import Gun
from dynamics.kinematics import fk
from dynamics.reference import rk45_impact_response
from dynamics.response import ImpactResponse, impact_response
from dynamics.robot import paper_robot
from dynamics.vibration_map import (
    FIELDS,
    MapGrid,
    VibrationMap,
    build_map,
    default_map,
)

ROBOT = paper_robot()
SLANTED = Gun(direction=np.array([0.6, 0.48, 0.64]))  # x, y and z components


@pytest.fixture(scope="module")
def coarse() -> VibrationMap:
    """45 deg grid (512 poses), the default gun."""
    return build_map(ROBOT, Gun(), MapGrid.from_step_deg(45.0), workers=1)


@pytest.fixture(scope="module")
def slanted() -> VibrationMap:
    """60 / 30 / 45 deg grid with a push that has components along every base axis."""
    return build_map(ROBOT, SLANTED, MapGrid((6, 12, 8)), workers=1)


@pytest.fixture
def saved(coarse, tmp_path):
    path = tmp_path / "coarse.npz"
    coarse.save(path)
    return path


def _assert_peaks_close(got, want, rtol):
    """Relative to each value, plus 1e-13 of the largest of the same joint: values of no
    physical size (rounding noise of a load that vanishes, e.g. a push along the joint axes)
    only have to be as small."""
    tol = rtol * np.abs(want) + 1e-13 * want.max(axis=0)
    np.testing.assert_array_less(np.abs(got - want), tol)


# -- the build ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fine_theta1() -> VibrationMap:
    """10 deg in theta1 and theta3, 90 deg in theta2 (5184 poses): a grid on which a coarser
    choice of the peaks to refine, or fewer Newton steps, misses peaks."""
    return build_map(ROBOT, Gun(), MapGrid((36, 4, 36)), workers=1)


@pytest.mark.parametrize("which", ["coarse", "slanted", "fine_theta1"])
def test_rebuild_matches_the_exact_response_at_every_grid_pose(which, request):
    vmap = request.getfixturevalue(which)
    q = vmap.grid.poses().reshape(-1, 3)
    exact = impact_response(ROBOT, q, vmap.gun)  # generic path: every pose on its own
    _assert_peaks_close(vmap.peak_deflection.reshape(-1, 3), exact.peak_deflection, 1e-9)
    _assert_peaks_close(
        vmap.peak_tip_deflection.reshape(-1, 1), exact.peak_tip_deflection[:, None], 1e-9
    )
    np.testing.assert_allclose(
        vmap.natural_frequencies_hz.reshape(-1, 3), exact.natural_frequencies_hz, rtol=1e-12
    )


@pytest.mark.parametrize("index", [(1, 3, 2), (4, 7, 5)])
def test_built_peaks_agree_with_rk45(slanted, index):
    q = np.array(index) * slanted.grid.step_rad
    joints, tip = rk45_impact_response(ROBOT, q, SLANTED)
    np.testing.assert_allclose(slanted.peak_deflection[index], joints, rtol=1e-6)
    assert slanted.peak_tip_deflection[index] == pytest.approx(tip, rel=1e-6)


def test_process_pool_gives_the_serial_result(coarse):
    pooled = build_map(ROBOT, Gun(), coarse.grid, workers=2)
    for name in ("natural_frequencies_hz", "peak_deflection", "peak_tip_deflection"):
        np.testing.assert_array_equal(getattr(pooled, name), getattr(coarse, name))


def test_small_chunks_give_the_same_peaks(coarse):
    _, peaks = map_build.grid_response(ROBOT, Gun(), coarse.grid.counts, chunk_bytes=1)
    np.testing.assert_allclose(peaks[..., :3], coarse.peak_deflection, rtol=1e-12, atol=1e-18)


def test_push_along_the_joint_axes_loads_only_joint_1(coarse):
    # theta1 = 90 deg: the default push (1, 0, 0) is along the joint-2/3 axes
    k = 2
    assert coarse.grid.angles(0)[k] == pytest.approx(math.pi / 2)
    assert np.all(coarse.peak_deflection[k, :, :, 1:] == 0.0)
    tool = fk(ROBOT, coarse.grid.poses()[k])
    off_axis = np.hypot(tool[..., 0], tool[..., 1]) > 1e-3  # joint 1 has a lever arm
    assert off_axis.sum() > 30
    assert np.all(coarse.peak_deflection[k, :, :, 0][off_axis] > 1e-5)


def test_progress_reaches_the_total():
    calls = []
    build_map(
        ROBOT, Gun(), MapGrid((2, 4, 4)), workers=1, progress=lambda d, t: calls.append((d, t))
    )
    assert calls[-1] == (32, 32)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


# -- the grid -----------------------------------------------------------------------------------


def test_grid_from_step():
    grid = MapGrid.from_step_deg(10)
    assert grid.counts == (36, 36, 36)
    assert grid.n_poses == 46_656
    np.testing.assert_allclose(grid.step_deg, 10.0)
    assert MapGrid.from_step_deg((60, 30, 45)).counts == (6, 12, 8)


@pytest.mark.parametrize("step", [7.0, 0.0, -10.0, math.nan, 0.05])
def test_grid_step_must_divide_360(step):
    with pytest.raises(InvalidParameterError, match="divide 360"):
        MapGrid.from_step_deg(step)


# -- the file -------------------------------------------------------------------------------------


def test_save_and_load_round_trip(coarse, saved):
    back = VibrationMap.load(saved, robot=ROBOT, gun=Gun())
    for name in ("natural_frequencies_hz", "peak_deflection", "peak_tip_deflection"):
        np.testing.assert_array_equal(getattr(back, name), getattr(coarse, name))
    assert back.grid == coarse.grid
    assert back.robot.to_dict() == ROBOT.to_dict()
    assert back.gun.to_dict() == Gun().to_dict()
    assert back.software_version == map_file.software_version() != ""
    assert back.built_at == coarse.built_at and back.built_at.endswith("+00:00")
    assert back.format_version == map_file.FORMAT_VERSION
    assert saved.stat().st_mode & 0o777 == 0o644  # readable by all, not mkstemp's 0600
    assert list(saved.parent.iterdir()) == [saved]  # no temporary file left behind


def test_missing_file(tmp_path):
    with pytest.raises(MapFileError, match="no such file"):
        VibrationMap.load(tmp_path / "nothing.npz")


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.99])
def test_truncated_file(saved, keep):
    data = saved.read_bytes()
    saved.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(MapFileError, match=r"coarse\.npz.*truncated or corrupt"):
        VibrationMap.load(saved)


def test_corrupt_bytes(saved):
    data = bytearray(saved.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 64):
        data[i] ^= 0xFF
    saved.write_bytes(bytes(data))
    with pytest.raises(MapFileError, match=r"coarse\.npz.*(truncated or corrupt|is corrupt)"):
        VibrationMap.load(saved)


def test_altered_array_fails_its_checksum(saved):
    with np.load(saved) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["peak_tip_deflection"] = entries["peak_tip_deflection"] * (1 + 1e-12)
    np.savez_compressed(saved, **entries)
    with pytest.raises(MapFileError, match="'peak_tip_deflection' does not match its SHA-256"):
        VibrationMap.load(saved)


def _metadata(path):
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}, json.loads(str(npz["metadata"][()]))


def test_newer_format_is_refused(saved):
    entries, meta = _metadata(saved)
    meta["format_version"] = map_file.FORMAT_VERSION + 1
    entries["metadata"] = np.array(json.dumps(meta))
    np.savez_compressed(saved, **entries)
    with pytest.raises(MapFileError, match="format version 2"):
        VibrationMap.load(saved)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"peak_tip_deflection,0.001\n", "not a rivetplan vibration map .not an .npz archive"),
        ("npy", r"not a rivetplan vibration map \(a single \.npy array\)"),
        ("no-metadata", r"not a rivetplan vibration map \(no metadata entry\)"),
        ("other-format", "not a rivetplan vibration map .format marker 'something.else'"),
    ],
)
def test_not_a_map(tmp_path, content, message):
    path = tmp_path / "other.npz"
    if content == "npy":
        with path.open("wb") as fh:
            np.save(fh, np.zeros(3))
    elif content == "no-metadata":
        np.savez(path, peak_tip_deflection=np.zeros(3))
    elif content == "other-format":
        np.savez(path, metadata=np.array(json.dumps({"format": "something.else"})))
    else:
        path.write_bytes(content)
    with pytest.raises(MapFileError, match=message):
        VibrationMap.load(path)


def test_map_of_another_robot_is_refused(saved):
    heavier = replace(ROBOT, masses=np.array([10.0, 25.0, 20.0]), name="heavier")
    with pytest.raises(MapFileError, match=r"built for robot 'fanuc_m20ia_paper'.*masses"):
        VibrationMap.load(saved, robot=heavier)


def test_map_of_another_gun_is_refused(saved):
    with pytest.raises(MapFileError, match=r"another gun .differs in force_n: 1300.0 vs 1000.0"):
        VibrationMap.load(saved, gun=Gun(force_n=1000.0))
    with pytest.raises(MapFileError, match="another gun .differs in direction"):
        VibrationMap.load(saved, gun=Gun(direction=np.array([0.0, 1.0, 0.0])))


def test_same_dynamics_and_same_effective_gun_are_accepted(saved):
    slower = ROBOT.with_limits(ROBOT.limits.scaled(0.5))  # limits do not enter the map
    vmap = VibrationMap.load(saved, robot=slower, gun=Gun(direction=np.array([1.0, 0.0, 0.0])))
    assert vmap.grid.counts == (8, 8, 8)


# -- look-up, statistics, slices -------------------------------------------------------------------


@pytest.mark.parametrize("order", [1, 3])
def test_lookup_at_grid_poses_returns_the_stored_values(coarse, order):
    q = coarse.grid.poses().reshape(-1, 3)
    got = coarse.lookup(q, order=order)
    want = (coarse.peak_deflection, coarse.peak_tip_deflection, coarse.natural_frequencies_hz)
    for g, w in zip(
        (got.peak_deflection, got.peak_tip_deflection, got.natural_frequencies_hz),
        want,
        strict=True,
    ):
        w = w.reshape(g.shape)
        if order == 1:
            np.testing.assert_array_equal(g, w)
        else:
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * w.max())


@pytest.mark.parametrize("order", [1, 3])
def test_lookup_is_periodic(coarse, order):
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 2 * math.pi, (200, 3))
    turns = rng.integers(-3, 4, (200, 3)) * 2 * math.pi
    a, b = coarse.lookup(q, order), coarse.lookup(q + turns, order)
    np.testing.assert_allclose(b.peak_deflection, a.peak_deflection, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.peak_tip_deflection, a.peak_tip_deflection, rtol=1e-9)
    # continuous across the seam at 2 pi
    eps = 1e-9
    seam = coarse.lookup(np.array([[2 * math.pi - eps, 1.0, 2.0], [0.0, 1.0, 2.0]]), order)
    assert seam.peak_tip_deflection[0] == pytest.approx(seam.peak_tip_deflection[1], rel=1e-6)


def test_linear_lookup_stays_within_its_cell(coarse):
    rng = np.random.default_rng(4)
    idx = rng.integers(0, 8, (300, 3))
    frac = rng.uniform(0, 1, (300, 3))
    got = coarse.lookup((idx + frac) * coarse.grid.step_rad).peak_tip_deflection
    corners = np.stack(
        [
            coarse.peak_tip_deflection[tuple(((idx + np.array(c)) % 8).T)]
            for c in np.ndindex(2, 2, 2)
        ]
    )
    assert np.all(got >= corners.min(0) * (1 - 1e-12))
    assert np.all(got <= corners.max(0) * (1 + 1e-12))


def test_cubic_lookup_never_negative(coarse):
    q = np.random.default_rng(5).uniform(-10, 10, (3000, 3))
    got = coarse.lookup(q, order=3)
    assert np.all(got.peak_deflection >= 0) and np.all(got.peak_tip_deflection >= 0)


def test_lookup_shapes_names_and_bad_input(coarse):
    one = coarse.lookup(np.array([0.1, 0.2, 0.3]))
    assert one.peak_deflection.shape == (1, 3) and one.peak_tip_deflection.shape == (1,)
    assert isinstance(one, ImpactResponse)  # stands wherever the exact response does
    assert set(dict(one)) == {"natural_frequencies_hz", "peak_deflection", "peak_tip_deflection"}
    assert one["peak_tip_deflection"] is one.peak_tip_deflection
    with pytest.raises(KeyError, match="the map holds"):
        one["peak_deflection_j1"]
    with pytest.raises(InvalidParameterError):
        coarse.lookup(np.zeros((2, 2, 3)))
    with pytest.raises(InvalidParameterError):
        coarse.lookup(np.array([0.0, math.nan, 0.0]))
    with pytest.raises(InvalidParameterError, match="order must be 1 or 3"):
        coarse.lookup(np.zeros(3), order=2)


def test_statistics_are_the_fields_percentiles(coarse):
    stats = coarse.statistics()
    for name in FIELDS:
        np.testing.assert_allclose(
            stats.values[name], np.percentile(coarse.field(name), stats.percentiles)
        )
        assert np.all(np.diff(stats.values[name]) >= 0)
    assert stats.value("peak_tip_deflection", 90.0) == pytest.approx(
        np.percentile(coarse.peak_tip_deflection, 90)
    )
    with pytest.raises(InvalidParameterError, match="unknown map field"):
        coarse.field("peak_deflection")


def test_slice_at_a_grid_angle_is_the_stored_slice(coarse):
    k = 3
    sl = coarse.slice(coarse.grid.angles(0)[k], "peak_deflection_j2")
    np.testing.assert_array_equal(sl.values, coarse.peak_deflection[k, :, :, 1])
    assert sl.unit == "rad" and sl.values.shape == (8, 8)
    between = coarse.slice(coarse.grid.angles(0)[k] + 0.5 * coarse.grid.step_rad[0], "frequency_1")
    np.testing.assert_allclose(between.values, coarse.natural_frequencies_hz[k, :, :, 0])


# -- the shipped map -------------------------------------------------------------------------------


def test_default_map_is_the_10_degree_map_of_the_default_robot_and_gun():
    vmap = default_map()
    assert vmap is default_map()
    assert vmap.grid.counts == (36, 36, 36)
    assert ROBOT.same_dynamics(vmap.robot)
    idx = np.random.default_rng(6).integers(0, 36, (40, 3))
    exact = impact_response(ROBOT, idx * vmap.grid.step_rad, Gun())
    _assert_peaks_close(vmap.peak_deflection[tuple(idx.T)], exact.peak_deflection, 1e-9)
    _assert_peaks_close(
        vmap.peak_tip_deflection[tuple(idx.T)][:, None], exact.peak_tip_deflection[:, None], 1e-9
    )
