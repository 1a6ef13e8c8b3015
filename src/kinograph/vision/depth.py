"""Depth-only detection and 6-DOF tracking of moving surfaces (for texture-poor parts).

The feature pipeline (:mod:`kinograph.vision.pipeline`) needs texture; a black monitor screen has
none. This module finds moving surfaces from the depth images alone:

1. **Reference and change detection** (reduced resolution, every ``DepthConfig.step``-th pixel):
   the reference depth is the per-pixel median of the first ``ref_frames`` frames. A reference
   pixel whose depth later reads *farther* by more than ``τ(z) = max(change_min, change_k·q(z))``
   for ``persist`` consecutive observations (holes carry the previous state) looked at a surface
   that has since moved away: a *seed*. (Nearer readings mean something came in front — usually
   the person's arm — and are not seeds.) ``q(z) = quant0 + quant2·z²`` is the depth noise /
   quantisation step model.
2. **Regions**: seeds grow for ``grow_rings`` rings over depth-continuous neighbours in the
   reference image; the grown set is split into depth-continuous connected components (a screen
   and the neck behind it are separated by a depth step). Components overlapping a ``known`` point
   set (parts the feature pipeline already has) are dropped, as are small ones.
3. **Tracking**: the frame-0 model points of each region are registered to every frame by robust
   ICP (cKDTree nearest neighbours, trimmed with a shrinking distance gate, Huber weights;
   Gauss-Newton about the model centroid): point-to-plane for interior points (model normals) and
   point-to-point for the region's silhouette points, which alone pin down motion within the
   surface's own plane (a flat screen sliding up changes no depth inside it). Each frame starts
   from the previous pose (optionally, after frames without a fit, extrapolated with the recent
   velocity: ``velocity_baseline``; off by default — it lost more tracks than it saved).
   The model is always the frame-0 model (model-to-frame), so the error does not accumulate from
   frame to frame. Model points whose pixel shows something nearer than them (the arm in front)
   are left out of that frame, and so are target pixels of regions that came in front of the
   reference from the image border (the arm) outside the body's own predicted silhouette.
   Fits that jump (``max_speed``, ``max_turn``) are rejected.
4. **Pruning**: after a first pass, model points whose predicted position is contradicted
   (free-space violation: the depth image sees *behind* the predicted point) in many of the frames
   where the body has visibly moved are not on this body (leaked static support, another part);
   they are removed and the body re-tracked. Removed points that are themselves seeds form a new
   candidate region (another part moving differently: "repeat on the residual"). Finally bodies
   whose motions agree (within ``merge_tol``) are merged, and bodies seen in few frames, with a
   high residual or without real motion are dropped.

Assumptions: the camera is static (the reference image is the background model); bodies are
visible in the first frames (``first`` is then 0 for every body; a body entering the view later
is not modelled). The person's arm may be reported as a body too (when it was in view at the start
and moved away); callers reject bodies whose motion no joint explains.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from kinograph.kinematics import se3
from kinograph.types import PoseTrack

__all__ = ["DepthConfig", "DepthBody", "depth_bodies", "load_depth"]


@dataclass(frozen=True)
class DepthConfig:
    """Thresholds of :func:`depth_bodies` (metres, frames, pixels of the reduced image).

    step:            pixel stride of the reduced-resolution depth; 0 (the default) = about 160
                     pixels across whatever the camera's width (:func:`resolved_step`: 640x480 ->
                     4, 320x240 -> 2), so the other settings mean the same at every resolution.
    quant0, quant2:  depth noise / quantisation step model q(z) = quant0 + quant2·z² (m).
    ref_frames:      the reference depth is the median of the first frames' valid readings.
    change_min, change_k: a reading differs from the reference if by more than
                     max(change_min, change_k·q(z)).
    persist:         consecutive "farther" observations that make a seed.
    grow_rings:      rings of growth from the seeds over depth-continuous neighbours.
    edge_min, edge_k, edge_slope: neighbours are depth-continuous if their depth difference is
                     below max(edge_min, edge_k·q(z)) + edge_slope·(pixel footprint at z)
                     (edge_slope = tan of the steepest accepted surface slant).
    min_points:      smallest region (reduced pixels) that is tracked / reported.
    max_model_points: model points used by ICP (random, seeded subset).
    icp_iterations:  ICP iterations per frame; icp_gate0 / icp_gate1: distance gate (m) of the
                     first / last iteration (geometric in between), never below 2·q(z).
    huber:           Huber scale as a multiple of q(z).
    icp_converged:   ICP stops when an update moves the model by less than this multiple of q(z).
    min_inlier_fraction: a frame is valid if at least this fraction of the unoccluded model
                     points lie within the final gate (and at least ``min_inliers`` points).
    violate_fraction: model points contradicted in more than this fraction of their informative
                     frames are pruned (then the body is re-tracked once).
    known_fraction, known_min: a region holding at least this fraction of a ``known`` point
                     set's (visible, depth-consistent) points, and at least ``known_min`` of them,
                     is a known part and dropped (a handful of features — e.g. on a tag — does not
                     hide a large texture-poor surface).
    max_rms:         a body whose median valid-frame rms exceeds this (m, at 1 m; ∝ q(z)) is
                     dropped (not rigid: e.g. a deforming arm).
    velocity_baseline: after frames without a fit, the pose is extrapolated with the velocity over
                     the last this-many frames (0: restart from the last pose).
    max_lost:        tracking a body stops after this many consecutive frames without a fit.
    min_seen:        bodies valid in fewer frames are dropped.
    arm_filter:      ignore, as ICP targets, regions that came in front of the reference from the
                     image border (the person's arm), except where the body itself projects.
    max_speed, max_turn: largest plausible motion of the reference point (m) / rotation (rad)
                     per frame; a fit beyond it is not accepted (the previous pose is kept).
    max_regions:     at most this many regions are tracked (largest first).
    merge_tol:       bodies whose motions move the smaller one's points to within this distance
                     (m; at least 2·q(z)) of each other in 90% of the common frames are merged.
    seed:            random seed (model subsampling).
    """

    step: int = 0
    quant0: float = 0.001
    quant2: float = 0.003
    ref_frames: int = 3
    change_min: float = 0.02
    change_k: float = 3.0
    persist: int = 3
    grow_rings: int = 4
    edge_min: float = 0.012
    edge_k: float = 2.0
    edge_slope: float = 1.7
    min_points: int = 60
    max_model_points: int = 800
    icp_iterations: int = 10
    icp_gate0: float = 0.05
    icp_gate1: float = 0.02
    huber: float = 3.0
    icp_converged: float = 0.1
    min_inlier_fraction: float = 0.3
    min_inliers: int = 15
    violate_fraction: float = 0.35
    known_fraction: float = 0.2
    known_min: int = 10
    max_rms: float = 0.02
    velocity_baseline: int = 0
    max_lost: int = 30
    min_seen: int = 15
    arm_filter: bool = True
    max_speed: float = 0.04
    max_turn: float = 0.08
    max_regions: int = 6
    merge_tol: float = 0.02
    seed: int = 0


@dataclass(frozen=True)
class DepthBody:
    """A rigidly moving surface found and tracked in the depth images.

    track:    PoseTrack in "camera0": positions (n, 3) = the reference point (centroid of
              ``points``) at every frame, orientations (n, 4) (x, y, z, w) = rotation relative to
              frame ``first``; valid (n,). A model point x maps to frame t as R_t (x − p_first) + p_t.
    points:   (k, 3) model points, camera0, at frame ``first``.
    first:    first frame seen.
    rms:      (n,) ICP point-to-point rms of the inliers (m), NaN where not valid.
    n_points: k.
    """

    track: PoseTrack
    points: np.ndarray
    first: int
    rms: np.ndarray
    n_points: int


# ------------------------------------------------------------------------------------------------
# input


def resolved_step(config: DepthConfig, width: int) -> int:
    """The pixel stride ``config.step``, or for 0 the one that leaves about 160 pixels across."""
    return int(config.step) if config.step > 0 else max(1, int(round(width / 160)))


def load_depth(demo, step: int = 4, progress: Callable | None = None) -> np.ndarray:
    """All depth images at stride ``step`` (pixels (step//2 + step·j, step//2 + step·i)):
    (T, h, w) float32 metres, 0 = no reading. Reads only the depth PNGs where the demo can
    (:meth:`kinograph.io.demo.Demo.read_depth`), else streams ``demo.frames()``."""
    T = demo.n_frames
    read = getattr(demo, "read_depth", None)
    images = (read(i) for i in range(T)) if read is not None else (f.depth for f in demo.frames())
    out = None
    for i, d in enumerate(images):
        d = subsample(d, step)
        if out is None:
            out = np.zeros((T,) + d.shape, np.float32)
        out[i] = d
        if progress is not None and i % 20 == 0:
            progress(i, T)
    if out is None:
        return np.zeros((0, 0, 0), np.float32)
    out[~np.isfinite(out)] = 0.0
    return out


def _grid(camera, step: int, h: int, w: int):
    o = step // 2
    u = o + step * np.arange(w, dtype=float)
    v = o + step * np.arange(h, dtype=float)
    return np.meshgrid(u, v)


def _quant(z, cfg: DepthConfig):
    return cfg.quant0 + cfg.quant2 * np.asarray(z, dtype=float) ** 2


def _tau(z, cfg: DepthConfig):
    """The depth difference (m) beyond which a reading at depth z differs from another."""
    return np.maximum(cfg.change_min, cfg.change_k * _quant(z, cfg))


def subsample(depth: np.ndarray, step: int) -> np.ndarray:
    """The reduced-resolution image: pixels (step//2 + step·j, step//2 + step·i) of ``depth``
    (the grid :func:`_grid` and :meth:`_Frames.pixels` use)."""
    o = step // 2
    return np.asarray(depth, np.float32)[o::step, o::step]


# ------------------------------------------------------------------------------------------------
# seeds and regions


def _reference(Z: np.ndarray, n: int) -> np.ndarray:
    head = Z[: max(1, n)].astype(float)
    head[head <= 0] = np.nan
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels
        ref = np.nanmedian(head, axis=0)
    ref[~np.isfinite(ref)] = 0.0
    return ref


def _seeds(Z: np.ndarray, ref: np.ndarray, cfg: DepthConfig):
    """Seed mask (h, w) and onset frame (first frame of a persistent 'farther' run, -1 if none)."""
    tau = _tau(ref, cfg)
    ok = ref > 0
    state = np.zeros(ref.shape, bool)
    run = np.zeros(ref.shape, np.int32)
    onset = np.full(ref.shape, -1, np.int32)
    for t in range(len(Z)):
        z = Z[t]
        v = z > 0
        far = v & ok & (z - ref > tau)
        state = np.where(v, far, state)
        run = np.where(state, run + 1, 0)
        hit = (run >= cfg.persist) & (onset < 0)
        onset[hit] = t - cfg.persist + 1
    return onset >= 0, onset


def _fill_holes(ref: np.ndarray) -> np.ndarray:
    """``ref`` with single-pixel holes filled by the nearest valid 3x3 neighbour depth (for
    connectivity only: a hole on a thin tube must not cut it)."""
    import cv2

    big = np.where(ref > 0, ref, 1e6).astype(np.float32)
    mn = cv2.erode(big, np.ones((3, 3), np.uint8))
    return np.where(ref > 0, ref, np.where(mn < 1e5, mn, 0.0))


def _edges(ref: np.ndarray, cfg: DepthConfig, fx: float):
    """Depth-continuity of neighbour pairs in ``ref``: a dict offset (di, dj) -> bool array over
    the pixels (i, j) whose neighbour (i + di, j + dj) is in the image (8-neighbourhood)."""

    def thr(z, dist):
        return np.maximum(cfg.edge_min, cfg.edge_k * _quant(z, cfg)) + cfg.edge_slope * dist * z * cfg.step / fx

    h, w = ref.shape
    out = {}
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        s, d = _sl(h, w, di, dj)
        a, b = ref[s], ref[d]
        zm = np.maximum(a, b)
        out[(di, dj)] = (a > 0) & (b > 0) & (np.abs(a - b) < thr(zm, np.hypot(di, dj)))
    return out


def _sl(h, w, di, dj):
    """Slices of the pixel (i, j) and its neighbour (i + di, j + dj), di >= 0."""
    src = (slice(0, h - di), slice(max(0, -dj), w - max(0, dj)))
    dst = (slice(di, h), slice(max(0, dj), w + min(0, dj)))
    return src, dst


def _grow(mask: np.ndarray, E: dict, rings: int) -> np.ndarray:
    h, w = mask.shape
    m = mask.copy()
    for _ in range(rings):
        n = m.copy()
        for (di, dj), e in E.items():
            s, d = _sl(h, w, di, dj)
            n[d] |= m[s] & e
            n[s] |= m[d] & e
        if (n == m).all():
            break
        m = n
    return m


def _components(mask: np.ndarray, E: dict) -> np.ndarray:
    """Labels (h, w) of the depth-continuous connected components of ``mask`` (-1 outside)."""
    h, w = mask.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols = [], []
    for (di, dj), e in E.items():
        s, d = _sl(h, w, di, dj)
        a = mask[s] & mask[d] & e
        rows.append(idx[s][a])
        cols.append(idx[d][a])
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(h * w, h * w))
    _, lab = connected_components(g, directed=False)
    lab = lab.reshape(h, w)
    return np.where(mask, lab, -1)


def _known_pixels(known, F: "_Frames", ref: np.ndarray, cfg: DepthConfig):
    """Per known set: (rows, cols) of its points that project onto reduced pixels whose
    reference depth agrees with them."""
    out = []
    for P in known or []:
        P = np.asarray(P, float).reshape(-1, 3)
        P = P[np.isfinite(P).all(1) & (P[:, 2] > 0)]
        if len(P) == 0:
            out.append((np.zeros(0, int), np.zeros(0, int)))
            continue
        i, j, ins = F.pixels(P)
        i, j, z = i[ins], j[ins], P[ins, 2]
        zr = ref[i, j]
        agree = (zr > 0) & (np.abs(zr - z) < np.maximum(0.03, 4 * _quant(z, cfg)))
        out.append((i[agree], j[agree]))
    return out


# ------------------------------------------------------------------------------------------------
# tracking


class _Frames:
    """Per-frame point clouds and KD-trees at reduced resolution (built lazily, cached)."""

    def __init__(self, Z: np.ndarray, camera, step: int):
        self.Z = Z
        self.cam = camera
        self.step = step
        h, w = Z.shape[1:]
        self.U, self.V = _grid(camera, step, h, w)
        self.xn = (self.U - camera.cx) / camera.fx
        self.yn = (self.V - camera.cy) / camera.fy
        self._cache: dict[int, tuple] = {}
        self.ref = np.zeros(Z.shape[1:])

    def cloud(self, t: int):
        c = self._cache.get(t)
        if c is None:
            z = self.Z[t]
            m = z > 0
            zz = z[m].astype(float)
            P = np.stack([self.xn[m] * zz, self.yn[m] * zz, zz], axis=1)
            c = (P, cKDTree(P), np.flatnonzero(m))
            if len(self._cache) > 400:
                self._cache.clear()
            self._cache[t] = c
        return c

    def pixels(self, X: np.ndarray):
        """Reduced-pixel row, column of points X (camera frame) and whether inside the image."""
        h, w = self.Z.shape[1:]
        o = self.step // 2
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(X[:, 2] > 1e-6, X[:, 2], np.nan)
            j = np.rint((self.cam.fx * X[:, 0] / z + self.cam.cx - o) / self.step)
            i = np.rint((self.cam.fy * X[:, 1] / z + self.cam.cy - o) / self.step)
        ok = np.isfinite(j) & np.isfinite(i) & (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return np.where(ok, i, 0).astype(int), np.where(ok, j, 0).astype(int), ok

    def intruders(self, t: int, X: np.ndarray, cfg: "DepthConfig", margin: int = 2) -> np.ndarray:
        """Per point of cloud(t): True where it belongs to something that came in front of the
        reference from the image border (the person's arm) — a connected region of 'nearer than
        the reference' pixels touching the border, cut where the body (points X, predicted pose)
        projects (dilated by ``margin`` pixels), so a hand holding the body does not take the
        body with it."""
        import cv2

        z = self.Z[t]
        ref = self.ref
        tau = _tau(ref, cfg)
        nearer = (z > 0) & ((ref <= 0) | (ref - z > tau))
        i, j, ok = self.pixels(X)
        sil = np.zeros(z.shape, np.uint8)
        sil[i[ok], j[ok]] = 1
        sil = cv2.dilate(sil, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)) > 0
        cand = (nearer & ~sil).astype(np.uint8)
        n, lab = cv2.connectedComponents(cand, connectivity=8)
        if n <= 1:
            return np.zeros(len(self.cloud(t)[0]), bool)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        border = border[border > 0]
        arm = np.isin(lab, border)
        return arm.reshape(-1)[self.cloud(t)[2]]

    def lookup(self, t: int, X: np.ndarray) -> np.ndarray:
        """Observed depth at the reduced pixel each point projects to (0 = none / outside)."""
        i, j, ok = self.pixels(X)
        out = np.zeros(len(X))
        out[ok] = self.Z[t][i[ok], j[ok]]
        return out


def _normals(pts: np.ndarray, ref: np.ndarray, radius: int = 2) -> np.ndarray:
    """Unit normals (h, w, 3) of the reference point map (facing the camera), from central
    differences of the box-smoothed points over ±``radius`` pixels (zero where undefined)."""
    import cv2

    v = (ref > 0).astype(np.float32)
    k = 2 * radius + 1
    den = cv2.boxFilter(v, -1, (k, k), normalize=False)
    sm = np.stack([cv2.boxFilter((pts[..., a] * v).astype(np.float32), -1, (k, k), normalize=False)
                   for a in range(3)], -1) / np.maximum(den, 1)[..., None]
    du = np.zeros_like(sm)
    dv = np.zeros_like(sm)
    du[:, radius:-radius] = sm[:, 2 * radius:] - sm[:, : -2 * radius]
    dv[radius:-radius] = sm[2 * radius:] - sm[: -2 * radius]
    n = np.cross(du, dv).astype(float)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(nn > 0, n / np.maximum(nn, 1e-12), 0.0)
    flip = np.sum(n * sm, axis=-1) > 0
    n[flip] *= -1
    n[den < 0.5 * k * k] = 0.0
    return n


def _boundary(reg: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Region pixels with a valid reference neighbour (8-neighbourhood, 2 px) outside the region:
    the silhouette, which constrains motion in the surface's own plane."""
    import cv2

    outside = ((~reg) & (ref > 0)).astype(np.uint8)
    near = cv2.dilate(outside, np.ones((5, 5), np.uint8)) > 0
    return reg & near


def _gn_step(X, Y, N, B, w):
    """One Gauss-Newton step of the hybrid ICP: point-to-plane residuals n·(x − y) for interior
    points (N: model normals rotated into the frame, B False), point-to-point for silhouette points
    (B True); weights w. Returns the small rotation vector ω and translation v with
    x' ≈ x + ω×x + v."""
    A = np.zeros((6, 6))
    b = np.zeros(6)
    pl = ~B & (np.abs(N).sum(1) > 0)
    if pl.any():
        n = N[pl]
        x = X[pl]
        J = np.concatenate([se3.cross(x, n), n], axis=1)
        r = np.einsum("ij,ij->i", n, x - Y[pl])
        ww = w[pl]
        A += J.T @ (J * ww[:, None])
        b += J.T @ (ww * r)
    pp = ~pl
    if pp.any():
        x = X[pp]
        e = x - Y[pp]
        ww = w[pp]
        sw = ww.sum()
        wx = ww @ x
        xx = (x * ww[:, None]).T @ x
        # rows (x,y,z) with J = [S, I], S ω = ω × x: SᵀS = |x|²I − xxᵀ, Sᵀ = [x]×, Sᵀe = x × e
        A[:3, :3] += np.trace(xx) * np.eye(3) - xx
        K = np.array([[0.0, -wx[2], wx[1]], [wx[2], 0.0, -wx[0]], [-wx[1], wx[0], 0.0]])
        A[:3, 3:] += K
        A[3:, :3] += K.T
        A[3:, 3:] += sw * np.eye(3)
        b[:3] += ww @ se3.cross(x, e)
        b[3:] += ww @ e
    A += 1e-9 * np.eye(6) + 1e-3 * np.diag(np.diag(A))  # Levenberg-Marquardt damping
    try:
        xi = -np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.zeros(3), np.zeros(3)
    return xi[:3], xi[3:]


def _unoccluded(F: _Frames, f: int, X: np.ndarray, cfg: DepthConfig) -> np.ndarray:
    """Per point X (frame f): False where the depth image sees something nearer in front of it."""
    zobs = F.lookup(f, X)
    return ~((zobs > 0) & (zobs < X[:, 2] - _tau(X[:, 2], cfg)))


def _track(M: np.ndarray, F: _Frames, cfg: DepthConfig, Nm=None, Bm=None, progress=None, init=None):
    """Model-to-frame ICP of model points M (frame 0) in every frame. Returns R (T,3,3), t (T,3)
    with x_t = R x + t, valid (T,), rms (T,)."""
    T = len(F.Z)
    R_all = np.tile(np.eye(3), (T, 1, 1))
    t_all = np.zeros((T, 3))
    valid = np.zeros(T, bool)
    rms = np.full(T, np.nan)
    q = _quant(M[:, 2], cfg)
    Nm = np.zeros_like(M) if Nm is None else Nm
    Bm = np.ones(len(M), bool) if Bm is None else Bm
    R, t = np.eye(3), np.zeros(3)
    gates = np.geomspace(cfg.icp_gate0, cfg.icp_gate1, cfg.icp_iterations)
    radius = float(np.sqrt(((M - M.mean(0)) ** 2).sum(1).mean())) if len(M) else 0.0
    conv = cfg.icp_converged * float(np.median(q)) if len(M) else 0.0
    if init is not None:  # warm start: the poses are close already
        gates = gates[len(gates) // 2:]
    last_ok = -1
    hist: list = []  # recent valid (frame, R, t), spanning about velocity_baseline frames
    for f in range(T):
        # constant velocity prediction
        if init is not None and init[2][f]:
            Rp, tp = init[0][f], init[1][f]
        elif cfg.velocity_baseline > 0 and len(hist) >= 2 and f - last_ok > 1:
            # re-acquisition after a gap: extrapolate the recent motion (about the centroid)
            g0, R0_, t0_ = hist[0]
            span = last_ok - g0
            cm = M.mean(0)
            c_last, c_prev = R @ cm + t, R0_ @ cm + t0_
            w = se3.quat_to_rotvec(se3.matrix_to_quat(R @ R0_.T)) * ((f - last_ok) / span)
            dRp = se3.quat_to_matrix(se3.rotvec_to_quat(w))
            Rp = dRp @ R
            tp = c_last + (c_last - c_prev) * ((f - last_ok) / span) - Rp @ cm
        else:
            Rp, tp = R, t
        if last_ok >= 0 and f - last_ok > cfg.max_lost:
            break  # lost for good (e.g. the arm, gone out of view)
        P_all, tree, _ = F.cloud(f)
        if len(P_all) < cfg.min_inliers:
            continue
        Ri, ti = Rp, tp
        arm = F.intruders(f, M @ Ri.T + ti, cfg) if cfg.arm_filter else np.zeros(len(P_all), bool)
        arm = np.append(arm, False)  # index len(P_all) = no neighbour
        res = None
        # occlusion (something nearer in front of the predicted point) is decided once per frame
        use = _unoccluded(F, f, M @ Ri.T + ti, cfg)
        if use.sum() < cfg.min_inliers:
            continue
        Mu, qu, Nu, Bu = M[use], q[use], Nm[use], Bm[use]
        hs_all = cfg.huber * qu
        for gate in gates:
            X = Mu @ Ri.T + ti
            d, j = tree.query(X, distance_upper_bound=gate)
            ok = (d < np.maximum(gate, 2 * qu)) & ~arm[j]
            if ok.sum() < cfg.min_inliers:
                break
            src = X[ok]
            dst = P_all[j[ok]]
            r = d[ok]
            hs = hs_all[ok]
            wgt = np.where(r <= hs, 1.0, hs / np.maximum(r, 1e-12))
            c0 = src.mean(0)  # rotate about the centroid: well-conditioned normal equations
            om, vv = _gn_step(src - c0, dst - c0, Nu[ok] @ Ri.T, Bu[ok], wgt)
            dRm = se3.quat_to_matrix(se3.rotvec_to_quat(om))
            Ri, ti = dRm @ Ri, dRm @ (ti - c0) + c0 + vv
            res = True
            if np.linalg.norm(om) * radius + np.linalg.norm(vv) < conv:
                break
        if res is None:
            continue
        # final inlier statistics at the last gate
        X = M @ Ri.T + ti
        use = _unoccluded(F, f, X, cfg)
        n_use = int(use.sum())
        if n_use < cfg.min_inliers:
            continue
        d, j = tree.query(X[use], distance_upper_bound=cfg.icp_gate1 * 4)
        g = np.maximum(cfg.icp_gate1, 2 * q[use])
        ok = np.isfinite(d) & (d < g) & ~arm[j]
        if ok.sum() < max(cfg.min_inliers, cfg.min_inlier_fraction * n_use):
            continue
        # keep the pose sane: the body cannot jump far between consecutive valid frames
        if last_ok >= 0:
            gap = f - last_ok
            c_old = M.mean(0) @ R.T + t
            c_new = M.mean(0) @ Ri.T + ti
            ang = np.linalg.norm(se3.quat_to_rotvec(se3.matrix_to_quat(Ri @ R.T)))
            if np.linalg.norm(c_new - c_old) > cfg.max_speed * gap or ang > cfg.max_turn * gap:
                continue
        R, t = Ri, ti
        R_all[f], t_all[f] = R, t
        valid[f] = True
        hist.append((f, R, t))
        while len(hist) > 2 and f - hist[1][0] >= cfg.velocity_baseline:
            hist.pop(0)
        rms[f] = float(np.sqrt(np.mean(d[ok] ** 2)))
        last_ok = f
        if progress is not None and f % 20 == 0:
            progress(f, T)
    return R_all, t_all, valid, rms


def _violations(M, R, t, valid, F: _Frames, cfg: DepthConfig):
    """Per model point: the fraction of informative frames (body visibly moved there, point
    observable) in which the depth image sees behind its predicted position."""
    n = len(M)
    viol = np.zeros(n)
    info = np.zeros(n)
    for f in np.flatnonzero(valid):
        X = M @ R[f].T + t[f]
        moved = np.linalg.norm(X - M, axis=1)
        tau = _tau(X[:, 2], cfg)
        m = moved > tau
        if not m.any():
            continue
        zobs = F.lookup(f, X)
        obs = (zobs > 0) & m & (zobs > X[:, 2] - tau)  # not occluded
        info += obs
        viol += obs & (zobs > X[:, 2] + tau)
    frac = np.where(info > 0, viol / np.maximum(info, 1), 0.0)
    return frac, info


# ------------------------------------------------------------------------------------------------
# main


def _same_motion(a: dict, b: dict, cfg: DepthConfig) -> bool:
    """Whether b's points move with a's motion (within noise) in nearly all of b's valid frames."""
    common = a["valid"] & b["valid"]
    if common.sum() < 0.8 * b["valid"].sum():
        return False
    M = b["M"]
    tol = max(cfg.merge_tol, 2.0 * float(_quant(np.median(M[:, 2]), cfg)))
    fr = np.flatnonzero(common)
    Xa = np.einsum("fij,kj->fki", a["R"][fr], M) + a["t"][fr][:, None]
    Xb = np.einsum("fij,kj->fki", b["R"][fr], M) + b["t"][fr][:, None]
    d = np.median(np.linalg.norm(Xa - Xb, axis=2), axis=1)
    return bool(np.percentile(d, 90) < tol)


def depth_bodies(demo, known: list[np.ndarray] | None = None, config: DepthConfig = DepthConfig(),
                 progress=None, depth: np.ndarray | None = None) -> list[DepthBody]:
    """Moving rigid surfaces found and tracked from the depth images of ``demo`` alone.

    ``known``: optional (k, 3) point sets (camera0, at frame 0 — map a feature part's points seen
    first at a later frame back to frame 0 first) of parts found otherwise; regions holding at
    least ``known_min`` and ``known_fraction`` of a set's points are not reported. ``progress(i, n)`` is called now and then. Bodies are returned
    largest first. ``depth``: the depth images already read at stride :func:`resolved_step` (as
    :func:`load_depth` returns them; the vision pipeline keeps them while it tracks features).
    See the module docstring for the method and its assumptions (static camera).
    """
    cam = demo.camera
    cfg = replace(config, step=resolved_step(config, int(cam.width)))
    Z = load_depth(demo, cfg.step) if depth is None else np.asarray(depth, np.float32)
    T, h, w = Z.shape
    ref = _reference(Z, cfg.ref_frames)
    seed, onset = _seeds(Z, ref, cfg)
    refc = _fill_holes(ref)
    E = _edges(refc, cfg, cam.fx)
    grown = _grow(seed, E, cfg.grow_rings) & (refc > 0)
    lab = np.where(ref > 0, _components(grown, E), -1)
    F = _Frames(Z, cam, cfg.step)
    F.ref = ref
    kp = _known_pixels(known, F, ref, cfg)
    rng = np.random.default_rng(cfg.seed)

    # candidate regions: components with seeds, largest first
    ids, counts = np.unique(lab[lab >= 0], return_counts=True)
    cands = []
    for i, c in zip(ids, counts):
        reg = lab == i
        if c < cfg.min_points or not (seed & reg).any():
            continue
        cands.append(reg)
    cands.sort(key=lambda r: -int(r.sum()))

    pts_all = np.stack([F.xn * ref, F.yn * ref, ref], axis=-1)
    nrm = _normals(pts_all, ref)
    claimed = np.zeros(ref.shape, bool)  # pixels already given to a tracked body
    raw: list[dict] = []
    budget = cfg.max_regions
    while cands and budget > 0:
        reg = cands.pop(0) & ~claimed
        if reg.sum() < cfg.min_points:
            continue
        is_known = False
        for (ii, jj) in kp:
            if len(ii) == 0:
                continue
            inside = int(reg[ii, jj].sum())
            if inside >= cfg.known_min and inside >= cfg.known_fraction * len(ii):
                is_known = True
                break
        if is_known:
            claimed |= reg
            continue
        budget -= 1
        rr, cc = np.nonzero(reg)
        if len(rr) > cfg.max_model_points:
            k = rng.choice(len(rr), cfg.max_model_points, replace=False)
            rr, cc = rr[k], cc[k]
        M = pts_all[rr, cc]
        Nm = nrm[rr, cc]
        Bm = _boundary(reg, ref)[rr, cc]
        R, t, valid, rms = _track(M, F, cfg, Nm, Bm)
        frac, info = _violations(M, R, t, valid, F, cfg)
        bad = (frac > cfg.violate_fraction) & (info >= 3)
        claimed |= reg
        if bad.sum() >= max(3, 0.02 * len(M)) and (~bad).sum() >= cfg.min_points:
            keep = ~bad
            # the pruned seeds may be another body moving differently
            rest = np.zeros_like(reg)
            rest[rr[bad], cc[bad]] = True
            rest = reg & _grow(rest, E, 1) & seed
            held = np.zeros_like(reg)
            held[rr[keep], cc[keep]] = True
            rest &= ~_grow(held, E, 1)
            rr, cc, M, Nm, Bm = rr[keep], cc[keep], M[keep], Nm[keep], Bm[keep]
            R, t, valid, rms = _track(M, F, cfg, Nm, Bm, init=(R, t, valid))
            if rest.sum() >= cfg.min_points:
                claimed &= ~rest
                lab2 = _components(_grow(rest, E, 1) & reg & ~held, E)
                for i2 in np.unique(lab2[lab2 >= 0]):
                    r2 = lab2 == i2
                    if r2.sum() >= cfg.min_points:
                        cands.append(r2)
                cands.sort(key=lambda r: -int(r.sum()))
        if valid.sum() < max(2, cfg.min_seen) or len(M) < cfg.min_points:
            continue
        med_rms = float(np.nanmedian(rms[valid] / _quant(np.median(M[:, 2]), cfg) * _quant(1.0, cfg)))
        if med_rms > cfg.max_rms:
            continue
        # did it move at all (beyond noise)?
        disp = max(np.linalg.norm(M @ R[f].T + t[f] - M, axis=1).mean() for f in np.flatnonzero(valid))
        if disp < 2 * cfg.change_min:
            continue
        raw.append(dict(M=M, R=R, t=t, valid=valid, rms=rms))
        if progress is not None:
            progress(len(raw), len(raw) + len(cands))

    # bodies moving together are one body (a chair's seat and legs, split by depth steps)
    merged: list[dict] = []
    for body in sorted(raw, key=lambda b: -len(b["M"])):
        for big in merged:
            if _same_motion(big, body, cfg):
                big["M"] = np.concatenate([big["M"], body["M"]])
                break
        else:
            merged.append(body)

    bodies: list[DepthBody] = []
    for body in merged:
        M, R, t, valid, rms = body["M"], body["R"], body["t"], body["valid"], body["rms"]
        first = int(np.flatnonzero(valid)[0])
        c = M.mean(0)
        # re-anchor to frame `first` (normally frame 0, where the pose is the identity)
        R0, t0 = R[first], t[first]
        Rrel = np.einsum("nij,kj->nik", R, R0)  # R_t R_first^T
        Mf = M @ R0.T + t0
        pos = np.einsum("nij,j->ni", R, c) + t
        quat = se3.matrix_to_quat(Rrel)
        pos[~valid] = np.nan
        quat[~valid] = np.nan
        rms = rms.copy()
        rms[~valid] = np.nan
        track = PoseTrack(pos, quat, np.arange(T) / float(getattr(cam, "fps", 30.0) or 30.0), valid,
                          name=f"depth_body_{len(bodies)}", frame="camera0")
        bodies.append(DepthBody(track, Mf, first, rms, len(Mf)))
    return bodies
