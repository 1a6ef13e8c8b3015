"""Pose-track files: whitespace text (3 or 7 numbers a line), CSV with a header, JSON.

* ``.log`` / ``.txt`` / anything else: one pose per line, ``x y z`` or ``x y z qx qy qz qw``; blank lines
  and lines starting with ``#`` are skipped. Every line of one file must have the same width.
* ``.csv``: a header naming the columns; ``x,y,z`` required, ``qx,qy,qz,qw`` optional (all four or
  none), ``t`` optional (seconds, strictly increasing: rows in time order).
* ``.json``: ``{"positions": [[x,y,z],...], "orientations": [[qx,qy,qz,qw],...] | null,
  "timestamps": [...] | null}`` or a bare list of 3- or 7-number rows.

Positions in metres, quaternions (x, y, z, w); non-unit quaternions are normalised with a warning.
A track whose positions span more than ``MAX_SPAN`` (10 m) is refused: no articulated part moves
that far, and a track in millimetres read as metres would otherwise be fitted as rigid (every
pose an outlier of the 1 m outlier cube) — a silently wrong answer.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np

from kinograph.errors import InputError
from kinograph.io.demo import read_text_file
from kinograph.types import PoseTrack

MAX_SPAN = 10.0  # metres


def read_track(path: str | Path, min_poses: int = 3, max_span: float | None = MAX_SPAN) -> PoseTrack:
    """Read one track file; raise :class:`InputError` (``FILE:LINE: problem``) on bad input
    (``max_span``: refuse positions spanning more metres than this; None = no limit)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a track file")
    text = read_text_file(path)  # utf-8-sig: a spreadsheet's byte-order mark is not a column name
    suffix = path.suffix.lower()
    if suffix == ".csv":
        rows, ts, lines = _parse_csv(path, text)
    elif suffix == ".json":
        rows, ts, lines = _parse_json(path, text)
    else:
        rows, ts, lines = _parse_text(path, text)
    track = _make_track(path, rows, ts, lines, min_poses)
    span = float(np.linalg.norm(np.ptp(track.positions, axis=0)))
    if max_span is not None and span > max_span:
        raise InputError(f"{path}: positions span {span:.4g} m — tracks are in metres "
                         f"(millimetres? divide by 1000)")
    return track


def _parse_text(path: Path, text: str):
    rows: list[list[float]] = []
    lines: list[int] = []
    width = None
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) not in (3, 7):
            raise InputError(f"{path}:{lineno}: expected 3 or 7 numbers, got {len(parts)}")
        if width is not None and len(parts) != width:
            raise InputError(f"{path}:{lineno}: expected {width} numbers like the lines before, got {len(parts)}")
        width = len(parts)
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            bad = next(x for x in parts if not _is_float(x))
            raise InputError(f"{path}:{lineno}: not a number: {bad!r}") from None
        lines.append(lineno)
    return rows, None, lines


def _is_float(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def _parse_csv(path: Path, text: str):
    reader = csv.reader(text.splitlines())
    header = None
    rows: list[list[float]] = []
    ts: list[float] = []
    lines: list[int] = []
    for lineno, rec in enumerate(reader, 1):
        if not rec or all(not c.strip() for c in rec):
            continue
        if header is None:
            header = [c.strip().lower() for c in rec]
            twice = sorted({c for c in header if c and header.count(c) > 1})
            if twice:
                raise InputError(f"{path}:{lineno}: CSV header names column(s) {', '.join(twice)} twice")
            missing = [c for c in ("x", "y", "z") if c not in header]
            if missing:
                raise InputError(f"{path}:{lineno}: CSV header lacks column(s) {', '.join(missing)}")
            quat = [c for c in ("qx", "qy", "qz", "qw") if c in header]
            if quat and len(quat) != 4:
                raise InputError(f"{path}:{lineno}: CSV header has {', '.join(quat)} but not all of qx,qy,qz,qw")
            cols = [header.index(c) for c in ("x", "y", "z")] + [header.index(c) for c in quat]
            tcol = header.index("t") if "t" in header else None
            continue
        if len(rec) != len(header):
            raise InputError(f"{path}:{lineno}: expected {len(header)} columns, got {len(rec)}")
        try:
            rows.append([float(rec[c]) for c in cols])
            if tcol is not None:
                ts.append(float(rec[tcol]))
        except ValueError:
            raise InputError(f"{path}:{lineno}: not a number in {rec!r}") from None
        lines.append(lineno)
    if header is None:
        raise InputError(f"{path}: empty CSV file")
    return rows, (ts if ts else None), lines


def _parse_json(path: Path, text: str):
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{path}:{e.lineno}: invalid JSON ({e.msg})") from None
    ts = None
    if isinstance(data, dict):
        if "positions" not in data:
            raise InputError(f"{path}: JSON object has no 'positions'")
        pos = data["positions"]
        ori = data.get("orientations")
        ts = data.get("timestamps")
        if not isinstance(pos, list):
            raise InputError(f"{path}: 'positions' must be a list of [x, y, z] rows, got {type(pos).__name__}")
        if ori is not None and not isinstance(ori, list):
            raise InputError(f"{path}: 'orientations' must be a list of [qx, qy, qz, qw] rows or null, got {type(ori).__name__}")
        if ori is not None and len(ori) != len(pos):
            raise InputError(f"{path}: 'orientations' has {len(ori)} rows but 'positions' {len(pos)}")
        rows = []
        for i, p in enumerate(pos):
            row = list(p) if isinstance(p, list) else [p]
            if len(row) != 3:
                raise InputError(f"{path}: positions[{i}]: expected 3 numbers, got {len(row)}")
            if ori is not None:
                o = list(ori[i]) if isinstance(ori[i], list) else [ori[i]]
                if len(o) != 4:
                    raise InputError(f"{path}: orientations[{i}]: expected 4 numbers, got {len(o)}")
                row += o
            rows.append(row)
    elif isinstance(data, list):
        rows = []
        for i, r in enumerate(data):
            row = list(r) if isinstance(r, list) else [r]
            if len(row) not in (3, 7):
                raise InputError(f"{path}: row {i}: expected 3 or 7 numbers, got {len(row)}")
            rows.append(row)
    else:
        raise InputError(f"{path}: expected a JSON object or list")
    rows = [_json_numbers(path, f"row {i}", r) for i, r in enumerate(rows)]
    if ts is not None:
        if not isinstance(ts, list) or len(ts) != len(rows):
            raise InputError(f"{path}: 'timestamps' must be a list as long as 'positions'")
        ts = _json_numbers(path, "'timestamps'", ts)
    return rows, ts, [f"row {i}" for i in range(len(rows))]  # where: a row, not a line of the file


def _json_numbers(path: Path, what: str, values: list) -> list[float]:
    """The JSON values as floats, or InputError: booleans, strings, nested lists and integers
    too large for a float are not numbers."""
    out = []
    for x in values:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise InputError(f"{path}: {what}: not all numbers (got {json.dumps(x)[:40]})")
        try:
            out.append(float(x))
        except OverflowError:
            raise InputError(f"{path}: {what}: number too large ({str(x)[:20]}…)") from None
    return out


def _at(path: Path, where) -> str:
    """``FILE:LINE`` for text and CSV files, ``FILE: row I`` for JSON (one line may hold them all)."""
    return f"{path}:{where}" if isinstance(where, int) else f"{path}: {where}"


def _make_track(path: Path, rows, ts, lines, min_poses: int) -> PoseTrack:
    if len(rows) < min_poses:
        raise InputError(f"{path}: needs at least {min_poses} poses, got {len(rows)}")
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise InputError(f"{path}: rows mix 3 and 7 numbers")
    A = np.asarray(rows, dtype=float)
    bad = ~np.isfinite(A).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{_at(path, lines[i])}: NaN or infinite value")
    P = A[:, :3]
    Q = None
    if A.shape[1] == 7:
        Q = A[:, 3:7]
        norms = np.linalg.norm(Q, axis=1)
        if (norms < 1e-9).any():
            i = int(np.flatnonzero(norms < 1e-9)[0])
            raise InputError(f"{_at(path, lines[i])}: zero quaternion")
        off = np.abs(norms - 1.0) > 1e-3
        if off.any():
            warnings.warn(
                f"{path}: {int(off.sum())} non-unit quaternion(s) normalised (first at {'line ' if isinstance(lines[0], int) else ''}{lines[int(np.flatnonzero(off)[0])]})",
                stacklevel=3,
            )
        Q = Q / norms[:, None]
    T = None
    if ts is not None:
        T = np.asarray(ts, dtype=float)
        if not np.isfinite(T).all():
            raise InputError(f"{path}: NaN or infinite timestamp")
        # a joint's zero is the first row's pose and a fit reads the rows in order: rows out of time
        # order (or two at one time) would give a silently wrong range
        back = np.flatnonzero(np.diff(T) <= 0)
        if len(back):
            i = int(back[0]) + 1
            raise InputError(f"{_at(path, lines[i])}: time {T[i]:g} s is not after the previous row's {T[i - 1]:g} s "
                             f"(rows must be in time order, one per instant)")
    return PoseTrack(P, Q, T, None, name=path.stem, frame=str(path))


def write_track(path: str | Path, track: PoseTrack) -> None:
    """Write a track as CSV (``t,x,y,z[,qx,qy,qz,qw]``), atomically."""
    from kinograph.io.atomic import write_text

    cols = ["t", "x", "y", "z"] + (["qx", "qy", "qz", "qw"] if track.orientations is not None else [])
    out = [",".join(cols)]
    for i in range(len(track)):
        t = track.timestamps[i] if track.timestamps is not None else float(i)
        vals = [t, *track.positions[i]] + (list(track.orientations[i]) if track.orientations is not None else [])
        out.append(",".join(repr(float(v)) if math.isfinite(v) else "nan" for v in vals))
    write_text(path, "\n".join(out) + "\n")
