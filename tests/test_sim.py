"""Simulated demonstrations: small renders of a built-in, an MJCF and a URDF fixture; tags,
ground truth, projection, determinism, bad input."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from kinograph.errors import InputError
from kinograph.io.demo import Demo
from kinograph.kinematics import se3
from kinograph.sim import builtin_names, simulate

FIX = Path(__file__).parent / "fixtures" / "sim"


@pytest.fixture(scope="module")
def door_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "door"
    res = simulate("door", out, seed=3, frames=10, width=160, height=120)
    return res, Demo.open(out)


@pytest.fixture(scope="module")
def drawer_hd(tmp_path_factory):
    """Two-part drawer at 640x480, few frames, for tag detection and pose accuracy."""
    out = tmp_path_factory.mktemp("sim") / "drawer"
    simulate("drawer", out, seed=5, frames=6, width=640, height=480, clutter=2)
    return Demo.open(out)


def test_builtin_small_render(door_demo):
    res, demo = door_demo
    assert res.n_frames == 10 and demo.n_frames == 10
    assert demo.camera.width == 160 and demo.camera.height == 120
    assert len(demo.captions) == 5 and all(c.strip() for c in demo.captions)
    gt = demo.groundtruth
    assert gt.object == "door" and list(gt.parts) == ["door"] and gt.n_parts == 1
    (j,) = gt.joints
    assert j.parent == "world" and j.child == "door" and j.type == "revolute"
    assert np.isclose(np.linalg.norm(j.axis), 1.0)
    assert j.range[1] - j.range[0] > np.radians(55)  # the door swings visibly
    f = demo.read_frame(0)
    assert f.rgb.shape == (120, 160, 3) and f.depth.shape == (120, 160) and f.tag_mask.shape == (120, 160)
    assert (f.depth > 0).mean() > 0.6
    assert 0.4 < np.median(f.depth[f.depth > 0]) < 4.6
    # rgb varies over the sequence (the door moves)
    a, b = demo.read_frame(0).rgb.astype(int), demo.read_frame(demo.n_frames // 2).rgb.astype(int)
    assert np.abs(a - b).mean() > 1.0


def test_mujoco_camera_axes_to_opencv(door_demo):
    """MuJoCo cameras look down -z with y up; ground truth uses OpenCV axes (y down, z forward).
    The door hinge is vertical in the world; with the camera pitched down by the elevation el,
    world up is (0, -cos el, -sin el) in the OpenCV camera frame. The hinge is in front (z > 0)."""
    _, demo = door_demo
    gt = demo.groundtruth
    j = gt.joints[0]
    el = np.radians(gt.info["scene"]["elevation_deg"])
    up_cv = np.array([0.0, -np.cos(el), -np.sin(el)])
    assert abs(j.axis @ up_cv) > 0.999
    assert j.origin[2] > 0.5
    # the door's top edge is above its bottom in the image: project two hinge-line points
    p0 = j.origin
    p1 = j.origin + 0.5 * np.sign(j.axis @ up_cv) * j.axis  # 0.5 m further up the hinge
    assert demo.camera.project(p1)[1] < demo.camera.project(p0)[1]


def _detect(rgb):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(d, p)
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    return {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}


def _tag_pose_rgbd(frame, cam, corners, size):
    """Tag pose from RGB-D: plane fit to the depth inside the tag, corner rays cut with it, Kabsch."""
    mask = np.zeros(frame.depth.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(corners).astype(np.int32), 1)
    vv, uu = np.nonzero((mask > 0) & (frame.depth > 0))
    P = cam.backproject(uu, vv, frame.depth[vv, uu])
    c = P.mean(0)
    n = np.linalg.svd(P - c)[2][2]
    rays = cam.backproject(corners[:, 0], corners[:, 1], np.ones(4))
    X = rays * ((n @ c) / (rays @ n))[:, None]
    h = size / 2
    model = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    R, t = se3.kabsch(model, X)
    return t, R


def test_tags_detected_and_pose_matches_groundtruth(drawer_hd):
    demo = drawer_hd
    gt = demo.groundtruth
    assert gt.n_parts == 2 and {t.part for t in gt.tags} == {"top_drawer", "bottom_drawer"}
    checked = 0
    for i in (0, demo.n_frames - 1):
        f = demo.read_frame(i)
        found = _detect(f.rgb)
        for tag in gt.tags:
            if tag.id not in found:
                continue
            p_gt, q_gt = gt.tag_pose(tag.id, i)
            t, R = _tag_pose_rgbd(f, demo.camera, found[tag.id], tag.size)
            err_p = np.linalg.norm(t - p_gt)
            err_r = np.degrees(se3.quat_angle(se3.matrix_to_quat(R), q_gt))
            assert err_p < 0.005, (tag.id, i, err_p)
            assert err_r < 2.0, (tag.id, i, err_r)
            # the mask covers the detected tag
            cu, cv_ = found[tag.id].mean(0)
            assert f.tag_mask[int(round(cv_)), int(round(cu))]
            checked += 1
    f0 = _detect(demo.read_frame(0).rgb)
    assert {t.id for t in gt.tags} <= set(f0), "every tag is visible in the first frame"
    assert checked >= 3


def test_groundtruth_point_projects_onto_part(drawer_hd):
    """A point on each part (its tag centre, in the part frame) projected through camera.json at
    the part's ground-truth pose lands where the rendered depth equals the point's depth."""
    demo = drawer_hd
    gt = demo.groundtruth
    cam = demo.camera
    for i in (0, demo.n_frames // 2, demo.n_frames - 1):
        f = demo.read_frame(i)
        for tag in gt.tags:
            p, q = gt.part_pose(tag.part, i)
            X = p + se3.rotate(q, tag.position)
            u, v = cam.project(X)
            ui, vi = int(round(u)), int(round(v))
            assert 0 <= ui < cam.width and 0 <= vi < cam.height
            win = f.depth[vi - 3:vi + 4, ui - 3:ui + 4]
            z = np.median(win[win > 0])
            assert abs(z - X[2]) < 0.03, (tag.part, i, z, X[2])


def test_moving_part_moves_in_groundtruth(drawer_hd):
    gt = drawer_hd.groundtruth
    moved = [np.linalg.norm(tr.positions - tr.positions[0], axis=1).max() for tr in gt.parts.values()]
    assert max(moved) > 0.1  # at least one drawer is out by > 10 cm within 6 frames
    for j in gt.joints:
        assert j.type == "prismatic"
        # a prismatic part's displacement is along the joint axis
        tr = gt.parts[j.child]
        d = tr.positions - tr.positions[0]
        if np.linalg.norm(d, axis=1).max() > 0.05:
            k = np.argmax(np.linalg.norm(d, axis=1))
            assert abs(abs(d[k] @ j.axis) - np.linalg.norm(d[k])) < 1e-3
            assert np.isclose(abs(j.q[k] - j.q[0]), np.linalg.norm(d[k]), atol=1e-3)


def test_same_seed_byte_identical(tmp_path):
    a = simulate("drawer", tmp_path / "a", seed=7, frames=3, width=96, height=72)
    b = simulate("drawer", tmp_path / "b", seed=7, frames=3, width=96, height=72)
    c = simulate("drawer", tmp_path / "c", seed=8, frames=3, width=96, height=72)
    del a, b, c
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) == 3 * 3 + 3
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    assert (tmp_path / "a" / "rgb" / "000000.png").read_bytes() != (tmp_path / "c" / "rgb" / "000000.png").read_bytes()


def test_mjcf_fixture(tmp_path):
    simulate(FIX / "cabinet.xml", tmp_path / "cab", seed=0, frames=10, width=160, height=120)
    demo = Demo.open(tmp_path / "cab")
    gt = demo.groundtruth
    assert sorted(gt.parts) == ["cab_door", "cab_drawer"]
    types = {j.child: j.type for j in gt.joints}
    assert types == {"cab_door": "revolute", "cab_drawer": "prismatic"}
    door = next(j for j in gt.joints if j.child == "cab_door")
    assert door.range[1] > np.radians(60)  # 90 % of the 80 degree range
    assert len(demo.captions) == 5
    assert demo.read_frame(3).depth.max() > 0


def test_urdf_fixture(tmp_path):
    simulate(FIX / "box_lid.urdf", tmp_path / "lid", seed=1, frames=10, width=160, height=120)
    gt = Demo.open(tmp_path / "lid").groundtruth
    (j,) = gt.joints
    assert j.child == "lid" and j.type == "revolute" and j.parent == "world"
    assert j.range[1] == pytest.approx(0.9 * 1.3, rel=1e-3)
    # the lid rotates about a horizontal axis: the part's orientation changes by the joint angle
    tr = gt.parts["lid"]
    k = int(np.nanargmax(j.q))
    assert se3.quat_angle(tr.orientations[0], tr.orientations[k]) == pytest.approx(j.q[k] - j.q[0], abs=1e-4)


def test_depth_decoding_matches_mujoco_renderer():
    """Our one-pass depth read-back equals mujoco.Renderer's depth mode."""
    import mujoco

    from kinograph.sim.core import _seeds, load_object
    from kinograph.sim.motion import plan
    from kinograph.sim.render import Simulation
    from kinograph.sim.scene import Knobs, build_stage

    r = _seeds(0)
    obj = load_object("drawer", r[0])
    tl = plan(obj.actions, r[1], obj.initial)
    st = build_stage(obj, Knobs(hand=False), r[2], 128, 96, tl)
    sim = Simulation(obj, st, tl, 2, 30.0, Knobs(), r[3])
    mujoco.mj_kinematics(st.model, st.data)
    mujoco.mj_camlight(st.model, st.data)
    _, z, _ = sim._render()
    sim.close()
    ren = mujoco.Renderer(st.model, 96, 128)
    ren.enable_depth_rendering()
    ren.update_scene(st.data, camera=st.cam_id)
    ref = ren.render()
    ren.close()
    ok = z > 0
    assert ok.mean() > 0.95
    assert np.abs(z[ok] - ref[ok]).max() < 1e-3


def test_unknown_object_lists_builtins(tmp_path):
    with pytest.raises(InputError) as e:
        simulate("toaster", tmp_path / "x")
    msg = str(e.value)
    assert "\n" not in msg and all(n in msg for n in builtin_names())


@pytest.mark.parametrize("name,match", [("broken.xml", "cannot parse"), ("no_joints.xml", "no movable joint")])
def test_bad_model_files(tmp_path, name, match):
    with pytest.raises(InputError, match=match) as e:
        simulate(FIX / name, tmp_path / "x")
    assert "\n" not in str(e.value) and str(e.value).startswith(str(FIX / name))
    assert not (tmp_path / "x").exists()


def test_missing_model_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        simulate(tmp_path / "nope.urdf", tmp_path / "x")


def test_non_empty_out_refused_and_force(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        simulate("door", out, frames=2, width=32, height=24)
    assert (out / "keep.txt").exists()
    simulate("door", out, frames=2, width=32, height=24, force=True)
    assert not (out / "keep.txt").exists() and (out / "camera.json").exists()


def test_crash_leaves_no_half_demo(tmp_path, monkeypatch):
    from kinograph.sim import render

    orig = render.Simulation.frames

    def boom(self):
        for k, item in enumerate(orig(self)):
            if k == 2:
                raise RuntimeError("simulated crash")
            yield item

    monkeypatch.setattr(render.Simulation, "frames", boom)
    with pytest.raises(RuntimeError):
        simulate("door", tmp_path / "o", frames=5, width=32, height=24)
    assert not (tmp_path / "o").exists()
    assert not [p for p in tmp_path.iterdir()]


def test_unknown_knob(tmp_path):
    with pytest.raises(InputError, match="unknown knob"):
        simulate("door", tmp_path / "o", frames=2, width=32, height=24, sparkle=3)


def test_knobs_change_output(tmp_path):
    simulate("drawer", tmp_path / "clean", seed=2, frames=2, width=96, height=72, depth_noise=0, depth_holes=False,
             depth_quantize=False, rgb_noise=0, hand=False, tags=False, clutter=0)
    d = Demo.open(tmp_path / "clean")
    gt = d.groundtruth
    assert gt.tags == [] and not gt.info["hand"]
    f = d.read_frame(0)
    assert not f.tag_mask.any()
    assert (f.depth > 0).mean() > 0.99  # no holes
    assert json.loads((tmp_path / "clean" / "groundtruth.json").read_text())["knobs"]["clutter"] == 0


def test_camera_motion_knob(tmp_path, drawer_hd):
    """``camera_motion``: the camera sways (here 8° of pan), frame 0 and the ground truth (in the
    first image's camera frame) are unchanged, the images move, and the tag mask follows the
    moving camera (it covers the tags detected in a swayed frame)."""
    moved = tmp_path / "moved"
    simulate("drawer", moved, seed=5, frames=6, width=640, height=480, clutter=2, camera_motion=8.0)
    a, b = drawer_hd, Demo.open(moved)
    assert np.array_equal(a.read_frame(0).rgb, b.read_frame(0).rgb)
    for name, tr in a.groundtruth.parts.items():
        np.testing.assert_allclose(b.groundtruth.parts[name].positions, tr.positions, atol=1e-9)
        np.testing.assert_allclose(b.groundtruth.parts[name].orientations, tr.orientations, atol=1e-9)
    f_static, f = a.read_frame(1), b.read_frame(1)  # sin(2π · 0.2): 7.6° of pan
    assert np.abs(f.rgb.astype(int) - f_static.rgb).mean() > 10
    found = _detect(f.rgb)
    assert found, "a tag is visible in the swayed frame"
    for corners in found.values():
        cu, cv_ = corners.mean(0)
        assert f.tag_mask[int(round(cv_)), int(round(cu))]
    with pytest.raises(InputError, match="camera_motion"):
        simulate("drawer", tmp_path / "bad", frames=2, width=32, height=24, camera_motion=-1.0)


def test_texture_poor_knob_paints_in_a_mid_tone_and_keeps_the_scene(tmp_path):
    """``texture_poor=false`` repaints the black monitor plastic in a mid grey (black paint would
    stay black) and changes nothing else: same view, shape and motion as the default scene."""
    kw = dict(seed=4, frames=2, width=160, height=120, rgb_noise=0)
    simulate("monitor", tmp_path / "poor", **kw)
    simulate("monitor", tmp_path / "painted", texture_poor=False, **kw)
    a, b = Demo.open(tmp_path / "poor"), Demo.open(tmp_path / "painted")
    for name, track in a.groundtruth.parts.items():
        assert np.allclose(track.positions, b.groundtruth.parts[name].positions)
    ga, gb = (cv2.cvtColor(d.read_frame(0).rgb, cv2.COLOR_RGB2GRAY) for d in (a, b))
    dark = ga < 20  # the monitor's black plastic (and its shadows)
    assert dark.mean() > 0.02
    assert np.median(gb[dark]) > np.median(ga[dark]) + 40
    assert np.abs(gb[~dark].astype(int) - ga[~dark]).mean() < 10


def test_sigterm_leaves_no_half_demo(tmp_path):
    """SIGTERM (``timeout``, a job scheduler) during a render: one line, exit 143, and the atomic
    writer's temporary directory is removed as on Ctrl-C."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "x"
    proc = subprocess.Popen([sys.executable, "-m", "kinograph", "simulate", "door", "--frames", "5000", "--width", "48",
                             "--height", "36", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    deadline = time.time() + 60
    while not any(tmp_path.iterdir()) and time.time() < deadline:  # rendering into a temporary directory
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip() == "kinograph: terminated (SIGTERM); outputs in progress were removed, earlier ones kept"
    assert list(tmp_path.iterdir()) == []
