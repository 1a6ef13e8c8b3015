"""graph.json: parts, joints (parent, child, type, unit axis, origin, range, per-frame q, every model's
BIC, the evidence that decided the type), with the frame and conventions stated in the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from kinograph.io.atomic import write_text
from kinograph.types import KinematicGraph

CONVENTIONS = {
    "frame": "camera frame of the first image, OpenCV axes (x right, y down, z forward)",
    "units": "metres, radians",
    "quaternion_order": "x, y, z, w",
    "joint_types": ["rigid", "prismatic", "revolute"],
}


def graph_to_json(graph: KinematicGraph, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    d = graph.to_dict(with_q=True)
    d["conventions"] = dict(CONVENTIONS)
    if graph.frame != "camera0":
        d["conventions"]["frame"] = graph.frame
    if extra:
        d.update(extra)
    return d


def write_graph_json(path: str | Path, graph: KinematicGraph, extra: dict[str, Any] | None = None) -> None:
    write_text(path, json.dumps(graph_to_json(graph, extra), indent=2) + "\n")
