"""Ring-down records: the simulation against an independent integration (RK45 of MODEL.md's
M d'' + C d' + K d = -J^T e F(t)), both file formats, and every refusal naming record and field."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dynamics.impact import Gun
from dynamics.kinematics import jacobian
from dynamics.modal import modal_analysis
from dynamics.reference import damping_matrix
from dynamics.rigid_body import mass_matrix
from dynamics.ring_down import (
    Excitation,
    RecordError,
    RingDownRecord,
    Sensor,
    read_record,
    record_from_csv,
    record_from_dict,
    simulate_record,
    tip_acceleration,
)
from dynamics.robot import paper_robot

ROBOT = paper_robot()
Q = np.deg2rad([65.0, -30.0, -60.0])
E = np.array([1.0, 0.0, -1.0]) / np.sqrt(2)


def test_blow_train_tip_acceleration_matches_rk45_of_the_joint_equation():
    zeta, gun = 0.03, Gun(blows=3)
    m = mass_matrix(ROBOT, Q)
    modes = modal_analysis(ROBOT, Q)
    c = damping_matrix(m, modes.shapes, modes.omega, zeta)
    k = np.diag(ROBOT.stiffness)
    jac = jacobian(ROBOT, Q)
    minv = np.linalg.inv(m)

    def rhs(t, s):
        d, v = s[:3], s[3:]
        force = -jac.T @ E * gun.force(t)  # the recoil -e F on the tool point
        return np.concatenate([v, minv @ (force - c @ v - k @ d)])

    t = np.linspace(0.0, 0.2, 401)
    sol = solve_ivp(rhs, (0, 0.2), np.zeros(6), t_eval=t, method="RK45", rtol=1e-10,
                    atol=1e-14, max_step=1e-4)
    acc_ref = np.array([jac @ rhs(ti, si)[3:] for ti, si in zip(t, sol.y.T, strict=True)])
    acc = tip_acceleration(ROBOT, Q, zeta, Excitation(gun=gun, direction=E), t)
    scale = np.abs(acc_ref).max()
    np.testing.assert_allclose(acc, acc_ref, atol=1e-6 * scale)


def test_sign_of_the_recoil_the_tip_first_moves_against_the_gun():
    t = np.linspace(0, 0.001, 11)[1:]
    acc = tip_acceleration(ROBOT, Q, 0.02, Excitation(direction=E), t)
    assert np.all(acc @ E < 0)


def test_tap_is_free_decay_after_the_tap_and_zero_before():
    ex = Excitation(kind="tap", time_s=0.1, direction=E)
    t = np.arange(400) / 1000.0
    acc = tip_acceleration(ROBOT, Q, 0.02, ex, t)
    assert np.all(acc[t < 0.1] == 0) and np.abs(acc[t > 0.1]).max() > 0


def test_noise_at_the_stated_snr():
    clean = simulate_record(ROBOT, Q, 0.02, snr_db=None)
    noisy = simulate_record(ROBOT, Q, 0.02, snr_db=20.0, rng=1)
    noise = noisy.samples - clean.samples
    ratio = np.sqrt(np.mean(clean.samples**2) / np.mean(noise**2))
    assert 20 * np.log10(ratio) == pytest.approx(20.0, abs=0.2)


def test_sensor_frame_rotation_round_trips_to_base_axes():
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    base = simulate_record(ROBOT, Q, 0.02, snr_db=None)
    rec = simulate_record(ROBOT, Q, 0.02, snr_db=None, sensor=Sensor("sensor", rot))
    np.testing.assert_allclose(rec.base_samples, base.samples, atol=1e-12)
    assert not np.allclose(rec.samples, base.samples)


def test_json_and_csv_round_trip(tmp_path):
    rec = simulate_record(ROBOT, Q, 0.02, name="r1", duration_s=0.6, rng=3)
    (tmp_path / "r.json").write_text(json.dumps(rec.to_dict()))
    (tmp_path / "r.csv").write_text(rec.to_csv())
    for path in (tmp_path / "r.json", tmp_path / "r.csv"):
        back = read_record(path)
        assert back.name == "r1" and back.excitation.kind == "blows"
        np.testing.assert_allclose(back.samples, rec.samples, rtol=1e-8)
        np.testing.assert_allclose(back.q, rec.q)
        np.testing.assert_allclose(back.excitation.direction, rec.excitation.direction)


def _dict(**change):
    d = simulate_record(ROBOT, Q, 0.02, name="bad", duration_s=0.6, rng=4).to_dict()
    d.update(change)
    return d


def test_refusals_name_the_record_and_the_field():
    d = _dict()
    d["samples_m_s2"][7][2] = float("nan")
    cases = {
        "pose_rad": _dict(pose_rad=None),
        "sample_rate_hz": _dict(sample_rate_hz=None),
        "samples_m_s2": d,
        "excitation": _dict(excitation=None),
    }
    for field, bad in cases.items():
        with pytest.raises(RecordError, match="record 'bad'") as err:
            record_from_dict(bad)
        assert err.value.details[0]["record"] == "bad"
        assert err.value.details[0]["field"] == field


def test_too_short_and_nan_messages():
    with pytest.raises(RecordError, match="too short"):
        record_from_dict(_dict(samples_m_s2=_dict()["samples_m_s2"][:300]))
    d = _dict()
    d["samples_m_s2"][7][2] = float("nan")
    with pytest.raises(RecordError, match="sample 7 axis 2 is not finite"):
        record_from_dict(d)


def test_clipped_by_full_scale_and_by_a_flat_top():
    rec = simulate_record(ROBOT, Q, 0.02, duration_s=0.6, rng=5)
    peak = float(np.abs(rec.samples).max())
    with pytest.raises(RecordError, match="clipped: sample .* full scale"):
        RingDownRecord("c", rec.q, 1000.0, rec.samples, sensor=Sensor(full_scale_m_s2=peak / 2))
    flat = np.clip(rec.samples, -peak / 3, peak / 3)
    with pytest.raises(RecordError, match="clipped: axis"):
        RingDownRecord("c", rec.q, 1000.0, flat)


def test_sample_rate_mismatch_between_header_and_time_column():
    rec = simulate_record(ROBOT, Q, 0.02, name="sr", duration_s=0.6, rng=6)
    lines = rec.to_csv().splitlines()
    header = json.loads(lines[0][2:])
    header["sample_rate_hz"] = 2000.0
    text = "\n".join(["# " + json.dumps(header)] + lines[1:])
    with pytest.raises(RecordError, match="sample-rate mismatch") as err:
        record_from_csv(text)
    assert err.value.details[0] == {"record": "sr", "field": "sample_rate_hz",
                                    "header_hz": 2000.0, "measured_hz": pytest.approx(1000.0)}
    d = rec.to_dict()
    d["t_s"] = (np.arange(600) / 500.0).tolist()
    with pytest.raises(RecordError, match="sample-rate mismatch"):
        record_from_dict(d)
