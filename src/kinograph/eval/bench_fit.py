"""``kinograph bench fit``: fitting speed vs. track length, peak memory, accuracy on the real logs."""

from __future__ import annotations

import json
import time
import tracemalloc
from dataclasses import replace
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
    # and again with the vertical known: the logs' frame has z up (FitConfig.up)
    held_cfg = replace(cfg, up=(0.0, 0.0, 1.0))
    per_folder: dict[str, list] = {}
    times = []
    for log in real_logs():
        track = read_track(log.path)
        t0 = time.perf_counter()
        sel = fit_all(track, cfg)
        times.append(time.perf_counter() - t0)
        held = fit_all(track, held_cfg).best
        per_folder.setdefault(log.folder, []).append((log, sel.best, held, len(track)))
    t2 = Table(title="real recorded tracks (default settings, no per-file tuning)")
    for c in ("folder", "label", "logs", "poses", "correct", "selected", "correct, up z", "axis off x/y/z, free → up z"):
        t2.add_column(c)
    acc = []
    n_ok = n_lab = n_ok_up = 0
    for folder, items in per_folder.items():
        label = items[0][0].label
        sel_types = [b.type for _, b, _, _ in items]
        ok = sum(s == label for s in sel_types) if label else None
        ok_up = sum(h.type == label for _, _, h, _ in items) if label else None
        if label:
            n_ok += ok
            n_ok_up += ok_up
            n_lab += len(items)
        counts = {k: sel_types.count(k) for k in ("rigid", "prismatic", "revolute") if sel_types.count(k)}
        poses = [n for *_, n in items]
        off = [float(np.median([_off_frame_axes_deg(f.axis) for f in fits if f.type != "rigid"] or [np.nan]))
               for fits in ([b for _, b, _, _ in items], [h for _, _, h, _ in items])]
        t2.add_row(
            folder,
            label or "—",
            str(len(items)),
            f"{min(poses)}–{max(poses)}",
            f"{ok}/{len(items)}" if label else "—",
            ", ".join(f"{k} {v}" for k, v in counts.items()),
            f"{ok_up}/{len(items)}" if label else "—",
            f"{off[0]:.1f}° → {off[1]:.1f}°",
        )
        acc.append({"folder": folder, "label": label, "logs": len(items), "correct": ok, "selected": counts,
                    "correct_up_z": ok_up, "axis_off_frame_deg": off[0], "axis_off_frame_deg_up_z": off[1]})
    console.print(t2)
    console.print(
        f"labelled logs correct: [bold]{n_ok}/{n_lab}[/bold] ({n_ok_up}/{n_lab} with up = z); median fit time "
        f"per real log {1000 * float(np.median(times)):.1f} ms (max {1000 * max(times):.1f} ms)"
    )
    result = {
        "speed": rows,
        "real": acc,
        "real_correct": n_ok,
        "real_correct_up_z": n_ok_up,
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
        ["folder", "label", "logs", "correct", "selected", "correct, up = z", "axis off x/y/z (median), free → up = z"],
        [
            [
                a["folder"],
                a["label"] or "—",
                str(a["logs"]),
                f"{a['correct']}/{a['logs']}" if a["label"] else "—",
                ", ".join(f"{k} {v}" for k, v in a["selected"].items()),
                f"{a['correct_up_z']}/{a['logs']}" if a["label"] else "—",
                f"{a['axis_off_frame_deg']:.1f}° → {a['axis_off_frame_deg_up_z']:.1f}°",
            ]
            for a in r["real"]
        ],
    )
    return (
        f"Median wall time of fitting all three models (median of {r['repeats']} runs; synthetic tracks with "
        "5 mm noise and 10 % outliers; peak = traced numpy/Python allocations):\n\n"
        f"{speed}\n\nReal recorded tracks, default settings, no per-file tuning: "
        f"**{r['real_correct']}/{r['real_labelled']}** labelled logs right "
        f"(median {r['real_median_ms']:.0f} ms a log). The logs' frame has z up (door hinges along ±z, "
        "drawers and the dishwasher's hinge horizontal; not the microwave's), so the last columns fit "
        f"them again with `--up 0,0,1` (**{r['real_correct_up_z']}/{r['real_labelled']}**) and give how "
        "far the selected axes are from the nearest frame axis:\n\n"
        f"{real}\n"
    )


def _off_frame_axes_deg(axis: np.ndarray) -> float:
    """Angle (degrees) between an axis line and the nearest of the frame's x, y, z axes."""
    return float(np.degrees(np.arccos(min(1.0, float(np.max(np.abs(axis)))))))
