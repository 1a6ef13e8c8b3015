"""Typed values that cross stage boundaries.

Units: metres and radians. Quaternions (x, y, z, w). Joint types: ``rigid``, ``prismatic``,
``revolute``. A ``frame`` string says which frame the numbers are in; the pipeline uses
``"camera0"`` = the camera frame of the first image (OpenCV axes: x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PoseTrack:
    """A sequence of n poses of one part (or of one part relative to another).

    positions:    (n, 3) metres. Rows where ``valid`` is False are ignored (may be NaN).
    orientations: (n, 4) unit quaternions (x, y, z, w), or None for position-only tracks.
    timestamps:   (n,) seconds, or None.
    valid:        (n,) bool; False where the part was unseen in that frame.
    """

    positions: np.ndarray
    orientations: np.ndarray | None = None
    timestamps: np.ndarray | None = None
    valid: np.ndarray | None = None
    name: str = ""
    frame: str = ""

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        object.__setattr__(self, "positions", p)
        n = len(p)
        if self.orientations is not None:
            q = np.asarray(self.orientations, dtype=float).reshape(-1, 4)
            if len(q) != n:
                raise ValueError(f"orientations has {len(q)} rows, positions {n}")
            object.__setattr__(self, "orientations", q)
        if self.timestamps is not None:
            t = np.asarray(self.timestamps, dtype=float).reshape(-1)
            if len(t) != n:
                raise ValueError(f"timestamps has {len(t)} rows, positions {n}")
            object.__setattr__(self, "timestamps", t)
        v = np.ones(n, dtype=bool) if self.valid is None else np.asarray(self.valid, dtype=bool)
        if len(v) != n:
            raise ValueError(f"valid has {len(v)} rows, positions {n}")
        object.__setattr__(self, "valid", v)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def has_orientation(self) -> bool:
        return self.orientations is not None

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    def compact(self) -> "PoseTrack":
        """The same track with the invalid frames dropped."""
        if self.valid.all():
            return self
        m = self.valid
        return PoseTrack(
            self.positions[m],
            None if self.orientations is None else self.orientations[m],
            None if self.timestamps is None else self.timestamps[m],
            None,
            self.name,
            self.frame,
        )

    def relative_to(self, base: "PoseTrack") -> "PoseTrack":
        """This track expressed in the moving frame of ``base`` (frame by frame: inv(base) * self).

        Both must have the same length. If ``base`` has no orientation, only its position is
        subtracted (a translation-only frame).
        """
        if len(base) != len(self):
            raise ValueError(f"tracks differ in length: {len(base)} vs {len(self)}")
        from kinograph.kinematics import se3

        valid = self.valid & base.valid
        if base.orientations is None:
            p = self.positions - base.positions
            q = self.orientations
        else:
            qs = self.orientations if self.orientations is not None else np.tile([0, 0, 0, 1.0], (len(self), 1))
            p, q = se3.relative(base.positions, base.orientations, self.positions, qs)
            if self.orientations is None:
                q = None  # position of self in base's frame; self's own orientation unknown
        return PoseTrack(p, q, self.timestamps, valid, f"{self.name}|{base.name}", base.name)

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "PoseTrack":
        """Apply a rigid change of world frame x' = R x + t to every pose."""
        from kinograph.kinematics import se3

        p = self.positions @ np.asarray(R).T + np.asarray(t)
        q = None
        if self.orientations is not None:
            qR = se3.matrix_to_quat(R)
            q = se3.quat_multiply(np.broadcast_to(qR, self.orientations.shape), self.orientations)
        return PoseTrack(p, q, self.timestamps, self.valid, self.name, self.frame)


@dataclass(frozen=True)
class Joint:
    """One edge of a kinematic graph: the motion of ``child`` relative to ``parent``.

    axis:   unit vector (prismatic: direction of travel; revolute: rotation axis; rigid: zeros).
    origin: a point (prismatic: position at q=0; revolute: a point on the axis; rigid: offset).
    range:  (q_min, q_max) observed, metres (prismatic) or radians (revolute); (0, 0) for rigid.
    q:      (n,) per-frame joint value (NaN where unobserved).
    bic / log_likelihood: every candidate model's score, keyed by type name.
    evidence: which evidence decided the type: "vision", "language" or "both".
    params: model-specific extras (e.g. revolute radius, rigid offset orientation).
    """

    parent: str
    child: str
    type: str
    axis: np.ndarray
    origin: np.ndarray
    range: tuple[float, float]
    q: np.ndarray
    bic: dict[str, float] = field(default_factory=dict)
    log_likelihood: dict[str, float] = field(default_factory=dict)
    evidence: str = "vision"
    params: dict[str, Any] = field(default_factory=dict)

    def to_dict(self, with_q: bool = True) -> dict[str, Any]:
        d: dict[str, Any] = {
            "parent": self.parent,
            "child": self.child,
            "type": self.type,
            "axis": [float(x) for x in self.axis],
            "origin": [float(x) for x in self.origin],
            "range": [float(self.range[0]), float(self.range[1])],
            "bic": {k: float(v) for k, v in self.bic.items()},
            "log_likelihood": {k: float(v) for k, v in self.log_likelihood.items()},
            "evidence": self.evidence,
        }
        d["params"] = {k: _jsonable(v) for k, v in self.params.items()}
        if with_q:
            d["q"] = [None if not np.isfinite(x) else float(x) for x in self.q]
        return d


@dataclass(frozen=True)
class KinematicGraph:
    """Parts (vertices) and joints (a spanning tree of edges). ``frame`` names the frame of
    every axis and origin (``"camera0"`` for learned demos, ``"input"`` for track files)."""

    parts: list[str]
    joints: list[Joint]
    frame: str = "input"

    def to_dict(self, with_q: bool = True) -> dict[str, Any]:
        return {
            "frame": self.frame,
            "parts": list(self.parts),
            "joints": [j.to_dict(with_q) for j in self.joints],
        }


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v
