"""A learned graph beside a demo's ground truth: which learned part is which true part, and per true
joint the learned type and axis error. Used by ``kinograph demo`` and ``kinograph learn`` summaries."""

from __future__ import annotations

from dataclasses import dataclass

from kinograph.eval.metrics import WORLD, axis_angle_deg, map_parts
from kinograph.types import KinematicGraph


@dataclass(frozen=True)
class JointComparison:
    truth_parent: str
    truth_child: str
    truth_type: str
    learned_parent: str | None
    learned_child: str | None
    learned_type: str | None
    axis_error_deg: float | None  # angle between axis lines (sign-free), when both are non-rigid


def part_mapping(perception, groundtruth) -> dict[str, str]:
    """learned part → true part (``world`` ↔ ``world``), by motion, with the benchmark's thresholds."""
    parts = {p.name: p.track for p in perception.parts}
    return {WORLD: WORLD, **map_parts(parts, groundtruth.parts).mapping}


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
