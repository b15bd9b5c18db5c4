"""The in-process bus's key matching (``shared.bus.key_matches``) is zenoh's: for a key
expression with ``*`` and ``**`` chunks and a concrete key, it matches exactly when
``zenoh.KeyExpr(pattern).intersects(KeyExpr(key))``, verbatim ``@`` chunks included (zenoh's
wildcards never match a chunk that starts with "@"). Sub-chunk wildcards (``a$*``) are not used
by NavPatch and not generated."""

from __future__ import annotations

import zenoh
from hypothesis import given
from hypothesis import strategies as st

from navpatch.shared.bus import key_matches
from navpatch.shared.keys import Keys
from navpatch.shared.topics import TOPICS

CHUNKS = st.sampled_from(["navpatch", "robot0", "a", "b", "@adv", "@ros2_lv"])
keys = st.lists(CHUNKS, min_size=1, max_size=6).map("/".join)
patterns = st.lists(st.one_of(CHUNKS, st.just("*"), st.just("**")), min_size=1, max_size=6).map(
    "/".join
)


@given(pattern=patterns, key=keys)
def test_key_matches_is_zenohs_intersects(pattern, key):
    zenoh_says = zenoh.KeyExpr.autocanonize(pattern).intersects(zenoh.KeyExpr(key))
    assert key_matches(pattern, key) == zenoh_says


def test_the_fleet_wildcards_match_every_topic():
    for t in TOPICS:
        key = t.key(Keys("robot7"))
        assert key_matches("navpatch/*/" + t.path, key) and key_matches("navpatch/**", key)
        assert not key_matches("navpatch/robot0/" + t.path, key)
