"""The scene's vertical as a joint-axis prior: held-axis model variants (kinematics.models) and the
estimate of the vertical from a depth image (vision.gravity)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinograph.io.demo import Camera
from kinograph.kinematics import FitConfig, fit_all, fit_model, se3
from kinograph.kinematics.synthetic import make_track
from kinograph.vision.gravity import estimate_up


def angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def _up_at(axis, rng, relation, tilt_deg=0.0):
    """An 'up' parallel / perpendicular to ``axis`` (or tilted from it), off by ``tilt_deg``."""
    e1, e2 = se3.perpendicular_basis(axis)
    up = {"parallel": axis, "perpendicular": e1,
          "oblique": np.cos(np.radians(35)) * axis + np.sin(np.radians(35)) * e1}[relation]
    return tuple(se3.normalize(up + np.radians(tilt_deg) * e2))


@pytest.mark.parametrize("type,extent", [("revolute", np.radians(12)), ("prismatic", 0.08)])
@pytest.mark.parametrize("relation", ["parallel", "perpendicular"])
def test_held_axis_wins_on_short_motions_and_is_closer(type, extent, relation):
    free_err, held_err, variants = [], [], []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        track, truth = make_track(type, 120, rng=rng, extent=extent, noise_pos=0.005, noise_rot=0.02)
        up = _up_at(truth.axis, rng, relation, tilt_deg=0.3)
        free = fit_all(track, FitConfig()).models[type]
        held = fit_all(track, FitConfig(up=up)).models[type]
        free_err.append(angle_deg(free.axis, truth.axis))
        held_err.append(angle_deg(held.axis, truth.axis))
        variants.append(held.params["axis_variant"])
    assert variants.count(relation) >= 10
    if relation == "parallel":  # the axis is the vertical (0.3° off)
        assert np.median(held_err) < 0.6 * np.median(free_err)
        assert max(held_err) < 1.0
    else:  # one of the axis' two degrees of freedom is held
        assert np.median(held_err) < 0.8 * np.median(free_err)


@pytest.mark.parametrize("type", ["revolute", "prismatic"])
def test_oblique_axis_stays_free_and_unbiased(type):
    for seed in range(6):
        rng = np.random.default_rng(seed)
        track, truth = make_track(type, 150, rng=rng, noise_pos=0.004, noise_rot=0.02)
        up = _up_at(truth.axis, rng, "oblique")
        a = fit_all(track, FitConfig()).models[type]
        b = fit_all(track, FitConfig(up=up)).models[type]
        assert b.params["axis_variant"] == "free"
        np.testing.assert_allclose(a.axis, b.axis, atol=1e-9)


def test_held_variants_pay_fewer_parameters():
    rng = np.random.default_rng(3)
    track, truth = make_track("revolute", 100, rng=rng, extent=np.radians(40))
    par = fit_model(track, "revolute", FitConfig(up=tuple(truth.axis)))
    free = fit_model(track, "revolute", FitConfig())
    assert par.params["axis_variant"] == "parallel" and free.params["axis_variant"] == "free"
    assert (free.k, par.k) == (11, 9)  # 9 and 7, plus the rest-at-limits prior's two weights
    assert angle_deg(par.axis, truth.axis) < 1e-9  # held exactly


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), type=st.sampled_from(["prismatic", "revolute"]),
       relation=st.sampled_from(["parallel", "perpendicular"]))
def test_held_fit_invariant_under_rigid_change_of_world_frame(seed, type, relation):
    rng = np.random.default_rng(seed)
    track, truth = make_track(type, 120, rng=rng, extent=0.15 if type == "prismatic" else np.radians(20),
                              noise_pos=0.003)
    up = np.array(_up_at(truth.axis, rng, relation))
    R = se3.random_rotation(rng)
    t = rng.uniform(-2, 2, size=3)
    a = fit_all(track, FitConfig(up=tuple(up))).models[type]
    b = fit_all(track.transformed(R, t), FitConfig(up=tuple(R @ up))).models[type]
    assert a.params["axis_variant"] == b.params["axis_variant"]
    assert angle_deg(R @ a.axis, b.axis) < 0.5


# ----------------------------------------------------------------------------------------------
# the vertical from depth
CAM = Camera(width=320, height=240, fx=260.0, fy=260.0, cx=159.5, cy=119.5)


def room_depth(pitch_deg, roll_deg=0.0, noise=0.004, seed=0):
    """Depth of a floor (y = 1.3 m below the camera) and a back wall 3.5 m ahead, seen by a camera
    pitched down by ``pitch_deg``; returns (depth, up in camera coordinates)."""
    p, r = -np.radians(pitch_deg), np.radians(roll_deg)
    # world: x right, y down, z forward (level camera); camera = world rotated by pitch then roll
    Rp = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rr = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    R = Rp @ Rr  # camera -> world
    v, u = np.mgrid[0:CAM.height, 0:CAM.width].astype(float)
    rays = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], -1)  # z = 1
    d = rays @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = np.where(d[..., 1] > 1e-6, 1.3 / d[..., 1], np.inf)
        s_wall = np.where(d[..., 2] > 1e-6, 3.5 / d[..., 2], np.inf)
    z = np.minimum(s_floor, s_wall)  # ray parameter = depth along the camera's z (rays have z = 1)
    z = z + np.random.default_rng(seed).normal(scale=noise, size=z.shape) * z * z
    z[~np.isfinite(z) | (z > 8.0)] = 0.0
    up_cam = R.T @ np.array([0.0, -1.0, 0.0])
    return z.astype(np.float32), up_cam


@pytest.mark.parametrize("pitch", [12.0, 20.0, 35.0])
def test_vertical_from_floor_and_wall(pitch):
    depth, truth = room_depth(pitch, roll_deg=4.0)
    up = estimate_up(depth, CAM)
    assert up is not None
    assert angle_deg(up, truth) < 0.5 and float(up @ truth) > 0


def test_no_vertical_looking_steeply_down():
    # beyond 45° of pitch the floor's normals start as "walls": undetermined, axes stay free
    depth, _ = room_depth(60.0)
    assert estimate_up(depth, CAM) is None


def test_no_vertical_from_one_wall():
    depth, _ = room_depth(-20.0)  # looking up at the back wall: no floor in view
    assert estimate_up(depth, CAM) is None


def test_no_vertical_without_planar_structure():
    rng = np.random.default_rng(0)
    depth = rng.uniform(1.0, 4.0, size=(CAM.height, CAM.width)).astype(np.float32)  # no surfaces
    assert estimate_up(depth, CAM) is None
    assert estimate_up(np.zeros((CAM.height, CAM.width), np.float32), CAM) is None


# ----------------------------------------------------------------------------------------------
# real recorded tracks: the logs' frame has z up (door hinges ≈ ±z, drawers and the dishwasher
# hinge horizontal)
def test_real_logs_with_the_vertical_known():
    from kinograph.eval.real_tracks import real_logs
    from kinograph.io.tracks import read_track

    correct, door_dev_free, door_dev_held = 0, [], []
    logs = real_logs(labelled_only=True)
    z = np.array([0.0, 0.0, 1.0])
    for log in logs:
        track = read_track(log.path)
        held = fit_all(track, FitConfig(up=tuple(z))).best
        correct += held.type == log.label
        if log.folder in ("cabinet_one", "mechanisms_iros_2010/left_door", "mechanisms_iros_2010/right_door"):
            door_dev_held.append(angle_deg(held.axis, z))
            door_dev_free.append(angle_deg(fit_all(track, FitConfig()).best.axis, z))
    # 51/52 with free axes; drawer_one/007 then turns into a 2.3 m-radius arc by 0.7 BIC
    assert correct >= len(logs) - 2
    assert np.median(door_dev_held) < 0.5 < 1.5 < np.median(door_dev_free)


def test_cli_up_option(cli):
    from kinograph.eval.real_tracks import data_root

    door = data_root() / "cabinet_one" / "005.log"
    code, out, err = cli(["fit", "--json", "--up", "0,0,2", str(door)])
    assert code == 0, err
    d = __import__("json").loads(out)[0]
    assert d["axis_variant"] == "parallel" and abs(abs(d["axis"][2]) - 1.0) < 1e-9
    code, _, err = cli(["fit", "--up", "0,0", str(door)])
    assert code == 2 and "--up: expected three numbers X,Y,Z" in err
    code, _, err = cli(["fit", "--up", "0,0,0", str(door)])
    assert code == 2 and "--up: expected a non-zero vector" in err


@pytest.mark.parametrize("full_pose", [True, False])
def test_motionless_tracks_stay_rigid_with_the_vertical_known(full_pose):
    # σ-matched noise: a held axis must not turn a track that free axes call rigid into a joint
    # (models._moves keeps the held variants off tracks whose range is inside the noise)
    cfg = FitConfig(sigma_pos=0.01, sigma_rot=0.05)
    rigid_free = rigid_held = 0
    for seed in range(20):
        track, _ = make_track("rigid", 100, rng=np.random.default_rng(seed), noise_pos=0.01, noise_rot=0.05,
                              full_pose=full_pose)
        free = fit_all(track, cfg).best.type == "rigid"
        held = fit_all(track, FitConfig(sigma_pos=0.01, sigma_rot=0.05, up=(0.0, 0.0, 1.0))).best.type == "rigid"
        assert held or not free, seed
        rigid_free += free
        rigid_held += held
    assert rigid_held >= rigid_free >= 19
