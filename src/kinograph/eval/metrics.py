"""The paper's §4.A metrics: N_v, S_v, S_h, S_s, e_param — and the Table II failure classes.

Everything here is pure (graphs in, scores out) so it can be tested on hand-built graphs.

Conventions and corner cases (documented in docs/evaluation.md):

* Parts are compared through a **mapping** estimated part -> truth part (from
  :func:`map_parts`, Hungarian matching of motions). The static scene ``world`` always maps to
  ``world``. A perceived part that matches no truth part (unassigned, or its motion error above
  the tolerance) is **spurious**.
* An estimated edge (a, b) maps to (A, B) and is compared with G*'s edges as an *unordered* pair
  (a joint of b in a and of a in b is the same joint; only the type is compared). An edge that
  touches a spurious part, or maps onto a pair that is not an edge of G*, is a structure error.
* ``S_h``: N_v = N*, no spurious part, and the mapped edge set equals G*'s with the same types.
* ``S_s``: N_v ≥ 1 and every estimated edge is an edge of G* with the same type (the estimated
  graph is a correctly typed sub-graph of G*). N_v = 0 fails both: nothing was estimated.
* ``e_param`` of a demo: the mean over its correctly typed *moving* edges (prismatic: direction of
  travel; revolute: rotation axis) of the angle between the estimated and the true axis, in
  degrees, **sign-free**: arccos |â·a*| ∈ [0°, 90°] (a joint axis is a line; its direction is an
  arbitrary convention tied to the sign of q). ``None`` when the demo has no such edge; a
  per-object e_param averages the demos that have one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from kinograph.types import KinematicGraph, PoseTrack

WORLD = "world"
MOVING = ("prismatic", "revolute")


# ----------------------------------------------------------------------------------------------
# part matching
@dataclass(frozen=True)
class MatchConfig:
    """A perceived part matches its Hungarian partner only if its median motion error is at most
    ``max_translation`` metres and ``max_rotation`` radians, both over all common frames and over
    the frames where the true part has moved most (``TrackError.moving_*``, see
    kinograph.vision.evaluate): a part that stays still while the true part moves, or moves more
    than it (the hand that opens it), is not that part however still both are the rest of the
    time."""

    max_translation: float = 0.05
    max_rotation: float = math.radians(15.0)


@dataclass(frozen=True)
class PartMatch:
    """mapping: perceived part -> truth part (matched ones only); spurious: perceived parts with no
    match; errors: every Hungarian pair (matched or rejected) as JSON-ready dicts."""

    mapping: dict[str, str]
    spurious: tuple[str, ...]
    errors: tuple[dict[str, Any], ...]


def map_parts(parts: dict[str, PoseTrack], truth: dict[str, PoseTrack], config: MatchConfig = MatchConfig()) -> PartMatch:
    """Match perceived part tracks to truth part tracks (``world`` excluded on both sides)."""
    from kinograph.vision.evaluate import match_parts

    from dataclasses import replace

    # match_parts reports tracks by their .name: make the names the dict keys
    p = {k: replace(v, name=k) for k, v in parts.items() if k != WORLD}
    t = {k: replace(v, name=k) for k, v in truth.items() if k != WORLD}
    errs = match_parts(p, t)
    mapping: dict[str, str] = {}
    rows = []
    for e in errs:
        # a position-only part (rotation not observable) is matched on its translation alone
        ok = (_within(config.max_translation, e.translation_median, e.moving_translation_median)
              and _within(config.max_rotation, e.rotation_median, e.moving_rotation_median))
        if ok:
            mapping[e.part] = e.truth
        rows.append({**e.to_dict(), "matched": bool(ok)})
    spurious = tuple(k for k in p if k not in mapping)
    return PartMatch(mapping, spurious, tuple(rows))


def _within(tolerance: float, *errors: float) -> bool:
    """Every known (not NaN) error is at most ``tolerance``."""
    return all(math.isnan(e) or e <= tolerance for e in errors)


# ----------------------------------------------------------------------------------------------
# graph scores
def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Sign-free angle between two axes (lines), degrees in [0, 90]."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if not (na > 0 and nb > 0):
        return float("nan")
    # atan2 of |a×b| and |a·b|: accurate near 0° (arccos is not)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), abs(float(a @ b)))))


@dataclass(frozen=True)
class EdgeCheck:
    """One estimated edge. truth_parent/child: the mapped parts (None if spurious); truth_type:
    type of that pair in G* (None if it is not an edge of G*); axis_error_deg: for a correctly
    typed moving edge."""

    parent: str
    child: str
    type: str
    truth_parent: str | None
    truth_child: str | None
    truth_type: str | None
    axis_error_deg: float | None

    @property
    def in_truth(self) -> bool:
        return self.truth_type is not None

    @property
    def correct(self) -> bool:
        return self.truth_type is not None and self.truth_type == self.type


@dataclass(frozen=True)
class GraphScore:
    """Scores of one estimated graph against one truth graph (see module docstring)."""

    n_truth: int
    n_vision: int
    n_spurious: int
    s_v: bool
    s_h: bool
    s_s: bool
    e_param_deg: float | None
    edges: tuple[EdgeCheck, ...]
    missing: tuple[tuple[str, str, str], ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["edges"] = [asdict(e) | {"correct": e.correct} for e in self.edges]
        d["missing"] = [list(m) for m in self.missing]
        return d


def _truth_edges(truth: KinematicGraph) -> dict[frozenset, Any]:
    return {frozenset((j.parent, j.child)): j for j in truth.joints}


def n_parts_of(graph: KinematicGraph) -> int:
    """Number of parts excluding the static scene."""
    return sum(1 for p in graph.parts if p != WORLD)


def score_graph(estimated: KinematicGraph | None, truth: KinematicGraph, mapping: dict[str, str],
                n_vision: int | None = None, n_truth: int | None = None) -> GraphScore:
    """Score ``estimated`` (perceived part names) against ``truth`` through ``mapping``.

    ``estimated`` None (vision found no part, nothing to fit) scores as N_v = 0. ``n_vision`` /
    ``n_truth`` default to the graphs' part counts without ``world``.
    """
    nt = n_parts_of(truth) if n_truth is None else int(n_truth)
    if estimated is None:
        nv = 0 if n_vision is None else int(n_vision)
        return GraphScore(nt, nv, 0, nv == nt, False, False, None, (),
                          tuple((j.parent, j.child, j.type) for j in truth.joints))
    nv = n_parts_of(estimated) if n_vision is None else int(n_vision)
    m = {WORLD: WORLD, **mapping}
    spurious = [p for p in estimated.parts if p not in m]
    tedges = _truth_edges(truth)
    checks = []
    hit: set[frozenset] = set()
    for j in estimated.joints:
        A, B = m.get(j.parent), m.get(j.child)
        tj = tedges.get(frozenset((A, B))) if A is not None and B is not None and A != B else None
        err = None
        if tj is not None:
            hit.add(frozenset((A, B)))
            if tj.type == j.type and j.type in MOVING:
                err = axis_angle_deg(j.axis, tj.axis)
                err = None if not math.isfinite(err) else err
        checks.append(EdgeCheck(j.parent, j.child, j.type, A, B, None if tj is None else tj.type, err))
    s_s = nv >= 1 and len(checks) > 0 and all(c.correct for c in checks)
    s_h = (s_s and nv == nt and not spurious and len(hit) == len(tedges) == len(checks))
    errs = [c.axis_error_deg for c in checks if c.correct and c.axis_error_deg is not None]
    e = float(np.mean(errs)) if errs else None
    missing = tuple((j.parent, j.child, j.type) for k, j in tedges.items() if k not in hit)
    return GraphScore(nt, nv, len(spurious), nv == nt, bool(s_h), bool(s_s), e, tuple(checks), missing)


# ----------------------------------------------------------------------------------------------
# Table II: why a caption failed
OUTCOMES = ("success", "ambiguous", "wa", "vision", "other")
OUTCOME_LABELS = {"success": "Success", "ambiguous": "Ambig.", "wa": "WA", "vision": "Vision", "other": "Other"}


def dictionary_verdict(verbs: list[str]) -> str:
    """What the paper's dictionary (Fig. 3) says about a part described by ``verbs``: the
    product of the verbs' dictionary likelihoods -> ``prismatic`` | ``revolute`` | ``ambiguous``
    (no verb, only shared/unknown verbs, or verbs that contradict each other)."""
    from kinograph.language.grounders import DictionaryGrounder

    g = DictionaryGrounder()
    pp, pr = 1.0, 1.0
    for v in verbs:
        lk = g.verb_likelihood(v)
        pp *= lk.prismatic
        pr *= lk.revolute
    if not verbs or pp == pr:
        return "ambiguous"
    return "prismatic" if pp > pr else "revolute"


@dataclass(frozen=True)
class EdgeLanguage:
    """The lingual evidence the fused graph used on one estimated edge: the verbs of the noun
    group assigned to it and the types the grounder gave them."""

    verbs: tuple[str, ...]
    types: tuple[str, ...]


def edge_language(graph: KinematicGraph) -> dict[tuple[str, str], EdgeLanguage]:
    """Per joint of a fused graph (see kinograph.fusion: ``params["mentions"]``)."""
    out = {}
    for j in graph.joints:
        ms = j.params.get("mentions") or []
        out[(j.parent, j.child)] = EdgeLanguage(tuple(m["verb"] for m in ms), tuple(m["type"] for m in ms))
    return out


def classify(score: GraphScore, language: dict[tuple[str, str], EdgeLanguage], dictionary: bool) -> str:
    """Table II outcome of one (demo, caption, grounder) run.

    success   — S_s (correct graph on the sub-graph of parts vision found; the paper's footnote);
    vision    — vision found no part, a spurious part, or an edge that is not in G* (language
                cannot fix the structure);
    ambiguous — a wrongly typed edge whose verbs the dictionary does not resolve to the true type
                (shared verbs such as pull/push/move/close, verbs in neither list, contradicting
                or misleading verbs) or that got no mention at all ("Ambig." — the verb itself is
                ambiguous);
    wa        — embedding grounders only: the dictionary is clear and right for every wrongly typed
                edge, but the embedding grounder called a verb ambiguous or the wrong type;
    other     — the lingual evidence was clear and right, yet the edge is wrong (vision outweighed
                it, or the truth is rigid, on which verbs are silent).
    When several edges fail, the first class in the order ambiguous, wa, other is reported.
    """
    if score.s_s:
        return "success"
    if score.n_vision == 0 or score.n_spurious > 0 or any(not c.in_truth for c in score.edges) or not score.edges:
        return "vision"
    kinds = []
    for c in score.edges:
        if c.correct:
            continue
        lang = language.get((c.parent, c.child), EdgeLanguage((), ()))
        if c.truth_type not in MOVING:
            kinds.append("other")
            continue
        verdict = dictionary_verdict(list(lang.verbs))
        if verdict != c.truth_type:
            kinds.append("ambiguous")
        elif not dictionary and any(t != c.truth_type for t in lang.types):
            kinds.append("wa")
        else:
            kinds.append("other")
    for k in ("ambiguous", "wa", "other"):
        if k in kinds:
            return k
    return "other"


# ----------------------------------------------------------------------------------------------
# link names: does the caption's noun on a URDF link name the part it is?
# A truth part's name (``front_wheel``, ``fridge_door``) and a caption's noun ("back wheel",
# "refrigerator door") compared as words; these pairs mean the same thing.
_SYNONYMS = {"rear": "back", "fridge": "refrigerator", "mw": "microwave", "oven": "microwave",
             "bike": "bicycle", "back-rest": "backrest"}


def _words(name: str) -> list[str]:
    """Lower-case words of a part name or noun phrase; plurals singular, synonyms folded."""
    out = []
    for w in name.lower().replace("_", " ").replace("-", " ").split():
        w = _SYNONYMS.get(w, w)
        if len(w) > 3 and w.endswith("s") and not w.endswith("ss"):
            w = w[:-1]
        out.append(w)
    return out


def names_part(label: str, part: str, parts: list[str]) -> bool:
    """Whether the noun ``label`` names truth part ``part`` among the object's ``parts``: its head
    word is the part's head word ("monitor base" → ``base``, "oven door" → ``mw_door``) and no
    other part shares more of its words ("back wheel" is not ``front_wheel``; "wheel" names
    either wheel). A whole-object noun ("monitor" for the screen) or another part's word
    ("handle" for the door) does not."""
    lw, pw = _words(label), _words(part)
    if not lw or not pw or lw[-1] != pw[-1]:
        return False
    mine = len(set(lw) & set(pw))
    return all(len(set(lw) & set(_words(o))) <= mine for o in parts if o != part)


def label_score(labels: dict[str, str], mapping: dict[str, str], truth_parts: list[str]) -> dict[str, int]:
    """Link names of one estimated graph: ``labels`` vision part -> caption noun (the URDF link
    names learn writes), ``mapping`` vision part -> truth part. Counts: ``named`` matched parts
    that got a noun, ``right`` of those whose noun names their truth part (:func:`names_part`),
    ``matched`` matched parts; ``unmatched`` nouns put on a spurious part."""
    named = [p for p in labels if p in mapping]
    right = sum(names_part(labels[p], mapping[p], truth_parts) for p in named)
    return {"named": len(named), "right": int(right), "matched": len([p for p in mapping if p != WORLD]),
            "unmatched": len([p for p in labels if p not in mapping])}
