"""Parts whose features lie on a line parallel to their rotation axis: the rotation is not
observable from the features (Kabsch holds it near the previous frame's), the positions on the arc
carry it — such a part is reported position-only, fitted and matched on positions."""

from __future__ import annotations

import math

import numpy as np

from kinograph.eval.metrics import map_parts
from kinograph.kinematics import se3
from kinograph.types import PoseTrack
from kinograph.vision.config import VisionConfig
from kinograph.vision.evaluate import track_error
from kinograph.vision.pipeline import Part, line_direction, rotation_unobservable

HINGE = np.array([0.3, 0.0, 2.4])  # a vertical hinge (camera y axis) at this point
T = 60


def _angles():
    return np.radians(45.0) * np.clip(np.linspace(-0.2, 1.2, T), 0, 1)


def _truth() -> PoseTrack:
    """The door body: rotation about the hinge, the body frame = camera0 at frame 0."""
    q = se3.axis_angle_quat(np.array([0.0, 1.0, 0.0]), _angles())
    p = HINGE - se3.rotate(q, np.broadcast_to(HINGE, (T, 3)))
    return PoseTrack(p, q, None, None, "door")


def _part(points: np.ndarray, rotation_seen: float, seed: int = 0) -> Part:
    """A perceived part: the reference point (centroid) moves exactly with the door (plus 3 mm
    noise); its orientation shows only ``rotation_seen`` of the door's rotation."""
    rng = np.random.default_rng(seed)
    truth = _truth()
    c = points.mean(axis=0)
    pos = truth.positions + se3.rotate(truth.orientations, np.broadcast_to(c, (T, 3))) + rng.normal(0, 0.003, (T, 3))
    q = se3.axis_angle_quat(np.array([0.0, 1.0, 0.0]), rotation_seen * _angles())
    tr = PoseTrack(pos, q, np.arange(T) / 30.0, None, "part1", "camera0")
    return Part("part1", 1, tr, len(points), T, 0.002, 0.3, 0.4, points)


def _line(direction, length=0.4, centre=(-0.2, 0.1, 2.2), n=12) -> np.ndarray:
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    s = np.linspace(-length / 2, length / 2, n)
    rng = np.random.default_rng(3)
    return np.asarray(centre) + s[:, None] * d + rng.normal(0, 0.005, (n, 3))


def test_a_line_of_features_along_the_hinge_is_reported_position_only():
    cfg = VisionConfig()
    pts = _line([0.0, 1.0, 0.1])  # a handle parallel to the hinge
    d, spread = line_direction(pts)
    assert spread < cfg.line_width and abs(d[1]) > 0.99
    part = _part(pts, rotation_seen=0.2)
    assert rotation_unobservable(part, cfg)
    # scored on positions the part matches the door; with its orientation it did not
    err_full = track_error(part.track, _truth())
    assert math.degrees(err_full.rotation_median) > 10
    pos_only = PoseTrack(part.track.positions, None, part.track.timestamps, part.track.valid, "part1")
    err = track_error(pos_only, _truth())
    assert err.translation_median < 0.01 and math.isnan(err.rotation_median)
    m = map_parts({"part1": pos_only}, {"door": _truth()})
    assert m.mapping == {"part1": "door"}
    assert m.errors[0]["rotation_deg_median"] is None  # JSON-safe
    assert map_parts({"part1": part.track}, {"door": _truth()}).mapping == {}


def test_features_spread_over_the_door_or_across_the_hinge_keep_their_orientation():
    cfg = VisionConfig()
    rng = np.random.default_rng(5)
    plane = np.c_[rng.uniform(-0.4, 0.0, 20), rng.uniform(-0.3, 0.3, 20), np.full(20, 2.3)]
    assert not rotation_unobservable(_part(plane, rotation_seen=1.0), cfg)
    across = _line([1.0, 0.0, 0.0], length=0.3)  # a horizontal handle on a vertical hinge
    assert not rotation_unobservable(_part(across, rotation_seen=1.0), cfg)
    # a line along the hinge whose orientation did turn with the arc keeps it
    assert not rotation_unobservable(_part(_line([0.0, 1.0, 0.1]), rotation_seen=1.0), cfg)
    # switched off, the line along the hinge keeps its orientation too
    assert not rotation_unobservable(_part(_line([0.0, 1.0, 0.1]), 0.3), VisionConfig(line_width=0.0))


def test_outputs_of_a_position_only_part():
    """perception.json, the trajectory plot and the learned graph take a position-only part."""
    import json

    from kinograph.fusion import fuse
    from kinograph.vision.clustering import Clustering
    from kinograph.vision.overlay import trajectory_plot
    from kinograph.vision.pipeline import Perception, perception_to_dict
    from kinograph.vision.tracking import Trajectories

    part = _part(_line([0.0, 1.0, 0.1]), rotation_seen=0.2)
    tr = part.track
    from dataclasses import replace

    part = replace(part, track=PoseTrack(tr.positions, None, tr.timestamps, tr.valid, "part1", "camera0"))
    world = PoseTrack(np.zeros((T, 3)), np.tile([0, 0, 0, 1.0], (T, 1)), tr.timestamps, None, "world", "camera0")
    empty = Trajectories(np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros((0, 3), np.float32),
                         np.zeros((0, 2), np.float32), T, 0)
    per = Perception([part], world, 0, [], empty, Clustering(np.zeros(0, np.int64), np.arange(T), np.zeros(0, np.int64)),
                     T, {}, {})
    doc = perception_to_dict(per)
    assert doc["parts"][0]["track"]["orientations"] is None
    json.dumps(doc, allow_nan=False)
    img = trajectory_plot(per)
    assert img.ndim == 3 and img.shape[2] == 3
    from kinograph.cli.learn import position_only_lines

    (line,) = position_only_lines(per)
    assert line.startswith("part1: position-only")
    assert position_only_lines(replace(per, parts=[replace(part, track=tr)])) == []
    g = fuse({"world": world, "part1": part.track}, "The door swings open.").graph
    (j,) = g.joints
    assert j.type == "revolute"
    a = np.asarray(j.axis) / np.linalg.norm(j.axis)
    assert abs(a[1]) > math.cos(math.radians(5))  # the hinge, from the positions alone
