"""overlay.png: a frame with each part's features in its colour and each joint axis drawn.

The frame is the first one in which the most parts are seen (frame 0 shows no feature of a part
first tracked later); each joint axis is drawn where it is in that frame: the graph's axis (camera0,
at the first frame the joint's two parts were seen together) carried along by its parent's motion
(the static scene's joints stay put; a backrest's hinge turns with the seat that swivelled).
"""

from __future__ import annotations

import cv2
import numpy as np

from kinograph.types import KinematicGraph


def _project(camera, X: np.ndarray) -> tuple[int, int] | None:
    uv = camera.project(X)
    if not np.all(np.isfinite(uv)):
        return None  # behind the camera
    return int(round(uv[0])), int(round(uv[1]))


def overlay_frame(perception) -> int:
    """The first frame in which the most parts are seen (0 when there is none)."""
    if not perception.parts:
        return 0
    seen = np.sum([p.track.valid for p in perception.parts], axis=0)
    return int(np.argmax(seen))


def axis_at(joint, tracks: dict, index: int, zero: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(origin, axis) of ``joint`` at frame ``index``: its graph origin and axis, which hold with
    its parent at its zero pose (``zero``: :func:`kinograph.kinematics.structure.zero_poses` of
    the graph), moved by the parent's motion from there. The graph's own when the parent is the
    static scene, unknown, position-only or unseen at ``index``."""
    from kinograph.kinematics import se3

    o, a = np.asarray(joint.origin, float), np.asarray(joint.axis, float)
    par = tracks.get(joint.parent)
    if par is None or zero is None or joint.parent not in zero or par.orientations is None or not par.valid[index]:
        return o, a
    # M = P(index) Z⁻¹, applied to the origin (a point) and the axis (a direction)
    ip, iq = se3.invert(*zero[joint.parent])
    mp, mq = se3.compose(par.positions[index], par.orientations[index], ip, iq)
    return mp + se3.rotate(mq, o), se3.rotate(mq, a)


def _free_spot(taken: list[tuple[int, int, int, int]], x: int, y: int, w: int, h: int, height: int) -> tuple[int, int]:
    """(x, y) moved down, a line at a time, until the text box misses every box already drawn."""
    for _ in range(20):
        box = (x, y - h, x + w, y + 4)
        if all(box[2] < b[0] or box[0] > b[2] or box[3] < b[1] or box[1] > b[3] for b in taken) or y + h + 4 > height:
            break
        y += h + 4
    taken.append((x, y - h, x + w, y + 4))
    return x, y


def overlay_image(demo, perception, graph: KinematicGraph, axis_length: float = 0.25,
                  labels: dict[str, str] | None = None) -> np.ndarray:
    """RGB image (H, W, 3). Revolute axes are drawn as a line through the axis point with a ring,
    prismatic axes as an arrow from the joint origin in the direction of travel; each is labelled
    ``part (noun): type`` (``labels``: part -> the caption's noun), labels kept from overlapping."""
    from kinograph.kinematics.structure import zero_poses
    from kinograph.vision.overlay import PALETTE, draw_frame

    index = overlay_frame(perception)
    img = draw_frame(demo.read_frame(index).rgb, perception, index)
    taken: list[tuple[int, int, int, int]] = []
    colour = {p.name: PALETTE[i % len(PALETTE)] for i, p in enumerate(perception.parts)}
    cam = demo.camera
    tracks = perception.tracks()
    edges = [(j.parent, j.child) for j in graph.joints]
    zero = zero_poses(edges, tracks) if all(p in tracks for e in edges for p in e) else None
    for j in graph.joints:
        if j.type == "rigid":
            continue
        c = colour.get(j.child, (255, 255, 255))
        o, a = axis_at(j, tracks, index, zero)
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
            noun = (labels or {}).get(j.child)
            text = f"{j.child}{f' ({noun})' if noun else ''}: {j.type}"
            (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
            x, y = _free_spot(taken, anchor[0] + 8, anchor[1] - 8, w, h, img.shape[0])
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
    return img


def overlay_png(demo, perception, graph: KinematicGraph, labels: dict[str, str] | None = None) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(overlay_image(demo, perception, graph, labels=labels), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
