"""Clause -> kinematic type (paper §3.C "Convert Action Verbs to Kinematic Model Type", grounded on
the whole clause): the evidence of a mention is the sum of three log-odds terms,

    L = verb + cues + noun,      p(D_l | prismatic) = sigmoid(L),  p(D_l | revolute) = 1 - that,

* **verb** — the grounder's reading of the verb lemma:
  ``dictionary`` — the paper's Fig. 3: ±VERB_STRENGTH for a verb in one list, 0 otherwise;
  ``hard`` — the verb's p(prismatic) from the motion lexicon (``data/language/motion.json``), or for
  a verb the lexicon lacks, from its nearest labelled verbs in the backend's embedding space; a verb
  further than ``margin`` from 0.5 counts ±VERB_STRENGTH, any other 0 (so a clear verb decides);
  ``soft`` — the same p(prismatic), graded: logit(p) (0 within ``margin`` of 0.5).
* **cues** — the clause's particles, prepositions and their objects ("glides *out*", "slides
  *along* its *rail*", "swings on its *hinges*"), each logit(p) from ``motion.json``'s cues.
* **noun** — the head noun's p(prismatic) from ``data/language/nouns.json`` (switchable).

The type is ``ambiguous`` when |p_pri - p_rev| <= tanh(tie / 2), i.e. |L| <= ``tie``. A clear verb
(hard/dictionary: VERB_STRENGTH = log 999) outweighs any noun and cues; a part-dependent verb
("open", "pull", p = 0.5) adds nothing and defers to them; so "he slides the patio door open" is
prismatic and "she opens the door" revolute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinograph.errors import KinographError
from kinograph.language.lexicon import calibration, motion_lexicon, noun_evidence_table, verb_dictionary
from kinograph.language.parsing import VerbNoun

GROUNDERS = ("dictionary", "hard", "soft")
VERB_STRENGTH = math.log(999.0)  # a decisive verb in the hard and dictionary grounders: p = 0.999 alone
KNN = 5  # labelled neighbours of a verb the lexicon lacks
KNN_TAU = 0.05  # their weights: exp(cos / KNN_TAU)
MENTION_TYPES = ("prismatic", "revolute", "ambiguous")


@dataclass(frozen=True)
class Likelihood:
    """p(D_l | M) for the two moving joint types (they need not sum to 1 in general; ours do)."""

    prismatic: float
    revolute: float

    def __getitem__(self, key: str) -> float:
        if key == "prismatic":
            return self.prismatic
        if key == "revolute":
            return self.revolute
        raise KeyError(key)

    def to_dict(self) -> dict[str, float]:
        return {"prismatic": float(self.prismatic), "revolute": float(self.revolute)}

    def normalised(self) -> "Likelihood":
        s = self.prismatic + self.revolute
        if not s > 0:
            return Likelihood(0.5, 0.5)
        return Likelihood(self.prismatic / s, self.revolute / s)

    def times(self, other: "Likelihood") -> "Likelihood":
        return Likelihood(self.prismatic * other.prismatic, self.revolute * other.revolute).normalised()


AMBIGUOUS = Likelihood(0.5, 0.5)


@dataclass(frozen=True)
class Mention:
    """One lingual observation: a part (noun phrase) and the motion a verb ascribes to it.

    noun: the noun phrase ("front wheel"; "" when the verb names no part).
    head: lemma of its head noun ("wheel"; "" when none).
    verb: verb lemma ("spin").
    type: ``prismatic`` | ``revolute`` | ``ambiguous`` — the grounder's decision.
    p:    the likelihood p(D_l | M) for M = prismatic / revolute (after noun evidence, if on).
    sentence: 0-based sentence index in the caption.
    patient: the part is what the verb acts on (its object, or the subject of its passive), not
          the subject of an intransitive motion — see :class:`~kinograph.language.VerbNoun`.
    verb_type: the grounder's decision on the verb alone ("" when not recorded); differs from
          ``type`` where the clause's cues or the noun decided ("pulls the drawer": ambiguous → prismatic).
    cues: the clause cues that added evidence (``VerbNoun.cues``: "out", "along _", "_ rail").
    """

    noun: str
    head: str
    verb: str
    type: str
    p: Likelihood
    sentence: int = 0
    patient: bool = False
    verb_type: str = ""
    cues: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"noun": self.noun, "head": self.head, "verb": self.verb, "type": self.type, "p": self.p.to_dict(),
                "patient": self.patient, "verb_type": self.verb_type or self.type, "cues": list(self.cues)}


def noun_evidence(head: str) -> Likelihood | None:
    """The noun's p(type) from the lexicon, or None when the noun is uninformative/unknown."""
    p = noun_evidence_table().get(head.lower()) if head else None
    return None if p is None else Likelihood(p, 1.0 - p)


# ----------------------------------------------------------------------------------------------
def _logit(p: float) -> float:
    p = min(max(p, 1e-6), 1 - 1e-6)
    return math.log(p / (1.0 - p))


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(min(x, 700.0), -700.0)))


def cue_logit(cues: tuple[str, ...]) -> float:
    """The summed log-odds (prismatic vs revolute) of a clause's cues (unknown cues: 0)."""
    table = motion_lexicon().cues
    return sum(_logit(table[c]) for c in cues if c in table)


@dataclass(frozen=True)
class Grounder:
    """Base: the verb's log-odds (``verb_logit``, per subclass) plus the clause's cues and noun."""

    name: str = field(init=False, default="")
    tie: float = 0.5  # |L| <= tie is ambiguous

    def verb_logit(self, verb: str) -> float:
        raise NotImplementedError

    def verb_likelihood(self, verb: str) -> Likelihood:
        """p(D_l | M) from the verb alone; a decisive verb (±VERB_STRENGTH) gives the paper's 1 / 0."""
        x = self.verb_logit(verb)
        if abs(x) >= VERB_STRENGTH:
            return Likelihood(1.0, 0.0) if x > 0 else Likelihood(0.0, 1.0)
        pp = _sigmoid(x)
        return Likelihood(pp, 1.0 - pp)

    def decide(self, p: Likelihood) -> str:
        d = p.prismatic - p.revolute
        if abs(d) <= math.tanh(self.tie / 2.0) + 1e-12:
            return "ambiguous"
        return "prismatic" if d > 0 else "revolute"

    def verb_type(self, verb: str) -> str:
        return self.decide(self.verb_likelihood(verb))

    def evidence(self, vn: VerbNoun, use_nouns: bool = True) -> tuple[float, float, float]:
        """(verb, cues, noun) log-odds of one parsed pair."""
        ne = noun_evidence(vn.head) if use_nouns else None
        return self.verb_logit(vn.verb), cue_logit(vn.cues), (0.0 if ne is None else _logit(ne.prismatic))

    def mention(self, vn: VerbNoun, use_nouns: bool = True) -> Mention:
        v, c, n = self.evidence(vn, use_nouns)
        pp = _sigmoid(v + c + n)
        p = Likelihood(pp, 1.0 - pp)
        verb_type = self.verb_type(vn.verb)
        return Mention(vn.noun, vn.head, vn.verb, self.decide(p), p, vn.sentence, vn.patient, verb_type, vn.cues)

    def describe(self) -> str:
        return self.name


@dataclass(frozen=True)
class DictionaryGrounder(Grounder):
    """The paper's Fig. 3 dictionary (oracle baseline)."""

    name: str = field(init=False, default="dictionary")

    def verb_logit(self, verb: str) -> float:
        lab = verb_dictionary().label(verb.lower())
        return {"prismatic": VERB_STRENGTH, "revolute": -VERB_STRENGTH}.get(lab or "", 0.0)


class _Prototypes:
    """The labelled verbs — the motion lexicon, and the Fig. 3 verbs it lacks (one list: 0.9 / 0.1,
    both: 0.5) — and, for a verb none of them lists, the weighted p(prismatic) of its KNN nearest
    labelled verbs in one backend's embedding space. The backend is loaded on the first such verb:
    a caption whose verbs are all listed never loads it."""

    def __init__(self, backend_name: str) -> None:
        d = verb_dictionary()
        labels = dict(motion_lexicon().verbs)
        for v in sorted(d.verbs):
            lab = d.label(v)
            labels.setdefault(v, {"prismatic": 0.9, "revolute": 0.1}.get(lab or "", 0.5))
        self.labels = labels
        self.backend_name = backend_name
        self._space: tuple[Any, list[str], np.ndarray, np.ndarray] | None = None

    def _embedded(self) -> tuple[Any, list[str], np.ndarray, np.ndarray]:
        if self._space is None:
            from kinograph.language.embeddings import get_backend

            backend = get_backend(self.backend_name)
            words = sorted(self.labels)
            vecs = backend.vectors(words)
            keep = [i for i, v in enumerate(vecs) if v is not None]
            self._space = (backend, [words[i] for i in keep], np.array([vecs[i] for i in keep]),
                           np.array([self.labels[words[i]] for i in keep]))
        return self._space

    def p_prismatic(self, verb: str) -> float | None:
        """The verb's p(prismatic): its own label, else its neighbours'; None when unknown to the backend."""
        if verb in self.labels:
            return self.labels[verb]
        backend, _, matrix, p = self._embedded()
        v = backend.vector(verb)
        if v is None:
            return None
        cos = matrix @ v
        top = np.argsort(-cos)[:KNN]
        w = np.exp((cos[top] - cos[top].max()) / KNN_TAU)
        return float(w @ p[top] / w.sum())

    def neighbours(self, verb: str, k: int = KNN) -> list[tuple[str, float]]:
        """The ``k`` nearest labelled verbs and their cosines."""
        backend, words, matrix, _ = self._embedded()
        v = backend.vector(verb)
        if v is None:
            return []
        cos = matrix @ v
        return [(words[i], float(cos[i])) for i in np.argsort(-cos)[:k]]


_proto_cache: dict[str, _Prototypes] = {}


def _prototypes(backend_name: str) -> _Prototypes:
    if backend_name not in _proto_cache:
        _proto_cache[backend_name] = _Prototypes(backend_name)
    return _proto_cache[backend_name]


def _calibrated(backend: str, grounder: str) -> dict[str, float]:
    cal = calibration()
    key = f"{grounder}/{backend}" if grounder != "dictionary" else "dictionary"
    if key not in cal:
        raise KinographError(f"no calibration for {key!r} (run kinograph bench language --calibrate)")
    return cal[key]


def default_margin(backend: str, grounder: str = "hard") -> float:
    """The measured default margin of ``grounder`` (hard or soft) on ``backend``: a verb whose
    p(prismatic) is within this of 0.5 adds no evidence."""
    return float(_calibrated(backend, grounder)["margin"])


def default_tie(backend: str, grounder: str = "hard") -> float:
    """The measured |L| at or below which ``grounder`` on ``backend`` calls a mention ambiguous."""
    return float(_calibrated(backend, grounder)["tie"])


@dataclass(frozen=True)
class HardGrounder(Grounder):
    """The verb's p(prismatic) (lexicon, else labelled neighbours in ``backend``), quantised: a
    clear verb (further than ``margin`` from 0.5) is ±VERB_STRENGTH, any other 0."""

    backend: str = "glove"
    margin: float = 0.2
    name: str = field(init=False, default="hard")

    def verb_p(self, verb: str) -> float | None:
        """p(prismatic) of the verb alone, before the margin; None when unknown to the backend."""
        return _prototypes(self.backend).p_prismatic(verb.lower())

    def verb_logit(self, verb: str) -> float:
        p = self.verb_p(verb)
        if p is None or abs(p - 0.5) <= self.margin:
            return 0.0
        return VERB_STRENGTH if p > 0.5 else -VERB_STRENGTH

    def describe(self) -> str:
        return f"hard/{self.backend}/margin={self.margin:g}/tie={self.tie:g}"


@dataclass(frozen=True)
class SoftGrounder(HardGrounder):
    """The same p(prismatic), graded: the verb adds logit(p) (0 within ``margin`` of 0.5)."""

    name: str = field(init=False, default="soft")

    def verb_logit(self, verb: str) -> float:
        p = self.verb_p(verb)
        if p is None or abs(p - 0.5) <= self.margin:
            return 0.0
        return max(min(_logit(p), VERB_STRENGTH), -VERB_STRENGTH)

    def describe(self) -> str:
        return f"soft/{self.backend}/margin={self.margin:g}/tie={self.tie:g}"


def make_grounder(
    name: str = "hard",
    backend: str = "glove",
    margin: float | None = None,
    tie: float | None = None,
) -> Grounder:
    """A grounder by name, with the calibrated defaults where a value is None."""
    name = name.lower()
    if name not in GROUNDERS:
        raise KinographError(f"unknown grounder {name!r} (choose from {', '.join(GROUNDERS)})")
    from kinograph.language.embeddings import BACKENDS

    if name != "dictionary" and backend not in BACKENDS:
        raise KinographError(f"unknown embedding backend {backend!r} (choose from {', '.join(BACKENDS)})")
    t = float(_calibrated(backend, name)["tie"]) if tie is None else float(tie)
    if not t >= 0:
        raise KinographError(f"tie must be >= 0, got {t}")
    if name == "dictionary":
        return DictionaryGrounder(tie=t)
    m = default_margin(backend, name) if margin is None else float(margin)
    if not 0 <= m <= 0.5:
        raise KinographError(f"margin must be in [0, 0.5], got {m}")
    cls = HardGrounder if name == "hard" else SoftGrounder
    return cls(tie=t, backend=backend, margin=m)


def ground(parsed: list[VerbNoun], grounder: Grounder, noun_evidence: bool = True) -> list[Mention]:
    """Ground parsed (verb, noun) pairs into Mentions."""
    return [grounder.mention(vn, noun_evidence) for vn in parsed]
