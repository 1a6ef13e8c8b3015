"""The vision pipeline with depth bodies and latent chains on a rendered black monitor (MuJoCo):
the screen has no texture, its stand is never seen apart from it — the screen is tracked in the
depth images (kinograph.vision.depth), its stand inferred as the links of a serial chain
(kinograph.kinematics.chain), and `learn` finds all three joints."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from kinograph.eval.compare import compare
from kinograph.io.demo import Demo
from kinograph.pipeline import LearnOptions, learn
from kinograph.sim import simulate
from kinograph.vision import VisionConfig, perceive


@pytest.fixture(scope="module")
def monitor(tmp_path_factory):
    out = tmp_path_factory.mktemp("monitor") / "demo"
    simulate("monitor", out, seed=1, width=320, height=240)
    return Demo.open(out)


def test_features_alone_see_at_most_one_monitor_part(monitor):
    p = perceive(monitor, VisionConfig(depth_bodies=False))
    assert p.n_parts <= 1


def test_the_black_screen_is_tracked_in_depth_and_its_stand_inferred(monitor):
    p = perceive(monitor, VisionConfig())
    assert sorted(q.source for q in p.parts) == ["depth", "latent", "latent"], [(q.name, q.source) for q in p.parts]
    screen = next(q for q in p.parts if q.source == "depth")
    assert sorted(ty for _, _, ty in screen.chain_phases) == ["prismatic", "revolute", "revolute"]
    assert all(q.latent_of == screen.name for q in p.parts if q.source == "latent")


def test_learn_finds_the_base_swivel_the_neck_lift_and_the_screen_tilt(monitor):
    res = learn(monitor, monitor.captions[0], LearnOptions())
    comp = compare(res.graph, res.perception, monitor.groundtruth)
    assert len(comp) == 3
    for c in comp:
        assert c.learned_type == c.truth_type, comp
        assert c.axis_error_deg is not None and c.axis_error_deg < 5.0, comp
