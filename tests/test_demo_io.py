"""The demonstration directory format: round trip and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinograph.errors import InputError
from kinograph.io.demo import Camera, Demo, DemoWriter, GroundTruth, Tag, parse_groundtruth
from kinograph.types import Joint, KinematicGraph, PoseTrack

CAM = Camera(fx=100.0, fy=110.0, cx=31.5, cy=23.5, width=64, height=48, depth_scale=0.001, fps=15.0)


def _write(tmp_path, n=3, gt=True, mask=True):
    rng = np.random.default_rng(0)
    w = DemoWriter(tmp_path, CAM, with_mask=mask)
    frames = []
    for _ in range(n):
        rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
        depth = rng.uniform(0.5, 3.0, (48, 64))
        depth[0, :5] = 0.0
        depth[1, 0] = np.nan
        m = rng.random((48, 64)) < 0.1
        w.add_frame(rgb, depth, m)
        frames.append((rgb, depth, m))
    w.write_captions(["Open the door.", "  The door is opened. "])
    if gt:
        pos = rng.normal(size=(n, 3))
        q = np.tile([0, 0, 0, 1.0], (n, 1))
        parts = {"door": PoseTrack(pos, q, name="door", frame="camera0")}
        j = Joint("world", "door", "revolute", np.array([0, -1.0, 0]), np.array([0.1, 0, 2]), (0.0, 1.0),
                  np.linspace(0, 1, n), params={"name": "hinge"})
        g = GroundTruth(parts, [j], KinematicGraph(["world", "door"], [j], "camera0"),
                        [Tag(3, 0.08, "door", np.array([0.1, 0.2, 0.0]), np.array([0, 0, 0, 1.0]))], "door",
                        {"seed": 1})
        w.write_groundtruth(g)
    w.close()
    return frames


def test_round_trip(tmp_path):
    frames = _write(tmp_path)
    demo = Demo.open(tmp_path)
    assert demo.camera == CAM
    assert demo.n_frames == 3
    assert demo.captions == ["Open the door.", "The door is opened."]
    for f, (rgb, depth, m) in zip(demo.frames(), frames):
        assert f.rgb.dtype == np.uint8 and f.depth.dtype == np.float32
        assert np.array_equal(f.rgb, rgb)
        expect = np.nan_to_num(np.rint(depth * 1000) / 1000)
        assert np.allclose(f.depth, expect, atol=1e-6)
        assert f.depth[0, 0] == 0 and f.depth[1, 0] == 0
        assert np.array_equal(f.tag_mask, m)
    assert demo.read_frame(2).time == pytest.approx(2 / 15)
    gt = demo.groundtruth
    assert gt.object == "door" and gt.n_parts == 1
    assert gt.graph.parts == ["world", "door"]
    assert gt.joints[0].type == "revolute" and gt.joints[0].params["name"] == "hinge"
    assert np.allclose(gt.joints[0].q, np.linspace(0, 1, 3))
    assert gt.tags[0].id == 3 and gt.tags[0].part == "door"
    p, _ = gt.tag_pose(3, 1)
    assert np.allclose(p, gt.parts["door"].positions[1] + [0.1, 0.2, 0.0])


def test_camera_backproject_project_inverse():
    uv = np.array([[0.0, 0.0], [63, 47], [31.5, 23.5]])
    z = np.array([1.0, 2.5, 0.7])
    P = CAM.backproject(uv[:, 0], uv[:, 1], z)
    assert np.allclose(P[:, 2], z)
    assert np.allclose(CAM.project(P), uv)
    assert np.allclose(P[2, :2], 0)
    assert CAM.K.shape == (3, 3) and CAM.K[0, 2] == 31.5


@settings(max_examples=40, deadline=None)
@given(st.floats(-50, 150), st.floats(-50, 150), st.floats(0.05, 20))
def test_project_backproject_hypothesis(u, v, z):
    P = CAM.backproject(u, v, z)
    assert np.allclose(CAM.project(P), [u, v], atol=1e-6)


def test_tag_corners_order():
    t = Tag(0, 0.1, "p")
    c = t.corners_in_part()
    assert np.allclose(c[0], [-0.05, 0.05, 0]) and np.allclose(c[2], [0.05, -0.05, 0])


def test_missing_camera(tmp_path):
    _write(tmp_path)
    (tmp_path / "camera.json").unlink()
    with pytest.raises(InputError, match="camera.json: missing"):
        Demo.open(tmp_path)


def test_bad_json(tmp_path):
    _write(tmp_path)
    (tmp_path / "camera.json").write_text("{\"fx\": 1,\n oops}")
    with pytest.raises(InputError, match=r"camera.json:2: invalid JSON"):
        Demo.open(tmp_path)
    _write(tmp_path)
    (tmp_path / "groundtruth.json").write_text("[1, 2")
    with pytest.raises(InputError, match="groundtruth.json:1: invalid JSON"):
        Demo.open(tmp_path)


def test_camera_missing_key(tmp_path):
    _write(tmp_path)
    d = CAM.to_dict()
    del d["fps"]
    (tmp_path / "camera.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="missing key.*fps"):
        Demo.open(tmp_path)


@pytest.mark.parametrize("key, value", [("cx", 5000.0), ("cx", -3.0), ("cy", 48.0)])
def test_camera_principal_point_outside_the_image(tmp_path, key, value):
    _write(tmp_path)
    d = CAM.to_dict()
    d[key] = value
    (tmp_path / "camera.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=rf"camera.json: {key} = .* lies outside the image"):
        Demo.open(tmp_path)


def test_count_mismatch(tmp_path):
    _write(tmp_path)
    (tmp_path / "depth" / "000002.png").unlink()
    with pytest.raises(InputError, match="3 rgb frames but 2 depth frames"):
        Demo.open(tmp_path)


def test_unreadable_png(tmp_path):
    _write(tmp_path)
    (tmp_path / "rgb" / "000001.png").write_bytes(b"not a png")
    demo = Demo.open(tmp_path)
    demo.read_frame(0)
    with pytest.raises(InputError, match=r"rgb/000001.png: unreadable PNG"):
        list(demo.frames())


def test_depth_not_16bit(tmp_path):
    import cv2

    _write(tmp_path)
    cv2.imwrite(str(tmp_path / "depth" / "000000.png"), np.zeros((48, 64), np.uint8))
    with pytest.raises(InputError, match="16-bit"):
        Demo.open(tmp_path).read_frame(0)


def test_size_mismatch(tmp_path):
    import cv2

    _write(tmp_path)
    cv2.imwrite(str(tmp_path / "rgb" / "000000.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="camera.json says 64x48"):
        Demo.open(tmp_path).read_frame(0)


def test_gap_and_optional(tmp_path):
    _write(tmp_path, gt=False, mask=False)
    demo = Demo.open(tmp_path)
    assert demo.groundtruth is None and demo.read_frame(0).tag_mask is None
    for sub in ("rgb", "depth"):
        (tmp_path / sub / "000001.png").rename(tmp_path / sub / "000007.png")
    with pytest.raises(InputError, match="without gaps"):
        Demo.open(tmp_path)


def test_groundtruth_validation():
    with pytest.raises(InputError, match=r"joints\[0\].parent 'x' is not a part"):
        parse_groundtruth({"parts": [{"name": "a", "positions": [[0, 0, 0]]}],
                           "joints": [{"parent": "x", "child": "a", "type": "rigid"}]})
    with pytest.raises(InputError, match="type must be"):
        parse_groundtruth({"parts": [], "joints": [{"parent": "world", "child": "world", "type": "hinge"}]})
    with pytest.raises(InputError, match="positions has shape"):
        parse_groundtruth({"parts": [{"name": "a", "positions": [[0, 0]]}]})


def test_not_a_directory(tmp_path):
    with pytest.raises(InputError, match="not a demonstration directory"):
        Demo.open(tmp_path / "nope")


def test_captions_with_a_byte_order_mark(tmp_path):
    """A Windows editor's UTF-8 BOM and CRLF line ends are not part of the caption."""
    _write(tmp_path)
    (tmp_path / "captions.txt").write_bytes("\ufeffThe door swings open.\r\nShe opens it.\r\n".encode())
    assert Demo.open(tmp_path).captions == ["The door swings open.", "She opens it."]


def test_jpeg_colour_frames(tmp_path):
    """A recorder's JPEG colour frames are read like PNG ones (depth stays 16-bit PNG)."""
    import cv2

    frames = _write(tmp_path, mask=False)
    yy, xx = np.mgrid[0:48, 0:64]
    smooth = []
    for i in range(3):
        p = tmp_path / "rgb" / f"{i:06d}.png"
        p.unlink()
        rgb = np.stack([xx * 4, yy * 5, (xx + yy + 40 * i) % 256], -1).astype(np.uint8)
        smooth.append(rgb)
        ext = ".jpg" if i != 1 else ".JPEG"
        cv2.imwrite(str(p.with_suffix(ext)), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    demo = Demo.open(tmp_path)
    assert demo.n_frames == 3
    for f, rgb, (_, depth, _) in zip(demo.frames(), smooth, frames):
        assert f.rgb.shape == rgb.shape and np.abs(f.rgb.astype(int) - rgb).mean() < 3  # lossy, but the same image
        assert np.allclose(f.depth, np.nan_to_num(np.rint(depth * 1000) / 1000), atol=1e-6)
    # one colour file per frame; JPEG depth is refused with the reason
    cv2.imwrite(str(tmp_path / "rgb" / "000000.png"), np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(InputError, match=r"two colour images for frame 000000 \(000000.jpg, 000000.png\)"):
        Demo.open(tmp_path)
    (tmp_path / "rgb" / "000000.png").unlink()
    for i in range(3):
        d = tmp_path / "depth" / f"{i:06d}.png"
        d.rename(d.with_suffix(".jpg"))
    with pytest.raises(InputError, match="depth must be 16-bit PNG"):
        Demo.open(tmp_path)


def test_unreadable_jpeg(tmp_path):
    _write(tmp_path, mask=False)
    (tmp_path / "rgb" / "000001.png").unlink()
    (tmp_path / "rgb" / "000001.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match=r"rgb/000001.jpg: unreadable JPEG"):
        Demo.open(tmp_path).read_frame(1)
