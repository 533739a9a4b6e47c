"""app.plots' plan pictures: the envelope keeps every extreme; the pictures are PNGs."""

from __future__ import annotations

import numpy as np

from app import plots
from tests.planner.test_export import synthetic

PNG = b"\x89PNG\r\n\x1a\n"


def test_envelope_keeps_every_spike_and_the_time_order():
    t = np.arange(200_000) * 1e-3
    y = np.sin(t)
    y[123_457], y[54_321] = 50.0, -70.0
    tt, yy = plots.envelope(t, y, buckets=500)
    assert tt.size <= 1000 and np.all(np.diff(tt) >= 0)
    assert yy.max() == 50.0 and yy.min() == -70.0
    assert set(tt[[np.argmax(yy), np.argmin(yy)]]) == {t[123_457], t[54_321]}


def test_short_series_are_drawn_as_they_are():
    t, y = np.arange(10.0), np.arange(10.0) ** 2
    tt, yy = plots.envelope(t, y)
    assert tt is t and yy is y


def test_plan_pictures_are_pngs():
    traj = synthetic(3000)
    result = {"order": ["a", "b"], "summary": {"max_tip_deflection_m": 1e-3,
                                               "cycle_time_s": 12.0},
              "holes": [{"id": "a", "class": "suitable"}, {"id": "b", "class": "marginal"}],
              "rejected": [{"id": "c", "class": "unreachable", "reason": "far"}]}
    request = {"holes": [{"id": "a", "position": [0.0, 0.0, 0.0]},
                         {"id": "b", "position": [0.1, 0.2, 0.0]},
                         {"id": "c", "position": [9.0, 9.0, 0.0]}]}
    for png in (plots.torques_png(traj, result), plots.deflection_png(traj, result),
                plots.order_png(request, result)):
        assert png[:8] == PNG
