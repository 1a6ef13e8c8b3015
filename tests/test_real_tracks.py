"""Real recorded trajectories (bundled copy of ../shared/data/real-tracks, BSD licence beside it).

Every labelled log must be classified as its folder's mechanism type with the default settings.
"""

import numpy as np
import pytest

from kinograph.eval.real_tracks import real_logs
from kinograph.io.tracks import read_track
from kinograph.kinematics import fit_all

# Known hard case, kept visible rather than tuned away: the gripper drifts 3 cm sideways over the
# last half of the pull and then slides 5 cm off the handle, so the path is a 0.94 m-radius arc to
# within 6 mm — geometrically the same as microwave2.log (a real door, r = 0.92 m). No setting of
# σ classifies both right; see the issue note and `kinograph bench fit`.
KNOWN_MISSES = {"drawer_one/004.log"}

LOGS = real_logs(labelled_only=True)


def test_all_labelled_logs_present():
    assert len(LOGS) == 52
    assert {log.label for log in LOGS} == {"prismatic", "revolute"}


@pytest.mark.parametrize("log", [log for log in LOGS if log.name not in KNOWN_MISSES], ids=lambda l: l.name)
def test_real_log_type(log):
    sel = fit_all(read_track(log.path))
    assert sel.best.type == log.label, {k: round(m.bic, 1) for k, m in sel.models.items()}


@pytest.mark.xfail(strict=True, reason="position-only path indistinguishable from a 0.94 m door arc")
@pytest.mark.parametrize("name", sorted(KNOWN_MISSES))
def test_known_hard_case(name):
    log = next(log for log in LOGS if log.name == name)
    assert fit_all(read_track(log.path)).best.type == log.label


def test_real_door_parameters_are_plausible():
    """Cabinet doors: hinge radius 0.3–0.45 m, opened 60–120°, axis near-perpendicular to the motion plane."""
    for log in [log for log in LOGS if log.folder == "cabinet_one"]:
        track = read_track(log.path)
        m = fit_all(track).best
        assert 0.3 < m.params["radius"] < 0.45
        assert 60 < np.degrees(m.range[1] - m.range[0]) < 120
        d = track.positions - track.positions.mean(axis=0)
        assert np.max(np.abs(d @ m.axis)) < 0.03  # the motion stays in the plane normal to the axis


def test_kitchen_full_pose_logs_fit():
    kitchen = [log for log in real_logs() if log.folder == "kitchen"]
    assert len(kitchen) == 23
    types = [fit_all(read_track(log.path)).best.type for log in kitchen]
    assert "rigid" not in types  # every one of them is furniture being opened
