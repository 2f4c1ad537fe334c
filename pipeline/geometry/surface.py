"""Distances over a triangle mesh's surface (not straight through the hand).

The surface is approximated by the dual graph of the mesh: one node per
triangle at its centroid, an edge between triangles that share an edge,
weighted by the distance between their centroids.  Shortest paths on it
follow the skin, so the two sides of a finger are far apart even though they
are 15 mm apart through the finger.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from colorglove.runtime.sampling import farthest_point_sampling


def face_adjacency_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Dual graph of a mesh.

    vertices: (V, 3) float, mm.  faces: (F, 3) int.
    Returns a symmetric (F, F) sparse matrix of centroid-to-centroid distances (mm)
    between triangles that share an edge.
    """
    faces = np.asarray(faces, dtype=np.int64)
    centroids = np.asarray(vertices, dtype=np.float64)[faces].mean(axis=1)
    n = len(faces)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges.sort(axis=1)
    owner = np.tile(np.arange(n), 3)
    key = edges[:, 0] * (faces.max() + 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = np.flatnonzero(key[1:] == key[:-1])  # consecutive entries share an edge
    a, b = owner[same], owner[same + 1]
    w = np.linalg.norm(centroids[a] - centroids[b], axis=1) + 1e-9
    g = sp.coo_matrix((np.r_[w, w], (np.r_[a, b], np.r_[b, a])), shape=(n, n))
    return g.tocsr()


def farthest_point_faces(graph: sp.csr_matrix, k: int, *, start: int = 0) -> np.ndarray:
    """Greedy farthest-point selection of k triangles under surface distance.

    Starts from ``start`` (replaced by the triangle farthest from it, so the
    result does not hinge on an arbitrary first pick), then repeatedly adds
    the triangle whose surface distance to the chosen set is largest.
    Returns (k,) int64 triangle indices.
    """
    d = dijkstra(graph, indices=start)
    first = int(np.argmax(np.where(np.isfinite(d), d, -1)))
    chosen, _ = farthest_point_sampling(lambda i: dijkstra(graph, indices=i), graph.shape[0], k, first=first)
    return chosen


def nearest_seed_labels(graph: sp.csr_matrix, seeds: np.ndarray) -> np.ndarray:
    """Assign every triangle to its nearest seed by surface distance: (F,) int64 in [0, len(seeds))."""
    _, _, sources = dijkstra(graph, indices=np.asarray(seeds), min_only=True, return_predecessors=True)
    lookup = {int(s): i for i, s in enumerate(seeds)}
    return np.array([lookup.get(int(s), 0) for s in sources], dtype=np.int64)


def region_distances(graph: sp.csr_matrix, labels: np.ndarray, n_regions: int) -> np.ndarray:
    """(R, R) smallest surface distance between any two triangles of regions i and j (0 when they touch)."""
    out = np.zeros((n_regions, n_regions))
    for r in range(n_regions):
        members = np.flatnonzero(labels == r)
        d = dijkstra(graph, indices=members, min_only=True)
        for s in range(n_regions):
            if s != r:
                out[r, s] = d[labels == s].min()
    # touching regions: the centroid distance across the shared edge is not zero, so use adjacency
    rows, cols = graph.nonzero()
    touching = labels[rows] != labels[cols]
    out[labels[rows[touching]], labels[cols[touching]]] = 0.0
    return np.minimum(out, out.T)
