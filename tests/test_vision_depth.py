"""Depth-only moving-surface tracker (kinograph.vision.depth) on small synthetic depth videos.

The scene: a wall at 2.5 m and one or two flat, texture-less plates in front of it, rendered by
ray casting at 160x120 with realistic depth noise (σ ∝ z², disparity quantisation, holes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from kinograph.io.demo import Camera, Frame
from kinograph.kinematics import se3
from kinograph.vision.depth import DepthBody, DepthConfig, _gn_step, depth_bodies

CAM = Camera(fx=131.35, fy=131.35, cx=79.5, cy=59.5, width=160, height=120)
CFG = DepthConfig(step=1)


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class _Plate:
    half: tuple[float, float]
    centres: np.ndarray  # (T, 3)
    rotations: np.ndarray  # (T, 3, 3)


@dataclass
class _FakeDemo:
    camera: Camera
    depths: list

    @property
    def n_frames(self) -> int:
        return len(self.depths)

    def frames(self, stop=None):
        for i, d in enumerate(self.depths[:stop]):
            yield Frame(i, np.zeros(d.shape + (3,), np.uint8), d, None, i / 30.0)


def _render(plates: list[_Plate], T: int, seed: int = 0, wall: float = 2.5) -> _FakeDemo:
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(CAM.width, dtype=float), np.arange(CAM.height, dtype=float))
    d = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], -1)
    depths = []
    for t in range(T):
        z = np.full(u.shape, wall)
        for p in plates:
            n = p.rotations[t][:, 2]
            c = p.centres[t]
            s = (n @ c) / (d @ n)
            local = (s[..., None] * d - c) @ p.rotations[t]
            inside = (np.abs(local[..., 0]) < p.half[0]) & (np.abs(local[..., 1]) < p.half[1]) & (s > 0)
            z = np.where(inside & (s < z), s, z)
        z = z + rng.normal(0.0, 0.001, z.shape) * z**2
        delta = 0.003  # disparity quantisation (1/m): a step of ≈ 3 mm·z²
        z = 1.0 / (np.round(1.0 / z / delta) * delta)
        z[rng.random(z.shape) < 0.03] = 0.0
        depths.append(z.astype(np.float32))
    return _FakeDemo(CAM, depths)


def _slide_turn_plate(T: int = 70) -> _Plate:
    """Static for 8 frames, slides 12 cm to the right (in its own plane), then turns 25° about a
    vertical axis through its centre, then rests."""
    C = np.zeros((T, 3))
    R = np.tile(np.eye(3), (T, 1, 1))
    c0 = np.array([-0.1, 0.0, 1.5])
    for t in range(T):
        s = np.clip((t - 8) / 24.0, 0.0, 1.0)
        a = np.radians(25.0) * np.clip((t - 34) / 24.0, 0.0, 1.0)
        C[t] = c0 + np.array([0.12 * s, 0.0, 0.0])
        R[t] = _rot_y(a)
    return _Plate((0.2, 0.15), C, R)


def _errors(body: DepthBody, plate: _Plate):
    f = body.first
    c = body.track.positions[f]
    R0 = plate.rotations[f]
    v = body.track.valid
    pred = np.einsum("nij,j->ni", plate.rotations, R0.T @ (c - plate.centres[f])) + plate.centres
    q_gt = se3.matrix_to_quat(np.einsum("nij,kj->nik", plate.rotations, R0))
    te = np.linalg.norm(pred[v] - body.track.positions[v], axis=1)
    re = np.degrees(se3.angle_between_quats(q_gt[v], body.track.orientations[v]))
    return te, re


@pytest.fixture(scope="module")
def slide_turn():
    plate = _slide_turn_plate()
    return plate, depth_bodies(_render([plate], len(plate.centres)), config=CFG)


def test_texture_poor_plate_is_found_and_tracked_in_6dof(slide_turn):
    plate, bodies = slide_turn
    assert len(bodies) == 1
    b = bodies[0]
    T = len(plate.centres)
    assert b.first == 0 and b.track.frame == "camera0"
    assert b.track.positions.shape == (T, 3) and b.track.orientations.shape == (T, 4)
    assert b.rms.shape == (T,) and b.points.shape == (b.n_points, 3)
    assert b.track.valid.mean() > 0.9
    # the model points are on the plate (at frame 0), the reference point is their centroid
    local = (b.points - plate.centres[0]) @ plate.rotations[0]
    assert np.mean(np.abs(local[:, 2]) < 0.02) > 0.95
    assert np.mean((np.abs(local[:, 0]) < 0.22) & (np.abs(local[:, 1]) < 0.17)) > 0.95
    assert np.allclose(b.track.positions[0], b.points.mean(0), atol=1e-9)
    te, re = _errors(b, plate)
    # the in-plane slide (no depth change inside the plate) and the turn are both recovered
    assert np.median(te) < 0.012 and np.percentile(te, 90) < 0.03, (np.median(te), np.percentile(te, 90))
    assert np.median(re) < 1.0 and np.percentile(re, 90) < 2.5
    # the end pose: 12 cm right, 25° about y
    end = b.track.positions[-1] - b.track.positions[0]
    assert abs(end[0] - 0.12) < 0.03
    ang = np.degrees(se3.angle_between_quats(b.track.orientations[-1], np.array([0, 0, 0, 1.0])))
    assert abs(ang - 25.0) < 2.5
    assert np.all(b.rms[b.track.valid] < 0.02)


def test_model_point_maps_with_the_documented_convention(slide_turn):
    plate, bodies = slide_turn
    b = bodies[0]
    t = len(plate.centres) - 1
    x = b.points[0]
    R = se3.quat_to_matrix(b.track.orientations[t])
    mapped = R @ (x - b.track.positions[b.first]) + b.track.positions[t]
    truth = plate.rotations[t] @ plate.rotations[0].T @ (x - plate.centres[0]) + plate.centres[t]
    assert np.linalg.norm(mapped - truth) < 0.03


def test_static_scene_gives_no_bodies():
    T = 30
    plate = _Plate((0.2, 0.15), np.tile([0.0, 0.0, 1.5], (T, 1)), np.tile(np.eye(3), (T, 1, 1)))
    assert depth_bodies(_render([plate], T, seed=3), config=CFG) == []


def test_known_part_is_not_reported_again(slide_turn):
    plate, bodies = slide_turn
    demo = _render([plate], len(plate.centres))
    rng = np.random.default_rng(1)
    # a sparse set of "feature" points on the plate at frame 0, as the feature pipeline finds
    local = np.column_stack([rng.uniform(-0.18, 0.18, 30), rng.uniform(-0.13, 0.13, 30), np.zeros(30)])
    known = local @ plate.rotations[0].T + plate.centres[0]
    assert depth_bodies(demo, known=[known], config=CFG) == []
    # an unrelated known set (on the wall) does not hide it
    wall = np.column_stack([rng.uniform(0.5, 0.7, 30), rng.uniform(-0.3, 0.3, 30), np.full(30, 2.5)])
    assert len(depth_bodies(demo, known=[wall], config=CFG)) == 1


def test_two_plates_moving_at_different_times_are_two_bodies():
    T = 60
    a = _Plate((0.12, 0.1), np.zeros((T, 3)), np.tile(np.eye(3), (T, 1, 1)))
    b = _Plate((0.12, 0.1), np.zeros((T, 3)), np.tile(np.eye(3), (T, 1, 1)))
    for t in range(T):
        a.centres[t] = [-0.3, 0.0, 1.6 + 0.2 * np.clip((t - 5) / 20.0, 0, 1)]  # moves away
        b.centres[t] = [0.3, -0.05 - 0.1 * np.clip((t - 32) / 20.0, 0, 1), 1.4]  # slides up later
    bodies = depth_bodies(_render([a, b], T, seed=5), config=CFG)
    assert len(bodies) == 2
    for plate in (a, b):
        errs = []
        for body in bodies:
            te, _ = _errors(body, plate)
            errs.append(np.median(te))
        assert min(errs) < 0.015, errs


def test_gauss_newton_step_recovers_a_small_motion():
    rng = np.random.default_rng(2)
    X = rng.normal(0, 0.2, (300, 3))
    om = np.array([0.01, -0.02, 0.015])
    v = np.array([0.004, -0.003, 0.002])
    Y = X @ se3.quat_to_matrix(se3.rotvec_to_quat(om)).T + v
    w = np.ones(len(X))
    o, t = _gn_step(X, Y, np.zeros_like(X), np.ones(len(X), bool), w)
    assert np.allclose(o, om, atol=2e-3) and np.allclose(t, v, atol=1e-3)
    # point-to-plane rows alone (normals along z) see only z, rx, ry
    N = np.tile([0.0, 0.0, 1.0], (len(X), 1))
    X2 = X * [1, 1, 0]
    Y2 = X2 + [0.0, 0.0, 0.003]
    o2, t2 = _gn_step(X2, Y2, N, np.zeros(len(X), bool), w)
    assert abs(t2[2] - 0.003) < 5e-4 and np.linalg.norm(o2[:2]) < 1e-3
