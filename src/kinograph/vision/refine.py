"""Motion-based refinement of the rigid-motion clusters (after the pairwise clustering).

Pairwise distance constancy only links trajectories that were seen *together* while their body
moved; a texture-poor part whose features live a dozen frames each ends up as several small
clusters, some mixed with hand features, and most of its trajectories (those seen while it paused
or moved a few centimetres) fall into the static background. Once every cluster has a pose track,
each pose track is a motion *hypothesis* that can be tested against any trajectory on its own:

    residual r_c(i) = 80th percentile of |L_f − median L|, L_f = M_c(f)⁻¹ x_i(f)

over the frames f where trajectory i is seen and M_c is known (a point of the body keeps its body
coordinates). Then, for a few rounds:

1. **merge** clusters a, b whose motions explain each other's moving members (those the background
   does not explain) — the same body split in two, or one body seen in two stretches of time;
2. **reassign** every trajectory: to the background when the background explains it, else to the
   moving cluster that explains it best, else to no cluster;
3. re-estimate the pose tracks of the clusters that changed.

Only trajectories that moved can be claimed by a part, so the background keeps everything that
is ambiguous, and a hand that grasps a part keeps the features it has beyond the grasp.
"""

from __future__ import annotations

import numpy as np

from kinograph.vision.config import VisionConfig
from kinograph.vision.poses import ClusterMotion, depth_sigma, estimate_motion_trimmed, motion_residuals
from kinograph.vision.tracking import Trajectories


def _track_depth(traj: Trajectories) -> np.ndarray:
    """(n_tracks,) median depth of each trajectory (m)."""
    order = np.argsort(traj.track, kind="stable")
    z = traj.xyz[order, 2]
    starts = np.searchsorted(traj.track[order], np.arange(traj.n_tracks + 1))
    out = np.full(traj.n_tracks, np.nan)
    for k in np.flatnonzero(np.diff(starts) > 0):
        out[k] = np.median(z[starts[k]:starts[k + 1]])
    return out


def explain_tolerance(traj: Trajectories, tracks: np.ndarray, config: VisionConfig) -> np.ndarray:
    """(len(tracks),) residual (m) below which a motion explains each trajectory: the RANSAC
    threshold plus 3 σ of the feature noise at the trajectory's median depth."""
    return config.ransac_threshold + 3.0 * depth_sigma(_track_depth(traj)[tracks], config)


def refine_clusters(traj: Trajectories, labels: np.ndarray, motions: dict[int, ClusterMotion], background: int,
                    config: VisionConfig = VisionConfig(), rng: np.random.Generator | None = None,
                    rounds: int = 2) -> tuple[np.ndarray, dict[int, ClusterMotion], dict[str, int]]:
    """Merge and re-populate clusters by testing their motions on every trajectory.

    labels: (n_tracks,) cluster per trajectory (-1 none); motions: cluster -> ClusterMotion (the
    background's included); background: its cluster id. Returns new (labels, motions, stats);
    cluster ids are kept (a merged cluster disappears from ``motions``).
    """
    cfg = config
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    labels = labels.copy()
    motions = dict(motions)
    lengths = traj.lengths()
    cand = np.flatnonzero(lengths >= cfg.min_track_frames)
    stats = {"merged": 0, "claimed": 0, "released": 0}
    if not len(cand) or background not in motions:
        return labels, motions, stats
    tol = explain_tolerance(traj, cand, cfg)
    min_obs = max(5, cfg.min_track_frames // 2)
    for _ in range(rounds):
        moving = [c for c in motions if c != background]
        if not moving:
            break
        rb, nb = motion_residuals(traj, motions[background], cand, min_obs)
        # a trajectory the background explains (or cannot judge) is not evidence of motion
        still = ~(rb > tol) | (nb < 0.6 * lengths[cand])
        R = {c: motion_residuals(traj, motions[c], cand, min_obs) for c in moving}
        expl = {c: (R[c][0] < tol) for c in moving}
        # 1. merge: cluster a into b when b explains most of a's moving members that b can see
        changed: set[int] = set()
        order = sorted(moving, key=lambda c: int((labels == c).sum()))
        alive = set(moving)
        for a in order:
            mem_a = (labels[cand] == a) & ~still
            best, best_frac = None, 0.0
            for b in moving:
                if b == a or b not in alive:
                    continue
                seen = mem_a & np.isfinite(R[b][0])
                if seen.sum() < 3:
                    continue
                mem_b = (labels[cand] == b) & ~still
                seen_b = mem_b & np.isfinite(R[a][0])
                frac = float(np.mean(expl[b][seen]))
                # and the other way round, where a can judge b's members
                frac_b = float(np.mean(expl[a][seen_b])) if seen_b.sum() >= 3 else 1.0
                if frac >= 0.6 and frac_b >= 0.5 and frac > best_frac:
                    best, best_frac = b, frac
            if best is not None:
                labels[labels == a] = best
                alive.discard(a)
                changed.add(best)
                motions.pop(a, None)
                R.pop(a, None)
                expl.pop(a, None)
                stats["merged"] += 1
        moving = [c for c in motions if c != background]
        # 2. reassign: moving trajectories go to the moving cluster that explains them best
        old = labels[cand].copy()
        new = old.copy()
        if moving:
            Rm = np.stack([np.where(np.isfinite(R[c][0]), R[c][0], np.inf) for c in moving], axis=1)
            best = np.argmin(Rm, axis=1)
            bval = Rm[np.arange(len(cand)), best]
            claim = ~still & (bval < tol)
            new[claim] = np.asarray(moving)[best[claim]]
            # a member no motion explains any more (not even its own cluster's) is released
            own = np.array([R[c][0][i] if c in R else np.nan for i, c in enumerate(old)]) if len(old) else old
            lost = ~still & ~claim & (old >= 0) & (old != background) & ~(own < 2.0 * tol)
            new[lost] = -1
        # still trajectories that no moving cluster explains better stay / go to the background
        back = still & ((old == background) | (old < 0))
        new[back] = background
        stats["claimed"] += int(np.sum((new != old) & (new >= 0) & (new != background)))
        stats["released"] += int(np.sum((new != old) & (old >= 0) & (old != background)))
        changed |= {int(c) for c in np.unique(np.concatenate([old[new != old], new[new != old]])) if c >= 0}
        labels[cand] = new
        if not changed:
            break
        # 3. re-estimate what changed
        for c in sorted(changed):
            if c == background or c not in motions:
                continue
            member = labels == c
            if member.sum() < cfg.min_cluster_size:
                labels[member] = -1
                motions.pop(c)
                continue
            motions[c], kept = estimate_motion_trimmed(traj, member, cfg, rng)
            labels[member & ~kept] = -1
    return labels, motions, stats
