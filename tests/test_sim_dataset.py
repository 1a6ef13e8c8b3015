"""Dataset presets: Table I counts, determinism, parallel workers."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

import pytest

from kinograph.io.demo import Demo
from kinograph.sim.dataset import PRESETS, build_dataset, jobs_for
from kinograph.sim.objects import N_PARTS


def test_paper_preset_matches_table_one():
    jobs = jobs_for("paper", seed=0)
    assert len(jobs) == 28
    counts = {}
    for j in jobs:
        counts[j.object] = counts.get(j.object, 0) + 1
    assert counts == {"door": 2, "chair": 3, "refrigerator": 4, "microwave": 2, "drawer": 2, "monitor": 6,
                      "bicycle": 6, "office_chair": 3}
    # Table I gives 11 single-part and 17 multi-part videos (the paper's text says 13 / 15; the
    # table's per-object counts are what we reproduce)
    assert sum(c for o, c in counts.items() if N_PARTS[o] == 1) == 11
    assert [j.seed for j in jobs] == [j.seed for j in jobs_for("paper", seed=0)]
    assert len({j.seed for j in jobs}) == 28
    assert [j.seed for j in jobs] != [j.seed for j in jobs_for("paper", seed=1)]


def test_mini_dataset_parallel_equals_serial(tmp_path):
    kw = dict(seed=4, frames=3, width=64, height=48)
    a = build_dataset("mini", tmp_path / "a", workers=2, **kw)
    b = build_dataset("mini", tmp_path / "b", workers=1, **kw)
    assert a["n_demos"] == b["n_demos"] == len(PRESETS["mini"])
    ia = (tmp_path / "a" / "index.json").read_bytes()
    assert ia == (tmp_path / "b" / "index.json").read_bytes()
    for d in json.loads(ia)["demos"]:
        demo = Demo.open(tmp_path / "a" / d["name"])
        assert demo.n_frames == 3 and len(demo.captions) == 5
        assert demo.groundtruth.n_parts == N_PARTS[d["object"]] == d["n_parts"]
        for sub in ("rgb/000002.png", "depth/000001.png", "groundtruth.json"):
            assert (tmp_path / "a" / d["name"] / sub).read_bytes() == (tmp_path / "b" / d["name"] / sub).read_bytes()


def test_reused_demos_equal_rendered_ones(tmp_path, monkeypatch):
    """A demo an already rendered dataset holds (same name, object, seed, settings) is copied, not
    rendered: the result is byte-identical, and only the demos it lacks are rendered."""
    import shutil

    import kinograph.sim.dataset as ds

    kw = dict(seed=4, frames=3, width=64, height=48)
    build_dataset("mini", tmp_path / "a", **kw)
    part = tmp_path / "part"
    shutil.copytree(tmp_path / "a", part)
    index = json.loads((part / "index.json").read_text())
    gone = index["demos"].pop(0)["name"]  # the reused dataset lacks one demo
    shutil.rmtree(part / gone)
    (part / "index.json").write_text(json.dumps(index))
    rendered = []
    run = ds._run
    monkeypatch.setattr(ds, "_run", lambda job, root: rendered.append(job.name) or run(job, root))
    b = build_dataset("mini", tmp_path / "b", reuse=[part, tmp_path / "missing"], **kw)
    assert rendered == [gone]
    assert (tmp_path / "a" / "index.json").read_bytes() == (tmp_path / "b" / "index.json").read_bytes()
    for d in b["demos"]:
        for sub in ("rgb/000002.png", "depth/000001.png", "groundtruth.json", "captions.txt"):
            assert (tmp_path / "a" / d["name"] / sub).read_bytes() == (tmp_path / "b" / d["name"] / sub).read_bytes()
    # other render settings: nothing is reused
    rendered.clear()
    build_dataset("mini", tmp_path / "c", reuse=[tmp_path / "a"], **{**kw, "frames": 4})
    assert len(rendered) == len(PRESETS["mini"])


def test_a_failing_pool_block_does_not_finish_the_queue():
    """Leaving a process_pool block by an exception (an error, Ctrl-C, SIGTERM) cancels the queued
    jobs and stops the running ones: without it, the queue of 30-s jobs would run to its end."""
    import time

    from kinograph.io.pool import process_pool

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with process_pool(1) as ex:
            futs = [ex.submit(time.sleep, 30) for _ in range(4)]
            while not futs[0].running() and time.perf_counter() - t0 < 20:  # the worker has started
                time.sleep(0.1)
            procs = list(ex._processes.values())
            t1 = time.perf_counter()
            raise KeyboardInterrupt
    assert time.perf_counter() - t1 < 15  # one job alone takes 30 s
    assert procs and not any(p.is_alive() for p in procs)  # stopped before the caller cleans up


def test_render_cache_is_kept_under_the_simulators_version(monkeypatch, tmp_path):
    """Cached renders live under a hash of the simulator's code and data and MuJoCo's version:
    another simulator renders afresh instead of reusing demos it would not make."""
    import mujoco

    from kinograph.eval.paper import default_cache_dir
    from kinograph.sim.dataset import render_version

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    v = render_version()
    assert len(v) == 8 and v == render_version()
    d = default_cache_dir("paper", 3, None, 640, 480)
    assert d.parent == tmp_path / "kinograph" / "bench" and d.name == f"paper-s3-640x480-fnatural-r{v}"
    monkeypatch.setattr(mujoco, "__version__", mujoco.__version__ + ".other")
    assert render_version() != v and default_cache_dir("paper", 3, None, 640, 480) != d
