"""Join the fragments of one part that were seen at different times.

A door that swings until it is nearly edge-on loses all its features; when it swings back, new
features are found and tracked — a second cluster, with no trajectory in common with the first,
so no clustering or motion test can link the two. Each fragment alone is a good 1-DOF motion
relative to the static scene, though, and two fragments of one body share that joint:

* the better determined fragment's joint (its lowest-BIC moving model relative to ``world``)
  explains the other's motion: the other's reference point keeps its distance to and height
  along the axis (revolute) or its position across the travel (prismatic), within
  ``max_spread``, and it turns only about that axis (or not at all), within ``max_angle``;
* they are (nearly) never seen at the same time — parts seen together would have been linked by
  their trajectories (:mod:`kinograph.vision.refine`);
* they occupy the same place on the body, in the coordinates the joint leaves unchanged:
  revolute — the interval of heights along the axis; prismatic — the cross-section in the plane
  orthogonal to the travel (so the top and the bottom drawer of a cabinet stay apart).

By default the better determined fragment (the one whose joint explained the other) is kept as
the part and the other is dropped: the part is reported once, with an exact pose track over the
frames of that fragment. With ``FragmentConfig(chain=True)`` the later fragment's poses are
chained onto the earlier one's through the joint motion between their first frames, read from the
features (their angle around the axis, refined by nearest-neighbour registration; their position
along the travel for a drawer) — with a few dozen sparse features that offset was ~10° off on
the simulated door, hence not the default. Returns the parts renamed ``part1``, ``part2``, … by size.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kinograph.kinematics import se3
from kinograph.types import PoseTrack


@dataclass(frozen=True)
class FragmentConfig:
    """max_angle (rad): rotation-axis (revolute) or orientation (prismatic) tolerance;
    max_overlap: fraction of the shorter fragment's frames the two may share;
    min_shared: required overlap of the fragments' joint-invariant extents (fraction);
    max_spread (m): how far the other fragment's reference point may stray from the joint's
    invariant coordinates (90th percentile). chain: report the joined part over both fragments'
    frames, the later one's poses chained through the joint offset read from the features
    (experimental: with a few dozen features the offset is off by ~10° on the simulated door, so
    by default the better determined fragment's track is kept and the other is dropped)."""

    max_angle: float = np.radians(15.0)
    max_overlap: float = 0.2
    min_shared: float = 0.3
    max_spread: float = 0.06
    chain: bool = False


def _basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(a, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _interval_overlap(x: np.ndarray, y: np.ndarray) -> float:
    """Overlap of the 10–90 % ranges of two samples, as a fraction of the shorter range."""
    a0, a1 = np.percentile(x, [10, 90])
    b0, b1 = np.percentile(y, [10, 90])
    inter = min(a1, b1) - max(a0, b0)
    short = max(min(a1 - a0, b1 - b0), 0.02)
    return float(max(inter, 0.0) / short)


def _box_overlap(X: np.ndarray, Y: np.ndarray) -> float:
    """Overlap of the 10–90 % boxes of two 2-D samples, as a fraction of the smaller box."""
    a0, a1 = np.percentile(X, [10, 90], axis=0)
    b0, b1 = np.percentile(Y, [10, 90], axis=0)
    inter = np.clip(np.minimum(a1, b1) - np.maximum(a0, b0), 0.0, None).prod()
    small = min(np.maximum(a1 - a0, 0.02).prod(), np.maximum(b1 - b0, 0.02).prod())
    return float(inter / small)


def _explains(fit, track: PoseTrack, cfg: FragmentConfig) -> bool:
    """Whether the 1-DOF joint ``fit`` (axis/origin in camera0) explains the motion of another
    fragment's track: its reference point keeps its place in the joint's invariant coordinates
    (revolute: distance to and height along the axis; prismatic: position across the travel) and
    its orientation turns only about the axis (revolute) or not at all (prismatic)."""
    v = track.valid
    if v.sum() < 3:
        return False
    P = track.positions[v]
    Q = track.orientations[v]
    a = fit.axis / np.linalg.norm(fit.axis)
    if fit.type == "revolute":
        d = P - fit.origin
        h = d @ a
        r = np.linalg.norm(d - h[:, None] * a, axis=1)
        if np.percentile(np.abs(h - np.median(h)), 90) > cfg.max_spread or np.percentile(np.abs(r - np.median(r)), 90) > cfg.max_spread:
            return False
        # the rotation vector's part orthogonal to the axis (rad) stays small
        wv = se3.quat_log(Q)
        perp = np.linalg.norm(wv - (wv @ a)[:, None] * a, axis=1)
        if np.percentile(perp, 90) > cfg.max_angle:
            return False
        return True
    d = P - P[0]
    across = d - (d @ a)[:, None] * a
    ang = np.linalg.norm(se3.quat_log(Q), axis=1)
    return bool(np.percentile(np.linalg.norm(across, axis=1), 90) <= cfg.max_spread and np.percentile(ang, 90) <= cfg.max_angle)


def _same_body(sa, pa, ta: PoseTrack, sb, pb, tb: PoseTrack, cfg: FragmentConfig):
    """The joint fit (of whichever fragment is better determined: lower BIC per pose) that
    explains the other fragment's motion, with both fragments' features in the same place on the
    body; None if there is none."""
    if len(pa) < 3 or len(pb) < 3:
        return None
    order = sorted([(sa, ta, tb), (sb, tb, ta)], key=lambda x: x[0].best.bic / max(x[1].n_valid, 1))
    for sel, _, other in order:
        fit = sel.best
        if fit.type in ("revolute", "prismatic") and _explains(fit, other, cfg) and _same_place(fit, pa, pb, cfg):
            return fit
    return None


def _same_place(fit, pa: np.ndarray, pb: np.ndarray, cfg: FragmentConfig) -> bool:
    """Whether two feature sets overlap in the joint's invariant coordinates: the heights along a
    hinge, the cross-section orthogonal to a slide."""
    a = fit.axis / np.linalg.norm(fit.axis)
    if fit.type == "revolute":
        return _interval_overlap((pa - fit.origin) @ a, (pb - fit.origin) @ a) >= cfg.min_shared
    e1, e2 = _basis(a)
    return _box_overlap(np.c_[pa @ e1, pa @ e2], np.c_[pb @ e1, pb @ e2]) >= cfg.min_shared


def _offset(fit, pa: np.ndarray, pb: np.ndarray) -> float:
    """Joint motion (rad or m) from fragment a's first frame to b's, read from the features: their
    angle around the axis (or position along the travel), refined by registration — the motion
    that brings a's features closest to b's (median nearest-neighbour distance), searched ±30°
    (±15 cm) around that estimate."""
    a = fit.axis / np.linalg.norm(fit.axis)
    if fit.type == "revolute":
        o = fit.origin
        grid = _angle_offset(a, o, pa, pb) + np.radians(np.arange(-30.0, 30.01, 0.5))
        cost = [_nn_cost(_rotate_about(pa, a, o, g), pb) for g in grid]
    else:
        grid = float(np.median(pb @ a) - np.median(pa @ a)) + np.arange(-0.15, 0.1501, 0.0025)
        cost = [_nn_cost(pa + g * a, pb) for g in grid]
    return float(grid[int(np.argmin(cost))])


def _angle_offset(a: np.ndarray, o: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> float:
    """Circular median difference of the features' angles around the axis (b minus a)."""
    e1, e2 = _basis(a)
    ang = lambda P: np.arctan2((P - o) @ e2, (P - o) @ e1)  # noqa: E731
    d = np.angle(np.exp(1j * (ang(pb)[:, None] - ang(pa)[None, :])))
    return float(np.median(d))


def _rotate_about(P: np.ndarray, a: np.ndarray, o: np.ndarray, phi: float) -> np.ndarray:
    R = se3.quat_to_matrix(np.r_[a * np.sin(phi / 2), np.cos(phi / 2)])
    return (P - o) @ R.T + o


def _nn_cost(A: np.ndarray, B: np.ndarray) -> float:
    """Symmetric median nearest-neighbour distance between two point sets (m)."""
    D = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    return float(np.median(D.min(axis=1)) + np.median(D.min(axis=0)))


def _chain(ta: PoseTrack, tb: PoseTrack, fit, delta: float, cb: np.ndarray, ca: np.ndarray) -> PoseTrack:
    """One track: a's poses where a is seen, b's (re-referenced to a's first frame) elsewhere."""
    a = fit.axis / np.linalg.norm(fit.axis)
    if fit.type == "revolute":
        Rab = se3.quat_to_matrix(np.r_[a * np.sin(delta / 2), np.cos(delta / 2)])
        tab = fit.origin - Rab @ fit.origin
    else:
        Rab, tab = np.eye(3), a * delta
    pos = ta.positions.copy()
    ori = ta.orientations.copy()
    valid = ta.valid.copy()
    use = tb.valid & ~ta.valid
    idx = np.flatnonzero(use)
    if len(idx):
        Rb = se3.quat_to_matrix(tb.orientations[idx])
        tbt = tb.positions[idx] - np.einsum("nij,j->ni", Rb, cb)
        R = Rb @ Rab
        t = np.einsum("nij,j->ni", Rb, tab) + tbt
        pos[idx] = np.einsum("nij,j->ni", R, ca) + t
        q = se3.matrix_to_quat(R)
        last = ori[np.flatnonzero(ta.valid)[-1]] if ta.valid.any() else None
        for k, i in enumerate(idx):  # continuous quaternion signs
            prev = ori[i - 1] if i > 0 and valid[i - 1] else last
            if prev is not None and q[k] @ prev < 0:
                q[k] = -q[k]
            ori[i] = q[k]
            valid[i] = True
    return replace(ta, positions=pos, orientations=ori, valid=valid)


def merge_fragments(parts: list, fit_config=None, config: FragmentConfig = FragmentConfig()) -> tuple[list, list[tuple[str, str]]]:
    """Join parts that are fragments of one body (see the module docstring).

    parts: :class:`kinograph.vision.pipeline.Part` objects (tracks in camera0, relative to the
    static scene). Returns (parts renamed by size, the joins as (kept name, joined name) in the
    original names)."""
    from kinograph.kinematics.models import FitConfig, fit_all

    fit_config = fit_config or FitConfig()
    parts = list(parts)
    joins: list[tuple[str, str]] = []
    while len(parts) > 1:
        sel = {}
        for p in parts:
            try:
                sel[p.name] = fit_all(p.track, fit_config)
            except Exception:  # noqa: BLE001 - a track too short to fit cannot be joined
                continue
        done = False
        order = sorted(parts, key=lambda p: int(np.flatnonzero(p.track.valid)[0]))
        for i, pa in enumerate(order):
            for pb in order[i + 1:]:
                if pa.name not in sel or pb.name not in sel:
                    continue
                va, vb = pa.track.valid, pb.track.valid
                if (va & vb).sum() > config.max_overlap * min(va.sum(), vb.sum()):
                    continue
                fit = _same_body(sel[pa.name], pa.points, pa.track, sel[pb.name], pb.points, pb.track, config)
                if fit is None:
                    continue
                if not config.chain:
                    # keep the better determined fragment (the one whose joint explained the
                    # other): its pose track is exact; the other is not reported twice
                    keep, drop = (pa, pb) if fit is sel[pa.name].best else (pb, pa)
                    parts = [p for p in parts if p.name != drop.name]
                    joins.append((keep.name, drop.name))
                    done = True
                    break
                delta = _offset(fit, pa.points, pb.points)
                ca = pa.track.positions[np.flatnonzero(va)[0]]
                cb = pb.track.positions[np.flatnonzero(vb)[0]]
                track = _chain(pa.track, pb.track, fit, delta, cb, ca)
                # b's features, moved to a's first frame, join a's
                pts_b = pb.points
                a = fit.axis / np.linalg.norm(fit.axis)
                if fit.type == "revolute":
                    Rba = se3.quat_to_matrix(np.r_[a * np.sin(-delta / 2), np.cos(-delta / 2)])
                    pts_b = (pts_b - fit.origin) @ Rba.T + fit.origin
                else:
                    pts_b = pts_b - a * delta
                merged = replace(pa, track=track, n_trajectories=pa.n_trajectories + pb.n_trajectories,
                                 frames_seen=int(track.valid.sum()), motion=max(pa.motion, pb.motion),
                                 rotation=max(pa.rotation, pb.rotation), points=np.vstack([pa.points, pts_b]))
                parts = [merged if p.name == pa.name else p for p in parts if p.name != pb.name]
                joins.append((pa.name, pb.name))
                done = True
                break
            if done:
                break
        if not done:
            break
    parts.sort(key=lambda p: -p.n_trajectories)
    out = []
    for i, p in enumerate(parts):
        name = f"part{i + 1}"
        out.append(replace(p, name=name, track=replace(p.track, name=name)))
    return out, joins
