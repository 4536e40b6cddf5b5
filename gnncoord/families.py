"""Seeded hard-regime instance families (SPEC section 7): random graphs, k-NN roadmaps, obstacle grids.

Each family builds a connected graph with exactly ``num_nodes`` nodes and then applies one shared
*hard-regime decoration* (paid support, per-agent goals, costly risky edges with neighbourhood
support). Call :func:`generate_family` or the family functions directly.

=========  ====================================================  =======================================
family     graph                                                 nominal base cost ``b_e``
=========  ====================================================  =======================================
random     :func:`gnncoord.generator.generate`'s graphs: a        1.0, times ``U(1 - j, 1 + j)`` with
           path-biased random tree plus uniformly random extra    ``j = cost_jitter`` (default 0)
           edges up to the ``density`` class's target average
           degree (``density`` default ``"moderate"``)
roadmap    ``num_nodes`` uniform points in the unit square, each  Euclidean length, scaled so the mean
           joined to its ``k`` nearest neighbours (default 4,     edge cost is 1 (then rounded to 4
           at most n - 1; union of both directions); leftover     decimals, never below 1e-4)
           components are joined by the shortest segments
           between them (the minimum spanning tree of their
           closest point pairs)
grid       4-neighbour grid, ``obstacle_ratio`` (default 0.2,     1.0, times ``U(1 - j, 1 + j)`` with
           at most 0.35) of its cells blocked; the largest open   ``j = cost_jitter`` (default 0)
           component, cut to ``num_nodes`` cells by a BFS from a
           random open cell (so it stays connected); nodes are
           the kept cells in row-major order
=========  ====================================================  =======================================

Shared decoration (keyword options of every family, defaults in brackets):

=================  ==========================================================================================
option             meaning
=================  ==========================================================================================
risky_fraction     share of edges made risky [0.3] (at least one edge when > 0): nominal cost
                   ``c_e = b_e * U(2, 3)``, reduced cost ``c~_e = b_e * U(0.3, 0.6)`` (so
                   ``c~_e <= c_e``); both rounded to 4 decimals
support_size       ``Z_e`` = both endpoints plus up to this many distinct random nodes among the neighbours
                   of ``u`` and ``v`` [2] (as the public TCGRE graph generator draws them; 0 = endpoints)
hub_fraction       share of agents, ``floor(hub_fraction * N + 1/2)``, whose goal is one of a few shared
                   goal hubs [0.5]; the other agents get a uniformly random goal node
num_hubs           number of distinct hub nodes [``max(1, floor(sqrt(N) / 2 + 1/2))``: 1 hub for N <= 8,
                   2 for N = 16, 4 for N = 64], each hub agent picks one uniformly
support_cost       ``c'`` [0.0]
=================  ==========================================================================================

Starts are uniform over the nodes other than the agent's own goal (``num_nodes >= 4`` always leaves
a choice, so no agent starts on its goal). Names are ``<family>-n<num_nodes>-a<num_agents>``; no
``meta`` is set (callers add it). Every random choice comes from one ``numpy.random.Generator``
(``seed`` is an int or a Generator), so a seed gives the same instance; everything is vectorised
and O(m log m): no n x n array or list of all node pairs is built (n = 100,000 takes seconds), except
that the random family lists the node pairs while there are at most 1,000,000 of them (n <= 1414),
so that it draws exactly the graph ``generator.generate`` draws from the same generator state.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .arrays import ragged_range
from .disjoint_sets import DisjointSets
from .generator import DENSITIES, _random_tree, target_num_edges
from .instance import Instance

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

# scipy is imported inside the functions that use it: ``gnncoord generate``/``solve`` start fast.

FAMILIES = ("random", "roadmap", "grid")
MIN_NODES = 4
MAX_OBSTACLE_RATIO = 0.35  # site percolation on the square grid fails near 0.41 blocked
_SMALL_COMPONENT = 64  # roadmap joins: components up to this size query the k-d tree directly
_MANY_COMPONENTS = 1000  # roadmap joins: more components than this go to Kruskal over Delaunay edges
_MIN_COST = 1e-4  # smallest cost after rounding to 4 decimals: nominal costs must stay > 0
_RISKY_MULTIPLIER = (2.0, 3.0)
_REDUCED_FACTOR = (0.3, 0.6)
_ENUMERATE_PAIRS_UP_TO = 1_000_000  # random family: below this many node pairs, draw like generator.generate


# ---------------------------------------------------------------------- public entry points
def generate_family(family: str, num_nodes: int, num_agents: int, seed: int | np.random.Generator,
                    **options) -> Instance:
    """One instance of ``family`` (one of :data:`FAMILIES`); ``options`` are that family's keywords."""
    if family not in _FAMILY_FUNCS:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    func, allowed = _FAMILY_FUNCS[family]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"family {family!r} has no option {', '.join(map(repr, unknown))}; "
                         f"its options are {', '.join(allowed)}")
    return func(num_nodes, num_agents, seed, **options)


def random_family(num_nodes: int, num_agents: int, seed: int | np.random.Generator = 0, *,
                  density: str = "moderate", cost_jitter: float = 0.0, risky_fraction: float = 0.3,
                  support_size: int = 2, hub_fraction: float = 0.5, num_hubs: int | None = None,
                  support_cost: float = 0.0) -> Instance:
    """The random generator's graph model (``density`` class) with the hard-regime decoration."""
    _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost)
    if density not in DENSITIES:
        raise ValueError(f"density must be one of {', '.join(DENSITIES)}, got {density!r}")
    _check_jitter(cost_jitter)
    rng = _rng(seed)
    edges = random_graph(num_nodes, rng, density)
    base = _jittered_unit_costs(len(edges), cost_jitter, rng)
    return _decorate("random", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost)


def roadmap_family(num_nodes: int, num_agents: int, seed: int | np.random.Generator = 0, *,
                   k: int = 4, risky_fraction: float = 0.3, support_size: int = 2, hub_fraction: float = 0.5,
                   num_hubs: int | None = None, support_cost: float = 0.0) -> Instance:
    """A connected ``k``-nearest-neighbour roadmap (``k`` capped at ``n - 1``) of uniform points, Euclidean costs."""
    _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost)
    if not _is_int(k) or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    rng = _rng(seed)
    points, edges = roadmap_graph(num_nodes, rng, min(int(k), num_nodes - 1))
    base = roadmap_base_costs(points, edges)
    return _decorate("roadmap", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost)


def grid_family(num_nodes: int, num_agents: int, seed: int | np.random.Generator = 0, *,
                obstacle_ratio: float = 0.2, cost_jitter: float = 0.0, risky_fraction: float = 0.3,
                support_size: int = 2, hub_fraction: float = 0.5, num_hubs: int | None = None,
                support_cost: float = 0.0) -> Instance:
    """A connected piece of a 4-neighbour grid with obstacles, exactly ``num_nodes`` open cells."""
    _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost)
    if not _is_num(obstacle_ratio) or not 0.0 <= obstacle_ratio <= MAX_OBSTACLE_RATIO:
        raise ValueError(f"obstacle_ratio must be in [0, {MAX_OBSTACLE_RATIO}], got {obstacle_ratio!r}")
    _check_jitter(cost_jitter)
    rng = _rng(seed)
    _, edges = grid_graph(num_nodes, rng, obstacle_ratio)
    base = _jittered_unit_costs(len(edges), cost_jitter, rng)
    return _decorate("grid", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost)


_COMMON = ("risky_fraction", "support_size", "hub_fraction", "num_hubs", "support_cost")
_FAMILY_FUNCS = {
    "random": (random_family, ("density", "cost_jitter", *_COMMON)),
    "roadmap": (roadmap_family, ("k", *_COMMON)),
    "grid": (grid_family, ("obstacle_ratio", "cost_jitter", *_COMMON)),
}


# ---------------------------------------------------------------------- graphs
def random_graph(num_nodes: int, rng: np.random.Generator, density: str = "moderate") -> np.ndarray:
    """``(m, 2)`` edges ``u < v``: :func:`generator.generate`'s tree plus uniformly random extra edges.

    Up to :data:`_ENUMERATE_PAIRS_UP_TO` node pairs the extra edges are drawn exactly as
    ``generator.generate`` draws them (same graph for the same generator state); above, the same
    distribution (a uniform subset of the non-tree pairs) is drawn by rejection, without listing pairs.
    """
    n = num_nodes
    tree = np.array(_random_tree(n, rng), dtype=np.int64).reshape(-1, 2)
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
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = num_nodes
    points = rng.random((n, 2))
    tree = cKDTree(points)
    _, nbr = tree.query(points, k=k + 1)
    src = np.repeat(np.arange(n), k + 1)
    dst = nbr.ravel()
    keep = (src != dst) & (dst < n)
    edges = _unique_edges(src[keep], dst[keep], n)
    count, labels = connected_components(_adjacency(n, edges), directed=False)
    if count > _MANY_COMPONENTS or (count > 1 and np.sort(np.bincount(labels))[-2] > _SMALL_COMPONENT):
        edges = _add_edges(edges, _kruskal_joins(points, labels, count), n)
        count, labels = connected_components(_adjacency(n, edges), directed=False)
    while count > 1:  # Boruvka: every component but the largest takes its shortest way out
        sizes = np.bincount(labels, minlength=count)
        order = np.argsort(labels, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        largest = int(np.argmax(sizes))
        joins = np.array([_closest_outside(points, tree, labels, c, order[bounds[c]:bounds[c + 1]])
                          for c in range(count) if c != largest], dtype=np.int64)
        edges = _add_edges(edges, joins, n)
        count, labels = connected_components(_adjacency(n, edges), directed=False)
    return points, edges


def _add_edges(edges: np.ndarray, extra: np.ndarray, n: int) -> np.ndarray:
    return _unique_edges(np.concatenate([edges[:, 0], extra[:, 0]]), np.concatenate([edges[:, 1], extra[:, 1]]), n)


def _kruskal_joins(points: np.ndarray, labels: np.ndarray, count: int) -> np.ndarray:
    """``(j, 2)`` shortest inter-component Delaunay edges that connect the components (Kruskal)."""
    from scipy.spatial import Delaunay, QhullError

    n = len(points)
    try:
        simplices = Delaunay(points).simplices
    except QhullError:
        return np.empty((0, 2), dtype=np.int64)
    cand = _unique_edges(simplices[:, [0, 1, 2]].ravel(), simplices[:, [1, 2, 0]].ravel(), n)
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


def roadmap_base_costs(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Euclidean edge lengths scaled to mean 1, rounded to 4 decimals, at least 1e-4."""
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    mean = float(length.mean())
    scaled = length / mean if mean > 0 else np.ones_like(length)
    return np.maximum(np.round(scaled, 4), _MIN_COST)


def grid_graph(num_nodes: int, rng: np.random.Generator, obstacle_ratio: float = 0.2
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(cells (n, 2) as (row, col), edges (m, 2) with u < v)`` of a connected obstacle-grid piece.

    Starting from a square ``s x s`` grid with ``s = ceil(sqrt(n / (1 - obstacle_ratio)))``, block
    ``round(obstacle_ratio * rows * cols)`` random cells; if the largest open component has fewer
    than ``n`` cells, widen (or heighten, alternately) the grid by about 2% and draw again. Keep the
    first ``n`` cells of a BFS from a random cell of the largest component, with every grid edge
    between kept cells; nodes are the kept cells in row-major order.
    """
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
        adj = _adjacency(total, pairs)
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
    edges = _unique_edges(new_id[pairs[:, 0]], new_id[pairs[:, 1]], n)
    return np.stack([kept // cols, kept % cols], axis=1), edges


# ---------------------------------------------------------------------- the shared decoration
def _decorate(family: str, n: int, num_agents: int, edges: np.ndarray, base: np.ndarray,
              rng: np.random.Generator, risky_fraction: float, support_size: int, hub_fraction: float,
              num_hubs: int | None, support_cost: float) -> Instance:
    m = len(edges)
    num_risky = min(m, max(1, int(round(risky_fraction * m)))) if risky_fraction > 0 else 0
    risky = np.sort(rng.choice(m, size=num_risky, replace=False)) if num_risky else np.empty(0, dtype=np.int64)
    cost = base.astype(np.float64).copy()
    risky_base = base[risky]
    cost[risky] = np.maximum(np.round(risky_base * rng.uniform(*_RISKY_MULTIPLIER, size=num_risky), 4), _MIN_COST)
    reduced = np.minimum(np.round(risky_base * rng.uniform(*_REDUCED_FACTOR, size=num_risky), 4), cost[risky])
    support = _support_sets(n, edges, risky, support_size, rng)
    starts, goals = _starts_goals(n, num_agents, hub_fraction, num_hubs, rng)

    us, vs = edges[:, 0].tolist(), edges[:, 1].tolist()
    risky_u, risky_v = edges[risky, 0].tolist(), edges[risky, 1].tolist()
    return Instance.from_dict({
        "num_nodes": n,
        "edges": [{"u": u, "v": v, "cost": c} for u, v, c in zip(us, vs, cost.tolist())],
        "risky_edges": [{"u": u, "v": v, "reduced_cost": r, "support_nodes": z}
                        for u, v, r, z in zip(risky_u, risky_v, reduced.tolist(), support)],
        "support_cost": float(support_cost),
        "starts": starts,
        "goals": goals,
        "name": f"{family}-n{n}-a{num_agents}",
    })


def _support_sets(n: int, edges: np.ndarray, risky: np.ndarray, support_size: int,
                  rng: np.random.Generator) -> list[list[int]]:
    """Sorted ``Z_e`` per risky edge: ``{u, v}`` plus up to ``support_size`` random neighbours of u or v."""
    r = len(risky)
    ru, rv = edges[risky, 0], edges[risky, 1]
    owner = np.concatenate([np.arange(r), np.arange(r)])
    node = np.concatenate([ru, rv])
    if support_size > 0 and r:
        adj = _adjacency(n, edges).tocsr()
        indptr, indices = adj.indptr.astype(np.int64), adj.indices.astype(np.int64)
        deg = np.diff(indptr)
        cand_owner = np.concatenate([np.repeat(np.arange(r), deg[ru]), np.repeat(np.arange(r), deg[rv])])
        cand = indices[np.concatenate([ragged_range(indptr[ru], deg[ru]), ragged_range(indptr[rv], deg[rv])])]
        ok = (cand != ru[cand_owner]) & (cand != rv[cand_owner])
        keys = _sorted_unique(cand_owner[ok] * n + cand[ok])  # the pool of each edge, without repeats
        cand_owner, cand = keys // n, keys % n
        order = np.lexsort((rng.random(len(keys)), cand_owner))  # a random order inside each pool
        cand_owner, cand = cand_owner[order], cand[order]
        rank = np.arange(len(cand)) - np.searchsorted(cand_owner, cand_owner, side="left")
        pick = rank < support_size
        owner = np.concatenate([owner, cand_owner[pick]])
        node = np.concatenate([node, cand[pick]])
    order = np.lexsort((node, owner))
    flat = node[order].tolist()
    ends = np.cumsum(np.bincount(owner, minlength=r)).tolist()
    return [flat[a:b] for a, b in zip([0, *ends[:-1]], ends)]


def _starts_goals(n: int, num_agents: int, hub_fraction: float, num_hubs: int | None,
                  rng: np.random.Generator) -> tuple[list[int], list[int]]:
    hubs_count = default_num_hubs(num_agents) if num_hubs is None else num_hubs
    hubs = rng.choice(n, size=min(hubs_count, n), replace=False)
    goals = rng.integers(0, n, size=num_agents)
    hub_agents = rng.choice(num_agents, size=int(math.floor(hub_fraction * num_agents + 0.5)), replace=False)
    goals[hub_agents] = hubs[rng.integers(0, len(hubs), size=len(hub_agents))]
    starts = rng.integers(0, n - 1, size=num_agents)
    starts += starts >= goals  # uniform over the nodes other than the agent's goal
    return starts.tolist(), goals.tolist()


def default_num_hubs(num_agents: int) -> int:
    """``max(1, floor(sqrt(N) / 2 + 1/2))`` goal hubs for a team of ``N``."""
    return max(1, int(math.floor(math.sqrt(num_agents) / 2 + 0.5)))


# ---------------------------------------------------------------------- helpers
def _rng(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or a numpy.random.Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _is_num(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


def _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost) -> None:
    if not _is_int(num_nodes) or num_nodes < MIN_NODES:
        raise ValueError(f"num_nodes must be an integer >= {MIN_NODES}, got {num_nodes!r}")
    if not _is_int(num_agents) or num_agents < 1:
        raise ValueError(f"num_agents must be an integer >= 1, got {num_agents!r}")
    if not _is_num(risky_fraction) or not 0.0 <= risky_fraction <= 1.0:
        raise ValueError(f"risky_fraction must be in [0, 1], got {risky_fraction!r}")
    if not _is_int(support_size) or support_size < 0:
        raise ValueError(f"support_size must be an integer >= 0, got {support_size!r}")
    if not _is_num(hub_fraction) or not 0.0 <= hub_fraction <= 1.0:
        raise ValueError(f"hub_fraction must be in [0, 1], got {hub_fraction!r}")
    if num_hubs is not None and (not _is_int(num_hubs) or not 1 <= num_hubs <= num_nodes):
        raise ValueError(f"num_hubs must be None or an integer in [1, num_nodes], got {num_hubs!r}")
    if not _is_num(support_cost) or support_cost < 0:
        raise ValueError(f"support_cost must be a finite number >= 0, got {support_cost!r}")


def _check_jitter(cost_jitter) -> None:
    if not _is_num(cost_jitter) or not 0.0 <= cost_jitter < 1.0:
        raise ValueError(f"cost_jitter must be in [0, 1), got {cost_jitter!r}")


def _jittered_unit_costs(m: int, cost_jitter: float, rng: np.random.Generator) -> np.ndarray:
    if not cost_jitter:
        return np.ones(m)
    return np.maximum(np.round(rng.uniform(1 - cost_jitter, 1 + cost_jitter, size=m), 4), _MIN_COST)


def _unique_edges(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Sorted unique ``(u, v)`` rows with ``u < v`` (self-pairs dropped)."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    keys = _sorted_unique(np.minimum(a, b)[a != b] * n + np.maximum(a, b)[a != b])
    return np.stack([keys // n, keys % n], axis=1)


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    keys = np.sort(keys)
    return keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if len(keys) else keys


def _adjacency(n: int, edges: np.ndarray):
    """Symmetric sparse adjacency (CSR) of ``edges``."""
    from scipy.sparse import coo_matrix

    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n)).tocsr()


def _closest_outside(points: np.ndarray, tree: cKDTree, labels: np.ndarray, component: int,
                     members: np.ndarray) -> tuple[int, int]:
    """The closest pair ``(p, q)`` with ``p`` in ``members`` (one component) and ``q`` outside it."""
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
