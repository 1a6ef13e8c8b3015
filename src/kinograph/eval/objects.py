"""The objects benchmark (``kinograph bench objects``): random articulated objects of every family
(:mod:`kinograph.sim.families`), in fixed disjoint train and test splits, learned vision-only and
with the first caption, scored per family and in total.

Per demo and mode (``vision``: no caption; ``caption``: hard grounder, GloVe, the first caption):

* N_v right (``s_v``), ``s_s``, ``s_h`` exactly as the paper bench (:func:`kinograph.eval.metrics.score_graph`).
* per true joint found (an estimated edge mapped onto its pair of parts): type right; for a
  correctly typed moving joint the axis error (degrees, sign-free); for a revolute one the origin
  error — the distance (mm) from the learned axis line to the point of the true axis line nearest
  the part's mean position; the range error |span - true span| / true span; and whether the part
  was lost for part of the motion (its learned q known in under 90 % of the frames in which the
  true joint is away from its start by more than 5 % of its travel).
* per true part not found: the vision rule that rejected a candidate matching it
  (:func:`lost_to`), or "never proposed" when no candidate matched it — where vision loses parts.

Choices are made on the train split only; the test split is reported (docs/evaluation.md).
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kinograph.errors import InputError, KinographError
from kinograph.eval.metrics import WORLD, MatchConfig, axis_angle_deg, map_parts, score_graph

MODES = ("vision", "caption")
SPLITS = ("train", "test")


def _line_distance(point: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> float:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    d = np.asarray(point, float) - np.asarray(origin, float)
    return float(np.linalg.norm(d - (d @ a) * a))


def joint_errors(estimated, truth_graph, mapping: dict[str, str], truth_parts) -> list[dict[str, Any]]:
    """One row per true joint: found?, type right?, axis / origin / range errors, lost?"""
    m = {WORLD: WORLD, **mapping}
    est = {}
    if estimated is not None:
        for j in estimated.joints:
            A, B = m.get(j.parent), m.get(j.child)
            if A is not None and B is not None and A != B:
                est[frozenset((A, B))] = j
    rows = []
    for tj in truth_graph.joints:
        q_t = np.asarray(tj.q, float)
        span_t = float(np.nanmax(q_t) - np.nanmin(q_t)) if np.isfinite(q_t).any() else 0.0
        row: dict[str, Any] = {"parent": tj.parent, "child": tj.child, "type": tj.type, "found": False,
                               "type_right": False, "axis_deg": None, "origin_mm": None, "range_rel": None, "lost": None}
        j = est.get(frozenset((tj.parent, tj.child)))
        if j is not None:
            row.update(found=True, est_type=j.type, type_right=j.type == tj.type)
            if row["type_right"] and tj.type in ("prismatic", "revolute"):
                e = axis_angle_deg(j.axis, tj.axis)
                row["axis_deg"] = e if math.isfinite(e) else None
                if tj.type == "revolute":
                    tr = truth_parts.get(tj.child)
                    centre = np.nanmean(tr.positions, axis=0) if tr is not None else np.asarray(tj.origin)
                    a = np.asarray(tj.axis, float) / np.linalg.norm(tj.axis)
                    c = np.asarray(tj.origin, float) + ((centre - tj.origin) @ a) * a  # on the true line
                    row["origin_mm"] = 1000.0 * _line_distance(c, j.origin, j.axis)
                span = float(j.range[1] - j.range[0])
                row["range_rel"] = abs(span - span_t) / span_t if span_t > 0 else None
                q = np.asarray(j.q, float)
                away = np.abs(q_t - q_t[np.isfinite(q_t)][0]) > 0.05 * span_t if span_t > 0 else np.zeros(len(q_t), bool)
                if away.any() and len(q) == len(q_t):
                    row["lost"] = bool(np.mean(np.isfinite(q[away])) < 0.9)
        rows.append(row)
    return rows


def rule_of(reason: str) -> str:
    """A rejection reason without its particulars (the names of other candidates, percentages,
    the explanation in brackets): the vision rule that applied."""
    r = re.sub(r"\b(part|candidate )\d+\b", "another", reason)
    r = re.sub(r"\s*\([^)]*\)", "", r)
    r = re.sub(r"\b\d+(\.\d+)? ?%", "most", r)
    return r.strip()


NOT_PROPOSED = "never proposed"  # no rejected candidate matches the true part


def rejected_rows(rejected, truth_parts, match: MatchConfig = MatchConfig()) -> list[dict[str, Any]]:
    """Per rejected candidate: its rule (:func:`rule_of`), source, frames seen, and the true parts
    its track matches as a found part's would (:func:`map_parts`; ``matches``, each true part
    judged alone)."""
    rows = []
    for r in rejected:
        hits: list[str] = []
        if r.track is not None and r.track.valid.sum() >= 2:
            hits = [t for t in truth_parts if t != WORLD and map_parts({"x": r.track}, {t: truth_parts[t]}, match).mapping]
        rows.append({"rule": rule_of(r.reason), "source": r.source, "frames_seen": int(r.frames_seen), "matches": hits})
    return rows


def lost_to(truth: str, rows: list[dict[str, Any]]) -> str:
    """Which rule lost the true part ``truth`` (one vision did not report): among the
    :func:`rejected_rows` that match it, the rule of the one seen in the most frames, else
    :data:`NOT_PROPOSED`."""
    hits = [r for r in rows if truth in r["matches"]]
    return max(hits, key=lambda r: r["frames_seen"])["rule"] if hits else NOT_PROPOSED


def parse_settings(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings as a dict; a value is read as JSON (0.5, 3, true, [640, 480]) or
    else kept as a string. A string without ``=`` is one clear line (InputError)."""
    out: dict[str, Any] = {}
    for it in items:
        name, eq, value = it.partition("=")
        if not eq or not name.strip():
            raise InputError(f"--set {it!r}: expected NAME=VALUE, e.g. --set min_seen_fraction=0")
        try:
            out[name.strip()] = json.loads(value)
        except ValueError:
            out[name.strip()] = value
    return out


def vision_config(overrides: dict[str, Any] | None = None):
    """The default VisionConfig with ``overrides`` (field name -> value) applied; an unknown field
    or a value of the wrong kind is one clear line (InputError)."""
    import dataclasses

    from kinograph.vision import VisionConfig

    cfg = VisionConfig()
    if not overrides:
        return cfg
    fields = {f.name: f for f in dataclasses.fields(VisionConfig)}
    overrides = dict(overrides)
    for k, v in overrides.items():
        if k not in fields or k in ("depth", "seed"):
            raise InputError(f"--set {k}: not a setting of the vision stage (VisionConfig fields: "
                             f"{', '.join(n for n in fields if n not in ('depth', 'seed'))})")
        old = getattr(cfg, k)
        if isinstance(old, tuple) and isinstance(v, list):
            v = overrides[k] = tuple(v)
        ok = (isinstance(v, bool) == isinstance(old, bool)) and (
            isinstance(v, type(old)) or (isinstance(old, float) and isinstance(v, int)))
        if not ok:
            raise InputError(f"--set {k}={v!r}: expected a {type(old).__name__} like the default {old!r}")
    return dataclasses.replace(cfg, **{k: (float(v) if isinstance(getattr(cfg, k), float) else v) for k, v in overrides.items()})


def evaluate_object_demo(path: str | os.PathLike, match: MatchConfig = MatchConfig(),
                         vision: dict[str, Any] | None = None) -> dict[str, Any]:
    """Vision-only and captioned graphs of one demo, scored against its groundtruth.json."""
    from kinograph.eval.paper import check_demo
    from kinograph.fusion import FusionConfig, fuse
    from kinograph.kinematics import fit_pairs
    from kinograph.language import ground_caption, make_grounder
    from kinograph.pipeline import scene_fusion_config
    from kinograph.vision import VisionConfig, perceive

    path = Path(path)
    demo = check_demo(path)
    gt = demo.groundtruth
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    perception = perceive(demo, vision_config(vision))
    t["vision"] = time.perf_counter() - t0
    parts = {p.name: p.track for p in perception.parts}
    mapping = map_parts(parts, gt.parts, match).mapping
    caption = demo.captions[0] if demo.captions else ""
    t0 = time.perf_counter()
    mentions = ground_caption(caption, make_grounder("hard", "glove")) if caption else []
    t["language"] = time.perf_counter() - t0
    out: dict[str, Any] = {"name": path.name, "path": str(path), "family": (gt.object or "").split(",")[0],
                           "object": gt.object, "n_frames": demo.n_frames, "n_truth": gt.n_parts,
                           "n_vision": perception.n_parts, "caption_text": caption, "mapping": mapping,
                           "rejected": (rej := rejected_rows(perception.rejected, gt.parts, match)),
                           "lost_to": {t: lost_to(t, rej) for t in gt.parts
                                       if t != WORLD and t not in set(mapping.values())}}
    t["fit"] = t["fusion"] = 0.0
    if perception.n_parts:
        tracks = perception.tracks()
        config = scene_fusion_config(FusionConfig(), perception)
        t0 = time.perf_counter()
        selections = fit_pairs(tracks, config.fit)
        t["fit"] = time.perf_counter() - t0
    for mode in MODES:
        graph, err = None, None
        if perception.n_parts:
            t0 = time.perf_counter()
            try:
                graph = fuse(tracks, mentions if mode == "caption" else [], config=config, selections=selections,
                             frame="camera0").graph
            except KinographError as e:
                err = str(e)
            t["fusion"] += time.perf_counter() - t0
        s = score_graph(graph, gt.graph, mapping, n_vision=perception.n_parts, n_truth=gt.n_parts)
        out[mode] = {"s_v": s.s_v, "s_s": s.s_s, "s_h": s.s_h, "n_spurious": s.n_spurious, "error": err,
                     "edges": [[j.parent, j.child, j.type] for j in graph.joints] if graph is not None else [],
                     "joints": joint_errors(graph, gt.graph, mapping, gt.parts)}
    out["timings"] = t
    return out


def _worker(path: str, vision: dict[str, Any] | None = None) -> dict[str, Any]:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        return evaluate_object_demo(path, vision=vision)
    except KinographError as e:
        return {"path": path, "name": Path(path).name, "error": str(e)}
    except Exception as e:  # a crash on one object is that object's failure, reported with the rest
        import traceback

        where = traceback.extract_tb(e.__traceback__)[-1]
        return {"path": path, "name": Path(path).name,
                "error": f"crash: {type(e).__name__}: {e} ({Path(where.filename).name}:{where.lineno})"}


def evaluate_many(paths: list[Path], workers: int = 1, progress: Callable[[dict[str, Any]], None] | None = None,
                  executor: str = "local", address: str | None = None,
                  vision: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """``evaluate_object_demo`` over ``paths``: in this process, ``workers`` local processes, or
    Ray tasks (:mod:`kinograph.eval.executor`); the same results either way. ``vision``: settings
    of the vision stage other than the defaults (:func:`vision_config`)."""
    from kinograph.eval.executor import check_executor, make_executor

    check_executor(executor, workers, address)
    vision_config(vision)  # refused here, not once per demo
    out: list[dict[str, Any]] = []
    if executor == "local" and (workers == 1 or len(paths) == 1):
        for p in paths:
            r = _worker(str(p), vision)
            out.append(r)
            if progress:
                progress(r)
    else:
        with make_executor(executor, min(workers, len(paths)), address) as ex:
            for _, r in ex.map_unordered(_worker, [(str(p), vision) for p in paths]):
                out.append(r)
                if progress:
                    progress(r)
    out.sort(key=lambda r: r["name"])
    return out


# ----------------------------------------------------------------------------------------------
def _pct(xs: list[bool]) -> list[int]:
    return [int(sum(bool(x) for x in xs)), len(xs)]


def _q(xs: list[float], q: float) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.percentile(xs, q)) if xs else None


def summarize(demos: list[dict[str, Any]]) -> dict[str, Any]:
    """Per mode: N_v right, S_s, S_h, type accuracy of found joints, axis error median / p90,
    revolute origin error median, range error median, parts lost, joints found."""
    ok = [d for d in demos if "error" not in d]
    res: dict[str, Any] = {"demos": len(demos), "failed": len(demos) - len(ok)}
    for mode in MODES:
        js = [j for d in ok for j in d[mode]["joints"]]
        found = [j for j in js if j["found"]]
        res[mode] = {
            "s_v": _pct([d[mode]["s_v"] for d in ok]), "s_s": _pct([d[mode]["s_s"] for d in ok]),
            "s_h": _pct([d[mode]["s_h"] for d in ok]),
            "joints_found": _pct([j["found"] for j in js]),
            "type_right": _pct([j["type_right"] for j in found]),
            "axis_deg_median": _q([j["axis_deg"] for j in found], 50), "axis_deg_p90": _q([j["axis_deg"] for j in found], 90),
            "origin_mm_median": _q([j["origin_mm"] for j in found], 50),
            "range_rel_median": _q([j["range_rel"] for j in found], 50),
            "lost": _pct([j["lost"] for j in found if j["lost"] is not None]),
        }
    res["lost_to"] = dict(Counter(r for d in ok for r in d.get("lost_to", {}).values()).most_common())
    rej: dict[str, list[int]] = {}
    for d in ok:
        for r in d.get("rejected", []):
            rej.setdefault(r["rule"], [0, 0])[0 if r["matches"] else 1] += 1
    res["rejections"] = dict(sorted(rej.items(), key=lambda kv: -sum(kv[1])))  # rule -> [true parts, others]
    res["timings_median"] = {k: _q([d["timings"][k] for d in ok], 50) for k in ("vision", "language", "fit", "fusion")} if ok else {}
    return res


def aggregate(demos: list[dict[str, Any]]) -> dict[str, Any]:
    fams = sorted({d.get("family") or d["name"].rsplit("_", 1)[0] for d in demos})
    by = {f: summarize([d for d in demos if (d.get("family") or d["name"].rsplit("_", 1)[0]) == f]) for f in fams}
    return {"families": by, "total": summarize(demos)}


def _frac(x: list[int]) -> str:
    return f"{x[0]}/{x[1]}" if x[1] else "–"


def _pc(x: list[int]) -> str:
    return f"{100.0 * x[0] / x[1]:.0f} %" if x[1] else "–"


def _num(x: float | None, fmt: str) -> str:
    return "–" if x is None else fmt.format(x)


HEAD = ["family", "demos", "N_v right", "S_s", "S_h", "S_s (vision)", "S_h (vision)", "joints found", "type right",
        "axis err median / p90", "origin err median", "range err median", "lost"]


def table_rows(agg: dict[str, Any]) -> list[list[str]]:
    rows = []
    items = list(agg["families"].items()) + [("**total**", agg["total"])]
    for name, s in items:
        c, v = s["caption"], s["vision"]
        rows.append([name, str(s["demos"]), _pc(c["s_v"]), _pc(c["s_s"]), _pc(c["s_h"]), _pc(v["s_s"]), _pc(v["s_h"]),
                     _frac(c["joints_found"]), _pc(c["type_right"]),
                     f"{_num(c['axis_deg_median'], '{:.1f}°')} / {_num(c['axis_deg_p90'], '{:.1f}°')}",
                     _num(c["origin_mm_median"], "{:.0f} mm"), _num(None if c["range_rel_median"] is None else 100 * c["range_rel_median"], "{:.0f} %"),
                     _frac(c["lost"])])
    return rows


def render_markdown(result: dict[str, Any]) -> str:
    m = result["meta"]
    agg = result["aggregate"]
    t = agg["total"].get("timings_median", {})
    lines = [f"`{m['command']}` — {m['n_demos']} demos of the **{m['split']}** split ({m['preset']}, dataset seed {m['seed']}, "
             f"{m['width']}x{m['height']}); S_s / S_h with the first caption (hard grounder, GloVe) and vision-only; joint "
             f"figures with the caption, over the true joints found. {m['seconds']:.0f} s in total ({m['workers']} workers; "
             f"rendering {m['render_s']:.0f} s). Median time per demo: "
             + ", ".join(f"{k} {v:.2f} s" for k, v in t.items() if v is not None) + ".", ""]
    lines.append("| " + " | ".join(HEAD) + " |")
    lines.append("|" + "---|" * len(HEAD))
    for r in table_rows(agg):
        lines.append("| " + " | ".join(r) + " |")
    lost = agg["total"].get("lost_to", {})
    if lost:
        n = sum(lost.values())
        lines += ["", f"The {n} true parts vision did not report, by the rule that rejected a candidate matching them:", "",
                  "| rule | true parts | families (parts) |", "|---|---|---|"]
        for rule, k in lost.items():
            fams = sorted(((s["lost_to"].get(rule, 0), f) for f, s in agg["families"].items() if s["lost_to"].get(rule)),
                          reverse=True)
            lines.append(f"| {rule} | {k} | " + ", ".join(f"{f} ({c})" for c, f in fams) + " |")
    rej = agg["total"].get("rejections", {})
    if rej:
        lines += ["", "How selective each rule is: the candidates it rejected that match a true part, and the others:", "",
                  "| rule | true parts rejected | other candidates rejected |", "|---|---|---|"]
        lines += [f"| {rule} | {a} | {b} |" for rule, (a, b) in rej.items()]
    if agg["total"]["failed"]:
        lines.append("")
        lines.append(f"{agg['total']['failed']} demo(s) failed: " + "; ".join(
            f"{d['name']}: {d['error']}" for d in result["demos"] if "error" in d))
    return "\n".join(lines) + "\n"


def bar_chart(result: dict[str, Any]) -> bytes:
    """S_s and S_h per family, vision-only and with the caption, as a PNG."""
    import cv2

    fams = list(result["aggregate"]["families"].items()) + [("total", result["aggregate"]["total"])]
    W, H = 120 + 90 * len(fams), 360
    img = np.full((H, W, 3), 255, np.uint8)
    y0, y1 = 40, H - 70
    cv2.putText(img, f"objects benchmark, {result['meta']['split']} split: S_s / S_h (%)", (10, 24),
                cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for v in (0, 25, 50, 75, 100):
        y = int(y1 - (y1 - y0) * v / 100)
        cv2.line(img, (60, y), (W - 10, y), (220, 220, 220), 1)
        cv2.putText(img, str(v), (25, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
    cols = [("vision", "s_s", (200, 170, 120)), ("caption", "s_s", (160, 90, 30)), ("vision", "s_h", (150, 210, 150)),
            ("caption", "s_h", (40, 130, 40))]
    for i, (name, s) in enumerate(fams):
        x = 70 + 90 * i
        for k, (mode, key, col) in enumerate(cols):
            n, d = s[mode][key]
            v = 100.0 * n / d if d else 0.0
            cv2.rectangle(img, (x + 18 * k, int(y1 - (y1 - y0) * v / 100)), (x + 18 * k + 15, y1), col, -1)
        cv2.putText(img, name.split(":")[-1][:11], (x, y1 + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (mode, key, col) in enumerate(cols):
        x = 70 + 160 * k
        cv2.rectangle(img, (x, H - 30), (x + 14, H - 16), col, -1)
        cv2.putText(img, f"{key.upper()} {mode}", (x + 18, H - 18), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img[:, :, ::-1])
    return buf.tobytes()


def preset_for(split: str, quick: bool) -> str:
    if split not in SPLITS:
        raise InputError(f"--split: expected one of {', '.join(SPLITS)}, got {split!r}")
    if quick and split != "test":
        raise InputError("--quick: the quick set is a subset of the test split (give --split test)")
    return "objects-quick" if quick else f"objects-{split}"


def run_objects_bench(paths: list[Path], workers: int, meta: dict[str, Any],
                      progress: Callable[[dict[str, Any]], None] | None = None,
                      executor: str = "local", address: str | None = None,
                      vision: dict[str, Any] | None = None) -> dict[str, Any]:
    t = time.perf_counter()
    demos = evaluate_many(paths, workers, progress, executor, address, vision)
    return {"meta": {**meta, "n_demos": len(demos), "evaluate_s": time.perf_counter() - t},
            "aggregate": aggregate(demos), "demos": demos}


def write_outputs(result: dict[str, Any], out: str | os.PathLike) -> list[Path]:
    from kinograph.eval.paper import _json_default
    from kinograph.io.atomic import write_bytes, write_text

    out = Path(out)
    files = [out / "objects.md", out / "objects.json", out / "objects.png"]
    write_text(files[0], render_markdown(result))
    write_text(files[1], json.dumps(result, indent=1, default=_json_default) + "\n")
    write_bytes(files[2], bar_chart(result))
    return files
