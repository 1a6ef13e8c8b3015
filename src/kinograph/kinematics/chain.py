"""Latent serial chains: one tracked body moved by several joints, one after another.

A black monitor's screen is the only part a camera can track, yet a person turns the base
(revolute, about the vertical), then lifts the neck (prismatic), then tilts the screen
(revolute). Relative to the static scene the screen's motion is no 1-DOF joint — but each
*motion phase* (a run of frames between rests) is. :func:`latent_chain` finds such phases,
checks each is explained by one prismatic or revolute joint, and returns the poses of the
links in between (which nobody saw): the link after joint k moves with joints 1..k of the chain.

Why the link poses are simple: during phase i only joint i moves, so the body's world-frame
motion over it, W_i(t) = T(t) T(a_i)^-1 (a_i: the rest before it), is joint i's motion with the
joints nearer the world as they then stood. A joint's axis in the world depends only on joints
nearer the world, so the pose of the link after the joints J (a prefix of the chain, nearer the
world first) is the product, in time order, of the W_i of the phases of J, applied to the
body's pose before any phase.

The chain *order* is not observable from one pass of each joint (any order reproduces the same
poses; orders of commuting joints — a swivel and a lift along the same axis — are the same
URDF). It is chosen by a physical prior, from the support up: joints about or along the
scene's vertical first (a swivel, then a lift: a standing object's stand), then the others in
the order they moved. Without a vertical, time order.

Conventions: tracks are :class:`kinograph.types.PoseTrack` poses (R, p) mapping the body's
frame to camera0 (metres, quaternions x, y, z, w), as the vision pipeline writes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinograph.kinematics import se3
from kinograph.types import PoseTrack


@dataclass(frozen=True)
class ChainConfig:
    """lever: metres that turn a rotation into a displacement when timing motion (a point that
    far from the rotation moves by lever·angle); window: motion is timed over ±window frames;
    rest_speed / rest_noise: see :func:`motion_phases` (m per frame; a factor); min_phase:
    frames a motion phase lasts at least; min_travel: metres (lever-weighted) it moves at least;
    max_gap: rests shorter than this (frames) do not end a phase; max_joint_ratio: a phase is
    a joint when its best 1-DOF model misses it by at most this times the track's pose noise
    (at least noise_floor m) — the vision pipeline's free-body test, per phase — and, if set, by
    at most max_error m (for tracks whose jitter says little about their drift); same_axis_deg /
    same_line_m: two phases are the same joint moved twice when they share the type and the
    axis (and, revolute, the axis line); vertical_deg: an axis within this of the scene's
    vertical is about / along it; rest_frames: the rest pose before / after a phase is the mean
    of up to this many frames of the rest."""

    lever: float = 0.2
    window: int = 4
    rest_speed: float = 0.0006
    rest_noise: float = 4.0
    min_phase: int = 8
    min_travel: float = 0.015
    max_gap: int = 4
    max_joint_ratio: float = 6.0
    noise_floor: float = 0.0008
    max_error: float | None = None
    same_axis_deg: float = 20.0
    same_line_m: float = 0.05
    vertical_deg: float = 25.0
    rest_frames: int = 10


@dataclass(frozen=True)
class Phase:
    """Frames [start, stop) in which the body moved (rest before start and at stop)."""

    start: int
    stop: int
    type: str
    axis: np.ndarray
    origin: np.ndarray
    ratio: float  # the best model's position error / the track's pose noise


@dataclass(frozen=True)
class LatentChain:
    """phases: the joints in the order they moved (one per joint; a joint moved twice has the
    phases merged in ``runs``); order: indices into ``phases``, nearest the world first; links:
    the pose tracks of the links after each joint of ``order`` — the last is the body itself."""

    phases: tuple[Phase, ...]
    runs: tuple[tuple[tuple[int, int], ...], ...]
    order: tuple[int, ...]
    links: tuple[PoseTrack, ...]


def _window_motion(track: PoseTrack, lever: float, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame t, the lever-weighted displacement between the poses w frames before and
    after it (n,), divided by 2w (m per frame: a speed that pose noise hardly inflates), and the
    mask of frames where both are seen."""
    n = len(track)
    s = np.zeros(n)
    ok = np.zeros(n, bool)
    if n <= 2 * w:
        return s, ok
    t = np.arange(w, n - w)
    a, b = t - w, t + w
    good = track.valid[a] & track.valid[b]
    a, b, t = a[good], b[good], t[good]
    dp = np.linalg.norm(track.positions[b] - track.positions[a], axis=1)
    dr = np.zeros(len(a))
    if track.orientations is not None:
        dr = se3.quat_angle(track.orientations[a], track.orientations[b])
    s[t] = (dp + lever * dr) / (2 * w)
    ok[t] = True
    return s, ok


def motion_phases(track: PoseTrack, config: ChainConfig = ChainConfig()) -> list[tuple[int, int]]:
    """The runs of frames [start, stop) in which the track moves, separated by rests: where its
    speed over ±``window`` frames exceeds max(rest_speed, rest_noise × its 20th percentile) (a
    fifth of the frames at rest tells the noise; a track always moving has no rest to split at)."""
    w = config.window
    s, ok = _window_motion(track, config.lever, w)
    if ok.sum() < 2 * config.min_phase:
        return []
    thr = max(config.rest_speed, config.rest_noise * float(np.quantile(s[ok], 0.2)))
    moving = ok & (s > thr)
    runs: list[list[int]] = []
    for t in np.flatnonzero(moving):
        if runs and t - runs[-1][1] <= config.max_gap:
            runs[-1][1] = t
        else:
            runs.append([t, t])
    out = []
    for a, b in runs:
        # the window smears a motion over w frames each side: shrink back (at least one frame)
        a0, b0 = (a + w // 2, b - w // 2) if b - a > w else (a, b)
        travel = float(s[a:b + 1].sum())
        if b0 + 1 - a0 >= config.min_phase and travel >= config.min_travel:
            out.append((a0, b0 + 1))
    return out


def _noise(track: PoseTrack) -> float:
    from kinograph.vision.pipeline import pose_jitter  # the same estimate as the free-body test

    return float(pose_jitter(track))


def _fit_phase(track: PoseTrack, start: int, stop: int, lo: int, hi: int, config: ChainConfig,
               noise: float) -> Phase | None:
    """The 1-DOF joint that explains the body's motion in frames [start, stop), fitted over
    frames [lo, hi) (the motion and some rest at both ends), or None."""
    from kinograph.kinematics.models import FitConfig, fit_all

    n = len(track)
    lo, hi = max(lo, 0), min(hi, n)
    v = np.zeros(n, bool)
    v[lo:hi] = True
    v &= track.valid
    if v.sum() < config.min_phase:
        return None
    sub = PoseTrack(track.positions, track.orientations, track.timestamps, v, track.name, track.frame)
    try:
        sel = fit_all(sub, FitConfig(), types=("prismatic", "revolute"))
    except Exception:  # noqa: BLE001 - a degenerate phase explains nothing
        return None
    best = sel.best
    ratio = float(best.pos_error) / max(noise, config.noise_floor)
    if ratio > config.max_joint_ratio or (config.max_error is not None and best.pos_error > config.max_error):
        return None
    return Phase(start, stop, best.type, se3.normalize(np.asarray(best.axis, float)), np.asarray(best.origin, float), ratio)


def _same_joint(a: Phase, b: Phase, config: ChainConfig) -> bool:
    if a.type != b.type:
        return False
    if abs(float(a.axis @ b.axis)) < np.cos(np.radians(config.same_axis_deg)):
        return False
    if a.type == "revolute":
        d = b.origin - a.origin
        off = d - (d @ a.axis) * a.axis  # distance between the (nearly parallel) axis lines
        return float(np.linalg.norm(off)) <= config.same_line_m
    return True


def _rest_pose(track: PoseTrack, lo: int, hi: int):
    """The body's pose at rest over frames [lo, hi) (the mean of the valid ones), or None."""
    idx = np.flatnonzero(track.valid[lo:hi]) + lo
    if len(idx) == 0:
        return None
    p = track.positions[idx].mean(axis=0)
    q = se3.mean_quat(track.orientations[idx]) if track.orientations is not None else np.array([0.0, 0.0, 0.0, 1.0])
    return p, q


def chain_order(phases: list[Phase], up: np.ndarray | None, config: ChainConfig = ChainConfig()) -> list[int]:
    """Joints nearest the world first: about / along the vertical (revolute before prismatic),
    then the rest in the order they moved (see module docstring)."""
    if up is None:
        return list(range(len(phases)))
    u = se3.normalize(np.asarray(up, float))
    cos = np.cos(np.radians(config.vertical_deg))

    def key(i: int):
        ph = phases[i]
        vertical = abs(float(ph.axis @ u)) >= cos
        return (0 if vertical else 1, 0 if (vertical and ph.type == "revolute") else 1, i)

    return sorted(range(len(phases)), key=key)


def latent_chain(track: PoseTrack, up: np.ndarray | None = None, config: ChainConfig = ChainConfig()) -> LatentChain | None:
    """The serial chain of ≥ 2 distinct 1-DOF joints, moved one at a time, that explains the
    body's ``track`` — or None (a single joint, a phase no 1-DOF joint explains, joints moved
    together, or no rest between them). ``up``: the scene's vertical in the track's frame."""
    if track.orientations is None:
        return None
    spans = motion_phases(track, config)
    if len(spans) < 2:
        return None
    noise = _noise(track)
    if not np.isfinite(noise):
        return None
    fitted = []
    n = len(track)
    # each phase owns the frames from the middle of the rest before it to the middle of the rest after
    cuts = [0] + [(spans[i][1] + spans[i + 1][0]) // 2 for i in range(len(spans) - 1)] + [n]
    for i, (a, b) in enumerate(spans):
        # fitted over the motion and a few rest frames each side (the ends of its range)
        ph = _fit_phase(track, a, b, max(cuts[i], a - 3), min(cuts[i + 1], b + 3), config, noise)
        if ph is None:
            return None
        fitted.append(ph)
    # the same joint moved again (a door opened in two pushes) is one joint
    joints: list[Phase] = []
    runs: list[list[tuple[int, int]]] = []
    owner: list[int] = []
    for ph in fitted:
        for j, other in enumerate(joints):
            if _same_joint(other, ph, config):
                runs[j].append((ph.start, ph.stop))
                owner.append(j)
                break
        else:
            joints.append(ph)
            runs.append([(ph.start, ph.stop)])
            owner.append(len(joints) - 1)
    if len(joints) < 2:
        return None
    # world-frame motion of each phase, W_i(t) = T(t) T(rest before)^-1, over the frames it owns,
    # frozen after
    P, Q = track.positions, track.orientations
    first = int(np.flatnonzero(track.valid)[0])
    frames = np.arange(n)
    motions = []  # per phase: (n,3),(n,4) world-frame motion at every frame (identity before)
    for i, ph in enumerate(fitted):
        k = config.rest_frames
        rest0 = _rest_pose(track, max(cuts[i], ph.start - k), ph.start)
        rest1 = _rest_pose(track, ph.stop, min(cuts[i + 1], ph.stop + k))
        if rest0 is None or rest1 is None:
            return None
        ip, iq = se3.invert(*rest0)
        wp = np.zeros((n, 3))
        wq = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        during = frames[(frames >= cuts[i]) & (frames < cuts[i + 1]) & track.valid]
        if len(during):
            wp[during], wq[during] = se3.compose(P[during], Q[during], np.broadcast_to(ip, (len(during), 3)),
                                                 np.broadcast_to(iq, (len(during), 4)))
        after = frames >= cuts[i + 1]
        wp[after], wq[after] = se3.compose(rest1[0], rest1[1], ip, iq)
        motions.append((wp, wq))
    order = chain_order(joints, up, config)
    base_p = np.broadcast_to(P[first], (n, 3)).copy()
    base_q = np.broadcast_to(Q[first], (n, 4)).copy()
    links = []
    for k in range(1, len(order)):
        prefix = set(order[:k])
        lp, lq = base_p.copy(), base_q.copy()
        for i in range(len(fitted)):  # time order: later motions act on the result of earlier ones
            if owner[i] in prefix:
                lp, lq = se3.compose(motions[i][0], motions[i][1], lp, lq)
        links.append(PoseTrack(lp, se3.canonical_quat(lq), track.timestamps, track.valid.copy(), f"{track.name}~{k}",
                               track.frame))
    links.append(PoseTrack(P.copy(), se3.canonical_quat(Q.copy()), track.timestamps, track.valid.copy(), track.name,
                           track.frame))  # the body itself, as tracked
    return LatentChain(tuple(joints), tuple(tuple(r) for r in runs), tuple(order), tuple(links))
