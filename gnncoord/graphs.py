"""Graph shapes shared by the generator and the families: random trees and graphs, k-NN roadmaps, Voronoi
neighbour graphs, obstacle grids.

Each function returns edge arrays (and node coordinates where the shape has them) drawn from the
caller's ``numpy.random.Generator``, with no costs, risky edges or team: the seed's generator
(:mod:`gnncoord.generator`) and the hard-regime families (:mod:`gnncoord.families`) decorate them.
Moving a function here changes no draw: a seed gives the graphs it gave before.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .disjoint_sets import DisjointSets

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

# scipy is imported inside the functions that use it: ``gnncoord generate``/``solve`` start fast.

DENSITIES = ("sparse", "moderate", "dense")
_AVG_DEGREE = {"moderate": (4.0, 0.5), "dense": (7.0, 0.7)}
_SMALL_COMPONENT = 64  # roadmap joins: components up to this size query the k-d tree directly
_MANY_COMPONENTS = 1000  # roadmap joins: more components than this go to Kruskal over Delaunay edges
_ENUMERATE_PAIRS_UP_TO = 1_000_000  # random graphs: below this many node pairs, draw like generator.generate


def random_tree(n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """A uniformly relabelled random recursive tree that attaches to the previous node 70% of the
    time, so sparse graphs look like the seed's paths with a few branches."""
    order = rng.permutation(n)
    edges = []
    for i in range(1, n):
        parent = i - 1 if rng.random() < 0.7 else int(rng.integers(0, i))
        edges.append((int(order[parent]), int(order[i])))
    return edges


def target_num_edges(num_nodes: int, density: str) -> int:
    """Number of edges a graph of this size and density gets."""
    n = num_nodes
    if density == "sparse":
        return n - 1
    cap_degree, clique_fraction = _AVG_DEGREE[density]
    avg = min(cap_degree, clique_fraction * (n - 1))
    return int(np.clip(round(avg * n / 2), n - 1, n * (n - 1) // 2))


def random_graph(num_nodes: int, rng: np.random.Generator, density: str = "moderate") -> np.ndarray:
    """``(m, 2)`` edges ``u < v``: :func:`random_tree` plus uniformly random extra edges.

    Up to :data:`_ENUMERATE_PAIRS_UP_TO` node pairs the extra edges are drawn exactly as
    ``generator.generate`` draws them (same graph for the same generator state); above, the same
    distribution (a uniform subset of the non-tree pairs) is drawn by rejection, without listing pairs.
    """
    n = num_nodes
    tree = np.array(random_tree(n, rng), dtype=np.int64).reshape(-1, 2)
    tree = np.sort(tree, axis=1)
    extra = target_num_edges(n, density) - len(tree)
    if extra <= 0:
        return tree
    tree_keys = tree[:, 0] * n + tree[:, 1]
    if n * (n - 1) // 2 <= _ENUMERATE_PAIRS_UP_TO:
        iu, iv = np.triu_indices(n, 1)
        keys = iu.astype(np.int64) * n + iv
        missing = keys[~np.isin(keys, tree_keys)]
        chosen = missing[np.sort(rng.choice(len(missing), size=extra, replace=False))]
    else:
        chosen = np.empty(0, dtype=np.int64)
        while len(chosen) < extra:
            batch = 2 * (extra - len(chosen)) + 16
            u = rng.integers(0, n, size=batch)
            v = rng.integers(0, n, size=batch)
            keys = np.minimum(u, v) * n + np.maximum(u, v)
            keys = keys[(u != v) & ~np.isin(keys, tree_keys)]
            keys = np.concatenate([chosen, keys])
            _, first = np.unique(keys, return_index=True)
            chosen = keys[np.sort(first)][:extra]  # first occurrences, in draw order
        chosen = np.sort(chosen)
    return np.concatenate([tree, np.stack([chosen // n, chosen % n], axis=1)])


def roadmap_graph(num_nodes: int, rng: np.random.Generator, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 2), edges (m, 2) with u < v, sorted)`` of a connected ``k``-NN roadmap.

    The points are the generator's first draw, ``rng.random((num_nodes, 2))``. Each point is joined
    to its ``k`` nearest other points; if that leaves several components, they are joined by the
    minimum spanning tree of their closest pairs of points (each added edge is the shortest segment
    between two components): Boruvka rounds with k-d tree queries when there are few components and
    all but the largest are small (the usual case for ``k >= 3``), else Kruskal over the Delaunay
    edges (which hold every such closest pair); both give the same edges.
    """
    # imported on use: scipy loads only for the graphs that need it
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = num_nodes
    points = rng.random((n, 2))
    tree = cKDTree(points)
    _, nbr = tree.query(points, k=k + 1)
    src = np.repeat(np.arange(n), k + 1)
    dst = nbr.ravel()
    keep = (src != dst) & (dst < n)
    edges = unique_edges(src[keep], dst[keep], n)
    count, labels = connected_components(adjacency(n, edges), directed=False)
    if count > _MANY_COMPONENTS or (count > 1 and np.sort(np.bincount(labels))[-2] > _SMALL_COMPONENT):
        edges = _add_edges(edges, _kruskal_joins(points, labels, count), n)
        count, labels = connected_components(adjacency(n, edges), directed=False)
    while count > 1:  # Boruvka: every component but the largest takes its shortest way out
        sizes = np.bincount(labels, minlength=count)
        order = np.argsort(labels, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        largest = int(np.argmax(sizes))
        joins = np.array([_closest_outside(points, tree, labels, c, order[bounds[c]:bounds[c + 1]])
                          for c in range(count) if c != largest], dtype=np.int64)
        edges = _add_edges(edges, joins, n)
        count, labels = connected_components(adjacency(n, edges), directed=False)
    return points, edges


def voronoi_graph(num_nodes: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 2), edges (m, 2) with u < v, sorted)``: ``num_nodes`` uniform points in the unit square, two
    joined when their Voronoi cells share a ridge, as the public TCGRE graph generator builds its Voronoi graphs.

    The cells of two sites share a ridge exactly when the sites are Delaunay neighbours, so the edges are
    the sides of the Delaunay triangles: a connected planar graph (at most ``3 n - 6`` edges, about ``3 n``
    on uniform points). Points Qhull cannot place (coincident or, for tiny ``n``, collinear ones, which
    have probability 0 under a continuous draw) join their nearest other point.
    """
    # imported on use: scipy loads only for the graphs that need it
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import Delaunay, QhullError, cKDTree

    n = num_nodes
    points = rng.random((n, 2))
    try:
        triangles = Delaunay(points).simplices
        src = triangles[:, [0, 1, 2]].ravel()
        dst = triangles[:, [1, 2, 0]].ravel()
    except QhullError:  # all points on one line: the Voronoi cells are strips, each touching its neighbours
        order = np.lexsort((points[:, 1], points[:, 0]))
        src, dst = order[:-1], order[1:]
    edges = unique_edges(src, dst, n)
    count, labels = connected_components(adjacency(n, edges), directed=False)
    if count > 1:
        main = np.flatnonzero(labels == np.argmax(np.bincount(labels)))
        stray = np.flatnonzero(labels != labels[main[0]])
        _, nearest = cKDTree(points[main]).query(points[stray])
        edges = _add_edges(edges, np.stack([stray, main[nearest]], axis=1), n)
    return points, edges


def _add_edges(edges: np.ndarray, extra: np.ndarray, n: int) -> np.ndarray:
    return unique_edges(np.concatenate([edges[:, 0], extra[:, 0]]), np.concatenate([edges[:, 1], extra[:, 1]]), n)


def _kruskal_joins(points: np.ndarray, labels: np.ndarray, count: int) -> np.ndarray:
    """``(j, 2)`` shortest inter-component Delaunay edges that connect the components (Kruskal)."""
    # imported on use: scipy loads only for the graphs that need it
    from scipy.spatial import Delaunay, QhullError

    n = len(points)
    try:
        simplices = Delaunay(points).simplices
    except QhullError:
        return np.empty((0, 2), dtype=np.int64)
    cand = unique_edges(simplices[:, [0, 1, 2]].ravel(), simplices[:, [1, 2, 0]].ravel(), n)
    cand = cand[labels[cand[:, 0]] != labels[cand[:, 1]]]
    length = np.linalg.norm(points[cand[:, 0]] - points[cand[:, 1]], axis=1)
    cand = cand[np.argsort(length, kind="stable")]
    sets = DisjointSets(count)
    joins = []
    for i, (a, b) in enumerate(zip(labels[cand[:, 0]].tolist(), labels[cand[:, 1]].tolist())):
        if sets.union(a, b):
            joins.append(i)
            if len(joins) == count - 1:
                break
    return cand[joins].reshape(-1, 2)


def grid_graph(num_nodes: int, rng: np.random.Generator, obstacle_ratio: float = 0.2
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(cells (n, 2) as (row, col), edges (m, 2) with u < v)`` of a connected obstacle-grid piece.

    Starting from a square ``s x s`` grid with ``s = ceil(sqrt(n / (1 - obstacle_ratio)))``, block
    ``round(obstacle_ratio * rows * cols)`` random cells; if the largest open component has fewer
    than ``n`` cells, widen (or heighten, alternately) the grid by about 2% and draw again. Keep the
    first ``n`` cells of a BFS from a random cell of the largest component, with every grid edge
    between kept cells; nodes are the kept cells in row-major order.
    """
    # imported on use: scipy loads only for the graphs that need it
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    n = num_nodes
    rows = cols = max(2, math.ceil(math.sqrt(n / (1.0 - obstacle_ratio))))
    while True:
        total = rows * cols
        open_ = np.ones(total, dtype=bool)
        open_[rng.choice(total, size=int(round(obstacle_ratio * total)), replace=False)] = False
        cell = np.arange(total).reshape(rows, cols)
        pairs = np.concatenate([np.stack([cell[:, :-1].ravel(), cell[:, 1:].ravel()], axis=1),
                                np.stack([cell[:-1, :].ravel(), cell[1:, :].ravel()], axis=1)])
        pairs = pairs[open_[pairs[:, 0]] & open_[pairs[:, 1]]]
        adj = adjacency(total, pairs)
        _, labels = connected_components(adj, directed=False)
        sizes = np.bincount(labels[open_])
        giant = int(np.argmax(sizes))
        if sizes[giant] >= n:
            break
        if cols <= rows:
            cols += max(1, cols // 50)
        else:
            rows += max(1, rows // 50)
    members = np.flatnonzero(open_ & (labels == giant))
    root = int(members[rng.integers(len(members))])
    kept = np.sort(breadth_first_order(adj, root, directed=False, return_predecessors=False)[:n])
    new_id = np.full(total, -1, dtype=np.int64)
    new_id[kept] = np.arange(n)
    pairs = pairs[(new_id[pairs[:, 0]] >= 0) & (new_id[pairs[:, 1]] >= 0)]
    edges = unique_edges(new_id[pairs[:, 0]], new_id[pairs[:, 1]], n)
    return np.stack([kept // cols, kept % cols], axis=1), edges


def unique_edges(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Sorted unique ``(u, v)`` rows with ``u < v`` (self-pairs dropped)."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    keys = sorted_unique(np.minimum(a, b)[a != b] * n + np.maximum(a, b)[a != b])
    return np.stack([keys // n, keys % n], axis=1)


def sorted_unique(keys: np.ndarray) -> np.ndarray:
    keys = np.sort(keys)
    return keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if len(keys) else keys


def adjacency(n: int, edges: np.ndarray):
    """Symmetric sparse adjacency (CSR) of ``edges``."""
    # imported on use: scipy loads only for the graphs that need it
    from scipy.sparse import coo_matrix

    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n)).tocsr()


def _closest_outside(points: np.ndarray, tree: cKDTree, labels: np.ndarray, component: int,
                     members: np.ndarray) -> tuple[int, int]:
    """The closest pair ``(p, q)`` with ``p`` in ``members`` (one component) and ``q`` outside it."""
    # imported on use: scipy loads only for the graphs that need it
    from scipy.spatial import cKDTree

    size = len(members)
    if size <= _SMALL_COMPONENT:
        # Among its |C| + 1 nearest points, each member has at least one outside its component.
        dist, nbr = tree.query(points[members], k=size + 1)
        dist = np.where(labels[nbr] == component, np.inf, dist)
        flat = int(np.argmin(dist))
        i, j = divmod(flat, size + 1)
        return int(members[i]), int(nbr[i, j])
    outside = np.flatnonzero(labels != component)
    dist, idx = cKDTree(points[outside]).query(points[members], k=1)
    i = int(np.argmin(dist))
    return int(members[i]), int(outside[idx[i]])
