"""Sim pieces without (much) rendering: motion profiles, depth noise, captions, built-ins, CLI."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinograph.errors import InputError
from kinograph.sim.captions import N_CAPTIONS, caption_bank, captions_for
from kinograph.sim.motion import Action, min_jerk, plan
from kinograph.sim.noise import DepthNoise, kinect_depth
from kinograph.sim.objects import BUILTINS, N_PARTS


@settings(max_examples=40, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2), st.integers(0, 10_000))
def test_timeline_stays_in_range_and_ends_at_target(q0, q1, seed):
    acts = [Action({"j": (q0, q1)}, "h", {"j": "revolute"}), Action({"j": (q1, q0)}, "h", {"j": "revolute"})]
    tl = plan(acts, np.random.default_rng(seed), {"j": q0})
    ts = np.linspace(0, tl.duration, 200)
    q = np.array([tl.joint_values(t)["j"] for t in ts])
    lo, hi = min(q0, q1), max(q0, q1)
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
    assert q[0] == pytest.approx(q0) and q[-1] == pytest.approx(q0)
    # the far end is reached (out and back)
    assert np.max(np.abs(q - q0)) == pytest.approx(abs(q1 - q0), abs=1e-9)


def test_min_jerk_profile():
    u = np.linspace(0, 1, 101)
    s = min_jerk(u)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    v = np.gradient(s, u)
    assert abs(v[0]) < 0.05 and abs(v[-1]) < 0.05 and v[50] == pytest.approx(1.875, abs=0.01)


def test_depth_noise_grows_with_distance_and_quantises():
    rng = np.random.default_rng(0)
    rgb = np.full((200, 200, 3), 128, np.uint8)
    p = DepthNoise(edge_holes=0, dark_holes=0, dropout=0)
    sds = []
    for z in (1.0, 2.0, 3.5):
        zz = np.full((200, 200), z, np.float32)
        out = kinect_depth(zz, rgb, rng, p)
        sds.append(np.std(out - z))
        steps = np.diff(np.unique(out))
        assert steps.min() > 0.8 * z * z / (43.5 * 8) * 0.9  # disparity quantisation step ~ z^2 / (f b 8)
    assert sds[0] < sds[1] < sds[2]
    assert 0.001 < sds[0] < 0.006 and sds[2] > 0.01


def test_depth_holes_on_dark_surfaces_edges_and_range():
    rng = np.random.default_rng(1)
    z = np.full((100, 100), 2.0, np.float32)
    z[:, 50:] = 3.0             # a depth edge at column 50
    z[:5] = 6.0                 # beyond range
    rgb = np.full((100, 100, 3), 200, np.uint8)
    rgb[60:, :40] = 3           # a black patch
    out = kinect_depth(z, rgb, rng)
    assert (out[:5] == 0).all()
    dark = (out[60:, :40] == 0).mean()
    bright = (out[10:50, :40] == 0).mean()
    assert dark > 0.4 and bright < 0.02
    assert (out[10:, 49:51] == 0).mean() > 0.4
    clean = kinect_depth(z, rgb, rng, DepthNoise(scale=0, quantize=False, edge_holes=0, dark_holes=0, dropout=0,
                                                   z_min=0, z_max=100))
    assert np.array_equal(clean, z)


def test_builtins_have_the_papers_part_counts():
    assert set(BUILTINS) == set(N_PARTS)
    for name, build in BUILTINS.items():
        for seed in (0, 1):
            obj = build(np.random.default_rng(seed))
            assert len(obj.parts) == N_PARTS[name], name
            assert {t.body for t in obj.tags} == set(obj.parts), name
            moved = {j for a in obj.actions for j in a.targets}
            assert moved == {obj.joints[p] for p in obj.parts}, name
            for p in obj.parts:
                assert obj.parents[p] == "world" or obj.parents[p] in obj.parts


def test_builtins_vary_with_seed():
    a = BUILTINS["drawer"](np.random.default_rng(0)).spec.to_xml()
    b = BUILTINS["drawer"](np.random.default_rng(1)).spec.to_xml()
    assert a != b


def test_every_builtin_variant_has_bank_captions():
    bank = caption_bank()
    for name, build in BUILTINS.items():
        seen = set()
        for seed in range(12):
            obj = build(np.random.default_rng(seed))
            assert obj.variant in bank[name], (name, obj.variant)
            seen.add(obj.variant)
            caps = captions_for(obj, np.random.default_rng(seed))
            assert len(caps) == N_CAPTIONS == len(set(caps))
            assert all("{" not in c and c[0].isupper() for c in caps)
            # the detailed caption names every moving part
            nouns = [obj.nouns[p].split()[-1] for p in obj.parts]
            assert all(n in caps[0].lower() for n in nouns), (name, caps[0])


def test_captions_match_the_motion_shown():
    for seed in range(30):
        obj = BUILTINS["door"](np.random.default_rng(seed))
        caps = " ".join(captions_for(obj, np.random.default_rng(seed))).lower()
        if obj.variant == "open":
            assert "close" not in caps and "shut" not in caps
        elif obj.variant == "close":
            assert "open" not in caps
        # the program agrees with the variant
        q = [a.targets["door_hinge"] for a in obj.actions]
        assert (q[0][1] > q[0][0]) == (obj.variant != "close")
        assert len(q) == (2 if obj.variant == "open_close" else 1)
    for seed in range(10):
        obj = BUILTINS["drawer"](np.random.default_rng(seed))
        first_moved = obj.actions[0].hand.replace("_grip", "").replace("_", " ")
        det = captions_for(obj, np.random.default_rng(0))[0]
        assert det.find(first_moved) < det.find(obj.caption_vars["second"])


def test_knob_parsing_cli():
    from kinograph.cli.sim import _parse_knobs

    assert _parse_knobs(["depth_noise=0.5", "hand=false", "clutter=3", "azimuth=none"]) == {
        "depth_noise": 0.5, "hand": False, "clutter": 3, "azimuth": None}
    with pytest.raises(InputError, match="unknown knob"):
        _parse_knobs(["nope=1"])
    with pytest.raises(InputError, match="NAME=VALUE"):
        _parse_knobs(["hand"])
    with pytest.raises(InputError, match="not a valid"):
        _parse_knobs(["clutter=many"])


def test_cli_unknown_object_exit_2(tmp_path, capsys):
    from kinograph.cli import main

    with pytest.raises(SystemExit) as e:
        main(["simulate", "toaster", "--out", str(tmp_path / "x")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("kinograph: toaster: unknown object") and err.count("\n") == 1 and "bicycle" in err


def test_cli_simulate_with_preview(tmp_path, capsys):
    from kinograph.cli import main
    from kinograph.io.demo import Demo

    main(["simulate", "microwave", "--out", str(tmp_path / "mw"), "--frames", "4", "--width", "96", "--height", "72",
          "--preview", str(tmp_path / "sheet.png"), "--knob", "clutter=1"])
    assert Demo.open(tmp_path / "mw").n_frames == 4
    import cv2

    sheet = cv2.imread(str(tmp_path / "sheet.png"))
    assert sheet is not None and sheet.shape[1] >= 4 * 96
    assert "4 frames" in capsys.readouterr().out
