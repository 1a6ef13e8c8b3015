"""``kinograph bench vision``: speed (fps and where the time goes), memory flatness, and the S_v
table over built-in objects. Prints rich tables; no timed assertions anywhere."""

from __future__ import annotations

import math
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from kinograph.errors import NoPartsError
from kinograph.vision.config import VisionConfig


def _median(xs):
    return float(np.median(xs)) if len(xs) else float("nan")


def pingpong(demo, n: int):
    """Stream ``n`` frames from ``demo`` played forwards and backwards (a long video from a
    short one; frames are read from disk one at a time, nothing is cached)."""
    T = demo.n_frames
    for i in range(n):
        k = i % (2 * T - 2) if T > 1 else 0
        yield demo.read_frame(k if k < T else 2 * T - 2 - k)


def _memory_child(path: str, n: int) -> None:  # runs in a fresh interpreter
    import json as _json

    from kinograph.io.demo import Demo
    from kinograph.vision.pipeline import analyse, track_frames

    demo = Demo.open(path)
    cfg = VisionConfig()
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    traj, _, _ = track_frames(pingpong(demo, n), demo.camera, cfg)
    analyse(traj, cfg)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(_json.dumps({"frames": n, "base_mb": base / 1024, "peak_mb": peak / 1024,
                       "trajectories_mb": traj.nbytes / 2**20, "seconds": time.perf_counter() - t0}))


def memory_run(path: Path, n: int) -> dict[str, float]:
    """Peak resident memory (MB, ``ru_maxrss`` of a fresh process) of tracking + clustering
    ``n`` frames streamed from the demo at ``path`` (ping-pong), and the trajectory store size."""
    import json as _json
    import subprocess
    import sys

    code = f"from kinograph.vision.bench import _memory_child; _memory_child({str(path)!r}, {int(n)})"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return _json.loads(r.stdout.strip().splitlines()[-1])


def speed_run(demo, config: VisionConfig, repeats: int = 1) -> dict[str, float]:
    """Run :func:`kinograph.vision.perceive` on a demo; median per-stage times and fps."""
    from kinograph.vision import perceive

    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = perceive(demo, config)
        wall = time.perf_counter() - t0
        runs.append((wall, p.timings, p))
    wall = _median([r[0] for r in runs])
    keys = runs[0][1].keys()
    tm = {k: _median([r[1][k] for r in runs]) for k in keys}
    return {"wall": wall, "fps": demo.n_frames / wall, **tm, "n_parts": runs[0][2].n_parts,
            "trajectories": runs[0][2].trajectories.n_tracks}


def run_bench(frames: int = 300, long: int = 3000, width: int = 640, height: int = 480,
              objects: list[str] | None = None, seeds: int = 2, sv_frames: int = 90,
              detectors: bool = False, workdir: Path | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    from kinograph.io.demo import Demo
    from kinograph.vision import perceive
    from kinograph.vision.evaluate import match_parts

    con = Console()
    cfg = VisionConfig()
    tmpctx = tempfile.TemporaryDirectory(prefix="kinograph-bench-vision-") if workdir is None else None
    root = Path(tmpctx.name) if tmpctx else Path(workdir)
    root.mkdir(parents=True, exist_ok=True)
    objects = list(objects or [])
    try:
        from kinograph.sim import simulate

        # 1. speed on a rendered demo at the requested size -----------------------------------
        speed_obj = objects[0] if objects else "door"
        path = root / f"speed-{speed_obj}-{width}x{height}-{frames}"
        if not (path / "camera.json").exists():
            con.print(f"rendering {speed_obj} {width}×{height}, {frames} frames for the speed run …")
            simulate(speed_obj, path, seed=0, frames=frames, width=width, height=height, force=True)
        demo = Demo.open(path)
        perceive(demo, cfg, stop=min(20, frames))  # warm-up (imports, caches)
        s = speed_run(demo, cfg)
        t = Table(title=f"vision speed: {speed_obj}, {width}×{height}, {frames} frames, {os.cpu_count()} cores")
        t.add_column("stage")
        t.add_column("seconds", justify="right")
        t.add_column("ms / frame", justify="right")
        t.add_column("share", justify="right")
        stages = [k for k in ("read", "tags", "track", "cluster", "poses", "select") if k in s]
        for k in stages:
            t.add_row(k, f"{s[k]:.2f}", f"{1000 * s[k] / frames:.1f}", f"{100 * s[k] / s['wall']:.0f} %")
        t.add_row("[bold]total[/]", f"{s['wall']:.2f}", f"{1000 * s['wall'] / frames:.1f}", "100 %")
        con.print(t)
        con.print(f"[bold]{s['fps']:.1f} fps[/] end to end (target ≥ 30), N_v = {s['n_parts']}, "
                  f"{s['trajectories']} trajectories; tracking alone {frames / max(s['track'], 1e-9):.0f} fps")
        if detectors:
            t = Table(title="detectors (same demo)")
            for c in ("detector", "fps", "trajectories", "N_v"):
                t.add_column(c)
            for det in ("shi-tomasi", "fast", "orb"):
                r = speed_run(demo, VisionConfig(detector=det))
                t.add_row(det, f"{r['fps']:.1f}", str(r["trajectories"]), str(r["n_parts"]))
            con.print(t)

        # 2. memory: short vs long streamed video ------------------------------------------
        t = Table(title=f"vision memory ({speed_obj} demo played back and forth, {width}×{height}, streamed from disk)")
        for c in ("frames", "peak RSS MB", "of which before the run", "trajectory store MB", "seconds"):
            t.add_column(c, justify="right")
        rows = [memory_run(path, n) for n in (frames, long)]
        for r in rows:
            t.add_row(str(r["frames"]), f"{r['peak_mb']:.0f}", f"{r['base_mb']:.0f}", f"{r['trajectories_mb']:.1f}",
                      f"{r['seconds']:.1f}")
        con.print(t)
        grow = rows[1]["peak_mb"] - rows[0]["peak_mb"]
        con.print(f"peak RSS {long} vs {frames} frames: [bold]{rows[1]['peak_mb'] / rows[0]['peak_mb']:.2f}×[/] "
                  f"(+{grow:.0f} MB for {long / frames:.0f}× the frames; the trajectory store grows by "
                  f"{1e3 * (rows[1]['trajectories_mb'] - rows[0]['trajectories_mb']) / max(long - frames, 1):.1f} kB/frame)")

        # 3. S_v over the built-in objects --------------------------------------------------
        if objects:
            t = Table(title=f"S_v: N_v vs N* ({sv_frames} frames, 640×480, seeds 0..{seeds - 1})")
            for c in ("object", "N*", "N_v per demo", "S_v", "translation mm (median)", "rotation ° (median)", "fps"):
                t.add_column(c)
            for obj in objects:
                nv, nstar, et, er, fps = [], None, [], [], []
                for seed in range(seeds):
                    p_ = root / f"sv-{obj}-{seed}-{sv_frames}"
                    if not (p_ / "camera.json").exists():
                        con.print(f"rendering {obj} seed {seed} …")
                        simulate(obj, p_, seed=seed, frames=sv_frames, width=640, height=480, force=True)
                    d = Demo.open(p_)
                    t0 = time.perf_counter()
                    res = perceive(d, cfg)
                    fps.append(d.n_frames / (time.perf_counter() - t0))
                    gt = d.groundtruth
                    nstar = gt.n_parts
                    nv.append(res.n_parts)
                    for e in match_parts({q.name: q.track for q in res.parts}, gt.parts):
                        et.append(1000 * e.translation_median)
                        if not math.isnan(e.rotation_median):
                            er.append(math.degrees(e.rotation_median))
                sv = sum(int(n == nstar) for n in nv)
                t.add_row(obj, str(nstar), ",".join(map(str, nv)), f"{sv}/{len(nv)}",
                          f"{_median(et):.1f}" if et else "–", f"{_median(er):.2f}" if er else "–", f"{_median(fps):.0f}")
            con.print(t)
    finally:
        if tmpctx is not None:
            tmpctx.cleanup()


def _sway_one(args) -> dict:
    """Render (or reuse) one swayed demo and learn it with and without the edge-slide rule."""
    from dataclasses import replace

    from kinograph.eval.compare import compare
    from kinograph.io.demo import Demo
    from kinograph.pipeline import LearnOptions, learn
    from kinograph.sim import simulate

    obj, seed, sway, root = args
    path = Path(root) / f"sway-{obj}-{seed}-{sway:g}"
    if not (path / "camera.json").exists():
        simulate(obj, path, seed=seed, width=640, height=480, force=True, **({"camera_motion": sway} if sway else {}))
    demo = Demo.open(path)
    out = {"object": obj, "seed": seed, "sway": sway}
    for key, vis in (("rule", VisionConfig()), ("off", VisionConfig(slide_isotropy=0.0))):
        opts = LearnOptions()
        opts = replace(opts, vision=vis)
        try:
            r = learn(demo, demo.captions[0] if demo.captions else None, opts)
        except NoPartsError:  # nothing learned: every joint missed
            n_star = demo.groundtruth.n_parts
            out[key] = {"n_v": 0, "joints_right": 0, "joints": n_star, "n_star": n_star}
            continue
        cmp = compare(r.graph, r.perception, demo.groundtruth)
        right = sum(1 for c in cmp if c.learned_type == c.truth_type and c.axis_error_deg is not None and c.axis_error_deg <= 5.0)
        out[key] = {"n_v": r.perception.n_parts, "joints_right": right, "joints": len(cmp),
                    "n_star": demo.groundtruth.n_parts}
    return out


def run_sway_bench(objects: list[str], seeds: list[int], sways: list[float], workers: int = 2,
                   workdir: Path | None = None) -> list[dict]:
    """``kinograph bench sway``: the vision stage under a moving camera (the simulator's
    ``camera_motion`` knob), with and without the rule that drops static points sliding along an
    image edge. A joint counts as right when its type matches and its axis is within 5°."""

    from rich.console import Console
    from rich.table import Table

    con = Console()
    tmpctx = tempfile.TemporaryDirectory(prefix="kinograph-bench-sway-") if workdir is None else None
    root = Path(tmpctx.name) if tmpctx else Path(workdir)
    root.mkdir(parents=True, exist_ok=True)
    jobs = [(o, s, w, str(root)) for o in objects for s in seeds for w in sways]
    t0 = time.perf_counter()
    try:
        if workers > 1:
            from kinograph.io.pool import process_pool

            with process_pool(workers, start=None) as ex:
                rows = list(ex.map(_sway_one, jobs))
        else:
            rows = [_sway_one(j) for j in jobs]
    finally:
        if tmpctx is not None:
            tmpctx.cleanup()
    t = Table(title=f"moving camera: {', '.join(objects)}, seeds {','.join(map(str, seeds))}, 640×480 "
                    f"({time.perf_counter() - t0:.0f} s, {workers} workers)")
    for c in ("sway °", "demos", "joints right, rule", "joints right, rule off", "N_v = N*, rule", "N_v = N*, off",
              "N_v per demo, rule", "N_v per demo, off"):
        t.add_column(c, justify="right")
    for w in sways:
        rs = [r for r in rows if r["sway"] == w]
        tot = sum(r["rule"]["joints"] for r in rs)
        t.add_row(f"{w:g}", str(len(rs)),
                  f"{sum(r['rule']['joints_right'] for r in rs)}/{tot}", f"{sum(r['off']['joints_right'] for r in rs)}/{tot}",
                  f"{sum(r['rule']['n_v'] == r['rule']['n_star'] for r in rs)}/{len(rs)}",
                  f"{sum(r['off']['n_v'] == r['off']['n_star'] for r in rs)}/{len(rs)}",
                  ",".join(str(r["rule"]["n_v"]) for r in rs), ",".join(str(r["off"]["n_v"]) for r in rs))
    con.print(t)
    return rows
