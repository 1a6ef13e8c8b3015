"""Pinhole geometry, depth lifting and robust rigid registration (vectorised numpy)."""

from __future__ import annotations


import numpy as np

from kinograph.io.demo import Camera
from kinograph.kinematics import se3


# The pinhole model is the demonstration's camera (fx, fy, cx, cy, width, height, K, project,
# backproject), defined once in kinograph.io.demo.
Intrinsics = Camera


_OFF3 = np.array([(dy, dx) for dy in range(-1, 2) for dx in range(-1, 2)])


def _pairs(r: int) -> np.ndarray:
    """(8, 2, 2) offsets (dy, dx) of 8 pairs of opposite points at radius r."""
    a = np.linspace(0, np.pi, 8, endpoint=False)
    d = np.rint(np.stack([r * np.sin(a), r * np.cos(a)], axis=1)).astype(int)
    return np.stack([d, -d], axis=1)


def lift(
    uv: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    min_depth: float = 0.1,
    max_depth: float = 8.0,
    edge_threshold: float = 0.02,
    edge_relative: float = 0.02,
    edge_radius: int = 2,
    raw_depth: np.ndarray | None = None,
    mean_radius: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Lift pixel features to 3-D through a depth image.

    uv: (n, 2) pixel coordinates; depth: (H, W) metres (0 or NaN = no reading).
    The depth used is the median of the valid readings in the 3×3 neighbourhood; fewer than 5
    valid of those 9, or a depth outside [min_depth, max_depth], rejects the feature.
    Depth edges: for 8 pairs of opposite points at radii 2, r/2 and r (r = ``edge_radius``,
    ≈ half the KLT window) the second difference |z(+d) + z(−d) − 2 z| is computed; it is ≈ 0
    on any smooth surface, however slanted, and large across an occluding contour. A feature
    with any second difference above ``edge_threshold + edge_relative * z`` is rejected: it may
    belong to either side, and a KLT window straddling a contour slides along it.
    ``raw_depth`` (the unfiltered image; ``depth`` is then typically its median-filtered copy):
    the depth of an accepted feature is replaced by the *trimmed mean* of the raw readings in the
    (2·``mean_radius``+1)² window that lie within a band of ``depth_band(z)`` around the median.
    A structured-light sensor quantises depth in disparity (steps of ≈ 2.9 mm·z², 2.6 cm at 3 m)
    and a median of quantised readings is itself quantised: a still point flips between two
    levels. The sensor's own noise dithers the readings, so their mean is accurate below the step
    (and on a slanted plane the mean of a symmetric window is the centre's depth).
    Returns (X (n, 3) float metres, NaN where rejected; ok (n,) bool).
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    n = len(uv)
    H, W = depth.shape
    X = np.full((n, 3), np.nan)
    if n == 0:
        return X, np.zeros(0, dtype=bool)
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    inside = (u >= 1) & (u < W - 1) & (v >= 1) & (v < H - 1)
    ok = inside.copy()
    idx = np.flatnonzero(inside)
    if len(idx):
        vi, ui = v[idx, None], u[idx, None]
        inner = depth[vi + _OFF3[None, :, 0], ui + _OFF3[None, :, 1]].astype(np.float64)
        good = np.isfinite(inner) & (inner >= min_depth) & (inner <= max_depth)
        n_good = good.sum(axis=1)
        srt = np.sort(np.where(good, inner, np.inf), axis=1)
        mid = np.clip((n_good - 1) // 2, 0, 8)
        hi = np.clip(n_good // 2, 0, 8)
        z = 0.5 * (np.take_along_axis(srt, mid[:, None], 1)[:, 0] + np.take_along_axis(srt, hi[:, None], 1)[:, 0])
        keep = (n_good >= 5) & np.isfinite(z)
        radii = sorted({2, max(edge_radius // 2, 2), max(edge_radius, 2)})
        P = np.concatenate([_pairs(r) for r in radii])  # (p, 2, 2)
        vv = np.clip(vi[:, :, None] + P[None, :, :, 0], 0, H - 1)
        uu = np.clip(ui[:, :, None] + P[None, :, :, 1], 0, W - 1)
        zz = depth[vv, uu].astype(np.float64)  # (k, p, 2)
        gz = np.isfinite(zz) & (zz >= min_depth) & (zz <= max_depth)
        with np.errstate(invalid="ignore"):
            sd = np.abs(zz[..., 0] + zz[..., 1] - 2.0 * z[:, None])
            sd = np.where(gz.all(axis=2), sd, 0.0)
            keep &= sd.max(axis=1) <= edge_threshold + edge_relative * z
        if raw_depth is not None and mean_radius > 0 and keep.any():
            z = z.copy()
            z[keep] = _window_mean(raw_depth, vi[keep, 0], ui[keep, 0], z[keep], mean_radius, min_depth, max_depth)
        ok[idx] = keep
        sel = idx[keep]
        X[sel] = intr.backproject(uv[sel, 0], uv[sel, 1], z[keep])
    return X, ok


def depth_band(z: np.ndarray) -> np.ndarray:
    """Half-width (m) of the band around a window's median depth whose readings belong to the
    same surface: ±3σ of a Kinect-class sensor's noise plus one disparity step (≈ 1 cm + 4 mm·z²)."""
    return 0.01 + 0.004 * np.asarray(z, dtype=float) ** 2


def _window_mean(depth: np.ndarray, v: np.ndarray, u: np.ndarray, zmed: np.ndarray, r: int,
                 min_depth: float, max_depth: float) -> np.ndarray:
    """Trimmed mean of the valid readings of ``depth`` in the (2r+1)² windows centred at (v, u)
    that lie within ``depth_band`` of ``zmed``; ``zmed`` where no reading qualifies."""
    H, W = depth.shape
    d = np.arange(-r, r + 1)
    vv = np.clip(v[:, None, None] + d[None, :, None], 0, H - 1)
    uu = np.clip(u[:, None, None] + d[None, None, :], 0, W - 1)
    win = depth[vv, uu].reshape(len(v), -1).astype(np.float64)
    good = np.isfinite(win) & (win >= min_depth) & (win <= max_depth)
    good &= np.abs(np.where(good, win, 0.0) - zmed[:, None]) <= depth_band(zmed)[:, None]
    n = good.sum(axis=1)
    s = np.where(good, win, 0.0).sum(axis=1)
    return np.where(n > 0, s / np.maximum(n, 1), zmed)


def batch_kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid fits Q ≈ R P + t for a batch: P, Q of shape (b, m, 3) -> R (b, 3, 3), t (b, 3)."""
    cp = P.mean(axis=1)
    cq = Q.mean(axis=1)
    H = np.einsum("bmi,bmj->bij", P - cp[:, None], Q - cq[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bji,bkj->bik", Vt, U)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("bji,bjk,blk->bil", Vt, D, U)
    t = cq - np.einsum("bij,bj->bi", R, cp)
    return R, t


def ransac_kabsch(
    P: np.ndarray,
    Q: np.ndarray,
    rng: np.random.Generator,
    threshold: float | np.ndarray,
    iterations: int = 40,
    init: tuple[np.ndarray, np.ndarray] | None = None,
    early_accept: float = 0.85,
    prior_radius: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust rigid fit Q ≈ R P + t of (m, 3) correspondences (metres).

    Hypotheses: ``init`` (e.g. the previous frame's pose) plus ``iterations`` minimal 3-point
    Kabsch fits, all scored at once; the best inlier set (residual < ``threshold``, a scalar or
    one value per correspondence) is refitted by least squares twice — with ``prior_radius`` > 0
    regularised towards ``init``'s rotation (see :func:`kinograph.kinematics.se3.kabsch`: the
    rotation about a line of collinear features is otherwise pure noise). Returns (R, t, inlier
    mask). With fewer than 3 points the mask is all False and (R, t) is ``init`` or the identity.
    """
    m = len(P)
    R0, t0 = (np.eye(3), np.zeros(3)) if init is None else init
    if m < 3:
        return R0, t0, np.zeros(m, dtype=bool)
    thr = np.broadcast_to(np.asarray(threshold, dtype=float), (m,))
    if init is not None:
        # warm start: if the given pose already explains most correspondences, refine it and
        # skip the random hypotheses (the common case when tracking frame to frame)
        inl = np.linalg.norm(P @ R0.T + t0 - Q, axis=1) < thr
        if inl.sum() >= max(3, early_accept * m):
            Rb, tb = se3.kabsch(P[inl], Q[inl], prior=R0, prior_radius=prior_radius)
            inl2 = np.linalg.norm(P @ Rb.T + tb - Q, axis=1) < thr
            if inl2.sum() >= inl.sum():
                if inl2.sum() >= 3:
                    Rb, tb = se3.kabsch(P[inl2], Q[inl2], prior=R0, prior_radius=prior_radius)
                    inl2 = np.linalg.norm(P @ Rb.T + tb - Q, axis=1) < thr
                return Rb, tb, inl2
    Rs = [R0[None]]
    ts = [t0[None]]
    if iterations > 0:
        idx = np.argsort(rng.random((iterations, m)), axis=1)[:, :3] if m <= 64 else rng.integers(0, m, (iterations, 3))
        Rh, th = batch_kabsch(P[idx], Q[idx])
        Rs.append(Rh)
        ts.append(th)
    R = np.concatenate(Rs)
    t = np.concatenate(ts)
    res = np.linalg.norm(np.einsum("bij,mj->bmi", R, P) + t[:, None] - Q[None], axis=2)
    score = np.where(res < threshold, 1.0 - (res / threshold) ** 2, 0.0).sum(axis=1)  # MSAC-like
    b = int(np.argmax(score))
    inl = res[b] < threshold
    Rb, tb = R[b], t[b]
    for _ in range(2):
        if inl.sum() < 3:
            break
        Rb, tb = se3.kabsch(P[inl], Q[inl], prior=R0 if init is not None else None, prior_radius=prior_radius)
        r = np.linalg.norm(P @ Rb.T + tb - Q, axis=1)
        inl = r < threshold
    return Rb, tb, inl


def line_direction(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Principal direction of a point set and its second principal spread (std, m): a small
    spread means the points lie on a line along that direction."""
    P = np.asarray(points, dtype=float)
    if len(P) < 3:
        return np.array([1.0, 0.0, 0.0]), 0.0
    P = P - P.mean(axis=0)
    w, V = np.linalg.eigh(P.T @ P / len(P))
    return V[:, -1], float(np.sqrt(max(w[-2], 0.0)))
