"""URDF export of a kinematic graph.

Every link frame is, at the first frame (all joint values 0), a pure translation of the graph's frame
(the camera frame of the first image) to a point on its joint's axis; so each joint's ``<origin>`` has
rpy = 0 and its ``<axis>`` is the learned axis itself. A part's tracked pose is its link frame followed
by the translation back by that link's origin (``link_frames`` returns those origins). Limits are the
observed range. Every link carries a small inertial so that MuJoCo (and any simulator) accepts it.
"""

from __future__ import annotations

import re
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from kinograph.io.atomic import write_text
from kinograph.types import KinematicGraph

_URDF_TYPE = {"revolute": "revolute", "prismatic": "prismatic", "rigid": "fixed"}


def _name(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", s) or "part"


def fixed_point(x: float, digits: int = 6) -> str:
    """Fixed-point text of ``x`` without a negative zero (-0.000000 → 0.000000)."""
    text = f"{x:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def link_names(graph: KinematicGraph, labels: dict[str, str] | None = None) -> dict[str, str]:
    """The URDF link name of every part: its label when given (the caption's noun for it, 'seat'),
    else its name ('part1'), as a valid name (characters other than [A-Za-z0-9_] become '_') made
    unique in graph order (a clash gets _2, _3, ...)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for p in graph.parts:
        base = _name((labels or {}).get(p, p))
        name, i = base, 2
        while name in used:
            name, i = f"{base}_{i}", i + 1
        used.add(name)
        out[p] = name
    return out


def link_frames(graph: KinematicGraph) -> dict[str, np.ndarray]:
    """World position (graph frame, first frame) of every link's origin. Roots sit at the origin."""
    origin = {p: np.zeros(3) for p in graph.parts}
    for j in graph.joints:  # joints are listed parent-before-child (breadth-first)
        origin[j.child] = np.asarray(j.origin, float) if j.type != "rigid" else origin[j.parent].copy()
    return origin


def graph_to_urdf(graph: KinematicGraph, name: str = "kinograph_object", labels: dict[str, str] | None = None) -> str:
    """URDF text of ``graph``; links named by :func:`link_names` (``labels``: part -> name), joints
    ``<parent link>__<child link>``."""
    frames = link_frames(graph)
    links = link_names(graph, labels)
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(_name(name))}>"]
    lines.append('  <mujoco><compiler discardvisual="false" fusestatic="false" balanceinertia="true"/></mujoco>')
    for p in graph.parts:
        lines += [
            f"  <link name={quoteattr(links[p])}>",
            "    <inertial>",
            '      <origin xyz="0 0 0" rpy="0 0 0"/>',
            '      <mass value="0.1"/>',
            '      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>',
            "    </inertial>",
            "  </link>",
        ]
    for j in graph.joints:
        kind = _URDF_TYPE[j.type]
        xyz = frames[j.child] - frames[j.parent]
        lines.append(f"  <joint name={quoteattr(links[j.parent] + '__' + links[j.child])} type={quoteattr(kind)}>")
        lines.append(f"    <parent link={quoteattr(links[j.parent])}/>")
        lines.append(f"    <child link={quoteattr(links[j.child])}/>")
        lines.append(f'    <origin xyz="{fixed_point(xyz[0])} {fixed_point(xyz[1])} {fixed_point(xyz[2])}" rpy="0 0 0"/>')
        if kind != "fixed":
            a = np.asarray(j.axis, float)
            # the URDF's zero configuration is the first frame's pose: the limits always hold it
            # (the range spans the inlier frames, which need not include the first: a simulator
            # would otherwise start in a limit violation)
            lo, hi = min(float(j.range[0]), 0.0), max(float(j.range[1]), 0.0)
            lines.append(f'    <axis xyz="{fixed_point(a[0], 9)} {fixed_point(a[1], 9)} {fixed_point(a[2], 9)}"/>')
            lines.append(f'    <limit lower="{fixed_point(lo)}" upper="{fixed_point(hi)}" effort="10" velocity="1"/>')
        lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(path: str | Path, graph: KinematicGraph, name: str = "kinograph_object",
               labels: dict[str, str] | None = None) -> None:
    write_text(path, graph_to_urdf(graph, name, labels))
