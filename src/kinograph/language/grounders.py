"""Verb -> kinematic type (paper §3.C "Convert Action Verbs to Kinematic Model Type"), plus noun evidence.

Three grounders give the lingual likelihood p(D_l | M) for M in {prismatic, revolute}:

* ``dictionary`` — the paper's manual dictionary (Fig. 3), the oracle baseline: a verb in one list
  gets likelihood 1/0, a verb in both lists (pull, push, move, close) or in neither gets 0.5/0.5.
* ``hard`` — word embeddings: cosine distance of the verb to the centroid of the prismatic seeds
  {shift, insert, extract} and of the revolute seeds {rotate, circle, twist}; the nearer type wins
  if it is nearer by more than ``margin`` (likelihood 1/0), else the verb is ambiguous (0.5/0.5).
* ``soft`` — p(M) = softmax(cos(verb, centroid_M) / T) with the temperature T calibrated on the
  dictionary verbs; its ``type`` uses the same margin as ``hard`` (|p_pri - p_rev| > tanh(margin/2T)
  is exactly "nearer by more than margin"), so the two differ only in the likelihood they give.

Noun evidence (beyond the paper, switchable): the head noun's p(prismatic) from
``data/language/nouns.json`` multiplies the verb likelihood (then renormalised), so an ambiguous
verb ("pull", "open") is resolved by an informative noun ("drawer" -> prismatic, "door" ->
revolute) while a clear verb is never overturned by a noun in the hard/dictionary grounders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinograph.errors import KinographError
from kinograph.language.lexicon import calibration, noun_evidence_table, verb_dictionary
from kinograph.language.parsing import VerbNoun

GROUNDERS = ("dictionary", "hard", "soft")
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
          ``type`` where the noun's evidence changed it ("the backrest slides": prismatic → revolute).
    """

    noun: str
    head: str
    verb: str
    type: str
    p: Likelihood
    sentence: int = 0
    patient: bool = False
    verb_type: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"noun": self.noun, "head": self.head, "verb": self.verb, "type": self.type, "p": self.p.to_dict(),
                "patient": self.patient, "verb_type": self.verb_type or self.type}


def noun_evidence(head: str) -> Likelihood | None:
    """The noun's p(type) from the lexicon, or None when the noun is uninformative/unknown."""
    p = noun_evidence_table().get(head.lower()) if head else None
    return None if p is None else Likelihood(p, 1.0 - p)


# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Grounder:
    """Base: maps a verb lemma to a Likelihood and a type. Subclasses implement ``verb_likelihood``."""

    name: str = field(init=False, default="")

    @property
    def tie(self) -> float:
        """|p_pri - p_rev| at or below this is ``ambiguous``."""
        return 1e-9

    def verb_likelihood(self, verb: str) -> Likelihood:
        raise NotImplementedError

    def decide(self, p: Likelihood) -> str:
        d = p.prismatic - p.revolute
        if abs(d) <= self.tie:
            return "ambiguous"
        return "prismatic" if d > 0 else "revolute"

    def verb_type(self, verb: str) -> str:
        return self.decide(self.verb_likelihood(verb))

    def mention(self, vn: VerbNoun, use_nouns: bool = True) -> Mention:
        p = self.verb_likelihood(vn.verb)
        verb_type = self.decide(p)
        if use_nouns:
            ne = noun_evidence(vn.head)
            if ne is not None:
                p = p.times(ne)
        return Mention(vn.noun, vn.head, vn.verb, self.decide(p), p, vn.sentence, vn.patient, verb_type)

    def describe(self) -> str:
        return self.name


@dataclass(frozen=True)
class DictionaryGrounder(Grounder):
    """The paper's Fig. 3 dictionary (oracle baseline)."""

    name: str = field(init=False, default="dictionary")

    def verb_likelihood(self, verb: str) -> Likelihood:
        lab = verb_dictionary().label(verb.lower())
        if lab == "prismatic":
            return Likelihood(1.0, 0.0)
        if lab == "revolute":
            return Likelihood(0.0, 1.0)
        return AMBIGUOUS


class _Centroids:
    """Seed centroids of one backend (unit vectors)."""

    def __init__(self, backend: Any) -> None:
        d = verb_dictionary()
        self.backend = backend

        def centroid(words: tuple[str, ...]) -> np.ndarray:
            vs = [v for v in backend.vectors(list(words)) if v is not None]
            if not vs:
                raise KinographError(f"{backend.name}: none of the seed verbs {words} is in the vocabulary")
            c = np.mean(vs, axis=0)
            return c / np.linalg.norm(c)

        self.prismatic = centroid(d.seeds_prismatic)
        self.revolute = centroid(d.seeds_revolute)

    def cosines(self, verb: str) -> tuple[float, float] | None:
        v = self.backend.vector(verb)
        if v is None:
            return None
        return float(v @ self.prismatic), float(v @ self.revolute)


_centroid_cache: dict[str, _Centroids] = {}


def _centroids(backend_name: str) -> _Centroids:
    if backend_name not in _centroid_cache:
        from kinograph.language.embeddings import get_backend

        _centroid_cache[backend_name] = _Centroids(get_backend(backend_name))
    return _centroid_cache[backend_name]


def default_margin(backend: str, grounder: str = "hard") -> float:
    """The measured default margin of ``grounder`` (hard or soft) on ``backend``."""
    cal = calibration()
    if backend not in cal:
        raise KinographError(f"no calibration for backend {backend!r} (run kinograph bench language --calibrate)")
    c = cal[backend]
    return float(c.get("soft_margin", c["margin"]) if grounder == "soft" else c["margin"])


def default_temperature(backend: str) -> float:
    cal = calibration()
    if backend not in cal:
        raise KinographError(f"no calibration for backend {backend!r} (run kinograph bench language --calibrate)")
    return float(cal[backend]["temperature"])


@dataclass(frozen=True)
class HardGrounder(Grounder):
    """Nearest seed centroid by cosine distance, subject to a margin (paper eq. 5)."""

    backend: str = "glove"
    margin: float = 0.0
    name: str = field(init=False, default="hard")

    def distances(self, verb: str) -> tuple[float, float] | None:
        """Cosine distances (1 - cos) to the prismatic and revolute centroids; None if unknown."""
        c = _centroids(self.backend).cosines(verb.lower())
        return None if c is None else (1.0 - c[0], 1.0 - c[1])

    def verb_likelihood(self, verb: str) -> Likelihood:
        d = self.distances(verb)
        if d is None:
            return AMBIGUOUS
        gap = d[1] - d[0]  # > 0: nearer to prismatic
        if gap > self.margin:
            return Likelihood(1.0, 0.0)
        if gap < -self.margin:
            return Likelihood(0.0, 1.0)
        return AMBIGUOUS

    def describe(self) -> str:
        return f"hard/{self.backend}/margin={self.margin:g}"


@dataclass(frozen=True)
class SoftGrounder(HardGrounder):
    """p(M) = softmax over M of cos(verb, centroid_M) / temperature."""

    temperature: float = 0.05
    name: str = field(init=False, default="soft")

    @property
    def tie(self) -> float:
        return math.tanh(self.margin / (2.0 * self.temperature))

    def verb_likelihood(self, verb: str) -> Likelihood:
        c = _centroids(self.backend).cosines(verb.lower())
        if c is None:
            return AMBIGUOUS
        return softmax_likelihood(c[0], c[1], self.temperature)

    def describe(self) -> str:
        return f"soft/{self.backend}/margin={self.margin:g}/T={self.temperature:g}"


def softmax_likelihood(cos_p: float, cos_r: float, temperature: float) -> Likelihood:
    z = (cos_p - cos_r) / temperature
    pp = 1.0 / (1.0 + math.exp(-max(min(z, 700.0), -700.0)))
    return Likelihood(pp, 1.0 - pp)


def make_grounder(
    name: str = "hard",
    backend: str = "glove",
    margin: float | None = None,
    temperature: float | None = None,
) -> Grounder:
    """A grounder by name, with the backend's calibrated defaults where a value is None."""
    name = name.lower()
    if name == "dictionary":
        return DictionaryGrounder()
    if name not in GROUNDERS:
        raise KinographError(f"unknown grounder {name!r} (choose from {', '.join(GROUNDERS)})")
    from kinograph.language.embeddings import BACKENDS

    if backend not in BACKENDS:
        raise KinographError(f"unknown embedding backend {backend!r} (choose from {', '.join(BACKENDS)})")
    m = default_margin(backend, name) if margin is None else float(margin)
    if m < 0:
        raise KinographError(f"margin must be >= 0, got {m}")
    if name == "hard":
        return HardGrounder(backend=backend, margin=m)
    t = default_temperature(backend) if temperature is None else float(temperature)
    if not t > 0:
        raise KinographError(f"temperature must be > 0, got {t}")
    return SoftGrounder(backend=backend, margin=m, temperature=t)


def ground(parsed: list[VerbNoun], grounder: Grounder, noun_evidence: bool = True) -> list[Mention]:
    """Ground parsed (verb, noun) pairs into Mentions."""
    return [grounder.mention(vn, noun_evidence) for vn in parsed]
