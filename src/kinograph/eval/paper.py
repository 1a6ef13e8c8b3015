"""``kinograph bench --preset paper``: the paper's Tables I and II on the simulated 28 demos.

Per demo (one process each with ``workers`` > 1):

    Demo ─► vision (once) ─► part match to groundtruth.json parts and to the AprilTag tracks
         ─► AprilTag graph G* (kinograph.vision.tags.tag_graph, the paper's ground-truth path)
         ─► fit_pairs (once) ─► fuse × {vision only, dictionary, hard, soft (GloVe; MiniLM if
            installed)} × 5 captions ─► every graph scored against groundtruth.json and G*

then the per-object aggregates (Table I: N*, N_v, S_v, S_h, S_s, e_param; Table II: Success /
Ambig. / WA ...), rendered as rich tables, markdown (beside the paper's own numbers), JSON and a
bar chart PNG. Metrics and corner cases: :mod:`kinograph.eval.metrics`, docs/evaluation.md.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinograph.errors import InputError, KinographError
from kinograph.eval.metrics import (
    OUTCOMES,
    MatchConfig,
    classify,
    edge_language,
    label_score,
    map_parts,
    score_graph,
)
from kinograph.fusion import FusionConfig
from kinograph.vision.config import VisionConfig

# The paper's rows, in its order, and our built-in object for each.
PAPER_OBJECTS = ("door", "chair", "refrigerator", "microwave", "drawer", "monitor", "bicycle", "office_chair")
LABELS = {"door": "Door", "chair": "Chair", "refrigerator": "Refrigerator", "microwave": "Microwave",
          "drawer": "Drawer", "monitor": "Monitor", "bicycle": "Bicycle", "office_chair": "Chair (office, 2-part)"}
SINGLE_PART = {"door", "chair", "refrigerator", "microwave"}

# Table I of the paper: N*, N_v list, S_v, vision-only S_h, S_s, ours S_h, S_s, e_param (deg)
PAPER_TABLE1: dict[str, dict[str, Any]] = {
    "door": {"n_truth": 1, "n_vision": [1, 1], "s_v": (2, 2), "vision_s_h": (2, 2), "vision_s_s": (2, 2),
             "ours_s_h": (2, 2), "ours_s_s": (2, 2), "e_param": 1.86},
    "chair": {"n_truth": 1, "n_vision": [1, 1, 1], "s_v": (3, 3), "vision_s_h": (2, 3), "vision_s_s": (2, 3),
              "ours_s_h": (3, 3), "ours_s_s": (3, 3), "e_param": 3.34},
    "refrigerator": {"n_truth": 1, "n_vision": [1, 1, 1, 1], "s_v": (4, 4), "vision_s_h": (3, 4),
                     "vision_s_s": (3, 4), "ours_s_h": (4, 4), "ours_s_s": (4, 4), "e_param": 5.74},
    "microwave": {"n_truth": 1, "n_vision": [1, 1], "s_v": (2, 2), "vision_s_h": (2, 2), "vision_s_s": (2, 2),
                  "ours_s_h": (2, 2), "ours_s_s": (2, 2), "e_param": 2.02},
    "drawer": {"n_truth": 2, "n_vision": [1, 2], "s_v": (1, 2), "vision_s_h": (0, 2), "vision_s_s": (1, 2),
               "ours_s_h": (1, 2), "ours_s_s": (2, 2), "e_param": 0.11},
    "monitor": {"n_truth": 3, "n_vision": [1, 1, 1, 1, 3, 3], "s_v": (2, 6), "vision_s_h": (1, 6),
                "vision_s_s": (4, 6), "ours_s_h": (2, 6), "ours_s_s": (6, 6), "e_param": 7.27},
    "bicycle": {"n_truth": 3, "n_vision": [1, 2, 2, 2, 2, 2], "s_v": (0, 6), "vision_s_h": (0, 6),
                "vision_s_s": (3, 6), "ours_s_h": (0, 6), "ours_s_s": (6, 6), "e_param": 11.33},
    "office_chair": {"n_truth": 2, "n_vision": [1, 2, 2], "s_v": (2, 3), "vision_s_h": (0, 3),
                     "vision_s_s": (1, 3), "ours_s_h": (2, 3), "ours_s_s": (3, 3), "e_param": 3.05},
}
# Table II of the paper (5 captions per video): manual dictionary Success / Ambig.; word embedding
# (soft alignment) Success / Ambig. / WA — copied as printed (its rows need not sum to the total).
PAPER_TABLE2: dict[str, dict[str, tuple[int, int]]] = {
    "door": {"dict_success": (10, 10), "dict_ambiguous": (0, 10), "emb_success": (10, 10), "emb_ambiguous": (0, 10), "emb_wa": (0, 10)},
    "chair": {"dict_success": (12, 15), "dict_ambiguous": (3, 15), "emb_success": (10, 15), "emb_ambiguous": (3, 15), "emb_wa": (2, 15)},
    "refrigerator": {"dict_success": (17, 20), "dict_ambiguous": (3, 20), "emb_success": (17, 20), "emb_ambiguous": (3, 20), "emb_wa": (0, 20)},
    "microwave": {"dict_success": (10, 10), "dict_ambiguous": (0, 10), "emb_success": (10, 10), "emb_ambiguous": (0, 10), "emb_wa": (0, 10)},
    "drawer": {"dict_success": (10, 10), "dict_ambiguous": (0, 10), "emb_success": (10, 10), "emb_ambiguous": (0, 10), "emb_wa": (2, 10)},
    "monitor": {"dict_success": (29, 30), "dict_ambiguous": (1, 30), "emb_success": (29, 30), "emb_ambiguous": (1, 30), "emb_wa": (0, 30)},
    "bicycle": {"dict_success": (27, 30), "dict_ambiguous": (3, 30), "emb_success": (19, 30), "emb_ambiguous": (9, 30), "emb_wa": (5, 30)},
    "office_chair": {"dict_success": (10, 15), "dict_ambiguous": (5, 15), "emb_success": (10, 15), "emb_ambiguous": (5, 15), "emb_wa": (0, 15)},
}

TRUTHS = ("groundtruth", "tags", "oracle")
TRUTH_LABELS = {"groundtruth": "groundtruth.json", "tags": "AprilTag graph G*",
                "oracle": "groundtruth.json, spurious vision parts removed (diagnostic)"}
OURS = "hard-glove"   # the paper's Table I: embedding grounder with hard alignment, first caption


@dataclass(frozen=True)
class Grounding:
    """One language configuration of Table II: grounder name and embedding backend."""

    grounder: str
    backend: str = "glove"

    @property
    def key(self) -> str:
        return "dictionary" if self.grounder == "dictionary" else f"{self.grounder}-{self.backend}"


def default_groundings() -> tuple[Grounding, ...]:
    """dictionary, hard/soft GloVe, and hard/soft MiniLM when that optional extra is installed."""
    from kinograph.language.embeddings import minilm_available

    g = [Grounding("dictionary"), Grounding("hard", "glove"), Grounding("soft", "glove")]
    if minilm_available():
        g += [Grounding("hard", "minilm"), Grounding("soft", "minilm")]
    return tuple(g)


def parse_groundings(text: str | None) -> tuple[Grounding, ...] | None:
    """``"dictionary,hard-glove,soft-minilm"`` -> Groundings (None/empty -> None = the default set)."""
    if not text or not text.strip():
        return None
    from kinograph.language.embeddings import BACKENDS, minilm_available
    from kinograph.language.grounders import GROUNDERS

    out = []
    for item in (x.strip().lower() for x in text.split(",") if x.strip()):
        name, _, backend = item.partition("-")
        backend = backend or "glove"
        if name not in GROUNDERS or backend not in BACKENDS:
            raise InputError(f"--groundings: unknown {item!r} (use dictionary, hard-glove, soft-glove, hard-minilm, soft-minilm)")
        if backend == "minilm" and not minilm_available():
            raise InputError(f"--groundings: {item!r} needs the optional MiniLM extra, which is not installed")
        g = Grounding(name, "glove" if name == "dictionary" else backend)
        if g not in out:
            out.append(g)
    return tuple(out)


@dataclass(frozen=True)
class BenchConfig:
    """Settings of one bench run. noun_evidence: let head nouns resolve ambiguous verbs (the
    product's default; False = the paper's verbs-only grounding). tags: also build and score
    against the AprilTag graph G*. groundings: Table II language configurations (None = default)."""

    vision: VisionConfig = field(default_factory=VisionConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    noun_evidence: bool = True
    tags: bool = True
    groundings: tuple[Grounding, ...] | None = None


# ----------------------------------------------------------------------------------------------
# input
def find_demos(data: str | os.PathLike) -> list[Path]:
    """Demo directories of a dataset: from ``index.json`` if present, else every sub-directory with a
    camera.json. Raises InputError for a missing directory or one holding no demo."""
    root = Path(data)
    if not root.is_dir():
        raise InputError(f"{root}: no such dataset directory")
    idx = root / "index.json"
    if idx.is_file():
        index = _read_index(idx)
        demos = index.get("demos") if isinstance(index, dict) else None
        if not isinstance(demos, list):
            raise InputError(f"{idx}: not a dataset index (expected an object with a \"demos\" list)")
        if not demos:
            raise InputError(f"{idx}: lists no demonstrations")
        names: list[str] = []
        for k, d in enumerate(demos):
            name = d.get("name") if isinstance(d, dict) else None
            # a demo is a sub-directory of the dataset, listed once
            if not isinstance(name, str) or not name or name != Path(name).name or name in (".", ".."):
                raise InputError(f"{idx}: demos[{k}]: \"name\" must be the name of a sub-directory, got {name!r}")
            if name in names:
                raise InputError(f"{idx}: demos[{k}]: {name!r} is listed twice")
            names.append(name)
        paths = [root / n for n in names]
        for p in paths:
            if not p.is_dir():
                raise InputError(f"{p}: listed in index.json but missing")
        return paths
    paths = sorted(p for p in root.iterdir() if p.is_dir() and (p / "camera.json").is_file())
    if not paths:
        raise InputError(f"{root}: no demonstrations found (expected sub-directories with camera.json)")
    return paths


def _read_index(idx: Path) -> Any:
    """A dataset's index.json, parsed (InputError for unreadable text or invalid JSON)."""
    from kinograph.io.demo import read_text_file

    try:
        return json.loads(read_text_file(idx))
    except ValueError as e:
        raise InputError(f"{idx}: not a dataset index (invalid JSON: {e})") from None


def dataset_preset(data: str | os.PathLike) -> str | None:
    """The preset a dataset directory was rendered from (``kinograph dataset`` writes it into
    index.json), or None when it has no index or the index names no preset."""
    idx = Path(data) / "index.json"
    if not idx.is_file():
        return None
    index = _read_index(idx)
    preset = index.get("preset") if isinstance(index, dict) else None
    return preset if isinstance(preset, str) and preset else None


def check_demo(path: Path):
    """Open a demo and check it has what the bench needs; returns the Demo."""
    from kinograph.io.demo import Demo

    demo = Demo.open(path)
    if not demo.has_groundtruth:
        raise InputError(f"{path / 'groundtruth.json'}: missing (the bench scores against it)")
    gt = demo.groundtruth
    if gt.n_parts == 0:
        raise InputError(f"{path / 'groundtruth.json'}: no moving part")
    if not demo.captions:
        raise InputError(f"{path / 'captions.txt'}: missing or empty (Table II needs the captions)")
    return demo


# ----------------------------------------------------------------------------------------------
# one demo
def evaluate_demo(path: str | os.PathLike, config: BenchConfig = BenchConfig(),
                  progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Everything the tables need from one demo, as a JSON-ready dict (see docs/evaluation.md)."""
    from kinograph.fusion import fuse
    from kinograph.kinematics import fit_pairs
    from kinograph.language import ground, make_grounder, parse_caption
    from kinograph.fusion import caption_names
    from kinograph.pipeline import scene_fusion_config
    from kinograph.vision import perceive

    path = Path(path)
    demo = check_demo(path)
    gt = demo.groundtruth
    groundings = config.groundings or default_groundings()
    timings: dict[str, float] = {}

    t = time.perf_counter()
    perception = perceive(demo, config.vision, progress)
    timings["vision"] = time.perf_counter() - t
    part_tracks = {p.name: p.track for p in perception.parts}
    fusion_config = scene_fusion_config(config.fusion, perception)

    truths: dict[str, dict[str, Any]] = {}
    t = time.perf_counter()
    match_gt = map_parts(part_tracks, gt.parts, config.match)
    truths["groundtruth"] = {"graph": gt.graph, "mapping": match_gt.mapping, "n_truth": gt.n_parts}
    tag_info: dict[str, Any] = {"available": False}
    if config.tags:
        from kinograph.vision.tags import tag_graph

        try:
            tg = tag_graph(demo, config.fusion.fit)
        except KinographError as e:  # no tag seen: G* cannot be built for this demo
            tag_info["error"] = str(e)
        else:
            tag_tracks = {f"tag{i}": tr for i, tr in tg.tracks.items()}
            match_tag = map_parts(part_tracks, tag_tracks, config.match)
            truths["tags"] = {"graph": tg.graph, "mapping": match_tag.mapping, "n_truth": tg.n_tags}
            tag_to_part = {f"tag{i}": p for i, p in tg.tag_parts.items()}
            agree = score_graph(tg.graph, gt.graph, tag_to_part, n_truth=gt.n_parts)
            tag_info = {"available": True, "n_tags": tg.n_tags, "detections": {str(k): v for k, v in tg.detections.items()},
                        "graph": [[j.parent, j.child, j.type] for j in tg.graph.joints],
                        "match": {"mapping": match_tag.mapping, "spurious": list(match_tag.spurious),
                                  "errors": list(match_tag.errors)},
                        "vs_groundtruth": {"s_h": agree.s_h, "s_s": agree.s_s, "e_param_deg": agree.e_param_deg}}
    timings["tags"] = time.perf_counter() - t

    runs: list[dict[str, Any]] = []
    n_v = perception.n_parts
    keys: list[tuple[str, int | None]] = [("vision", None)] + [(gr.key, k) for gr in groundings
                                                                 for k in range(len(demo.captions))]
    timings.update(fit=0.0, language=0.0, fusion=0.0)
    mentions: dict[tuple[str, int | None], list] = {("vision", None): []}
    if n_v > 0:
        t = time.perf_counter()
        parsed = [parse_caption(c, f"{path / 'captions.txt'} line {i + 1}") for i, c in enumerate(demo.captions)]
        grounders = {gr.key: make_grounder(gr.grounder, gr.backend) for gr in groundings}
        for key, g in grounders.items():
            for k, p in enumerate(parsed):
                mentions[(key, k)] = ground(p, g, config.noun_evidence)
        timings["language"] = time.perf_counter() - t

    def estimate(names: list[str]) -> dict[tuple[str, int | None], tuple[Any, str | None, dict[str, str]]]:
        """Vision-only and fused graphs over the world + the parts ``names``, each with its error
        message (or None) and the URDF link names its caption gives (part -> noun)."""
        if not names:
            return {key: (None, None, {}) for key in keys}
        tracks = {k: v for k, v in perception.tracks().items() if k == "world" or k in names}
        t = time.perf_counter()
        selections = fit_pairs(tracks, fusion_config.fit)
        timings["fit"] += time.perf_counter() - t
        t = time.perf_counter()
        out = {}
        for key in keys:
            try:
                fused = fuse(tracks, mentions[key], config=fusion_config, selections=selections, frame="camera0")
                # the link names learn writes (fusion.caption_names)
                labels = caption_names(fused, tracks)
                out[key] = (fused.graph, None, labels)
            except KinographError as e:
                out[key] = (None, str(e), {})
        timings["fusion"] += time.perf_counter() - t
        return out

    all_parts = [p.name for p in perception.parts]
    graphs = estimate(all_parts)
    # diagnostic: the same pipeline with the spurious clusters (no groundtruth match) removed
    kept = [p for p in all_parts if p in match_gt.mapping]
    oracle = graphs if kept == all_parts else estimate(kept)

    t = time.perf_counter()
    for key in keys:
        graph, err, labels = graphs[key]
        run: dict[str, Any] = {"grounding": key[0], "caption": key[1]}
        if err:
            run["error"] = err
        if graph is not None:
            run["edges"] = [[j.parent, j.child, j.type, j.evidence] for j in graph.joints]
        if key[0] != "vision" and graph is not None:
            run["labels"] = labels
            run["label_score"] = label_score(labels, match_gt.mapping, list(gt.parts))
        scored = [(name, graph, tr, n_v) for name, tr in truths.items()]
        scored.append(("oracle", oracle[key][0], truths["groundtruth"], len(kept)))
        for name, g, tr, nv in scored:
            s = score_graph(g, tr["graph"], tr["mapping"], n_vision=nv, n_truth=tr["n_truth"])
            d = s.to_dict()
            if key[0] != "vision":
                d["outcome"] = classify(s, edge_language(g) if g is not None else {}, dictionary=(key[0] == "dictionary"))
            run[name] = d
        runs.append(run)
    timings["score"] = time.perf_counter() - t

    return {
        "name": path.name,
        "path": str(path),
        "object": gt.object or path.name.rsplit("_", 1)[0],
        "n_frames": demo.n_frames,
        "size": [demo.camera.width, demo.camera.height],
        "n_truth": gt.n_parts,
        "n_vision": n_v,
        "n_vision_by_source": {src: sum(p.source == src for p in perception.parts) for src in ("features", "depth", "latent")},
        "up": None if fusion_config.fit.up is None else list(fusion_config.fit.up),  # the vertical held to
        "captions": list(demo.captions),
        "match": {"mapping": match_gt.mapping, "spurious": list(match_gt.spurious), "errors": list(match_gt.errors)},
        "rejected": [{"cluster": r.cluster, "reason": r.reason} for r in perception.rejected],
        "tags": tag_info,
        "groundings": [g.key for g in groundings],
        "runs": runs,
        "timings": timings,
    }


def _evaluate_worker(path: str, config: BenchConfig) -> dict[str, Any]:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        return evaluate_demo(path, config)
    except KinographError as e:
        return {"path": path, "error": str(e)}


def evaluate_all(paths: list[Path], config: BenchConfig = BenchConfig(), workers: int = 1,
                 progress: Callable[[dict[str, Any]], None] | None = None,
                 frame_progress: Callable[[int, int], None] | None = None,
                 executor: str = "local", address: str | None = None) -> list[dict[str, Any]]:
    """``evaluate_demo`` over ``paths``, in ``workers`` processes (spawned) when > 1, or as Ray
    tasks (``executor`` ``ray``, :mod:`kinograph.eval.executor`; ``address``: a cluster). Demos
    are checked up front so bad input fails before any long work."""
    from kinograph.eval.executor import check_executor

    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    check_executor(executor, workers, address)
    for p in paths:
        check_demo(p)
    from dataclasses import replace

    gs = config.groundings or default_groundings()  # resolved once so every worker uses the same set
    if Grounding("hard", "glove") not in gs:  # Table I's "ours"
        gs = (*gs, Grounding("hard", "glove"))
    config = replace(config, groundings=tuple(gs))
    out: list[dict[str, Any]] = []
    if executor == "local" and (workers == 1 or len(paths) == 1):
        for p in paths:
            r = evaluate_demo(p, config, frame_progress)
            out.append(r)
            if progress:
                progress(r)
    else:
        from kinograph.eval.executor import make_executor

        with make_executor(executor, workers, address) as ex:
            for _, r in ex.map_unordered(_evaluate_worker, [(str(p), config) for p in paths]):
                if "error" in r and "runs" not in r:
                    raise InputError(r["error"])
                out.append(r)
                if progress:
                    progress(r)
    order = {str(p): i for i, p in enumerate(paths)}
    out.sort(key=lambda r: order.get(r["path"], 0))
    return out


# ----------------------------------------------------------------------------------------------
# aggregation
def _frac(xs: list[bool]) -> list[int]:
    return [int(sum(bool(x) for x in xs)), len(xs)]


def _object_order(objs: list[str]) -> list[str]:
    return [o for o in PAPER_OBJECTS if o in objs] + sorted(o for o in objs if o not in PAPER_OBJECTS)


def _run(d: dict[str, Any], key: str, caption: int | None) -> dict[str, Any]:
    return next(r for r in d["runs"] if r["grounding"] == key and r["caption"] == caption)


def aggregate(demos: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-object Table I and Table II rows (against each truth), plus totals."""
    objs = _object_order(sorted({d["object"] for d in demos}))
    groundings = demos[0]["groundings"] if demos else []
    table1: dict[str, Any] = {}
    table2: dict[str, Any] = {}
    for truth in TRUTHS:
        rows = []
        for o in objs:
            ds = [d for d in demos if d["object"] == o]
            have = [d for d in ds if truth in _run(d, "vision", None)]
            if not have:
                continue
            vis = [_run(d, "vision", None)[truth] for d in have]
            ours = [_run(d, OURS, 0)[truth] for d in have] if OURS in groundings else []
            e = [s["e_param_deg"] for s in ours if s["e_param_deg"] is not None]
            ev = [s["e_param_deg"] for s in vis if s["e_param_deg"] is not None]
            rows.append({
                "object": o, "label": LABELS.get(o, o), "demos": len(have), "n_truth": sorted({s["n_truth"] for s in vis}),
                "n_vision": [s["n_vision"] for s in vis], "s_v": _frac([s["s_v"] for s in vis]),
                "vision_s_h": _frac([s["s_h"] for s in vis]), "vision_s_s": _frac([s["s_s"] for s in vis]),
                "ours_s_h": _frac([s["s_h"] for s in ours]), "ours_s_s": _frac([s["s_s"] for s in ours]),
                "e_param": float(np.mean(e)) if e else None, "e_param_n": len(e),
                "vision_e_param": float(np.mean(ev)) if ev else None,
            })
        if rows:
            tot = {k: [sum(r[k][0] for r in rows), sum(r[k][1] for r in rows)]
                   for k in ("s_v", "vision_s_h", "vision_s_s", "ours_s_h", "ours_s_s")}
            es = [r["e_param"] for r in rows if r["e_param"] is not None]
            tot["e_param"] = float(np.mean(es)) if es else None  # per-object average, as the paper's 4.3°
            table1[truth] = {"rows": rows, "total": tot}
        rows2 = []
        for o in objs:
            ds = [d for d in demos if d["object"] == o]
            row: dict[str, Any] = {"object": o, "label": LABELS.get(o, o)}
            n = 0
            for g in groundings:
                outs = [r[truth]["outcome"] for d in ds for r in d["runs"] if r["grounding"] == g and truth in r]
                n = max(n, len(outs))
                row[g] = {k: [outs.count(k), len(outs)] for k in OUTCOMES}
            if n:
                rows2.append(row)
        if rows2:
            tot2 = {g: {k: [sum(r[g][k][0] for r in rows2), sum(r[g][k][1] for r in rows2)] for k in OUTCOMES}
                    for g in groundings}
            table2[truth] = {"rows": rows2, "total": tot2}
    tags_agree = [d["tags"]["vs_groundtruth"] for d in demos if d["tags"].get("available")]
    return {
        "table1": table1, "table2": table2, "groundings": groundings, "labels": _label_table(demos, objs, groundings),
        "tag_graph_vs_groundtruth": {"demos": len(tags_agree), "of": len(demos),
                                     "s_h": _frac([a["s_h"] for a in tags_agree]),
                                     "s_s": _frac([a["s_s"] for a in tags_agree])},
    }


def _label_table(demos: list[dict[str, Any]], objs: list[str], groundings: list[str]) -> dict[str, Any]:
    """Per object and grounding, summed over its demos' captions: URDF link names right / parts
    named (matched parts only, :func:`kinograph.eval.metrics.label_score`), of the matched parts."""
    keys = ("right", "named", "matched")

    def total(runs: list[dict[str, Any]]) -> dict[str, int]:
        return {k: sum(r["label_score"][k] for r in runs) for k in keys}

    rows = []
    for o in objs:
        ds = [d for d in demos if d["object"] == o]
        row: dict[str, Any] = {"object": o, "label": LABELS.get(o, o)}
        for g in groundings:
            row[g] = total([r for d in ds for r in d["runs"] if r["grounding"] == g and "label_score" in r])
        if any(row[g]["matched"] for g in groundings):
            rows.append(row)
    tot = {g: {k: sum(r[g][k] for r in rows) for k in keys} for g in groundings}
    return {"rows": rows, "total": tot}


def label_rows(agg: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the link-name table: per grounding "right / named (matched)"."""
    t = agg.get("labels") or {}
    gs = agg["groundings"]
    head = ["Object", *gs]

    def cell(c: dict[str, int]) -> str:
        return f"{c['right']} / {c['named']} ({c['matched']})"

    rows = [[r["label"], *[cell(r[g]) for g in gs]] for r in t.get("rows", [])]
    if rows:
        rows.append(["**Total**", *[f"**{cell(t['total'][g])}**" for g in gs]])
    return head, rows


def stage_times(demos: list[dict[str, Any]]) -> dict[str, float]:
    """Seconds per stage summed over demos (CPU-side; with workers > 1 they overlap in wall time)."""
    out: dict[str, float] = {}
    for d in demos:
        for k, v in d["timings"].items():
            out[k] = out.get(k, 0.0) + float(v)
    return out


# ----------------------------------------------------------------------------------------------
# rendering
def _f(x: list[int] | tuple[int, int] | None) -> str:
    return "—" if not x else f"{x[0]}/{x[1]}"


def _deg(x: float | None) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.2f}°"


def table1_rows(agg: dict[str, Any], truth: str) -> tuple[list[str], list[list[str]]]:
    """Header and string rows of Table I (ours beside the paper) for one truth."""
    head = ["Object", "N*", "N_v", "S_v", "vision S_h", "vision S_s", "ours S_h", "ours S_s", "e_param",
            "paper N_v", "paper S_v", "paper vision S_h/S_s", "paper ours S_h/S_s", "paper e_param"]
    t = agg["table1"].get(truth)
    rows = []
    if not t:
        return head, rows
    for r in t["rows"]:
        p = PAPER_TABLE1.get(r["object"])
        rows.append([r["label"], ",".join(map(str, r["n_truth"])), ",".join(map(str, r["n_vision"])), _f(r["s_v"]),
                     _f(r["vision_s_h"]), _f(r["vision_s_s"]), _f(r["ours_s_h"]), _f(r["ours_s_s"]), _deg(r["e_param"]),
                     ",".join(map(str, p["n_vision"])) if p else "—", _f(p["s_v"]) if p else "—",
                     f"{_f(p['vision_s_h'])} / {_f(p['vision_s_s'])}" if p else "—",
                     f"{_f(p['ours_s_h'])} / {_f(p['ours_s_s'])}" if p else "—", _deg(p["e_param"]) if p else "—"])
    tot = t["total"]
    present = [r["object"] for r in t["rows"]]
    ps = [PAPER_TABLE1[o] for o in present if o in PAPER_TABLE1]

    def psum(k):
        return [sum(p[k][0] for p in ps), sum(p[k][1] for p in ps)] if ps else None

    pe = float(np.mean([p["e_param"] for p in ps])) if ps else None
    rows.append(["**Total**", "", "", _f(tot["s_v"]), _f(tot["vision_s_h"]), _f(tot["vision_s_s"]), _f(tot["ours_s_h"]),
                 _f(tot["ours_s_s"]), _deg(tot["e_param"]), "", _f(psum("s_v")),
                 f"{_f(psum('vision_s_h'))} / {_f(psum('vision_s_s'))}", f"{_f(psum('ours_s_h'))} / {_f(psum('ours_s_s'))}",
                 _deg(pe)])
    return head, rows


T2_COLS = ("success", "ambiguous", "wa", "vision", "other")


def table2_rows(agg: dict[str, Any], truth: str) -> tuple[list[str], list[list[str]]]:
    """Header and string rows of Table II. One cell per grounding: the counts of
    Success · Ambig. · WA · Vision · Other over the (demo, caption) runs, then the paper's
    dictionary (Success · Ambig.) and soft-embedding (Success · Ambig. · WA) numbers."""
    t = agg["table2"].get(truth)
    gs = agg["groundings"]
    head = ["Object", "runs", *gs, "paper dict.", "paper emb. (soft)"]
    rows: list[list[str]] = []
    if not t:
        return head, rows

    def cell(c):
        return " · ".join(str(c[k][0]) for k in T2_COLS)

    def n_runs(row):
        return str(max(row[g]["success"][1] for g in gs)) if gs else "0"

    for r in t["rows"]:
        p = PAPER_TABLE2.get(r["object"])
        rows.append([r["label"], n_runs(r), *[cell(r[g]) for g in gs],
                     f"{p['dict_success'][0]} · {p['dict_ambiguous'][0]} (of {p['dict_success'][1]})" if p else "—",
                     f"{p['emb_success'][0]} · {p['emb_ambiguous'][0]} · {p['emb_wa'][0]}" if p else "—"])
    present = [r["object"] for r in t["rows"] if r["object"] in PAPER_TABLE2]

    def psum(k):
        return sum(PAPER_TABLE2[o][k][0] for o in present)

    n_p = sum(PAPER_TABLE2[o]["dict_success"][1] for o in present)
    rows.append(["**Total**", n_runs(t["total"]), *[cell(t["total"][g]) for g in gs],
                 f"{psum('dict_success')} · {psum('dict_ambiguous')} (of {n_p})",
                 f"{psum('emb_success')} · {psum('emb_ambiguous')} · {psum('emb_wa')}"])
    return head, rows


T2_LEGEND = ("Cells: Success · Ambig. · WA · Vision · Other (counts over demos × 5 captions; WA is always 0 for the "
             "dictionary). Success = correct graph on the sub-graph of parts vision found (S_s, the paper's footnote). "
             "Ambig. = a wrongly typed edge whose verbs are ambiguous (or misleading) in the paper's dictionary, or that "
             "got no mention. WA = the dictionary is clear and right, the embedding grounder called the verb ambiguous "
             "or wrong. Vision = no part, a spurious part, or a wrong structure (language cannot help). Other = the "
             "caption was clear and right but vision outweighed it. The paper's embedding column is soft alignment "
             "and its rows need not sum to the total (copied as printed).")


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def render_markdown(result: dict[str, Any]) -> str:
    """The markdown report (both tables against both truths, beside the paper's numbers)."""
    agg = result["aggregate"]
    meta = result["meta"]
    out = [f"## Paper benchmark (`{meta['command']}`)", "",
           f"{meta['n_demos']} demos, {meta['size'][0]}x{meta['size'][1]}, frames: {meta['frames'] or 'natural length'}, "
           f"noun evidence {'on' if meta['noun_evidence'] else 'off'}; total {meta['seconds']:.0f} s "
           f"(render {meta['render_s']:.0f} s, evaluation {meta['evaluate_s']:.0f} s, {meta['workers']} workers). "
           f"\"ours\" = hard grounder, GloVe, first (detailed) caption. "
           f"\"spurious vision parts removed\" is a diagnostic, not the paper's metric: the same pipeline run on "
           f"the world and the vision parts that match a groundtruth part (N_v there counts those), to separate "
           f"segmentation errors from model selection.", ""]
    for truth in TRUTHS:
        head, rows = table1_rows(agg, truth)
        if rows:
            out += [f"### Table I — scored against {TRUTH_LABELS[truth]}", "", _md_table(head, rows), ""]
    tv = agg["tag_graph_vs_groundtruth"]
    out += [f"G* (AprilTag path) itself agrees with groundtruth.json: S_h {_f(tv['s_h'])}, S_s {_f(tv['s_s'])} "
            f"({tv['demos']} of {tv['of']} demos had tags detected).", ""]
    for truth in TRUTHS:
        head, rows = table2_rows(agg, truth)
        if rows:
            out += [f"### Table II — 5 captions per demo, scored against {TRUTH_LABELS[truth]}", "",
                    _md_table(head, rows), ""]
    out += [T2_LEGEND, ""]
    head, rows = label_rows(agg)
    if rows:
        out += ["### URDF link names — 5 captions per demo", "",
                "Not a metric of the paper. Each cell: links whose name (the caption's noun on that part) names "
                "the groundtruth part it matched / matched parts the caption named (matched parts, summed over the "
                "runs). A noun names a part when its head word is the part's and no other part shares more of its "
                "words (\"back wheel\" is not the front wheel; \"oven door\" is the microwave door; the whole "
                "object, \"monitor\", names no part).", "", _md_table(head, rows), ""]
    st = result["stages"]
    out += ["Time per stage (s, summed over demos): " + ", ".join(f"{k} {v:.0f}" for k, v in st.items()), ""]
    return "\n".join(out)


def rich_tables(result: dict[str, Any]) -> list[Any]:
    """rich Tables for the terminal (Table I and II against groundtruth.json, Table I against G*)."""
    from rich.table import Table

    agg = result["aggregate"]
    tables = []
    for truth in TRUTHS:
        head, rows = table1_rows(agg, truth)
        if rows:
            t = Table(title=f"Table I — vs {TRUTH_LABELS[truth]} (ours = hard/GloVe, caption 1)")
            for h in head:
                t.add_column(h, justify="left" if h == "Object" else "right")
            for r in rows:
                t.add_row(*[c.replace("**", "") for c in r])
            tables.append(t)
    for truth in ("groundtruth", "oracle"):
        head, rows = table2_rows(agg, truth)
        if rows:
            t = Table(title=f"Table II — 5 captions per demo vs {TRUTH_LABELS[truth]}",
                      caption="cells: Success · Ambig. · WA · Vision · Other (see bench.md for the definitions)")
            for h in head:
                t.add_column(h, justify="left" if h == "Object" else "right")
            for r in rows:
                t.add_row(*[c.replace("**", "") for c in r])
            tables.append(t)
    head, rows = label_rows(agg)
    if rows:
        t = Table(title="URDF link names — 5 captions per demo", caption="cells: right / named (matched parts); see bench.md")
        for h in head:
            t.add_column(h, justify="left" if h == "Object" else "right")
        for r in rows:
            t.add_row(*[c.replace("**", "") for c in r])
        tables.append(t)
    return tables


def bar_chart(result: dict[str, Any], truth: str = "groundtruth") -> bytes:
    """PNG (cv2 drawing): per object, S_h and S_s of vision-only, ours and the paper's ours, and
    Table II success rates per grounding."""
    import cv2

    agg = result["aggregate"]
    t1 = agg["table1"].get(truth, {"rows": []})["rows"]
    t2 = agg["table2"].get(truth, {"rows": []})["rows"]
    gs = agg["groundings"]
    W, H = 1400, 900
    img = np.full((H, W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    pal = [(180, 180, 180), (60, 60, 200), (120, 120, 120), (30, 30, 140), (60, 170, 60), (20, 110, 20),
           (200, 120, 40), (200, 60, 160), (40, 180, 200), (90, 90, 90)]

    def panel(y0, y1, title, groups, series, names):
        cv2.putText(img, title, (60, y0 + 22), font, 0.65, (0, 0, 0), 2, cv2.LINE_AA)
        top, bot, left, right = y0 + 60, y1 - 50, 70, W - 30
        for k in range(0, 5):
            y = int(bot - (bot - top) * k / 4)
            cv2.line(img, (left, y), (right, y), (225, 225, 225), 1)
            cv2.putText(img, f"{k * 25}%", (left - 50, y + 5), font, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
        n = max(len(groups), 1)
        gw = (right - left) / n
        bw = max(int(gw * 0.8 / max(len(series[0]) if series else 1, 1)), 2)
        for i, (label, vals) in enumerate(zip(groups, series)):
            x0 = int(left + i * gw + gw * 0.1)
            for s, v in enumerate(vals):
                if v is None:
                    continue
                x = x0 + s * bw
                yv = min(int(bot - (bot - top) * v), bot - 2)  # a 0 still shows as a sliver
                cv2.rectangle(img, (x, yv), (x + bw - 2, bot), pal[s % len(pal)], -1)
            cv2.putText(img, label[:14], (x0, bot + 20), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        lx = left
        for s, nm in enumerate(names):
            cv2.rectangle(img, (lx, y0 + 32), (lx + 14, y0 + 46), pal[s % len(pal)], -1)
            cv2.putText(img, nm, (lx + 18, y0 + 45), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
            lx += 24 + 8 * len(nm)
        cv2.line(img, (left, bot), (right, bot), (0, 0, 0), 1)

    def fr(x):
        return None if not x or not x[1] else x[0] / x[1]

    groups = [r["label"].split(" (")[0] + (" 2p" if r["object"] == "office_chair" else "") for r in t1]
    series = []
    for r in t1:
        p = PAPER_TABLE1.get(r["object"])
        series.append([fr(r["vision_s_h"]), fr(r["ours_s_h"]), fr(p["ours_s_h"]) if p else None,
                       fr(r["vision_s_s"]), fr(r["ours_s_s"]), fr(p["ours_s_s"]) if p else None])
    names = ["vision S_h", "ours S_h", "paper ours S_h", "vision S_s", "ours S_s", "paper ours S_s"]
    pal[:6] = [(200, 200, 200), (200, 90, 40), (240, 190, 150), (140, 140, 140), (40, 40, 190), (150, 150, 240)]
    panel(0, H // 2, f"Table I vs {TRUTH_LABELS[truth]}: fraction of demos", groups, series, names)
    groups2 = [r["label"].split(" (")[0] + (" 2p" if r["object"] == "office_chair" else "") for r in t2]
    series2 = [[fr(r[g]["success"]) for g in gs] + [fr(PAPER_TABLE2[r["object"]]["dict_success"]) if r["object"] in PAPER_TABLE2 else None,
                                                   fr(PAPER_TABLE2[r["object"]]["emb_success"]) if r["object"] in PAPER_TABLE2 else None]
               for r in t2]
    names2 = [f"{g} success" for g in gs] + ["paper dict.", "paper emb. (soft)"]
    saved = list(pal)
    pal[:] = [(60, 170, 60), (200, 90, 40), (40, 40, 190), (200, 60, 160), (40, 180, 200), (170, 220, 170), (150, 150, 240)]
    panel(H // 2, H, "Table II: caption success rate (5 captions x demos)", groups2, series2, names2)
    pal[:] = saved
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise KinographError("could not encode the bar chart PNG")
    return buf.tobytes()


# ----------------------------------------------------------------------------------------------
# the whole bench
def default_cache_dir(preset: str, seed: int, frames: int | None, width: int, height: int) -> Path:
    """Where a generated dataset is kept between runs ($XDG_CACHE_HOME/kinograph/bench/...), under
    the simulator's :func:`~kinograph.sim.dataset.render_version`."""
    from kinograph.sim.dataset import render_version

    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "kinograph" / "bench"
    return base / f"{preset}-s{seed}-{width}x{height}-f{frames or 'natural'}-r{render_version()}"


def ensure_dataset(preset: str, data: str | os.PathLike | None, seed: int, frames: int | None, width: int, height: int,
                   workers: int, progress: Callable[[dict], None] | None = None) -> tuple[Path, float, bool]:
    """The dataset directory to evaluate: ``data`` if given (must exist), else a cached rendering of
    ``preset`` (rendered now if absent). Returns (path, seconds spent rendering, rendered?)."""
    from kinograph.sim.dataset import PRESETS, build_dataset, jobs_for

    jobs_for(preset, seed)  # validates the preset name
    if data is not None:
        p = Path(data)
        if not p.is_dir():
            raise InputError(f"{p}: no such dataset directory (omit --data to generate the {preset} preset)")
        return p, 0.0, False
    cache = default_cache_dir(preset, seed, frames, width, height)
    if (cache / "index.json").is_file():
        return cache, 0.0, False
    t = time.perf_counter()
    others = [default_cache_dir(p, seed, frames, width, height) for p in PRESETS if p != preset]
    build_dataset(preset, cache, seed=seed, workers=workers, force=True, frames=frames, width=width, height=height,
                  progress=progress, reuse=[o for o in others if (o / "index.json").is_file()])
    return cache, time.perf_counter() - t, True


def write_outputs(result: dict[str, Any], out: str | os.PathLike, json_out: str | os.PathLike | None = None) -> dict[str, Path]:
    """bench.md, bench.json and bench.png into ``out`` (created; each file written atomically),
    plus the JSON at ``json_out`` if given."""
    from kinograph.io.atomic import write_bytes, write_text

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    files = {"markdown": out / "bench.md", "json": out / "bench.json", "png": out / "bench.png"}
    text = json.dumps(result, indent=1, default=_json_default) + "\n"
    write_text(files["markdown"], render_markdown(result))
    write_text(files["json"], text)
    write_bytes(files["png"], bar_chart(result))
    if json_out is not None:
        write_text(json_out, text)
        files["json_out"] = Path(json_out)
    return files


def _json_default(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def run_paper_bench(paths: list[Path], config: BenchConfig = BenchConfig(), workers: int = 1,
                    progress: Callable[[dict[str, Any]], None] | None = None,
                    frame_progress: Callable[[int, int], None] | None = None, meta: dict[str, Any] | None = None,
                    executor: str = "local", address: str | None = None) -> dict[str, Any]:
    """Evaluate ``paths`` and aggregate: the JSON document written to bench.json."""
    t = time.perf_counter()
    demos = evaluate_all(paths, config, workers, progress, frame_progress, executor, address)
    ev = time.perf_counter() - t
    sizes = sorted({tuple(d["size"]) for d in demos})
    m = {"n_demos": len(demos), "size": list(sizes[0]) if len(sizes) == 1 else [0, 0], "frames": None,
         "noun_evidence": config.noun_evidence, "workers": workers, "evaluate_s": ev, "render_s": 0.0,
         "seconds": ev, "command": "kinograph bench --preset paper", "match": {
             "max_translation_m": config.match.max_translation, "max_rotation_deg": math.degrees(config.match.max_rotation)}}
    m.update(meta or {})
    return {"meta": m, "aggregate": aggregate(demos), "stages": stage_times(demos), "demos": demos}


# ----------------------------------------------------------------------------------------------
# robustness over dataset seeds (kinograph bench seeds)


def seed_row(result: dict[str, Any], truth: str = "groundtruth") -> dict[str, Any]:
    """One seed's Table I totals (against ``truth``) and its per-object e_param."""
    t1 = result["aggregate"]["table1"][truth]
    tot = t1["total"]
    return {"seed": result["meta"].get("seed"), "n_demos": result["meta"]["n_demos"],
            **{k: tot[k] for k in ("s_v", "vision_s_h", "vision_s_s", "ours_s_h", "ours_s_s")},
            "e_param": tot["e_param"], "e_param_objects": sum(r["e_param"] is not None for r in t1["rows"]),
            "n_objects": len(t1["rows"])}


def seed_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and range over seeds of each count (and of e_param where defined)."""
    out: dict[str, Any] = {}
    for k in ("s_v", "vision_s_h", "vision_s_s", "ours_s_h", "ours_s_s"):
        xs = [r[k][0] for r in rows]
        out[k] = {"mean": float(np.mean(xs)), "min": int(min(xs)), "max": int(max(xs)), "of": rows[0][k][1]}
    es = [r["e_param"] for r in rows if r["e_param"] is not None]
    out["e_param"] = {"mean": float(np.mean(es)) if es else None, "min": min(es) if es else None,
                      "max": max(es) if es else None}
    return out


def render_seeds_markdown(doc: dict[str, Any]) -> str:
    """The seeds report: one row per dataset seed plus mean and range, beside the paper's totals."""
    rows, summ, meta = doc["seeds"], doc["summary"], doc["meta"]
    head = ["dataset seed", "S_v", "vision S_h", "vision S_s", "ours S_h", "ours S_s", "e_param (objects)"]
    body = [[str(r["seed"]), _f(r["s_v"]), _f(r["vision_s_h"]), _f(r["vision_s_s"]), _f(r["ours_s_h"]),
             _f(r["ours_s_s"]), f"{_deg(r['e_param'])} ({r['e_param_objects']} of {r['n_objects']})"] for r in rows]

    def mr(k: str) -> str:
        s = summ[k]
        return f"{s['mean']:.1f}/{s['of']} ({s['min']}–{s['max']})"

    e = summ["e_param"]
    body.append(["**mean (range)**", mr("s_v"), mr("vision_s_h"), mr("vision_s_s"), mr("ours_s_h"), mr("ours_s_s"),
                 "—" if e["mean"] is None else f"{e['mean']:.2f}° ({e['min']:.2f}–{e['max']:.2f}°)"])
    if meta.get("preset") == "paper":
        body.append(["the paper (one real dataset)", "16/28", "10/28", "18/28", "16/28", "28/28", "4.34°"])
    size = ""
    if (meta.get("width", 640), meta.get("height", 480)) != (640, 480) or meta.get("frames") is not None:
        size = f" at {meta.get('width', 640)}x{meta.get('height', 480)}" + (
            f", {meta['frames']} frames a demo" if meta.get("frames") is not None else "")
    seeds = f"{len(rows)} dataset seed{'s' if len(rows) != 1 else ''}"
    workers = f"{meta['workers']} worker{'s' if meta['workers'] != 1 else ''}"
    return "\n".join([
        f"## Robustness over dataset seeds (`{meta['command']}`)", "",
        f"The `{meta.get('preset')}` preset rendered{size} with {seeds} (new dimensions, colours, viewpoints, lighting, "
        f"motions, noise and captions per seed); Table I totals against groundtruth.json; \"ours\" = hard grounder, "
        f"GloVe, first caption; e_param = the per-object average over the objects with a correctly typed joint. "
        f"{meta['seconds']:.0f} s in total ({workers}).", "",
        _md_table(head, body), ""])
