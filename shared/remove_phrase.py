"""What a REMOVE's detection phrase may say: its category and descriptive words, nothing else.

A REMOVE clears LiDAR obstacle cells wherever the detector finds its phrase. The detector scores
every token of the phrase, so any other noun in it ("curtain person", "curtain and door", "curtain
next to the wall") lets a box on that other object be taken for the category, and the obstacle the
robot must avoid is cleared. So a REMOVE phrase holds (ours, not the paper's):

* the category's words once, in order, contiguous (the last one may be plural: "curtains");
* otherwise only words from ``DESCRIPTIVE_WORDS``, a fixed list of colour, material, size, shape,
  state and position adjectives (plus the articles), none of them a noun that names an object;
* no digits and no punctuation other than the commas and hyphens of ordinary descriptions.

Both the VLM's policy (a REMOVE proposal whose phrase breaks the rule never leaves the VLM stage)
and the grounding stage (which refuses such a proposal again, whoever published it) use this
module; ``category_word_ranges`` then tells the detector backend which characters of the phrase are
the category's own, so that a REMOVE box counts only when those tokens carry its score.
"""

from __future__ import annotations

import re
from collections.abc import Iterable


def _listed(text: str) -> frozenset[str]:
    """The words of a whitespace-separated list (keeps the lists below readable)."""
    return frozenset(text.split())


COLOURS = _listed(
    "red orange yellow green blue purple violet pink brown black white grey gray beige cream "
    "silver golden tan maroon navy dark light pale bright colourful colorful multicoloured "
    "multicolored"
)
SURFACES = _listed(
    "transparent translucent clear see-through opaque sheer striped patterned checkered plaid "
    "floral plain shiny glossy matte dull faded dirty clean"
)
MATERIALS = _listed(
    "plastic pvc vinyl rubber fabric cloth cotton linen velvet silk wool woollen woolen canvas "
    "nylon polyester mesh lace beaded bead leafy grassy"
)
SIZES_SHAPES = _listed(
    "small large big long short tall low high wide narrow thin thick heavy light-weight "
    "lightweight full-length floor-length dense sparse overgrown wild dry soft flexible loose "
    "flowing"
)
STATES = _listed("hanging draped drawn open closed half-open half-closed partly swaying")
POSITIONS = _listed(
    "left right leftmost rightmost central centre center middle front rear upper lower top "
    "bottom nearest farthest furthest distant"
)
ARTICLES = frozenset({"a", "an", "the"})
DESCRIPTIVE_WORDS = COLOURS | SURFACES | MATERIALS | SIZES_SHAPES | STATES | POSITIONS | ARTICLES

_WORD = re.compile(r"[a-z]+(?:-[a-z]+)*")
_ALLOWED_CHARS = re.compile(r"^[a-z ,\-]*$")


def words(text: str) -> list[tuple[str, int, int]]:
    """The lower-case words of ``text`` with their character ranges (hyphenated words whole)."""
    return [(m.group(), m.start(), m.end()) for m in _WORD.finditer(text.lower())]


def _plural_of(word: str, base: str) -> bool:
    return word in (base, base + "s", base + "es")


def category_word_ranges(phrase: str, category: str) -> list[tuple[int, int]] | None:
    """Character ranges of the category's words where they first occur in ``phrase``, or None.

    The words must be contiguous and in order, the last one possibly plural; ranges index the
    lower-cased ``phrase`` as given (callers pass the form the detector's prompt holds).
    """
    p, c = words(phrase), [w for w, _, _ in words(category)]
    if not c:
        return None
    for i in range(len(p) - len(c) + 1):
        window = p[i : i + len(c)]
        if [w for w, _, _ in window[:-1]] == c[:-1] and _plural_of(window[-1][0], c[-1]):
            return [(a, b) for _, a, b in window]
    return None


def remove_phrase_problem(
    phrase: str, category: str, extra_words: Iterable[str] = ()
) -> str | None:
    """Why ``phrase`` may not be a REMOVE's detection phrase for ``category``; None when it may.

    ``extra_words`` are descriptive words an operator adds to the fixed list (configuration).
    """
    text = phrase.lower()
    if not _ALLOWED_CHARS.match(text):
        bad = sorted({ch for ch in text if not _ALLOWED_CHARS.match(ch)})
        return f"characters {''.join(bad)!r} are not allowed in a REMOVE phrase"
    ranges = category_word_ranges(text, category)
    if ranges is None:
        return f"the phrase does not name the category {category!r}"
    allowed = DESCRIPTIVE_WORDS | {w.lower() for w in extra_words}
    own = set(ranges)
    others = [w for w, a, b in words(text) if (a, b) not in own and w not in allowed]
    if others:
        return f"words that are neither the category nor descriptive: {', '.join(others)}"
    return None
