"""The vision pipeline: an RGB-D demonstration -> rigid parts with 6-DOF pose tracks (D_v).

    frames (streamed) -> FeatureTracker -> Trajectories -> cluster_trajectories -> Clustering
      -> estimate_motion per cluster -> background = the least-moving cluster
      -> refine_clusters (motions tested on every trajectory: merge, claim, release)
      -> part motions relative to the background -> rejection (few, short-lived, static, non-rigid)
      -> merge_fragments (one part seen at two times) -> free bodies split (a hand mixed into a
         part) or rejected -> the hand rejected -> a sub-body that articulated once split off
         (a backrest reclined on its seat) -> static parts rejected (moving within their noise,
         or rigid to the static scene) -> position-only parts (rotation unobservable)
      -> Perception (parts as PoseTracks in camera0)

See docs/vision.md for the method and how the hand/arm is rejected.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinograph.errors import KinographError
from kinograph.kinematics import se3
from kinograph.types import PoseTrack
from kinograph.vision.clustering import Clustering, background_config, cluster_trajectories
from kinograph.vision.config import VisionConfig
from kinograph.vision.poses import (ClusterMotion, apply_rows, depth_sigma, estimate_motion, estimate_motion_trimmed,
                                    relative_motion)
from kinograph.vision.fragments import merge_fragments
from kinograph.vision.geometry import line_direction
from kinograph.vision.refine import refine_clusters
from kinograph.vision.tracking import FeatureTracker, Trajectories

WORLD = "world"


@dataclass(frozen=True)
class Part:
    """A rigid part found by the vision pipeline.

    name: ``part1``, ``part2``, … (by decreasing number of trajectories); cluster: cluster id;
    track: PoseTrack in camera0 of the part's reference point (the centroid of its features at
    the first frame it is seen) — position (n, 3) m, orientation (n, 4) quaternion relative to
    that first frame, ``valid`` False where unseen; n_trajectories; frames_seen;
    rms: median per-frame rigid-fit residual (m); motion: robust maximum (95th percentile over the
    seen frames) of the reference point's displacement relative to the background (m); rotation:
    the same of its rotation (rad); points: (k, 3) its
    features' positions (camera0) at the first frame it is seen; latent_of: for a link of a latent
    chain (:func:`latent_links`) — seen by nobody, inferred from the motion phases of a tracked
    part — that part's name (its cluster is negative, it has no features), else None;
    chain_phases: for the tracked body of a latent chain, its motion phases (start, stop frame,
    joint type) in time order, else empty.
    source: what found it — ``features`` (clustered feature trajectories), ``depth`` (a moving
    surface tracked in the depth images, kinograph.vision.depth; no features) or ``latent``.
    """

    name: str
    cluster: int
    track: PoseTrack
    n_trajectories: int
    frames_seen: int
    rms: float
    motion: float
    rotation: float
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    latent_of: str | None = None
    chain_phases: tuple[tuple[int, int, str], ...] = ()
    source: str = "features"


@dataclass(frozen=True)
class Rejected:
    """A non-background cluster that is not reported as a part, and why.

    cluster: the internal cluster id (-1000-... a latent link, -2000-k a depth body); name: how
    messages call it ("candidate 1", numbered in the order rejected); other: the cluster id of the
    candidate the reason refers to, written ``{other}`` in ``reason`` until :func:`named_rejections`
    replaces it with that candidate's name as the user sees it (``part1``, ``candidate 2``);
    source: features or depth (a body tracked in the depth images), as :attr:`Part.source`;
    track: its motion relative to the static scene when it was posed (as a part's track), else
    None — what an evaluation matches against the truth to say which rule lost a true part."""

    cluster: int
    reason: str
    n_trajectories: int
    frames_seen: int
    detail: dict[str, float] = field(default_factory=dict)
    other: int | None = None
    name: str = ""
    source: str = "features"
    track: PoseTrack | None = field(default=None, repr=False, compare=False)


OTHER = "{other}"  # in a Rejected reason: the candidate it names, resolved by named_rejections


def named_rejections(parts: list["Part"], rejected: list[Rejected]) -> list[Rejected]:
    """The rejected candidates named as the user sees them: each ``candidate k`` (k in list order),
    and the candidate a reason refers to by the name it ends with — a reported part's (``part1``),
    else the rejected candidate's, else "another candidate" (merged into a part on the way)."""
    part_of = {p.cluster: p.name for p in reversed(parts)}  # (a free body's kept piece keeps its cluster)
    out = []
    for i, r in enumerate(rejected):
        out.append(replace(r, name=r.name or f"candidate {i + 1}"))
    for i, r in enumerate(out):
        if r.other is None or OTHER not in r.reason:
            continue
        name = part_of.get(r.other) or next(
            (q.name for j, q in enumerate(out) if q.cluster == r.other and j != i), "another candidate")
        out[i] = replace(r, reason=r.reason.replace(OTHER, name))
    return out


@dataclass(frozen=True)
class Perception:
    """Result of :func:`perceive`.

    parts: the rigid parts (N_v = len(parts)); background: the background cluster's motion as a
    PoseTrack (camera pose change; the identity for a static camera) — every part track is
    already expressed relative to it; rejected: clusters dropped and why; trajectories and
    clustering: the raw material (for overlays); timings: seconds per stage; stats: counters;
    up: the scene's vertical in camera0 (unit, against gravity) from the first depth image
    (:mod:`kinograph.vision.gravity`), None when not estimated or not recognisable.
    """

    parts: list[Part]
    background: PoseTrack
    background_cluster: int
    rejected: list[Rejected]
    trajectories: Trajectories
    clustering: Clustering
    n_frames: int
    timings: dict[str, float]
    stats: dict[str, Any]
    up: np.ndarray | None = None

    @property
    def n_parts(self) -> int:
        return len(self.parts)

    def tracks(self, include_world: bool = True) -> dict[str, PoseTrack]:
        """Part tracks keyed by name, plus (by default) the static ``world`` (identity poses) —
        the input of :func:`kinograph.kinematics.select_structure`."""
        out: dict[str, PoseTrack] = {}
        if include_world:
            n = self.n_frames
            q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
            out[WORLD] = PoseTrack(np.zeros((n, 3)), q, self.background.timestamps, None, WORLD, "camera0")
        for p in self.parts:
            out[p.name] = p.track
        return out


def _motion_track(m: ClusterMotion, name: str, timestamps: np.ndarray | None) -> PoseTrack:
    p, q = m.centroid_track()
    p = np.where(m.valid[:, None], p, 0.0)
    q = np.where(m.valid[:, None], q, np.array([0.0, 0.0, 0.0, 1.0]))
    # continuous quaternion signs
    last = None
    for k in np.flatnonzero(m.valid):
        if last is not None and q[k] @ last < 0:
            q[k] = -q[k]
        last = q[k]
    return PoseTrack(p, q, timestamps, m.valid.copy(), name, "camera0")


def _track_motion(part: "Part") -> ClusterMotion:
    """A part's pose track as a :class:`ClusterMotion` (reference point = its first position)."""
    tr = part.track
    v = tr.valid.copy()
    q = np.where(v[:, None], tr.orientations, np.array([0.0, 0.0, 0.0, 1.0]))
    R = se3.quat_to_matrix(q)
    c = tr.positions[np.flatnonzero(v)[0]] if v.any() else np.zeros(3)
    t = np.where(v[:, None], tr.positions - np.einsum("nij,j->ni", R, c), 0.0)
    n = len(v)
    return ClusterMotion(R, t, v, np.zeros(n, np.int64), np.full(n, part.rms), c, part.n_trajectories, 1.0, part.points)


def _camera_motion(part: "Part", base: ClusterMotion) -> ClusterMotion:
    """A part's motion in the camera frame of each image: its track (relative to the background)
    composed with the background's motion; valid where both are."""
    m = _track_motion(part)
    R = base.R @ m.R
    t = np.einsum("nij,nj->ni", base.R, m.t) + base.t
    return ClusterMotion(R, t, m.valid & base.valid, m.n_inliers, m.rms, m.centroid, m.n_tracks, m.inlier_fraction)


def pose_jitter(track: PoseTrack) -> float:
    """Robust frame-to-frame position noise (m) of a track: the MAD of its second differences
    over runs of three consecutive valid frames, divided by √6 (a smooth motion's second
    difference is ≈ 0 at video rate; what remains is noise). NaN with fewer than 5 such runs."""
    v = track.valid
    ok = v[:-2] & v[1:-1] & v[2:]
    idx = np.flatnonzero(ok)
    if len(idx) < 5:
        return float("nan")
    P = track.positions
    return _noise_from_second_differences(P[idx] - 2.0 * P[idx + 1] + P[idx + 2])


def _noise_from_second_differences(d2: np.ndarray) -> float:
    """Per-sample noise of a smooth signal from its second differences (k, 3): white noise of
    σ per axis gives second differences of σ·√6, a motion smooth at video rate ≈ 0; the MAD
    (×1.4826) per axis makes it robust to the frames where the motion accelerates."""
    s = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / np.sqrt(6.0)
    return float(np.linalg.norm(s))


def rotation_jitter(track: PoseTrack) -> float:
    """Robust frame-to-frame orientation noise (rad) of a track, as :func:`pose_jitter` for
    positions: the MAD of the second differences of its frame-to-frame rotation vectors over runs
    of three consecutive valid frames, divided by √6. NaN without orientations or with fewer
    than 5 such runs."""
    if track.orientations is None:
        return float("nan")
    v = track.valid
    idx = np.flatnonzero(v[:-2] & v[1:-1] & v[2:])
    if len(idx) < 5:
        return float("nan")
    q = track.orientations
    w0 = se3.quat_to_rotvec(se3.quat_multiply(se3.quat_conjugate(q[idx]), q[idx + 1]))
    w1 = se3.quat_to_rotvec(se3.quat_multiply(se3.quat_conjugate(q[idx + 1]), q[idx + 2]))
    return _noise_from_second_differences(w1 - w0)


def moves_within_noise(part: "Part", k: float) -> bool:
    """Whether a part's motion relative to the static scene is below ``k`` times its pose noise,
    in translation (its :attr:`Part.motion` vs :func:`pose_jitter`) and in rotation
    (:attr:`Part.rotation` vs :func:`rotation_jitter`; a position-only track has none). A
    cluster of noisy far points whose pose wanders as members come and go moves by a few times its
    noise; a demonstrated part by tens to hundreds. Not judged (False) without a noise estimate."""
    jt, jr = pose_jitter(part.track), rotation_jitter(part.track)
    if not np.isfinite(jt):
        return False
    return part.motion < k * jt and not (np.isfinite(jr) and part.rotation >= k * jr)


def member_motion_snr(traj: Trajectories, members: np.ndarray, base: ClusterMotion | None, min_obs: int = 8) -> float:
    """Median over a cluster's member trajectories of how far each one moves relative to the
    static scene in units of its own noise: the largest displacement of its 5-frame running
    median from its first value, divided by its frame-to-frame noise (the MAD of its second
    differences / √6, floored at 0.1 mm). A demonstrated part's features each move by tens of
    their noise; a cluster assembled from noisy far features, whose pose drifts as its members
    come and go, moves by a few to ~15. NaN without members of ≥ ``min_obs`` observations."""
    from scipy.ndimage import median_filter

    ratios = []
    for _, _, Y in _member_coordinates(traj, members, base):
        if len(Y) < max(min_obs, 5):
            continue
        noise = _noise_from_second_differences(Y[:-2] - 2.0 * Y[1:-1] + Y[2:])
        S = median_filter(Y, size=(5, 1), mode="nearest")
        ratios.append(float(np.linalg.norm(S - S[0], axis=1).max()) / max(noise, 1e-4))
    return float(np.median(ratios)) if ratios else float("nan")


def _jointed_to(part: "Part", other: "Part", cfg: VisionConfig) -> bool:
    """Whether ``part`` is an object part articulated on ``other`` rather than a hand that grasps
    it and lets go: seen for about as long as ``other`` (≥ 80 % of its frames: a part attached to
    another is in view whenever that one is, a hand only while it manipulates), and a 1-DOF joint
    to ``other`` explains it to about its pose noise (a backrest that reclines on a seat it
    otherwise moves with)."""
    if cfg.max_joint_ratio <= 0 or part.frames_seen < 0.8 * other.frames_seen:
        return False
    return joint_ratio(part, [other], include_world=False) <= cfg.max_joint_ratio


def joint_ratio(part: "Part", parts: list["Part"], min_common: int = 20, include_world: bool = True,
                noise_floor: float = 0.0) -> float:
    """How well the best 1-DOF joint explains a part: min over the static scene and the other
    parts (sharing ≥ ``min_common`` frames and at least half of the part's own) of the best
    model's position error divided by the relative track's :func:`pose_jitter` (at least
    ``noise_floor`` m). ≈ 1–3 for a jointed part, ≫ 1 for a free body."""
    from kinograph.kinematics.models import FitConfig, fit_all

    best = float("inf")
    cands = ([part.track] if include_world else []) + [part.track.relative_to(q.track) for q in parts if q.name != part.name]
    need = max(min_common, 0.5 * part.track.valid.sum())  # a joint explains most of its life
    for tr in cands:
        if tr.valid.sum() < need:
            continue
        j = pose_jitter(tr)
        if not np.isfinite(j) or j <= 0:
            continue
        try:
            fit = fit_all(tr, FitConfig()).best
        except Exception:  # noqa: BLE001 - a degenerate track cannot vouch for a joint
            continue
        best = min(best, float(fit.pos_error) / max(j, noise_floor, 1e-4))
    if not np.isfinite(best):
        return 0.0 if include_world else float("inf")  # nothing to judge by: no evidence against
    return best


def active_frames(traj: Trajectories, min_px: float = 0.5, min_features: int = 3) -> int:
    """Frames from the first to the last in which something moves in the image: at least
    ``min_features`` tracked features shift by ``min_px`` or more from the previous frame. A
    recording that rests still for seconds before and after the motion (a real one, usually) is
    judged by its motion's length, not its own: the part seen while it moved is not
    "short-lived" in a video padded with still frames. The whole video when nothing moves."""
    order = np.lexsort((traj.frame, traj.track))
    tr, fr = traj.track[order], traj.frame[order]
    uv = traj.uv[order].astype(float)
    step = (tr[1:] == tr[:-1]) & (fr[1:] == fr[:-1] + 1)
    moved = step & (np.linalg.norm(uv[1:] - uv[:-1], axis=1) >= min_px)
    count = np.bincount(fr[1:][moved], minlength=traj.n_frames)
    busy = np.flatnonzero(count >= min_features)
    if not len(busy):
        return traj.n_frames
    return int(busy[-1] - busy[0] + 2)  # (+1: the frame before the first step)


def candidate_part(cluster: int, m: ClusterMotion, base: ClusterMotion, cfg: VisionConfig, n_frames: int,
                   timestamps: np.ndarray | None = None, name: str = "part") -> "tuple[Part | None, Rejected | None]":
    """A cluster's motion relative to the background as a :class:`Part`, or why it is not one:
    few trajectories, short-lived (``n_frames``: the frames it is judged against, see
    :func:`active_frames`), static or non-rigid (see :class:`VisionConfig`)."""
    rel = relative_motion(m, base)
    d, a = _extent(rel)
    n_seen = int(rel.valid.sum())
    med_rms = float(np.nanmedian(rel.rms[rel.valid])) if n_seen else float("nan")
    info = {"motion_m": d, "rotation_rad": a, "rms_m": med_rms}
    if m.n_tracks < cfg.min_part_trajectories:
        reason = "few trajectories"
    elif n_seen < max(cfg.min_track_frames, cfg.min_seen_fraction * n_frames):
        reason = "short-lived"
    elif d < cfg.min_motion and a < cfg.min_rotation:
        reason = "static"
    elif not med_rms <= cfg.max_residual:
        reason = "non-rigid"
    else:
        return Part(name, cluster, _motion_track(rel, name, timestamps), rel.n_tracks, n_seen, med_rms, d, a,
                    rel.points), None
    return None, Rejected(cluster, reason, m.n_tracks, n_seen, info,
                          track=_motion_track(rel, name, timestamps) if n_seen else None)


def split_free_body(traj: Trajectories, labels: np.ndarray, part: "Part", base: ClusterMotion, others: list["Part"],
                    cfg: VisionConfig, rng: np.random.Generator,
                    timestamps: np.ndarray | None = None) -> "tuple[Part, float] | None":
    """The jointed piece of a cluster that moves as a free body because the hand is mixed in.

    A hand that holds a door moves almost rigidly with it while its features are seen, so
    pairwise clustering (whose tolerance at 2–3 m is 1–2 cm) merges them. Candidate pieces: the
    members clustered again with the tolerance halved and every pair counted as full evidence,
    and the members left when those that drove the pose off its best joint are removed
    (:func:`_joint_trim`). Each piece with enough trajectories is posed on its own; the one whose
    best 1-DOF joint (to the static scene or another part) explains it best, if within
    ``max_joint_ratio``, is returned with that ratio. ``labels`` is updated in place (the rest of
    the cluster -> -1).
    """
    from kinograph.vision.clustering import average_linkage, distance_deviation

    members = np.flatnonzero(labels == part.cluster)
    if len(members) < 2 * cfg.min_part_trajectories:
        return None
    kf = np.unique(traj.frame[np.isin(traj.track, members)])
    X = traj.dense(members, kf)
    dev, _ = distance_deviation(X, None, cfg.min_common)
    with np.errstate(all="ignore"):
        sig = depth_sigma(np.nanmedian(X[:, :, 2], axis=0), cfg)
    tol = 0.5 * (cfg.rigid_tolerance + 2.0 * np.sqrt(sig[:, None] ** 2 + sig[None, :] ** 2))
    lab = average_linkage(dev / tol, 1.0)
    pieces = [members[lab == k] for k in np.unique(lab)]
    trimmed = _joint_trim(traj, members, part, base, cfg)
    if trimmed is not None:
        pieces.append(trimmed)
    best: tuple[Part, float, np.ndarray] | None = None
    for piece in pieces:
        if len(piece) < cfg.min_part_trajectories:
            continue
        member = np.zeros(traj.n_tracks, dtype=bool)
        member[piece] = True
        m, kept = estimate_motion_trimmed(traj, member, cfg, rng)
        cand, _ = candidate_part(part.cluster, m, base, cfg, active_frames(traj), timestamps, part.name)
        if cand is None:
            continue
        r = joint_ratio(cand, others)
        if r <= cfg.max_joint_ratio and (best is None or r < best[1]):
            best = (cand, r, member & kept)
    if best is None:
        return None
    labels[labels == part.cluster] = -1
    labels[best[2]] = part.cluster
    return best[0], best[1]


def rigid_to_scene(part: "Part") -> bool:
    """Whether rigid is the BIC-best model of the part's track relative to the static scene
    (default :class:`~kinograph.kinematics.models.FitConfig`: σ 1 cm / 0.05 rad, as the joint
    fits use). A track no model can be fitted to is not judged (False)."""
    from kinograph.kinematics.models import FitConfig, fit_all

    try:
        return fit_all(part.track, FitConfig()).best.type == "rigid"
    except (KinographError, ValueError, np.linalg.LinAlgError):
        return False


def step_changes(traj: Trajectories, motion: ClusterMotion, members: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per member trajectory, the largest persistent step of its body coordinates under
    ``motion`` (camera frame): L_f = M_f⁻¹ x(f) over the frames where the motion is valid, split
    at the frame s maximising |mean L before s − mean L from s on| with ≥ ``k`` observations on
    each side. Returns (step (m), frame of s); NaN / -1 for trajectories with < 2k observations.

    A point of the body keeps its body coordinates; a point of a sub-body that articulated once
    (a backrest that reclined, then moved with the seat) jumps between two of them, and every
    point of that sub-body jumps at the same time. A glitch of a few frames barely moves a mean."""
    steps = np.full(len(members), np.nan)
    when = np.full(len(members), -1, dtype=np.int64)
    col = {int(t): i for i, t in enumerate(members)}
    for t, fr, L in _member_coordinates(traj, members, motion, inverse=True):
        n = len(L)
        if n < 2 * k:
            continue
        c = np.cumsum(L, axis=0)
        s = np.arange(k, n - k + 1)  # observations before the split
        before = c[s - 1] / s[:, None]
        after = (c[-1] - c[s - 1]) / (n - s)[:, None]
        d = np.linalg.norm(before - after, axis=1)
        j = int(np.argmax(d))
        steps[col[t]] = float(d[j])
        when[col[t]] = int(fr[s[j]])
    return steps, when


def _member_coordinates(traj: Trajectories, members: np.ndarray, motion: ClusterMotion | None,
                        inverse: bool = False):
    """Yield (trajectory id, frames, positions) for each member trajectory, in frame order, over
    the frames where ``motion`` is valid, its observations moved by that motion (``inverse``:
    into the moving body's coordinates); raw camera coordinates when ``motion`` is None."""
    rows = np.flatnonzero(np.isin(traj.track, members))
    f = traj.frame[rows]
    if motion is not None:
        keep = motion.valid[f]
        rows, f = rows[keep], f[keep]
        X = apply_rows(motion.R, motion.t, f, traj.xyz[rows], inverse=inverse)
    else:
        X = traj.xyz[rows].astype(float)
    tid = traj.track[rows]
    o = np.argsort(tid, kind="stable")  # rows are in frame order; keep it within each track
    tid, f, X = tid[o], f[o], X[o]
    cuts = np.flatnonzero(np.diff(tid)) + 1
    for t, ff, Y in zip(np.split(tid, cuts), np.split(f, cuts), np.split(X, cuts)):
        if len(t):
            yield int(t[0]), ff, Y


def split_articulated(traj: Trajectories, labels: np.ndarray, part: "Part", base: ClusterMotion, new_cluster: int,
                      cfg: VisionConfig, rng: np.random.Generator,
                      timestamps: np.ndarray | None = None) -> "tuple[Part, Part] | None":
    """A sub-body hidden in a part: trajectories whose body coordinates all step at one time.

    A backrest that reclines once and otherwise turns with its seat stays in the seat's cluster:
    the pair distances between the two differ only before (or after) the recline, a small share
    of the frames, and their deviation over the whole video stays within tolerance. Under the
    part's motion (posed mostly by the seat) each backrest point shows a persistent step of its
    body coordinates (:func:`step_changes`), and all of them step at the same time.

    1. Candidates: members whose step exceeds their explain tolerance (1 cm + 3σ(z)); the seed:
       the candidates whose steps fall in the densest window of 2·``min_track_frames`` frames
       (≥ ``min_inliers``); the seed is posed, and a candidate that does not step under the
       seed's motion joins it. The group needs ``min_cluster_size`` trajectories (not
       ``min_part_trajectories``: the common step is evidence a cluster of that size lacks).
    2. The group and the rest are posed again and must both be parts (:func:`candidate_part`).
    3. The group must articulate on the rest: its relative pose moves (≥ ``min_motion`` or
       ``min_rotation``) along a 1-DOF joint (:func:`joint_ratio` ≤ ``max_joint_ratio``), is
       seen at rest for ``min_track_frames`` frames before and after the change, and the rest
       holds still meanwhile (it moves < ``min_motion`` and turns < ``min_rotation`` between
       20 % and 80 % of the change): one joint at a time, as demonstrators actuate them. A pose
       track's drift while the whole part moves (a door's features at a grazing angle) is not an
       articulation.

    Returns (rest, group) — the rest keeps the part's cluster id, the group gets
    ``new_cluster`` (``labels`` updated in place) — or None."""
    from scipy.ndimage import median_filter

    from kinograph.vision.refine import explain_tolerance

    k = cfg.min_track_frames
    members = np.flatnonzero(labels == part.cluster)
    if len(members) < cfg.min_part_trajectories + cfg.min_cluster_size:
        return None
    step, when = step_changes(traj, _camera_motion(part, base), members, k)
    tol = explain_tolerance(traj, members, cfg)
    cand = np.flatnonzero(step > tol)
    if len(cand) < cfg.min_inliers:
        return None
    w = when[cand]
    W = 2 * k
    count = np.array([np.sum((w >= f) & (w < f + W)) for f in w])
    f0 = int(w[int(np.argmax(count))])
    seed = cand[(w >= f0) & (w < f0 + W)]
    if len(seed) < cfg.min_inliers:
        return None
    # grow the seed: a member that steps under the part's motion but not under the seed's
    member = np.zeros(traj.n_tracks, dtype=bool)
    member[members[seed]] = True
    ms = estimate_motion(traj, member, cfg, rng)
    s_sub, _ = step_changes(traj, ms, members, k)
    join = (step > tol) & (s_sub < tol)
    join[seed] = True
    group = members[join]
    if len(group) < cfg.min_cluster_size:
        return None
    out = []
    # the group's common step is evidence that a cluster of its size does not otherwise have
    small = replace(cfg, min_part_trajectories=cfg.min_cluster_size)
    for ids, nm, c_cfg in ((np.setdiff1d(members, group), part.name, cfg), (group, part.name + "-sub", small)):
        member = np.zeros(traj.n_tracks, dtype=bool)
        member[ids] = True
        mo, kept = estimate_motion_trimmed(traj, member, cfg, rng)
        c, _ = candidate_part(part.cluster, mo, base, c_cfg, active_frames(traj), timestamps, nm)
        if c is None:
            return None
        out.append((c, member & kept))
    (rest, rest_m), (sub, sub_m) = out
    rel = sub.track.relative_to(rest.track)
    both = np.flatnonzero(rel.valid)
    if len(both) < cfg.min_track_frames:
        return None
    disp = np.linalg.norm(rel.positions[both] - rel.positions[both[0]], axis=1)
    ang = se3.quat_angle(rel.orientations[both], np.broadcast_to(rel.orientations[both[0]], (len(both), 4)))
    if np.percentile(disp, 95) < cfg.min_motion and np.percentile(ang, 95) < cfg.min_rotation:
        return None
    # one joint at a time: the rest holds still while the group articulates on it (a pose
    # track's drift while the whole part moves is not an articulation)
    change = median_filter(np.maximum(disp / cfg.min_motion, ang / cfg.min_rotation), 5)
    top = float(change.max())
    ia, ib = int(np.argmax(change >= 0.2 * top)), int(np.argmax(change >= 0.8 * top))
    if ia < k or ib > len(both) - 1 - k:  # seen at rest on both sides of the articulation
        return None
    a, b = both[ia], both[ib]
    tr = rest.track
    if not (tr.valid[a] and tr.valid[b]):
        return None
    moved = float(np.linalg.norm(tr.positions[b] - tr.positions[a])) / cfg.min_motion
    turned = float(se3.quat_angle(tr.orientations[b][None], tr.orientations[a][None])[0]) / cfg.min_rotation
    if max(moved, turned) >= 1.0:
        return None
    if joint_ratio(sub, [rest], include_world=False) > cfg.max_joint_ratio:
        return None
    labels[labels == part.cluster] = -1
    labels[rest_m] = part.cluster
    labels[sub_m] = new_cluster
    return rest, replace(sub, cluster=new_cluster)


def _joint_trim(traj: Trajectories, members: np.ndarray, part: "Part", base: ClusterMotion,
                cfg: VisionConfig) -> np.ndarray | None:
    """Members of a free-body cluster that did not drive its pose where the pose leaves its best
    1-DOF joint: in the frames the joint fit calls outliers the pose follows the hand, and the
    trajectories it explains there (residual < tol) are the hand's."""
    from kinograph.kinematics.models import FitConfig, fit_all
    from kinograph.vision.poses import motion_residuals
    from kinograph.vision.refine import explain_tolerance

    tr = part.track
    try:
        fit = fit_all(tr, FitConfig()).best
    except Exception:  # noqa: BLE001
        return None
    vidx = np.flatnonzero(tr.valid)
    if fit.type == "rigid" or not len(vidx):
        return None
    out = np.zeros(len(tr.valid), dtype=bool)
    out[vidx[~fit.inlier]] = True
    if out.sum() < 3:
        return None
    cam = _camera_motion(part, base)
    m_out = replace(cam, valid=cam.valid & out)
    r, n = motion_residuals(traj, m_out, members, 3)
    tol = explain_tolerance(traj, members, cfg)
    hand = (r < tol) & (n >= 3)
    return members[~hand] if hand.any() else None


def _extent(m: ClusterMotion) -> tuple[float, float]:
    """Robust maxima (95th percentiles over the valid frames) of the displacement (m) of the
    cluster's reference point and of its rotation (rad)."""
    if not m.valid.any():
        return 0.0, 0.0
    p, q = m.centroid_track()
    v = m.valid
    disp = np.linalg.norm(p[v] - m.centroid, axis=1)
    ang = se3.quat_angle(q[v], np.array([0.0, 0.0, 0.0, 1.0]))
    # robust maximum (ignore the worst 5 % of frames: glitches)
    return float(np.percentile(disp, 95)), float(np.percentile(ang, 95))


def attached_fraction(a: ClusterMotion, b: ClusterMotion, tol: float) -> tuple[float, int]:
    """Fraction of the common valid frames in which cluster ``a`` stays rigidly attached to ``b``.

    The relative pose inv(B_t)·A_t is compared with its value at the first common frame (the
    displacement of a's reference point, metres). Returns (fraction within ``tol``, number of
    common frames)."""
    common = a.valid & b.valid
    n = int(common.sum())
    if n < 2:
        return 0.0, n
    rel = relative_motion(a, b)
    p, _ = rel.centroid_track()
    p = p[common]
    d = np.linalg.norm(p - p[0], axis=1)
    return float(np.mean(d < tol)), n


def moving_frames(m: ClusterMotion, window: int = 3, threshold: float = 0.01) -> np.ndarray:
    """(n,) bool: valid frames around which (±``window`` frames) the cluster's reference point
    moves more than ``threshold`` metres."""
    P, _ = m.centroid_track()
    out = np.zeros(len(P), dtype=bool)
    idx = np.flatnonzero(m.valid)
    for i in idx:
        j = idx[(idx >= i - window) & (idx <= i + window)]
        out[i] = np.linalg.norm(P[j].max(0) - P[j].min(0)) > threshold
    return out


def contour_members(traj: Trajectories, members: np.ndarray, gap: float, k: int = 3) -> np.ndarray:
    """(len(members),) bool: trajectories of a cluster that sit, in the image, among the cluster's
    other features but ``gap`` metres or more behind them (the median depth of their ``k`` nearest
    co-visible members) in most of the frames where they have such neighbours. KLT follows a
    corner that a moving part's edge forms against the background: it moves with the part in the
    image while its depth is the background's, and its lever arm bends the part's rotation."""
    out = np.zeros(len(members), bool)
    if len(members) <= k:
        return out
    col = np.full(traj.n_tracks, -1, np.int64)
    col[members] = np.arange(len(members))
    sel = col[traj.track] >= 0
    fr, j = traj.frame[sel], col[traj.track[sel]]
    uv, z = traj.uv[sel].astype(float), traj.xyz[sel, 2].astype(float)
    behind = np.zeros(len(members))
    judged = np.zeros(len(members))
    starts = np.searchsorted(fr, np.arange(traj.n_frames + 1))
    for f in range(traj.n_frames):
        a, b = starts[f], starts[f + 1]
        if b - a <= k:
            continue
        d = np.linalg.norm(uv[a:b, None] - uv[None, a:b], axis=-1)
        np.fill_diagonal(d, np.inf)
        nn = np.argsort(d, axis=1)[:, :k]
        zn = np.median(z[a:b][nn], axis=1)
        judged[j[a:b]] += 1
        behind[j[a:b]] += z[a:b] - zn > gap
    ok = judged >= 3
    out[ok] = behind[ok] > 0.5 * judged[ok]
    return out


def end_speeds(track: PoseTrack, k: int = 5, lever: float = 0.2, fps: float = 30.0) -> tuple[float, float]:
    """Mean speed (m/s; a rotation counts as the motion of a point ``lever`` m from its axis) over
    the first and the last ``k`` frames a track is seen (time from its timestamps, else ``fps``)."""
    v = np.flatnonzero(track.valid)
    if len(v) < 2:
        return 0.0, 0.0
    k = min(k, len(v) - 1)
    P, Q, ts = track.positions, track.orientations, track.timestamps

    def speed(i: int, j: int) -> float:
        d = float(np.linalg.norm(P[j] - P[i]))
        if Q is not None:
            d += lever * float(se3.quat_angle(Q[j:j + 1], Q[i:i + 1])[0])
        dt = float(ts[j] - ts[i]) if ts is not None else (j - i) / fps
        return d / max(dt, 1e-6)

    return speed(v[0], v[k]), speed(v[-1 - k], v[-1])


def holds(p: "Part", p2: "Part", mp: ClusterMotion, mp2: ClusterMotion, cfg: VisionConfig) -> tuple[float, float] | None:
    """Whether part ``p`` follows part ``p2`` loosely during ``p2``'s motion as a hand that holds
    and moves it: seen in ≥ 60 % of p2's moving frames, within ``hand_radius`` of it
    (:func:`follower_spread`) and turning more than ``hand_rotation`` relative to it. A part
    jointed to p2 (a seat under the backrest that reclined on it) does the same, but is seen for
    as long as p2 (≥ 80 % of its frames) and a 1-DOF joint explains it; a hand is seen only while
    it manipulates (:func:`_jointed_to`). ``mp`` / ``mp2``: the parts' motions
    (:func:`_track_motion`). Returns (spread m, rotation rad) when it holds, else None."""
    mv2 = moving_frames(mp2)
    spread, rot, n = follower_spread(mp, mp2)
    if not (n >= max(5, 0.6 * int(mv2.sum())) and spread < cfg.hand_radius and rot > cfg.hand_rotation):
        return None
    if _jointed_to(p, p2, cfg):
        return None
    return spread, rot


def follower_spread(h: ClusterMotion, p: ClusterMotion) -> tuple[float, float, int]:
    """How loosely cluster ``h`` follows part ``p`` while ``p`` moves: the 90th percentile of
    the distance of h's reference point (expressed in p's moving frame) from its median (m),
    the 90th percentile of h's rotation relative to p (rad), and the number of frames used
    (those where p moves and h is seen)."""
    mv = moving_frames(p) & h.valid
    n = int(mv.sum())
    if n < 5:
        return float("inf"), float("inf"), n
    r = relative_motion(h, p)
    P, Q = r.centroid_track()
    P, Q = P[mv], Q[mv]
    spread = float(np.percentile(np.linalg.norm(P - np.median(P, axis=0), axis=1), 90))
    rot = float(np.percentile(se3.quat_angle(Q, Q[len(Q) // 2]), 90))
    return spread, rot, n


def rotation_unobservable(part: "Part", cfg: VisionConfig) -> bool:
    """Whether the part's features lie on a line (second principal spread < ``line_width``)
    parallel, within ``line_axis_angle``, to the axis of the revolute joint its positions alone
    fit, and its orientation turned by less than ``line_lag`` of that arc's angle: Kabsch cannot
    see a rotation about the line its features span, so its orientation track lags the joint's
    angle, while the positions on the arc show it.
    (A line across the axis — a handle turning about a perpendicular hinge — does show it.)"""
    if part.track.orientations is None:
        return False
    d, spread = line_direction(part.points)
    if spread >= cfg.line_width:
        return False
    from kinograph.kinematics.models import FitConfig, fit_all

    tr = part.track
    try:
        m = fit_all(PoseTrack(tr.positions, None, tr.timestamps, tr.valid), FitConfig()).models["revolute"]
    except (KinographError, ValueError, np.linalg.LinAlgError):
        return False
    a = np.asarray(m.axis, dtype=float)
    a = a / np.linalg.norm(a)
    if np.arccos(min(1.0, abs(float(a @ d)))) >= cfg.line_axis_angle:
        return False
    # an orientation that nonetheless turned with the arc (the line is not exactly parallel,
    # or the prior held it well) is kept; one that lags it is the unobservable rotation
    v = np.flatnonzero(tr.valid)
    seen = float(se3.quat_angle(tr.orientations[v], np.broadcast_to(tr.orientations[v[0]], (len(v), 4))).max())
    return bool(seen < cfg.line_lag * float(m.range[1] - m.range[0]))


def edge_sliding(traj: Trajectories, members: np.ndarray, edge_ratio: float = 0.25, min_px: float = 3.0,
                 angle: float = math.radians(25.0)) -> tuple[float, float]:
    """(fraction of ``members`` detected on a straight image edge — structure-tensor
    λ_min/λ_max < ``edge_ratio`` —, fraction of the members that moved ≥ ``min_px`` in the image
    that are such edge features displaced along their edge, within ``angle``). KLT cannot see
    motion along a straight edge (the aperture problem): a part whose features are nearly all on
    edges and moved along them may be features sliding down an edge, not a moving body."""
    members = np.asarray(members, dtype=np.int64)
    if traj.edge is None or not len(members):
        return 0.0, 0.0
    e = traj.edge[members]
    on_edge = e[:, 0] < edge_ratio
    order = np.lexsort((traj.frame, traj.track))
    tr, uv = traj.track[order], traj.uv[order].astype(float)
    starts = np.searchsorted(tr, np.arange(traj.n_tracks + 1))
    first, last = starts[members], starts[members + 1] - 1
    ok = last >= first
    disp = np.where(ok[:, None], uv[np.maximum(last, 0)] - uv[np.minimum(first, len(uv) - 1)], 0.0)
    mag = np.linalg.norm(disp, axis=1)
    tangent = np.c_[-e[:, 2], e[:, 1]]  # perpendicular to the strongest gradient
    with np.errstate(invalid="ignore", divide="ignore"):
        along = np.abs((disp * tangent).sum(axis=1)) / mag > math.cos(angle)
    moved = ok & (mag >= min_px)
    slid = moved & on_edge & along
    return float(on_edge.mean()), float(slid.sum() / max(int(moved.sum()), 1))


def sliding_parts(p: "Perception", min_edge: float = 0.75, min_slid: float = 0.5) -> list[tuple[str, int, int, float]]:
    """Parts of ``p`` whose features sit on straight image edges (at least ``min_edge`` of them)
    and moved along those edges (at least ``min_slid`` of the moving ones): (name, trajectories,
    edge trajectories, fraction slid)."""
    out = []
    for part in p.parts:
        mem = np.flatnonzero(p.clustering.labels == part.cluster)
        e, slid = edge_sliding(p.trajectories, mem)
        if len(mem) and e >= min_edge and slid >= min_slid:
            out.append((part.name, len(mem), int(round(e * len(mem))), slid))
    return out


def _position_only(part: "Part") -> "Part":
    tr = part.track
    return replace(part, track=PoseTrack(tr.positions, None, tr.timestamps, tr.valid, tr.name, tr.frame))


def analyse(traj: Trajectories, config: VisionConfig = VisionConfig(), timestamps: np.ndarray | None = None,
            rng: np.random.Generator | None = None, up: np.ndarray | None = None, name_rejected: bool = True,
            stage: Callable[[str], None] | None = None) -> tuple[list[Part], ClusterMotion | None, int, list[Rejected], Clustering, dict[str, float]]:
    """Cluster trajectories and turn the clusters into parts (no I/O; used by :func:`perceive`).
    ``up``: the scene's vertical in camera0, if known (orders the joints of a latent chain).
    ``name_rejected``: name the rejected candidates (:func:`named_rejections`; off when more
    rules follow, as perceive's depth bodies). ``stage(name)`` is called as each stage starts
    (``clustering``, ``poses``, ``part rules``; :data:`STAGES`)."""
    stage = stage or (lambda name: None)
    cfg = config
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    T = traj.n_frames
    t0 = time.perf_counter()
    stage("clustering")
    clus = cluster_trajectories(traj, cfg, rng)
    t1 = time.perf_counter()
    stage("poses")
    motions: dict[int, ClusterMotion] = {}
    labels = clus.labels.copy()
    for c in range(clus.n_clusters):
        if c == 0:
            motions[c] = estimate_motion(traj, labels == c, cfg, rng)
            continue
        motions[c], kept = estimate_motion_trimmed(traj, labels == c, cfg, rng)
        labels[(labels == c) & ~kept] = -1
    clus = Clustering(labels, clus.keyframes, clus.sample)
    t2 = time.perf_counter()
    timings = {"cluster": t1 - t0, "poses": t2 - t1}
    if not motions:
        return [], None, -1, [], clus, timings
    seen = {c: int(m.valid.sum()) for c, m in motions.items()}
    ext = {c: _extent(m) for c, m in motions.items()}
    # background: among clusters seen in at least half the frames (else all), the one whose
    # reference point moves least; ties -> more trajectories (clusters are sorted by size)
    pool = [c for c in motions if seen[c] >= 0.5 * T] or list(motions)
    bg = min(pool, key=lambda c: (round(ext[c][0], 3), c))
    stage("part rules")
    if cfg.refine_rounds > 0:
        labels, motions, _ = refine_clusters(traj, labels, motions, bg, cfg, rng, cfg.refine_rounds)
        clus = Clustering(labels, clus.keyframes, clus.sample)
        timings["refine"] = time.perf_counter() - t2
    # background corners dragged along by a part's edge: out of the part, which is posed again
    # (labels is clus.labels: edited in place)
    if cfg.contour_gap > 0:
        for c in list(motions):
            if c == bg:
                continue
            mem = np.flatnonzero(labels == c)
            bad = contour_members(traj, mem, cfg.contour_gap)
            if bad.any() and len(mem) - bad.sum() >= cfg.min_cluster_size:
                labels[mem[bad]] = -1
                motions[c], kept = estimate_motion_trimmed(traj, labels == c, cfg, rng)
                labels[(labels == c) & ~kept] = -1
    if (wide := background_config(motions[bg], cfg)) is not None:
        motions[bg] = estimate_motion(traj, labels == bg, wide, rng)
    base = motions[bg]
    rejected: list[Rejected] = []
    cands: list[Part] = []
    n_active = active_frames(traj)
    for c, m in motions.items():
        if c == bg:
            continue
        cand, reason = candidate_part(c, m, base, cfg, n_active, timestamps)
        if cand is None:
            rejected.append(reason)
        else:
            cands.append(cand)
    parts = _renamed(cands)
    # the late rules, in order: each takes the parts the previous ones kept
    ctx = _Rules(traj, labels, base, cfg, rng, timestamps, rejected, up)
    for on, rule in (
        (cfg.join_fragments, _join_fragments),
        (cfg.max_joint_ratio > 0, _free_bodies),
        (True, _attached_hands),
        (True, _holding_hands),
        (cfg.entry_exit_speed > 0, _entering_arms),
        (cfg.split_articulated, _sub_bodies),
        (cfg.reject_rigid or cfg.min_motion_snr > 0 or cfg.min_member_snr > 0, _static_parts),
        (cfg.min_depth_readable > 0 and cfg.depth_bodies, _boundary_parts),
        (cfg.line_width > 0, _unobservable_rotations),
        (cfg.latent_chains, _latent_chains),
    ):
        if on and parts:
            parts = rule(parts, ctx)
    parts = _renamed(parts)
    if name_rejected:
        rejected = named_rejections(parts, rejected)
    timings["select"] = time.perf_counter() - t2
    return parts, base, bg, rejected, clus, timings


def _renamed(parts: list[Part]) -> list[Part]:
    """The parts, largest first, named part1, part2, ..."""
    parts = sorted(parts, key=lambda p: -p.n_trajectories)  # (stable: a latent chain's links stay in order)
    new = {p.name: f"part{i + 1}" for i, p in enumerate(parts)}  # (the body a latent link names)
    return [replace(p, name=f"part{i + 1}", track=replace(p.track, name=f"part{i + 1}"),
                    latent_of=None if p.latent_of is None else new.get(p.latent_of, p.latent_of))
            for i, p in enumerate(parts)]


@dataclass
class _Rules:
    """What the late part rules of :func:`analyse` share: the trajectories, the cluster labels
    (edited in place by the splits), the static background's motion, the settings, the random
    generator and the list of rejected clusters each rule appends to."""

    traj: Trajectories
    labels: np.ndarray
    base: ClusterMotion
    cfg: VisionConfig
    rng: np.random.Generator
    timestamps: np.ndarray | None
    rejected: list[Rejected]
    up: np.ndarray | None = None
    chain_bodies: set[int] = field(default_factory=set)  # clusters kept as the body of a latent chain

    def reject(self, p: Part, reason: str, n_trajectories: int | None = None, other: Part | None = None,
               **detail: float) -> None:
        """Reject ``p``; ``other``: the part ``{other}`` in ``reason`` names (see :class:`Rejected`)."""
        n = p.n_trajectories if n_trajectories is None else n_trajectories
        self.rejected.append(Rejected(p.cluster, reason, n, p.frames_seen, detail,
                                      other=None if other is None else other.cluster, source=p.source,
                                      track=p.track))


def _join_fragments(parts: list[Part], r: _Rules) -> list[Part]:
    """Fragments of one part seen at different times become one part (before the hand rules,
    which compare a candidate with the parts it moves beside)."""
    return merge_fragments(parts)[0] if len(parts) > 1 else parts


def _free_bodies(parts: list[Part], r: _Rules) -> list[Part]:
    """A part must be articulated: some 1-DOF joint (to the static scene or to another part)
    explains its motion to about its own pose noise; a free 6-DOF body (an arm segment) is not.
    A part mixed with the hand that held it is split more strictly and the piece a 1-DOF joint
    explains is kept."""
    keep = []
    for p in parts:
        ratio = joint_ratio(p, parts, noise_floor=r.cfg.joint_noise_floor)
        if ratio <= r.cfg.max_joint_ratio:
            keep.append(p)
            continue
        sub = split_free_body(r.traj, r.labels, p, r.base, [q for q in parts if q.name != p.name], r.cfg, r.rng,
                              r.timestamps) if r.cfg.split_free_bodies else None
        if sub is not None:
            piece, r2 = sub
            r.reject(p, f"free body (a hand mixed in): its jointed piece kept as {OTHER}",
                     p.n_trajectories - piece.n_trajectories, other=piece, joint_residual_ratio=ratio, piece_ratio=r2, piece_trajectories=float(piece.n_trajectories))
            keep.append(piece)
        elif r.cfg.latent_chains and _chain_of(p, r) is not None:
            r.chain_bodies.add(p.cluster)  # its links are added once the hand rules have judged it
            keep.append(p)
        else:
            r.reject(p, "no 1-DOF joint explains its motion (free body: hand/arm)", joint_residual_ratio=ratio)
    return keep


def _chain_of(p: Part, r: "_Rules"):
    from kinograph.kinematics.chain import ChainConfig, latent_chain

    cfg = ChainConfig(max_joint_ratio=r.cfg.max_joint_ratio, noise_floor=r.cfg.joint_noise_floor,
                      max_error=r.cfg.depth_joint_error if p.source == "depth" else None)
    return latent_chain(p.track, r.up, cfg)


def _track_extent(tr: PoseTrack) -> tuple[float, float]:
    """95th percentile of a track's displacement (m) and rotation (rad) from its first valid pose
    (0, 0 when it has none) — :func:`_extent` for a PoseTrack."""
    v = tr.valid
    if not v.any():
        return 0.0, 0.0
    d = np.linalg.norm(tr.positions[v] - tr.positions[v][0], axis=1)
    a = se3.quat_angle(tr.orientations[v], tr.orientations[v][:1])
    return float(np.percentile(d, 95)), float(np.percentile(a, 95))


def latent_links(p: Part, chain) -> list[Part]:
    """The links of ``chain`` between the static scene and ``p`` (its tracked body) as parts:
    their pose tracks, no features (cluster ``-1000 - k``), ``latent_of`` = p's name."""
    out = []
    for k, tr in enumerate(chain.links[:-1]):
        out.append(Part(f"{p.name}~{k + 1}", -1000 - 10 * max(p.cluster, 0) - k, replace(tr, name=f"{p.name}~{k + 1}"),
                        0, int(tr.valid.sum()), p.rms, *_track_extent(tr), latent_of=p.name, source="latent"))
    return out


def _latent_chains(parts: list[Part], r: _Rules) -> list[Part]:
    """The bodies of latent chains that survived the hand rules get their chain's links (the
    chain found again on the body's final track)."""
    out = []
    for p in parts:
        if p.cluster in r.chain_bodies and not p.chain_phases and (chain := _chain_of(p, r)) is not None:
            phases = sorted((a, b, ph.type) for ph, runs in zip(chain.phases, chain.runs) for a, b in runs)
            out.append(replace(p, chain_phases=tuple(phases)))
            out.extend(latent_links(p, chain))
        else:
            out.append(p)
    return out


def _attached_hands(parts: list[Part], r: _Rules) -> list[Part]:
    """Hand/arm, first rule: a part that is rigidly attached to another part for only part of the
    time they are both seen (it grasps, moves with it, lets go), and is seen in fewer frames than
    that part."""
    cfg = r.cfg
    pm = {p.name: _track_motion(p) for p in parts}
    drop: set[str] = set()
    for p in parts:
        for p2 in parts:
            if p2.name == p.name or p2.name in drop:
                continue
            frac, n = attached_fraction(pm[p.name], pm[p2.name], cfg.min_motion)
            if (n >= cfg.min_track_frames and cfg.min_attached_ratio <= frac < 0.98 and p.frames_seen < p2.frames_seen
                    and not _jointed_to(p, p2, cfg)):
                drop.add(p.name)
                r.reject(p, f"attached to {OTHER} for {frac:.0%} of the time (hand)", other=p2, attached_fraction=frac)
                break
    return [p for p in parts if p.name not in drop]


def _holding_hands(parts: list[Part], r: _Rules) -> list[Part]:
    """Hand/arm, second rule: a part that stays within ``hand_radius`` of a (larger) part during
    all of that part's motion without being rigid with it — it holds and moves it."""
    pm = {p.name: _track_motion(p) for p in parts}
    drop: set[str] = set()
    for p in parts:
        for p2 in parts:
            if p2.name == p.name or p2.name in drop or p.n_trajectories > p2.n_trajectories:
                continue
            hold = holds(p, p2, pm[p.name], pm[p2.name], r.cfg)
            if hold is not None:
                drop.add(p.name)
                r.reject(p, f"follows {OTHER} loosely while it moves (hand)", other=p2, follow_spread_m=hold[0],
                         follow_rotation_rad=hold[1])
                break
    return [p for p in parts if p.name not in drop]


def _entering_arms(parts: list[Part], r: _Rules) -> list[Part]:
    """Hand/arm, third rule: an arm enters the view moving and leaves it moving; an object part is
    at rest before it is grasped or after it is let go. A part seen in the first or the last
    frames is not judged (a video cut to the motion starts and ends moving)."""
    T = r.traj.n_frames
    keep = []
    for p in parts:
        v = np.flatnonzero(p.track.valid)
        if v[0] >= 3 and v[-1] <= T - 4:
            a, b = end_speeds(p.track)
            if min(a, b) > r.cfg.entry_exit_speed:
                r.reject(p, "moving when first and last seen (hand/arm)", entry_speed=a, exit_speed=b)
                continue
        keep.append(p)
    return keep


def _sub_bodies(parts: list[Part], r: _Rules) -> list[Part]:
    """A sub-body that articulated once inside a part (a backrest reclined on its seat) becomes a
    part of its own (:func:`split_articulated`)."""
    out: list[Part] = []
    for p in parts:
        sp = split_articulated(r.traj, r.labels, p, r.base, int(r.labels.max()) + 1, r.cfg, r.rng, r.timestamps)
        out.extend(sp if sp is not None else [p])
    return out


def _static_parts(parts: list[Part], r: _Rules) -> list[Part]:
    """A part must move relative to the static scene by more than its noise and by model
    selection, not only by the thresholds of :func:`candidate_part`: scattered far background
    points whose pose wanders as members come and go, a bicycle wheel's few hub features."""
    cfg = r.cfg
    keep = []
    for p in parts:
        info = {"motion_m": p.motion, "rotation_rad": p.rotation}
        if cfg.min_motion_snr > 0 and moves_within_noise(p, cfg.min_motion_snr):
            r.reject(p, "static: moves within its pose noise", **info, jitter_m=pose_jitter(p.track),
                     jitter_rad=rotation_jitter(p.track))
        elif cfg.min_member_snr > 0 and (ms := member_motion_snr(r.traj, np.flatnonzero(r.labels == p.cluster), r.base)) < cfg.min_member_snr:
            r.reject(p, "static: its features move within their noise", **info, member_snr=ms)
        elif cfg.reject_rigid and rigid_to_scene(p):
            r.reject(p, "static: rigid is its best model relative to the static scene", **info)
        else:
            keep.append(p)
    return keep


def depth_readable(traj: Trajectories, members: np.ndarray) -> float:
    """The median over ``members`` (trajectory ids) of the fraction of the frames between a
    trajectory's first and last 3-D observation in which it has one. KLT follows a feature in the
    image without a gap, so a missing frame is one where the lift refused its depth (a depth edge
    under its window, or no reading): near 1 for a surface point, low for a corner where a thin
    part's outline crosses the background behind it."""
    members = np.asarray(members)
    if len(members) == 0:
        return float("nan")
    rows = np.isin(traj.track, members)
    tr, fr = traj.track[rows], traj.frame[rows]
    first = np.full(traj.n_tracks, np.iinfo(np.int64).max)
    last = np.full(traj.n_tracks, -1)
    np.minimum.at(first, tr, fr)
    np.maximum.at(last, tr, fr)
    n = np.bincount(tr, minlength=traj.n_tracks)
    span = last[members] - first[members] + 1
    return float(np.median(n[members] / np.maximum(span, 1)))


def _boundary_parts(parts: list[Part], r: _Rules) -> list[Part]:
    """A part whose features mostly lose their depth while KLT still follows them sits on
    occlusion boundaries, not on a surface: corners of the wall where a bicycle's thin frame passes
    in front of it (seed 0's bicycle_04: 0.40, against 0.94–1.00 for every part of the preset's
    seed 0 that is not a bicycle's), or the outline of a thin part itself — which the depth
    tracker sees as a surface of its own, so the rule runs only with ``depth_bodies`` on."""
    keep = []
    for p in parts:
        if p.source == "features" and p.cluster >= 0:
            d = depth_readable(r.traj, np.flatnonzero(r.labels == p.cluster))
            if d < r.cfg.min_depth_readable:
                r.reject(p, "occlusion boundary: its features' depth is unreadable in most frames they are tracked",
                         motion_m=p.motion, rotation_rad=p.rotation, depth_readable=d)
                continue
        keep.append(p)
    return keep


def _unobservable_rotations(parts: list[Part], r: _Rules) -> list[Part]:
    """A part seen as a line of features parallel to its rotation axis cannot show that rotation
    (the pose fit holds it near the previous frame's): its positions carry the motion."""
    return [_position_only(p) if rotation_unobservable(p, r.cfg) else p for p in parts]


def _prefetch(it, depth: int = 2):
    """Iterate ``it`` in a background thread, at most ``depth`` items ahead (PNG decoding releases
    the GIL, so reading frame k+1 overlaps tracking frame k; memory stays bounded). Exceptions
    are re-raised in the consumer. Closing the generator (an exception or Ctrl-C in the consumer)
    stops the reader and waits for it: a reader left inside OpenCV's decoder when the interpreter
    exits aborts the process ("terminate called without an active exception", exit 134 instead
    of 130)."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def work():
        try:
            for x in it:
                while not stop.is_set():
                    try:
                        q.put((True, x), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((True, done))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            q.put((False, e))

    th = threading.Thread(target=work, daemon=True)
    th.start()
    try:
        while True:
            ok, x = q.get()
            if not ok:
                raise x
            if x is done:
                return
            yield x
    finally:
        stop.set()
        while th.is_alive():  # unblock a reader waiting to put, then let it finish its frame
            try:
                q.get_nowait()
            except queue.Empty:
                pass
            th.join(timeout=0.05)


def track_frames(frames: Iterable, camera, config: VisionConfig = VisionConfig(),
                 progress: Callable[[int, int], None] | None = None, n_frames: int = 0,
                 prefetch: int = 2) -> tuple[Trajectories, dict[str, float], dict[str, Any]]:
    """Run the feature tracker over streamed frames (objects with rgb, depth, tag_mask).

    Frames are read ``prefetch`` ahead in a background thread (0 = in the caller's thread);
    ``read`` in the timings is then the time spent *waiting* for a frame.

    Frames without a tag mask get one from AprilTag detection every ``redetect_every`` frames.
    Returns (trajectories, timings {read, track, tags}, tracker stats)."""
    tracker = FeatureTracker(camera, config)
    it = _prefetch(iter(frames), depth=prefetch) if prefetch > 0 else iter(frames)
    try:
        return _track_all(it, tracker, config, progress, n_frames)
    finally:
        if hasattr(it, "close"):  # stop the reader now, not when the generator is collected
            it.close()


def _track_all(it, tracker: "FeatureTracker", config: VisionConfig, progress, n_frames: int):
    t_read = t_track = t_tags = 0.0
    mask = None
    detector = None
    k = 0
    while True:
        a = time.perf_counter()
        try:
            f = next(it)
        except StopIteration:
            break
        b = time.perf_counter()
        t_read += b - a
        m = f.tag_mask
        if m is None:
            if k % max(config.redetect_every, 1) == 0:
                from kinograph.vision.tags import detect_tags, make_detector, tag_mask

                detector = detector or make_detector()
                mask = tag_mask(f.depth.shape, detect_tags(f.rgb, detector), margin=config.tag_margin + 4)
            m = mask
        c = time.perf_counter()
        t_tags += c - b
        tracker.step(f.rgb, f.depth, m)
        t_track += time.perf_counter() - c
        k += 1
        if progress is not None:
            progress(k, n_frames)
    return tracker.result(), {"read": t_read, "tags": t_tags, "track": t_track}, dict(tracker.stats)


# ----------------------------------------------------------------------------------------------
# depth bodies: moving surfaces without texture (kinograph.vision.depth) among the feature parts


def _clean_track(tr: PoseTrack, name: str) -> PoseTrack:
    """A track with finite poses everywhere (0 / the identity where unseen), as parts have."""
    v = tr.valid.copy()
    p = np.where(v[:, None], np.nan_to_num(tr.positions), 0.0)
    q = np.where(v[:, None], np.nan_to_num(tr.orientations), np.array([0.0, 0.0, 0.0, 1.0]))
    return PoseTrack(p, q, tr.timestamps, v, name, tr.frame)


def depth_part(body, k: int) -> Part:
    """A :class:`kinograph.vision.depth.DepthBody` as a part (source ``depth``, cluster -2000-k,
    no feature trajectories)."""
    tr = _clean_track(body.track, f"depth{k + 1}")
    v = tr.valid
    rms = float(np.nanmedian(body.rms[v])) if v.any() else float("nan")
    return Part(f"depth{k + 1}", -2000 - k, tr, 0, int(v.sum()), rms, *_track_extent(tr),
                np.asarray(body.points, float), source="depth")


def _points_at(p: Part, t: int) -> np.ndarray:
    """A part's points (at its first seen frame) moved to frame t (both seen)."""
    tr = p.track
    f = int(np.flatnonzero(tr.valid)[0])
    if tr.orientations is None:  # a position-only part: its translation
        return p.points - tr.positions[f] + tr.positions[t]
    R = se3.quat_to_matrix(se3.quat_multiply(tr.orientations[t], se3.quat_conjugate(tr.orientations[f])))
    return (p.points - tr.positions[f]) @ R.T + tr.positions[t]


def surface_overlap(a: Part, b: Part, tol: float = 0.03) -> float:
    """Fraction of ``a``'s points within ``tol`` m of ``b``'s at the first frame both are seen
    (0 when they never are): are they one surface?"""
    from scipy.spatial import cKDTree

    common = np.flatnonzero(a.track.valid & b.track.valid)
    if len(common) == 0 or len(a.points) == 0 or len(b.points) == 0:
        return 0.0
    t = int(common[0])
    d, _ = cKDTree(_points_at(b, t)).query(_points_at(a, t), distance_upper_bound=tol)
    return float(np.mean(np.isfinite(d)))


def moving_mask(track: PoseTrack) -> np.ndarray:
    """(n,) the frames in which a track moves (kinematics.chain's motion phases)."""
    from kinograph.kinematics.chain import motion_phases

    m = np.zeros(len(track), bool)
    for a, b in motion_phases(track):
        m[a:b] = True
    return m


def moving_coverage(part: PoseTrack, body: PoseTrack) -> float:
    """The fraction of ``body``'s moving frames (:func:`moving_mask`) in which ``part`` is seen
    (1 when the body never moves)."""
    mv = moving_mask(body)
    return float(np.mean(part.valid[mv])) if mv.any() else 1.0


def moves_alike(a: PoseTrack, b: PoseTrack, tol: float = 0.03, tol_rot: float = 0.14, min_common: int = 10) -> bool:
    """Whether two tracks are one rigid body over the frames both are seen (≥ ``min_common``):
    the pose of ``a`` in ``b``'s frame stays within ``tol`` m and ``tol_rot`` rad of its median
    in 90 % of them."""
    rel = a.relative_to(b)
    v = rel.valid
    if v.sum() < min_common:
        return False
    p = rel.positions[v]
    dp = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    if rel.orientations is None:  # a position-only track: its positions are all there is to compare
        return float(np.percentile(dp, 90)) <= tol
    q = rel.orientations[v]
    ang = se3.quat_angle(q, se3.mean_quat(q)[None])
    return float(np.percentile(dp, 90)) <= tol and float(np.percentile(ang, 90)) <= tol_rot


def world_joint_error(p: Part) -> float:
    """Position error (m) of the best prismatic or revolute joint to the static scene (inf when
    none can be fitted)."""
    from kinograph.kinematics.models import FitConfig, fit_all

    try:
        return float(fit_all(p.track, FitConfig(), types=("prismatic", "revolute")).best.pos_error)
    except (KinographError, ValueError, np.linalg.LinAlgError):
        return float("inf")


def add_depth_parts(parts: list[Part], bodies: list, r: "_Rules", n_active: int) -> list[Part]:
    """The feature parts with the depth bodies that add to them (docs/vision.md, "Depth bodies").

    A depth body must be seen long enough, move beyond its noise and not be rigid to the scene
    (the tests of feature clusters), and a 1-DOF joint to the static scene must explain it within
    ``depth_joint_error`` (a fixed bound: the frame-to-frame jitter of an ICP track says little
    about its drift; an arm that holds the object misses its best joint by 7-27 mm, the objects'
    parts by 1-5) or a latent chain must. On the surface of a feature part (half of that part's
    features within 3 cm of it) or moving as it does, it is that part: it is dropped when the
    part is seen in ≥ 80 % of the body's moving frames (features are the finer tracker), else it
    replaces the part (and any latent links of it): it saw more of the motion. It must not hold
    another part as a hand does (:func:`holds`, judged against the parts seen at least as long
    as it). A feature part that moves as a latent link does is that link."""
    cfg = r.cfg
    cands: list[Part] = []
    for k, body in enumerate(bodies):
        b = depth_part(body, k)
        info = {"motion_m": b.motion, "rotation_rad": b.rotation, "rms_m": b.rms}
        if b.frames_seen < max(cfg.min_track_frames, cfg.min_seen_fraction * n_active):
            r.reject(b, "depth body: short-lived", **info)
        elif b.motion < cfg.min_motion and b.rotation < cfg.min_rotation:
            r.reject(b, "depth body: static", **info)
        elif cfg.min_motion_snr > 0 and moves_within_noise(b, cfg.min_motion_snr):
            r.reject(b, "depth body: static: moves within its pose noise", **info)
        elif cfg.reject_rigid and rigid_to_scene(b):
            r.reject(b, "depth body: static: rigid is its best model relative to the static scene", **info)
        elif (err := world_joint_error(b)) <= cfg.depth_joint_error:
            cands.append(b)
        elif cfg.latent_chains and _chain_of(b, r) is not None:
            r.chain_bodies.add(b.cluster)
            cands.append(b)
        else:
            r.reject(b, "depth body: no 1-DOF joint to the static scene explains its motion (hand/arm, or a piece "
                        "tracked poorly)", joint_error_m=err, **info)
    out = list(parts)
    for b in list(cands):
        for q in [q for q in out if q.source == "features"]:
            if surface_overlap(q, b) < 0.5 and not moves_alike(b.track, q.track):
                continue
            cover = moving_coverage(q.track, b.track)
            if cover >= 0.8:
                r.reject(b, f"depth body: the surface of {OTHER}, which features track through its motion",
                         other=q, coverage=cover)
                cands.remove(b)
                break
            r.reject(q, f"the surface of {OTHER}, tracked in depth, which sees more of its motion ({cover:.0%} of "
                        f"it seen here)", other=b, coverage=cover)
            out = [p for p in out if p.name != q.name and p.latent_of != q.name]
    drop: set[str] = set()
    for b in cands:
        for q in out + cands:
            # (a hand is seen only while it manipulates: not longer than what it holds)
            if q.name == b.name or q.name in drop or b.frames_seen > q.frames_seen:
                continue
            hold = holds(b, q, _track_motion(b), _track_motion(q), cfg)
            if hold is not None:
                drop.add(b.name)
                r.reject(b, f"depth body: follows {OTHER} loosely while it moves (hand)", other=q, follow_spread_m=hold[0],
                         follow_rotation_rad=hold[1])
                break
    kept = [b for b in cands if b.name not in drop]
    out = _latent_chains(out + kept, r) if cfg.latent_chains else out + kept
    # a feature part that moves as a latent link does is that link: the link is dropped when the
    # part is seen in ≥ 80 % of its moving frames, else the part (seen in part of the video)
    drop = set()
    for L in [p for p in out if p.source == "latent"]:
        for q in [q for q in out if q.source == "features" and q.name not in drop]:
            if moves_alike(q.track, L.track):
                cover = moving_coverage(q.track, L.track)
                if cover >= 0.8:
                    drop.add(L.name)
                else:
                    drop.add(q.name)
                    r.reject(q, f"moves as {OTHER}, a latent link of a chain that sees more of its motion ({cover:.0%} "
                                f"of it seen here)", other=L, coverage=cover)
                break
    return [p for p in out if p.name not in drop]


STAGES = ("tracking", "clustering", "poses", "part rules", "depth bodies")  # perceive's, in order


def perceive(demo, config: VisionConfig = VisionConfig(), progress: Callable[[int, int], None] | None = None,
             stop: int | None = None, stage: Callable[[str], None] | None = None) -> Perception:
    """Run the vision pipeline on a :class:`kinograph.io.demo.Demo` (frames streamed from disk).

    ``stop``: only the first ``stop`` frames. ``progress(done, total)`` is called per tracked
    frame; ``stage(name)`` as each of :data:`STAGES` starts (``depth bodies`` only when they are
    tracked).
    """
    stage = stage or (lambda name: None)
    T = demo.n_frames if stop is None else min(stop, demo.n_frames)
    kept_depth: list[np.ndarray] = []  # the depth images at the depth tracker's stride, kept while streaming
    from kinograph.vision.depth import resolved_step, subsample

    step = resolved_step(config.depth, int(demo.camera.width))

    def keeping(frames):
        for f in frames:
            if config.depth_bodies:
                kept_depth.append(subsample(f.depth, step).copy())
            yield f

    stage("tracking")
    traj, timings, stats = track_frames(keeping(demo.frames(stop=T)), demo.camera, config, progress, T)
    fps = float(getattr(demo.camera, "fps", 30.0) or 30.0)
    ts = np.arange(traj.n_frames) / fps
    up = None  # the vertical, from the first depth image: orders latent chains (and the joint fits later)
    if T > 0:
        z = next(iter(demo.frames(stop=1))).depth
        read = z > 0
        stats["depth_in_range"] = float(np.mean(read & (z >= config.min_depth) & (z <= config.max_depth)))
        stats["depth_median_m"] = float(np.median(z[read])) if read.any() else 0.0
        if config.estimate_up:
            from kinograph.vision.gravity import estimate_up

            t = time.perf_counter()
            up = estimate_up(z, demo.camera)
            timings["up"] = time.perf_counter() - t
    parts, base, bg, rejected, clus, t2 = analyse(traj, config, ts, up=up, name_rejected=False, stage=stage)
    timings.update(t2)
    if config.depth_bodies and kept_depth and base is not None:
        from kinograph.vision.depth import depth_bodies

        stage("depth bodies")
        t = time.perf_counter()
        bodies = depth_bodies(demo, config=config.depth, depth=np.stack(kept_depth))
        timings["depth"] = time.perf_counter() - t
        t = time.perf_counter()
        ctx = _Rules(traj, clus.labels, base, config, np.random.default_rng(config.seed), ts, rejected, up)
        parts = _renamed(add_depth_parts(parts, bodies, ctx, active_frames(traj)))
        stats["depth_bodies"] = len(bodies)
        timings["depth_select"] = time.perf_counter() - t
        del kept_depth[:]
    n = traj.n_frames
    if base is None:
        background = PoseTrack(np.zeros((n, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), ts, np.zeros(n, bool), "background", "camera0")
    else:
        background = _motion_track(base, "background", ts)
    stats.update({"n_trajectories": traj.n_tracks, "n_clusters": clus.n_clusters, "trajectory_bytes": traj.nbytes,
                  "background_trajectories": int(base.n_tracks) if base is not None else 0})
    return Perception(parts, background, bg, named_rejections(parts, rejected), traj, clus, n, timings, stats, up)


def no_parts_error(path, p: Perception, config: VisionConfig = VisionConfig()) -> Exception:
    """The error for a demonstration in which vision found no part: an InputError when the input
    is at fault (too few frames, depth outside the working range), else NoPartsError (valid input
    in which nothing moves rigidly: exit 3 rather than 2 at the command line)."""
    from kinograph.errors import InputError, NoPartsError

    why = why_no_parts(p, config)
    if _input_at_fault(p, config):  # the file at fault first, not "no moving part found"
        if why.startswith("depth"):  # ("depth/000000.png: ...", "depth: 19 of 20 frames ...")
            return InputError(f"{Path(path) / why}")
        return InputError(f"{path}: {why}")
    dropped = p.stats.get("depth_dropouts") or []
    if dropped:
        why += f"; {len(dropped)} frame{'s' if len(dropped) > 1 else ''} without depth readings ({frame_names(dropped)})"
    med = p.stats.get("depth_median_m", 0.0)
    if med and not NEAR_DEPTH <= med <= FAR_DEPTH:  # a depth_scale off by 10 leaves the depth in range
        why += (f"; the median depth reading of the first image is {med:.2g} m — if the scene is not that "
                f"{'near' if med < NEAR_DEPTH else 'far'}, check depth_scale in camera.json")
    return NoPartsError(f"{path}: no moving part found: {why}")


NEAR_DEPTH, FAR_DEPTH = 0.4, 5.0  # metres: a scene nearer or farther in the median is worth a word


def frame_names(frames: list[int], k: int = 3) -> str:
    """``depth/000005.png, depth/000017.png, ...``: the first ``k`` of ``frames``."""
    return ", ".join(f"depth/{f:06d}.png" for f in frames[:k]) + (", ..." if len(frames) > k else "")


def _input_at_fault(p: Perception, config: VisionConfig) -> bool:
    """Too few frames, depth outside the working range in the first image (wrong depth_scale?),
    or most frames without depth readings."""
    frac = p.stats.get("depth_in_range")
    return (p.n_frames < config.min_track_frames or (frac is not None and frac < 0.05)
            or _mostly_dropped(p))


def _mostly_dropped(p: Perception) -> bool:
    """Over half the frames without depth readings: the input, not the scene."""
    return len(p.stats.get("depth_dropouts") or []) > 0.5 * p.n_frames


def why_no_parts(p: Perception, config: VisionConfig = VisionConfig()) -> str:
    """One line saying why ``p`` has no part: too few frames, depth outside the working range
    (wrong depth_scale?), most frames without depth, no trackable texture, or what the clusters
    were rejected for."""
    if p.n_frames < config.min_track_frames:
        return (f"only {p.n_frames} frame{'s' if p.n_frames != 1 else ''}; a part must be seen in at least "
                f"{config.min_track_frames}")
    frac = p.stats.get("depth_in_range")
    if frac is not None and frac < 0.05:  # the first depth image
        med = p.stats.get("depth_median_m", 0.0)
        if not med:
            return "depth/000000.png: no depth readings (every pixel is 0 or 65535, both meaning no reading)"
        return (f"depth/000000.png: {100 * frac:.1f} % of the pixels have depth in {config.min_depth:g}–"
                f"{config.max_depth:g} m (median reading {med:.3g} m): check depth_scale in camera.json")
    if _mostly_dropped(p):
        dropped = p.stats["depth_dropouts"]
        return (f"depth: {len(dropped)} of {p.n_frames} frames have no depth readings ({frame_names(dropped)}): "
                f"a part cannot be tracked in 3-D")
    if p.trajectories.n_tracks == 0:
        return "no feature could be tracked in 3-D (images without texture?)"
    if not p.rejected:
        return "every tracked feature stays with the static scene (the object never moves?)"
    counts: dict[str, int] = {}
    for r in p.rejected:
        key = r.reason.split(" (")[0].split(";")[0]
        counts[key] = counts.get(key, 0) + 1
    return ("features moved, but no cluster of them passed as a rigidly moving part (rejected: " + ", ".join(
        f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
        + "; docs/vision.md lists the rules — texture-poor or mostly occluded parts are the usual cause)")


def track_to_dict(tr: PoseTrack) -> dict[str, Any]:
    """JSON-ready pose track: positions (m) and orientations (x, y, z, w), null where invalid."""
    pos = [None if not v else [round(float(x), 6) for x in p] for p, v in zip(tr.positions, tr.valid)]
    ori = None
    if tr.orientations is not None:
        ori = [None if not v else [round(float(x), 7) for x in q] for q, v in zip(tr.orientations, tr.valid)]
    return {"name": tr.name, "frame": tr.frame, "positions": pos, "orientations": ori,
            "valid": [bool(v) for v in tr.valid]}


def _finite(x: Any) -> Any:
    """Non-finite floats become None (JSON has no NaN), recursively."""
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def camera_motion(p: Perception, ahead: float = 2.0) -> tuple[float, float]:
    """How far the camera moved, from the static scene's motion: its peak rotation (rad) and the
    peak shift (m) of a static point ``ahead`` metres in front of the first camera."""
    from kinograph.kinematics import se3
    from kinograph.vision.clustering import camera_peaks

    bg = p.background
    v = np.flatnonzero(bg.valid)
    if len(v) < 2 or bg.orientations is None:
        return 0.0, 0.0
    # the track holds the reference point c: poses x -> R x + (position - R c), c where the first holds it
    R = se3.quat_to_matrix(np.asarray(bg.orientations, float)[v])
    pos = np.asarray(bg.positions, float)[v]
    return camera_peaks(R, pos - R @ pos[0], ahead)


def camera_moved(p: Perception, config: VisionConfig = VisionConfig()) -> bool:
    """Whether the static scene's motion is a moving camera rather than pose noise (the
    thresholds of :func:`kinograph.vision.clustering.camera_moves`)."""
    rot, shift = camera_motion(p)
    return rot >= config.camera_rotation or shift >= config.camera_translation


def perception_to_dict(p: Perception, with_tracks: bool = True) -> dict[str, Any]:
    """The ``kinograph perceive --json`` document (see docs/vision.md); strictly valid JSON."""
    cam = camera_motion(p)
    d: dict[str, Any] = {
        "frame": "camera0",
        "n_frames": p.n_frames,
        "n_parts": p.n_parts,
        "parts": [],
        "background": {"cluster": p.background_cluster,
                       "n_trajectories": int(p.stats.get("background_trajectories", 0)),
                       "frames_seen": p.background.n_valid},
        "rejected": [{"name": r.name, "source": r.source, "cluster": r.cluster, "reason": r.reason,
                      "n_trajectories": r.n_trajectories,
                      "frames_seen": r.frames_seen, **{k: float(v) for k, v in r.detail.items()}} for r in p.rejected],
        "n_trajectories": int(p.trajectories.n_tracks),
        "up": None if p.up is None else [float(x) for x in p.up],
        "depth_dropouts": [int(f) for f in p.stats.get("depth_dropouts", [])],  # frames without depth
        "sliding_parts": [name for name, *_ in sliding_parts(p)],  # features slid along image edges?
        "camera_motion": {"rotation_deg": float(np.degrees(cam[0])), "shift_m_at_2m": cam[1], "moved": camera_moved(p)},
        "timings_s": {k: round(float(v), 4) for k, v in p.timings.items()},
    }
    for part in p.parts:
        e: dict[str, Any] = {"id": part.name, "cluster": part.cluster, "n_trajectories": part.n_trajectories,
                             "frames_seen": part.frames_seen, "rms_m": part.rms, "motion_m": part.motion,
                             "rotation_deg": float(np.degrees(part.rotation)), "source": part.source, "latent_of": part.latent_of,
                             "chain_phases": [{"start": a, "stop": b, "type": ty} for a, b, ty in part.chain_phases]}
        if with_tracks:
            e["track"] = track_to_dict(part.track)
        d["parts"].append(e)
    if with_tracks:
        d["background"]["track"] = track_to_dict(p.background)
    return _finite(d)
