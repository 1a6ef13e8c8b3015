"""CLI of the language stage: `kinograph ground` and `kinograph bench language`."""

from __future__ import annotations

import json

import pytest

from kinograph.cli import main


def run(args, capsys):
    code = 0
    try:
        main(args)
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


def test_ground_json(capsys):
    code, out, _ = run(["ground", "The drawer is pulled out and the lid rotates.", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert [(m["head"], m["verb"], m["type"]) for m in d["mentions"]] == [("drawer", "pull", "prismatic"), ("lid", "rotate", "revolute")]
    assert [m["patient"] for m in d["mentions"]] == [True, False]  # "is pulled out": passive; "rotates": intransitive
    for m in d["mentions"]:
        assert set(m) == {"noun", "head", "verb", "type", "p", "patient", "verb_type", "cues"}
        assert m["p"]["prismatic"] + m["p"]["revolute"] == pytest.approx(1.0)


def test_ground_grounder_and_nouns_switch(capsys):
    _, out, _ = run(["ground", "He pulls the drawer.", "--grounder", "dictionary", "--no-nouns", "--json"], capsys)
    assert json.loads(out)["mentions"][0]["type"] == "ambiguous"
    _, out, _ = run(["ground", "He pulls the drawer.", "--grounder", "dictionary", "--json"], capsys)
    assert json.loads(out)["mentions"][0]["type"] == "prismatic"
    _, out, _ = run(["ground", "He pulls the drawer.", "-g", "soft", "--margin", "0", "--tie", "0.1", "--json"], capsys)
    assert json.loads(out)["mentions"][0]["type"] in ("prismatic", "revolute")


def test_ground_file(tmp_path, capsys):
    f = tmp_path / "caps.txt"
    f.write_text("The door opens.\n\nA man stands there.\nThe seat spins\n", encoding="utf-8")
    code, out, _ = run(["ground", "--file", str(f), "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert [e["line"] for e in d] == [1, 3, 4]
    assert d[1]["mentions"] == [] and "unchanged" in d[1]["note"]
    assert d[2]["mentions"][0]["verb"] == "spin"


def test_ground_table_output(capsys):
    code, out, _ = run(["ground", "The front wheel keeps spinning."], capsys)
    assert code == 0 and "front wheel" in out and "revolute" in out
    code, out, _ = run(["ground", "qwerty uiop"], capsys)
    assert code == 0 and "no motion verb" in out


@pytest.mark.parametrize(
    "args,msg",
    [
        (["ground", ""], "caption is empty"),
        (["ground"], "either a CAPTION or --file"),
        (["ground", "x", "--file", "y"], "either a CAPTION or --file"),
        (["ground", "--file", "/nonexistent/caps.txt"], "no such file"),
        (["ground", "The door opens.", "-g", "oracle"], "unknown grounder"),
        (["ground", "The door opens.", "-b", "word2vec"], "unknown embedding backend"),
    ],
)
def test_ground_errors_are_one_line(args, msg, capsys):
    code, _, err = run(args, capsys)
    assert code == 2
    assert err.startswith("kinograph: ") and msg in err and err.count("\n") == 1


def test_ground_bad_file(tmp_path, capsys):
    f = tmp_path / "bad.txt"
    f.write_bytes(b"The door opens.\n\xff\xfe\n")
    code, _, err = run(["ground", "-f", str(f)], capsys)
    assert code == 2 and f"{f}:2: not UTF-8" in err
    e = tmp_path / "empty.txt"
    e.write_text("\n\n", encoding="utf-8")
    code, _, err = run(["ground", "-f", str(e)], capsys)
    assert code == 2 and "no captions" in err


def test_bench_language_json_without_speed(capsys):
    code, out, _ = run(["bench", "language", "--no-speed", "-b", "glove", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    rows = d["accuracy"]
    assert [(r["grounder"], r["backend"]) for r in rows] == [("dictionary", "-"), ("hard", "glove"), ("soft", "glove")]
    for r in rows:
        for half in ("dev", "dev2", "test"):
            x = r[half]
            assert x["right"] + x["wrong"] + x["ambiguous"] == x["total"] > 100
    code, _, err = run(["bench", "language", "--no-speed", "-b", "word2vec"], capsys)
    assert code == 2 and "unknown embedding backend" in err


def test_help_texts(capsys):
    for args in (["ground", "--help"], ["bench", "language", "--help"]):
        code, out, _ = run(args, capsys)
        assert code == 0 and "--json" in out
