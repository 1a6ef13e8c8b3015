"""overlay.png: the first frame with each part's features in its colour and each joint axis drawn."""

from __future__ import annotations

import cv2
import numpy as np

from kinograph.types import KinematicGraph


def _project(camera, X: np.ndarray) -> tuple[int, int] | None:
    uv = camera.project(X)
    if not np.all(np.isfinite(uv)):
        return None  # behind the camera
    return int(round(uv[0])), int(round(uv[1]))


def overlay_image(demo, perception, graph: KinematicGraph, axis_length: float = 0.25) -> np.ndarray:
    """RGB image (H, W, 3). Revolute axes are drawn as a line through the axis point with a ring,
    prismatic axes as an arrow from the joint origin in the direction of travel."""
    from kinograph.vision.overlay import PALETTE, draw_frame

    img = draw_frame(demo.read_frame(0).rgb, perception, 0)
    colour = {p.name: PALETTE[i % len(PALETTE)] for i, p in enumerate(perception.parts)}
    cam = demo.camera
    for j in graph.joints:
        if j.type == "rigid":
            continue
        c = colour.get(j.child, (255, 255, 255))
        o = np.asarray(j.origin, float)
        a = np.asarray(j.axis, float)
        if j.type == "revolute":
            p0, p1 = _project(cam, o - axis_length * a), _project(cam, o + axis_length * a)
            if p0 and p1:
                cv2.line(img, p0, p1, (0, 0, 0), 5, cv2.LINE_AA)
                cv2.line(img, p0, p1, c, 2, cv2.LINE_AA)
            po = _project(cam, o)
            if po:
                cv2.circle(img, po, 7, c, 2, cv2.LINE_AA)
        else:
            p0, p1 = _project(cam, o), _project(cam, o + axis_length * a)
            if p0 and p1:
                cv2.arrowedLine(img, p0, p1, (0, 0, 0), 5, cv2.LINE_AA, tipLength=0.2)
                cv2.arrowedLine(img, p0, p1, c, 2, cv2.LINE_AA, tipLength=0.2)
        anchor = _project(cam, o)
        if anchor:
            cv2.putText(img, f"{j.child}: {j.type}", (anchor[0] + 8, anchor[1] - 8), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, c, 1, cv2.LINE_AA)
    return img


def overlay_png(demo, perception, graph: KinematicGraph) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(overlay_image(demo, perception, graph), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
