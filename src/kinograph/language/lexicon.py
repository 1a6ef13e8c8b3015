"""The word lists shipped in ``kinograph/data/language/`` (read once, cached).

* ``dictionary.json`` — the paper's manual verb dictionary (its Fig. 3) and the seed verbs (§3.C).
* ``verbs.json`` — agent nouns/pronouns, resolvable pronouns, non-motion and control verbs, and
  extra motion verbs (used to repair tagger mistakes and to keep noun-less mentions).
* ``nouns.json`` — noun evidence: p(prismatic) for a part named by a head noun.
* ``motion.json`` — clause-level evidence: p(prismatic) of motion verbs and of clause cues
  (particles, prepositions, their objects).
* ``calibration.json`` — per grounder x backend default margin and tie (measured on the evaluation
  corpus's dev half by ``kinograph bench language --calibrate``).
* ``corpus_dev.tsv`` / ``corpus_test.tsv`` — the evaluation corpus (the test half is frozen).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

from kinograph.errors import KinographError

_PKG = "kinograph"


def data_path(name: str):
    """A Traversable for ``kinograph/data/language/<name>``."""
    return resources.files(_PKG) / "data" / "language" / name


def _load_json(name: str) -> dict[str, Any]:
    p = data_path(name)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise KinographError(f"{p}: missing data file (reinstall kinograph)") from e
    except json.JSONDecodeError as e:
        raise KinographError(f"{p}:{e.lineno}: invalid JSON: {e.msg}") from e


@dataclass(frozen=True)
class VerbDictionary:
    """The paper's Fig. 3 dictionary. Verbs in both lists are ambiguous."""

    prismatic: frozenset[str]
    revolute: frozenset[str]
    seeds_prismatic: tuple[str, ...]
    seeds_revolute: tuple[str, ...]

    @property
    def verbs(self) -> frozenset[str]:
        return self.prismatic | self.revolute

    @property
    def seeds(self) -> frozenset[str]:
        return frozenset(self.seeds_prismatic) | frozenset(self.seeds_revolute)

    def label(self, verb: str) -> str | None:
        """``prismatic`` / ``revolute`` / ``ambiguous``, or None when the verb is not in the dictionary."""
        p, r = verb in self.prismatic, verb in self.revolute
        if p and r:
            return "ambiguous"
        if p:
            return "prismatic"
        if r:
            return "revolute"
        return None


@dataclass(frozen=True)
class WordLists:
    agents: frozenset[str]
    resolvable_pronouns: frozenset[str]
    non_motion_verbs: frozenset[str]
    control_verbs: frozenset[str]
    motion_verbs: frozenset[str]  # dictionary verbs + extra motion verbs
    path_object_verbs: frozenset[str] = frozenset()  # their object is the path: "the cab ascends the shaft"


@lru_cache(maxsize=1)
def verb_dictionary() -> VerbDictionary:
    d = _load_json("dictionary.json")
    return VerbDictionary(
        frozenset(d["prismatic"]),
        frozenset(d["revolute"]),
        tuple(d["seeds"]["prismatic"]),
        tuple(d["seeds"]["revolute"]),
    )


@lru_cache(maxsize=1)
def word_lists() -> WordLists:
    d = _load_json("verbs.json")
    dic = verb_dictionary()
    return WordLists(
        frozenset(d["agents"]),
        frozenset(d["resolvable_pronouns"]),
        frozenset(d["non_motion_verbs"]),
        frozenset(d["control_verbs"]),
        frozenset(d["extra_motion_verbs"]) | dic.verbs | frozenset(motion_lexicon().verbs),
        frozenset(d.get("path_object_verbs", ())),
    )


@lru_cache(maxsize=1)
def noun_evidence_table() -> dict[str, float]:
    """head-noun lemma -> p(prismatic) (p(revolute) = 1 - that)."""
    d = _load_json("nouns.json")
    out: dict[str, float] = {}
    for group in ("prismatic", "revolute"):
        for noun, p in d[group].items():
            out[noun.replace("_", " ")] = float(p)
    return out


@lru_cache(maxsize=1)
def calibration() -> dict[str, dict[str, float]]:
    """"hard/glove", "soft/minilm", ..., "dictionary" -> {"margin": float, "tie": float, ...} (measured; see docs/language.md)."""
    d = _load_json("calibration.json")
    return {k: v for k, v in d.items() if not k.startswith("_")}


@dataclass(frozen=True)
class MotionLexicon:
    """``motion.json``: p(prismatic) of motion verbs (0.5 = the motion depends on the part) and of
    clause cues — particles/adverbs ("out"), prepositions with an object ("along _") and the
    object's noun ("_ hinge")."""

    verbs: dict[str, float]
    cues: dict[str, float]


@lru_cache(maxsize=1)
def motion_lexicon() -> MotionLexicon:
    d = _load_json("motion.json")
    for group in ("verbs", "cues"):
        for k, v in d[group].items():
            if not 0.0 < float(v) < 1.0:
                raise KinographError(f"{data_path('motion.json')}: {group}[{k!r}] = {v} is not a probability in (0, 1)")
    return MotionLexicon({k: float(v) for k, v in d["verbs"].items()}, {k: float(v) for k, v in d["cues"].items()})
