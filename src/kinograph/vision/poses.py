"""Per-cluster 6-DOF poses over time: Kabsch inside RANSAC frame by frame, then refinement.

A cluster's pose at frame t is the rigid motion (R_t, t_t) with x_t ≈ R_t x̄ + t_t for the
*canonical* position x̄ of each of its features, expressed in the camera frame of the first image
(the pose is the identity at the first frame the cluster is seen in). Features that appear later
get their canonical position from the pose of the frame they appear in; after a first sequential
pass the canonical positions are re-estimated as the mean over all inlier frames and the poses
refitted (one alternation of a small bundle adjustment).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinograph.kinematics import se3
from kinograph.vision.config import VisionConfig
from kinograph.vision.geometry import line_direction, ransac_kabsch
from kinograph.vision.tracking import Trajectories


@dataclass(frozen=True)
class ClusterMotion:
    """Rigid motion of one cluster, frame by frame (camera frame of each image -> first image).

    R: (n_frames, 3, 3); t: (n_frames, 3) metres; valid: (n_frames,) bool;
    n_inliers: (n_frames,) int; rms: (n_frames,) metres, RMS residual of the inliers (NaN if invalid);
    centroid: (3,) metres, the mean canonical feature position (the part's reference point);
    n_tracks: trajectories in the cluster; inlier_fraction: mean over valid frames;
    points: (k, 3) the canonical feature positions (camera frame, at the reference frame).
    """

    R: np.ndarray
    t: np.ndarray
    valid: np.ndarray
    n_inliers: np.ndarray
    rms: np.ndarray
    centroid: np.ndarray
    n_tracks: int
    inlier_fraction: float
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def centroid_track(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (n, 3) of the centroid and orientation quaternions (n, 4) (identity at the
        reference frame), NaN where invalid."""
        p = np.einsum("nij,j->ni", self.R, self.centroid) + self.t
        q = se3.matrix_to_quat(self.R)
        p[~self.valid] = np.nan
        q[~self.valid] = np.nan
        return p, q


_CHUNK = 65536


def apply_rows(R: np.ndarray, t: np.ndarray, frames: np.ndarray, X: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Per-row rigid transform with the pose of each row's frame: R[f]·x + t[f], or with
    ``inverse`` R[f]ᵀ·(x − t[f]). Chunked, so temporaries stay small however long the video."""
    out = np.empty((len(X), 3))
    for a in range(0, len(X), _CHUNK):
        f = frames[a : a + _CHUNK]
        x = np.asarray(X[a : a + _CHUNK], dtype=float)
        if inverse:
            out[a : a + _CHUNK] = np.einsum("nji,nj->ni", R[f], x - t[f])
        else:
            out[a : a + _CHUNK] = np.einsum("nij,nj->ni", R[f], x) + t[f]
    return out


def _batch_fit(frames: np.ndarray, P: np.ndarray, Q: np.ndarray, w: np.ndarray, T: int,
               prior: np.ndarray | None = None, prior_radius: float = 0.0):
    """Weighted Kabsch fit Q ≈ R P + t separately for every frame: rows (m,) with frame index
    ``frames``, correspondences P, Q (m, 3), weights w (m,); ``prior`` (T, 3, 3) rotations to
    regularise towards (see :func:`kinograph.kinematics.se3.kabsch`). Returns R (T, 3, 3),
    t (T, 3) and the weight sum per frame (frames without weight get the identity)."""
    n = np.bincount(frames, weights=w, minlength=T)
    sp = np.zeros((T, 3))
    sq = np.zeros((T, 3))
    np.add.at(sp, frames, P * w[:, None])
    np.add.at(sq, frames, Q * w[:, None])
    nz = np.maximum(n, 1e-12)[:, None]
    cp, cq = sp / nz, sq / nz
    H = np.zeros((T, 9))
    for a in range(0, len(P), _CHUNK):
        sl = slice(a, a + _CHUNK)
        np.add.at(H, frames[sl], (w[sl, None, None] * P[sl, :, None] * Q[sl, None, :]).reshape(-1, 9))
    H = H.reshape(T, 3, 3) - n[:, None, None] * cp[:, :, None] * cq[:, None, :]
    if prior is not None and prior_radius > 0:
        H = H + n[:, None, None] * prior_radius**2 * np.transpose(prior, (0, 2, 1))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bji,bkj->bik", Vt, U)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros((T, 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("bji,bjk,blk->bil", Vt, D, U)
    t = cq - np.einsum("bij,bj->bi", R, cp)
    empty = n < 3
    R[empty] = np.eye(3)
    t[empty] = 0.0
    return R, t, n


def depth_sigma(z: np.ndarray, config: VisionConfig) -> np.ndarray:
    """Expected noise (m) of a lifted feature at depth z (m): σ0 + σ2·z² (after the 5×5 median)."""
    return config.depth_sigma0 + config.depth_sigma2 * np.asarray(z, dtype=float) ** 2


def _line_across_gap(P: np.ndarray, f: int, g: int, cfg: VisionConfig) -> bool:
    """Whether frame ``f`` may not be registered from the known features ``P`` starting from the
    pose of frame ``g`` (``VisionConfig.max_pose_gap``): across a gap, features on a line (a
    door's hinge edge) do not show the rotation about it, the prior would carry the pose from
    before the gap over, and every feature found after it would inherit that error."""
    return 0 < cfg.max_pose_gap < abs(f - g) and line_direction(P)[1] < 0.5 * cfg.line_width


def estimate_motion(
    traj: Trajectories,
    member: np.ndarray,
    config: VisionConfig = VisionConfig(),
    rng: np.random.Generator | None = None,
    refine_iterations: int = 1,
) -> ClusterMotion:
    """Pose of the rigid cluster made of trajectories ``member`` (bool mask over track ids).

    Best-first propagation: the frame with the most features is the anchor (its pose is the
    identity and its features' positions their canonical coordinates). Repeatedly, the frame
    sharing the most features with known canonical coordinates is registered (Kabsch-RANSAC,
    initialised with the nearest registered frame's pose); its inliers refine their canonical
    coordinates and its new features get theirs. This bridges short, overlapping trajectories in
    both time directions. Then ``refine_iterations`` rounds of: canonical coordinates = mean over
    all inlier frames, every frame refitted. Finally the poses are re-anchored so that the first
    valid frame is the identity. Inlier thresholds grow with depth (``depth_sigma``).
    """
    cfg = config
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    T = traj.n_frames
    n_member = int(member.sum())
    if n_member > cfg.max_pose_tracks:
        # a random subset (seeded; probability ∝ length) is plenty for a rigid pose and bounds the
        # per-frame work and the temporaries
        ids = np.flatnonzero(member)
        L = np.bincount(traj.track, minlength=traj.n_tracks)[ids].astype(float)
        pick = rng.choice(ids, cfg.max_pose_tracks, replace=False, p=L / L.sum())
        member = np.zeros_like(member)
        member[pick] = True
    sel = member[traj.track]
    rows = np.flatnonzero(sel)
    f_rows = traj.frame[rows]
    bounds = np.searchsorted(f_rows, np.arange(T + 1))
    ids_all = traj.track[rows].astype(np.int64)
    X_all = traj.xyz[rows].astype(float)
    thr_all = cfg.ransac_threshold + 3.0 * np.sqrt(2.0) * depth_sigma(X_all[:, 2], cfg)
    n_ids = traj.n_tracks
    # frames of each track (rows grouped by track)
    by_track = np.argsort(ids_all, kind="stable")
    t_start = np.searchsorted(ids_all[by_track], np.arange(n_ids + 1))

    R = np.tile(np.eye(3), (T, 1, 1))
    t = np.zeros((T, 3))
    valid = np.zeros(T, dtype=bool)
    n_inl = np.zeros(T, dtype=np.int64)
    rms = np.full(T, np.nan)
    canon_sum = np.zeros((n_ids, 3))
    canon_n = np.zeros(n_ids)
    known = np.zeros(n_ids, dtype=bool)
    count = np.zeros(T, dtype=np.int64)  # observations in each frame with known canonical coords
    tried_at = np.full(T, -1, dtype=np.int64)  # count at the last failed attempt
    done = np.zeros(T, dtype=bool)
    need = max(cfg.min_inliers, 3)

    def make_known(tids: np.ndarray) -> None:
        tids = tids[~known[tids]]
        if not len(tids):
            return
        known[tids] = True
        fr = np.concatenate([f_rows[by_track[t_start[k]:t_start[k + 1]]] for k in tids])
        np.add.at(count, fr, 1)

    obs = np.diff(bounds)
    if obs.max(initial=0) >= need:
        anchor = int(np.argmax(obs))
        a, b = bounds[anchor], bounds[anchor + 1]
        ids = ids_all[a:b]
        canon_sum[ids] += X_all[a:b]
        canon_n[ids] += 1
        valid[anchor] = done[anchor] = True
        n_inl[anchor] = len(ids)
        rms[anchor] = 0.0
        make_known(ids)
        while True:
            score = np.where(done | (count <= tried_at), -1, count)
            f = int(np.argmax(score))
            if score[f] < need:
                break
            a, b = bounds[f], bounds[f + 1]
            ids = ids_all[a:b]
            X = X_all[a:b]
            k = known[ids]
            P = canon_sum[ids[k]] / canon_n[ids[k], None]
            Q = X[k]
            vf = np.flatnonzero(valid)
            g = int(vf[np.argmin(np.abs(vf - f))])
            if _line_across_gap(P, f, g, cfg):
                tried_at[f] = count[f]  # wait for more known features
                continue
            Rf, tf, inl = ransac_kabsch(P, Q, rng, thr_all[a:b][k], cfg.ransac_iterations, init=(R[g], t[g]),
                                        prior_radius=cfg.rotation_prior_radius)
            if inl.sum() < need:
                tried_at[f] = count[f]
                continue
            R[f], t[f] = Rf, tf
            valid[f] = done[f] = True
            n_inl[f] = int(inl.sum())
            rms[f] = float(np.sqrt(np.mean(np.sum((P[inl] @ Rf.T + tf - Q[inl]) ** 2, axis=1))))
            back = (X - tf) @ Rf  # R^T (x - t)
            kid = ids[k][inl]
            canon_sum[kid] += back[k][inl]
            canon_n[kid] += 1
            new = ids[~k]
            canon_sum[new] += back[~k]
            canon_n[new] += 1
            make_known(new)
    # refinement: canonical positions from all inlier frames, then refit every frame
    for _ in range(refine_iterations):
        if not valid.any():
            break
        back = apply_rows(R, t, f_rows, X_all, inverse=True)  # R^T (x - t) per row
        cur = np.where(canon_n[:, None] > 0, canon_sum / np.maximum(canon_n, 1)[:, None], np.nan)
        ok = valid[f_rows] & (np.linalg.norm(back - cur[ids_all], axis=1) < thr_all)
        cs = np.zeros((n_ids, 3))
        cn = np.zeros(n_ids)
        np.add.at(cs, ids_all[ok], back[ok])
        np.add.at(cn, ids_all[ok], 1)
        canon = np.where(cn[:, None] > 0, cs / np.maximum(cn, 1)[:, None], np.nan)
        # frames the propagation could not register: one more robust try each
        for f in np.flatnonzero(~valid & (obs >= need)):
            a, b = bounds[f], bounds[f + 1]
            ids = ids_all[a:b]
            k = np.isfinite(canon[ids, 0])
            if k.sum() < need:
                continue
            vf = np.flatnonzero(valid)
            g = int(vf[np.argmin(np.abs(vf - f))])
            if _line_across_gap(canon[ids[k]], f, g, cfg):
                continue
            Rf, tf, inl = ransac_kabsch(canon[ids[k]], X_all[a:b][k], rng, thr_all[a:b][k], cfg.ransac_iterations,
                                        init=(R[g], t[g]), prior_radius=cfg.rotation_prior_radius)
            if inl.sum() >= need:
                R[f], t[f] = Rf, tf
                valid[f] = True
        # every valid frame refitted at once (batched Kabsch over the inliers), twice
        has = np.isfinite(canon[ids_all, 0])
        Pc = np.where(has[:, None], canon[ids_all], 0.0)
        for _ in range(2):
            r = np.linalg.norm(apply_rows(R, t, f_rows, Pc) - X_all, axis=1)
            w = (has & valid[f_rows] & (r < thr_all)).astype(float)
            Rn, tn, nw = _batch_fit(f_rows, Pc, X_all, w, T, R, cfg.rotation_prior_radius)
            ok = nw >= need
            R[ok], t[ok] = Rn[ok], tn[ok]
            valid &= ok
        r = np.linalg.norm(apply_rows(R, t, f_rows, Pc) - X_all, axis=1)
        w = has & valid[f_rows] & (r < thr_all)
        n_inl = np.bincount(f_rows[w], minlength=T)
        ss = np.bincount(f_rows[w], weights=r[w] ** 2, minlength=T)
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.where(n_inl > 0, np.sqrt(ss / np.maximum(n_inl, 1)), np.nan)
        valid &= n_inl >= need
        canon_sum = np.where(cn[:, None] > 0, np.nan_to_num(canon) * cn[:, None], 0.0)
        canon_n = cn
    if valid.any():
        # re-anchor: the pose at the first valid frame f0 becomes the identity. With body
        # coordinates x' = T_f0 x, every pose becomes T'_f = T_f · inv(T_f0).
        f0 = int(np.flatnonzero(valid)[0])
        R0, t0 = R[f0].copy(), t[f0].copy()
        R = R @ R0.T
        t = t - np.einsum("nij,j->ni", R, t0)
        canon_sum = np.where(canon_n[:, None] > 0, (canon_sum / np.maximum(canon_n, 1)[:, None]) @ R0.T + t0, 0.0) * canon_n[:, None]
    canon = canon_sum[canon_n > 0] / canon_n[canon_n > 0, None]
    centroid = canon.mean(axis=0) if len(canon) else np.zeros(3)
    R[~valid] = np.eye(3)
    t[~valid] = 0.0
    rms[~valid] = np.nan
    frac = float(np.mean(n_inl[valid] / np.maximum(obs[valid], 1))) if valid.any() else 0.0
    return ClusterMotion(R, t, valid, n_inl, rms, centroid, n_member, frac, canon)


def motion_residuals(traj: Trajectories, motion: ClusterMotion, tracks: np.ndarray, min_obs: int = 5,
                     pct: float = 80.0) -> tuple[np.ndarray, np.ndarray]:
    """Residual (m) of each trajectory in ``tracks`` under ``motion`` and the number of its
    observations in frames where the motion is valid. Residual NaN when fewer than ``min_obs``."""
    want = np.zeros(traj.n_tracks, dtype=bool)
    want[tracks] = True
    rows = np.flatnonzero(want[traj.track] & motion.valid[traj.frame])
    res = np.full(traj.n_tracks, np.nan)
    cnt = np.zeros(traj.n_tracks, dtype=np.int64)
    if not len(rows):
        return res[tracks], cnt[tracks]
    loc = apply_rows(motion.R, motion.t, traj.frame[rows], traj.xyz[rows], inverse=True)
    tid = traj.track[rows]
    order = np.argsort(tid, kind="stable")
    tid, loc = tid[order], loc[order]
    starts = np.searchsorted(tid, np.arange(traj.n_tracks + 1))
    n = np.diff(starts)
    cnt[:] = n
    # per-track median via a sort within groups: small groups, a Python loop over tracks with data
    for k in np.flatnonzero(n >= min_obs):
        L = loc[starts[k]:starts[k + 1]]
        res[k] = np.percentile(np.linalg.norm(L - np.median(L, axis=0), axis=1), pct)
    return res[tracks], cnt[tracks]


def track_residuals(traj: Trajectories, member: np.ndarray, motion: ClusterMotion) -> np.ndarray:
    """(n_tracks,) median residual (m) of each member trajectory under the cluster's motion:
    its positions mapped back to the reference frame should coincide; NaN for non-members or
    trajectories seen in fewer than 2 valid frames."""
    out = np.full(traj.n_tracks, np.nan)
    ids = np.flatnonzero(member)
    out[ids] = motion_residuals(traj, motion, ids, min_obs=2, pct=50.0)[0]
    return out


def estimate_motion_trimmed(traj: Trajectories, member: np.ndarray, config: VisionConfig = VisionConfig(),
                            rng: np.random.Generator | None = None, rounds: int = 2) -> tuple[ClusterMotion, np.ndarray]:
    """:func:`estimate_motion`, then drop the member trajectories that the motion explains
    badly (median residual above max(2 × the cluster's median, ransac_threshold)) — features
    sliding along contours, shadows, hand features caught in the cluster — and re-estimate.
    Returns (motion, the kept member mask)."""
    member = member.copy()
    m = estimate_motion(traj, member, config, rng)
    for _ in range(rounds):
        if not m.valid.any():
            break
        r = track_residuals(traj, member, m)
        ok = np.isfinite(r)
        if ok.sum() < config.min_cluster_size:
            break
        lim = max(2.0 * float(np.median(r[ok])), config.ransac_threshold)
        bad = member & ~(np.nan_to_num(r, nan=np.inf) <= lim)
        if not bad.any() or (member & ~bad).sum() < config.min_cluster_size:
            break
        member &= ~bad
        m = estimate_motion(traj, member, config, rng)
    return m, member


def relative_motion(m: ClusterMotion, base: ClusterMotion) -> ClusterMotion:
    """Motion of ``m`` with the motion of ``base`` (e.g. the background = camera motion) removed:
    T_rel,t = inv(B_t) · T_t, in the first image's camera frame. Valid where both are."""
    Rb_T = np.transpose(base.R, (0, 2, 1))
    R = Rb_T @ m.R
    t = np.einsum("nij,nj->ni", Rb_T, m.t - base.t)
    v = m.valid & base.valid
    R[~v] = np.eye(3)
    t[~v] = 0.0
    return ClusterMotion(R, t, v, m.n_inliers, np.where(v, m.rms, np.nan), m.centroid, m.n_tracks, m.inlier_fraction,
                         m.points)
