"""Synthetic joint tracks with known ground truth, for tests and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinograph.kinematics import se3
from kinograph.types import PoseTrack


@dataclass(frozen=True)
class TrackTruth:
    type: str
    axis: np.ndarray
    origin: np.ndarray
    q: np.ndarray
    outliers: np.ndarray


def make_track(
    type: str,
    n: int = 200,
    *,
    rng: np.random.Generator,
    noise_pos: float = 0.005,
    noise_rot: float = 0.02,
    outlier_ratio: float = 0.0,
    extent: float | None = None,
    radius: float = 0.5,
    full_pose: bool = True,
) -> tuple[PoseTrack, TrackTruth]:
    """A track of one joint type with Gaussian noise and uniformly placed outliers.

    extent: the motion range (radians for revolute, metres for prismatic; default 90° / 0.4 m).
    Axis, origin and the part's orientation are random. Outliers are uniform in a 1 m cube around
    the motion (and a uniformly random orientation).
    """
    axis = se3.normalize(rng.normal(size=3))
    origin = rng.uniform(-0.5, 0.5, size=3) + np.array([0.0, 0.0, 1.5])
    o0 = se3.matrix_to_quat(se3.random_rotation(rng))
    # smooth, human-like profile: out and partly back
    s = np.linspace(0, 1, n)
    prof = 0.5 - 0.5 * np.cos(np.pi * np.clip(s * 1.3, 0, 1))
    prof = prof - 0.25 * np.clip(s - 0.8, 0, None) / 0.2
    if type == "rigid":
        q = np.zeros(n)
        P = np.tile(origin, (n, 1))
        Q = np.tile(o0, (n, 1))
    elif type == "prismatic":
        ext = 0.4 if extent is None else extent
        q = ext * prof
        P = origin + q[:, None] * axis
        Q = np.tile(o0, (n, 1))
    elif type == "revolute":
        ext = np.pi / 2 if extent is None else extent
        q = ext * prof
        e1, _ = se3.perpendicular_basis(axis)
        p0 = origin + radius * e1
        rot = se3.axis_angle_quat(np.tile(axis, (n, 1)), q)
        P = origin + se3.rotate(rot, p0 - origin)
        Q = se3.quat_multiply(rot, np.tile(o0, (n, 1)))
    else:
        raise ValueError(type)
    P = P + rng.normal(scale=noise_pos, size=P.shape)
    Q = se3.quat_multiply(se3.rotvec_to_quat(rng.normal(scale=noise_rot, size=(n, 3))), Q)
    out = rng.random(n) < outlier_ratio
    out[0] = False
    if out.any():
        centre = P[~out].mean(axis=0)
        P[out] = centre + rng.uniform(-0.5, 0.5, size=(int(out.sum()), 3))
        Q[out] = se3.canonical_quat(rng.normal(size=(int(out.sum()), 4)))
    track = PoseTrack(P, Q if full_pose else None, np.arange(n) / 30.0, name=f"synthetic-{type}")
    return track, TrackTruth(type, axis, origin, q, out)
