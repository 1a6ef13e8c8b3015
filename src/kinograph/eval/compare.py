"""A learned graph beside a demo's ground truth: which learned part is which true part, and per true
joint the learned type and axis error. Used by ``kinograph demo`` and ``kinograph learn`` summaries."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinograph.types import KinematicGraph
from kinograph.vision.evaluate import match_parts


@dataclass(frozen=True)
class JointComparison:
    truth_parent: str
    truth_child: str
    truth_type: str
    learned_parent: str | None
    learned_child: str | None
    learned_type: str | None
    axis_error_deg: float | None  # angle between axis lines (sign-free), when both are non-rigid


def part_mapping(perception, groundtruth, max_translation: float = 0.05) -> dict[str, str]:
    """learned part → true part (``world`` ↔ ``world``), by motion; poor matches are left out."""
    mapping = {"world": "world"}
    parts = {p.name: p.track for p in perception.parts}
    for m in match_parts(parts, groundtruth.parts):
        if np.isfinite(m.translation_median) and m.translation_median <= max_translation:
            mapping[m.part] = m.truth
    return mapping


def axis_angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))))))


def compare(graph: KinematicGraph, perception, groundtruth) -> list[JointComparison]:
    mapping = part_mapping(perception, groundtruth)
    learned = {}
    for j in graph.joints:
        a, b = mapping.get(j.parent), mapping.get(j.child)
        if a and b:
            learned[frozenset((a, b))] = j
    out = []
    for t in groundtruth.joints:
        j = learned.get(frozenset((t.parent, t.child)))
        err = None
        if j is not None and j.type != "rigid" and t.type != "rigid":
            err = axis_angle_deg(j.axis, t.axis)
        out.append(
            JointComparison(
                t.parent, t.child, t.type,
                None if j is None else j.parent, None if j is None else j.child,
                None if j is None else j.type, err,
            )
        )
    return out
