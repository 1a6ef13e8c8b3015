"""Joint models and model selection on synthetic tracks (σ = 5 mm, 20 % outliers)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinograph.kinematics import FitConfig, fit_all, fit_model, se3
from kinograph.kinematics.synthetic import make_track
from kinograph.types import PoseTrack

CFG = FitConfig(sigma_pos=0.005, sigma_rot=0.02)  # the synthetic sensor's noise
SEEDS = range(20)


def axis_error_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def run(type, full_pose, extent=None, radius=0.8):
    correct, errors = 0, []
    for seed in SEEDS:
        track, truth = make_track(
            type, 200, rng=np.random.default_rng(seed), noise_pos=0.005, noise_rot=0.02,
            outlier_ratio=0.2, extent=extent, radius=radius, full_pose=full_pose,
        )
        sel = fit_all(track, CFG)
        correct += sel.best.type == type
        if type != "rigid":
            errors.append(axis_error_deg(sel.models[type].axis, truth.axis))
    return correct, np.array(errors)


@pytest.mark.parametrize("full_pose", [False, True])
def test_revolute_90_degrees(full_pose):
    correct, err = run("revolute", full_pose, extent=np.radians(90))
    assert correct == len(SEEDS)
    assert err.max() < 1.0


@pytest.mark.parametrize("full_pose", [False, True])
def test_prismatic(full_pose):
    correct, err = run("prismatic", full_pose, extent=0.4)
    # BIC is a statistical test: at 5 mm noise one seed in twenty may prefer a huge-radius arc
    assert correct >= len(SEEDS) - 1
    assert err.max() < 0.5


def test_short_arc_full_pose():
    correct, err = run("revolute", True, extent=np.radians(15))
    assert correct == len(SEEDS)
    assert np.median(err) < 1.0


def test_short_arc_position_only():
    # 15° of a 0.8 m radius: the arc deviates 7 mm from its chord, barely above the 5 mm noise;
    # some seeds are undecidable even for the true circle, so we ask for 90 %.
    correct, _ = run("revolute", False, extent=np.radians(15))
    assert correct >= 18


@pytest.mark.parametrize("full_pose", [False, True])
def test_rigid_with_outliers(full_pose):
    correct, _ = run("rigid", full_pose)
    assert correct == len(SEEDS)


def test_motionless_track_is_rigid():
    track, _ = make_track("rigid", 50, rng=np.random.default_rng(1), noise_pos=0.0, noise_rot=0.0)
    assert fit_all(track).best.type == "rigid"


def test_parameters_and_prediction():
    track, truth = make_track("revolute", 300, rng=np.random.default_rng(3), noise_pos=0.002, noise_rot=0.01,
                              extent=np.radians(80), radius=0.5)
    m = fit_model(track, "revolute", FitConfig(sigma_pos=0.002, sigma_rot=0.01))
    # origin is on the axis: distance of the true centre from the fitted axis line
    d = truth.origin - m.origin
    d = d - np.dot(d, m.axis) * m.axis
    assert np.linalg.norm(d) < 0.01
    assert abs(m.params["radius"] - 0.5) < 0.01
    assert abs(np.degrees(m.range[1] - m.range[0]) - 80) < 3
    assert m.q[0] == 0.0
    p, q = m.predict(m.q)
    assert np.median(np.linalg.norm(p - track.positions, axis=1)) < 0.005
    assert np.median(se3.quat_angle(q, track.orientations)) < 0.03
    # 6 + axis direction (2) + a point on it (2) − … as counted by the model; the rest-at-limits
    # latent prior adds its two free weights to the moving models
    assert m.k == 11 and fit_model(track, "prismatic").k == 9 and fit_model(track, "rigid").k == 6
    plain = FitConfig(rest_at_limits=False)
    assert fit_model(track, "revolute", plain).k == 9 and fit_model(track, "prismatic", plain).k == 7
    assert np.isclose(m.bic, -2 * m.log_likelihood + m.k * np.log(m.n))


def test_prismatic_axis_points_along_motion():
    track, truth = make_track("prismatic", 200, rng=np.random.default_rng(5), extent=0.3)
    m = fit_model(track, "prismatic")
    assert np.dot(m.axis, truth.axis) > 0.99  # same sign: q grows as the part moves out
    assert m.range[0] <= 0.01 and abs(m.range[1] - 0.3) < 0.02


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    type=st.sampled_from(["prismatic", "revolute"]),
    full_pose=st.booleans(),
)
def test_invariant_under_rigid_change_of_world_frame(seed, type, full_pose):
    rng = np.random.default_rng(seed)
    track, _ = make_track(type, 150, rng=rng, noise_pos=0.003, outlier_ratio=0.1, full_pose=full_pose)
    R = se3.random_rotation(rng)
    t = rng.uniform(-2, 2, size=3)
    a = fit_all(track, CFG)
    b = fit_all(track.transformed(R, t), CFG)
    assert a.best.type == b.best.type == type
    assert axis_error_deg(R @ a.best.axis, b.best.axis) < 0.5
    assert np.dot(R @ a.best.axis, b.best.axis) > 0  # the sign convention is frame-independent too
    if type == "revolute":
        d = (R @ a.best.origin + t) - b.best.origin
        d = d - np.dot(d, b.best.axis) * b.best.axis
        assert np.linalg.norm(d) < 0.01


@pytest.mark.parametrize("noise", [0.002, 0.005])
@pytest.mark.parametrize("full_pose", [True, False])
def test_motionless_track_is_rigid_when_noise_is_below_sigma(noise, full_pose):
    # default σ (1 cm, 0.05 rad) above the track's noise: a 1-DOF model's range shrinks inside the
    # noise, and the exact marginal along its motion then gives it nothing for projecting the noise
    # onto its axis (with the former capped range cost: 10/20 and 2/20 rigid with full poses)
    for seed in range(20):
        track, _ = make_track("rigid", 100, rng=np.random.default_rng(seed), noise_pos=noise, noise_rot=0.02,
                              full_pose=full_pose)
        assert fit_all(track, FitConfig()).best.type == "rigid", seed


def test_a_joint_that_moves_briefly_and_rests_at_its_limit_is_not_rigid():
    """A backrest reclined in 5 of 40 poses and then held (each pose measured anew while its seat
    swivels): under a latent q uniform over the range every resting pose pays for a motion it is
    not making, and rigid-plus-outliers wins; with the joint at rest at its limits, revolute."""
    rng = np.random.default_rng(0)
    ang = np.r_[np.zeros(1), np.linspace(0.05, 0.25, 5), np.full(34, 0.26)]
    n = len(ang)
    pivot, c = np.array([0.0, 0.15, 2.2]), np.array([0.0, -0.1, 2.2])
    q = se3.axis_angle_quat(np.array([1.0, 0.0, 0.0]), ang)
    p = pivot + se3.rotate(q, np.broadcast_to(c - pivot, (n, 3))) + rng.normal(0, 0.002, (n, 3))
    q = se3.quat_multiply(q, se3.axis_angle_quat(se3.normalize(rng.normal(size=(n, 3))), rng.normal(0, 0.01, n)))
    track = PoseTrack(p, q, np.arange(n) / 30.0)
    sel = fit_all(track, FitConfig(thin=False))
    assert sel.best.type == "revolute"
    w_transit, w_lo, w_hi = sel.best.params["rest_weights"]
    assert w_hi > 0.7 and w_transit < 0.3  # mostly at rest at the far end of the range
    assert fit_all(track, FitConfig(thin=False, rest_at_limits=False)).best.type == "rigid"


@pytest.mark.parametrize("kwargs, needle", [
    ({"sigma_pos": 0}, "sigma_pos must be a positive number"),
    ({"sigma_pos": float("nan")}, "sigma_pos"),
    ({"sigma_rot": -1.0}, "sigma_rot"),
    ({"n_hypotheses": 0}, "n_hypotheses must be an integer >= 1"),
    ({"outlier_extent": 0.0}, "outlier_extent"),
    ({"up": (0, 0, 0)}, "up must be a non-zero vector"),
    ({"up": (0, 1)}, "up must be a non-zero vector"),
])
def test_fit_config_refuses_bad_settings(kwargs, needle):
    from kinograph.errors import InputError
    from kinograph.kinematics import FitConfig

    with pytest.raises(InputError, match=needle):
        FitConfig(**kwargs)


def test_the_api_names_bad_arguments():
    from kinograph.errors import InputError
    from kinograph.kinematics import fit_all, select_structure
    from kinograph.types import PoseTrack

    p = np.c_[np.linspace(0, 0.3, 20), np.zeros(20), np.zeros(20)]
    with pytest.raises(InputError, match="expected a kinograph.types.PoseTrack"):
        fit_all(p)
    with pytest.raises(InputError, match="types must be some of"):
        fit_all(PoseTrack(p), types=())
    q = np.tile([0, 0, 0, 1.0], (20, 1))
    q[3] = 0
    with pytest.raises(InputError, match="pose 3 has a zero quaternion"):
        fit_all(PoseTrack(p, q))
    with pytest.raises(InputError, match="expected a dict of part name"):
        select_structure([PoseTrack(p), PoseTrack(p)])
    # non-unit quaternions are normalised, not fitted as they are
    q2 = np.tile([0, 0, 0, 2.0], (20, 1))
    assert fit_all(PoseTrack(p, q2)).best.type == "prismatic"


def test_an_outlier_on_the_line_does_not_stretch_the_range():
    """A stray pose that lands on a drawer's line past its end is an inlier by the likelihood but
    isolated in time; the reported range (the URDF's limits) ignores it (QA: 0–0.35 m reported
    as −0.10…0.35 m)."""
    from kinograph.kinematics.models import observed_range

    q = np.linspace(0.0, 0.35, 60)
    q[20] = -0.10  # a stray inlier
    assert observed_range(q, np.ones(60, bool)) == pytest.approx((0.0, 0.35))
    assert observed_range(q[:3], np.ones(3, bool)) == pytest.approx((0.0, q[2]))  # too few: the plain span
    rng = np.random.default_rng(4)
    P = np.c_[np.linspace(0, 0.35, 80), np.zeros(80), np.full(80, 1.5)] + rng.normal(0, 0.003, (80, 3))
    P[30] = [-0.10, 0.0, 1.5]  # on the line's extension, mid-motion
    fit = fit_all(PoseTrack(P)).best
    assert fit.type == "prismatic" and fit.range[0] > -0.02 and fit.range[1] == pytest.approx(0.35, abs=0.02)


@pytest.mark.parametrize("kind", ["prismatic", "revolute"])
def test_a_stray_first_pose_is_not_the_joints_zero(kind):
    """QA: a drawer whose first pose was 4.7 cm into its travel (displaced along the line, where the
    residual cannot see it) had its zero there: range −0.05…0.25 m for a 0…0.3 m drawer. A first
    pose more than 3 σ along the motion from the median of the first three inlier poses is not the zero."""
    rng = np.random.default_rng(0)
    s = np.r_[np.zeros(30), np.linspace(0, 1, 30), np.ones(30)]
    if kind == "prismatic":
        a = np.array([0.6, 0.8, 0.0])
        P = np.array([0.1, 0.2, 1.0]) + 0.3 * s[:, None] * a
        P[0] += 0.047 * a
        want, tol = 0.3, 0.01
    else:
        ang = np.radians(60) * s
        ang[0] += np.radians(9)
        P = np.c_[0.4 * np.cos(ang), 0.4 * np.sin(ang), np.full(len(s), 0.8)]
        want, tol = np.radians(60), np.radians(2)
    P = P + rng.normal(0, 0.002, P.shape)
    r = fit_all(PoseTrack(P)).best
    assert r.type == kind
    lo, hi = r.range
    assert abs(lo) < tol and abs(hi - want) < tol, r.range
    assert np.nanmedian(np.abs(r.q[1:30])) < tol


def test_an_outlier_pose_does_not_move_later_angles_to_another_branch():
    """QA (session 14): one glitch row on cabinet_one/001.log turned its 0…84° door into
    −24…329° (np.unwrap followed the outlier: out by more than π, back by less, every later angle
    moved by 2π) and then into 0…27° (the poses after it on the wrong branch became outliers)."""
    from kinograph.kinematics.models import unwrap_robust
    from kinograph.io.tracks import read_track
    from pathlib import Path

    q = np.radians([0.0, 10, 20, 205, 30, 40])
    assert np.degrees(np.unwrap(q))[-1] == pytest.approx(-320.0)  # the trap
    ok = np.array([1, 1, 1, 0, 1, 1], bool)
    assert np.degrees(unwrap_robust(q, ok)) == pytest.approx([0, 10, 20, -155, 30, 40])
    log = Path(__file__).resolve().parents[1] / "src/kinograph/data/real-tracks/cabinet_one/001.log"
    tr = read_track(log)
    P = tr.positions.copy()
    P[20] = [0.4, -0.3, 12.0]
    best = fit_all(PoseTrack(P)).best
    assert best.type == "revolute"
    assert np.degrees(best.range) == pytest.approx(np.degrees(fit_all(tr).best.range), abs=1.0)
