"""Feature trajectories: corner detection, pyramidal KLT with a forward–backward check, re-detection
in emptied grid cells, lifting to 3-D. Streams frames; stores only the trajectories."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from kinograph.vision.config import VisionConfig
from kinograph.vision.geometry import lift


@dataclass(frozen=True)
class Trajectories:
    """3-D feature trajectories of a video, stored sparsely (one row per feature per frame).

    frame: (m,) int32 frame index of each observation, non-decreasing.
    track: (m,) int32 trajectory id (0 .. n_tracks-1).
    xyz:   (m, 3) float32 position in the camera frame of that image, metres.
    uv:    (m, 2) float32 pixel position.
    n_frames: number of frames in the video; n_tracks: number of trajectory ids.
    edge:  optional (n_tracks, 3) float32 per trajectory, from the structure tensor of the image
           where the feature was detected: (λ_min / λ_max, n_x, n_y), n the unit direction of the
           strongest gradient. A small ratio means the feature sits on a straight edge (normal n),
           along which KLT cannot tell motion from none (the aperture problem). None when unknown.
    frame_start: (n_frames + 1,) offsets: observations of frame f are rows frame_start[f]:frame_start[f+1].
    """

    frame: np.ndarray
    track: np.ndarray
    xyz: np.ndarray
    uv: np.ndarray
    n_frames: int
    n_tracks: int
    edge: np.ndarray | None = None

    @property
    def frame_start(self) -> np.ndarray:
        return np.searchsorted(self.frame, np.arange(self.n_frames + 1)).astype(np.int64)

    def lengths(self) -> np.ndarray:
        """(n_tracks,) number of 3-D observations of each trajectory."""
        return np.bincount(self.track, minlength=self.n_tracks)

    def dense(self, tracks: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(len(frames), len(tracks), 3) float64 positions, NaN where unobserved."""
        out = np.full((len(frames), len(tracks), 3), np.nan)
        col = np.full(self.n_tracks, -1, dtype=np.int64)
        col[tracks] = np.arange(len(tracks))
        row = np.full(self.n_frames, -1, dtype=np.int64)
        row[frames] = np.arange(len(frames))
        r = row[self.frame]
        c = col[self.track]
        m = (r >= 0) & (c >= 0)
        out[r[m], c[m]] = self.xyz[m]
        return out

    @property
    def nbytes(self) -> int:
        return self.frame.nbytes + self.track.nbytes + self.xyz.nbytes + self.uv.nbytes + (0 if self.edge is None else self.edge.nbytes)


def structure_tensor_at(gray: np.ndarray, xy: np.ndarray, half: int = 3) -> np.ndarray:
    """(k, 3) float32 (λ_min / λ_max, n_x, n_y) of the gradient structure tensor summed over the
    (2·half + 1)² window around each pixel xy (k, 2); n is the eigenvector of λ_max (the edge
    normal). Only the windows are differentiated, so this costs O(k), not a full-image filter."""
    out = np.zeros((len(xy), 3), np.float32)
    if not len(xy):
        return out
    H, W = gray.shape
    r = half + 1
    u = np.clip(np.rint(xy[:, 0]).astype(int), r, W - 1 - r)
    v = np.clip(np.rint(xy[:, 1]).astype(int), r, H - 1 - r)
    off = np.arange(-r, r + 1)
    patch = gray[v[:, None, None] + off[None, :, None], u[:, None, None] + off[None, None, :]].astype(np.float32)
    gx = (patch[:, 1:-1, 2:] - patch[:, 1:-1, :-2]) * 0.5
    gy = (patch[:, 2:, 1:-1] - patch[:, :-2, 1:-1]) * 0.5
    a, b, c = (gx * gx).sum((1, 2)), (gx * gy).sum((1, 2)), (gy * gy).sum((1, 2))
    tr, det = a + c, a * c - b * b
    disc = np.sqrt(np.maximum(tr * tr / 4.0 - det, 0.0))
    l1, l2 = tr / 2.0 + disc, tr / 2.0 - disc
    # (M - l1 I) n = 0: n ∝ (b, l1 - a) or (l1 - c, b), whichever is the better conditioned
    n1, n2 = np.stack([b, l1 - a], 1), np.stack([l1 - c, b], 1)
    n = np.where((np.hypot(*n1.T) >= np.hypot(*n2.T))[:, None], n1, n2)
    nn = np.hypot(n[:, 0], n[:, 1])
    flat = nn <= 1e-9 * np.maximum(l1, 1e-12)  # isotropic or textureless: any direction
    n[flat] = (1.0, 0.0)
    nx, ny = n[:, 0], n[:, 1]
    nn = np.where(flat, 1.0, nn)
    out[:, 0] = np.where(l1 > 0, np.maximum(l2, 0.0) / np.maximum(l1, 1e-12), 1.0)
    out[:, 1] = nx / nn
    out[:, 2] = ny / nn
    return out


class _Growable:
    """Amortised-append column store (avoids a Python list of small arrays)."""

    def __init__(self, width: int, dtype, capacity: int = 4096):
        self.a = np.empty((capacity, width) if width else capacity, dtype=dtype)
        self.n = 0

    def extend(self, x: np.ndarray) -> None:
        k = len(x)
        if self.n + k > len(self.a):
            new = np.empty((max(2 * len(self.a), self.n + k),) + self.a.shape[1:], dtype=self.a.dtype)
            new[: self.n] = self.a[: self.n]
            self.a = new
        self.a[self.n : self.n + k] = x
        self.n += k

    def get(self) -> np.ndarray:
        return self.a[: self.n].copy()


class _IdMap:
    """Dense per-id storage (ids grow monotonically), for the last 3-D sample of each track."""

    def __init__(self, width: int, dtype, fill):
        self.width, self.fill = width, fill
        self.a = np.full((1024, width), fill, dtype=dtype)

    def _grow(self, n: int) -> None:
        if n > len(self.a):
            new = np.full((max(2 * len(self.a), n), self.width), self.fill, dtype=self.a.dtype)
            new[: len(self.a)] = self.a
            self.a = new

    def get(self, ids: np.ndarray) -> np.ndarray:
        self._grow(int(ids.max()) + 1 if len(ids) else 0)
        out = self.a[ids]
        return out[:, 0] if self.width == 1 else out

    def set(self, ids: np.ndarray, values) -> None:
        if len(ids):
            self._grow(int(ids.max()) + 1)
            self.a[ids] = np.asarray(values).reshape(len(ids), -1) if self.width > 1 else np.asarray(values).reshape(-1, 1)


DROPOUT_FRACTION = 0.01  # a frame with depth readings on fewer pixels than this has dropped out


def working_scale(width: int, height: int, work_size: tuple[int, int]) -> float:
    """The factor (≤ 1) that fits a ``width`` × ``height`` image into ``work_size`` (aspect kept);
    1 for a smaller image or ``work_size`` (0, 0)."""
    w, h = work_size
    if w <= 0 or h <= 0:
        return 1.0
    return min(1.0, w / width, h / height)


def scaled_camera(camera, s: float):
    """The pinhole camera of the image resized by ``s`` (pixel centres kept: u' + ½ = s (u + ½))."""
    if s == 1.0:
        return camera
    from dataclasses import replace

    W, H = max(1, int(round(camera.width * s))), max(1, int(round(camera.height * s)))
    sx, sy = W / camera.width, H / camera.height
    return replace(camera, fx=camera.fx * sx, fy=camera.fy * sy, cx=(camera.cx + 0.5) * sx - 0.5,
                   cy=(camera.cy + 0.5) * sy - 0.5, width=W, height=H)


def _make_detector(cfg: VisionConfig):
    if cfg.detector == "fast":
        return cv2.FastFeatureDetector_create(threshold=12, nonmaxSuppression=True)
    if cfg.detector == "orb":
        return cv2.ORB_create(nfeatures=4 * cfg.max_features, scaleFactor=1.2, nlevels=3, fastThreshold=12)
    if cfg.detector == "shi-tomasi":
        return None
    raise ValueError(f"unknown detector {cfg.detector!r} (shi-tomasi, fast, orb)")


class FeatureTracker:
    """Streaming KLT tracker. Call :meth:`step` once per frame, then :meth:`result`.

    Each tracked feature keeps one id while KLT follows it; a feature is cut when the
    forward–backward error exceeds ``fb_max_error`` px, it leaves the image, or it enters the
    (dilated) tag mask. A frame where its depth is unusable leaves a gap in its 3-D trajectory
    but does not cut the 2-D track.
    """

    def __init__(self, camera, config: VisionConfig = VisionConfig()):
        self.cfg = config
        self.scale = working_scale(camera.width, camera.height, config.work_size)
        self.intr = scaled_camera(camera, self.scale)  # the images features are tracked in
        # working pixels -> input pixels: the scaled camera's own factors (its size is rounded)
        self._to_input = np.array([camera.width / self.intr.width, camera.height / self.intr.height])
        self._detector = _make_detector(config)
        self._prev_pyr = None
        self._cell_of = None
        self._pts = np.zeros((0, 2), np.float32)
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0
        self._frame = 0
        self._frame_col = _Growable(0, np.int32)
        self._track_col = _Growable(0, np.int32)
        self._xyz_col = _Growable(3, np.float32)
        self._uv_col = _Growable(2, np.float32)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.tag_margin + 1,) * 2) if config.tag_margin > 0 else None
        self._last_frame = _IdMap(1, np.int64, -1)
        self._last_xyz = _IdMap(3, np.float64, np.nan)
        self._edge = _IdMap(3, np.float32, np.nan)
        self.stats = {"jump_cut": 0, "detected": 0, "fb_rejected": 0, "tag_rejected": 0, "lift_rejected": 0, "observations": 0,
                      "depth_dropouts": []}  # frames with (almost) no depth reading: a sensor's dropped frame

    # -- per frame ---------------------------------------------------------------------------
    def step(self, rgb: np.ndarray, depth: np.ndarray, tag_mask: np.ndarray | None = None) -> None:
        """Process one frame: rgb (H, W, 3) uint8, depth (H, W) metres, tag_mask (H, W) bool or None."""
        cfg = self.cfg
        if np.count_nonzero(depth > 0) < DROPOUT_FRACTION * depth.size:
            self.stats["depth_dropouts"].append(self._frame)
        gray = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.scale < 1.0:  # to the working size: the pixel-based settings mean the same at any resolution
            size = (self.intr.width, self.intr.height)
            gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
            depth = cv2.resize(np.ascontiguousarray(depth, dtype=np.float32), size, interpolation=cv2.INTER_NEAREST)
            if tag_mask is not None:  # a pixel touched by a tag stays a tag pixel
                tag_mask = cv2.resize(tag_mask.astype(np.uint8) * 255, size, interpolation=cv2.INTER_AREA) > 0
        win = (cfg.klt_window, cfg.klt_window)
        pyr = gray  # (the Python binding cannot take prebuilt pyramids)
        H, W = gray.shape
        blocked = None
        if tag_mask is not None and np.any(tag_mask):
            blocked = tag_mask.astype(np.uint8)
            if self._kernel is not None:
                blocked = cv2.dilate(blocked, self._kernel)
        # 1. track the live features
        if len(self._pts) and self._prev_pyr is not None:
            p0 = self._pts.reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
            p1, st, _ = cv2.calcOpticalFlowPyrLK(self._prev_pyr, pyr, p0, None, winSize=win, maxLevel=cfg.klt_levels, criteria=crit)
            p0b, st2, _ = cv2.calcOpticalFlowPyrLK(pyr, self._prev_pyr, p1, None, winSize=win, maxLevel=cfg.klt_levels, criteria=crit)
            fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
            p1 = p1.reshape(-1, 2)
            good = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < cfg.fb_max_error)
            good &= (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1)
            self.stats["fb_rejected"] += int((~good).sum())
            self._pts = p1[good]
            self._ids = self._ids[good]
        if blocked is not None and len(self._pts):
            on = blocked[np.clip(np.rint(self._pts[:, 1]).astype(int), 0, H - 1), np.clip(np.rint(self._pts[:, 0]).astype(int), 0, W - 1)] > 0
            self.stats["tag_rejected"] += int(on.sum())
            self._pts = self._pts[~on]
            self._ids = self._ids[~on]
        # 2. re-detect in emptied cells
        need = len(self._pts) < cfg.redetect_fraction * cfg.max_features
        if self._frame % max(cfg.redetect_every, 1) == 0 or need:
            self._detect(gray, depth, blocked)
        # 3. lift to 3-D
        # 5×5 median: Kinect-class depth has σ ≈ 1–2 cm per pixel at 3 m
        dz = cv2.medianBlur(np.ascontiguousarray(depth, dtype=np.float32), 5)
        X, ok = lift(self._pts, dz, self.intr, cfg.min_depth, cfg.max_depth, cfg.edge_threshold, cfg.edge_relative,
                     cfg.klt_window // 2, raw_depth=depth if cfg.depth_mean_radius > 0 else None,
                     mean_radius=cfg.depth_mean_radius)
        self.stats["lift_rejected"] += int((~ok).sum())
        # 4. a 3-D jump (the feature slid over a depth edge, or KLT latched onto an occluding
        #    contour) ends the trajectory: the feature continues under a new id
        if len(self._ids):
            last_f = self._last_frame.get(self._ids)
            has = ok & (last_f >= 0)
            if has.any():
                gap = np.minimum(self._frame - last_f[has], 5)
                jump = np.linalg.norm(X[has] - self._last_xyz.get(self._ids[has]), axis=1)
                z = X[has, 2]
                cut = jump > cfg.max_jump * gap + 0.006 * z * z
                if cut.any():
                    w = np.flatnonzero(has)[cut]
                    info = self._edge.get(self._ids[w])  # the same feature, a new trajectory
                    self._ids[w] = np.arange(self._next_id, self._next_id + len(w))
                    self._edge.set(self._ids[w], info)
                    self._next_id += len(w)
                    self.stats["jump_cut"] += len(w)
            self._last_frame.set(self._ids[ok], self._frame)
            self._last_xyz.set(self._ids[ok], X[ok])
        k = int(ok.sum())
        self.stats["observations"] += k
        self._frame_col.extend(np.full(k, self._frame, np.int32))
        self._track_col.extend(self._ids[ok].astype(np.int32))
        self._xyz_col.extend(X[ok].astype(np.float32))
        uv = self._pts[ok] if self.scale == 1.0 else (self._pts[ok] + 0.5) * self._to_input - 0.5  # input pixels
        self._uv_col.extend(uv.astype(np.float32))
        self._prev_pyr = pyr
        self._frame += 1

    def _detect(self, gray: np.ndarray, depth: np.ndarray, blocked: np.ndarray | None) -> None:
        cfg = self.cfg
        H, W = gray.shape
        free = cfg.max_features - len(self._pts)
        if free <= 0:
            return
        mask = np.full((H, W), 255, np.uint8)
        valid_depth = np.isfinite(depth) & (depth >= cfg.min_depth) & (depth <= cfg.max_depth)
        mask[~valid_depth] = 0
        if blocked is not None:
            mask[blocked > 0] = 0
        gx, gy = cfg.grid
        per_cell = max(1, int(np.ceil(cfg.max_features / (gx * gy))))
        cw, ch = W / gx, H / gy
        counts = np.zeros((gy, gx), int)
        if len(self._pts):
            cx = np.clip((self._pts[:, 0] / cw).astype(int), 0, gx - 1)
            cy = np.clip((self._pts[:, 1] / ch).astype(int), 0, gy - 1)
            np.add.at(counts, (cy, cx), 1)
            for x, y in np.rint(self._pts).astype(int):
                cv2.circle(mask, (int(x), int(y)), cfg.min_distance, 0, -1)
        # cells that are full are masked out; detection runs once on the whole image
        if self._cell_of is None or self._cell_of.shape != (H, W):
            jj = np.minimum((np.arange(H) / ch).astype(int), gy - 1)
            ii = np.minimum((np.arange(W) / cw).astype(int), gx - 1)
            self._cell_of = jj[:, None] * gx + ii[None, :]
        full = (counts >= per_cell).ravel()
        if full.any():
            mask[full[self._cell_of]] = 0
        if not mask.any():
            return
        xy, resp = self._candidates(gray, mask)
        if not len(xy):
            return
        # per-cell adaptive threshold: a weakly textured part is not starved by a strongly
        # textured background (a global quality level would be)
        cx = np.clip((xy[:, 0] / cw).astype(int), 0, gx - 1)
        cy = np.clip((xy[:, 1] / ch).astype(int), 0, gy - 1)
        cell = cy * gx + cx
        cellmax = np.zeros(gx * gy)
        np.maximum.at(cellmax, cell, resp)
        floor = 0.002 * float(resp.max())
        keep = (resp >= cfg.quality_level * cellmax[cell]) & (resp > floor)
        xy, resp, cell = xy[keep], resp[keep], cell[keep]
        # round robin over cells (each cell's strongest first, then each cell's second, ...),
        # so the feature cap is shared evenly instead of going to the most textured region
        o = np.lexsort((-resp, cell))
        cs = cell[o]
        first = np.searchsorted(cs, cs)  # index of the first entry of each row's cell
        rank = np.empty(len(o), np.int64)
        rank[o] = np.arange(len(o)) - first
        order = np.lexsort((-resp, rank))
        xy, cell = xy[order], cell[order]
        quota = np.maximum(per_cell - counts.ravel(), 0)
        chosen: list[int] = []
        taken = np.zeros((0, 2), np.float32)
        d2 = float(cfg.min_distance) ** 2
        for n_ in range(len(xy)):
            c = cell[n_]
            if quota[c] <= 0:
                continue
            if len(taken) and np.min(((taken - xy[n_]) ** 2).sum(1)) < d2:
                continue
            quota[c] -= 1
            chosen.append(n_)
            taken = np.vstack([taken, xy[n_][None]])
            if len(chosen) >= free:
                break
        new = xy[chosen]
        self.stats["detected"] += len(new)
        ids = np.arange(self._next_id, self._next_id + len(new))
        self._edge.set(ids, structure_tensor_at(gray, new))
        self._pts = np.concatenate([self._pts, new.astype(np.float32)])
        self._ids = np.concatenate([self._ids, ids])
        self._next_id += len(new)

    def _candidates(self, gray: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corner candidates (k, 2) px and their responses (k,), at most one per
        min_distance × min_distance block (its strongest), inside ``mask``."""
        cfg = self.cfg
        H, W = gray.shape
        if self._detector is None:
            resp = cv2.cornerMinEigenVal(gray, 5, 3)
        else:
            kps = self._detector.detect(gray, mask)
            resp = np.zeros((H, W), np.float32)
            if kps:
                pts = np.array([k.pt for k in kps])
                r = np.array([k.response for k in kps], np.float32)
                iu = np.clip(np.rint(pts[:, 0]).astype(int), 0, W - 1)
                iv = np.clip(np.rint(pts[:, 1]).astype(int), 0, H - 1)
                np.maximum.at(resp, (iv, iu), np.maximum(r, 1e-6))
        resp = np.where(mask > 0, resp, 0.0).astype(np.float32)
        s = max(int(cfg.min_distance), 1)
        hb, wb = H // s, W // s
        blocks = resp[: hb * s, : wb * s].reshape(hb, s, wb, s).transpose(0, 2, 1, 3).reshape(hb, wb, s * s)
        am = blocks.argmax(-1)
        val = np.take_along_axis(blocks, am[..., None], -1)[..., 0]
        by, bx = np.nonzero(val > 0)
        if not len(by):
            return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
        a = am[by, bx]
        xy = np.stack([bx * s + a % s, by * s + a // s], axis=1).astype(np.float32)
        return xy, val[by, bx]

    # -- result ------------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self._frame

    def result(self) -> Trajectories:
        """The trajectories so far, with ids renumbered densely over those ever lifted to 3-D."""
        track = self._track_col.get()
        uniq, dense_ids = np.unique(track, return_inverse=True)
        return Trajectories(
            frame=self._frame_col.get(),
            track=dense_ids.astype(np.int32),
            xyz=self._xyz_col.get(),
            uv=self._uv_col.get(),
            n_frames=self._frame,
            n_tracks=len(uniq),
            edge=self._edge.get(uniq.astype(np.int64)).astype(np.float32),
        )
