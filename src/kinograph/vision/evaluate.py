"""Compare perceived part tracks with ground-truth part tracks (motions, not origins).

A perceived part track gives its reference point c_t and orientation Q_t (identity at the part's
first valid frame f0). A ground-truth body track gives G_t. The ground-truth motion since f0,
M_t = G_t · inv(G_f0), predicts c_t = M_t c_f0 and Q_t = rot(M_t). Errors per valid frame:
translation |c_t − M_t c_f0| (m) and rotation angle(Q_t, rot(M_t)) (rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from kinograph.kinematics import se3
from kinograph.types import PoseTrack


@dataclass(frozen=True)
class TrackError:
    """Median and 90th-percentile errors over the common valid frames (metres, radians), and the
    median errors over the frames where the true body has moved most (``moving_*``: the frames
    where the true motion has carried the part's reference point at least half its 95th-percentile
    distance, or turned it by at least half its 95th-percentile angle; NaN for a body that does
    not translate / turn). A part that sits still while the body moves for a few frames has a
    small overall median but not a small moving one."""

    part: str
    truth: str
    translation_median: float
    translation_p90: float
    rotation_median: float
    rotation_p90: float
    n_frames: int
    moving_translation_median: float = float("nan")
    moving_rotation_median: float = float("nan")

    def to_dict(self) -> dict:
        return {
            "part": self.part,
            "truth": self.truth,
            "translation_mm_median": 1000 * self.translation_median,
            "translation_mm_p90": 1000 * self.translation_p90,
            # null for a position-only part (its rotation was not observable)
            "rotation_deg_median": None if np.isnan(self.rotation_median) else float(np.degrees(self.rotation_median)),
            "rotation_deg_p90": None if np.isnan(self.rotation_p90) else float(np.degrees(self.rotation_p90)),
            "frames": self.n_frames,
            "moving_translation_mm_median": None if np.isnan(self.moving_translation_median) else 1000 * self.moving_translation_median,
            "moving_rotation_deg_median": None if np.isnan(self.moving_rotation_median) else float(np.degrees(self.moving_rotation_median)),
        }


def track_error(part: PoseTrack, truth: PoseTrack) -> TrackError:
    """Motion error of a perceived part track against a ground-truth body track (same length).

    The translation error is that of the part's reference point moved by the true body motion,
    which needs no orientation of the part; a position-only part track (orientations None: its
    rotation was not observable) gets rotation errors NaN."""
    v = part.valid & truth.valid
    idx = np.flatnonzero(v)
    if len(idx) == 0 or truth.orientations is None:
        return TrackError(part.name, truth.name, np.inf, np.inf, np.pi, np.pi, 0)
    f0 = int(np.flatnonzero(part.valid)[0])
    if not truth.valid[f0]:
        f0 = idx[0]
    Gq = truth.orientations
    Gp = truth.positions
    # M_t = G_t inv(G_f0)
    ip, iq = se3.invert(Gp[f0], Gq[f0])
    Mp, Mq = se3.compose(Gp[idx], Gq[idx], np.broadcast_to(ip, (len(idx), 3)), np.broadcast_to(iq, (len(idx), 4)))
    # the part's reference point at f0, moved by the true motion
    c0 = part.positions[f0]
    pred_c = Mp + se3.rotate(Mq, np.broadcast_to(c0, (len(idx), 3)))
    et = np.linalg.norm(part.positions[idx] - pred_c, axis=1)
    moved_t = _moving_median(et, np.linalg.norm(pred_c - c0, axis=1), 1e-3)
    if part.orientations is None:
        return TrackError(part.name, truth.name, float(np.median(et)), float(np.percentile(et, 90)),
                          float("nan"), float("nan"), len(idx), moved_t)
    # the part's own orientation at f0 (it should be the identity there), moved likewise
    pred_q = se3.quat_multiply(Mq, np.broadcast_to(part.orientations[f0], (len(idx), 4)))
    er = se3.quat_angle(part.orientations[idx], pred_q)
    moved_r = _moving_median(er, se3.quat_angle(Mq, np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(idx), 4))), 1e-2)
    return TrackError(part.name, truth.name, float(np.median(et)), float(np.percentile(et, 90)),
                      float(np.median(er)), float(np.percentile(er, 90)), len(idx), moved_t, moved_r)


def _moving_median(err: np.ndarray, moved: np.ndarray, least: float) -> float:
    """Median of ``err`` over the frames where ``moved`` (how far the truth has carried the
    reference point, or turned it) is at least half its 95th percentile; NaN when that percentile
    is below ``least`` (the body does not move that way)."""
    top = float(np.percentile(moved, 95)) if len(moved) else 0.0
    if not top >= least:
        return float("nan")
    return float(np.median(err[moved >= 0.5 * top]))


def match_parts(parts: dict[str, PoseTrack], truth: dict[str, PoseTrack]) -> list[TrackError]:
    """One-to-one assignment of perceived parts to ground-truth parts minimising the median
    translation error — the larger of the overall and the moving-frames median (Hungarian), plus
    a tenth of the rotation error in radians — and, to tell apart bodies whose motions differ in
    a short phase only (a monitor's screen and the neck it tilts on), a quarter of the 90th
    percentile translation error and a tenth of the 90th percentile rotation error; returns the
    errors of the matched pairs."""
    pn, tn = list(parts), list(truth)
    if not pn or not tn:
        return []
    E = [[track_error(parts[a], truth[b]) for b in tn] for a in pn]
    cost = np.array([[min(_worst(e.translation_median, e.moving_translation_median), 1e3)
                      + 0.1 * min(_worst(e.rotation_median, e.moving_rotation_median, 0.0), 10)
                      + 0.25 * min(_worst(e.translation_p90, 0.0), 1e3) + 0.1 * min(_worst(e.rotation_p90, 0.0), 10)
                      for e in row] for row in E])
    r, c = linear_sum_assignment(cost)
    return [E[i][j] for i, j in zip(r, c)]


def _worst(*errors: float) -> float:
    """The largest of the errors that are known (not NaN); NaN if none is."""
    known = [e for e in errors if not math.isnan(e)]
    return max(known) if known else float("nan")


def label_trajectories(traj, truth: dict[str, PoseTrack], tol: float = 0.03, min_motion: float = 0.03) -> tuple[np.ndarray, list[str]]:
    """Ground-truth body of each trajectory, from the true motions (for diagnostics and tests).

    For each trajectory and each body b (``truth`` tracks, e.g. ``world`` + parts), the body's
    motion since the trajectory's first frame predicts its later positions; the median
    prediction error is its residual. Returns (labels (n_tracks,) int: index into ``names``,
    -1 = explained by no body (hand, shadow, sliding contour), -2 = ambiguous (the bodies did
    not move apart during its life) or too short; names).
    """
    names = list(truth)
    n = traj.n_tracks
    res = np.full((n, len(names)), np.inf)
    order = np.lexsort((traj.frame, traj.track))
    tr, fr, X = traj.track[order], traj.frame[order], traj.xyz[order].astype(float)
    starts = np.searchsorted(tr, np.arange(n + 1))
    first = fr[starts[:-1].clip(max=len(fr) - 1)]
    x0 = X[starts[:-1].clip(max=len(fr) - 1)]
    f0 = first[tr]
    spread = np.zeros((n, len(names)))
    for b, name in enumerate(names):
        g = truth[name]
        Rg = se3.quat_to_matrix(g.orientations)
        tg = g.positions
        # M = G_t inv(G_f0): x_t = R_t R_f0^T (x0 - t_f0) + t_t
        loc = np.einsum("nji,nj->ni", Rg[f0], x0[tr] - tg[f0])
        pred = np.einsum("nij,nj->ni", Rg[fr], loc) + tg[fr]
        e = np.linalg.norm(pred - X, axis=1)
        disp = np.linalg.norm(pred - x0[tr], axis=1)  # how far the body carried the point
        for k in range(n):
            a, c = starts[k], starts[k + 1]
            if c - a >= 3:
                res[k, b] = np.median(e[a:c])
                spread[k, b] = disp[a:c].max()
    labels = np.full(n, -2, dtype=np.int64)
    best = np.argmin(res, axis=1)
    bv = res[np.arange(n), best]
    srt = np.sort(res, axis=1)
    second = srt[:, 1] if len(names) > 1 else np.full(n, np.inf)
    distinct = np.abs(second - bv) > tol  # some body predicts it clearly worse
    moved = spread.max(axis=1) > min_motion
    labels[(bv < tol) & distinct & moved] = best[(bv < tol) & distinct & moved]
    labels[np.isfinite(bv) & (bv >= tol) & moved] = -1
    return labels, names
