"""Constructions the parser repairs beyond the dev half's wording (the second dev set,
``corpus_dev2.tsv``): nominalisations, gapping, amounts, body-part words naming parts, participles,
sentences the tagger rooted in a noun, unlisted verbs tagged as nouns; and the lemmatizer, the
tokenizer and the GloVe lookups the speed work changed."""

from __future__ import annotations

import numpy as np
import pytest

from kinograph.language import parse_caption
from kinograph.language.parsing import known_verb, lemmas


def _pairs(caption: str) -> set[tuple[str, str]]:
    """(head noun, verb) of every mention with a noun."""
    return {(vn.head, vn.verb) for vn in parse_caption(caption) if vn.noun}


def _types(caption: str) -> dict[str, str]:
    from kinograph.language import ground_caption, make_grounder
    from kinograph.language.evaluation import combine_type

    g = make_grounder("hard", "glove")
    ms = ground_caption(caption, g)
    return {h: combine_type(g, [m for m in ms if m.head == h]) for h in dict.fromkeys(m.head for m in ms)}


@pytest.mark.parametrize("caption, pair", [
    ("The opening of the hatch takes two seconds.", ("hatch", "open")),
    ("A quick twist of the knob starts the stove.", ("knob", "twist")),
    ("We watch the rotation of the turntable.", ("turntable", "rotate")),
    ("The extension of the telescopic arm is smooth.", ("arm", "extend")),
    ("After the sliding of the drawer, the lid is flipped.", ("drawer", "slide")),
])
def test_a_noun_naming_a_motion_with_of(caption, pair):
    assert pair in _pairs(caption)


def test_a_nominalisation_is_the_patients_motion_and_not_the_agents_manner():
    assert _types("The rotation of the turntable is slow.")["turntable"] == "revolute"
    assert _types("The extension of the telescopic arm is smooth.")["arm"] == "prismatic"
    # "with a flick of the wrist" is how the agent moves, not a part
    assert _pairs("With a flick of the wrist he spins the wheel.") == {("wheel", "spin")}
    # a noun the noun lexicon knows as a part is that part, not a motion: "the slide of ..."
    assert all(v != "slide" for _, v in _pairs("The slide of the microscope moves sideways."))


def test_an_amount_is_no_object():
    assert _pairs("The swing door swings both ways.") == {("door", "swing")}
    assert ("second", "take") not in _pairs("The opening of the hatch takes two seconds.")


def test_gapping_shares_the_verb():
    assert _pairs("He opens the drawer, and she the cabinet.") == {("drawer", "open"), ("cabinet", "open")}
    assert _pairs("First the lid opens, then the flap.") == {("lid", "open"), ("flap", "open")}
    t = _types("He opens the drawer, and she the cabinet.")
    assert t == {"drawer": "prismatic", "cabinet": "revolute"}


def test_body_part_words_naming_a_part_of_a_thing():
    assert ("hand", "rotate") in _pairs("The hands of the clock rotate.")
    assert ("finger", "slide") in _pairs("The gripper fingers slide together.")
    # the agent's own hand stays the agent
    assert _pairs("The operator's hand turns the crank.") == {("crank", "turn")}
    assert _pairs("She turns the knob with her left hand.") == {("knob", "turn")}


def test_a_participle_before_its_noun():
    assert ("flap", "fold") in _pairs("A folded flap hangs from the side of the box.")
    assert ("lid", "lift") in _pairs("The suitcase lid is unzipped and lifted.")


def test_a_sentence_the_tagger_rooted_in_a_noun():
    assert {("seat", "tilt"), ("backrest", "tilt")} <= _pairs("Both the seat and the backrest tilt.")
    assert {("lid", "swing"), ("flap", "swing"), ("hatch", "swing")} <= _pairs("The lid, the flap and the hatch all swing open.")


def test_can_as_a_noun():
    assert ("lid", "open") in _pairs("He opens the paint can lid with a screwdriver.")
    assert _pairs("He can open the lid.") == {("lid", "open")}


def test_an_unlisted_verb_tagged_as_a_noun():
    (vn,) = parse_caption("The tray zips out.")
    assert (vn.head, vn.verb, vn.cues) == ("tray", "zip", ("out",))
    assert _pairs("The flap wags.") == {("flap", "wag")}
    # no verb at all: a plural noun is no verb
    assert parse_caption("The kitchen drawers.") == []
    # a sentence whose verb the parse found keeps it
    assert _pairs("The tray holds cups.") == set()


def test_lemmas_from_the_models_lemmatizer_tables():
    assert lemmas("slid", "VERB") == ("slide",)
    assert lemmas("swivels", "VERB") == ("swivel",)
    assert lemmas("zips", "VERB") == ("zip",)
    assert lemmas("lens", "NOUN") == ("lens",)
    assert lemmas("backrests", "NOUN") == ("backrest",)
    assert lemmas("hinges", "NOUN") == ("hinge",)
    assert known_verb("traverse") and not known_verb("tray")


def test_the_default_tokenizer_equals_the_models_saved_one():
    """load_spacy builds the tokenizer from the English defaults instead of reading it from disk:
    that is only right while the model's saved tokenizer has the same rules and patterns."""
    import spacy

    from kinograph.language.parsing import SPACY_MODEL, load_spacy

    ours = load_spacy().tokenizer
    saved = spacy.load(SPACY_MODEL, exclude=["ner", "parser", "tagger", "tok2vec", "lemmatizer", "attribute_ruler"]).tokenizer
    assert ours.rules == saved.rules and len(saved.rules) > 1000
    for k in ("prefix_search", "suffix_search", "infix_finditer", "url_match"):
        assert getattr(ours, k).__self__.pattern == getattr(saved, k).__self__.pattern
    assert ours.token_match == saved.token_match


def test_glove_lookups():
    from kinograph.language.embeddings import get_backend

    g = get_backend("glove")
    a, b, missing = g.vectors(["Slide", "rotate", "zzqxqzz"])
    assert missing is None and "zzqxqzz" not in g and "slide" in g
    assert np.isclose(np.linalg.norm(a), 1.0) and np.isclose(np.linalg.norm(b), 1.0)
    row = int(np.flatnonzero(np.asarray(g._words.to_pylist()[:50000]) == "slide")[0])
    x = np.asarray(g._matrix[row], dtype=np.float64)
    assert np.allclose(a, x / np.linalg.norm(x))
    assert np.array_equal(g.vector("slide"), a)
    assert float(a @ g.vector("glide")) > float(a @ g.vector("banana"))


def test_dashes_numbers_path_verbs_and_stative_verbs():
    # a spaced dash sets off an aside as commas do; a hyphen inside a word stays
    assert ("lid", "hinge") in _pairs("The lid - hinged at the back - flips up.")
    assert ("seat", "flip") in _pairs("The fold-down seat flips up.")
    # "about" before a number means approximately: no rotation cue
    (vn,) = parse_caption("The sash window is pushed up by about twenty centimetres.")
    assert vn.cues == ()
    assert parse_caption("The wheel turns around its axle.")[0].cues == ("around _", "_ axle")
    # go / come / run with a direction word are motion; a lexicon noun before them stays the noun
    assert _pairs("The piston goes up and down inside the cylinder.") == {("piston", "go")}
    assert _pairs("The press lever goes down.") == {("lever", "go")}
    assert _pairs("The cat goes through.") == set()
    # stative verbs and verbs of sound are no motion
    assert _pairs("The fridge hums as the freezer drawer glides out.") == {("drawer", "glide")}
    assert _pairs("A folded flap hangs from the side of the box.") == {("flap", "fold")}


def test_the_second_dev_set_is_dev_side_and_calibrated_on():
    from kinograph.language.evaluation import DEV_HALVES, corpus_cases, dev_cases

    assert DEV_HALVES == ("dev", "dev2") and "test" not in DEV_HALVES
    dev2 = corpus_cases("dev2")
    assert len(dev2) >= 200 and len(dev_cases()) == len(corpus_cases("dev")) + len(dev2)
    assert {"nominal", "participle", "particle", "relative", "of", "ellipsis", "coordinated"} <= {c.style for c in dev2}


def test_the_object_of_a_path_verb_is_the_path():
    assert _pairs("The lift car climbs the shaft.") == {("car", "climb")}
    assert _pairs("The gondola ascends the cable.") == {("gondola", "ascend")}
    assert _pairs("The carriage of the 3D printer traverses the gantry.") == {("carriage", "traverse")}
    # a causative verb's object is still the part moved
    assert _pairs("The servo rotates the robot's wrist.") == {("wrist", "rotate")}


def test_a_pronoun_finds_the_subject_of_a_verb_tagged_as_a_noun():
    # "sticks" is tagged a noun with "drawer" compounded onto it: "it" is still the drawer
    got = _pairs("The pantry drawer sticks at first, but he wiggles it free and slides it out.")
    assert ("drawer", "slide") in got and ("", "slide") not in {(vn.head, vn.verb) for vn in parse_caption(
        "The pantry drawer sticks at first, but he wiggles it free and slides it out.")}
