"""Vision stage end to end on the analytic RGB-D renderer (no physics engine): parts found,
pose accuracy, hand rejection, depth holes, AprilTag poses, CLI errors."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from kinograph.kinematics import se3
from kinograph.types import PoseTrack
from kinograph.vision import VisionConfig, analyse, track_frames
from kinograph.vision import synthetic as S
from kinograph.vision.evaluate import match_parts
from kinograph.vision.geometry import Intrinsics
from kinograph.vision.tags import detect_tags, tag_pose

INTR = Intrinsics(262.5, 262.5, 159.5, 119.5, 320, 240)


def _truth(scene, groups, T):
    out = {}
    for g in groups:
        Rs, ts = zip(*(scene.group_pose(g, f) for f in range(T)))
        out[g] = PoseTrack(np.array(ts), se3.matrix_to_quat(np.array(Rs)), name=g)
    return out


def _run(scene, T, seed=0, holes=0.0):
    frames = S.frames(scene, T, np.random.default_rng(seed), hole_fraction=holes)
    traj, _, _ = track_frames(frames, INTR, VisionConfig())
    parts, _, _, rejected, _, _ = analyse(traj, VisionConfig())
    return parts, rejected


@pytest.fixture(scope="module")
def door_result():
    T = 70
    scene = S.door_scene(INTR, T, angle=1.0, hand=True)
    parts, rejected = _run(scene, T)
    return scene, T, parts, rejected


def test_door_is_one_part_and_the_hand_is_not(door_result):
    scene, T, parts, rejected = door_result
    assert len(parts) == 1, [(p.name, p.n_trajectories) for p in parts]
    (err,) = match_parts({p.name: p.track for p in parts}, _truth(scene, ["door"], T))
    assert err.n_frames >= 0.8 * T
    assert err.translation_median < 0.01  # 10 mm
    assert np.degrees(err.rotation_median) < 1.0
    # the door rotates by ~1 rad: the part's own track must show it
    assert parts[0].rotation == pytest.approx(1.0, abs=0.05)


def test_part_track_is_a_valid_posetrack_in_camera0(door_result):
    _, T, parts, _ = door_result
    tr = parts[0].track
    assert len(tr) == T and tr.frame == "camera0" and tr.orientations is not None
    v = tr.valid
    assert np.allclose(np.linalg.norm(tr.orientations[v], axis=1), 1.0)
    f0 = int(np.flatnonzero(v)[0])
    assert se3.quat_angle(tr.orientations[f0], np.array([0, 0, 0, 1.0])) < 1e-6  # identity at first view


def test_two_drawers_are_two_parts():
    T = 70
    scene = S.drawers_scene(INTR, T)
    parts, _ = _run(scene, T, seed=1)
    assert len(parts) == 2
    errs = match_parts({p.name: p.track for p in parts}, _truth(scene, ["drawer1", "drawer2"], T))
    assert {e.truth for e in errs} == {"drawer1", "drawer2"}
    for e in errs:
        assert e.translation_median < 0.01 and np.degrees(e.rotation_median) < 1.5


def test_thirty_percent_depth_holes_still_work():
    T = 70
    scene = S.door_scene(INTR, T, angle=1.0, hand=False)
    parts, _ = _run(scene, T, seed=2, holes=0.3)
    assert len(parts) == 1
    (err,) = match_parts({p.name: p.track for p in parts}, _truth(scene, ["door"], T))
    assert err.translation_median < 0.015 and np.degrees(err.rotation_median) < 2.0


def test_apriltag_pose_from_corners_and_depth_plane():
    size_total = 0.2
    img = S.apriltag_image(7, 120, 20)
    black = size_total * 120 / 160
    R = rot = S.rot_y(0.4) @ np.diag([1.0, -1.0, -1.0])  # facing the camera, turned 0.4 rad
    t = np.array([0.05, -0.02, 1.0])
    scene = S.Scene([S.Patch("wall", (4, 3), lambda f: (np.eye(3), np.array([0, 0, 2.0])), 1, "world"),
                     S.Patch("tag", (size_total, size_total), lambda f: (rot, t), 0, "tag", img)], INTR)
    rgb, depth, _ = scene.render(0)
    dets = detect_tags(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    assert [d.id for d in dets] == [7]
    p = tag_pose(dets[0], depth, INTR)
    assert p is not None and p.method == "depth-plane"
    assert np.linalg.norm(p.position - t) < 0.005
    assert np.degrees(se3.quat_angle(p.orientation, se3.matrix_to_quat(R))) < 2.0
    assert p.size == pytest.approx(black, rel=0.05)
    # without depth and with a known size: PnP fallback
    q = tag_pose(dets[0], None, INTR, size=black)
    assert q is not None and q.method == "pnp" and np.linalg.norm(q.position - t) < 0.01


def test_tag_finder_follows_a_moving_tag_in_windows():
    """Between full passes the finder only searches windows around followed tags; on a tag sliding
    across the image it finds exactly what full-frame detection finds, at the same corners."""
    from kinograph.vision.tags import TagFinder

    img = S.apriltag_image(7, 120, 20)
    rot = np.diag([1.0, -1.0, -1.0])
    scene = S.Scene([S.Patch("wall", (4, 3), lambda f: (np.eye(3), np.array([0, 0, 2.0])), 1, "world"),
                     S.Patch("tag", (0.2, 0.2), lambda f: (rot, np.array([-0.3 + 0.03 * f, 0.0, 1.2])), 0, "tag", img)], INTR)
    finder = TagFinder(full_every=5)
    for f in range(12):
        gray = cv2.cvtColor(scene.render(f)[0], cv2.COLOR_RGB2GRAY)
        got = finder(gray)
        full = detect_tags(gray, upsample=finder.upsample)
        assert [d.id for d in got] == [d.id for d in full] == [7]
        assert np.abs(got[0].corners - full[0].corners).max() < 0.5


def test_a_small_tag_is_found_on_the_enlarged_image():
    """A tag about 20 px across (2.5 px per cell) is decoded on the image enlarged twice, and its
    corners are mapped back to the image's pixels (within 0.5 px of the projected true corners)."""
    img = S.apriltag_image(7, 120, 20)
    rot = np.diag([1.0, -1.0, -1.0])
    t = np.array([0.02, 0.01, 2.4])
    scene = S.Scene([S.Patch("wall", (4, 3), lambda f: (np.eye(3), np.array([0, 0, 3.0])), 1, "world"),
                     S.Patch("tag", (0.2, 0.2), lambda f: (rot, t), 0, "tag", img)], INTR)
    gray = cv2.cvtColor(scene.render(0)[0], cv2.COLOR_RGB2GRAY)
    dets = detect_tags(gray, upsample=2)
    assert [d.id for d in dets] == [7]
    h = 0.2 * 120 / 160 / 2  # half the black square
    corners = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]]) @ rot.T + t
    px = np.column_stack([INTR.fx * corners[:, 0] / corners[:, 2] + INTR.cx, INTR.fy * corners[:, 1] / corners[:, 2] + INTR.cy])
    assert np.linalg.norm(px[0] - px[1]) < 26  # small: about 20 px
    assert np.abs(dets[0].corners - px).max() < 0.5


# ------------------------------------------------------------------------------------ the CLI
def _write_demo(path, T=50, scene_fn=S.door_scene):
    from kinograph.io.demo import Camera, DemoWriter

    cam = Camera(INTR.fx, INTR.fy, INTR.cx, INTR.cy, INTR.width, INTR.height, 0.001, 30.0)
    with DemoWriter(path, cam, with_mask=False) as w:
        for f in S.frames(scene_fn(INTR, T), T, np.random.default_rng(0)):
            w.add_frame(f.rgb, f.depth)
    return path


def _cli(*args):
    return subprocess.run([sys.executable, "-c", "from kinograph.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    return _write_demo(tmp_path_factory.mktemp("vision") / "door", T=50)


def test_cli_perceive_json_and_out(demo_dir, tmp_path):
    r = _cli("perceive", str(demo_dir), "--json", "--no-progress", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["n_parts"] == 1 and doc["frame"] == "camera0"
    part = doc["parts"][0]
    assert part["id"] == "part1" and part["n_trajectories"] > 5 and part["frames_seen"] > 30
    assert len(part["track"]["positions"]) == 50
    for name in ("clusters.png", "trajectories.png", "perception.json"):
        assert (tmp_path / "o" / name).stat().st_size > 1000


@pytest.mark.parametrize("damage", ["no-camera", "count-mismatch", "bad-png"])
def test_cli_bad_demos_give_one_line_and_exit_2(demo_dir, tmp_path, damage):
    import shutil

    d = tmp_path / "bad"
    shutil.copytree(demo_dir, d)
    if damage == "no-camera":
        (d / "camera.json").unlink()
    elif damage == "count-mismatch":
        (d / "depth" / "000049.png").unlink()
    else:
        (d / "rgb" / "000010.png").write_bytes(b"not a png")
    r = _cli("perceive", str(d), "--no-progress")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("kinograph: "), r.stderr
    assert "Traceback" not in r.stderr


def test_cli_help_texts():
    for cmd in (["perceive", "--help"], ["tags", "--help"], ["bench", "vision", "--help"]):
        r = _cli(*cmd)
        assert r.returncode == 0 and "Usage" in r.stdout


def test_a_slightly_moving_camera_is_compensated():
    T = 70
    base = S.door_scene(INTR, T, angle=1.0, hand=False)

    def cam(f):  # camera drifts 4 cm sideways and pans 2 degrees: every patch moves in the image
        s = f / (T - 1)
        return S.rot_y(np.radians(2.0) * s), np.array([0.04 * s, 0.01 * s, 0.0])

    def moved(pose_fn):
        def pose(f):
            R, t = pose_fn(f)
            Rc, tc = cam(f)
            return Rc @ R, Rc @ t + tc

        return pose

    scene = S.Scene([S.Patch(p.name, p.size, moved(p.pose), p.seed, p.group) for p in base.patches], INTR)
    parts, _ = _run(scene, T, seed=3)
    assert len(parts) == 1
    # ground truth relative to the world = the unmoved scene's door motion (camera0 = world)
    (err,) = match_parts({p.name: p.track for p in parts}, _truth(base, ["door"], T))
    assert err.translation_median < 0.015 and np.degrees(err.rotation_median) < 1.5


def test_cli_tags_graph_of_a_tagged_swinging_door(tmp_path):
    from kinograph.io.demo import Camera, DemoWriter

    T = 40
    img = S.apriltag_image(3, 120, 20)
    hinge = np.array([-0.3, 0.0, 1.6])
    face = np.diag([1.0, -1.0, -1.0])  # tag frame facing the camera

    def tag(f):
        R = S.rot_y(0.6 * f / (T - 1))
        return R @ face, hinge + R @ np.array([0.35, 0.0, 0.0])

    scene = S.Scene([S.Patch("wall", (4, 3), lambda f: (np.eye(3), np.array([0, 0, 2.2])), 1, "world"),
                     S.Patch("tag", (0.25, 0.25), tag, 0, "door", img)], INTR)
    cam = Camera(INTR.fx, INTR.fy, INTR.cx, INTR.cy, INTR.width, INTR.height, 0.001, 30.0)
    with DemoWriter(tmp_path / "d", cam, with_mask=False) as w:
        for f in S.frames(scene, T, np.random.default_rng(0), depth_noise=0.0005):
            w.add_frame(f.rgb, f.depth)
    r = _cli("tags", str(tmp_path / "d"), "--json", "--no-progress")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["n_tags"] == 1 and doc["tags"][0]["frames_seen"] >= 0.9 * T
    assert doc["coverage_warnings"] == []  # the tag is seen throughout
    (j,) = doc["graph"]["joints"]
    assert (j["parent"], j["child"], j["type"]) == ("world", "tag3", "revolute")
    assert abs(abs(j["axis"][1]) - 1.0) < 0.02  # vertical hinge (camera y axis)


def test_frames_larger_than_the_working_size_are_tracked_downscaled():
    """QA (session 14): the pixel settings were tuned at 640×480 and a 960×720 or 1280×720
    camera found no part. Frames larger than ``work_size`` are tracked downscaled; trajectories
    keep the input's pixel coordinates (the 3-D points project onto them) and the door is found
    as at the working size."""
    from kinograph.vision.tracking import scaled_camera, working_scale

    assert working_scale(1280, 720, (640, 480)) == 0.5 and working_scale(320, 240, (640, 480)) == 1.0
    assert working_scale(1280, 720, (0, 0)) == 1.0
    big = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    small = scaled_camera(big, 0.5)
    assert (small.width, small.height, small.fx, small.cx, small.cy) == (320, 240, 262.5, 159.5, 119.5)
    # an odd size rounds the working size: pixels map back with its own factors, on the same ray
    from kinograph.vision.tracking import FeatureTracker

    odd = Intrinsics(600.0, 600.0, 320.5, 240.5, 641, 481)
    tk = FeatureTracker(odd, VisionConfig())
    u = np.array([100.0, 200.0])
    X = tk.intr.backproject(u[0], u[1], 2.0)
    assert np.allclose(odd.project(X), (u + 0.5) * tk._to_input - 0.5, atol=1e-9)
    T = 50
    scene = S.door_scene(big, T, angle=1.0, hand=False)
    frames = S.frames(scene, T, np.random.default_rng(0))
    cfg = VisionConfig(work_size=(320, 240))
    traj, _, _ = track_frames(frames, big, cfg)
    assert traj.uv[:, 0].max() > 330  # input pixels, not working ones
    assert np.allclose(big.project(traj.xyz.astype(float)), traj.uv, atol=0.05)
    parts, _, _, _, _, _ = analyse(traj, cfg)
    assert len(parts) == 1
    (err,) = match_parts({p.name: p.track for p in parts}, _truth(scene, ["door"], T))
    assert err.translation_median < 0.01 and np.degrees(err.rotation_median) < 1.0


def test_frames_without_depth_are_reported():
    """QA (session 14): a dropped depth frame (all zeros, common on real sensors) changed the
    answer without a word. Vision lists such frames (learn prints them, perceive --json has them)."""
    from dataclasses import replace as _replace

    T = 30
    scene = S.door_scene(INTR, T, angle=0.8, hand=False)

    def dropped():
        for f in S.frames(scene, T, np.random.default_rng(0)):
            yield _replace(f, depth=np.zeros_like(f.depth)) if f.index in (5, 17) else f

    _, _, stats = track_frames(dropped(), INTR, VisionConfig())
    assert stats["depth_dropouts"] == [5, 17]
    _, _, stats = track_frames(S.frames(scene, T, np.random.default_rng(0)), INTR, VisionConfig())
    assert stats["depth_dropouts"] == []
