"""`kinograph fit` / `kinograph structure`: output shape and one-line errors with non-zero exit."""

import json
import subprocess
import sys

import numpy as np
import pytest

from kinograph.eval.real_tracks import data_root
from kinograph.io.tracks import write_track

from test_structure import chain_tracks

DOOR = data_root() / "cabinet_one" / "001.log"
DRAWER = data_root() / "drawer_one" / "001.log"



def test_fit_json(cli):
    code, out, err = cli(["fit", "--json", str(DOOR), str(DRAWER)])
    assert code == 0, err
    data = json.loads(out)
    assert [d["type"] for d in data] == ["revolute", "prismatic"]
    for d in data:
        assert {"file", "type", "axis", "origin", "range", "bic", "log_likelihood"} <= set(d)
        assert set(d["bic"]) == {"rigid", "prismatic", "revolute"}
        assert abs(np.linalg.norm(d["axis"]) - 1) < 1e-9


def test_fit_table(cli):
    code, out, _ = cli(["fit", str(DOOR)])
    assert code == 0 and "revolute" in out and "BIC" in out


def test_fit_sigma_options(cli):
    code, out, _ = cli(["fit", "--json", "--sigma-pos", "0.02", "--sigma-rot", "auto", str(DOOR)])
    assert code == 0 and json.loads(out)[0]["sigma_pos"] == 0.02
    code, _, err = cli(["fit", "--sigma-pos", "-1", str(DOOR)])
    assert code == 2 and "--sigma-pos: must be a positive number" in err


@pytest.mark.parametrize(
    "content,message",
    [
        ("0 0 0\n1 2 3 4 5\n", "bad.log:2: expected 3 or 7 numbers, got 5"),
        ("0 0 0\n1 1 1\n", "bad.log: needs at least 3 poses, got 2"),
        ("0 0 0\nnan 0 0\n1 1 1\n", "bad.log:2: NaN in some of its values"),
    ],
)
def test_fit_bad_input_one_line(tmp_path, content, message, cli):
    f = tmp_path / "bad.log"
    f.write_text(content)
    code, out, err = cli(["fit", str(f)])
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_fit_warns_on_non_unit_quaternions(tmp_path, cli):
    f = tmp_path / "q.log"
    f.write_text("".join(f"{0.01*i} 0 0 0 0 0 {2 if i == 0 else 1}\n" for i in range(10)))
    code, out, err = cli(["fit", "--json", str(f)])
    assert code == 0 and "warning" in err and "non-unit quaternion" in err
    assert json.loads(out)[0]["type"] in {"rigid", "prismatic"}


def test_structure_json(tmp_path, cli):
    tracks, truth = chain_tracks(n=150)
    files = []
    for name, t in tracks.items():
        p = tmp_path / f"{name}.csv"
        write_track(p, t)
        files.append(str(p))
    code, out, err = cli(["structure", "--json", "--sigma-pos", "0.003", "--sigma-rot", "0.01", *files])
    assert code == 0, err
    g = json.loads(out)
    assert g["parts"] == ["background", "lid", "slider"]
    got = {(j["parent"], j["child"]): j["type"] for j in g["joints"]}
    assert got == {k: v[0] for k, v in truth.items()}


def test_structure_different_lengths(tmp_path, cli):
    a = tmp_path / "a.log"
    b = tmp_path / "b.log"
    a.write_text("0 0 0\n0 0 1\n0 0 2\n0 0 3\n")
    b.write_text("0 0 0\n0 0 1\n0 0 2\n")
    code, _, err = cli(["structure", str(a), str(b)])
    assert code == 2 and "b.log: has 3 poses but" in err and "synchronized" in err


def test_structure_names_a_missing_or_repeated_file(tmp_path, cli):
    a = tmp_path / "a.log"
    a.write_text("0 0 0\n0 0 1\n0 0 2\n0 0 3\n")
    code, _, err = cli(["structure", str(tmp_path / "nope.log")])
    assert code == 2 and err.strip() == f"kinograph: {tmp_path / 'nope.log'}: no such file"
    (tmp_path / "sub").mkdir()
    code, _, err = cli(["structure", str(a), f"{tmp_path}/sub/../a.log"])  # the same file twice
    assert code == 2 and "a.log: given twice" in err


def test_fit_names_several_files_below_their_common_directory(tmp_path, cli):
    for d in ("one", "two"):
        (tmp_path / "deep" / "path" / d).mkdir(parents=True)
        (tmp_path / "deep" / "path" / d / "001.log").write_text("".join(f"{0.01 * i} 0 0\n" for i in range(12)))
    code, out, err = cli(["fit", str(tmp_path / "deep" / "path" / "one" / "001.log"),
                          str(tmp_path / "deep" / "path" / "two" / "001.log")])
    assert code == 0, err
    assert "one/001.log" in out and "two/001.log" in out and "deep" not in out


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "kinograph", "fit", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--sigma-pos" in r.stdout


def test_structure_out_writes_graph_and_urdf_that_replay(tmp_path, cli):
    import mujoco

    tracks, truth = chain_tracks(n=150)
    files = []
    for name, t in tracks.items():
        write_track(tmp_path / f"{name}.csv", t)
        files.append(str(tmp_path / f"{name}.csv"))
    out = tmp_path / "model"
    code, text, err = cli(["structure", "--sigma-pos", "0.003", "--sigma-rot", "0.01", "--out", str(out), *files])
    assert code == 0, err
    assert "URDF replay error (model vs the tracks)" in text and "wrote" in text
    g = json.loads((out / "graph.json").read_text())
    assert {(j["parent"], j["child"]): j["type"] for j in g["joints"]} == {k: v[0] for k, v in truth.items()}
    assert g["urdf_replay_error"]["position_median_m"] < 0.02  # 3 mm noise a coordinate on each of two tracks
    m = mujoco.MjModel.from_xml_path(str(out / "model.urdf"))
    assert m.njnt == sum(1 for v in truth.values() if v[0] != "rigid")
    code, _, err = cli(["structure", "--out", str(out), *files])  # not replaced without --force
    assert code == 2 and "not empty" in err


@pytest.mark.parametrize("name, text, want", [
    ("b.csv", "t,x,y,z\n100,0,0,0\n101,0,0,1\n102,0,0,2\n", ["b.csv: seen at only 0 of the instants", "overlap in time"]),
    ("b.log", "0 0 0\n0 0 1\n0 0 2\n", ["b.log: has no times but", "a t column or none"]),
])
def test_structure_refuses_tracks_it_cannot_put_on_one_timeline(tmp_path, cli, name, text, want):
    a, b = tmp_path / "a.csv", tmp_path / name
    a.write_text("t,x,y,z\n0,0,0,0\n1,0,0,1\n2,0,0,2\n")
    b.write_text(text)
    code, _, err = cli(["structure", str(a), str(b)])
    assert code == 2 and all(w in err for w in want) and len(err.strip().splitlines()) == 1, err


def _hinge_and_slider(n=120, seed=3):
    """A lid on a hinge about z through (0.2, 0, 0) and a slider along x (world frame)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, n)
    ang = np.radians(70) * s
    lid_p = np.c_[0.2 + 0.3 * np.cos(ang), 0.3 * np.sin(ang), np.full(n, 0.5)] + rng.normal(0, 0.002, (n, 3))
    lid_q = np.c_[np.zeros((n, 2)), np.sin(ang / 2), np.cos(ang / 2)]
    sl_p = np.c_[0.4 * s, np.full(n, -0.3), np.full(n, 0.2)] + rng.normal(0, 0.002, (n, 3))
    sl_q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return lid_p, lid_q, sl_p, sl_q


def test_structure_takes_tracks_on_different_clocks_and_with_gaps(tmp_path, cli):
    """A roboticist's logs: world at 30 Hz, the lid at 20 Hz from another clock and unseen for a
    while, the slider at 30 Hz offset by 10 ms. The graph is the one of the synchronised tracks."""
    from kinograph.types import PoseTrack

    n = 120
    t30 = np.arange(n) / 30.0
    lid_p, lid_q, sl_p, sl_q = _hinge_and_slider(n)
    world = PoseTrack(np.zeros((n, 3)), np.tile([0.0, 0, 0, 1], (n, 1)), t30, name="world")
    t20 = np.arange(0, t30[-1], 1 / 20.0) + 0.004
    lid_at = lambda t: np.interp(t, t30, np.arange(n))  # noqa: E731
    k = np.clip(np.round(lid_at(t20)).astype(int), 0, n - 1)
    valid = np.ones(len(t20), bool)
    valid[30:40] = False  # the lid's tag unseen for half a second
    lid = PoseTrack(lid_p[k], lid_q[k], t20, valid, name="lid")
    slider = PoseTrack(sl_p, sl_q, t30 + 0.010, name="slider")
    files = [tmp_path / "world.csv", tmp_path / "lid.csv", tmp_path / "slider.csv"]
    for f, tr in zip(files, (world, lid, slider)):
        write_track(f, tr)
    assert "nan" in files[1].read_text()
    code, out, err = cli(["structure", *map(str, files), "--out", str(tmp_path / "model")])
    assert code == 0, err
    assert "tracks on different clocks: all sampled at the 120 times of" in out and "world.csv" in out
    g = json.loads((tmp_path / "model" / "graph.json").read_text())
    types = {(j["parent"], j["child"]): j["type"] for j in g["joints"]}
    assert types == {("world", "lid"): "revolute", ("world", "slider"): "prismatic"}, types
    lid_j = next(j for j in g["joints"] if j["child"] == "lid")
    assert abs(abs(lid_j["axis"][2]) - 1) < 0.01


def _world_and_lid(tmp_path, n: int, lid_name: str, lid_times, step: int = 1) -> list:
    """world.csv (static, 30 Hz) and a lid file (every ``step``-th pose at ``lid_times``(t))."""
    from kinograph.types import PoseTrack

    t = np.arange(n) / 30.0
    lid_p, lid_q, _, _ = _hinge_and_slider(n)
    files = [tmp_path / "world.csv", tmp_path / lid_name]
    write_track(files[0], PoseTrack(np.zeros((n, 3)), np.tile([0.0, 0, 0, 1], (n, 1)), t, name="world"))
    write_track(files[1], PoseTrack(lid_p[::step], lid_q[::step], lid_times(t)[::step], name="lid"))
    return files


def test_structure_on_one_clock_is_unchanged_by_synchronise(tmp_path, cli):
    """Tracks that share their times (to 1 ms) are used as they are: no clock line."""
    files = _world_and_lid(tmp_path, 60, "lid.csv", lambda t: t + 0.0004)
    code, out, err = cli(["structure", *map(str, files)])
    assert code == 0, err
    assert "different clocks" not in out and "revolute" in out


@pytest.mark.parametrize("times, line", [("0,2,1,3", 4), ("0,0,0,0", 3)])
def test_track_rows_must_be_in_time_order(tmp_path, times, line, cli):
    f = tmp_path / "t.csv"
    f.write_text("t,x,y,z\n" + "".join(f"{t},0,0,{0.1 * i}\n" for i, t in enumerate(times.split(","))))
    code, _, err = cli(["fit", str(f)])
    assert code == 2 and f"t.csv:{line}: time" in err and "time order" in err


def _door_rows(n=80, seed=0):
    """A door: hinge about z through (0.5, 0.2, 1.0), 0 -> 90 degrees, 3 mm noise; rows x y z qx qy qz qw."""
    rng = np.random.default_rng(seed)
    th = np.radians(90) * np.linspace(0, 1, n)
    p = np.stack([0.5 + 0.4 * np.cos(th), 0.2 + 0.4 * np.sin(th), np.full(n, 1.0)], axis=1) + rng.normal(0, 0.003, (n, 3))
    q = np.stack([np.zeros(n), np.zeros(n), np.sin(th / 2), np.cos(th / 2)], axis=1)
    return np.hstack([p, q])


def test_quaternions_in_wxyz_order_are_refused_not_misread(tmp_path, cli):
    rows = _door_rows()
    good, bad = tmp_path / "door.txt", tmp_path / "door_wxyz.txt"
    np.savetxt(good, rows)
    np.savetxt(bad, rows[:, [0, 1, 2, 6, 3, 4, 5]])  # w first
    code, out, err = cli(["fit", "--json", str(good)])
    assert code == 0, err
    d = json.loads(out)[0]
    assert d["type"] == "revolute" and abs(d["axis"][2]) > 0.99
    code, _, err = cli(["fit", str(bad)])
    assert code == 2 and "door_wxyz.txt: the orientations look like (w, x, y, z)" in err and len(err.splitlines()) == 1
    world = tmp_path / "world.txt"
    np.savetxt(world, np.tile([0, 0, 0, 0, 0, 0, 1.0], (len(rows), 1)))
    code, _, err = cli(["structure", str(world), str(bad)])
    assert code == 2 and "(w, x, y, z)" in err


def test_structure_timeline_is_not_cut_to_the_clock_tracks_span(tmp_path, cli):
    """QA: the track seen most (the clock) ended at 6 s; the lid, logged to 10 s, opened at 6–9 s
    and came out rigid — its last 4 s were dropped without a word."""
    from kinograph.types import PoseTrack

    t10 = np.arange(0, 10, 0.1)
    t30 = np.arange(0, 6, 1 / 30)
    n10 = len(t10)
    s = np.clip((t10 - 6) / 3, 0, 1)
    ang = np.radians(70) * s
    rng = np.random.default_rng(0)
    lid = PoseTrack(np.c_[0.2 + 0.3 * np.cos(ang), 0.3 * np.sin(ang), np.full(n10, 0.5)] + rng.normal(0, 0.002, (n10, 3)),
                    np.c_[np.zeros((n10, 2)), np.sin(ang / 2), np.cos(ang / 2)], t10, name="lid")
    world = PoseTrack(np.zeros((n10, 3)), np.tile([0.0, 0, 0, 1], (n10, 1)), t10, name="world")
    d = np.clip(t30 / 3, 0, 1) * 0.3
    drawer = PoseTrack(np.c_[d, np.full(len(t30), -0.3), np.full(len(t30), 0.2)] + rng.normal(0, 0.002, (len(t30), 3)),
                       np.tile([0.0, 0, 0, 1], (len(t30), 1)), t30, name="drawer")
    files = [tmp_path / f"{n}.csv" for n in ("world", "drawer", "lid")]
    for f, tr in zip(files, (world, drawer, lid)):
        write_track(f, tr)
    code, out, err = cli(["structure", *map(str, files), "--json"])
    assert code == 0, err
    g = json.loads(out)
    types = {(j["parent"], j["child"]): j["type"] for j in g["joints"]}
    assert types[("world", "lid")] == "revolute" and types[("world", "drawer")] == "prismatic", types
    # the JSON says onto whose times the tracks were put, like the table's line
    tl = g["timeline"]
    assert tl["clock"] == str(files[1]) and tl["clock_samples"] == len(t30) and tl["added_times"] == 40
    assert set(tl["interpolated"]) == {str(files[0]), str(files[2])}
    code, out, err = cli(["structure", *map(str, files), "--out", str(tmp_path / "model")])
    assert code == 0, err
    assert json.loads((tmp_path / "model" / "graph.json").read_text())["timeline"] == tl


def test_structure_refuses_a_track_with_times_in_another_unit(tmp_path, cli):
    files = _world_and_lid(tmp_path, 90, "lid_ms.csv", lambda t: 1000 * t, step=3)
    code, _, err = cli(["structure", *map(str, files)])
    assert code == 2 and "lid_ms.csv: sampled every 100 s but" in err and "milliseconds?" in err


def test_fit_a_track_moving_from_its_first_pose_keeps_that_zero(tmp_path, cli):
    """QA: a drawer opening 0.3 m in 0.6 s logged at 10 Hz (5 cm steps from the first sample on)
    came out −0.05…0.25 m under a first version of the stray-first-pose rule."""
    n = 12
    d = np.r_[np.linspace(0, 0.3, 7), np.full(n - 7, 0.3)]
    f = tmp_path / "fast.csv"
    from kinograph.types import PoseTrack

    write_track(f, PoseTrack(np.c_[d, np.zeros(n), np.full(n, 1.0)], None, np.arange(n) / 10.0, name="fast"))
    code, out, err = cli(["fit", str(f), "--json"])
    assert code == 0, err
    lo, hi = json.loads(out)[0]["range"]
    assert abs(lo) < 0.005 and abs(hi - 0.3) < 0.005
