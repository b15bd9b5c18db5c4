"""``Region``'s set algebra against Python's sets of (i, j) cells: union, intersection, IoU and
the centroid, on cells of both signs (the key's low word is unsigned)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from navpatch.shared.grid import Region

cells = st.lists(st.tuples(st.integers(-40, 40), st.integers(-40, 40)), max_size=120)


def _region(c: list[tuple[int, int]]) -> Region:
    return Region.from_cells(np.array(c, dtype=np.int64).reshape(-1, 2), 0.05)


def _set(r: Region) -> set[tuple[int, int]]:
    return {(int(i), int(j)) for i, j in r.cells}


@settings(deadline=None, max_examples=150)
@given(cells, cells)
def test_set_algebra_is_that_of_the_cell_sets(a, b):
    ra, rb = _region(a), _region(b)
    sa, sb = set(a), set(b)
    assert _set(ra.union(rb)) == sa | sb
    inter = ra.intersection(rb)
    assert _set(inter) == sa & sb
    assert inter.keys.tolist() == sorted(inter.keys.tolist())  # still sorted, unique keys
    union = len(sa | sb)
    assert ra.iou(rb) == (len(sa & sb) / union if union else 0.0)
    if sa:
        want = (np.array(sorted(sa), dtype=np.float64) + 0.5).mean(axis=0) * 0.05
        np.testing.assert_allclose(ra.centroid, want, rtol=0, atol=1e-12)
        assert not ra.centroid.flags.writeable
    else:
        assert np.isnan(ra.centroid).all()
