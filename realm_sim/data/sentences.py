"""The benchmark speaker's text: a small generator of everyday English phrases, written for this project.

A phrase is one or two clauses (subject, verb, object, an optional time or place), sometimes opened
by a discourse marker and joined by a connective. Every word that may carry emphasis (adjectives,
intensifiers, nouns of the object) is listed, so the SSML can stress one of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUBJECTS = ("I", "we", "my sister", "my brother", "the neighbours", "our teacher", "a friend of mine",
            "the new manager", "my grandmother", "the kids", "everyone at work", "the doctor", "my cousin",
            "the driver", "our landlord", "the old man next door", "my partner", "the whole team")
VERBS = ("talked about", "found", "bought", "forgot", "painted", "visited", "cooked", "fixed", "lost", "borrowed",
         "cleaned", "remembered", "carried", "sold", "described", "ordered", "waited for", "looked at", "built",
         "planned", "finished", "noticed", "photographed", "moved")
ADJECTIVES = ("old", "small", "huge", "strange", "beautiful", "broken", "expensive", "quiet", "famous", "tiny",
              "wonderful", "terrible", "brand new", "yellow", "heavy", "lovely", "empty", "noisy")
NOUNS = ("bridge", "garden", "kitchen", "bicycle", "piano", "letter", "window", "train", "garage", "painting",
         "village", "river", "market", "library", "jacket", "boat", "museum", "festival", "concert", "mountain",
         "restaurant", "birthday cake", "photograph", "umbrella")
ADJUNCTS = ("last weekend", "after lunch", "near the station", "in the evening", "on Sunday", "this morning",
            "before the holidays", "at the end of the street", "yesterday", "in the rain", "for three hours",
            "on the way home", "last summer", "down by the harbour")
INTENSIFIERS = ("really", "very", "totally", "absolutely", "so", "incredibly")
CONNECTIVES = ("and then", "but", "so", "because", "and", "although", "while", "until")
MARKERS = ("well", "you know", "actually", "honestly", "anyway", "so")
ENDINGS = (".", ".", ".", "?", "!", ",")  # the phrase's closing punctuation, which shapes its intonation


@dataclass
class Phrase:
    """Words of one phrase, the indices of words that may carry emphasis, and where a clause ends."""

    words: list[str]
    emphasis_candidates: list[int]
    clause_ends: list[int]  # indices of words after which a hesitation may fall
    ending: str


def _pick(rng: np.random.Generator, options: tuple[str, ...]) -> str:
    return options[int(rng.integers(len(options)))]


def _clause(rng: np.random.Generator, words: list[str], candidates: list[int]) -> None:
    words.extend(_pick(rng, SUBJECTS).split())
    words.extend(_pick(rng, VERBS).split())
    article = "the" if rng.random() < 0.6 else "a"
    described: list[tuple[str, bool]] = []  # (word, may carry emphasis) after the article
    if rng.random() < 0.7:
        if rng.random() < 0.4:
            described.append((_pick(rng, INTENSIFIERS), True))
        *first, last = _pick(rng, ADJECTIVES).split()
        described += [(w, False) for w in first] + [(last, True)]
    first_noun, *rest = _pick(rng, NOUNS).split()
    described += [(first_noun, True)] + [(w, False) for w in rest]
    words.append("an" if article == "a" and described[0][0][0] in "aeiou" else article)
    for word, stressable in described:
        if stressable:
            candidates.append(len(words))
        words.append(word)
    if rng.random() < 0.5:
        words.extend(_pick(rng, ADJUNCTS).split())


def phrase(rng: np.random.Generator, clauses: int) -> Phrase:
    """A phrase of `clauses` clauses (1 or more), drawn from `rng`."""
    words: list[str] = []
    candidates: list[int] = []
    ends: list[int] = []
    if rng.random() < 0.25:
        words.extend(_pick(rng, MARKERS).split())
        ends.append(len(words) - 1)
    for c in range(clauses):
        if c:
            ends.append(len(words) - 1)
            words.extend(_pick(rng, CONNECTIVES).split())
        _clause(rng, words, candidates)
    return Phrase(words, candidates, ends, _pick(rng, ENDINGS))
