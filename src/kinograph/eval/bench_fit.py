"""``kinograph bench fit``: fitting speed vs. track length, peak memory, accuracy on the real logs."""

from __future__ import annotations

import json
import time
import tracemalloc
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from kinograph.io.atomic import write_text
from kinograph.io.tracks import read_track
from kinograph.kinematics import FitConfig, fit_all
from kinograph.kinematics.synthetic import make_track
from kinograph.eval.readme import markdown_table, update_section
from kinograph.eval.real_tracks import real_logs


def _time_fit(track, cfg, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_all(track, cfg)
        times.append(time.perf_counter() - t0)
    return times


def _peak_mb(track, cfg) -> float:
    tracemalloc.start()
    fit_all(track, cfg)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def _speed_cells(r: dict) -> list[str]:
    return [
        str(r["poses"]),
        "yes" if r["full_pose"] else "no",
        f"{r['median_ms_prismatic_track']:.1f}",
        f"{r['median_ms_revolute_track']:.1f}",
        f"{r['us_per_pose']:.1f}",
        f"{r['peak_mb']:.1f}",
    ]


def run_bench_fit(sizes: list[int], repeats: int, json_out: Path | None, console: Console,
                  readme: Path | None = None) -> dict:
    cfg = FitConfig()
    rows = []
    for full in (False, True):
        for n in sizes:
            med = {}
            for ty in ("prismatic", "revolute"):
                track, _ = make_track(
                    ty, n, rng=np.random.default_rng(n), noise_pos=0.005, outlier_ratio=0.1, full_pose=full
                )
                fit_all(track, cfg)  # warm-up
                med[ty] = float(np.median(_time_fit(track, cfg, repeats)))
            peak = _peak_mb(track, cfg)
            rows.append(
                {
                    "poses": n,
                    "full_pose": full,
                    "median_ms_prismatic_track": 1000 * med["prismatic"],
                    "median_ms_revolute_track": 1000 * med["revolute"],
                    "us_per_pose": 1e6 * max(med.values()) / n,
                    "peak_mb": peak,
                }
            )
    t = Table(title=f"fit all three models (median of {repeats}; synthetic tracks, 10 % outliers)")
    for c in ("poses", "orientation", "ms (drawer-like)", "ms (door-like)", "µs / pose", "peak MiB"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(*_speed_cells(r))
    console.print(t)

    # accuracy on the real recordings
    per_folder: dict[str, list] = {}
    times = []
    for log in real_logs():
        track = read_track(log.path)
        t0 = time.perf_counter()
        sel = fit_all(track, cfg)
        times.append(time.perf_counter() - t0)
        per_folder.setdefault(log.folder, []).append((log, sel.best.type, len(track)))
    t2 = Table(title="real recorded tracks (default settings, no per-file tuning)")
    for c in ("folder", "label", "logs", "poses", "correct", "selected"):
        t2.add_column(c)
    acc = []
    n_ok = n_lab = 0
    for folder, items in per_folder.items():
        label = items[0][0].label
        sel_types = [s for _, s, _ in items]
        ok = sum(s == label for s in sel_types) if label else None
        if label:
            n_ok += ok
            n_lab += len(items)
        counts = {k: sel_types.count(k) for k in ("rigid", "prismatic", "revolute") if sel_types.count(k)}
        poses = [n for *_, n in items]
        t2.add_row(
            folder,
            label or "—",
            str(len(items)),
            f"{min(poses)}–{max(poses)}",
            f"{ok}/{len(items)}" if label else "—",
            ", ".join(f"{k} {v}" for k, v in counts.items()),
        )
        acc.append({"folder": folder, "label": label, "logs": len(items), "correct": ok, "selected": counts})
    console.print(t2)
    console.print(
        f"labelled logs correct: [bold]{n_ok}/{n_lab}[/bold]; median fit time per real log "
        f"{1000 * float(np.median(times)):.1f} ms (max {1000 * max(times):.1f} ms)"
    )
    result = {
        "speed": rows,
        "real": acc,
        "real_correct": n_ok,
        "real_labelled": n_lab,
        "real_median_ms": 1000 * float(np.median(times)),
        "repeats": repeats,
    }
    if json_out:
        write_text(json_out, json.dumps(result, indent=2))
    if readme:
        update_section(readme, "bench-fit", to_markdown(result))
        console.print(f"updated the bench-fit section of {readme}")
    return result


def to_markdown(r: dict) -> str:
    speed = markdown_table(
        ["poses", "orientation", "ms, drawer-like track", "ms, door-like track", "µs / pose", "peak MiB"],
        [_speed_cells(x) for x in r["speed"]],
        ["r", "c", "r", "r", "r", "r"],
    )
    real = markdown_table(
        ["folder", "label", "logs", "correct", "selected"],
        [
            [
                a["folder"],
                a["label"] or "—",
                str(a["logs"]),
                f"{a['correct']}/{a['logs']}" if a["label"] else "—",
                ", ".join(f"{k} {v}" for k, v in a["selected"].items()),
            ]
            for a in r["real"]
        ],
    )
    return (
        f"Median wall time of fitting all three models (median of {r['repeats']} runs; synthetic tracks with "
        "5 mm noise and 10 % outliers; peak = traced numpy/Python allocations):\n\n"
        f"{speed}\n\nReal recorded tracks, default settings, no per-file tuning: "
        f"**{r['real_correct']}/{r['real_labelled']}** labelled logs right "
        f"(median {r['real_median_ms']:.0f} ms a log):\n\n{real}\n"
    )
