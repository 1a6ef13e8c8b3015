"""Pictures of what the vision pipeline found: a contact sheet of frames with the features
coloured by cluster, an optional overlay video, and a plot of the part trajectories (drawn with
OpenCV; no plotting library needed)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from kinograph.io.atomic import write_bytes

PALETTE = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240),
           (240, 50, 230), (210, 245, 60), (250, 190, 190), (0, 128, 128)]
"""RGB colours of part1, part2, … (background grey, rejected clusters white, unclustered black)."""


def _colours(perception) -> dict[int, tuple[int, int, int]]:
    col: dict[int, tuple[int, int, int]] = {perception.background_cluster: (150, 150, 150)}
    for r in perception.rejected:
        col[r.cluster] = (255, 255, 255)
    for i, p in enumerate(perception.parts):
        col[p.cluster] = PALETTE[i % len(PALETTE)]
    return col


def draw_frame(rgb: np.ndarray, perception, index: int) -> np.ndarray:
    """The frame with each feature observed in it drawn in its cluster's colour, and a legend."""
    img = rgb.copy()
    tr = perception.trajectories
    start = tr.frame_start
    a, b = start[index], start[index + 1]
    col = _colours(perception)
    labels = perception.clustering.labels
    for tid, uv in zip(tr.track[a:b], tr.uv[a:b]):
        lab = int(labels[tid])
        c = col.get(lab, (0, 0, 0)) if lab >= 0 else (0, 0, 0)
        r = 2 if lab < 0 or lab == perception.background_cluster else 4
        cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), r, c, -1, lineType=cv2.LINE_AA)
    y = 18
    cv2.putText(img, f"frame {index}", (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    for i, p in enumerate(perception.parts):
        y += 18
        cv2.putText(img, p.name, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, PALETTE[i % len(PALETTE)], 2, cv2.LINE_AA)
    return img


def contact_sheet(demo, perception, n: int = 6, width: int = 320) -> np.ndarray:
    """(rows·h, 3·width, 3) RGB image: ``n`` evenly spaced frames, features coloured by cluster."""
    T = perception.n_frames
    idx = np.unique(np.linspace(0, T - 1, n).round().astype(int))
    tiles = []
    for i in idx:
        f = demo.read_frame(int(i))
        img = draw_frame(f.rgb, perception, int(i))
        h = int(round(img.shape[0] * width / img.shape[1]))
        tiles.append(cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA))
    cols = 3
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[k : k + cols]) for k in range(0, len(tiles), cols)]
    return np.vstack(rows)


def trajectory_plot(perception, size: tuple[int, int] = (900, 600)) -> np.ndarray:
    """RGB plot: for each part, x, y, z of its reference point (m, camera0) and its rotation
    angle (deg) against the frame index."""
    W, H = size
    img = np.full((H, W, 3), 255, np.uint8)
    T = max(perception.n_frames, 2)
    panels = ["x [m]", "y [m]", "z [m]", "rotation [deg]"]
    ph = (H - 40) // 4
    left, right = 70, W - 20
    for k, name in enumerate(panels):
        top = 20 + k * ph
        bot = top + ph - 25
        series = []
        for i, p in enumerate(perception.parts):
            tr = p.track
            if k < 3:
                val = tr.positions[:, k]
            else:
                q = tr.orientations
                if q is None:  # a position-only part: its rotation was not observable
                    val = np.full(len(tr.positions), np.nan)
                else:
                    val = np.degrees(2 * np.arccos(np.clip(np.abs(q[:, 3]), 0, 1)))
            series.append((np.where(tr.valid, val, np.nan), PALETTE[i % len(PALETTE)]))
        allv = np.concatenate([s[0] for s in series]) if series else np.array([0.0])
        allv = allv[np.isfinite(allv)]
        lo, hi = (float(allv.min()), float(allv.max())) if len(allv) else (0.0, 1.0)
        if hi - lo < 1e-6:
            lo, hi = lo - 0.5, hi + 0.5
        cv2.rectangle(img, (left, top), (right, bot), (0, 0, 0), 1)
        cv2.putText(img, name, (5, top + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{hi:.2f}", (5, top + 28), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (80, 80, 80), 1, cv2.LINE_AA)
        cv2.putText(img, f"{lo:.2f}", (5, bot), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (80, 80, 80), 1, cv2.LINE_AA)
        for val, c in series:
            x = left + (right - left) * np.arange(len(val)) / (T - 1)
            y = bot - (bot - top) * (val - lo) / (hi - lo)
            ok = np.isfinite(y)
            for j in range(1, len(val)):
                if ok[j] and ok[j - 1]:
                    cv2.line(img, (int(x[j - 1]), int(y[j - 1])), (int(x[j]), int(y[j])), c, 2, cv2.LINE_AA)
    cv2.putText(img, "frame", (W // 2, H - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _png(img_rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_overlays(out: Path, demo, perception, video: bool = False) -> list[str]:
    """Write ``clusters.png`` (contact sheet), ``trajectories.png`` and, with ``video``,
    ``overlay.mp4`` (every frame, streamed) into directory ``out``. Returns the file names."""
    out = Path(out)
    names = ["clusters.png", "trajectories.png"]
    write_bytes(out / "clusters.png", _png(contact_sheet(demo, perception)))
    write_bytes(out / "trajectories.png", _png(trajectory_plot(perception)))
    if video:
        cam = demo.camera
        path = out / "overlay.mp4"
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(cam.fps), (cam.width, cam.height))
        if vw.isOpened():
            for f in demo.frames(stop=perception.n_frames):
                vw.write(cv2.cvtColor(draw_frame(f.rgb, perception, f.index), cv2.COLOR_RGB2BGR))
            vw.release()
            names.append("overlay.mp4")
    return names
