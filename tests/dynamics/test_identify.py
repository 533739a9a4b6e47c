"""Modal fit per record and calibration: truths the fit is not told, recovered; a tool mass
against the independent point-mass term m J^T J; rank deficiency flagged; no mode refused."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.identify import calibrate, with_tool_mass
from dynamics.identify_poses import ACCEPTANCE_POSES, acceptance_records, pose_conditioning
from dynamics.kinematics import jacobian
from dynamics.modal import modal_analysis
from dynamics.modal_fit import NoModeError, fit_record
from dynamics.rigid_body import mass_matrix
from dynamics.ring_down import Excitation, RingDownRecord, simulate_record
from dynamics.robot import paper_robot

BASE = paper_robot()
Q = ACCEPTANCE_POSES[0]
E = np.array([1.0, 0.0, -1.0]) / np.sqrt(2)


def truth(seed):
    rng = np.random.default_rng(seed)
    return replace(BASE, stiffness=BASE.stiffness * rng.uniform(0.75, 1.25, 3)), \
        float(rng.uniform(0.01, 0.04)), rng


@pytest.mark.parametrize("kind", ["blows", "tap"])
def test_noise_free_record_fits_exactly(kind):
    robot, zeta, _ = truth(1)
    rec = simulate_record(robot, Q, zeta, excitation=Excitation(kind=kind, direction=E),
                          snr_db=None)
    fit = fit_record(rec)
    f = modal_analysis(robot, Q).frequencies_hz
    np.testing.assert_allclose(fit.frequencies_hz, f, rtol=1e-6)
    np.testing.assert_allclose(fit.damping_ratios, zeta, rtol=1e-4)


def test_noisy_record_fit_is_within_its_uncertainty():
    robot, zeta, rng = truth(2)
    rec = simulate_record(robot, Q, zeta, excitation=Excitation(direction=E), rng=rng)
    fit = fit_record(rec)
    f = modal_analysis(robot, Q).frequencies_hz
    assert fit.n_modes == 3
    assert np.all(np.abs(fit.frequencies_hz - f) < 5 * fit.frequency_sigma_hz)
    assert np.all(np.abs(fit.damping_ratios - zeta) < 5 * fit.damping_sigma)
    assert fit.snr_db == pytest.approx(30.0, abs=1.0)


def test_pure_noise_has_no_mode():
    rng = np.random.default_rng(0)
    rec = RingDownRecord("noise", Q, 1000.0, rng.normal(size=(2000, 3)),
                         excitation=Excitation(kind="tap"))
    with pytest.raises(NoModeError, match="record 'noise': no mode found") as err:
        fit_record(rec)
    assert err.value.details == [{"record": "noise", "field": "samples_m_s2"}]


@pytest.mark.parametrize("seed", [11, 12])
def test_calibration_recovers_an_untold_truth(seed):
    robot, zeta, rng = truth(seed)
    cal = calibrate(acceptance_records(robot, zeta, rng=rng), BASE)
    np.testing.assert_allclose(cal.stiffness, robot.stiffness, rtol=0.01)
    assert cal.damping_ratio == pytest.approx(zeta, rel=0.10)
    assert np.all(cal.stiffness_ci95[:, 0] < cal.stiffness) and np.all(
        cal.stiffness < cal.stiffness_ci95[:, 1])
    assert not any(w.startswith("rank-deficient") for w in cal.warnings)
    assert len(cal.residuals) == 8 and all(r.rms_normalised < 5 for r in cal.residuals)
    band = cal.band
    assert np.all(band.stiffness_rel > 0) and np.all(band.stiffness_rel < 0.01)
    assert band.damping_ratio[0] < cal.damping_ratio < band.damping_ratio[1]


def test_tool_mass_is_the_point_mass_term_m_jt_j():
    q = ACCEPTANCE_POSES[:3]
    jac = jacobian(BASE, q)
    expected = mass_matrix(BASE, q) + 2.5 * np.swapaxes(jac, -1, -2) @ jac
    np.testing.assert_allclose(mass_matrix(with_tool_mass(BASE, 2.5), q), expected,
                               rtol=1e-12, atol=1e-12)


def test_tool_mass_recovered_with_noise_free_taps():
    robot = with_tool_mass(replace(BASE, stiffness=BASE.stiffness * [1.1, 0.9, 1.05]), 3.0)
    recs = acceptance_records(robot, 0.02, snr_db=None, kind="tap")
    cal = calibrate(recs, BASE, fit_tool_mass=True)
    assert cal.tool_mass_kg == pytest.approx(3.0, rel=1e-3)
    np.testing.assert_allclose(cal.stiffness, robot.stiffness, rtol=1e-4)


def test_one_pose_cannot_separate_stiffness_from_tool_mass():
    recs = acceptance_records(BASE, 0.02, snr_db=None, kind="tap", poses=[Q] * 3)
    cal = calibrate(recs, BASE, fit_tool_mass=True)
    assert any(w.startswith("rank-deficient") for w in cal.warnings)


def test_acceptance_poses_are_well_conditioned():
    cond = pose_conditioning(BASE)
    assert cond["stiffness"] < 2 and cond["with_tool_mass"] < 20
    f = modal_analysis(BASE, ACCEPTANCE_POSES).frequencies_hz
    assert np.all(f[:, 1:] / f[:, :-1] > 1.3)


@pytest.mark.parametrize("f_hz, zeta", [(12.3, 0.01), (57.7, 0.04), (130.0, 0.02)])
def test_closed_form_train_acceleration_is_blow_trains(f_hz, zeta):
    from dynamics.blow_train import BlowTrain
    from dynamics.impact import Gun
    from dynamics.modal_fit import train_acceleration

    gun, t = Gun(), np.arange(-5, 1500) / 1000.0
    ref = BlowTrain(np.array([[2 * np.pi * f_hz]]), zeta, gun).state(
        np.maximum(t, 0)[None, :])[2][0, :, 0]
    ref[t < 0] = 0.0
    np.testing.assert_allclose(train_acceleration(t, f_hz, zeta, gun), ref,
                               atol=1e-12 * np.abs(ref).max())
