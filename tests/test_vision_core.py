"""Vision stage: geometry, clustering and pose estimation on synthetic 3-D trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinograph.kinematics import se3
from kinograph.vision.clustering import average_linkage, cluster_trajectories, distance_deviation
from kinograph.vision.config import VisionConfig
from kinograph.vision.geometry import Intrinsics, batch_kabsch, lift, ransac_kabsch
from kinograph.vision.poses import estimate_motion
from kinograph.vision.synthetic import rot_y
from kinograph.vision.tracking import Trajectories

INTR = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)


# ---------------------------------------------------------------------------------------- lift
def test_lift_backprojects_a_plane_and_rejects_edges_and_holes():
    H, W = 240, 320
    depth = np.full((H, W), 2.0, np.float32)
    depth[:, 200:] = 1.0  # a step edge at u = 200
    depth[100:110, 50:60] = 0.0  # a hole
    uv = np.array([[100.0, 50.0], [200.0, 120.0], [55.0, 105.0], [260.0, 30.0], [0.0, 0.0]])
    X, ok = lift(uv, depth, INTR, edge_radius=7)
    assert ok.tolist() == [True, False, False, True, False]
    np.testing.assert_allclose(X[0], INTR.backproject(uv[:1, 0], uv[:1, 1], np.array([2.0]))[0])
    np.testing.assert_allclose(X[3, 2], 1.0)
    assert np.isnan(X[1]).all()


def test_lift_keeps_slanted_surfaces():
    # a plane at 60 degrees to the image plane: large depth gradient but no edge
    H, W = 240, 320
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    n = np.array([np.sin(1.0), 0.0, -np.cos(1.0)])
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1)
    p0 = np.array([0.0, 0.0, 2.0])
    s = (n @ p0) / (rays @ n)
    depth = s.astype(np.float32)
    uv = np.array([[160.0, 120.0], [100.0, 60.0], [220.0, 200.0]])
    X, ok = lift(uv, depth, INTR, edge_radius=7)
    assert ok.all()
    assert np.allclose((X - p0) @ n, 0.0, atol=2e-3)


# ------------------------------------------------------------------------------------- kabsch
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_batch_kabsch_recovers_random_motions(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(4, 6, 3))
    R = np.stack([se3.random_rotation(rng) for _ in range(4)])
    t = rng.normal(size=(4, 3))
    Q = np.einsum("bij,bmj->bmi", R, P) + t[:, None]
    Rh, th = batch_kabsch(P, Q)
    np.testing.assert_allclose(Rh, R, atol=1e-8)
    np.testing.assert_allclose(th, t, atol=1e-8)


def test_ransac_kabsch_with_40_percent_outliers():
    rng = np.random.default_rng(1)
    P = rng.uniform(-0.5, 0.5, (50, 3))
    R = se3.random_rotation(rng)
    t = np.array([0.1, -0.2, 0.3])
    Q = P @ R.T + t + rng.normal(0, 0.002, P.shape)
    out = rng.random(50) < 0.4
    Q[out] += rng.uniform(-0.5, 0.5, (out.sum(), 3))
    Rh, th, inl = ransac_kabsch(P, Q, rng, threshold=0.01, iterations=60)
    assert np.degrees(se3.quat_angle(se3.matrix_to_quat(Rh), se3.matrix_to_quat(R))) < 0.5
    assert np.linalg.norm(th - t) < 0.005
    assert (inl == ~out).mean() > 0.95


# --------------------------------------------------------------------------------- clustering
def test_distance_deviation_matches_brute_force():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(12, 7, 3))
    X[rng.random((12, 7)) < 0.3] = np.nan
    dev, cnt = distance_deviation(X, None, min_common=3)
    for i in range(7):
        for j in range(7):
            m = np.isfinite(X[:, i, 0]) & np.isfinite(X[:, j, 0])
            assert cnt[i, j] == m.sum()
            if m.sum() >= 3:
                d = np.linalg.norm(X[m, i] - X[m, j], axis=1)
                assert dev[i, j] == pytest.approx(d.std(), abs=1e-6)  # float32 inside
            else:
                assert np.isnan(dev[i, j])


def test_average_linkage_ignores_unknown_pairs_and_needs_evidence():
    # two tight groups {0,1,2} and {3,4}; 5 is only known to 0 (rigid) -> joins group 0
    D = np.full((6, 6), np.nan)
    for g in ([0, 1, 2], [3, 4]):
        for i in g:
            for j in g:
                D[i, j] = 0.1
    D[np.ix_([0, 1, 2], [3, 4])] = 5.0
    D[np.ix_([3, 4], [0, 1, 2])] = 5.0
    D[0, 5] = D[5, 0] = 0.1
    lab = average_linkage(D, 1.0)
    assert lab[0] == lab[1] == lab[2]
    assert lab[3] == lab[4] != lab[0]
    assert lab[5] not in (lab[0], lab[3])  # one known pair is not enough evidence (min_links=2)
    D[1, 5] = D[5, 1] = 0.1
    lab = average_linkage(D, 1.0)
    assert lab[5] == lab[0] != lab[3]


def _scene_trajectories(rng, T=80, noise=0.002, n_per=40, short=True):
    """Static background, a door rotating about a vertical axis and a translating drawer;
    trajectories are born and die at random times (short overlaps), plus outliers."""
    bg = rng.uniform([-1, -0.8, 2.5], [1, 0.8, 3.0], (n_per * 2, 3))
    door = rng.uniform([0.0, -0.6, 0.0], [0.7, 0.6, 0.01], (n_per, 3))
    drawer = rng.uniform([-0.8, 0.3, 1.8], [-0.3, 0.6, 1.9], (n_per, 3))
    hinge = np.array([-0.2, 0.0, 2.2])
    frames, tracks, xyz = [], [], []
    tid = 0
    truth = []
    for f in range(T):
        pass
    def door_pose(f):
        a = 1.0 * min(max((f - 10) / 50, 0), 1)
        return rot_y(a), hinge

    def drawer_pose(f):
        return np.eye(3), np.array([0, 0, -0.25 * min(max((f - 30) / 30, 0), 1)])

    bodies = [(bg, lambda f: (np.eye(3), np.zeros(3)), 0), (door, door_pose, 1), (drawer, drawer_pose, 2)]
    for pts, pose, g in bodies:
        for p in pts:
            if short:
                a = int(rng.integers(0, T - 20))
                b = int(min(T, a + rng.integers(20, T)))
            else:
                a, b = 0, T
            for f in range(a, b):
                R, t = pose(f)
                frames.append(f)
                tracks.append(tid)
                xyz.append(R @ p + t + rng.normal(0, noise, 3))
            truth.append(g)
            tid += 1
    # outliers: random-walk trajectories
    for _ in range(10):
        a = int(rng.integers(0, T - 20))
        p = rng.uniform(-1, 1, 3) + [0, 0, 2.5]
        for f in range(a, a + 20):
            p = p + rng.normal(0, 0.02, 3)
            frames.append(f)
            tracks.append(tid)
            xyz.append(p.copy())
        truth.append(-1)
        tid += 1
    order = np.argsort(frames, kind="stable")
    fr = np.array(frames, np.int32)[order]
    tr = np.array(tracks, np.int32)[order]
    X = np.array(xyz, np.float32)[order]
    traj = Trajectories(fr, tr, X, np.zeros((len(fr), 2), np.float32), T, tid)
    return traj, np.array(truth), door_pose, drawer_pose


def test_clustering_recovers_rigid_groups_with_short_tracks_and_outliers():
    rng = np.random.default_rng(3)
    traj, truth, _, _ = _scene_trajectories(rng)
    cl = cluster_trajectories(traj, VisionConfig())
    lab = cl.labels
    # background is cluster 0; door and drawer each map to one cluster, mostly pure
    for g in (1, 2):
        members = lab[truth == g]
        members = members[members > 0]
        assert len(members) >= 0.6 * (truth == g).sum()
        major = np.bincount(members).argmax()
        assert (members == major).mean() > 0.9
        others = lab[(truth != g) & (truth >= 0)]
        assert (others == major).mean() < 0.05
    assert (lab[truth == 0] == 0).mean() > 0.9
    assert (lab[truth == -1] <= 0).mean() >= 0.8  # outliers are noise or background, not parts


def test_pose_tracks_of_short_overlapping_trajectories():
    rng = np.random.default_rng(4)
    traj, truth, door_pose, _ = _scene_trajectories(rng, noise=0.002)
    m = estimate_motion(traj, np.r_[truth == 1, np.zeros(traj.n_tracks - len(truth), bool)], VisionConfig())
    assert m.valid.mean() > 0.9
    f0 = int(np.flatnonzero(m.valid)[0])
    R0, t0 = door_pose(f0)
    for f in np.flatnonzero(m.valid):
        R, t = door_pose(f)
        Rm = R @ R0.T  # true motion since f0
        ang = se3.quat_angle(se3.matrix_to_quat(m.R[f]), se3.matrix_to_quat(Rm))
        assert np.degrees(ang) < 1.0
        c = m.centroid
        pred = Rm @ (c - t0) + t  # centroid carried by the true motion
        assert np.linalg.norm(m.R[f] @ c + m.t[f] - pred) < 0.01


def _door_seen_by_its_hinge_edge_across_a_gap(rng):
    """A door turning about the vertical line x = 0, z = 2 (camera frame; y is the line), 90
    frames: spread door features seen in frames 0–19, features on its hinge edge (1 cm from the
    axis, along it) in frames 0–19 and 60–89, new spread features in frames 60–89; nothing in
    3-D in frames 20–59 while it swings from 20° to 60°."""
    T = 90
    ang = np.radians(np.r_[np.linspace(0, 20, 20), np.linspace(20, 60, 40), np.full(30, 60.0)])
    axis_pt = np.array([0.0, 0.0, 2.0])
    early = np.c_[rng.uniform(0.2, 0.8, 12), rng.uniform(-0.8, 0.8, 12), np.zeros(12)]
    edge = np.c_[np.full(6, 0.01), np.linspace(-0.8, 0.8, 6), np.zeros(6)]
    late = np.c_[rng.uniform(0.2, 0.8, 12), rng.uniform(-0.8, 0.8, 12), np.zeros(12)]
    groups = [(early, range(0, 20)), (edge, list(range(0, 20)) + list(range(60, T))), (late, range(60, T))]
    rows = []
    tid = 0
    for pts, frames in groups:
        for p in pts:
            for f in frames:
                x = rot_y(ang[f]) @ p + axis_pt + rng.normal(0, 0.001, 3)
                rows.append((f, tid, x))
            tid += 1
    rows.sort(key=lambda r: r[0])
    fr = np.array([r[0] for r in rows], np.int32)
    tr = np.array([r[1] for r in rows], np.int32)
    X = np.array([r[2] for r in rows], np.float32)
    return Trajectories(fr, tr, X, np.zeros((len(fr), 2), np.float32), T, tid), ang


@pytest.mark.parametrize("max_gap", [30, 0])
def test_no_pose_is_carried_across_a_gap_by_features_on_a_line(max_gap):
    """The hinge-edge features alone cannot show the door's turn during the gap: registering
    frame 60 from them would keep the rotation of frame 19 (20° instead of 60°), and the features
    found after the gap would inherit the error. With the guard (max_pose_gap 30; off by default)
    those frames stay unposed."""
    traj, ang = _door_seen_by_its_hinge_edge_across_a_gap(np.random.default_rng(0))
    m = estimate_motion(traj, np.ones(traj.n_tracks, bool), VisionConfig(max_pose_gap=max_gap))
    assert m.valid[:20].all()
    errs = [np.degrees(abs(se3.quat_angle(se3.matrix_to_quat(m.R[f]), se3.matrix_to_quat(rot_y(ang[f])))))
            for f in np.flatnonzero(m.valid)]
    if max_gap == 30:
        assert not m.valid[60:].any()
        assert max(errs) < 1.0
    else:  # without the guard (the default) the later frames are posed, about 40° wrong
        assert m.valid[60:].all() and max(errs) > 20.0


def test_prefetch_reader_is_stopped_and_joined_when_the_consumer_stops():
    """QA (session 14): Ctrl-C during vision aborted the process (exit 134, "terminate called
    without an active exception") half the time: the frame reader thread was left inside OpenCV's
    PNG decoder when the interpreter exited. Closing the prefetching generator must stop and join
    its reader — also when the reader is blocked on a full queue or in the middle of an item."""
    import threading
    import time

    from kinograph.vision.pipeline import _prefetch

    def slow():
        for i in range(1000):
            time.sleep(0.02)  # (an item being read while the consumer stops)
            yield i

    before = threading.active_count()
    it = _prefetch(slow(), depth=2)
    assert next(it) == 0
    time.sleep(0.1)  # the reader fills the queue and blocks on put
    it.close()
    assert threading.active_count() == before
    # an exception in the consumer's loop closes it the same way (track_frames closes it)
    it = _prefetch(slow(), depth=2)
    try:
        for x in it:
            if x == 3:
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        it.close()
    assert threading.active_count() == before


def test_edge_sliding_tells_features_that_slid_along_their_edge():
    """QA (session 14): a door's cluster of 7 features on one vertical image edge 'moved' 8.6 cm
    straight down (KLT slid along the edge, JPEG or resized frames) and was learned prismatic
    with no warning. Such a cluster is told apart from edge features that moved across their
    edge (the real motion of an edge) and from corners."""
    from kinograph.vision.pipeline import edge_sliding
    from kinograph.vision.tracking import Trajectories

    T, n = 10, 6
    frame = np.repeat(np.arange(T), n).astype(np.int32)
    track = np.tile(np.arange(n), T).astype(np.int32)
    xyz = np.zeros((T * n, 3), np.float32)

    def run(step_uv, ratio):
        uv = (np.tile(np.c_[np.full(n, 100.0), 50.0 + 10 * np.arange(n)], (T, 1))
              + np.repeat(np.arange(T), n)[:, None] * np.asarray(step_uv)).astype(np.float32)
        edge = np.tile([ratio, 1.0, 0.0], (n, 1)).astype(np.float32)  # gradient along x: a vertical edge
        return edge_sliding(Trajectories(frame, track, xyz, uv, T, n, edge), np.arange(n))

    assert run((0.0, 1.0), 0.05) == (1.0, 1.0)    # on a vertical edge, moved down it: slid
    assert run((1.0, 0.0), 0.05) == (1.0, 0.0)    # moved across it: what KLT does see
    assert run((0.0, 1.0), 0.6) == (0.0, 0.0)     # corners moving down: a real motion
    assert run((0.0, 0.1), 0.05) == (1.0, 0.0)    # under 3 px in all: not judged


def test_vertical_of_an_image_smaller_than_one_patch_is_unknown():
    """QA (session 14): a 24x18 demo crashed (negative dimensions) in the vertical's estimate."""
    from kinograph.io.demo import Camera
    from kinograph.vision.gravity import estimate_up

    for w, h in ((24, 18), (17, 13), (31, 31)):
        cam = Camera(fx=20.0, fy=20.0, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
        assert estimate_up(np.full((h, w), 1.5, np.float32), cam) is None
