"""``kinograph bench --preset paper`` end to end on one small rendered demo (structure, not numbers),
plus its bad-input paths."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib
import io
import json
import shutil

import cv2
import numpy as np
import pytest

from kinograph.cli import main
from kinograph.errors import InputError
from kinograph.eval.paper import (
    PAPER_TABLE1,
    BenchConfig,
    Grounding,
    find_demos,
    parse_groundings,
    run_paper_bench,
    table1_rows,
    table2_rows,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from kinograph.sim import simulate

    root = tmp_path_factory.mktemp("bench") / "data"
    simulate("door", root / "door_00", seed=1, frames=60, width=320, height=240)
    return root


@pytest.fixture(scope="module")
def cli_run(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-out") / "out"
    js = out.parent / "full.json"
    buf = io.StringIO()
    code = 0
    with contextlib.redirect_stdout(buf):
        try:
            main(["bench", "--preset", "paper", "--data", str(dataset), "--out", str(out), "--json", str(js),
                  "--groundings", "dictionary,hard-glove,soft-glove", "--no-progress"])
        except SystemExit as e:
            code = e.code
    return code, out, js, buf.getvalue()


def test_bench_cli_writes_markdown_json_and_png(cli_run):
    code, out, js, printed = cli_run
    assert code in (0, None)
    for name in ("bench.md", "bench.json", "bench.png"):
        assert (out / name).is_file()
    doc = json.loads(js.read_text())
    assert doc == json.loads((out / "bench.json").read_text())
    assert doc["meta"]["n_demos"] == 1 and doc["meta"]["size"] == [320, 240]
    assert set(doc["stages"]) >= {"vision", "tags", "fit", "language", "fusion"}

    (demo,) = doc["demos"]
    assert demo["object"] == "door" and demo["n_truth"] == 1
    assert demo["groundings"] == ["dictionary", "hard-glove", "soft-glove"]
    n_capt = len(demo["captions"])
    assert n_capt == 5
    # one vision-only run + 3 groundings x 5 captions, each scored against groundtruth.json
    assert len(demo["runs"]) == 1 + 3 * n_capt
    for r in demo["runs"]:
        s = r["groundtruth"]
        assert s["n_truth"] == 1 and s["n_vision"] == demo["n_vision"]
        assert isinstance(s["s_h"], bool) and isinstance(s["s_s"], bool)
        assert s["s_h"] <= s["s_s"]  # hard success implies soft success
        if r["grounding"] != "vision":
            assert s["outcome"] in ("success", "ambiguous", "wa", "vision", "other")
        if s["e_param_deg"] is not None:
            assert 0.0 <= s["e_param_deg"] <= 90.0
        # the diagnostic without spurious parts: N_v counts only the matched parts
        o = r["oracle"]
        assert o["n_vision"] == len(demo["match"]["mapping"]) and o["n_spurious"] == 0
        if not demo["match"]["spurious"]:
            assert o == s

    t1 = doc["aggregate"]["table1"]["groundtruth"]
    (row,) = t1["rows"]
    assert row["object"] == "door" and row["n_truth"] == [1] and row["n_vision"] == [demo["n_vision"]]
    for k in ("s_v", "vision_s_h", "vision_s_s", "ours_s_h", "ours_s_s"):
        assert row[k][1] == 1 and 0 <= row[k][0] <= 1
    t2 = doc["aggregate"]["table2"]["groundtruth"]["rows"][0]
    for g in ("dictionary", "hard-glove", "soft-glove"):
        assert sum(v[0] for v in t2[g].values()) == n_capt  # every caption lands in exactly one class
    assert t2["dictionary"]["wa"][0] == 0

    md = (out / "bench.md").read_text()
    assert "Table I" in md and "Table II" in md
    assert "1.86°" in md  # the paper's door e_param beside ours
    img = cv2.imdecode(np.frombuffer((out / "bench.png").read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert "Table I" in printed and "Table II" in printed and "time per stage" in printed


def test_table_rows_have_a_total_and_the_paper_columns(cli_run):
    _, out, _, _ = cli_run
    doc = json.loads((out / "bench.json").read_text())
    head, rows = table1_rows(doc["aggregate"], "groundtruth")
    assert len(rows) == 2 and rows[-1][0] == "**Total**" and len(rows[0]) == len(head)
    assert rows[0][-1] == f"{PAPER_TABLE1['door']['e_param']:.2f}°"
    head2, rows2 = table2_rows(doc["aggregate"], "groundtruth")
    assert len(rows2) == 2 and all(len(r) == len(head2) for r in rows2)


def test_vision_only_run_equals_select_structure(dataset):
    """The bench's vision-only graph is kinograph.kinematics.select_structure on the same tracks."""
    from kinograph.io.demo import Demo
    from kinograph.kinematics import select_structure
    from kinograph.vision import perceive

    res = run_paper_bench(find_demos(dataset), BenchConfig(tags=False, groundings=(Grounding("hard", "glove"),)))
    (demo,) = res["demos"]
    vis = next(r for r in demo["runs"] if r["grounding"] == "vision")
    p = perceive(Demo.open(dataset / "door_00"))
    if p.n_parts == 0:
        assert "edges" not in vis
        return
    g = select_structure(p.tracks(), frame="camera0")
    assert [e[:3] for e in vis["edges"]] == [[j.parent, j.child, j.type] for j in g.joints]
    assert "tags" not in vis  # --no-tags
    assert {r["grounding"] for r in demo["runs"]} == {"vision", "hard-glove"}


def _fails(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("kinograph: ")
    return err


def test_missing_data_dir_is_one_line(tmp_path, capsys):
    err = _fails(["bench", "--preset", "paper", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "o")], capsys)
    assert "nope" in err


def test_demo_missing_groundtruth_is_one_line(dataset, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(dataset / "door_00", bad / "door_00")
    (bad / "door_00" / "groundtruth.json").unlink()
    err = _fails(["bench", "--preset", "paper", "--data", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert "groundtruth.json" in err
    (bad / "door_00" / "captions.txt").write_text("")
    shutil.rmtree(bad / "door_00" / "depth")
    err = _fails(["bench", "--preset", "paper", "--data", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert "door_00" in err


@pytest.mark.parametrize("index, says", [
    ('{"demos": []}', "lists no demonstrations"),
    ('[1, 2]', 'expected an object with a "demos" list'),
    ('{"demos": [{"name": 5}]}', 'demos[0]: "name" must be the name of a sub-directory, got 5'),
    ('{"demos": [{"seed": 1}]}', '"name" must be the name of a sub-directory, got None'),
    ('{"demos": [{"name": "../elsewhere"}]}', "got '../elsewhere'"),
    ('{"demos": [{"name": "d"}, {"name": "d"}]}', "demos[1]: 'd' is listed twice"),
    ('{"demos": [', "invalid JSON"),
])
def test_a_bad_dataset_index_is_one_line(tmp_path, index, says):
    from kinograph.errors import InputError

    (tmp_path / "d").mkdir()
    (tmp_path / "index.json").write_text(index)
    with pytest.raises(InputError) as e:
        find_demos(tmp_path)
    assert str(e.value).startswith(f"{tmp_path / 'index.json'}: ") and says in str(e.value), str(e.value)
    assert "\n" not in str(e.value)


def test_bad_preset_and_groundings(tmp_path, capsys):
    err = _fails(["bench", "--preset", "nope", "--out", str(tmp_path / "o")], capsys)
    assert "preset" in err
    err = _fails(["bench", "--preset", "paper", "--groundings", "oracle", "--out", str(tmp_path / "o")], capsys)
    assert "oracle" in err
    with pytest.raises(InputError):
        parse_groundings("hard-word2vec")
    assert parse_groundings("dictionary, hard") == (Grounding("dictionary"), Grounding("hard", "glove"))


def test_bench_without_preset_shows_help_and_subcommands_still_run(capfd):
    # options but no --preset and no subcommand: the callback prints the group's help
    try:
        main(["bench", "--no-progress"])
    except SystemExit as e:
        assert e.code in (0, None)
    assert "--preset" in capfd.readouterr().out
    try:
        main(["bench", "fit", "--help"])
    except SystemExit as e:
        assert e.code in (0, None)
    assert "repeats" in capfd.readouterr().out


def test_seed_table_rows_summary_and_markdown(cli_run):
    from kinograph.eval.paper import render_seeds_markdown, seed_row, seed_summary

    _, out, _, _ = cli_run
    res = json.loads((out / "bench.json").read_text())
    a = seed_row({**res, "meta": {**res["meta"], "seed": 0}})
    b = dict(a, seed=1, ours_s_h=[a["ours_s_h"][1], a["ours_s_h"][1]], e_param=None)
    summ = seed_summary([a, b])
    assert summ["ours_s_h"]["max"] == a["ours_s_h"][1] and summ["ours_s_h"]["min"] == min(a["ours_s_h"][0], b["ours_s_h"][0])
    assert summ["ours_s_h"]["mean"] == (a["ours_s_h"][0] + b["ours_s_h"][0]) / 2
    md = render_seeds_markdown({"meta": {"command": "kinograph bench seeds", "preset": "paper", "workers": 1,
                                         "seconds": 1.0}, "seeds": [a, b], "summary": summ})
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    assert len(lines) == 1 + 2 + 2  # header, two seeds, mean, the paper's row
    assert lines[3].startswith("| **mean (range)**") and "28/28" in lines[4]
    assert "rendered with 2 dataset seeds" in md and "(1 worker)" in md
    md = render_seeds_markdown({"meta": {"command": "kinograph bench seeds", "preset": "mini", "workers": 2, "width": 320,
                                         "height": 240, "frames": 40, "seconds": 1.0}, "seeds": [a], "summary": summ})
    assert "rendered at 320x240, 40 frames a demo with 1 dataset seed (" in md and "(2 workers)" in md


def test_bench_seeds_bad_input_is_one_line(tmp_path, capsys):
    err = _fails(["bench", "seeds", "--seeds", "0,x", "--out", str(tmp_path / "o")], capsys)
    assert "--seeds" in err
    err = _fails(["bench", "seeds", "--preset", "nope", "--seeds", "0", "--out", str(tmp_path / "o")], capsys)
    assert "preset" in err
    err = _fails(["bench", "seeds", "--seeds", "0", "--width", "100", "--height", "5000", "--out", str(tmp_path / "o")], capsys)
    assert "--height" in err and "too large" in err and not (tmp_path / "o").exists()
