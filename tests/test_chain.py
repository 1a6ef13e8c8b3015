"""kinematics.chain: one tracked body moved by a serial chain of joints, one joint at a time."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinograph.kinematics import se3, select_structure
from kinograph.kinematics.chain import latent_chain, motion_phases
from kinograph.types import PoseTrack

UP = np.array([0.0, -0.93, -0.37]) / np.linalg.norm([0.0, -0.93, -0.37])  # a camera looking down at a desk


def _ramp(n: int, a: int, b: int, amount: float) -> np.ndarray:
    """0 before frame a, amount after b, a smooth (cosine) ramp between."""
    t = np.clip((np.arange(n) - a) / (b - a), 0.0, 1.0)
    return amount * (1 - np.cos(np.pi * t)) / 2


def _T(R=None, t=None):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def _rot(axis, angle, origin):
    R = se3.quat_to_matrix(se3.axis_angle_quat(np.asarray(axis, float), np.asarray(angle, float)))
    return _T(R, np.asarray(origin) - R @ np.asarray(origin))


def monitor_track(order=("swivel", "lift", "tilt"), noise=(0.0007, 0.002), seed=0, n=200):
    """A monitor screen's poses: base swivel about UP through the base, neck lift along UP,
    screen tilt about a horizontal axis at the neck's top; each joint moves in its own phase, in
    ``order`` of time. Returns the track and the true axes by joint."""
    base = np.array([0.0, 0.3, 1.5])
    tilt_axis = np.cross(UP, [0.0, 0.0, 1.0])
    tilt_axis /= np.linalg.norm(tilt_axis)
    windows = {name: (20 + 60 * i, 50 + 60 * i) for i, name in enumerate(order)}
    q_sw = _ramp(n, *windows["swivel"], 0.5)
    q_li = _ramp(n, *windows["lift"], 0.09)
    q_ti = _ramp(n, *windows["tilt"], 0.35)
    top0 = base + 0.35 * UP
    screen0 = top0 + np.array([0.0, 0.0, -0.04])
    rng = np.random.default_rng(seed)
    P, Q = [], []
    for k in range(n):
        T = _rot(UP, q_sw[k], base) @ _T(t=q_li[k] * UP) @ _rot(tilt_axis, q_ti[k], top0)
        p = T[:3, :3] @ screen0 + T[:3, 3]
        P.append(p + rng.normal(0, noise[0], 3))
        dq = se3.rotvec_to_quat(rng.normal(0, noise[1], 3))
        Q.append(se3.quat_multiply(dq, se3.matrix_to_quat(T[:3, :3])))
    track = PoseTrack(np.array(P), np.array(Q), np.arange(n) / 30.0, None, "screen", "camera0")
    return track, {"swivel": UP, "lift": UP, "tilt": tilt_axis}


def _world(n):
    return PoseTrack(np.zeros((n, 3)), np.tile([0, 0, 0, 1.0], (n, 1)), np.arange(n) / 30.0, None, "world", "camera0")


def _angle(a, b):
    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b)))))


@pytest.mark.parametrize("order", [("swivel", "lift", "tilt"), ("tilt", "lift", "swivel"), ("lift", "tilt", "swivel")])
def test_the_chain_behind_one_tracked_body_is_recovered_whatever_order_the_joints_moved_in(order):
    track, axes = monitor_track(order)
    chain = latent_chain(track, UP)
    assert chain is not None
    assert [p.type for p in chain.phases] == ["revolute" if o != "lift" else "prismatic" for o in order]
    # from the support up: the swivel nearest the world, then the lift, then the tilt
    assert [order[i] for i in chain.order] == ["swivel", "lift", "tilt"]
    tracks = {"world": _world(len(track)), "L1": chain.links[0], "L2": chain.links[1], "screen": chain.links[2]}
    g = select_structure(tracks)
    edges = {frozenset((j.parent, j.child)): j for j in g.joints}
    want = {("world", "L1"): ("revolute", axes["swivel"]), ("L1", "L2"): ("prismatic", axes["lift"]),
            ("L2", "screen"): ("revolute", axes["tilt"])}
    assert set(edges) == {frozenset(k) for k in want}
    for k, (ty, axis) in want.items():
        j = edges[frozenset(k)]
        assert j.type == ty
        assert _angle(j.axis, axis) < 3.0
    # the last link is the body as tracked
    np.testing.assert_allclose(chain.links[-1].positions, track.positions)


def test_without_a_vertical_the_chain_follows_the_order_the_joints_moved_in():
    track, _ = monitor_track(("tilt", "swivel", "lift"))
    chain = latent_chain(track, None)
    assert chain is not None and chain.order == (0, 1, 2)


def test_one_joint_moved_twice_is_no_chain():
    n = 200
    q = _ramp(n, 20, 60, 0.6) + _ramp(n, 110, 150, 0.5)
    origin = np.array([0.3, 0.0, 1.2])
    P, Q = [], []
    for k in range(n):
        T = _rot([0.0, 1.0, 0.0], q[k], origin)
        P.append(T[:3, :3] @ np.array([0.0, 0.0, 1.2]) + T[:3, 3])
        Q.append(se3.matrix_to_quat(T[:3, :3]))
    track = PoseTrack(np.array(P), np.array(Q), None, None, "door", "camera0")
    assert len(motion_phases(track)) == 2
    assert latent_chain(track, UP) is None


def test_a_free_body_is_no_chain():
    """A hand's motion: two phases separated by a rest, each a wandering 6-DOF path."""
    rng = np.random.default_rng(3)
    n = 200
    steps = rng.normal(0, 1, (n, 3)).cumsum(axis=0)
    move = np.zeros(n, bool)
    move[20:70] = move[110:170] = True
    vel = np.where(move[:, None], 0.004 * np.sin(np.arange(n)[:, None] / 7.0 + np.array([0, 1, 2])) + 0.001 * steps / 10, 0)
    P = np.array([0.0, 0.0, 1.2]) + vel.cumsum(axis=0)
    rv = np.where(move[:, None], 0.01 * np.cos(np.arange(n)[:, None] / 5.0 + np.array([2, 0, 1])), 0).cumsum(axis=0)
    track = PoseTrack(P, se3.rotvec_to_quat(rv), None, None, "hand", "camera0")
    assert len(motion_phases(track)) >= 2
    assert latent_chain(track, UP) is None


def test_joints_that_move_together_are_no_chain():
    n = 200
    q1, q2 = _ramp(n, 40, 120, 0.5), _ramp(n, 40, 120, 0.08)
    base = np.array([0.0, 0.3, 1.5])
    P, Q = [], []
    for k in range(n):
        T = _rot(UP, q1[k], base) @ _T(t=q2[k] * np.array([1.0, 0.0, 0.0]))
        P.append(T[:3, :3] @ (base + 0.3 * UP) + T[:3, 3])
        Q.append(se3.matrix_to_quat(T[:3, :3]))
    track = PoseTrack(np.array(P), np.array(Q), None, None, "screen", "camera0")
    assert latent_chain(track, UP) is None


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(-np.pi, np.pi), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_the_chain_does_not_change_under_a_rigid_transform_of_the_world(angle, x, y, z):
    track, _ = monitor_track(("lift", "swivel", "tilt"))
    axis = se3.normalize(np.array([x, y, z]) + [0.0, 0.0, 1e-3])
    R = se3.quat_to_matrix(se3.axis_angle_quat(axis, np.array(angle)))
    t = np.array([x, y, z])
    a = latent_chain(track, UP)
    b = latent_chain(track.transformed(R, t), R @ UP)
    assert a is not None and b is not None
    assert [p.type for p in a.phases] == [p.type for p in b.phases]
    assert a.order == b.order
    for pa, pb in zip(a.phases, b.phases):
        assert _angle(R @ pa.axis, pb.axis) < 0.5


def test_vision_keeps_a_screen_moved_by_three_joints_and_adds_the_two_links_nobody_saw():
    """The analytic renderer: a textured screen swivelled, lifted and tilted (its stand unseen)."""
    from kinograph.vision import VisionConfig, analyse, track_frames
    from kinograph.vision import synthetic as S
    from kinograph.vision.geometry import Intrinsics

    intr = Intrinsics(262.5, 262.5, 159.5, 119.5, 320, 240)
    T = 150
    scene = S.monitor_scene(intr, T)
    traj, _, _ = track_frames(S.frames(scene, T, np.random.default_rng(0)), intr, VisionConfig())
    up = np.array([0.0, -1.0, 0.0])
    parts, *_ = analyse(traj, VisionConfig(), np.arange(T) / 30.0, up=up)
    tracked = [p for p in parts if p.latent_of is None]
    latent = [p for p in parts if p.latent_of is not None]
    assert len(tracked) == 1 and len(latent) == 2, [(p.name, p.n_trajectories, p.latent_of) for p in parts]
    assert all(p.latent_of == tracked[0].name and p.n_trajectories == 0 for p in latent)
    assert [ty for _, _, ty in tracked[0].chain_phases] == ["prismatic", "revolute", "revolute"]
    tracks = {"world": _world(T), **{p.name: p.track for p in parts}}
    g = select_structure(tracks)
    by_child = {j.child: j for j in g.joints}
    l1, l2 = latent[0].name, latent[1].name
    assert by_child[l1].parent == "world" and by_child[l1].type == "revolute"
    assert _angle(by_child[l1].axis, up) < 3.0
    assert {by_child[l2].parent, by_child[l2].type} == {l1, "prismatic"}
    assert _angle(by_child[l2].axis, up) < 3.0
    j = by_child[tracked[0].name]
    assert j.parent == l2 and j.type == "revolute" and _angle(j.axis, [1.0, 0.0, 0.0]) < 5.0


def test_vision_without_latent_chains_rejects_that_screen_as_a_free_body():
    from kinograph.vision import VisionConfig, analyse, track_frames
    from kinograph.vision import synthetic as S
    from kinograph.vision.geometry import Intrinsics

    intr = Intrinsics(262.5, 262.5, 159.5, 119.5, 320, 240)
    T = 150
    cfg = VisionConfig(latent_chains=False)
    traj, _, _ = track_frames(S.frames(S.monitor_scene(intr, T), T, np.random.default_rng(0)), intr, cfg)
    parts, _, _, rejected, _, _ = analyse(traj, cfg, np.arange(T) / 30.0, up=np.array([0.0, -1.0, 0.0]))
    assert parts == []
    assert any("free body" in r.reason for r in rejected)
