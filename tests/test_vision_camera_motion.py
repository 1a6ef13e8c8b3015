"""A moving camera: static points that KLT lets slide along an image edge are not parts.

Synthetic trajectories in the tracker's format (xyz in each image's camera frame, uv = K·xyz/z)
for a camera that pans; the background motion is estimated from the static points by the
pipeline itself (:func:`static_trajectories`), as on a video."""

from __future__ import annotations

import numpy as np
import pytest

from kinograph.vision.clustering import camera_moves, cluster_trajectories, edge_sliders, static_trajectories
from kinograph.vision.config import VisionConfig
from kinograph.vision.tracking import FeatureTracker, Trajectories, structure_tensor_at

F, CX, CY = 525.0, 320.0, 240.0
NB = 120  # static background points


def _pan(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def _scene(pan_deg: float, T: int = 40, seed: int = 0):
    """NB static background points (1 mm noise), 8 static points sliding 12 cm down a vertical edge, 8 edge
    features of a part moving 12 cm sideways (across their edge). Returns (traj, ids of the
    sliders, ids of the part's features)."""
    rng = np.random.default_rng(seed)
    bg = np.c_[rng.uniform(-1.0, 1.0, NB), rng.uniform(-0.7, 0.7, NB), rng.uniform(2.5, 3.5, NB)]
    slide0 = np.c_[np.full(8, 0.4), np.linspace(-0.5, 0.3, 8), np.full(8, 3.0)]
    part0 = np.c_[np.full(8, -0.4), np.linspace(-0.5, 0.3, 8), np.full(8, 2.0)]
    s = np.linspace(0.0, 1.0, T)
    rows = []  # (frame, track, xyz)
    for f in range(T):
        R = _pan(pan_deg * np.sin(np.pi * s[f]))
        t = np.array([0.01, 0.0, 0.0]) * pan_deg * np.sin(np.pi * s[f])
        world = np.vstack([bg, slide0 + [0.0, 0.12 * s[f], 0.0], part0 + [0.12 * s[f], 0.0, 0.0]])
        X = world @ R.T + t + rng.normal(0.0, 0.001, world.shape)
        for k, x in enumerate(X):
            rows.append((f, k, x))
    frame = np.array([r[0] for r in rows], np.int32)
    track = np.array([r[1] for r in rows], np.int32)
    xyz = np.array([r[2] for r in rows], np.float32)
    uv = np.c_[F * xyz[:, 0] / xyz[:, 2] + CX, F * xyz[:, 1] / xyz[:, 2] + CY].astype(np.float32)
    n = NB + 16
    edge = np.zeros((n, 3), np.float32)
    edge[:, 0] = 0.8  # background corners
    edge[:, 1] = 1.0
    edge[NB:, 0] = 0.02  # sliders and the part's features sit on vertical edges: normal x
    return Trajectories(frame, track, xyz, uv, T, n, edge), np.arange(NB, NB + 8), np.arange(NB + 8, NB + 16)


def test_structure_tensor_names_edges_and_corners():
    g = np.zeros((40, 40), np.uint8)
    g[:, 20:] = 200  # a vertical edge: normal along x
    r, nx, ny = structure_tensor_at(g, np.array([[20.0, 20.0]]))[0]
    assert r < 0.01 and abs(nx) == pytest.approx(1.0) and ny == pytest.approx(0.0, abs=1e-6)
    yy, xx = np.mgrid[:40, :40]
    g = ((xx + yy) > 40).astype(np.uint8) * 200  # diagonal edge
    r, nx, ny = structure_tensor_at(g, np.array([[20.0, 20.0]]))[0]
    assert r < 0.01 and abs(nx) == pytest.approx(abs(ny), abs=1e-4)
    g = np.zeros((40, 40), np.uint8)
    g[20:, 20:] = 200  # a corner
    assert structure_tensor_at(g, np.array([[20.0, 20.0]]))[0, 0] > 0.5


def test_sliders_along_an_edge_are_found_when_the_camera_pans():
    cfg = VisionConfig()
    traj, sliders, part = _scene(pan_deg=2.0)
    cand = np.arange(traj.n_tracks)
    static, dom = static_trajectories(traj, cand, cfg, np.random.default_rng(0))
    assert static[:NB].all() and not static[NB:].any()
    assert camera_moves(dom, cfg)
    flag = edge_sliders(traj, cand[~static], dom, cfg)
    moving = cand[~static]
    assert set(moving[flag]) == set(sliders)  # the part's features move across their edge: kept
    labels = cluster_trajectories(traj, cfg).labels
    assert (labels[sliders] == -1).all()
    assert (labels[part] >= 1).all() and len(set(labels[part])) == 1


def test_a_static_camera_never_flags_sliders():
    cfg = VisionConfig()
    traj, sliders, part = _scene(pan_deg=0.0)
    cand = np.arange(traj.n_tracks)
    static, dom = static_trajectories(traj, cand, cfg, np.random.default_rng(0))
    assert not camera_moves(dom, cfg)
    assert not edge_sliders(traj, cand[~static], dom, cfg).any()
    # without edge information (older trajectories) the rule is off too
    traj2, _, _ = _scene(pan_deg=2.0)
    traj2 = Trajectories(traj2.frame, traj2.track, traj2.xyz, traj2.uv, traj2.n_frames, traj2.n_tracks)
    static, dom = static_trajectories(traj2, cand, cfg, np.random.default_rng(0))
    assert not edge_sliders(traj2, cand[~static], dom, cfg).any()


def test_tracker_records_the_edge_of_every_trajectory():
    from kinograph.io.demo import Camera

    cam = Camera(fx=F, fy=F, cx=CX, cy=CY, width=160, height=120)
    rng = np.random.default_rng(1)
    img = (rng.uniform(0, 255, (120, 160)) > 128).astype(np.uint8) * 255
    img = np.kron(img[:30, :40], np.ones((4, 4), np.uint8))  # 4-px blocks: corners and edges
    depth = np.full((120, 160), 2.0, np.float32)
    tr = FeatureTracker(cam, VisionConfig(max_features=60))
    for k in range(3):
        tr.step(np.roll(img, k, axis=1), depth)
    res = tr.result()
    assert res.edge is not None and res.edge.shape == (res.n_tracks, 3)
    assert np.isfinite(res.edge).all()
    assert ((res.edge[:, 0] >= 0) & (res.edge[:, 0] <= 1)).all()
    assert np.allclose(np.hypot(res.edge[:, 1], res.edge[:, 2]), 1.0, atol=1e-4)


def _short_lived_background(pan_deg: float, T: int = 120, life: int = 12, per_frame: int = 12, seed: int = 2):
    """A panning camera whose static points are each seen for ``life`` frames only (they leave
    the view), ``per_frame`` new ones a frame: the background of a moving camera."""
    rng = np.random.default_rng(seed)
    rows = []
    n = 0
    truth = []
    for f in range(T):
        a = pan_deg * f / (T - 1)
        truth.append(a)
    for birth in range(0, T - life):
        L = np.c_[rng.uniform(-1.0, 1.0, per_frame), rng.uniform(-0.7, 0.7, per_frame), rng.uniform(2.5, 3.5, per_frame)]
        for f in range(birth, birth + life):
            R = _pan(truth[f])
            X = L @ R.T + rng.normal(0.0, 0.001, L.shape)
            for k, x in enumerate(X):
                rows.append((f, n + k, x))
        n += per_frame
    rows.sort(key=lambda r: r[0])
    frame = np.array([r[0] for r in rows], np.int32)
    track = np.array([r[1] for r in rows], np.int32)
    xyz = np.array([r[2] for r in rows], np.float32)
    uv = np.c_[F * xyz[:, 0] / xyz[:, 2] + CX, F * xyz[:, 1] / xyz[:, 2] + CY].astype(np.float32)
    return Trajectories(frame, track, xyz, uv, T, n), float(max(truth))


def test_the_background_of_a_moving_camera_is_posed_from_enough_trajectories():
    traj, peak = _short_lived_background(pan_deg=3.0)
    cand = np.flatnonzero(traj.lengths() >= 8)

    def peak_rotation(cfg):
        static, dom = static_trajectories(traj, cand, cfg, np.random.default_rng(0))
        v = np.flatnonzero(dom.valid)
        rel = np.einsum("nij,kj->nik", dom.R[v], dom.R[v[0]])
        return np.degrees(np.arccos(np.clip((np.einsum("nii->n", rel) - 1) / 2, -1, 1))).max(), static.mean(), dom.valid.mean()

    rot, frac, posed = peak_rotation(VisionConfig())
    assert abs(rot - peak) < 0.1 and frac > 0.95 and posed > 0.98
    # from max_pose_tracks (150) trajectories the chained poses drift (here 0.2°) and lose frames
    rot150, _, posed150 = peak_rotation(VisionConfig(max_background_tracks=150))
    assert abs(rot150 - peak) > abs(rot - peak) and posed150 < posed


def test_a_moving_camera_is_reported():
    """QA: a 0.9° shake made a microwave door prismatic, and nothing said the camera had moved.
    The static scene's motion is the camera's: 1° of pan (a point 2 m ahead shifts 3.5 cm) is
    reported, 0.3° of pose noise is not."""
    from types import SimpleNamespace

    from kinograph.cli.learn import camera_lines
    from kinograph.kinematics import se3
    from kinograph.types import PoseTrack
    from kinograph.vision.pipeline import camera_motion, camera_moved

    n = 60
    centre = np.array([0.2, -0.1, 2.5])  # the background's reference point
    for deg, moved in ((1.0, True), (0.3, False)):
        ang = np.radians(deg) * np.sin(np.linspace(0.0, np.pi, n))
        q = se3.axis_angle_quat(np.array([0.0, 1.0, 0.0]), ang)
        pos = se3.rotate(q, np.broadcast_to(centre, (n, 3)))  # a pan about the camera's centre
        p = SimpleNamespace(background=PoseTrack(pos, q, None, np.ones(n, bool)))
        rot, shift = camera_motion(p)
        assert rot == pytest.approx(np.radians(deg), rel=1e-3)
        assert shift == pytest.approx(2.0 * np.radians(deg), rel=1e-2)
        assert camera_moved(p) is moved
        assert bool(camera_lines(p)) is moved
