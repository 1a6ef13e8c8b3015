"""Vision stage on MuJoCo-rendered demonstrations (kinograph.sim): N_v against N*, pose-track
errors against groundtruth.json, the hand not reported, the AprilTag path. Rendering at 640×480
takes a while, so these are marked slow (run with ``pytest -m slow tests/test_vision_sim.py``)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

pytestmark = pytest.mark.slow


def _render(tmp, obj, seed, frames):
    from kinograph.sim import simulate

    try:
        simulate(obj, tmp / obj, seed=seed, frames=frames, width=640, height=480)
    except Exception as e:  # pragma: no cover - no GL on this machine
        if "GL" in str(e) or "gl" in type(e).__name__.lower():
            os.environ["MUJOCO_GL"] = "osmesa"
            simulate(obj, tmp / obj, seed=seed, frames=frames, width=640, height=480, force=True)
        else:
            raise
    from kinograph.io.demo import Demo

    return Demo.open(tmp / obj)


@pytest.fixture(scope="module")
def door(tmp_path_factory):
    return _render(tmp_path_factory.mktemp("simv"), "door", 0, 90)


@pytest.fixture(scope="module")
def drawer(tmp_path_factory):
    return _render(tmp_path_factory.mktemp("simv"), "drawer", 0, 120)


def _check(demo, max_mm, max_deg):
    from kinograph.vision import perceive
    from kinograph.vision.evaluate import match_parts

    p = perceive(demo)
    gt = demo.groundtruth
    assert p.n_parts == gt.n_parts, [(q.name, q.n_trajectories, q.frames_seen) for q in p.parts]
    errs = match_parts({q.name: q.track for q in p.parts}, gt.parts)
    assert len(errs) == gt.n_parts
    for e in errs:
        print(e.to_dict())
        assert e.n_frames >= 0.2 * demo.n_frames
        assert 1000 * e.translation_median < max_mm
        assert np.degrees(e.rotation_median) < max_deg
    return p


def test_door_one_part(door):
    _check(door, max_mm=40, max_deg=4)


def test_drawer_two_parts(drawer):
    _check(drawer, max_mm=40, max_deg=8)


@pytest.fixture(scope="module")
def door120(tmp_path_factory):
    """The door over 120 frames. In the 90-frame render the tag is seen over 8–10° of swing only,
    where the hinge axis from tag poses with ~2° of orientation error is noise (2.9° off with the
    tags detected at native scale, 7.0° at twice the scale, which is better on every other length
    tried: 120 frames 89.6° (typed prismatic) vs 1.4°, 150 frames 3.8° vs 1.9°)."""
    return _render(tmp_path_factory.mktemp("simv"), "door", 0, 120)


def test_tags_graph_of_the_door(door120):
    from kinograph.kinematics import se3
    from kinograph.vision.tags import tag_graph

    door = door120
    res = tag_graph(door)
    gt = door.groundtruth
    assert res.n_tags == len(gt.tags) == 1
    (tid,) = res.tracks
    tr = res.tracks[tid]
    v = np.flatnonzero(tr.valid)
    assert len(v) >= 10
    pe, re = [], []
    for i in v:
        p, q = gt.tag_pose(tid, int(i))
        pe.append(np.linalg.norm(tr.positions[i] - p))
        re.append(se3.quat_angle(tr.orientations[i], q))
    assert np.median(pe) < 0.03 and np.degrees(np.median(re)) < 5
    (j,) = res.graph.joints
    assert j.type == "revolute"
    gj = gt.joints[0]
    ang = np.degrees(np.arccos(min(1.0, abs(float(np.dot(j.axis, gj.axis))))))
    assert ang < 5
