r"""Vertex subset (per-segment farthest-point sampling) and its graph for the GCN mesh regressor.

The network predicts ``uvd`` for ``n`` of the ``N = 6890`` vertices (the official code's sparse
variant uses 934). :func:`vertex_subset` picks them per segment :math:`s_k` by farthest-point
sampling on the template; :func:`subset_adjacency` builds a coarse graph between them from the
mesh (geodesic Voronoi regions), and :func:`gcn_adjacency` the full-mesh graph. Both return the
Kipf & Welling normalisation

.. math::
    \tilde A = D^{-1/2} (A + I) D^{-1/2}, \qquad D_{ii} = \sum_j (A + I)_{ij}.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

__all__ = ["vertex_subset", "mesh_edges", "normalized_adjacency", "gcn_adjacency", "subset_adjacency",
           "num_components"]


def _fps(points: np.ndarray, k: int) -> np.ndarray:
    """Deterministic farthest-point sampling of ``k`` rows of ``points [m, 3]`` (start: nearest the centroid)."""
    m = points.shape[0]
    if k >= m:
        return np.arange(m)
    chosen = np.empty(k, np.int64)
    chosen[0] = int(np.argmin(((points - points.mean(0)) ** 2).sum(1)))
    d = ((points - points[chosen[0]]) ** 2).sum(1)  # [m] squared distance to the chosen set
    for i in range(1, k):
        chosen[i] = int(np.argmax(d))
        d = np.minimum(d, ((points - points[chosen[i]]) ** 2).sum(1))
    return chosen


def vertex_subset(model, per_segment: int = 40) -> torch.Tensor:
    """Farthest-point-sample ``per_segment`` template vertices inside each of the 24 segments.

    A segment with fewer vertices contributes all of them. Deterministic (no randomness).

    Args:
        model: a :class:`~pliks_ref.body_model.BodyModel` (uses ``v_template [N, 3]``, ``segments [N]``).
        per_segment: vertices per segment, a positive int.

    Returns:
        ``LongTensor [n]``, sorted vertex ids (``n = 930`` for 40 on the open model).
    """
    if not isinstance(per_segment, int) or per_segment < 1:
        raise ValueError(f"per_segment must be a positive int, got {per_segment}")
    verts = model.v_template.detach().cpu().double().numpy()
    seg = model.segments.cpu().numpy()
    ids = []
    for k in range(int(seg.max()) + 1):
        idx = np.flatnonzero(seg == k)
        if idx.size:
            ids.append(idx[_fps(verts[idx], per_segment)])
    return torch.as_tensor(np.sort(np.concatenate(ids)), dtype=torch.long)


def mesh_edges(faces: torch.Tensor | np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Args:
        faces: ``[F, 3]`` vertex indices.

    Returns:
        ``[E, 2]`` int64 array with ``e[:, 0] < e[:, 1]``.
    """
    f = np.asarray(faces.cpu().numpy() if isinstance(faces, torch.Tensor) else faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape [F, 3], got {list(f.shape)}")
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # [3F, 2]
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def normalized_adjacency(edges: np.ndarray, n: int) -> torch.Tensor:
    r"""Kipf-normalised adjacency :math:`D^{-1/2}(A + I)D^{-1/2}` of an undirected graph.

    Args:
        edges: ``[E, 2]`` undirected edges (each listed once, any order, no self loops needed).
        n: number of nodes.

    Returns:
        sparse COO float32 tensor ``[n, n]`` (coalesced, symmetric).
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= n):
        raise ValueError(f"edges must index nodes in [0, {n}), got range [{edges.min()}, {edges.max()}]")
    r = np.concatenate([edges[:, 0], edges[:, 1], np.arange(n)])
    c = np.concatenate([edges[:, 1], edges[:, 0], np.arange(n)])
    A = coo_matrix((np.ones_like(r, dtype=np.float64), (r, c)), shape=(n, n)).tocsr()
    A.data[:] = 1.0  # duplicates -> 1
    deg = np.asarray(A.sum(1)).ravel()
    dinv = 1.0 / np.sqrt(deg)
    A = A.multiply(dinv[:, None]).multiply(dinv[None, :]).tocoo()
    idx = torch.as_tensor(np.stack([A.row, A.col]), dtype=torch.long)  # [2, nnz]
    return torch.sparse_coo_tensor(idx, torch.as_tensor(A.data, dtype=torch.float32), (n, n),
                                   check_invariants=True).coalesce()


def gcn_adjacency(faces: torch.Tensor | np.ndarray, num_verts: int | None = None) -> torch.Tensor:
    """Kipf-normalised adjacency of the full mesh (edges from the faces).

    Args:
        faces: ``[F, 3]`` vertex indices.
        num_verts: ``N`` (default ``faces.max() + 1``).

    Returns:
        sparse COO ``[N, N]``.
    """
    e = mesh_edges(faces)
    n = int(e.max()) + 1 if num_verts is None else int(num_verts)
    return normalized_adjacency(e, n)


def subset_adjacency(model, vertex_ids: torch.Tensor) -> torch.Tensor:
    r"""Graph between subset vertices from their geodesic Voronoi regions on the mesh.

    Every mesh vertex is assigned to its nearest subset vertex along the edge graph
    (multi-source Dijkstra on edge lengths of the template); subset vertices ``a, b`` are
    connected when some mesh edge joins region ``a`` and region ``b``. Then self loops and
    :math:`D^{-1/2}(A + I)D^{-1/2}`.

    Args:
        model: a :class:`~pliks_ref.body_model.BodyModel` (``faces``, ``v_template``).
        vertex_ids: ``LongTensor [n]`` distinct vertex ids (e.g. :func:`vertex_subset`).

    Returns:
        sparse COO float32 ``[n, n]``, rows/cols in the order of ``vertex_ids``.
    """
    vid = torch.as_tensor(vertex_ids).cpu().numpy()
    N = model.num_verts
    if vid.ndim != 1 or vid.size < 2 or vid.min() < 0 or vid.max() >= N or np.unique(vid).size != vid.size:
        raise ValueError(f"vertex_ids must be a 1-D tensor of >= 2 distinct ids in [0, {N}), got shape "
                         f"{list(vid.shape)}")
    e = mesh_edges(model.faces)
    v = model.v_template.detach().cpu().double().numpy()
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) + 1e-9
    G = coo_matrix((length, (e[:, 0], e[:, 1])), shape=(N, N)).tocsr()
    _, _, src = dijkstra(G, directed=False, indices=vid, min_only=True, return_predecessors=True)
    if (src < 0).any():
        raise ValueError("the mesh has vertices unreachable from vertex_ids (disconnected component)")
    pos = np.full(N, -1, np.int64)
    pos[vid] = np.arange(vid.size)
    region = pos[src]  # [N] subset index of each vertex's region
    ra, rb = region[e[:, 0]], region[e[:, 1]]
    cross = ra != rb
    sub_e = np.unique(np.sort(np.stack([ra[cross], rb[cross]], 1), axis=1), axis=0)  # [E', 2]
    return normalized_adjacency(sub_e, vid.size)


def num_components(adjacency: torch.Tensor) -> int:
    """Number of connected components of a (sparse or dense) ``[n, n]`` adjacency."""
    A = adjacency.coalesce() if adjacency.is_sparse else adjacency.to_sparse().coalesce()
    i = A.indices().numpy()
    n = A.shape[0]
    M = coo_matrix((np.ones(i.shape[1]), (i[0], i[1])), shape=(n, n))
    return int(connected_components(M, directed=False)[0])
