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
    demo = Demo.open(tmp_path)  # read when first needed: perceive, which never needs it, is not stopped
    assert demo.has_groundtruth and demo.n_frames == 3
    with pytest.raises(InputError, match="groundtruth.json:1: invalid JSON"):
        demo.groundtruth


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


@pytest.mark.parametrize("sub", ["depth", "mask"])
def test_count_mismatch(tmp_path, sub):
    _write(tmp_path)
    (tmp_path / sub / "000002.png").unlink()
    with pytest.raises(InputError, match=rf"{sub}/000002.png: missing \(3 rgb frames but 2 {sub} frames\)$"):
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


@pytest.mark.parametrize("gt, message", [
    # QA (session 14): each of these gave a TypeError traceback (exit 1)
    ({"version": 1, "parts": 5}, r"parts must be a list, got int 5"),
    ({"version": 1, "parts": [], "joints": 3}, r"joints must be a list, got int 3"),
    ({"version": 1, "parts": [], "tags": 7}, r"tags must be a list, got int 7"),
    ({"parts": {"name": "a"}}, r"parts must be a list, got dict"),
    ({"fps": "fast", "parts": []}, r"fps must be a non-negative number, got 'fast'"),
    ({"parts": [{"name": "a", "positions": [[0, 0, 0]]}],
      "joints": [{"parent": "world", "child": "a", "type": "rigid", "q": "zero"}]}, r"joints\[0\]\.q must be a list"),
    ({"parts": [{"name": "a", "positions": [[0, 0, 0]], "valid": [True, False]}]}, r"parts\[0\]\.valid must be a list of 1"),
    ({"parts": [{"name": "a", "positions": [[0, 0, 0]]}], "tags": [{"id": "x", "size": 0.1, "part": "a"}]},
     r"tags\[0\]\.id must be a number, got 'x'"),
])
def test_malformed_groundtruth_is_one_line(gt, message):
    with pytest.raises(InputError, match=message):
        parse_groundtruth(gt)
    assert parse_groundtruth({"version": 1, "parts": None}).parts == {}  # null: none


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


# ---- QA: depth/ and mask/ problems name the file and what was found -----------------------


def test_uppercase_png_depth_and_mask(tmp_path):
    """depth/000000.PNG (a Windows tool's spelling) is a PNG, as rgb/000000.PNG is; only real
    JPEG files get the JPEG reason."""
    frames = _write(tmp_path)
    for sub in ("depth", "mask"):
        for i in range(3):
            f = tmp_path / sub / f"{i:06d}.png"
            f.rename(f.with_suffix(".PNG" if i != 1 else ".Png"))
    demo = Demo.open(tmp_path)
    for f, (_, depth, m) in zip(demo.frames(), frames):
        assert np.allclose(f.depth, np.nan_to_num(np.rint(depth * 1000) / 1000), atol=1e-6)
        assert np.array_equal(f.tag_mask, m)
    (tmp_path / "depth" / "000000.PNG").rename(tmp_path / "depth" / "000000.jpg")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert "JPEG" not in str(e.value) and "depth/000000.png: missing" in str(e.value)
    assert "found depth/000000.jpg: depth must be 16-bit PNG" in str(e.value)


def test_jpeg_depth_says_why(tmp_path):
    _write(tmp_path, mask=False)
    for i in range(3):
        d = tmp_path / "depth" / f"{i:06d}.png"
        d.rename(d.with_suffix(".JPG"))
    with pytest.raises(InputError, match=r"depth: depth must be 16-bit PNG \(found 3 \.jpg files: JPEG is 8-bit and lossy\)$"):
        Demo.open(tmp_path)


def test_missing_depth_directory(tmp_path):
    import shutil

    _write(tmp_path)
    shutil.rmtree(tmp_path / "depth")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert str(e.value) == f"{tmp_path / 'depth'}: missing (expected depth/000000.png ... 16-bit PNG, one per rgb frame)"
    (tmp_path / "depth").mkdir()
    with pytest.raises(InputError, match=r"depth: no frames \(expected depth/000000.png"):
        Demo.open(tmp_path)
    (tmp_path / "depth" / "depth_0001.png").write_bytes(b"")
    with pytest.raises(InputError, match=r"depth: no frames named NNNNNN.png \(found 1 other file, e.g. depth_0001.png;"):
        Demo.open(tmp_path)


@pytest.mark.parametrize("ext", [".tiff", ".tif", ".exr", ".npy"])
def test_depth_of_another_format_is_named(tmp_path, ext):
    _write(tmp_path)
    for i in range(3):
        d = tmp_path / "depth" / f"{i:06d}.png"
        d.rename(d.with_suffix(ext))
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert str(e.value) == f"{tmp_path / 'depth'}: depth must be 16-bit PNG (found 3 {ext} files)"


def test_one_depth_frame_missing_is_named(tmp_path):
    _write(tmp_path)
    (tmp_path / "depth" / "000001.png").rename(tmp_path / "depth" / "000001.tif")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert str(e.value) == (f"{tmp_path / 'depth' / '000001.png'}: missing (3 rgb frames but 2 depth frames; "
                            "found depth/000001.tif: depth must be 16-bit PNG)")
    (tmp_path / "depth" / "000001.tif").unlink()
    (tmp_path / "depth" / "000002.png").rename(tmp_path / "depth" / "000001.png")
    (tmp_path / "depth" / "000003.png").write_bytes(b"")  # same count, names shifted
    with pytest.raises(InputError, match=r"depth/000002.png: missing \(rgb/000002.png has no depth frame\)$"):
        Demo.open(tmp_path)


def test_depth_frame_without_colour_image(tmp_path):
    _write(tmp_path)
    (tmp_path / "depth" / "000003.png").write_bytes((tmp_path / "depth" / "000002.png").read_bytes())
    with pytest.raises(InputError, match=r"rgb: no colour image for frame 000003 \(3 rgb frames but 4 depth frames; "
                                         r"depth/000003.png has none\)$"):
        Demo.open(tmp_path)


def test_mask_problems_are_named(tmp_path):
    _write(tmp_path)
    (tmp_path / "mask" / "000002.png").unlink()
    for f in (tmp_path / "mask").iterdir():
        f.rename(f.with_suffix(".bmp"))
    with pytest.raises(InputError, match=r"mask: mask must be 8-bit PNG \(found 2 .bmp files\)$"):
        Demo.open(tmp_path)


def test_two_depth_files_for_one_frame(tmp_path):
    _write(tmp_path, mask=False)
    d = tmp_path / "depth"
    (d / "000000.PNG").write_bytes((d / "000000.png").read_bytes())
    if len(list(d.iterdir())) == 4:  # a case-sensitive file system
        with pytest.raises(InputError, match=r"depth: two depth images for frame 000000 \(000000.PNG, 000000.png\)"):
            Demo.open(tmp_path)


def test_missing_rgb_directory(tmp_path):
    import shutil

    _write(tmp_path)
    shutil.rmtree(tmp_path / "rgb")
    with pytest.raises(InputError, match=r"rgb: missing \(expected rgb/000000.png or .jpg ..., one per frame\)$"):
        Demo.open(tmp_path)


# ---- QA: camera.json fps in the range simulate --fps accepts -------------------------------


@pytest.mark.parametrize("fps", [1e9, 1e-9, 1000.5, 0.05])
def test_camera_fps_out_of_range(tmp_path, fps):
    _write(tmp_path)
    (tmp_path / "camera.json").write_text(json.dumps({**CAM.to_dict(), "fps": fps}))
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert str(e.value) == f"{tmp_path / 'camera.json'}: fps must be 0.1 … 1000 frames per second, got {fps!r}"


@pytest.mark.parametrize("fps", [0.1, 1, 5.0, 15.0, 29.97, 30.0, 60, 90.0, 240.0, 1000.0])
def test_camera_fps_in_range(tmp_path, fps):
    _write(tmp_path)
    (tmp_path / "camera.json").write_text(json.dumps({**CAM.to_dict(), "fps": fps}))
    assert Demo.open(tmp_path).camera.fps == fps


# ---- QA: text files (captions.txt, camera.json) -------------------------------------------


def test_captions_not_utf8(tmp_path):
    _write(tmp_path)
    cap = tmp_path / "captions.txt"
    cap.write_text("Open the door.\n", encoding="utf-16")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path).captions  # (read when first needed)
    assert str(e.value) == f"{cap}:1: not UTF-8 text (UTF-16: save it as UTF-8)"
    cap.write_bytes("Open the door.\n".encode("utf-16-le"))  # no BOM: valid UTF-8, but NUL bytes
    with pytest.raises(InputError, match=r"captions.txt:1: not UTF-8 text \(NUL bytes: UTF-16 or a binary file\?\)$"):
        Demo.open(tmp_path).captions
    cap.write_bytes("Open the door.\nÖffne die Tür.\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"captions.txt:2: not UTF-8 text \(byte 0xd6\)$"):
        Demo.open(tmp_path).captions
    cap.unlink()
    cap.mkdir()
    with pytest.raises(InputError, match=r"captions.txt: is a directory, expected a text file$"):
        Demo.open(tmp_path).captions


def test_perceive_is_not_stopped_by_files_it_does_not_read(tmp_path, cli):
    """QA (session 14): perceive refused a demo whose captions.txt was UTF-16 or whose
    groundtruth.json was malformed, neither of which it reads; learn --caption likewise."""
    _write(tmp_path, n=10)
    (tmp_path / "captions.txt").write_text("Open the door.\n", encoding="utf-16")
    (tmp_path / "groundtruth.json").write_text("{broken")
    code, out, err = cli(["perceive", str(tmp_path), "--json", "--no-progress"])
    assert code in (0, 3) and "captions.txt" not in err and "groundtruth.json" not in err, err
    code, out, err = cli(["learn", str(tmp_path), "--out", str(tmp_path.parent / "o")])
    assert code == 2 and "captions.txt:1: not UTF-8 text" in err, err  # (learn reads the caption)


def test_camera_json_not_utf8(tmp_path):
    _write(tmp_path)
    (tmp_path / "camera.json").write_text(json.dumps(CAM.to_dict()), encoding="utf-16")
    with pytest.raises(InputError, match=r"camera.json:1: not UTF-8 text \(UTF-16: save it as UTF-8\)$"):
        Demo.open(tmp_path)


def test_read_text_file_missing(tmp_path):
    from kinograph.io.demo import read_text_file

    with pytest.raises(InputError) as e:
        read_text_file(tmp_path / "nope.txt")
    assert str(e.value) == f"{tmp_path / 'nope.txt'}: no such file"
    (tmp_path / "ok.txt").write_bytes(b"\xef\xbb\xbfhi\n")
    assert read_text_file(tmp_path / "ok.txt") == "hi\n"


def test_temporaries_of_killed_runs_are_swept(tmp_path):
    """A SIGKILLed run cannot remove its hidden temporary; the next write of that output removes
    those of dead processes on this host and keeps a live one's."""
    import os
    import subprocess
    import sys

    from kinograph.io.atomic import _host, output_dir, write_bytes

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = _host()
    stale_dir = tmp_path / f".out.{host}-{dead.pid}.x1y2.tmp"
    stale_dir.mkdir()
    (stale_dir / "frame.png").write_bytes(b"half")
    stale_old = tmp_path / f".out.old.{host}-{dead.pid}"
    stale_old.mkdir()
    live = tmp_path / f".out.{host}-{os.getppid()}.z9.tmp"   # a running process's: kept
    live.mkdir()
    other_host = tmp_path / f".out.elsewhere-{dead.pid}.q.tmp"  # another machine's (shared disk): kept
    other_host.mkdir()
    with output_dir(tmp_path / "out") as d:
        (d / "a.txt").write_text("ok")
    assert (tmp_path / "out" / "a.txt").read_text() == "ok"
    assert not stale_dir.exists() and not stale_old.exists() and live.exists() and other_host.exists()
    stale_file = tmp_path / f".r.json.{host}-{dead.pid}.abc.tmp"
    stale_file.write_text("{")
    write_bytes(tmp_path / "r.json", b"{}")
    assert not stale_file.exists() and (tmp_path / "r.json").read_bytes() == b"{}"


def test_a_mount_point_is_filled_in_place(tmp_path, monkeypatch):
    """A mount point (a container's volume) cannot be renamed over: it is filled in place, its
    temporary directory inside it; --force removes its previous contents once the new ones are
    complete, and a failed run leaves them."""
    import os
    from pathlib import Path

    from kinograph.errors import InputError
    from kinograph.io.atomic import output_dir

    vol = tmp_path / "vol"
    vol.mkdir()
    real = os.path.ismount
    monkeypatch.setattr(os.path, "ismount", lambda p: Path(p) == vol or real(p))
    seen = []
    with output_dir(vol) as d:
        seen.append(d.parent)
        (d / "graph.json").write_text("1")
    assert seen == [vol] and sorted(p.name for p in vol.iterdir()) == ["graph.json"]
    (vol / "notes.txt").write_text("old")
    with pytest.raises(InputError, match="not empty"):
        with output_dir(vol):
            pass
    with pytest.raises(RuntimeError):
        with output_dir(vol, force=True) as d:
            (d / "graph.json").write_text("2")
            raise RuntimeError("killed half-way")
    assert sorted(p.name for p in vol.iterdir()) == ["graph.json", "notes.txt"]
    with output_dir(vol, force=True) as d:
        (d / "model.urdf").write_text("<robot/>")
    assert sorted(p.name for p in vol.iterdir()) == ["model.urdf"]


def _exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """The JPEG with an APP1 EXIF segment holding one Orientation tag, after SOI."""
    import struct

    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) \
        + struct.pack("<I", 0)
    payload = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + jpeg[2:]


def test_recorder_variants_read_as_their_pixels(tmp_path):
    """QA (session 14), recorders' variants: a JPEG with an EXIF orientation is not rotated (its
    depth image is not: the colour would be misregistered); 16-bit colour holding 8-bit values is
    not divided to black; a 16-bit 0/1 mask is not emptied; depth 65535 is no reading; camera.json
    with a BOM is read."""
    import cv2

    frames = _write(tmp_path, n=2)
    rgb0 = frames[0][0]
    # colour: the first frame a rotated-tagged JPEG, the second a 16-bit PNG with 8-bit values
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb0, cv2.COLOR_RGB2BGR), [int(cv2.IMWRITE_JPEG_QUALITY), 100])
    rgb_dir = tmp_path / "rgb"
    for f in rgb_dir.iterdir():
        f.unlink()
    (rgb_dir / "000000.jpg").write_bytes(_exif_orientation(jpg.tobytes(), 3))
    cv2.imwrite(str(rgb_dir / "000001.png"), cv2.cvtColor(frames[1][0], cv2.COLOR_RGB2BGR).astype(np.uint16))
    # mask: 16-bit 0/1
    m16 = frames[0][2].astype(np.uint16)
    cv2.imwrite(str(tmp_path / "mask" / "000000.png"), m16)
    # depth: 65535 where the sensor had no reading
    d = cv2.imread(str(tmp_path / "depth" / "000001.png"), cv2.IMREAD_UNCHANGED)
    d[5, 5] = 65535
    cv2.imwrite(str(tmp_path / "depth" / "000001.png"), d)
    cam = tmp_path / "camera.json"
    cam.write_bytes(b"\xef\xbb\xbf" + cam.read_bytes())
    demo = Demo.open(tmp_path)
    f0, f1 = demo.read_frame(0), demo.read_frame(1)
    as_stored = cv2.cvtColor(cv2.imdecode(jpg, cv2.IMREAD_UNCHANGED), cv2.COLOR_BGR2RGB)
    assert np.array_equal(f0.rgb, as_stored) and not np.array_equal(f0.rgb, as_stored[::-1, ::-1])  # not turned 180°
    assert np.array_equal(f1.rgb, frames[1][0])
    assert np.array_equal(f0.tag_mask, frames[0][2]) and f0.tag_mask.any()
    assert f1.depth[5, 5] == 0.0 and f1.depth[6, 6] > 0


def test_stale_intrinsics_are_doubted():
    """QA (session 14): frames resized to 320x240 with the 640x480 camera.json (only width and
    height edited) put the principal point in the image's corner; nothing said so."""
    from kinograph.io.demo import camera_warnings

    assert camera_warnings(Camera(fx=525, fy=525, cx=319.5, cy=239.5, width=640, height=480)) == []
    (w,) = camera_warnings(Camera(fx=525, fy=525, cx=319.5, cy=239.5, width=320, height=240), "d/camera.json")
    assert w.startswith("d/camera.json: the principal point (cx, cy) = (319.5, 239.5) is far from the centre")
    assert camera_warnings(Camera(fx=525, fy=525, cx=330.0, cy=250.0, width=640, height=480)) == []  # a real offset
    assert camera_warnings(Camera(fx=525, fy=525, cx=319.5, cy=239.5, width=848, height=480))  # 640x480 on 848x480


def test_twelve_bit_colour_in_sixteen_bit_pngs(tmp_path):
    """QA (session 14): 12-bit colour (values up to 4095) saved as 16-bit PNGs read nearly black
    (top 8 bits) and vision found nothing; the scaling is decided once per demo, so a frame with
    one hot pixel is not scaled differently from the others."""
    import cv2

    frames = _write(tmp_path, n=2)
    for i, (rgb, _, _) in enumerate(frames):
        img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR).astype(np.uint16) * 16  # 12-bit values
        if i == 1:
            img[0, 0, 0] = 65535  # a hot pixel
        cv2.imwrite(str(tmp_path / "rgb" / f"{i:06d}.png"), img)
    demo = Demo.open(tmp_path)
    f0, f1 = demo.read_frame(0), demo.read_frame(1)
    assert np.abs(f0.rgb.astype(int) - frames[0][0]).max() <= 1
    assert np.abs(f1.rgb[1:].astype(int) - frames[1][0][1:]).max() <= 1


def test_frames_named_by_time_stamps_get_the_conversion_hint(tmp_path):
    """QA: a TUM RGB-D sequence (rgb/1305031102.175304.png, ...) was refused without a word on how
    to convert it; the line now says, and points to the recipe."""
    import shutil

    _write(tmp_path)
    for i, f in enumerate(sorted((tmp_path / "rgb").iterdir())):
        shutil.move(f, tmp_path / "rgb" / f"1305031102.{175304 + 33 * i}.png")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert "files named by their time stamps (a TUM RGB-D sequence?)" in str(e.value)
    assert "\n" not in str(e.value)
    shutil.rmtree(tmp_path / "rgb")
    _write(tmp_path)
    for f in sorted((tmp_path / "rgb").iterdir()):
        f.rename(tmp_path / "rgb" / f"frame_{f.name}")
    with pytest.raises(InputError) as e:
        Demo.open(tmp_path)
    assert "time stamps" not in str(e.value)  # other names: no hint
