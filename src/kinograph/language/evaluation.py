"""Grounding accuracy, calibration and speed measurements for the language stage.

* :func:`corpus_score` — the evaluation corpus (``data/language/corpus_dev.tsv``,
  ``corpus_dev2.tsv`` and the frozen ``corpus_test.tsv``, written for evaluation): per labelled moving part, right / wrong /
  ambiguous (a part the parser misses counts as ambiguous: vision then decides alone), and the
  labelled parts that do not move but got a decisive type.
* :func:`caption_accuracy` — the older caption set ``data/language/eval_captions.tsv``.
* :func:`calibrate` — per grounder x backend: the margin and tie that maximise the utility
  (right - wrong - spurious) / moving parts over the dev captions (the dev half and dev2); ties go
  to the smaller values. Dev only: the test half is reported, never tuned on.
* :func:`speed` — cold start (a fresh interpreter: imports, spaCy, embeddings, first caption)
  and per-caption parse + ground time after load.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np

from kinograph.errors import KinographError
from kinograph.language.grounders import (
    GROUNDERS,
    DictionaryGrounder,
    Grounder,
    HardGrounder,
    SoftGrounder,
    ground,
    make_grounder,
)
from kinograph.language.lexicon import data_path, verb_dictionary
from kinograph.language.parsing import VerbNoun, parse_many

MARGIN_GRID = tuple(round(0.05 * i, 2) for i in range(0, 10))  # 0 .. 0.45
TIE_GRID = tuple(round(0.25 * i, 2) for i in range(0, 13))  # 0 .. 3


def dictionary_labels() -> dict[str, str]:
    """verb -> prismatic / revolute / ambiguous, for the Fig. 3 verbs minus the six seeds."""
    d = verb_dictionary()
    return {v: d.label(v) for v in sorted(d.verbs - d.seeds)}  # type: ignore[misc]


@dataclass(frozen=True)
class Accuracy:
    correct: int
    total: int
    ambiguous: int  # outputs that were "ambiguous"
    wrong: int  # decisive outputs (prismatic/revolute) that were wrong
    oov: int = 0  # verbs unknown to the backend (counted, output ambiguous)

    @property
    def rate(self) -> float:
        """Accuracy: correct / total."""
        return self.correct / self.total if self.total else float("nan")

    @property
    def utility(self) -> float:
        """(correct - wrong) / total: an abstention ("ambiguous") scores 0, a wrong decision -1."""
        return (self.correct - self.wrong) / self.total if self.total else float("nan")


def dictionary_accuracy(grounder: Grounder) -> Accuracy:
    """The Fig. 3 verbs alone (seeds excluded): a verb in both lists must come out ambiguous."""
    labels = dictionary_labels()
    correct = amb = wrong = oov = 0
    for verb, lab in labels.items():
        if isinstance(grounder, HardGrounder) and grounder.verb_p(verb) is None:
            oov += 1
        t = grounder.verb_type(verb)
        amb += t == "ambiguous"
        correct += t == lab
        wrong += t != lab and t != "ambiguous"
    return Accuracy(correct, len(labels), amb, wrong, oov)


@dataclass(frozen=True)
class CaptionCase:
    caption: str
    head: str
    truth: str
    line: int


def caption_cases() -> list[CaptionCase]:
    path = data_path("eval_captions.tsv")
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cols = line.split("\t")
        if len(cols) != 3 or cols[2] not in ("prismatic", "revolute"):
            raise KinographError(f"{path}:{i}: expected caption<TAB>head<TAB>prismatic|revolute")
        out.append(CaptionCase(cols[0], cols[1], cols[2], i))
    return out


# ----------------------------------------------------------------------------------------------
CORPUS_HALVES = ("dev", "dev2", "test")
DEV_HALVES = ("dev", "dev2")  # tuned on; "test" is frozen and only reported
CORPUS_TYPES = ("prismatic", "revolute", "none")


@dataclass(frozen=True)
class CorpusLabel:
    """One labelled part of a corpus caption: its noun phrase ("patio door") and its motion
    (``prismatic`` / ``revolute``, or ``none`` for a part the caption names that does not move)."""

    phrase: str
    truth: str

    @property
    def head(self) -> str:
        return self.phrase.split()[-1]


@dataclass(frozen=True)
class CorpusCase:
    style: str
    caption: str
    labels: tuple[CorpusLabel, ...]
    line: int


def corpus_cases(half: str = "dev") -> list[CorpusCase]:
    """The evaluation corpus ``data/language/corpus_<half>.tsv`` (dev and dev2: tune on them;
    test: frozen, reported only). Rows: style <TAB> caption <TAB> 'phrase=type;...'."""
    if half not in CORPUS_HALVES:
        raise KinographError(f"unknown corpus half {half!r} (choose from {', '.join(CORPUS_HALVES)})")
    path = data_path(f"corpus_{half}.tsv")
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cols = line.split("\t")
        labels = []
        for item in cols[2].split(";") if len(cols) == 3 else []:
            phrase, _, truth = item.partition("=")
            if not phrase.strip() or truth not in CORPUS_TYPES:
                labels = []
                break
            labels.append(CorpusLabel(phrase.strip().lower(), truth))
        if not labels:
            raise KinographError(f"{path}:{i}: expected style<TAB>caption<TAB>phrase=prismatic|revolute|none[;...]")
        out.append(CorpusCase(cols[0], cols[1], tuple(labels), i))
    return out


@dataclass(frozen=True)
class CorpusScore:
    """Per moving labelled part: ``right`` / ``wrong`` / ``ambiguous`` (``missed``, the parser
    found no mention of it, is counted in ``ambiguous`` too — vision then decides alone).
    ``spurious``: labelled non-moving parts given a decisive type, out of ``still``."""

    right: int
    wrong: int
    ambiguous: int
    missed: int
    spurious: int
    still: int
    failures: tuple[tuple[str, str, str, str], ...] = ()  # (caption, phrase, truth, got)

    @property
    def total(self) -> int:
        return self.right + self.wrong + self.ambiguous

    def pct(self, what: str) -> float:
        return 100.0 * getattr(self, what) / self.total if self.total else float("nan")


def _label_mentions(label: CorpusLabel, labels: tuple[CorpusLabel, ...], mentions: list) -> list:
    """The mentions of ``label``'s part: same head noun; where several labels share that head,
    the one whose modifiers the mention's phrase contains."""
    same = [m for m in mentions if m.head == label.head]
    rivals = [lb for lb in labels if lb.head == label.head and lb is not label]
    if not rivals:
        return same
    def fits(m, lb: CorpusLabel) -> bool:
        return set(lb.phrase.split()[:-1]) <= set(m.noun.split())
    return [m for m in same if fits(m, label) and not any(fits(m, r) and len(r.phrase) > len(label.phrase) for r in rivals)]


def combine_type(grounder: Grounder, mentions: list) -> str:
    """The type the mentions of one part argue for together: the product of their likelihoods
    (as fusion sums their log-likelihoods), decided by ``grounder``."""
    from kinograph.language.grounders import AMBIGUOUS

    p = AMBIGUOUS
    for m in mentions:
        p = p.times(m.p.normalised())
    return grounder.decide(p)


def corpus_score(grounder: Grounder, half: str = "dev", noun_evidence: bool = True,
                 cases: list[CorpusCase] | None = None) -> CorpusScore:
    """Right / wrong / ambiguous over the labelled parts of the corpus half."""
    cases = corpus_cases(half) if cases is None else cases
    caps = [c.caption for c in cases]
    todo = sorted({c for c in caps if c not in _parsed_cache})
    if todo:
        for cap, p in zip(todo, parse_many(todo)):
            _parsed_cache[cap] = p
    right = wrong = amb = missed = spurious = still = 0
    fails = []
    for case in cases:
        ms = ground(_parsed_cache[case.caption], grounder, noun_evidence)
        for lb in case.labels:
            mine = _label_mentions(lb, case.labels, ms)
            got = combine_type(grounder, mine) if mine else "missed"
            if lb.truth == "none":
                still += 1
                if got in ("prismatic", "revolute"):
                    spurious += 1
                    fails.append((case.caption, lb.phrase, lb.truth, got))
                continue
            if got == lb.truth:
                right += 1
                continue
            if got in ("prismatic", "revolute"):
                wrong += 1
            else:
                amb += 1
                missed += got == "missed"
            fails.append((case.caption, lb.phrase, lb.truth, got))
    return CorpusScore(right, wrong, amb, missed, spurious, still, tuple(fails))


_parsed_cache: dict[str, list[VerbNoun]] = {}


def _parsed(cases: list[CaptionCase]) -> list[list[VerbNoun]]:
    todo = sorted({c.caption for c in cases if c.caption not in _parsed_cache})
    if todo:
        for cap, p in zip(todo, parse_many(todo)):
            _parsed_cache[cap] = p
    return [_parsed_cache[c.caption] for c in cases]


def caption_accuracy(grounder: Grounder, noun_evidence: bool, cases: list[CaptionCase] | None = None) -> Accuracy:
    """Scores every mention of each case's head noun; a case with no such mention scores all wrong (1)."""
    cases = caption_cases() if cases is None else cases
    correct = total = amb = wrong = 0
    for case, parsed in zip(cases, _parsed(cases)):
        ms = [m for m in ground(parsed, grounder, noun_evidence) if m.head == case.head]
        if not ms:  # parser missed the part: scored as an abstention
            total += 1
            amb += 1
            continue
        for m in ms:
            total += 1
            correct += m.type == case.truth
            amb += m.type == "ambiguous"
            wrong += m.type not in (case.truth, "ambiguous")
    return Accuracy(correct, total, amb, wrong)


def parse_recall(cases: list[CaptionCase] | None = None) -> tuple[int, int]:
    """(cases whose head noun the parser found with some verb, all cases)."""
    cases = caption_cases() if cases is None else cases
    found = sum(any(vn.head == c.head for vn in p) for c, p in zip(cases, _parsed(cases)))
    return found, len(cases)


# ----------------------------------------------------------------------------------------------
def _grounder_for(name: str, backend: str, margin: float, tie: float) -> Grounder:
    if name == "dictionary":
        return DictionaryGrounder(tie=tie)
    return (HardGrounder if name == "hard" else SoftGrounder)(tie=tie, backend=backend, margin=margin)


def utility(s: CorpusScore) -> float:
    """(right - wrong - spurious) / labelled moving parts: a wrong type overrules vision in fusion,
    an ambiguous one leaves it alone."""
    return (s.right - s.wrong - s.spurious) / s.total if s.total else float("nan")


def dev_cases() -> list[CorpusCase]:
    """The captions tuned on: the dev half and the second dev set (``corpus_dev.tsv`` and
    ``corpus_dev2.tsv``), never the frozen test half."""
    return [c for h in DEV_HALVES for c in corpus_cases(h)]


def calibrate(name: str, backend: str) -> dict[str, float]:
    """The margin and tie of grounder ``name`` on ``backend`` that maximise the utility over the
    dev captions (dev half and dev2)."""
    best = None
    cases = dev_cases()
    for m in (MARGIN_GRID if name != "dictionary" else (0.0,)):
        for t in TIE_GRID:
            sc = corpus_score(_grounder_for(name, backend, m, t), cases=cases)
            key = (round(utility(sc), 9), -m, -t)
            if best is None or key > best[0]:
                best = (key, m, t, sc)
    assert best is not None
    _, m, t, sc = best
    out = {"tie": t, "dev_right": sc.right, "dev_wrong": sc.wrong, "dev_total": sc.total, "dev_utility": round(utility(sc), 4)}
    if name != "dictionary":
        out["margin"] = m
    return out


def write_calibration(backends: list[str]) -> dict[str, dict[str, float]]:
    """Recompute and write ``data/language/calibration.json`` for ``backends`` (others kept)."""
    path = data_path("calibration.json")
    try:
        cur = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        cur = {}
    cur["_doc"] = (
        "Measured by `kinograph bench language --calibrate` on the dev captions of the evaluation corpus "
        "(data/language/corpus_dev.tsv and corpus_dev2.tsv) only, never the frozen test half: per grounder/backend, the margin (a verb whose p(prismatic) "
        "is within it of 0.5 adds no evidence; grid 0..0.45) and tie (|log-odds| at or below it is "
        "ambiguous; grid 0..3) maximising (right - wrong - spurious) / moving parts; ties -> smaller values. "
        "See docs/language.md."
    )
    done = {}
    cur["dictionary"] = done["dictionary"] = calibrate("dictionary", "-")
    for b in backends:
        for name in ("hard", "soft"):
            cur[f"{name}/{b}"] = done[f"{name}/{b}"] = calibrate(name, b)
    from kinograph.io.atomic import write_text

    write_text(str(path), json.dumps(cur, indent=2, sort_keys=True) + "\n")
    from kinograph.language.lexicon import calibration

    calibration.cache_clear()
    return done


# ----------------------------------------------------------------------------------------------
def accuracy_table(backends: list[str], halves: tuple[str, ...] = CORPUS_HALVES) -> list[dict]:
    """Rows: grounder x backend at the calibrated defaults, scored on the corpus halves and on
    the older caption set."""
    rows = [_row("dictionary", "-", make_grounder("dictionary"), halves)]
    for b in backends:
        for name in ("hard", "soft"):
            rows.append(_row(name, b, make_grounder(name, b), halves))
    return rows


def _row(name: str, backend: str, g: Grounder, halves: tuple[str, ...]) -> dict:
    row: dict = {"grounder": name, "backend": backend, "margin": getattr(g, "margin", None), "tie": g.tie}
    for h in halves:
        sc = corpus_score(g, h)
        row[h] = {"right": sc.right, "wrong": sc.wrong, "ambiguous": sc.ambiguous, "missed": sc.missed,
                  "total": sc.total, "spurious": sc.spurious, "still": sc.still, "utility": utility(sc)}
    c = caption_accuracy(g, True)
    row["bank"] = {"right": c.correct, "wrong": c.wrong, "ambiguous": c.ambiguous, "total": c.total}
    return row


_COLD = r"""
import time, json, sys
t0 = time.perf_counter()
from kinograph.language import ground_caption
# "scoot" is in no lexicon: its neighbours are looked up, so the embedding backend is loaded too
ms = ground_caption("The front wheel keeps spinning and the drawer scoots out.", grounder=sys.argv[1], backend=sys.argv[2])
print(json.dumps({"in_process_s": time.perf_counter() - t0, "mentions": len(ms)}))
"""


def cold_start(grounder: str = "hard", backend: str = "glove", repeats: int = 3) -> dict[str, float]:
    """Fresh-interpreter timings (median of ``repeats``): whole process (wall and CPU, user +
    system: the CPU time is what a busy shared machine inflates least) and import-to-first-result."""
    import resource

    walls, cpus, inproc = [], [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, "-c", _COLD, grounder, backend], capture_output=True, text=True, timeout=300)
        except subprocess.TimeoutExpired:
            raise KinographError(f"cold-start run of {grounder}/{backend} took over 300 s (is the machine overloaded?)") from None
        walls.append(time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
        if r.returncode != 0:
            raise KinographError(f"cold-start run failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
        inproc.append(json.loads(r.stdout.strip().splitlines()[-1])["in_process_s"])
    return {"process_s": statistics.median(walls), "process_cpu_s": statistics.median(cpus),
            "load_and_first_caption_s": statistics.median(inproc)}


def warm_speed(grounder: Grounder, repeats: int = 3) -> dict[str, float]:
    """Per-caption parse + ground time after load (ms, wall and CPU), over the dev-half captions."""
    from kinograph.language.parsing import parse_caption

    caps = sorted({c.caption for c in corpus_cases("dev")})
    ground(parse_caption(caps[0]), grounder)  # load
    times, cpu = [], []
    for _ in range(repeats):
        for c in caps:
            t, tc = time.perf_counter(), time.process_time()
            ground(parse_caption(c), grounder)
            times.append((time.perf_counter() - t) * 1000.0)
            cpu.append((time.process_time() - tc) * 1000.0)
    times.sort()
    return {
        "captions": len(caps),
        "median_ms": statistics.median(times),
        "median_cpu_ms": statistics.median(cpu),
        "p95_ms": times[int(0.95 * (len(times) - 1))],
        "max_ms": times[-1],
    }
