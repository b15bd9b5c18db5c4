"""Exact Euclidean clusters of many point sets at once (SPEC: clusters, distance 0.12 m), compiled.

Two points are linked when they are at most ``d`` apart; components are those of that graph.
They are exact, but found on voxels instead of all point pairs, which for dense depth (hundreds
of neighbours per point within 0.12 m) would cost tens of milliseconds:

1. points are binned into voxels of side ``d / sqrt(3)`` (shrunk by 1e-9): two points of one
   voxel are closer than ``d``, so a voxel is connected inside and is one union-find node;
2. a link can only join voxels at most two apart on each axis (``d < 2 * side``). For every such
   pair of voxels whose roots differ, point pairs are compared until one is within ``d``
   (distances summed in x, y, z order and compared with ``d * d``, as a k-d tree does). The 13
   face, edge and corner neighbours go first: on a dense surface they join nearly everything, so
   the farther pairs mostly find both voxels in one component already and cost one lookup.

Neighbours are found in a dense voxel-id grid of each set's bounding block when it is small,
otherwise by binary search in the sorted voxel keys (a far stray point makes the block huge).
Labels restart at 0 in each set and are numbered by each component's lowest voxel in (x, y, z)
lexicographic order of the voxel indices, so they depend neither on the order in which links are
found nor on which sets are processed together (``cluster`` then selects a cluster per set).

The loops are compiled with numba, because the same search written as vectorised numpy costs
some 60 calls of fixed overhead per frame: on the benchmark frame (8 sets, 7200 points, 2-core
machine) clustering and selection took 1.15 ms that way and take 0.47 ms compiled, and after
150 ms idle, as a 6 Hz worker is between frames, 2.3 ms against 1.2 ms. numba's sorts are several
times slower than numpy's, so voxels are grouped by a counting sort and medians are found by
selection. The machine code is cached (``shared.compiled.kernel``); ``kernels.warm_up`` compiles or
loads it before a service declares itself ready.
"""

from __future__ import annotations

import math

import numpy as np

from navpatch.shared.compiled import kernel

_DENSE_CELLS_MAX = 1 << 22  # voxel-id grid of a set's block when it has at most this many cells
_NEAR = np.array([o for o in np.ndindex(3, 3, 3) if o > (1, 1, 1)], dtype=np.int64) - 1
_FAR = (
    np.array(
        [o for o in np.ndindex(5, 5, 5) if o > (2, 2, 2) and max(abs(c - 2) for c in o) == 2],
        dtype=np.int64,
    )
    - 2
)  # with _NEAR: the 62 of the 124 voxels within two whose (i, j, k) is larger


def voxel_side(distance_m: float) -> float:
    """Voxel side for link distance ``distance_m``: its diagonal just under the distance."""
    return distance_m / math.sqrt(3.0) * (1.0 - 1e-9)


@kernel
def _find(parent: np.ndarray, a: int) -> int:
    root = a
    while parent[root] != root:
        root = parent[root]
    while parent[a] != root:  # path compression
        parent[a], a = root, parent[a]
    return root


@kernel
def _linked(pt, order, start_a, end_a, start_b, end_b, d2) -> bool:
    """Whether some point of the first run of ``order`` is within sqrt(d2) of one of the second."""
    for p in range(start_a, end_a):
        a = order[p]
        x, y, z = pt[0, a], pt[1, a], pt[2, a]
        for q in range(start_b, end_b):
            b = order[q]
            dx, dy, dz = x - pt[0, b], y - pt[1, b], z - pt[2, b]
            if dx * dx + dy * dy + dz * dz <= d2:
                return True
    return False


@kernel
def _voxels(keys, cells):
    """(order, vstart, vkeys): the point indices grouped by voxel, where each voxel's run starts
    (and the end), and each voxel's key. In a dense grid of ``cells`` keys voxels are numbered
    by first appearance and grouped by a counting sort (numba's sorts are several times slower
    than numpy's); otherwise by an argsort, in key order."""
    n = keys.size
    if cells > _DENSE_CELLS_MAX:
        order = np.argsort(keys)
        starts = [0]
        for p in range(1, n):
            if keys[order[p]] != keys[order[p - 1]]:
                starts.append(p)
        starts.append(n)
        vstart = np.array(starts, dtype=np.int64)
        vkeys = np.empty(vstart.size - 1, dtype=np.int64)
        for v in range(vkeys.size):
            vkeys[v] = keys[order[vstart[v]]]
        return order, vstart, vkeys, np.zeros(0, dtype=np.int32)
    grid = np.full(cells, -1, dtype=np.int32)
    vid = np.empty(n, dtype=np.int64)
    m = 0
    for p in range(n):
        w = grid[keys[p]]
        if w < 0:
            w = m
            grid[keys[p]] = m
            m += 1
        vid[p] = w
    vstart = np.zeros(m + 1, dtype=np.int64)
    for p in range(n):
        vstart[vid[p] + 1] += 1
    for v in range(m):
        vstart[v + 1] += vstart[v]
    fill = vstart[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    vkeys = np.empty(m, dtype=np.int64)
    for p in range(n):
        v = vid[p]
        order[fill[v]] = p
        fill[v] += 1
        vkeys[v] = keys[p]
    return order, vstart, vkeys, grid


@kernel
def _set_labels(pt, lo, hi, side, d2, near, far, out) -> None:
    """Component labels of the points ``lo:hi`` of (3, N) ``pt``, written into ``out[lo:hi]``."""
    n = hi - lo
    p3 = pt[:, lo:hi]
    vox = np.empty((3, n), dtype=np.int64)
    for a in range(3):
        for p in range(n):
            vox[a, p] = np.int64(math.floor(p3[a, p] / side))
    vmin = np.empty(3, dtype=np.int64)
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        vmin[a] = vox[a].min()
        dims[a] = vox[a].max() - vmin[a] + 1
    s0, s1 = dims[1] * dims[2], dims[2]
    keys = (vox[0] - vmin[0]) * s0 + (vox[1] - vmin[1]) * s1 + (vox[2] - vmin[2])
    order, vstart, vkeys, grid = _voxels(keys, dims[0] * s0)
    dense = grid.size > 0
    m = vkeys.size
    parent = np.arange(m)
    left = m  # components left: one means the set is done
    for offsets in (near, far):
        for v in range(m):
            if left == 1:
                break
            p0 = order[vstart[v]]
            i, j, k = vox[0, p0], vox[1, p0], vox[2, p0]
            for o in range(offsets.shape[0]):
                ii, jj, kk = i + offsets[o, 0], j + offsets[o, 1], k + offsets[o, 2]
                if not (
                    vmin[0] <= ii < vmin[0] + dims[0]
                    and vmin[1] <= jj < vmin[1] + dims[1]
                    and vmin[2] <= kk < vmin[2] + dims[2]
                ):
                    continue
                key = (ii - vmin[0]) * s0 + (jj - vmin[1]) * s1 + (kk - vmin[2])
                if dense:
                    w = grid[key]
                else:
                    w = np.searchsorted(vkeys, key)
                    if w >= m or vkeys[w] != key:
                        w = -1
                if w < 0:
                    continue
                rv, rw = _find(parent, v), _find(parent, w)
                if rv == rw:
                    continue
                if _linked(p3, order, vstart[v], vstart[v + 1], vstart[w], vstart[w + 1], d2):
                    if vkeys[rv] < vkeys[rw]:  # the root stays the lowest voxel by key
                        parent[rw] = rv
                    else:
                        parent[rv] = rw
                    left -= 1
    roots = [v for v in range(m) if _find(parent, v) == v]
    root_keys = np.array([vkeys[r] for r in roots], dtype=np.int64)
    rank = np.empty(m, dtype=np.int64)
    by_key = np.argsort(root_keys)  # few components
    for c in range(by_key.size):
        rank[roots[by_key[c]]] = c
    for v in range(m):
        label = rank[_find(parent, v)]
        for p in range(vstart[v], vstart[v + 1]):
            out[lo + order[p]] = label


@kernel
def _components(pt, starts, sizes, side, d2, near, far):
    out = np.zeros(pt.shape[1], dtype=np.int64)
    for g in range(starts.size):
        if sizes[g] > 1:
            _set_labels(pt, starts[g], starts[g] + sizes[g], side, d2, near, far, out)
    return out


def set_components(pt: np.ndarray, sizes: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each of the (3, N) float64 points, which are consecutive sets of
    ``sizes`` points; labels restart at 0 in each set (see the module's numbering)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    pt = np.ascontiguousarray(pt, dtype=np.float64)
    side = voxel_side(distance_m)
    return _components(pt, starts, sizes, side, distance_m * distance_m, _NEAR, _FAR)


def linked_components(point_sets: list[np.ndarray], distance_m: float) -> list[np.ndarray]:
    """Per (N_k, 3) point set, the (N_k,) component label of each point, labels 0..C_k-1, for
    links of length <= ``distance_m`` (see ``set_components``)."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sizes = np.array([p.shape[0] for p in sets], dtype=np.int64)
    pt = np.concatenate(sets).T if sets else np.zeros((3, 0))
    flat = set_components(pt, sizes, distance_m)
    starts = np.cumsum(sizes) - sizes
    return [flat[s : s + n] for s, n in zip(starts.tolist(), sizes.tolist(), strict=True)]


def warm_up() -> None:
    """Compile (or load from the cache) the kernels, on a few points, so that the first frame
    a service takes does not wait for the compiler."""
    pts = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [5.0, 0.0, 1.0]])
    set_components(pts.T, np.array([3]), 0.12)
