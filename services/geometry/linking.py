"""Exact Euclidean components of many point sets at once (SPEC: clusters, distance 0.12 m).

Two points are linked when they are at most ``d`` apart; components are those of that graph.
They are exact, but computed on voxels instead of point pairs, which for dense depth (hundreds of
neighbours per point within 0.12 m) would cost tens of milliseconds:

1. points are binned into voxels of side ``d / sqrt(3)``: two points of one voxel are closer than
   ``d``, so every voxel is connected inside. Each voxel's representative is a point near its
   centre, so that neighbouring representatives are about a side apart and mostly link;
2. face, edge and corner neighbours whose representatives are within ``d`` are linked. Every such
   link is a real one, so these components are parts of the true ones; on a dense surface they
   usually are the true ones already, and a set left in one part is finished;
3. a link between two parts can only join voxels at most two apart on each axis (``d < 2 *
   side``). Every such voxel pair across two parts is checked exactly: representatives first,
   then, for the pairs still across after merging those links, all point pairs. The pairs are
   found from the voxels outside their set's largest part (every pair across parts has one end
   there) when they are fewer than half of the voxels, otherwise from every voxel over one half
   of the neighbourhood.

All the sets of a frame (one per instance and modality) go through these steps together: each
set has its own block of voxel keys, padded by two voxels on every side so that no neighbour
offset leaves it, and the voxel graph simply has no edge between blocks. The work per point is
the same as set by set, but the fixed cost of some 60 numpy calls is paid once per frame instead
of once per set. On the benchmark frame (8 sets, 7200 points, 2-core machine) clustering and
selection take about 1.3 ms together, against 2.0 ms set by set and 2.5 ms for the former
search (``cKDTree`` pairs of representatives, then ``sparse_distance_matrix`` per part).

Neighbours are looked up in a dense voxel-id grid when it is small, otherwise by binary search in
the sorted voxel keys. Point distances are summed in x, y, z order and compared with ``d * d``,
as a k-d tree does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

_CUBE1 = np.array(list(np.ndindex(3, 3, 3))) - 1
_CUBE2 = np.array(list(np.ndindex(5, 5, 5))) - 2
_ADJACENT = _CUBE1[13 + 1 :]  # the 13 of the 26 neighbours whose key is larger
_REACH_HALF = _CUBE2[62 + 1 :]  # the 62 of the 124 voxels within two whose key is larger
_REACH = np.delete(_CUBE2, 62, axis=0)  # all 124
_DENSE_CELLS_PER_VOXEL = 1024  # voxel-id grid when it has at most this many cells per voxel
_DENSE_CELLS_MAX = 1 << 22  # and at most this many in all (16 MB)
_ENUMERATED_PAIRS = 20_000  # point pairs compared one by one before a k-d tree takes over


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(n,) lowest node id of each node's connected component, for undirected edges (i, j).

    Hook and compress in numpy: every root adopts the lowest root across its edges, then
    pointers are jumped to their roots, until no edge joins two roots; edges found inside one
    component are dropped for the next round. Kept instead of
    ``scipy.sparse.csgraph.connected_components``: on the benchmark frame's voxel graph (1255
    nodes, 4400 edges) this takes about 110 us, scipy 210 us on a CSR graph built directly from
    the sorted edges and 300 us through ``coo_matrix``, mostly input validation and conversion.
    """
    labels = np.arange(n)
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    while i.size:
        li, lj = labels.take(i), labels.take(j)
        cross = li != lj
        if not cross.any():
            break
        i, j, li, lj = i[cross], j[cross], li[cross], lj[cross]
        np.minimum.at(labels, np.maximum(li, lj), np.minimum(li, lj))
        while True:
            jumped = labels.take(labels)
            if (jumped == labels).all():
                break
            labels = jumped
    return labels


@dataclass(frozen=True)
class _Voxels:
    """Points binned into voxels, sorted by voxel key; runs of equal key are the voxels."""

    order: np.ndarray  # (N,) point index at each sorted position
    start: np.ndarray  # (M,) sorted position of each voxel's first point, its representative
    size: np.ndarray  # (M,) points per voxel
    keys: np.ndarray  # (M,) voxel keys, ascending; each set has its own padded block
    group: np.ndarray  # (M,) set of each voxel (ascending, as the blocks are)
    strides: np.ndarray  # (3, G) key step of one voxel along x, y, z in each set's block
    cells: int  # key range of all blocks
    rep_xyz: np.ndarray  # (3, M) coordinates of each voxel's representative

    @cached_property
    def _grid(self) -> np.ndarray | None:
        """Voxel id of every key (-1: empty), when that grid is small enough."""
        m = self.keys.size
        if self.cells > min(_DENSE_CELLS_PER_VOXEL * m, _DENSE_CELLS_MAX):
            return None
        dtype = np.int16 if m < 2**15 else np.int32  # half the memory to fill and read
        grid = np.full(self.cells, -1, dtype=dtype)
        grid[self.keys] = np.arange(m, dtype=dtype)
        return grid

    def lookup(self, src: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, b): voxel pairs with b the voxel at ``offset`` from voxel a in ``src``, if any."""
        # (len(src), K) key steps; (G, K) built C-ordered, whose rows ``take`` gathers fast
        step = (self.strides.T @ offsets.T).take(self.group.take(src), axis=0)
        q = (self.keys.take(src)[:, None] + step).reshape(-1)
        if self._grid is not None:
            found = self._grid.take(q)
        else:
            pos = np.minimum(np.searchsorted(self.keys, q), self.keys.size - 1)
            found = np.where(self.keys.take(pos) == q, pos, -1)
        hit = np.flatnonzero(found >= 0)
        return src.take(hit // offsets.shape[0]), found.take(hit)


def _voxelize(pt: np.ndarray, starts: np.ndarray, sizes: np.ndarray, side: float) -> _Voxels:
    """Voxels of (3, N) points whose sets of ``sizes`` points begin at ``starts``.

    A set's voxel (i, j, k) has key ``base + (i - i0 + 2) * s0 + (j - j0 + 2) * s1 + (k - k0 +
    2)`` in its padded block; the per-set constants are folded so that each point costs one
    product per axis. One ``np.sort`` of packed integers (voxel key, then distance to the voxel
    centre in 64 steps, then point index) stands for an ``argsort`` (three times slower): a
    voxel's first point, its representative, is one near its centre.
    """
    n = pt.shape[1]
    scaled = pt / side
    vox = np.floor(scaled)
    ivox = vox.astype(np.int64)
    lo = np.minimum.reduceat(ivox, starts, axis=1)
    dims = np.maximum.reduceat(ivox, starts, axis=1) - lo + 5  # padded block size per set
    s0, s1 = dims[1] * dims[2], dims[2]
    block = dims[0] * s0
    end = np.cumsum(block)
    const = end - block + (2 - lo[0]) * s0 + (2 - lo[1]) * s1 + (2 - lo[2])
    keys = ivox[0] * np.repeat(s0, sizes) + ivox[1] * np.repeat(s1, sizes)
    keys += ivox[2] + np.repeat(const, sizes)
    cells = int(end[-1])
    index_bits = max(1, (n - 1).bit_length())
    if cells.bit_length() + 6 + index_bits <= 62:
        o = scaled - vox - 0.5  # position in the voxel relative to its centre, in sides
        near = ((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) * 84.0).astype(np.int64)  # 0..63
        packed = (((keys << 6) | near) << index_bits) | np.arange(n)
        packed.sort()
        order = packed & ((1 << index_bits) - 1)
        sk = packed >> (6 + index_bits)
    else:
        order = np.argsort(keys, kind="stable")
        sk = keys.take(order)
    cut = np.ones(n + 1, dtype=bool)  # where a voxel starts, and the end
    np.not_equal(sk[1:], sk[:-1], out=cut[1:n])
    edge = np.flatnonzero(cut)
    start = edge[:-1]
    vkeys = sk.take(start)
    group = np.searchsorted(end, vkeys, side="right")
    strides = np.stack([s0, s1, np.ones_like(s1)])
    rep_xyz = pt.take(order.take(start), axis=1)
    return _Voxels(order, start, edge[1:] - start, vkeys, group, strides, cells, rep_xyz)


def _within(pt: np.ndarray, a: np.ndarray, b: np.ndarray, d2: float) -> np.ndarray:
    """Whether points a and b of (3, N) points (or voxel representatives) are at most sqrt(d2)
    apart."""
    dx, dy, dz = pt.take(a, axis=1) - pt.take(b, axis=1)
    return dx * dx + dy * dy + dz * dz <= d2


def _points_of(v: _Voxels, voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(point index, voxel) of every point of the given voxels."""
    size = v.size.take(voxels)
    offset = np.repeat(v.start.take(voxels) - (np.cumsum(size) - size), size)
    return v.order.take(offset + np.arange(offset.size)), np.repeat(voxels, size)


def _point_links(
    pt: np.ndarray, v: _Voxels, labels: np.ndarray, a: np.ndarray, b: np.ndarray, d: float
) -> tuple[np.ndarray, np.ndarray]:
    """(x, y): voxel pairs joined by a pair of points within ``d``, found among the points of
    the voxel pairs (a, b), each a pair across two parts.

    A few point pairs are all compared; beyond ``_ENUMERATED_PAIRS`` (two dense objects a few
    centimetres too far apart to link give tens of thousands), a k-d tree of the points on the
    lower-label side of each pair searches those of the other side.
    """
    nb = v.size.take(b)
    count = v.size.take(a) * nb
    if int(count.sum()) <= _ENUMERATED_PAIRS:
        pair = np.repeat(np.arange(a.size), count)
        k = np.arange(pair.size) - np.repeat(np.cumsum(count) - count, count)
        nbp = nb.take(pair)
        pa = v.order.take(v.start.take(a).take(pair) + k // nbp)
        pb = v.order.take(v.start.take(b).take(pair) + k % nbp)
        hit = pair[_within(pt, pa, pb, d * d)]
        return a.take(hit), b.take(hit)
    low = labels.take(a) < labels.take(b)
    px, vx = _points_of(v, np.unique(np.where(low, a, b)))
    py, vy = _points_of(v, np.unique(np.where(low, b, a)))
    near = cKDTree(pt.take(px, axis=1).T).sparse_distance_matrix(
        cKDTree(pt.take(py, axis=1).T), d, output_type="ndarray"
    )
    x, y = vx.take(near["i"]), vy.take(near["j"])
    # the trees hold the points of every set of the frame, which may overlap in space (an
    # instance's LiDAR and depth points, two detections of one object): links stay in a set
    same = v.group.take(x) == v.group.take(y)
    return x[same], y[same]


def _parts(v: _Voxels, first: np.ndarray, pt: np.ndarray, d2: float) -> np.ndarray:
    """(M,) root voxel of each voxel's component (steps 2 and 3); ``first``: each set's first
    voxel, which is the root of its own component."""
    m = v.keys.size
    a, b = v.lookup(np.arange(m), _ADJACENT)
    near = _within(v.rep_xyz, a, b, d2)
    labels = components(m, a[near], b[near])
    split = labels != first.take(v.group)  # a voxel outside its set's first part
    if not split.any():
        return labels
    multi = np.zeros(first.size, dtype=bool)
    multi[v.group[split]] = True
    many = multi.take(v.group)  # voxels of the sets left in several parts
    counts = np.bincount(labels, minlength=m)
    largest = first.copy()
    bounds = np.append(first, m)
    for g in np.flatnonzero(multi):
        largest[g] += int(np.argmax(counts[bounds[g] : bounds[g + 1]]))
    outside = np.flatnonzero(many & (labels != largest.take(v.group)))
    if 2 * outside.size < np.count_nonzero(many):
        a, b = v.lookup(outside, _REACH)
    else:
        a, b = v.lookup(np.flatnonzero(many), _REACH_HALF)
    across = labels.take(a) != labels.take(b)
    a, b = a[across], b[across]
    near = _within(v.rep_xyz, a, b, d2)
    if near.any():
        labels = components(m, labels.take(a[near]), labels.take(b[near])).take(labels)
    # all point pairs, only of the voxel pairs still across whose representatives did not link
    unsure = (labels.take(a) != labels.take(b)) & ((v.size.take(a) > 1) | (v.size.take(b) > 1))
    if unsure.any():
        x, y = _point_links(pt, v, labels, a[unsure], b[unsure], math.sqrt(d2))
        if x.size:
            labels = components(m, labels.take(x), labels.take(y)).take(labels)
    return labels


def set_components(pt: np.ndarray, sizes: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each of the (3, N) points, which are consecutive non-empty sets
    of ``sizes`` points; labels restart at 0 in each set and are numbered in the order of each
    component's lowest voxel key, so they do not depend on the order in which links are found,
    nor on which sets are processed together."""
    starts = np.cumsum(sizes) - sizes
    v = _voxelize(pt, starts, sizes, distance_m / math.sqrt(3.0) * (1.0 - 1e-9))
    first = np.searchsorted(v.group, np.arange(starts.size))  # each set's first voxel
    labels = _parts(v, first, pt, distance_m * distance_m)
    # roots are each component's lowest voxel: counting roots ranks them by voxel key
    ranks = np.cumsum(labels == np.arange(labels.size)) - 1
    local = ranks.take(labels) - ranks.take(first).take(v.group)
    out = np.empty(pt.shape[1], dtype=np.int64)
    out[v.order] = np.repeat(local, v.size)
    return out


def linked_components(point_sets: list[np.ndarray], distance_m: float) -> list[np.ndarray]:
    """Per (N_k, 3) point set, the (N_k,) component label of each point, labels 0..C_k-1, for
    links of length <= ``distance_m`` (see ``set_components``)."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sizes = np.array([p.shape[0] for p in sets], dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    flat = np.zeros(int(sizes.sum()), dtype=np.int64)
    if flat.size > 1:  # empty sets hold no point to skip
        pt = np.ascontiguousarray(np.concatenate(sets).T)  # (3, N) rows
        flat = set_components(pt, sizes[sizes > 0], distance_m)
    return [flat[s : s + n] for s, n in zip(starts.tolist(), sizes.tolist(), strict=True)]
