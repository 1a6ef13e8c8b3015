"""Contact sheet: a grid of frames of a demo (colour with the tag mask outlined, and depth)."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np

from kinograph.io.atomic import write_bytes
from kinograph.io.demo import Demo


def depth_colour(depth: np.ndarray, z_max: float = 4.5) -> np.ndarray:
    """Depth metres -> RGB (turbo colour map), holes black."""
    import cv2

    d = np.clip(depth / z_max, 0, 1)
    img = cv2.applyColorMap((d * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1].copy()
    img[depth <= 0] = 0
    return img


def contact_sheet(demo_dir: str | os.PathLike, out_png: str | os.PathLike, n: int = 6, thumb_width: int = 320,
                  with_depth: bool = True, title: str | None = None) -> Path:
    """Write a PNG with ``n`` evenly spaced frames (colour row, depth row) and the first caption."""
    import cv2

    demo = Demo.open(demo_dir)
    idx = np.unique(np.linspace(0, demo.n_frames - 1, min(n, demo.n_frames)).round().astype(int))
    cam = demo.camera
    tw = int(thumb_width)
    th = int(round(cam.height * tw / cam.width))
    cols, drows = [], []
    for i in idx:
        f = demo.read_frame(int(i))
        rgb = f.rgb.copy()
        if f.tag_mask is not None and f.tag_mask.any():
            cnts, _ = cv2.findContours(f.tag_mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(rgb, cnts, -1, (255, 0, 255), max(1, cam.width // 320))
        rgb = cv2.resize(rgb, (tw, th), interpolation=cv2.INTER_AREA)
        cv2.putText(rgb, f"{i}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(rgb, f"{i}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        cols.append(rgb)
        drows.append(cv2.resize(depth_colour(f.depth), (tw, th), interpolation=cv2.INTER_NEAREST))
    grid = np.hstack(cols)
    if with_depth:
        grid = np.vstack([grid, np.hstack(drows)])
    gt = demo.groundtruth
    head = title or (gt.object if gt is not None else demo.path.name)
    if gt is not None:
        head += "  (" + ", ".join(f"{j.child}: {j.type}" for j in gt.joints) + ")"
    lines = [head] + textwrap.wrap(demo.captions[0], width=max(40, grid.shape[1] // 9)) if demo.captions else [head]
    band = np.full((22 * len(lines) + 8, grid.shape[1], 3), 255, np.uint8)
    for k, ln in enumerate(lines):
        cv2.putText(band, ln, (6, 20 + 22 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    sheet = np.vstack([band, grid])
    ok, buf = cv2.imencode(".png", sheet[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    out = Path(out_png)
    write_bytes(out, buf.tobytes())
    return out
