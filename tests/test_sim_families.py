"""Random articulated objects (kinograph.sim.families) and the objects benchmark's splits."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import hashlib
import json

import numpy as np
import pytest

from kinograph.errors import InputError
from kinograph.kinematics import se3
from kinograph.sim.families import FAMILIES, build, draw_params, parse_name


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_family_compiles_for_20_seeds(family):
    """Every family gives MJCF that MuJoCo compiles, with its moving parts' joints as declared."""
    import mujoco

    for seed in range(20):
        obj = build(f"random:{family}", np.random.default_rng(seed))
        m = obj.spec.compile()
        assert 1 <= len(obj.parts) <= 3
        for p in obj.parts:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, obj.joints[p])
            assert j >= 0 and m.jnt_bodyid[j] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, p)
            assert obj.parents[p] == "world" or obj.parents[p] in obj.parts
        moved = {j for a in obj.actions for j in a.targets}
        assert moved == {obj.joints[p] for p in obj.parts}
        assert all(t.body in obj.parts for t in obj.tags)
        assert obj.narration is not None


def test_build_is_deterministic_per_seed():
    a = build("random:cabinet", np.random.default_rng(3))
    b = build("random:cabinet", np.random.default_rng(3))
    c = build("random:cabinet", np.random.default_rng(4))
    assert a.spec.to_xml() == b.spec.to_xml()
    assert a.spec.to_xml() != c.spec.to_xml()


def test_pinned_parameters():
    for seed in range(5):
        obj = build("random:cabinet,doors=2,drawers=0", np.random.default_rng(seed))
        assert sorted(obj.parts) == ["door0", "door1"]
        obj = build("random:fridge,doors=1,freezer=1", np.random.default_rng(seed))
        assert sorted(obj.parts) == ["door0", "freezer"]


@pytest.mark.parametrize("name, words", [
    ("random:teapot", "unknown object family 'teapot'"),
    ("random:cabinet,doors=9", "doors=9 is out of range (0-4"),
    ("random:cabinet,doors=x", "expected an integer"),
    ("random:cabinet,wheels=2", "not a parameter of cabinet"),
    ("random:cabinet,doors=0,drawers=0", "needs at least one door or drawer"),
    ("random:cabinet,doors=3,drawers=3", "at most 4 doors and drawers together"),
])
def test_bad_family_names(name, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(")):
        fam, pinned = parse_name(name)
        draw_params(fam, pinned, np.random.default_rng(0), name)


def test_bad_family_on_the_command_line(cli, tmp_path):
    code, out, err = cli(["simulate", "random:cabinet,doors=7", "--out", str(tmp_path / "x"), "--frames", "10"])
    assert code == 2
    assert err.strip().count("\n") == 0 and "doors=7 is out of range" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def _rel_motion(T0: np.ndarray, Ti: np.ndarray) -> np.ndarray:
    return Ti @ np.linalg.inv(T0)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_render_deterministic_and_groundtruth_matches_joints(family, tmp_path):
    """Two renders of one seed are byte-identical; every joint of groundtruth.json moves its child
    (relative to its parent) exactly as a rotation about / translation along its axis by q."""
    from kinograph.io.demo import Demo
    from kinograph.sim import simulate

    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        simulate(f"random:{family}", d, seed=11, frames=16, width=96, height=72)
    for sub in ("rgb", "depth"):
        fa = sorted((a / sub).iterdir())
        assert [hashlib.sha256(f.read_bytes()).hexdigest() for f in fa] == [
            hashlib.sha256((b / sub / f.name).read_bytes()).hexdigest() for f in fa]
    assert (a / "captions.txt").read_text() == (b / "captions.txt").read_text()
    gt = Demo.open(a).groundtruth
    assert gt.object.startswith(f"random:{family}")
    tracks = gt.parts

    def T(name, i):
        if name == "world":
            return np.eye(4)
        tr = tracks[name]
        return se3.to_matrix(tr.positions[i], tr.orientations[i])

    moved = 0
    for j in gt.graph.joints:
        q = np.asarray(j.q, float)
        Tp0 = T(j.parent, 0)
        axis = Tp0[:3, :3].T @ np.asarray(j.axis)                      # in the parent's frame
        origin = (np.linalg.inv(Tp0) @ np.r_[np.asarray(j.origin), 1.0])[:3]
        rel0 = np.linalg.inv(T(j.parent, 0)) @ T(j.child, 0)
        for i in range(len(q)):
            dq = q[i] - q[0]
            M = np.eye(4)
            if j.type == "revolute":
                R = se3.quat_to_matrix(se3.rotvec_to_quat(axis * dq))
                M[:3, :3] = R
                M[:3, 3] = origin - R @ origin
            else:
                M[:3, 3] = axis * dq
            rel = np.linalg.inv(T(j.parent, i)) @ T(j.child, i)
            assert np.allclose(rel, M @ rel0, atol=2e-4), (j.child, i)
        moved += float(np.ptp(q)) > 1e-3
    assert moved >= 1
    caps = (a / "captions.txt").read_text().splitlines()
    assert len(caps) == 5 and all(c.strip() for c in caps)


def test_objects_splits_are_disjoint_and_paper_unchanged():
    from kinograph.sim.dataset import jobs_for

    train = {j.seed for j in jobs_for("objects-train", 0)}
    test = jobs_for("objects-test", 0)
    quick = jobs_for("objects-quick", 0)
    assert len(test) >= 200 and len(quick) >= 60
    assert not train & {j.seed for j in test}
    assert {(j.name, j.seed, j.knobs) for j in quick} <= {(j.name, j.seed, j.knobs) for j in test}
    assert {j.object for j in test if j.object.startswith("random:")} == {f"random:{f}" for f in FAMILIES}
    third = {j.object for j in test} - {f"random:{f}" for f in FAMILIES}
    train_third = {j.object for j in jobs_for("objects-train", 0)} - {f"random:{f}" for f in FAMILIES}
    assert third and train_third and not third & train_third      # split by fixture
    # the paper preset's demo seeds are what they always were (its figures stay comparable)
    paper = jobs_for("paper", 0)
    assert paper[0].name == "door_00" and paper[0].seed == 2968811710 and paper[0].knobs == ()


def test_joint_errors_on_known_offsets():
    """The benchmark's joint figures: a perfect estimate scores zero; a tilted axis and a shifted
    hinge score what they were offset by."""
    from dataclasses import replace

    from kinograph.eval.objects import joint_errors
    from kinograph.types import Joint, KinematicGraph, PoseTrack

    n = 50
    q = np.linspace(0, 1.0, n)
    truth_j = Joint("world", "door", "revolute", np.array([0.0, 1.0, 0.0]), np.array([0.5, 0.0, 2.0]), (0.0, 1.0), q)
    truth = KinematicGraph(["world", "door"], [truth_j], "camera0")
    parts = {"door": PoseTrack(np.tile([0.9, 0.0, 2.0], (n, 1)), np.tile([0, 0, 0, 1.0], (n, 1)))}
    same = joint_errors(KinematicGraph(["world", "p1"], [replace(truth_j, child="p1")], "camera0"), truth, {"p1": "door"}, parts)
    assert same[0]["found"] and same[0]["type_right"] and same[0]["axis_deg"] == pytest.approx(0, abs=1e-6)
    assert same[0]["origin_mm"] == pytest.approx(0, abs=1e-6) and same[0]["range_rel"] == 0 and same[0]["lost"] is False
    tilt = np.array([0.0, np.cos(np.radians(5)), np.sin(np.radians(5))])
    q_half = q.copy()
    q_half[n // 2:] = np.nan
    est = replace(truth_j, child="p1", axis=tilt, origin=np.array([0.52, 0.0, 2.0]), range=(0.0, 0.5), q=q_half)
    r = joint_errors(KinematicGraph(["world", "p1"], [est], "camera0"), truth, {"p1": "door"}, parts)[0]
    assert r["axis_deg"] == pytest.approx(5.0, abs=1e-6)
    assert r["origin_mm"] == pytest.approx(20.0, abs=0.5)
    assert r["range_rel"] == pytest.approx(0.5) and r["lost"] is True
    wrong = joint_errors(KinematicGraph(["world", "p1"], [replace(est, type="prismatic")], "camera0"), truth, {"p1": "door"}, parts)[0]
    assert wrong["found"] and not wrong["type_right"] and wrong["axis_deg"] is None
    none = joint_errors(None, truth, {}, parts)[0]
    assert not none["found"]


@pytest.mark.slow
def test_objects_bench_one_demo(tmp_path):
    """evaluate_object_demo runs the whole pipeline on a random object and scores it."""
    from kinograph.eval.objects import aggregate, evaluate_object_demo, render_markdown
    from kinograph.sim import simulate

    simulate("random:chest,drawer=0", tmp_path / "chest_00", seed=2, width=320, height=240)
    r = evaluate_object_demo(tmp_path / "chest_00")
    assert r["family"] == "random:chest" and r["n_truth"] == 1
    assert set(r["vision"]) >= {"s_s", "s_h", "joints"}
    agg = aggregate([r])
    md = render_markdown({"meta": {"command": "x", "split": "test", "preset": "p", "seed": 0, "width": 320, "height": 240,
                                   "seconds": 1.0, "workers": 1, "render_s": 0.0, "n_demos": 1}, "aggregate": agg, "demos": [r]})
    assert "random:chest" in md
    json.dumps(r)


def test_lost_parts_are_attributed_to_the_rule_that_rejected_them():
    """A true part vision did not report is put down to the rejected candidate that matches it
    (the longest-seen one), or to "never proposed"; the rule is named without its particulars."""
    from kinograph.eval.objects import NOT_PROPOSED, aggregate, lost_to, rule_of
    from kinograph.types import PoseTrack
    from kinograph.vision.pipeline import Rejected

    assert rule_of("the surface of part2, tracked in depth, which sees more of its motion (40 % of it seen here)") == \
        "the surface of another, tracked in depth, which sees more of its motion"
    assert rule_of("depth body: follows candidate 3 loosely while it moves (hand)") == \
        "depth body: follows another loosely while it moves"
    assert rule_of("attached to part1 for 55% of the time") == "attached to another for most of the time"
    n = 60
    t = np.linspace(0.0, 1.2, n)
    q = np.stack([np.zeros(n), np.sin(t / 2), np.zeros(n), np.cos(t / 2)], 1)
    door = PoseTrack(np.tile([0.3, 0.0, 2.0], (n, 1)), q, None, np.ones(n, bool), "door")
    far = PoseTrack(np.tile([0.3, 0.0, 2.0], (n, 1)) + [[0.0, 0.5, 0.0]] * np.linspace(0, 1, n)[:, None],
                    np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), None, np.ones(n, bool), "x")
    short = PoseTrack(door.positions, door.orientations, None, np.arange(n) < 10, "s")
    rejected = [Rejected(1, "short-lived", 9, 10, track=short), Rejected(2, "static: moves within its pose noise", 30, 60,
                                                                          track=door),
                Rejected(3, "no 1-DOF joint explains its motion (free body: hand/arm)", 20, 60, track=far),
                Rejected(4, "few trajectories", 3, 0)]
    from kinograph.eval.objects import rejected_rows

    rows = rejected_rows(rejected, {"door": door})
    assert lost_to("door", rows) == "static: moves within its pose noise"
    assert lost_to("door", rows[2:]) == NOT_PROPOSED
    demos = [{"name": f"d{i}", "family": "f", "lost_to": {"door": "static"},
              "timings": {k: 0.0 for k in ("vision", "language", "fit", "fusion")},
              **{m: {"s_v": 0, "s_s": 0, "s_h": 0, "joints": []} for m in ("vision", "caption")}} for i in range(2)]
    assert aggregate(demos)["total"]["lost_to"] == {"static": 2}
    assert [r["matches"] for r in rows] == [["door"], ["door"], [], []]
    demos[0]["rejected"] = rows
    assert aggregate(demos)["total"]["rejections"]["short-lived"] == [1, 0]
    assert aggregate(demos)["total"]["rejections"]["few trajectories"] == [0, 1]


def test_vision_settings_for_ablations(cli, tmp_path):
    """bench objects --set NAME=VALUE changes one VisionConfig field; a bad one is one line, exit 2."""
    from kinograph.eval.objects import parse_settings, vision_config
    from kinograph.vision import VisionConfig

    v = parse_settings(["min_seen_fraction=0", "latent_chains=false", "work_size=[320, 240]"])
    cfg = vision_config(v)
    assert cfg.min_seen_fraction == 0.0 and isinstance(cfg.min_seen_fraction, float)
    assert cfg.latent_chains is False and cfg.work_size == (320, 240)
    assert vision_config({}) == VisionConfig()
    for bad, words in ((["nonsense=1"], "not a setting"), (["latent_chains=3"], "expected a bool"),
                       (["min_seen_fraction"], "NAME=VALUE"), (["max_features=many"], "expected a int")):
        with pytest.raises(InputError, match=words):
            vision_config(parse_settings(bad))
    code, out, err = cli(["bench", "objects", "--split", "train", "--set", "nonsense=1", "--out", str(tmp_path / "o")])
    assert code == 2 and "not a setting" in err and err.strip().count("\n") == 0 and "Traceback" not in err
    assert not (tmp_path / "o").exists()
