"""planner.pattern: validation, readers and writers, the panel-frame transform."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynamics.impact import Gun
from planner.errors import PatternError, TooLargeError
from planner.pattern import (
    Hole,
    HolePattern,
    PanelFrame,
    pattern_from_csv,
    pattern_from_dict,
    pattern_to_csv,
    pattern_to_dict,
    read_pattern,
)


def holes_dict(*holes, **extra):
    return {"holes": [dict(h) for h in holes], **extra}


H0 = {"id": "r1", "position": [0.1, 0.2, 0.3], "normal": [0.0, 0.0, 1.0]}
H1 = {"id": "r2", "position": [0.4, 0.5, 0.6]}


def refused(obj, match, exc=PatternError, **kwargs):
    with pytest.raises(exc, match=match) as info:
        pattern_from_dict(obj, **kwargs)
    return info.value


# ---------------------------------------------------------------- refusals, JSON object


@pytest.mark.parametrize(("field", "value", "match"), [
    ("position", [0.0, 0.0, math.nan], r"hole 'r12' \(index 1\): position\[2\] is nan"),
    ("position", [math.inf, 0.0, 0.0], r"hole 'r12' \(index 1\): position\[0\] is inf"),
    ("position", [0.0, 0.0], r"hole 'r12' \(index 1\): position must be 3 numbers, got 2"),
    ("position", [0.0, 0.0, 0.0, 0.0], r"hole 'r12' \(index 1\): position must be 3 numbers"),
    ("position", "0,0,0", r"hole 'r12' \(index 1\): position must be a list of 3 numbers"),
    ("position", None, r"hole 'r12' \(index 1\): position must be a list of 3 numbers"),
    ("position", [0.0, True, 0.0], r"hole 'r12' \(index 1\): position\[1\] must be a number"),
    ("position", [0.0, "1", 0.0], r"hole 'r12' \(index 1\): position\[1\] must be a number"),
    ("position", [[0.0], 1.0, 2.0], r"hole 'r12' \(index 1\): position\[0\] must be a number"),
    ("position", [10**400, 0, 0], r"hole 'r12' \(index 1\): position\[0\] is out of range"),
    ("normal", [0.0, 0.0, 2.0], r"hole 'r12' \(index 1\): normal must be a unit vector"),
    ("normal", [0.0, 0.0, 0.0], r"hole 'r12' \(index 1\): normal must be a unit vector"),
    ("normal", [0.0, 0.0, 1.002], r"hole 'r12' \(index 1\): normal must be a unit vector"),
    ("normal", [math.nan, 0.0, 1.0], r"hole 'r12' \(index 1\): normal\[0\] is nan"),
    ("normal", [False, 0.0, 1.0], r"hole 'r12' \(index 1\): normal\[0\] must be a number"),
    ("normal", 1.0, r"hole 'r12' \(index 1\): normal must be a list of 3 numbers"),
])
def test_bad_hole_field_names_hole_and_field(field, value, match):
    bad = {"id": "r12", "position": [0.0, 0.0, 0.0], field: value}
    err = refused(holes_dict(H0, bad), match)
    assert err.details[0]["index"] == 1
    assert err.details[0]["id"] == "r12"
    assert err.details[0]["field"] == f"holes[1].{field}"
    json.dumps(err.details, allow_nan=False)  # details are JSON-safe (nan as a string)


def test_message_format_of_the_brief():
    holes = [{"id": f"r{i + 1}", "position": [0.0, 0.0, 0.0]} for i in range(12)]
    holes[11]["position"] = [0.0, 0.0, math.nan]
    err = refused({"holes": holes}, r"^hole 'r12' \(index 11\): position\[2\] is nan$")
    assert {k: err.details[0][k] for k in ("index", "id", "field")} == {
        "index": 11, "id": "r12", "field": "holes[11].position"}


@pytest.mark.parametrize(("hid", "match"), [
    ("", r"hole at index 1: id must be a non-empty string, got ''"),
    ("   ", r"hole at index 1: id must be a non-empty string"),
    (7, r"hole at index 1: id must be a non-empty string, got 7"),
    (None, r"hole at index 1: id must be a non-empty string, got None"),
])
def test_bad_id(hid, match):
    err = refused(holes_dict(H0, {"id": hid, "position": [0, 0, 0]}), match)
    assert err.details[0]["field"] == "holes[1].id"
    assert err.details[0]["index"] == 1


def test_duplicate_id_names_both_holes():
    err = refused(holes_dict(H0, H1, {"id": "r1", "position": [0, 0, 0]}),
                  r"hole 'r1' \(index 2\): id duplicates the hole at index 0")
    assert err.details[0]["field"] == "holes[2].id"


@pytest.mark.parametrize(("obj", "match"), [
    ({"holes": []}, r"holes must hold at least one hole"),
    ({}, r"holes is required"),
    ({"holes": "r1"}, r"holes must be a list, got str"),
    ({"holes": {"id": "r1"}}, r"holes must be a list, got dict"),
    ([H0], r"pattern must be an object, got list"),
    ({"holes": [H0], "hole": []}, r"pattern has unknown field\(s\) \['hole'\]"),
    ({"holes": [H0, 5]}, r"holes\[1\] must be an object, got int"),
    ({"holes": [H0, {"id": "r2", "position": [0, 0, 0], "normals": None}]},
     r"holes\[1\] has unknown field\(s\) \['normals'\]"),
    ({"holes": [H0, {"id": "r2"}]}, r"hole 'r2' \(index 1\): position is required"),
    ({"holes": [H0, {"position": [0, 0, 0]}]}, r"hole at index 1: id is required"),
    ({"holes": [H0], "frame": []}, r"frame must be an object, got list"),
    ({"holes": [H0], "frame": {"rpy_deg": [0, 0, 0]}}, r"frame has unknown field"),
    ({"holes": [H0], "frame": {"rpy": [0, 0, "90"]}}, r"frame\.rpy\[2\] must be a number"),
    ({"holes": [H0], "frame": {"translation": [0, math.nan, 0]}},
     r"frame\.translation\[1\] is nan"),
    ({"holes": [H0], "frame": {"translation": None}}, r"frame\.translation must be a list"),
    ({"holes": [H0], "gun": 1300}, r"gun must be an object, got int"),
    ({"holes": [H0], "gun": {"force": 1}}, r"gun has unknown field\(s\) \['force'\]"),
    ({"holes": [H0], "gun": {"force_n": True}}, r"gun\.force_n must be a number, got True"),
    ({"holes": [H0], "gun": {"force_n": "1300"}}, r"gun\.force_n must be a number"),
    ({"holes": [H0], "gun": {"force_n": -1}}, r"gun\.force_n must be a finite number > 0"),
    ({"holes": [H0], "gun": {"blows": 2.5}}, r"gun\.blows must be an integer, got 2\.5"),
    ({"holes": [H0], "gun": {"blows": False}}, r"gun\.blows must be a number"),
    ({"holes": [H0], "gun": {"direction": [1, 0]}}, r"gun\.direction must be 3 numbers"),
    ({"holes": [H0], "gun": {"direction": [True, 0, 0]}}, r"gun\.direction\[0\] must be a"),
    ({"holes": [H0], "gun": {"direction": [2, 0, 0]}}, r"gun\.direction must be a unit vector"),
    ({"holes": [H0], "gun": {"pulse_width_s": 0.05}}, r"gun\.pulse_width_s must be shorter"),
])
def test_bad_structure_and_types_are_pattern_errors(obj, match):
    err = refused(obj, match)
    assert err.details and "field" in err.details[0]


def test_too_many_holes():
    holes = [{"id": f"h{i}", "position": [0, 0, 0]} for i in range(6)]
    err = refused({"holes": holes}, r"the pattern has 6 holes; max_holes is 5",
                  exc=TooLargeError, max_holes=5)
    assert err.details == [{"field": "holes", "n_holes": 6, "max_holes": 5}]
    assert len(pattern_from_dict({"holes": holes}, max_holes=6)) == 6
    # the default: 5000; checked before any hole is read
    with pytest.raises(TooLargeError, match="5001 holes; max_holes is 5000"):
        pattern_from_dict({"holes": [None] * 5001})
    with pytest.raises(PatternError, match=r"max_holes must be an integer >= 1, got 0"):
        pattern_from_dict({"holes": holes}, max_holes=0)


# ---------------------------------------------------------------- refusals, constructors


def test_constructor_refusals():
    ok = Hole("a", np.zeros(3))
    with pytest.raises(PatternError, match=r"hole 'b' \(index 1\): position\[1\] is nan"):
        HolePattern((ok, Hole("b", np.array([0.0, np.nan, 0.0]))))
    with pytest.raises(PatternError, match=r"hole 'b' \(index 1\): position must be 3 numbers, "
                                           r"got an array of shape \(1, 3\)"):
        HolePattern((ok, Hole("b", np.zeros((1, 3)))))
    with pytest.raises(PatternError, match=r"hole 'b' \(index 1\): position\[0\] must be a num"):
        HolePattern((ok, Hole("b", np.array([True, False, True]))))
    with pytest.raises(PatternError, match=r"hole at index 1: must be a Hole, got dict"):
        HolePattern((ok, {"id": "b"}))
    with pytest.raises(PatternError, match=r"holes must be a list of Hole, got Hole"):
        HolePattern(ok)
    with pytest.raises(PatternError, match=r"holes must hold at least one hole"):
        HolePattern(())
    with pytest.raises(TooLargeError, match=r"3 holes; max_holes is 2"):
        HolePattern(tuple(Hole(f"h{i}", np.zeros(3)) for i in range(3)), max_holes=2)
    with pytest.raises(PatternError, match=r"frame must be a PanelFrame, got dict"):
        HolePattern((ok,), frame={})
    with pytest.raises(PatternError, match=r"gun must be a Gun, got NoneType"):
        HolePattern((ok,), gun=None)
    with pytest.raises(PatternError, match=r"frame\.rpy must be 3 numbers, got 2"):
        PanelFrame(rpy=[0.0, 1.0])


def test_normal_normalised_within_tolerance_and_values_frozen():
    p = pattern_from_dict(holes_dict({"id": "a", "position": [1, 2, 3], "normal": [0, 0, 1.0009]},
                                     H1))
    np.testing.assert_array_equal(p.normals[0], [0.0, 0.0, 1.0])
    assert p.normals.shape == (2, 3) and np.isnan(p.normals[1]).all()
    np.testing.assert_array_equal(p.has_normal, [True, False])
    assert p.ids == ("a", "r2")
    assert p.positions.dtype == float and p.positions.shape == (2, 3)
    with pytest.raises(ValueError):
        p.positions[0, 0] = 5.0
    with pytest.raises(ValueError):
        p.holes[0].position[0] = 5.0
    with pytest.raises(AttributeError):
        p.gun = Gun()


# ---------------------------------------------------------------- frame transform


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_yaw_90_moves_x_to_y():
    f = PanelFrame(rpy=[0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(f.directions_to_base([1.0, 0.0, 0.0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(f.directions_to_base([0.0, 1.0, 0.0]), [-1, 0, 0], atol=1e-15)
    f = PanelFrame(translation=[1.0, 2.0, 3.0], rpy=[0.0, math.pi / 2, 0.0])  # pitch: x -> -z
    np.testing.assert_allclose(f.points_to_base([1.0, 0.0, 0.0]), [1, 2, 2], atol=1e-15)
    f = PanelFrame(rpy=[math.pi / 2, 0.0, 0.0])  # roll: y -> z
    np.testing.assert_allclose(f.directions_to_base([0.0, 1.0, 0.0]), [0, 0, 1], atol=1e-15)


def test_composed_rotation_matches_explicit_matrices():
    roll, pitch, yaw = 0.3, -0.7, 2.1
    t = np.array([0.8, -0.2, 0.45])
    f = PanelFrame(translation=t, rpy=[roll, pitch, yaw])
    r = rz(yaw) @ ry(pitch) @ rx(roll)
    np.testing.assert_allclose(f.rotation, r, atol=1e-14)
    pts = np.random.default_rng(1).normal(size=(5, 3))
    expected = np.array([r @ p + t for p in pts])
    np.testing.assert_allclose(f.points_to_base(pts), expected, atol=1e-14)
    np.testing.assert_allclose(f.points_to_base(pts[2]), expected[2], atol=1e-14)  # one point
    np.testing.assert_allclose(f.directions_to_base(pts), pts @ r.T, atol=1e-14)

    holes = [{"id": f"h{i}", "position": p.tolist(), "normal": [0.0, 0.0, 1.0]}
             for i, p in enumerate(pts)]
    pat = pattern_from_dict({"holes": holes, "frame": f.to_dict()})
    np.testing.assert_allclose(pat.positions_base(), expected, atol=1e-14)
    np.testing.assert_allclose(pat.normals_base(), np.tile(r[:, 2], (5, 1)), atol=1e-14)


def test_push_directions_sign_and_fallbacks():
    # the gun pushes along the normal (API.md); here panel z -> base -x
    frame = {"translation": [1.0, 0.0, 0.5], "rpy": [0.0, -math.pi / 2, 0.0]}
    obj = holes_dict(H0, H1, frame=frame)
    p = pattern_from_dict(obj)
    np.testing.assert_allclose(p.normals_base()[0], [-1, 0, 0], atol=1e-15)
    e = p.push_directions()
    assert e.shape == (2, 3)
    np.testing.assert_allclose(e[0], [-1, 0, 0], atol=1e-15)  # along the normal
    np.testing.assert_array_equal(e[1], [1, 0, 0])  # no normal: (1, 0, 0)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0)
    p = pattern_from_dict({**obj, "gun": {"direction": [0.0, 0.0, -1.0]}})
    np.testing.assert_array_equal(p.push_directions(), [[0, 0, -1], [0, 0, -1]])  # base frame


# ---------------------------------------------------------------- JSON


def test_dict_defaults_and_json_round_trip(tmp_path):
    p = pattern_from_dict({"holes": [H0, H1]})
    d = pattern_to_dict(p)
    assert d["frame"] == {"translation": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}
    assert d["gun"] == Gun().to_dict()
    assert d["holes"][1]["normal"] is None
    full = {"holes": [H0, H1], "frame": {"translation": [1, 2, 3], "rpy": [0.1, 0.2, 0.3]},
            "gun": {"force_n": 1000, "direction": [0, 1, 0], "frequency_hz": 25, "blows": 10.0,
                    "pulse_width_s": 0.003, "damping_ratio": 0}}
    p = pattern_from_dict(full)
    text = json.dumps(pattern_to_dict(p))
    assert pattern_from_dict(json.loads(text)).same_as(p)
    assert pattern_to_dict(pattern_from_dict(json.loads(text))) == json.loads(text)
    path = tmp_path / "panel.json"
    path.write_text(text)
    assert read_pattern(path).same_as(p)


def test_unit_normals_read_back_bit_for_bit():
    normals = np.random.default_rng(2).normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)  # unit to rounding only
    holes = [{"id": f"h{i}", "position": [0, 0, 0], "normal": n.tolist()}
             for i, n in enumerate(normals)]
    p = pattern_from_dict({"holes": holes})
    np.testing.assert_array_equal(p.normals, normals)
    d = pattern_to_dict(p)
    assert pattern_to_dict(pattern_from_dict(d)) == d
    assert pattern_to_dict(pattern_from_csv(pattern_to_csv(p))) == d


def test_read_pattern_refusals(tmp_path):
    bad = tmp_path / "panel.json"
    bad.write_text('{"holes": [\n  {"id": "a",, }]}')
    with pytest.raises(PatternError, match=r"panel\.json: invalid JSON at line 2 column"):
        read_pattern(bad)
    with pytest.raises(PatternError, match=r"suffix must be \.json or \.csv, got '\.txt'"):
        read_pattern(tmp_path / "panel.txt")
    good = tmp_path / "ok.json"
    good.write_text(json.dumps({"holes": [H0]}))
    with pytest.raises(PatternError, match=r"a JSON pattern is in SI units"):
        read_pattern(good, unit="mm")
    with pytest.raises(PatternError, match=r"unit must be one of \['m', 'mm'\], got 'cm'"):
        read_pattern(good, unit="cm")
    assert len(read_pattern(good, max_holes=1)) == 1  # at the limit: fine
    big = tmp_path / "big.csv"
    big.write_text("".join(f"h{i},0,0,0\n" for i in range(4)))
    with pytest.raises(TooLargeError, match=r"more than 3 holes; max_holes is 3"):
        read_pattern(big, max_holes=3)
    with pytest.raises(FileNotFoundError):
        read_pattern(tmp_path / "missing.csv")


# ---------------------------------------------------------------- CSV


def test_csv_without_header_or_normals():
    p = pattern_from_csv("r1,0.1,0.2,0.3\nr2, 1, 2 ,3\n")
    assert p.ids == ("r1", "r2")
    np.testing.assert_array_equal(p.positions, [[0.1, 0.2, 0.3], [1, 2, 3]])
    assert not p.has_normal.any()


def test_csv_with_header_normals_comments_blank_lines_mm(tmp_path):
    text = ("# panel 7, mm\n\nID, X, Y, Z, nx, ny, nz\r\n"
            "r1,100,200,300,0,0,1\n   \n# skipped\n\"r,2\",1000,0,-5,,,\n"
            "r3,0,0,0,0.6,0.8,0\n")
    frame, gun = PanelFrame(translation=[1, 0, 0]), Gun(blows=5)
    p = pattern_from_csv(text, unit="mm", frame=frame, gun=gun)
    assert p.ids == ("r1", "r,2", "r3")
    np.testing.assert_allclose(p.positions, [[0.1, 0.2, 0.3], [1.0, 0, -0.005], [0, 0, 0]])
    np.testing.assert_array_equal(p.normals[2], [0.6, 0.8, 0.0])  # normals are not scaled
    np.testing.assert_array_equal(p.has_normal, [True, False, True])
    assert p.gun.blows == 5 and p.frame is frame
    path = tmp_path / "panel.CSV"
    path.write_text(text)
    assert read_pattern(path, unit="mm", frame=frame, gun=gun).same_as(p)


@pytest.mark.parametrize(("text", "match"), [
    ("id,x,y,z\nr1,0,0\n", r"line 2: expected 4 columns like the first row, got 3"),
    ("r1,0,0,0,0,0,1\nr2,0,0,0\n", r"line 2: expected 7 columns like the first row, got 4"),
    ("\n# c\nr1,0,0\n", r"line 3: expected 4 columns \(id,x,y,z\) or 7"),
    ("r1,0,0,0\nr2,0,zero,0\n", r"line 2: y must be a number, got 'zero'"),
    ("r1,0,0,0\nr2,0,,0\n", r"line 2: y must be a number, got ''"),
    ("r1,0,0,0,0,0,1\nr2,0,0,0,0,,1\n", r"line 2: nx, ny, nz must all be numbers or all be empty"),
    ("r1,0,0,0,0,0,1\nr2,0,0,0,a,b,c\n", r"line 2: nx must be a number, got 'a'"),
    ("id,x,y,z\nr1,0,0,nan\n", r"line 2: hole 'r1' \(index 0\): position\[2\] is nan"),
    ("r1,0,0,0,0,0,3\n", r"line 1: hole 'r1' \(index 0\): normal must be a unit vector"),
    ("r1,0,0,0\n\nr1,1,1,1\n", r"line 3: hole 'r1' \(index 1\): id duplicates the hole at index 0"),
    ("r1,0,0,0\n,1,1,1\n", r"line 2: hole at index 1: id must be a non-empty string"),
    ("id,z,y,x\nr1,0,0,0\n", r"line 1: header must read id,x,y,z, got id,z,y,x"),
    ("# only a comment\n\n", r"the CSV holds no holes"),
    ("id,x,y,z\n", r"holes must hold at least one hole"),
])
def test_csv_refusals_name_the_line(text, match):
    with pytest.raises(PatternError, match=match) as info:
        pattern_from_csv(text)
    if "line" in match:
        assert info.value.details[0]["line"] == int(match.split(":")[0].split()[-1])


def test_csv_unit_and_size_refusals():
    with pytest.raises(PatternError, match=r"unit must be one of \['m', 'mm'\], got 'in'"):
        pattern_from_csv("r1,0,0,0\n", unit="in")
    with pytest.raises(TooLargeError, match=r"more than 2 holes; max_holes is 2"):
        pattern_from_csv("a,0,0,0\nb,0,0,0\nc,0,0,0\n", max_holes=2)


def test_csv_writer_round_trip_and_refusal():
    p = pattern_from_dict(holes_dict(H0, H1, {"id": '#3 "x"', "position": [1e-9, -2.5, 7]}))
    text = pattern_to_csv(p)
    assert text.splitlines()[0] == "id,x,y,z,nx,ny,nz"
    assert pattern_to_dict(pattern_from_csv(text)) == pattern_to_dict(p)
    back = pattern_from_csv(pattern_to_csv(p, unit="mm"), unit="mm")
    np.testing.assert_allclose(back.positions, p.positions, rtol=1e-15, atol=0)
    q = pattern_from_dict({"holes": [{"id": "a\nb", "position": [0, 0, 0]}]})
    with pytest.raises(PatternError, match=r"hole 'a\\nb' \(index 0\): id holds a line break"):
        pattern_to_csv(q)


# ---------------------------------------------------------------- property tests

coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec = st.tuples(coord, coord, coord)
ids = st.text(alphabet='ab1_-,"# ', min_size=1, max_size=5).filter(lambda s: s.strip() == s)


@st.composite
def patterns(draw):
    hole_ids = draw(st.lists(ids, min_size=1, max_size=8, unique=True))
    holes = []
    for hid in hole_ids:
        normal = draw(st.one_of(st.none(), vec.filter(lambda v: np.linalg.norm(v) > 0.1)))
        if normal is not None:
            normal = (np.asarray(normal) / np.linalg.norm(normal)).tolist()
        holes.append({"id": hid, "position": list(draw(vec)), "normal": normal})
    rpy = draw(st.tuples(*[st.floats(-math.pi, math.pi)] * 3))
    frame = {"translation": list(draw(vec)), "rpy": list(rpy)}
    return pattern_from_dict({"holes": holes, "frame": frame})


@settings(derandomize=True, max_examples=60, deadline=None)
@given(patterns())
def test_random_patterns_round_trip_through_dict_and_csv(p):
    d = pattern_to_dict(p)
    back = pattern_from_dict(json.loads(json.dumps(d)))
    assert pattern_to_dict(back) == d
    np.testing.assert_array_equal(back.positions_base(), p.positions_base())
    csv_back = pattern_from_csv(pattern_to_csv(p), frame=p.frame, gun=p.gun)
    assert pattern_to_dict(csv_back) == d
    e = p.push_directions()
    assert np.isfinite(e).all()
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, rtol=1e-12)
