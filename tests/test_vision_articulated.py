"""Late part rules of the vision pipeline.

A sub-body hidden inside a part: an office chair's backrest that reclines once, then turns with
its seat, stays in the seat's cluster (its pair distances to the seat differ only before the
recline). ``split_articulated`` finds it by the common step of its body coordinates and keeps it
only when it articulates on a rest that holds still meanwhile. And a "part" that moved only in
noise is rejected when rigid is its best model relative to the static scene."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kinograph.kinematics import se3
from kinograph.vision.config import VisionConfig
from kinograph.vision.pipeline import _camera_motion, candidate_part, split_articulated, step_changes
from kinograph.vision.poses import ClusterMotion, estimate_motion
from kinograph.vision.tracking import Trajectories

T = 150
SWIVEL_AXIS = np.array([0.0, 1.0, 0.0])  # the camera's y axis (vertical), through SWIVEL_AT
SWIVEL_AT = np.array([0.0, 0.0, 2.0])
RECLINE_AXIS = np.array([1.0, 0.0, 0.0])  # horizontal, through the backrest's pivot
PIVOT = np.array([0.0, 0.15, 2.2])


def _ramp(a: int, b: int, total: float) -> np.ndarray:
    return total * np.clip((np.arange(T) - a) / (b - a), 0.0, 1.0)


def _rotation_about(axis, point, angles):
    q = se3.axis_angle_quat(axis, angles)
    R = se3.quat_to_matrix(q)
    t = point - np.einsum("nij,j->ni", R, point)
    return R, t


def _scene(recline=(20, 35), swivel=(60, 100), recline_deg=15.0, seed=0):
    """Trajectories of 40 seat and 8 backrest features (1 mm noise, seen in every frame), the
    seat's and the backrest's ids."""
    rng = np.random.default_rng(seed)
    seat = SWIVEL_AT + np.c_[rng.uniform(-0.25, 0.25, 40), np.full(40, 0.3), rng.uniform(-0.25, 0.25, 40)]
    back = np.c_[rng.uniform(-0.2, 0.2, 8), rng.uniform(-0.45, -0.1, 8), np.full(8, 2.2)]
    Rs, ts = _rotation_about(SWIVEL_AXIS, SWIVEL_AT, _ramp(*swivel, np.radians(40.0)))
    Rr, tr = _rotation_about(RECLINE_AXIS, PIVOT, _ramp(*recline, np.radians(recline_deg)))
    xs = np.einsum("nij,kj->nki", Rs, seat) + ts[:, None]
    xb_local = np.einsum("nij,kj->nki", Rr, back) + tr[:, None]  # reclined, in the seat's frame
    xb = np.einsum("nij,nkj->nki", Rs, xb_local) + ts[:, None]
    X = np.concatenate([xs, xb], axis=1) + rng.normal(0, 0.001, (T, 48, 3))
    frame = np.repeat(np.arange(T, dtype=np.int32), 48)
    track = np.tile(np.arange(48, dtype=np.int32), T)
    xyz = X.reshape(-1, 3).astype(np.float32)
    uv = (525.0 * xyz[:, :2] / xyz[:, 2:] + [320.0, 240.0]).astype(np.float32)
    return Trajectories(frame, track, xyz, uv, T, 48), np.arange(40), np.arange(40, 48)


def _merged_part(traj: Trajectories, cfg: VisionConfig):
    """The situation the pipeline leaves: one part whose cluster holds seat and backrest, posed
    by the majority (the seat); the static background is the identity."""
    n = traj.n_frames
    base = ClusterMotion(np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)), np.ones(n, bool), np.zeros(n, np.int64),
                         np.zeros(n), np.zeros(3), 0, 1.0)
    member = np.ones(traj.n_tracks, bool)
    m = estimate_motion(traj, member, cfg, np.random.default_rng(0))
    part, why = candidate_part(1, m, base, cfg, n, np.arange(n) / 30.0, "part1")
    assert part is not None, why
    return part, base, np.ones(traj.n_tracks, np.int64)


def test_backrest_points_step_together_under_the_seats_motion():
    cfg = VisionConfig()
    traj, seat, back = _scene()
    part, base, labels = _merged_part(traj, cfg)
    step, when = step_changes(traj, _camera_motion(part, base), np.arange(48), cfg.min_track_frames)
    assert np.all(step[back] > 0.04) and np.median(step[seat]) < 0.005
    assert np.all(np.abs(when[back] - 27) <= 8)  # the recline: frames 20-35


def test_a_backrest_that_reclined_while_the_seat_held_still_is_split_off():
    cfg = VisionConfig()
    traj, seat, back = _scene()
    part, base, labels = _merged_part(traj, cfg)
    out = split_articulated(traj, labels, part, base, 2, cfg, np.random.default_rng(0))
    assert out is not None
    rest, sub = out
    assert sub.cluster == 2 and rest.cluster == 1
    assert set(np.flatnonzero(labels == 2)) == set(back)
    assert set(np.flatnonzero(labels == 1)) <= set(seat)
    # the backrest's track relative to the seat shows the 15° recline
    rel = sub.track.relative_to(rest.track)
    v = np.flatnonzero(rel.valid)
    turned = se3.quat_angle(rel.orientations[v[-1]][None], rel.orientations[v[0]][None])[0]
    assert abs(np.degrees(turned) - 15.0) < 2.0


def test_no_split_without_a_step_or_while_the_rest_moves():
    cfg = VisionConfig()
    # one rigid body: nothing steps
    traj, _, _ = _scene(recline_deg=0.0)
    part, base, labels = _merged_part(traj, cfg)
    assert split_articulated(traj, labels.copy(), part, base, 2, cfg, np.random.default_rng(0)) is None
    # the backrest reclines while the seat swivels: not one joint at a time
    traj, _, _ = _scene(recline=(65, 95))
    part, base, labels = _merged_part(traj, cfg)
    before = labels.copy()
    assert split_articulated(traj, labels, part, base, 2, cfg, np.random.default_rng(0)) is None
    assert np.array_equal(labels, before)
    # the recline at the very end: never seen at rest afterwards
    traj, _, _ = _scene(recline=(140, 149))
    part, base, labels = _merged_part(traj, cfg)
    assert split_articulated(traj, labels, part, base, 2, cfg, np.random.default_rng(0)) is None



def _noise_part(rotate_deg: float, seed: int = 0):
    from kinograph.types import PoseTrack
    from kinograph.vision.pipeline import Part

    rng = np.random.default_rng(seed)
    n = 120
    ang = np.radians(rotate_deg) * np.clip(np.linspace(-0.3, 1.3, n), 0, 1)
    q = se3.axis_angle_quat(SWIVEL_AXIS, ang)
    c = np.array([0.4, 0.0, 2.5])
    p = SWIVEL_AT + se3.rotate(q, np.broadcast_to(c - SWIVEL_AT, (n, 3))) + rng.normal(0, 0.008, (n, 3))
    q = se3.quat_multiply(q, se3.axis_angle_quat(se3.normalize(rng.normal(size=(n, 3))), rng.normal(0, 0.01, n)))
    tr = PoseTrack(p, q, np.arange(n) / 30.0, None, "part1", "camera0")
    d = np.linalg.norm(p - p[0], axis=1)
    return Part("part1", 1, tr, 10, n, 0.003, float(np.percentile(d, 95)), float(np.radians(rotate_deg)))


def test_a_part_that_moved_only_in_noise_is_rigid_to_the_scene():
    from kinograph.vision.pipeline import rigid_to_scene

    still = _noise_part(0.0)
    assert still.motion > VisionConfig().min_motion  # passes the thresholds of candidate_part
    assert rigid_to_scene(still)
    assert not rigid_to_scene(_noise_part(30.0))  # a door that swung


def _body_part(name: str, R: np.ndarray, t: np.ndarray, ref: np.ndarray, seen: np.ndarray, n_traj: int):
    from kinograph.types import PoseTrack
    from kinograph.vision.pipeline import Part

    rng = np.random.default_rng(len(name))
    p = np.einsum("nij,j->ni", R, ref) + t + rng.normal(0, 0.001, (T, 3))
    q = se3.matrix_to_quat(R)
    tr = PoseTrack(p, q, np.arange(T) / 30.0, seen, name, "camera0")
    return Part(name, 1, tr, n_traj, int(seen.sum()), 0.002, 0.3, 0.3)


def test_a_seat_under_a_reclining_backrest_is_not_a_hand_that_holds_it():
    """During the backrest's motion (the recline, then the swivel with the seat) the seat stays
    within 15 cm of it and turns 15° relative to it — what the hand rule looks for; a seat is seen
    as long as its backrest and a 1-DOF joint explains it, a hand is seen only while it holds."""
    from kinograph.vision.pipeline import _track_motion, holds

    cfg = VisionConfig()
    Rs, ts = _rotation_about(SWIVEL_AXIS, SWIVEL_AT, _ramp(60, 100, np.radians(40.0)))
    Rr, tr = _rotation_about(RECLINE_AXIS, PIVOT, _ramp(20, 35, np.radians(15.0)))
    Rb, tb = Rs @ Rr, np.einsum("nij,nj->ni", Rs, tr) + ts
    all_frames = np.ones(T, bool)
    back = _body_part("part1", Rb, tb, np.array([0.0, -0.3, 2.2]), all_frames, 20)
    seat = _body_part("part2", Rs, ts, SWIVEL_AT + [0.0, 0.3, 0.0], all_frames, 15)
    assert holds(seat, back, _track_motion(seat), _track_motion(back), cfg) is None
    # the same motion seen only while the backrest moves: a hand
    brief = np.zeros(T, bool)
    brief[15:105] = True
    hand = _body_part("part2", Rs, ts, SWIVEL_AT + [0.0, 0.3, 0.0], brief, 15)
    held = holds(hand, back, _track_motion(hand), _track_motion(back), cfg)
    assert held is not None and held[1] > cfg.hand_rotation


def _far_cluster(moved: float, life: int, seed: int = 0):
    """Trajectories of 60 features 3 m away, a new one every frame, each seen for ``life`` frames,
    with 5 mm of noise; the cluster translates by ``moved`` metres over frames 30-90."""
    rng = np.random.default_rng(seed)
    n_tr = 60
    pts = np.c_[rng.uniform(-1.2, 1.2, n_tr), rng.uniform(-0.8, 0.8, n_tr), rng.uniform(2.8, 3.4, n_tr)]
    shift = _ramp(30, 90, moved)[:, None] * np.array([1.0, 0.0, 0.0])
    frame, track, xyz = [], [], []
    for k in range(n_tr):
        f = np.arange(k, min(k + life, T))
        frame.append(f), track.append(np.full(len(f), k)), xyz.append(pts[k] + shift[f] + rng.normal(0, 0.005, (len(f), 3)))
    frame, track, xyz = (np.concatenate(a) for a in (frame, track, xyz))
    o = np.argsort(frame, kind="stable")
    xyz = xyz[o].astype(np.float32)
    uv = (525.0 * xyz[:, :2] / xyz[:, 2:] + [320.0, 240.0]).astype(np.float32)
    return Trajectories(frame[o].astype(np.int32), track[o].astype(np.int32), xyz, uv, T, n_tr)


def test_features_that_move_only_within_their_noise_do_not_make_a_part():
    from kinograph.vision.pipeline import member_motion_snr

    cfg = VisionConfig()
    members = np.arange(60)
    still = member_motion_snr(_far_cluster(0.0, 20), members, None)
    moved = member_motion_snr(_far_cluster(0.3, 60), members, None)
    assert still < cfg.min_member_snr < moved
    # the same with 1 mm noise: a small motion stands out
    traj, seat, back = _scene()
    assert member_motion_snr(traj, seat, None) > 3 * cfg.min_member_snr


def test_a_part_whose_pose_moves_by_a_few_times_its_noise_is_static():
    from kinograph.vision.pipeline import moves_within_noise, pose_jitter, rotation_jitter

    k = VisionConfig().min_motion_snr
    still = _noise_part(0.0)
    assert np.isfinite(rotation_jitter(still.track))
    assert still.motion > VisionConfig().min_motion and moves_within_noise(still, k)
    door = _noise_part(30.0)
    assert door.motion > 2 * k * pose_jitter(door.track) and not moves_within_noise(door, k)
    # a turn about an axis through its own reference point: little translation, a clear rotation
    turn = replace(still, rotation=float(np.radians(30.0)))
    assert not moves_within_noise(turn, k)
