"""Track file readers and their one-line errors."""

import json
import warnings

import numpy as np
import pytest

from kinograph.errors import InputError
from kinograph.io.tracks import read_track, write_track
from kinograph.types import PoseTrack


def test_text_position_only_skips_blank_lines(tmp_path):
    f = tmp_path / "a.log"
    f.write_text("0 0 0\n\n0.1 0 0\n   \n0.2 0 0\n")
    t = read_track(f)
    assert len(t) == 3 and t.orientations is None
    assert np.allclose(t.positions[:, 0], [0, 0.1, 0.2])


def test_text_full_pose(tmp_path):
    f = tmp_path / "a.log"
    f.write_text("".join(f"{i*0.1} 0 0 0 0 0 1\n" for i in range(4)))
    t = read_track(f)
    assert t.orientations.shape == (4, 4)


def test_bad_width_names_file_and_line(tmp_path):
    f = tmp_path / "bad.log"
    f.write_text("0 0 0\n1 2 3 4 5\n")
    with pytest.raises(InputError, match=r"bad\.log:2: expected 3 or 7 numbers, got 5"):
        read_track(f)


def test_not_a_number(tmp_path):
    f = tmp_path / "bad.log"
    f.write_text("0 0 0\n0 x 0\n0 0 1\n")
    with pytest.raises(InputError, match=r"bad\.log:2: not a number: 'x'"):
        read_track(f)


def test_too_few_poses(tmp_path):
    f = tmp_path / "short.log"
    f.write_text("0 0 0\n1 1 1\n")
    with pytest.raises(InputError, match=r"short\.log: needs at least 3 poses, got 2"):
        read_track(f)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_and_inf(tmp_path, bad):
    f = tmp_path / "n.log"
    f.write_text(f"0 0 0\n0 {bad} 0\n0 0 1\n")
    want = r"n\.log:2: NaN in some of its values" if bad == "nan" else r"n\.log:2: infinite value"
    with pytest.raises(InputError, match=want):
        read_track(f)


def test_non_unit_quaternion_is_normalised_with_warning(tmp_path):
    f = tmp_path / "q.log"
    f.write_text("0 0 0 0 0 0 2\n0.1 0 0 0 0 0 1\n0.2 0 0 0 0 0 1\n")
    with pytest.warns(UserWarning, match="non-unit quaternion"):
        t = read_track(f)
    assert np.allclose(np.linalg.norm(t.orientations, axis=1), 1)


def test_csv_with_and_without_orientation(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t,x,y,z\n0,0,0,0\n0.1,0.1,0,0\n0.2,0.2,0,0\n")
    t = read_track(f)
    assert t.orientations is None and np.allclose(t.timestamps, [0, 0.1, 0.2])
    g = tmp_path / "u.csv"
    g.write_text("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n1,0,0,0,0,0,1\n2,0,0,0,0,0,1\n")
    assert read_track(g).orientations.shape == (3, 4)
    h = tmp_path / "v.csv"
    h.write_text("x,y,qx\n0,0,0\n")
    with pytest.raises(InputError, match=r"v\.csv:1: CSV header lacks column\(s\) z"):
        read_track(h)


def test_json_object_and_list(tmp_path):
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"positions": [[0, 0, 0], [1, 0, 0], [2, 0, 0]], "orientations": None}))
    assert len(read_track(f)) == 3
    g = tmp_path / "u.json"
    g.write_text(json.dumps([[0, 0, 0, 0, 0, 0, 1]] * 3))
    assert read_track(g).orientations is not None
    h = tmp_path / "w.json"
    h.write_text("{ not json")
    with pytest.raises(InputError, match=r"w\.json:1: invalid JSON"):
        read_track(h)


@pytest.mark.parametrize("text, problem", [
    ("[[1" + "0" * 400 + ", 0, 0], [0, 0, 0], [1, 1, 1]]", "row 0: number too large"),
    ('[[0, 0, true], [0, 0, 0], [1, 1, 1]]', "row 0: not all numbers"),
    ('{"positions": [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], "timestamps": ["a", "b", "c"]}', "'timestamps': not all numbers"),
    ('{"positions": [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], "timestamps": [true, false, true]}', "'timestamps': not all numbers"),
    ('{"positions": [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], "timestamps": [[1], [2], [3]]}', "'timestamps': not all numbers"),
])
def test_json_values_that_are_not_numbers(tmp_path, text, problem):
    f = tmp_path / "t.json"
    f.write_text(text)
    with pytest.raises(InputError, match=rf"t\.json: {problem}"):
        read_track(f)


def test_csv_with_a_byte_order_mark(tmp_path):
    f = tmp_path / "t.csv"
    f.write_bytes("\ufeffx,y,z\n0,0,1\n0.1,0,1\n0.2,0,1\n".encode("utf-8"))
    assert len(read_track(f)) == 3


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_track(tmp_path / "nope.log")


def test_csv_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = PoseTrack(rng.normal(size=(5, 3)), q, np.arange(5) * 0.1)
    write_track(tmp_path / "r.csv", t)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = read_track(tmp_path / "r.csv")
    assert np.allclose(u.positions, t.positions) and np.allclose(u.orientations, t.orientations)


def test_relative_track():
    rng = np.random.default_rng(1)
    from kinograph.kinematics import se3

    qa = se3.canonical_quat(rng.normal(size=(6, 4)))
    qb = se3.canonical_quat(rng.normal(size=(6, 4)))
    a = PoseTrack(rng.normal(size=(6, 3)), qa)
    b = PoseTrack(rng.normal(size=(6, 3)), qb)
    rel = b.relative_to(a)
    p, q = se3.compose(a.positions, a.orientations, rel.positions, rel.orientations)
    assert np.allclose(p, b.positions)
    assert np.allclose(se3.quat_angle(q, b.orientations), 0, atol=1e-6)


def test_track_in_millimetres_is_refused(tmp_path):
    """A drawer's 30 cm pull written in millimetres would be fitted as rigid (every pose an
    outlier): refuse it with the likely cause, unless the caller lifts the limit."""
    from kinograph.kinematics import fit_all

    x = np.linspace(0.0, 0.3, 40)
    metres = np.c_[x, np.zeros(40), np.full(40, 2.0)]
    assert fit_all(PoseTrack(metres)).best.type == "prismatic"
    f = tmp_path / "drawer_mm.log"
    f.write_text("\n".join(" ".join(f"{v:.3f}" for v in row) for row in 1000 * metres) + "\n")
    with pytest.raises(InputError, match=r"drawer_mm\.log: positions span 300 m .*--units cm or --units mm"):
        read_track(f)
    assert len(read_track(f, max_span=None)) == 40
    # read in its unit it is the drawer, in metres
    tr = read_track(f, units="mm")
    assert np.allclose(tr.positions, metres, atol=1e-6)
    assert fit_all(tr).best.type == "prismatic"
    # read as centimetres it spans 3 m (accepted); ten times that read as cm is still too far
    g = tmp_path / "far.log"
    g.write_text("\n".join(" ".join(f"{v:.3f}" for v in row) for row in 1e4 * metres) + "\n")
    with pytest.raises(InputError, match=r"read in cm \(another unit\? --units mm\)"):
        read_track(g, units="cm")
    with pytest.raises(InputError, match=r"read in mm \(in m, cm, mm it spans more than 1 m\)"):
        read_track(g, units="mm", max_span=1.0)
    with pytest.raises(InputError, match=r"--units: expected one of m, cm, mm, got 'km'"):
        read_track(f, units="km")
    # QA (session 14): one glitch row 12 m off a metre track got the advice to read it in cm / mm;
    # it is named and fitted as the outlier it is
    glitch = metres.copy()
    glitch[20] = [0.4, -0.3, 12.0]
    h = tmp_path / "glitch.log"
    h.write_text("\n".join(" ".join(f"{v:.3f}" for v in row) for row in glitch) + "\n")
    with pytest.warns(UserWarning, match=r"glitch\.log:21: a pose 10 m from the track's median, while 90 % of the "
                                         r"track spans 0\.\d+ m: a glitch\? \(fitted as an outlier\)"):
        tr = read_track(h)
    fit = fit_all(tr)
    assert fit.best.type == "prismatic" and fit.best.range == pytest.approx((0.0, 0.3), abs=0.01)


def test_units_option_of_fit_and_structure(tmp_path, cli):
    """``--units cm`` reads a track file in centimetres; results are in metres."""
    x = np.linspace(0.0, 30.0, 40)  # a 30 cm pull, in cm
    (tmp_path / "world.txt").write_text("\n".join("0 0 200" for _ in x) + "\n")
    (tmp_path / "drawer.txt").write_text("\n".join(f"{v:.3f} 0 200" for v in x) + "\n")
    code, out, err = cli(["fit", str(tmp_path / "drawer.txt"), "--json"])
    assert code == 2 and "--units cm or --units mm" in err
    code, out, err = cli(["fit", str(tmp_path / "drawer.txt"), "--json", "--units", "cm"])
    assert code == 0, err
    res = json.loads(out)[0]
    assert res["type"] == "prismatic" and res["range"][1] == pytest.approx(0.3, abs=1e-3)
    code, out, err = cli(["structure", str(tmp_path / "world.txt"), str(tmp_path / "drawer.txt"), "--json",
                          "--units", "cm"])
    assert code == 0, err
    g = json.loads(out)
    (j,) = g["joints"]
    assert j["type"] == "prismatic" and max(j["range"]) == pytest.approx(0.3, abs=1e-3)
    code, out, err = cli(["fit", str(tmp_path / "drawer.txt"), "--units", "feet"])
    assert code == 2 and err.strip() == "kinograph: --units: expected one of m, cm, mm, got 'feet'"


@pytest.mark.parametrize("name, text, message", [
    ("dup.csv", "x,y,z,x\n0,0,0,1\n1,1,1,1\n2,2,2,2\n", "dup.csv:1: CSV header names column(s) x twice"),
    ("j1.json", '{"positions": "abc"}', "j1.json: 'positions' must be a list of [x, y, z] rows, got str"),
    ("j2.json", '{"positions": [[0,0,0],[1,1,1],[2,2,2]], "orientations": [[0,0,0,1]]}',
     "j2.json: 'orientations' has 1 rows but 'positions' 3"),
    ("j4.json", '{"positions": [[0,0,0],[1,1,1],[2,2,2],[3,3,3]], "timestamps": [0,1,1,2]}',
     "j4.json: row 2: time 1 s is not after"),   # a JSON row, not a line: the whole file may be one line
])
def test_more_track_file_mistakes_are_named(tmp_path, name, text, message):
    from kinograph.errors import InputError
    from kinograph.io.tracks import read_track

    (tmp_path / name).write_text(text)
    with pytest.raises(InputError) as e:
        read_track(tmp_path / name)
    assert message in str(e.value)


def test_unseen_rows_are_invalid_not_refused(tmp_path):
    """NaN throughout (text), empty fields (CSV) and null (JSON) mark an instant the part was not seen."""
    (tmp_path / "a.log").write_text("0 0 0\nnan nan nan\n0 0 1\n0 0 2\n")
    (tmp_path / "b.csv").write_text("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,,,,,,,\n2,0,0,1,0,0,0,1\n3,0,0,2,0,0,0,1\n")
    (tmp_path / "c.json").write_text(json.dumps({"positions": [[0, 0, 0], None, [0, 0, 1], [0, 0, 2]],
                                                 "orientations": [[0, 0, 0, 1], None, [0, 0, 0, 1], [0, 0, 0, 1]]}))
    (tmp_path / "d.json").write_text(json.dumps([[0, 0, 0], None, [0, 0, 1], [0, 0, 2]]))
    for name in ("a.log", "b.csv", "c.json", "d.json"):
        t = read_track(tmp_path / name)
        assert t.valid.tolist() == [True, False, True, True], name
        assert np.allclose(t.positions[t.valid], [[0, 0, 0], [0, 0, 1], [0, 0, 2]])


def test_a_perception_json_part_track_reads_with_its_valid_mask(tmp_path):
    """The track object of perception.json (positions with nulls, a 'valid' list) is a track file."""
    obj = {"name": "part1", "frame": "camera0", "positions": [None, [0, 0, 1], [0, 0, 1.1], [0, 0, 1.2]],
           "orientations": [None, [0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 0, 1]], "valid": [False, True, True, True]}
    (tmp_path / "p.json").write_text(json.dumps(obj))
    t = read_track(tmp_path / "p.json")
    assert t.valid.tolist() == [False, True, True, True] and t.has_orientation


def test_too_few_seen_rows_are_named(tmp_path):
    (tmp_path / "a.log").write_text("0 0 0\nnan nan nan\nnan nan nan\n0 0 2\n")
    with pytest.raises(InputError, match=r"a\.log: needs at least 3 poses, got 2 \(2 rows unseen\)"):
        read_track(tmp_path / "a.log")


def test_write_track_marks_unseen_rows_and_reads_back(tmp_path):
    n = 5
    P = np.arange(15, dtype=float).reshape(n, 3) / 10
    Q = np.tile([0.0, 0, 0, 1], (n, 1))
    valid = np.array([True, False, True, True, False])
    P[~valid] = 123.0  # whatever an unseen row holds, it is written as NaN
    write_track(tmp_path / "r.csv", PoseTrack(P, Q, np.arange(n, dtype=float), valid, name="r"))
    back = read_track(tmp_path / "r.csv")
    assert back.valid.tolist() == valid.tolist()
    assert np.allclose(back.positions[valid], P[valid])


@pytest.mark.parametrize("name, text", [("h.csv", "t,x,y,z\n"), ("e.json", "[]"), ("p.json", '{"positions": []}'),
                                        ("e.txt", ""), ("c.txt", "# only a comment\n")])
def test_a_track_file_without_rows_is_one_line(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    with pytest.raises(InputError, match=r": needs at least 3 poses, got 0$"):
        read_track(tmp_path / name)


def test_a_csv_row_of_empty_fields_is_unseen_not_skipped(tmp_path):
    """QA: untimed rows ',,,,,,' were skipped like blank lines, shifting every later row."""
    (tmp_path / "a.csv").write_text("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n,,,,,,\n0,0,1,0,0,0,1\n\n0,0,2,0,0,0,1\n")
    t = read_track(tmp_path / "a.csv")
    assert t.valid.tolist() == [True, False, True, True]


def test_na_in_a_csv_says_how_to_write_an_unseen_pose(tmp_path):
    (tmp_path / "a.csv").write_text("x,y,z\n0,0,0\nNA,NA,NA\n0,0,1\n0,0,2\n")
    with pytest.raises(InputError, match=r"a\.csv:3: not a number .* \(write an unseen pose as nan or empty fields\)"):
        read_track(tmp_path / "a.csv")


def test_a_whole_perception_json_says_where_its_tracks_are(tmp_path):
    (tmp_path / "perception.json").write_text(json.dumps({"parts": [{"track": {"positions": [[0, 0, 0]] * 3}}]}))
    with pytest.raises(InputError, match=r"no 'positions' \(kinograph perceive's perception.json holds several"):
        read_track(tmp_path / "perception.json")
