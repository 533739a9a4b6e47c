"""`rivetplan map ...` through the real entry point (with only the map command registered)."""

from __future__ import annotations

import numpy as np
import pytest

import app.cli as cli
from dynamics.findings import slice_counts
from dynamics.vibration_map import FIELDS, VibrationMap, default_map

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def rivetplan(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ("map",))
    return cli.main


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("maps") / "coarse.npz"
    cli.COMMANDS, saved = ("map",), cli.COMMANDS
    try:
        assert cli.main(["map", "build", "--step-deg", "60", "--out", str(path)]) == 0
    finally:
        cli.COMMANDS = saved
    return path


def test_build_writes_a_map_with_progress_and_time(rivetplan, tmp_path, capsys):
    out = tmp_path / "m.npz"
    args = ["map", "build", "--step-deg", "90", "--force-n", "1000", "--direction", "0", "1", "0"]
    assert rivetplan(args + ["--blows", "5", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "100.0%" in captured.err and "64/64 poses" in captured.err
    assert "built 64 poses (4 x 4 x 4, step 90 deg) in" in captured.out
    vmap = VibrationMap.load(out)
    assert vmap.gun.force_n == 1000.0 and vmap.gun.blows == 5
    np.testing.assert_array_equal(vmap.gun.push_direction(), [0.0, 1.0, 0.0])


def test_build_refuses_a_step_that_does_not_divide_360(rivetplan, tmp_path, capsys):
    assert rivetplan(["map", "build", "--step-deg", "7", "--out", str(tmp_path / "x.npz")]) == 2
    assert "divide 360" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_info(rivetplan, map_file, capsys):
    assert rivetplan(["map", "info", str(map_file)]) == 0
    out = capsys.readouterr().out
    for text in (
        "6 x 6 x 6 = 216 poses",
        "fanuc_m20ia_paper",
        "1300 N along [1.0, 0.0, 0.0]",
        "version 1",
        "peak_tip_deflection",
        "90%",
    ):
        assert text in out


def test_info_on_a_file_that_is_not_a_map(rivetplan, tmp_path, capsys):
    bad = tmp_path / "notes.npz"
    bad.write_text("not a map")
    assert rivetplan(["map", "info", str(bad)]) == 2
    assert "rivetplan: error: map file" in capsys.readouterr().err


@pytest.mark.parametrize("quantity", list(FIELDS))
def test_slice_png_for_every_quantity(rivetplan, map_file, tmp_path, quantity):
    out = tmp_path / f"{quantity}.png"
    args = ["map", "slice", "--map", str(map_file), "--theta1-deg", "60", "--quantity", quantity]
    assert rivetplan(args + ["--out", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000


def test_slice_of_the_shipped_map(rivetplan, tmp_path):
    out = tmp_path / "s.png"
    assert rivetplan(["map", "slice", "--theta1-deg", "90", "--out", str(out)]) == 0
    assert out.read_bytes().startswith(PNG)


def test_slice_refuses_an_unknown_quantity(rivetplan, tmp_path):
    with pytest.raises(SystemExit) as exc:
        rivetplan(
            [
                "map",
                "slice",
                "--theta1-deg",
                "90",
                "--quantity",
                "bogus",
                "--out",
                str(tmp_path / "x.png"),
            ]
        )
    assert exc.value.code == 2


def test_findings_prints_finding_iii_with_its_counts(rivetplan, capsys):
    assert rivetplan(["map", "findings", "--moves", "3"]) == 0
    out = capsys.readouterr().out
    assert "Finding (iii)" in out
    counts = slice_counts(default_map())
    for label, name in (("joint 2", "peak_deflection_j2"), ("tip", "peak_tip_deflection")):
        row = next(line for line in out.splitlines() if line.strip().startswith(f"{label} (>"))
        assert [int(x) for x in row.split(")")[-1].split()] == counts.counts[name].tolist()


def test_findings_prints_and_draws_the_suitable_region(rivetplan, capsys, tmp_path):
    png = tmp_path / "region.png"
    assert rivetplan(["map", "findings", "--moves", "2", "--region-step-m", "0.2",
                      "--region-png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "(iv) Suitable region" in out and "extent: x [" in out and "section y = +0.00 m" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
