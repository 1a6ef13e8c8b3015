"""The scene's vertical from one depth image (no IMU needed).

Rooms are built of horizontal surfaces (floor, table and seat tops) and vertical ones (walls,
doors, cabinet fronts). Surface normals are estimated on a grid of windows of the 5×5-median
filtered depth (a least-squares plane through each window's back-projected points, by box-filtered
moments; windows whose plane residual exceeds ``max_flatness`` × their extent are dropped); the
vertical ``up`` is then the direction that is parallel to the normals of the horizontal surfaces and perpendicular
to those of the vertical ones:

    up = argmin_u  Σ_h |n × u|²  +  Σ_v (n · u)²   (|u| = 1)

i.e. the top eigenvector of Σ_h n nᵀ − Σ_v n nᵀ, alternated with re-labelling each normal as
horizontal-surface (within ``inlier_deg`` of up), vertical-surface (within ``inlier_deg`` of
perpendicular) or neither. The start assumes a camera that is not rolled or pitched beyond 45°
(up ≈ −y in OpenCV axes); the sign is chosen so that up · (0, −1, 0) > 0.

Used as a prior by the joint models (``FitConfig.up``): man-made joints are mostly parallel or
perpendicular to gravity, and the model selection (BIC) decides per joint whether such a held axis
explains the motion as well as a free one.
"""

from __future__ import annotations

import cv2
import numpy as np


def surface_normals(depth: np.ndarray, camera, window: int = 31, step: int = 8,
                    max_depth: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (k, 3) of the planes fitted to ``window``² patches on a ``step``-pixel grid, and
    their flatness (k,) — the plane's RMS residual over the patch's extent (small = planar; a
    patch across a depth edge is not). Patches with a missing reading or too little extent are
    left out."""
    H, W = depth.shape
    if H < window or W < window:  # (an image smaller than one patch has no patch)
        return np.zeros((0, 3)), np.zeros(0)
    z = cv2.medianBlur(np.ascontiguousarray(depth, dtype=np.float32), 5).astype(np.float64)
    valid = np.isfinite(z) & (z > 0.1) & (z < max_depth)
    z = np.where(valid, z, 0.0)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    X = (u - camera.cx) / camera.fx * z
    Y = (v - camera.cy) / camera.fy * z
    ch = {"1": valid.astype(np.float64), "x": X, "y": Y, "z": z,
          "xx": X * X, "yy": Y * Y, "zz": z * z, "xy": X * Y, "xz": X * z, "yz": Y * z}
    box = {k: cv2.boxFilter(a, -1, (window, window), normalize=True, borderType=cv2.BORDER_CONSTANT)
           for k, a in ch.items()}
    r = window // 2
    gv, gu = np.mgrid[r:H - r:step, r:W - r:step]
    full = box["1"][gv, gu] > 0.999  # every reading of the patch valid
    gv, gu = gv[full], gu[full]
    m = np.stack([box[k][gv, gu] for k in ("x", "y", "z")], axis=1)
    S = np.empty((len(gv), 3, 3))
    keys = (("xx", "xy", "xz"), ("xy", "yy", "yz"), ("xz", "yz", "zz"))
    for i in range(3):
        for j in range(3):
            S[:, i, j] = box[keys[i][j]][gv, gu] - m[:, i] * m[:, j]
    w, V = np.linalg.eigh(S)
    n = V[:, :, 0]
    n = n * np.where(np.sum(n * m, axis=1) > 0, -1.0, 1.0)[:, None]  # towards the camera
    spread = np.sqrt(np.maximum(w[:, 1], 0.0))  # patch extent along its second axis
    flat = np.sqrt(np.maximum(w[:, 0], 0.0)) / np.maximum(spread, 1e-9)
    ok = (spread > 1e-3) & np.isfinite(flat)
    return n[ok], flat[ok]


def estimate_up(depth: np.ndarray, camera, inlier_deg: float = 15.0, max_flatness: float = 0.3,
                min_support: float = 0.1, iterations: int = 8) -> np.ndarray | None:
    """The vertical (unit, camera frame, OpenCV axes: pointing up, i.e. against gravity) of the scene
    in ``depth`` (H, W metres), or None when the image does not show enough horizontal and vertical
    planar surface to tell it (less than ``min_support`` of the planar patches)."""
    n, flat = surface_normals(depth, camera)
    n = n[flat < max_flatness]
    if len(n) < 50:
        return None
    up = np.array([0.0, -1.0, 0.0])
    c_in, s_in = np.cos(np.radians(inlier_deg)), np.sin(np.radians(inlier_deg))
    for k in range(iterations):
        a = np.radians(45.0 if k == 0 else inlier_deg)  # the first split is by the nearer of the two
        d = np.abs(n @ up)
        hor = d > np.cos(a)   # normals of horizontal surfaces
        ver = d < np.sin(a)   # normals of vertical surfaces
        M = n[hor].T @ n[hor] - n[ver].T @ n[ver]
        w, V = np.linalg.eigh(M)
        new = V[:, -1] * (1.0 if V[1, -1] < 0 else -1.0)
        done = float(new @ up) > np.cos(np.radians(0.01))
        up = new
        if done:
            break
    d = np.abs(n @ up)
    used = int(((d > c_in) | (d < s_in)).sum())
    # the vertical must be determined: a floor (or table) seen, or walls of two orientations;
    # one wall alone leaves it free to turn in the wall's plane (two equal top eigenvalues)
    if used < 50 or used < min_support * len(n) or w[-1] - w[-2] < 0.05 * used:
        return None
    return up
