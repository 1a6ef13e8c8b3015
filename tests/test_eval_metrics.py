"""The paper's §4.A metrics (S_v, S_h, S_s, e_param), part matching and Table II failure classes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinograph.eval.metrics import (
    EdgeLanguage,
    axis_angle_deg,
    classify,
    dictionary_verdict,
    edge_language,
    map_parts,
    score_graph,
)
from kinograph.kinematics import se3
from kinograph.types import Joint, KinematicGraph, PoseTrack


def J(parent, child, type_, axis=(0.0, 1.0, 0.0), params=None):
    return Joint(parent, child, type_, np.asarray(axis, float), np.zeros(3), (0.0, 1.0), np.zeros(3),
                 params=params or {})


def G(*joints):
    parts = ["world"]
    for j in joints:
        for p in (j.parent, j.child):
            if p not in parts:
                parts.append(p)
    return KinematicGraph(parts, list(joints), "camera0")


# the monitor: world -revolute- base -prismatic- neck -revolute- screen
TRUTH = G(J("world", "base", "revolute", (0, 1, 0)), J("base", "neck", "prismatic", (0, -1, 0)),
          J("neck", "screen", "revolute", (1, 0, 0)))
MAP = {"p1": "base", "p2": "neck", "p3": "screen"}


def tilt(axis, deg):
    """``axis`` rotated by ``deg`` degrees about an orthogonal direction."""
    a = np.asarray(axis, float)
    o = np.cross(a, [0.3, 0.5, 0.8])
    o /= np.linalg.norm(o)
    return np.cos(np.radians(deg)) * a + np.sin(np.radians(deg)) * o


def test_perfect_graph_is_hard_and_soft_success_with_axis_error():
    est = G(J("world", "p1", "revolute", tilt((0, 1, 0), 3.0)), J("p1", "p2", "prismatic", (0, 1, 0)),
            J("p2", "p3", "revolute", tilt((1, 0, 0), 6.0)))
    s = score_graph(est, TRUTH, MAP)
    assert (s.n_truth, s.n_vision, s.n_spurious) == (3, 3, 0)
    assert s.s_v and s.s_h and s.s_s
    # the prismatic axis is reversed: sign-free, 0°
    assert s.e_param_deg == pytest.approx((3.0 + 0.0 + 6.0) / 3, abs=1e-6)
    assert not s.missing


def test_reversed_edge_direction_is_the_same_joint():
    est = G(J("p1", "world", "revolute"), J("p1", "p2", "prismatic"), J("p3", "p2", "revolute", (1, 0, 0)))
    s = score_graph(est, TRUTH, MAP)
    assert s.s_h and s.s_s


def test_fewer_parts_correct_subgraph_is_soft_not_hard():
    est = G(J("world", "p1", "revolute"), J("p1", "p2", "prismatic"))
    s = score_graph(est, TRUTH, {"p1": "base", "p2": "neck"})
    assert s.n_vision == 2 and not s.s_v
    assert s.s_s and not s.s_h
    assert s.missing == (("neck", "screen", "revolute"),)


def test_one_wrong_type_fails_both():
    est = G(J("world", "p1", "revolute"), J("p1", "p2", "revolute"), J("p2", "p3", "revolute", (1, 0, 0)))
    s = score_graph(est, TRUTH, MAP)
    assert s.s_v and not s.s_s and not s.s_h
    # e_param only over the correctly typed edges
    assert s.e_param_deg == pytest.approx(0.0, abs=1e-6)
    assert [c.correct for c in s.edges] == [True, False, True]


def test_edge_skipping_a_missed_part_is_not_an_edge_of_the_truth():
    # vision missed the base: world -> neck is a path in G*, not an edge
    est = G(J("world", "p2", "prismatic"))
    s = score_graph(est, TRUTH, {"p2": "neck"})
    assert not s.s_s and not s.s_h
    assert s.edges[0].truth_type is None and not s.edges[0].in_truth


def test_spurious_part_fails_soft_success():
    est = G(J("world", "p1", "revolute"), J("world", "junk", "rigid"))
    s = score_graph(est, TRUTH, {"p1": "base"})
    assert s.n_spurious == 1 and s.n_vision == 2
    assert not s.s_s and not s.s_h
    assert s.edges[1].truth_parent == "world" and s.edges[1].truth_child is None


def test_no_part_found_fails_everything():
    s = score_graph(None, TRUTH, {}, n_vision=0)
    assert s.n_vision == 0 and not s.s_v and not s.s_h and not s.s_s and s.e_param_deg is None
    assert len(s.missing) == 3


def test_correct_rigid_edge_has_no_axis_error():
    truth = G(J("world", "a", "rigid"))
    s = score_graph(G(J("world", "x", "rigid", (0, 0, 0))), truth, {"x": "a"})
    assert s.s_h and s.s_s and s.e_param_deg is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.floats(0.1, 10), st.sampled_from([-1.0, 1.0]))
def test_axis_angle_is_sign_and_scale_free(a, b, scale, sign):
    a, b = np.array(a), np.array(b)
    if np.linalg.norm(a) < 1e-3 or np.linalg.norm(b) < 1e-3:
        return
    e = axis_angle_deg(a, b)
    assert 0.0 <= e <= 90.0 + 1e-9
    assert axis_angle_deg(sign * scale * a, b) == pytest.approx(e, abs=1e-6)
    assert axis_angle_deg(b, a) == pytest.approx(e, abs=1e-9)


# ----------------------------------------------------------------------------------------------
# Table II classes
def test_dictionary_verdict():
    assert dictionary_verdict(["slide"]) == "prismatic"
    assert dictionary_verdict(["spin", "rotate"]) == "revolute"
    assert dictionary_verdict(["pull"]) == "ambiguous"          # in both lists
    assert dictionary_verdict([]) == "ambiguous"                # no mention
    assert dictionary_verdict(["slide", "spin"]) == "ambiguous"  # contradicting verbs


DRAWER = G(J("world", "top", "prismatic", (0, 0, 1)))


def _wrong():
    est = G(J("world", "p1", "revolute", (0, 0, 1)))
    return est, score_graph(est, DRAWER, {"p1": "top"})


def test_classify_success_and_vision():
    est = G(J("world", "p1", "prismatic", (0, 0, 1)))
    assert classify(score_graph(est, DRAWER, {"p1": "top"}), {}, dictionary=True) == "success"
    assert classify(score_graph(None, DRAWER, {}, n_vision=0), {}, dictionary=False) == "vision"
    spur = score_graph(G(J("world", "p1", "prismatic")), DRAWER, {})
    assert classify(spur, {}, dictionary=False) == "vision"


def test_classify_ambiguous_verb_or_no_mention():
    _, s = _wrong()
    assert classify(s, {("world", "p1"): EdgeLanguage(("pull",), ("ambiguous",))}, dictionary=True) == "ambiguous"
    assert classify(s, {("world", "p1"): EdgeLanguage(("pull",), ("revolute",))}, dictionary=False) == "ambiguous"
    assert classify(s, {}, dictionary=False) == "ambiguous"  # the caption gave no usable mention


def test_classify_word_embedding_failure_vs_other():
    _, s = _wrong()
    lang = {("world", "p1"): EdgeLanguage(("slide",), ("ambiguous",))}
    assert classify(s, lang, dictionary=False) == "wa"     # dictionary clear, embedding was not
    assert classify(s, lang, dictionary=True) == "other"   # the oracle was right: vision outweighed it
    lang_ok = {("world", "p1"): EdgeLanguage(("slide",), ("prismatic",))}
    assert classify(s, lang_ok, dictionary=False) == "other"


def test_edge_language_reads_fusion_mentions():
    m = [{"noun": "drawer", "head": "drawer", "verb": "slide", "type": "prismatic", "p": {}}]
    g = G(J("world", "p1", "prismatic", params={"mentions": m}), J("p1", "p2", "rigid"))
    lang = edge_language(g)
    assert lang[("world", "p1")] == EdgeLanguage(("slide",), ("prismatic",))
    assert lang[("p1", "p2")] == EdgeLanguage((), ())


# ----------------------------------------------------------------------------------------------
# part matching
def _door(n=40, axis=(0.0, 1.0, 0.0), hinge=(0.5, 0.0, 2.0)):
    """A door rotating 80° about a vertical hinge: body frame at the hinge (truth)."""
    ang = np.linspace(0, np.radians(80), n)
    q = np.stack([se3.rotvec_to_quat(np.asarray(axis) * a) for a in ang])
    p = np.tile(hinge, (n, 1))
    return PoseTrack(p, q, np.arange(n) / 30.0, None, "door", "camera0")


def _perceived(truth: PoseTrack, point, noise=0.0, rng=None):
    """What vision reports: a reference point on the part carried by the truth motion, and the
    orientation relative to the first frame."""
    ip, iq = se3.invert(truth.positions[0], truth.orientations[0])
    n = len(truth)
    Mp, Mq = se3.compose(truth.positions, truth.orientations, np.broadcast_to(ip, (n, 3)), np.broadcast_to(iq, (n, 4)))
    c = Mp + se3.rotate(Mq, np.broadcast_to(np.asarray(point, float), (n, 3)))
    if noise:
        c = c + rng.normal(0, noise, c.shape)
    return PoseTrack(c, Mq, truth.timestamps, None, "p", "camera0")


def test_map_parts_matches_and_flags_spurious():
    rng = np.random.default_rng(0)
    door = _door()
    parts = {"part1": _perceived(door, (0.9, -0.3, 2.0), 0.002, rng)}
    # a spurious cluster: translating 30 cm sideways, not rotating like the door
    n = len(door)
    parts["part2"] = PoseTrack(np.c_[np.linspace(0, 0.3, n), np.zeros(n), np.full(n, 1.5)],
                               np.tile([0, 0, 0, 1.0], (n, 1)), door.timestamps, None, "part2", "camera0")
    m = map_parts(parts, {"door": door})
    assert m.mapping == {"part1": "door"}
    assert m.spurious == ("part2",)
    assert all("matched" in e for e in m.errors)


def test_map_parts_rejects_a_bad_match():
    door = _door()
    other = _door(axis=(1.0, 0.0, 0.0))
    m = map_parts({"part1": _perceived(other, (0.9, -0.3, 2.0))}, {"door": door})
    assert m.mapping == {} and m.spurious == ("part1",)
    assert math.isfinite(m.errors[0]["translation_mm_median"])


def _door_late(n=120, moving=20, swing=np.radians(40)):
    """A door at rest for n − moving frames, then swung by ``swing`` in its last ``moving``."""
    ang = np.r_[np.zeros(n - moving), np.linspace(0, swing, moving)]
    q = np.stack([se3.rotvec_to_quat(np.array([0.0, 1.0, 0.0]) * a) for a in ang])
    return PoseTrack(np.tile((0.5, 0.0, 2.0), (n, 1)), q, np.arange(n) / 30.0, None, "door", "camera0")


def test_a_part_still_while_the_truth_moves_for_a_few_frames_is_not_that_part():
    door = _door_late()
    n = len(door)
    follows = _perceived(door, (0.9, -0.3, 2.0))
    # still all along: its median error over all frames is ~0, since the door rests 100 of 120
    still = PoseTrack(np.tile((0.9, -0.3, 2.0), (n, 1)), np.tile([0, 0, 0, 1.0], (n, 1)), door.timestamps,
                      None, "p", "camera0")
    # the hand that opens it: moves the same way, twice as far
    hand_p = follows.positions + (follows.positions - follows.positions[0])
    hand = PoseTrack(hand_p, follows.orientations, door.timestamps, None, "p", "camera0")
    assert map_parts({"part1": follows}, {"door": door}).mapping == {"part1": "door"}
    for wrong in (still, hand):
        m = map_parts({"part1": wrong}, {"door": door})
        assert m.mapping == {}, m.errors
        assert m.errors[0]["translation_mm_median"] < 50 < m.errors[0]["moving_translation_mm_median"]


@pytest.mark.parametrize("label, part, parts, right", [
    ("back wheel", "rear_wheel", ["frame", "front_wheel", "rear_wheel"], True),    # back = rear
    ("back wheel", "front_wheel", ["frame", "front_wheel", "rear_wheel"], False),  # the other wheel
    ("wheel", "front_wheel", ["frame", "front_wheel", "rear_wheel"], True),        # either wheel
    ("wheels", "rear_wheel", ["frame", "front_wheel", "rear_wheel"], True),
    ("bicycle frame", "frame", ["frame", "front_wheel", "rear_wheel"], True),
    ("oven door", "mw_door", ["mw_door"], True),
    ("fridge door", "fridge_door", ["fridge_door"], True),
    ("handle", "fridge_door", ["fridge_door"], False),          # another thing's word
    ("refrigerator", "fridge_door", ["fridge_door"], False),    # the whole object
    ("monitor base", "base", ["base", "neck", "screen"], True),
    ("monitor", "screen", ["base", "neck", "screen"], False),
    ("top drawer", "bottom_drawer", ["top_drawer", "bottom_drawer"], False),
])
def test_names_part(label, part, parts, right):
    from kinograph.eval.metrics import names_part

    assert names_part(label, part, parts) is right


def test_label_score_counts_matched_parts_only():
    from kinograph.eval.metrics import label_score

    s = label_score({"part1": "seat", "part2": "seat", "part3": "backrest"},
                    {"world": "world", "part1": "seat", "part2": "backrest"}, ["seat", "backrest"])
    assert s == {"named": 2, "right": 1, "matched": 2, "unmatched": 1}
