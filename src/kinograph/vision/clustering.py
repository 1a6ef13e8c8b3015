"""Rigid-motion clustering of 3-D trajectories (after Pillai, Walter & Teller, RSS 2014).

Two trajectories on one rigid body keep a constant 3-D distance. The affinity of a pair is the
standard deviation of their distance over the keyframes both were seen in; pairs that share
fewer than ``min_common`` keyframes have *unknown* affinity (no evidence either way). Clusters are
formed by average-linkage agglomeration over the known pairs only: two clusters merge while the
mean of their members' (clipped) normalised deviations dev_ij / tol_ij stays below 1, where
tol_ij = rigid_tolerance + 2·sqrt(σ(z_i)² + σ(z_j)²) grows with the depth noise σ(z). The number
of clusters is therefore not fixed in advance, short trajectories only contribute where they
overlap, and a few outlier trajectories cannot chain two bodies together (averages, not minima).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kinograph.vision.config import VisionConfig
from kinograph.vision.poses import depth_sigma
from kinograph.vision.tracking import Trajectories


@dataclass(frozen=True)
class Clustering:
    """labels: (n_tracks,) int cluster id per trajectory, -1 = unassigned (noise / too short).
    keyframes: (K,) frame indices the affinity was computed on.
    sample: (N,) trajectory ids used for the pairwise affinity.
    """

    labels: np.ndarray
    keyframes: np.ndarray
    sample: np.ndarray

    @property
    def n_clusters(self) -> int:
        return int(self.labels.max() + 1) if len(self.labels) and self.labels.max() >= 0 else 0


def choose_keyframes(n_frames: int, k: int) -> np.ndarray:
    """Up to ``k`` evenly spaced frame indices including the first and the last."""
    if n_frames <= k:
        return np.arange(n_frames)
    return np.unique(np.rint(np.linspace(0, n_frames - 1, k)).astype(np.int64))


def distance_deviation(X: np.ndarray, Y: np.ndarray | None = None, min_common: int = 5,
                       with_motion: bool = False):
    """Pairwise std over time of the 3-D distance between trajectories.

    X: (K, N, 3) positions (m), NaN where unobserved; Y: (K, M, 3) or None (= X).
    Returns (dev (N, M) metres, NaN where the pair shares < ``min_common`` keyframes;
    common (N, M) int number of shared keyframes) and, with ``with_motion``, also
    motion (N, M): the largest change (m) of the relative vector x_i − x_j over the shared
    keyframes — how much the pair moved relative to each other (0 for two static points, large
    for two points on a rotating body or on different bodies). Streams over keyframes:
    memory O(N·M).
    """
    Y = X if Y is None else Y
    N, M = X.shape[1], Y.shape[1]
    s1 = np.zeros((N, M))
    s2 = np.zeros((N, M))
    cnt = np.zeros((N, M))
    ref = np.full((N, M), np.nan)
    refv = np.full((N, M, 3), np.nan, np.float32) if with_motion else None
    mot = np.zeros((N, M), np.float32) if with_motion else None
    for k in range(X.shape[0]):
        a, b = X[k], Y[k]
        ia = np.flatnonzero(np.isfinite(a[:, 0]))
        ib = np.flatnonzero(np.isfinite(b[:, 0]))
        if not len(ia) or not len(ib):
            continue
        ix = np.ix_(ia, ib)
        v = (a[ia, None, :] - b[None, ib, :]).astype(np.float32)
        d = np.sqrt((v * v).sum(-1, dtype=np.float64))
        # shift by a per-pair reference distance (first one seen) for numerical stability
        sub = ref[ix]
        fresh = np.isnan(sub)
        sub = np.where(fresh, d, sub)
        ref[ix] = sub
        e = d - sub
        s1[ix] += e
        s2[ix] += e * e
        cnt[ix] += 1
        if with_motion:
            rv = refv[ix]
            rv = np.where(fresh[..., None], v, rv)
            refv[ix] = rv
            dv = v - rv
            mot[ix] = np.maximum(mot[ix], np.sqrt((dv * dv).sum(-1)))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / cnt
        var = np.maximum(s2 / cnt - mean**2, 0.0)
    dev = np.where(cnt >= min_common, np.sqrt(var), np.nan)
    if with_motion:
        return dev, cnt.astype(np.int64), mot.astype(np.float64)
    return dev, cnt.astype(np.int64)


def average_linkage(dev: np.ndarray, threshold: float, clip: float | None = None, min_links: int = 2,
                    weight: np.ndarray | None = None) -> np.ndarray:
    """Agglomerative clustering with average linkage over known pairs only.

    dev: (N, N) symmetric dissimilarities, NaN = unknown. Two clusters are merged in order of
    increasing mean known dissimilarity while that mean is < ``threshold`` and they share at
    least ``min(min_links, |A|·|B|)`` known pairs. Values are clipped to ``clip`` (default
    3·threshold) so one wild pair cannot dominate a mean. ``weight`` (N, N) ≥ 0 turns the means
    into weighted means (evidence strength per pair). Returns (N,) labels 0..C-1.
    """
    N = dev.shape[0]
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    clip = 3 * threshold if clip is None else clip
    known = np.isfinite(dev)
    np.fill_diagonal(known, False)
    w = np.ones_like(dev) if weight is None else np.asarray(weight, dtype=float)
    S = np.where(known, w * np.minimum(np.nan_to_num(dev, nan=0.0), clip), 0.0)
    C = np.where(known, w, 0.0)
    L = known.astype(float)  # number of known pairs (the min_links test)
    size = np.ones(N)
    alive = np.ones(N, dtype=bool)
    parent = np.arange(N)
    big = np.inf
    while True:
        with np.errstate(invalid="ignore", divide="ignore"):
            A = S / C
        need = np.minimum(min_links, np.outer(size, size))
        A = np.where((L >= need) & (C > 0), A, big)
        A[~alive] = big
        A[:, ~alive] = big
        np.fill_diagonal(A, big)
        flat = int(np.argmin(A))
        i, j = divmod(flat, N)
        if not A[i, j] < threshold:
            break
        # merge j into i
        S[i] += S[j]
        S[:, i] += S[:, j]
        C[i] += C[j]
        C[:, i] += C[:, j]
        L[i] += L[j]
        L[:, i] += L[:, j]
        S[i, i] = 0.0
        C[i, i] = 0.0
        L[i, i] = 0.0
        S[j] = 0.0
        S[:, j] = 0.0
        C[j] = 0.0
        C[:, j] = 0.0
        L[j] = 0.0
        L[:, j] = 0.0
        size[i] += size[j]
        alive[j] = False
        parent[parent == j] = i
    _, labels = np.unique(parent, return_inverse=True)
    return labels


def static_trajectories(traj: Trajectories, candidates: np.ndarray, config: VisionConfig,
                        rng: np.random.Generator) -> tuple[np.ndarray, object]:
    """Which candidate trajectories never move relative to the dominant rigid motion.

    The dominant motion is the Kabsch-RANSAC pose track of all candidates together on the
    keyframes (the background: the identity for a static camera, the camera's motion otherwise). A trajectory
    is static when the 90th percentile of its displacement in that moving frame stays below
    ``static_tolerance + 3·σ(z)``. Returns (static (len(candidates),) bool, the dominant
    :class:`~kinograph.vision.poses.ClusterMotion`).
    """
    from kinograph.vision.poses import estimate_motion

    member = np.zeros(traj.n_tracks, dtype=bool)
    member[candidates] = True
    # on the keyframes only: bounded work and memory however long the video
    kf = choose_keyframes(traj.n_frames, config.max_keyframes)
    kf_index = np.full(traj.n_frames, -1, dtype=np.int64)
    kf_index[kf] = np.arange(len(kf))
    sel = (kf_index[traj.frame] >= 0) & member[traj.track]
    sub = Trajectories(kf_index[traj.frame[sel]].astype(np.int32), traj.track[sel], traj.xyz[sel], traj.uv[sel],
                       len(kf), traj.n_tracks)
    traj = sub
    dom = estimate_motion(traj, member, config, rng, refine_iterations=1)
    if (wide := background_config(dom, config)) is not None:
        dom = estimate_motion(traj, member, wide, rng, refine_iterations=1)
    rows = np.flatnonzero(member[traj.track] & dom.valid[traj.frame])
    f = traj.frame[rows]
    X = traj.xyz[rows].astype(float)
    from kinograph.vision.poses import apply_rows

    loc = apply_rows(dom.R, dom.t, f, X, inverse=True)  # R^T (x - t)
    tid = traj.track[rows]
    order = np.argsort(tid, kind="stable")
    tid, loc, z = tid[order], loc[order], X[order, 2]
    starts = np.searchsorted(tid, candidates)
    ends = np.searchsorted(tid, candidates, side="right")
    static = np.zeros(len(candidates), dtype=bool)
    for k, (a, b) in enumerate(zip(starts, ends)):
        if b - a < 2:
            continue
        L = loc[a:b]
        d = np.linalg.norm(L - np.median(L, axis=0), axis=1)
        thr = config.static_tolerance + 3.0 * depth_sigma(np.median(z[a:b]), config)
        static[k] = np.percentile(d, 90) < thr
    return static, dom


def camera_moves(dom, config: VisionConfig) -> bool:
    """Whether the dominant (background) motion is a moving camera rather than pose noise: its
    peak rotation from the first valid frame reaches ``camera_rotation``, or a static point 2 m
    in front of the first camera moves by ``camera_translation`` in the camera's frame. On the
    static-camera paper preset the noise peaks at 0.50° and 11 mm (168 demos, seeds 0, 1, 3–6);
    1° of simulated sway measures 1.1° and 25 mm or more."""
    v = np.flatnonzero(dom.valid)
    if len(v) < 2:
        return False
    ang, moved = camera_peaks(dom.R[v], dom.t[v])
    return bool(ang >= config.camera_rotation or moved >= config.camera_translation)


def camera_peaks(R: np.ndarray, t: np.ndarray, ahead: float = 2.0) -> tuple[float, float]:
    """Peak rotation (rad) of the static scene's poses x -> R_n x + t_n (n, 3, 3), (n, 3) from the
    first, and the peak shift (m) of a static point ``ahead`` metres in front of the first camera."""
    rel = np.einsum("nij,kj->nik", R, R[0])  # R_n R_0^T
    ang = np.arccos(np.clip((np.einsum("nii->n", rel) - 1.0) / 2.0, -1.0, 1.0))
    p = np.array([0.0, 0.0, ahead])
    ref = R[0].T @ (p - t[0])  # the point in the background's frame
    moved = np.linalg.norm(R @ ref + t - p, axis=1)
    return float(ang.max()), float(moved.max())


def background_config(dom, config: VisionConfig) -> VisionConfig | None:
    """The settings to pose the background again with when the camera moves (:func:`camera_moves`
    on its first estimate ``dom``): its trajectories are short-lived, and a sample of
    ``max_pose_tracks`` leaves mid-video frames with a handful of them (the chained poses then
    drift by tens of degrees), so up to ``max_background_tracks`` are used. None for a static
    camera (or when that cap is not larger)."""
    if config.max_background_tracks > config.max_pose_tracks and camera_moves(dom, config):
        return replace(config, max_pose_tracks=config.max_background_tracks)
    return None


def edge_sliders(traj: Trajectories, candidates: np.ndarray, dom, config: VisionConfig) -> np.ndarray:
    """Which candidate trajectories (not static) are static points sliding along an image edge.

    ``dom`` is the background motion on the keyframes (:func:`static_trajectories`). For each
    candidate detected on a straight edge (``traj.edge`` ratio < ``slide_isotropy``) the point
    where it was first seen on a keyframe is held static and reprojected with the background
    motion; the offset of the tracked pixel from it must lie along the edge (its component on
    the edge normal ≤ ``slide_tolerance`` px + 10 % of the offset, 90th percentiles) and reach
    3 px. The intrinsics are recovered from the trajectories themselves (uv = K·xyz/z exactly,
    as lifting used them). Returns a (len(candidates),) bool mask; all False without edge
    information or when :func:`camera_moves` says the camera is static (a static point then
    does not move in the image, so it cannot slide)."""
    out = np.zeros(len(candidates), dtype=bool)
    if traj.edge is None or config.slide_isotropy <= 0 or not len(candidates) or not camera_moves(dom, config):
        return out
    edgy = traj.edge[candidates, 0] < config.slide_isotropy
    if not edgy.any():
        return out
    from kinograph.io.demo import Camera
    from kinograph.vision.poses import apply_rows

    # intrinsics from the observations (the image size is not needed to project)
    z = traj.xyz[:, 2].astype(float)
    rows = np.flatnonzero(z > 0.05)
    rows = rows[:: max(1, len(rows) // 20000)]
    X = traj.xyz[rows].astype(float)
    fx, cx = np.linalg.lstsq(np.c_[X[:, 0] / X[:, 2], np.ones(len(rows))], traj.uv[rows, 0].astype(float), rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.c_[X[:, 1] / X[:, 2], np.ones(len(rows))], traj.uv[rows, 1].astype(float), rcond=None)[0]
    camera = Camera(float(fx), float(fy), float(cx), float(cy), 0, 0)
    kf = choose_keyframes(traj.n_frames, config.max_keyframes)
    kf_index = np.full(traj.n_frames, -1, dtype=np.int64)
    kf_index[kf] = np.arange(len(kf))
    want = np.zeros(traj.n_tracks, dtype=bool)
    want[candidates[edgy]] = True
    fk = kf_index[traj.frame]
    sel = np.flatnonzero(want[traj.track] & (fk >= 0))
    sel = sel[dom.valid[fk[sel]]]
    if not len(sel):
        return out
    order = sel[np.argsort(traj.track[sel], kind="stable")]  # by track, frames ascending
    tid, f = traj.track[order], fk[order]
    x = traj.xyz[order].astype(float)
    loc = apply_rows(dom.R, dom.t, f, x, inverse=True)  # in the background's frame
    starts = np.searchsorted(tid, candidates)
    ends = np.searchsorted(tid, candidates, side="right")
    first = np.repeat(starts, ends - starts)
    xh = np.einsum("nij,nj->ni", dom.R[f], loc[first]) + dom.t[f]  # the first point, held static
    r = traj.uv[order].astype(float) - camera.project(xh)
    nrm = traj.edge[tid, 1:].astype(float)
    perp = np.abs((r * nrm).sum(1))
    mag = np.linalg.norm(r, axis=1)
    for k in np.flatnonzero(edgy):
        a, b = starts[k], ends[k]
        if b - a < 3:
            continue
        m90 = np.percentile(mag[a:b], 90)
        out[k] = m90 >= 3.0 and np.percentile(perp[a:b], 90) <= config.slide_tolerance + 0.1 * m90
    return out


def cluster_trajectories(traj: Trajectories, config: VisionConfig = VisionConfig(), rng: np.random.Generator | None = None) -> Clustering:
    """Cluster trajectories into rigidly moving groups; cluster 0 is the static background.

    1. Trajectories with ≥ ``min_track_frames`` 3-D samples (and ≥ ``min_common`` on the
       keyframes) are candidates; the others stay -1.
    2. Static ones (:func:`static_trajectories`) form cluster 0, the background. Only the moving
       ones are clustered further: a static trajectory is consistent with every body that was
       at rest while it was seen, and would chain bodies together.
       When the camera moves, static points sliding along an image edge
       (:func:`edge_sliders`) are left out (-1).
    3. Up to ``max_trajectories`` moving candidates are sampled (probability ∝ sqrt(length),
       seeded) for the O(N²) affinity on ≤ ``max_keyframes`` keyframes, then weighted average
       linkage. Clusters smaller than ``min_cluster_size`` become noise (-1).
    4. Every other moving candidate joins the cluster whose sampled members it keeps the most
       constant distances to (normalised median deviation < 1), else stays -1.
    """
    cfg = config
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    lengths = traj.lengths()
    labels = np.full(traj.n_tracks, -1, dtype=np.int64)
    kf = choose_keyframes(traj.n_frames, cfg.max_keyframes)
    cand = np.flatnonzero(lengths >= cfg.min_track_frames)
    if len(cand) == 0:
        return Clustering(labels, kf, cand)
    Xall = traj.dense(cand, kf)
    on_kf = np.isfinite(Xall[:, :, 0]).sum(axis=0)
    keep = on_kf >= cfg.min_common
    cand, Xall, on_kf = cand[keep], Xall[:, keep], on_kf[keep]
    if len(cand) == 0:
        return Clustering(labels, kf, cand)
    static, dom = static_trajectories(traj, cand, cfg, rng)
    labels[cand[static]] = 0
    # static points that a moving camera set sliding along an edge: neither background nor parts
    sliding = np.zeros(len(cand), dtype=bool)
    sliding[~static] = edge_sliders(traj, cand[~static], dom, cfg)
    mv = np.flatnonzero(~static & ~sliding)
    if len(mv) < cfg.min_cluster_size:
        return Clustering(labels, kf, cand[mv])
    cand, Xall, on_kf = cand[mv], Xall[:, mv], on_kf[mv]
    if len(cand) > cfg.max_trajectories:
        p = np.sqrt(on_kf.astype(float))
        pick = np.sort(rng.choice(len(cand), cfg.max_trajectories, replace=False, p=p / p.sum()))
    else:
        pick = np.arange(len(cand))
    sample = cand[pick]
    Xs = Xall[:, pick]
    dev, _, mot = distance_deviation(Xs, None, cfg.min_common, with_motion=True)
    # depth-aware tolerance: tol_ij = rigid_tolerance + 2·sqrt(σ(z_i)² + σ(z_j)²)
    with np.errstate(all="ignore"):
        z_all = np.nanmedian(Xall[:, :, 2], axis=0)
    sig = depth_sigma(z_all, cfg)
    ss = sig[pick]
    tol = cfg.rigid_tolerance + 2.0 * np.sqrt(ss[:, None] ** 2 + ss[None, :] ** 2)
    ndev = dev / tol
    # evidence weights: a pair whose distance varied is definite evidence (weight 1); a pair that
    # kept its distance is strong evidence of one body only if it moved relative to each other
    # meanwhile (rotation) — two points translating together over a short overlap are weaker
    # evidence (down to ``min_weight``)
    w = np.where(ndev >= 1.0, 1.0, np.clip(mot / cfg.motion_scale, cfg.min_weight, 1.0))
    lab = average_linkage(ndev, 1.0, weight=w)
    sizes = np.bincount(lab)
    big = np.flatnonzero(sizes >= cfg.min_cluster_size)
    remap = np.full(len(sizes), -1)
    # order clusters by size, largest first; moving clusters are 1, 2, ...
    big = big[np.argsort(-sizes[big], kind="stable")]
    remap[big] = np.arange(1, len(big) + 1)
    lab = remap[lab]
    labels[sample] = lab
    # assign the moving candidates that were not sampled
    rest = np.setdiff1d(np.arange(len(cand)), pick)
    if len(rest) and len(big):
        members = []
        for c in range(1, len(big) + 1):
            idx = np.flatnonzero(lab == c)
            if len(idx) > 40:
                idx = np.sort(rng.choice(idx, 40, replace=False))
            members.append(idx)
        allm = np.concatenate(members)
        owner = np.concatenate([np.full(len(m), c) for c, m in enumerate(members)])
        for start in range(0, len(rest), 256):
            r = rest[start : start + 256]
            d, _ = distance_deviation(Xall[:, r], Xs[:, allm], cfg.min_common)
            d = d / (cfg.rigid_tolerance + 2.0 * np.sqrt(sig[r, None] ** 2 + ss[None, allm] ** 2))
            med = np.full((len(r), len(big)), np.nan)
            for c in range(len(big)):
                with np.errstate(all="ignore"):
                    cols = d[:, owner == c]
                    nk = np.isfinite(cols).sum(1)
                    m = np.where(nk >= 2, np.nanmedian(np.where(nk[:, None] > 0, cols, 0.0), axis=1), np.nan)
                med[:, c] = m
            with np.errstate(all="ignore"):
                best = np.argmin(np.where(np.isfinite(med), med, np.inf), axis=1)
            bestv = med[np.arange(len(r)), best]
            ok = np.isfinite(bestv) & (bestv < 1.0)
            labels[cand[r[ok]]] = best[ok] + 1
    return Clustering(labels, kf, sample)
