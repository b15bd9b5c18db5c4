"""3D Euclidean clustering of candidate points and selection of the nearest cluster (SPEC).

Two points are linked when they are at most ``cluster_distance_m`` apart; clusters are the
connected components of that graph (exact, computed on voxels for all the sets of a frame at once:
see ``linking``), clusters under ``min_cluster_points`` are dropped, and the cluster with the
smallest median distance to the camera is selected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linking import linked_components, select_clusters, set_components

__all__ = [
    "Clusters",
    "connected_clusters",
    "euclidean_clusters",
    "euclidean_clusters_many",
]


def connected_clusters(points: np.ndarray, distance_m: float) -> np.ndarray:
    """(N,) component label of each point, labels 0..C-1, for links of length <= ``distance_m``
    (numbered by each component's lowest voxel key)."""
    return linked_components([points], distance_m)[0]


@dataclass(frozen=True)
class Clusters:
    """Kept clusters of a point set and the selected one."""

    labels: np.ndarray  # (N,) kept-cluster id of each point, -1 for points of dropped clusters
    sizes: np.ndarray  # (K,) points per kept cluster
    median_distance_m: np.ndarray  # (K,) median distance of each kept cluster to the camera
    selected: int  # id of the selected cluster, -1 when none was kept

    @property
    def selected_indices(self) -> np.ndarray:
        """Indices (into the clustered points) of the selected cluster, ascending."""
        if self.selected < 0:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.labels == self.selected)

    @property
    def selected_size(self) -> int:
        """N_clu: points in the selected cluster, 0 when none."""
        return int(self.sizes[self.selected]) if self.selected >= 0 else 0

    @property
    def selects_all(self) -> bool:
        """Whether the selected cluster holds every point (so its points need no gathering)."""
        return self.selected >= 0 and self.selected_size == self.labels.size


def euclidean_clusters_many(
    point_sets: list[np.ndarray], distance_m: float, min_points: int
) -> list[Clusters]:
    """``euclidean_clusters`` of every camera-frame point set of a frame, linked together
    (``linking.set_components``), with the distances to the camera computed once."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sizes = np.array([p.shape[0] for p in sets], dtype=np.int64)
    pt = np.ascontiguousarray(np.concatenate(sets).T) if sets else np.zeros((3, 0))
    x, y, z = pt
    dist = np.sqrt(x * x + y * y + z * z)
    labels = set_components(pt, sizes, distance_m)
    kept, k_sizes, k_medians, k_start, selected = select_clusters(labels, dist, sizes, min_points)
    out, at = [], 0
    for n, k0, k1, sel in zip(
        sizes.tolist(), k_start[:-1].tolist(), k_start[1:].tolist(), selected.tolist(), strict=True
    ):
        out.append(Clusters(kept[at : at + n], k_sizes[k0:k1], k_medians[k0:k1], sel))
        at += n
    return out


def euclidean_clusters(points_cam: np.ndarray, distance_m: float, min_points: int) -> Clusters:
    """Cluster camera-frame points; select the kept cluster nearest the camera by median.

    Ties on the median go to the larger cluster, then to the lower id (deterministic).
    """
    return euclidean_clusters_many([points_cam], distance_m, min_points)[0]
