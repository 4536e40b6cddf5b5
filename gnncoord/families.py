"""Seeded hard-regime instance families (SPEC section 7): random graphs, k-NN roadmaps, obstacle grids, Voronoi graphs.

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
voronoi    ``num_nodes`` uniform points in the unit square, two   as roadmap
           joined when their Voronoi cells share a ridge (the
           Delaunay neighbours; the public TCGRE generator's
           Voronoi graphs): planar, about 3 edges per node
=========  ====================================================  =======================================

Roadmap and Voronoi instances carry their points as ``positions`` (rounded to 4 decimals), grid
instances their cells (``x`` = column, ``y`` = minus the row); random graphs have none (SPEC section 4).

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

import numpy as np

from .arrays import ragged_range
from .graphs import DENSITIES, adjacency, grid_graph, random_graph, roadmap_graph, sorted_unique, voronoi_graph
from .instance import Instance, is_finite_number, is_integer

FAMILIES = ("random", "roadmap", "grid", "voronoi")
MIN_NODES = 4
MAX_OBSTACLE_RATIO = 0.35  # site percolation on the square grid fails near 0.41 blocked
_MIN_COST = 1e-4  # smallest cost after rounding to 4 decimals: nominal costs must stay > 0
_RISKY_MULTIPLIER = (2.0, 3.0)
_REDUCED_FACTOR = (0.3, 0.6)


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
    if not is_integer(k) or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    rng = _rng(seed)
    points, edges = roadmap_graph(num_nodes, rng, min(int(k), num_nodes - 1))
    base = roadmap_base_costs(points, edges)
    return _decorate("roadmap", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost, positions=_map_positions(points))


def voronoi_family(num_nodes: int, num_agents: int, seed: int | np.random.Generator = 0, *,
                   risky_fraction: float = 0.3, support_size: int = 2, hub_fraction: float = 0.5,
                   num_hubs: int | None = None, support_cost: float = 0.0) -> Instance:
    """Uniform points joined when their Voronoi cells touch (the public TCGRE generator's Voronoi graphs),
    Euclidean costs."""
    _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost)
    rng = _rng(seed)
    points, edges = voronoi_graph(num_nodes, rng)
    base = roadmap_base_costs(points, edges)
    return _decorate("voronoi", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost, positions=_map_positions(points))


def grid_family(num_nodes: int, num_agents: int, seed: int | np.random.Generator = 0, *,
                obstacle_ratio: float = 0.2, cost_jitter: float = 0.0, risky_fraction: float = 0.3,
                support_size: int = 2, hub_fraction: float = 0.5, num_hubs: int | None = None,
                support_cost: float = 0.0) -> Instance:
    """A connected piece of a 4-neighbour grid with obstacles, exactly ``num_nodes`` open cells."""
    _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost)
    if not is_finite_number(obstacle_ratio) or not 0.0 <= obstacle_ratio <= MAX_OBSTACLE_RATIO:
        raise ValueError(f"obstacle_ratio must be in [0, {MAX_OBSTACLE_RATIO}], got {obstacle_ratio!r}")
    _check_jitter(cost_jitter)
    rng = _rng(seed)
    cells, edges = grid_graph(num_nodes, rng, obstacle_ratio)
    base = _jittered_unit_costs(len(edges), cost_jitter, rng)
    # x = column, y = -row: the picture shows the map the way round its rows are printed
    positions = np.stack([cells[:, 1], -cells[:, 0]], axis=1).astype(np.float64)
    return _decorate("grid", num_nodes, num_agents, edges, base, rng, risky_fraction, support_size,
                     hub_fraction, num_hubs, support_cost, positions=positions)


_COMMON = ("risky_fraction", "support_size", "hub_fraction", "num_hubs", "support_cost")
_FAMILY_FUNCS = {
    "random": (random_family, ("density", "cost_jitter", *_COMMON)),
    "roadmap": (roadmap_family, ("k", *_COMMON)),
    "grid": (grid_family, ("obstacle_ratio", "cost_jitter", *_COMMON)),
    "voronoi": (voronoi_family, _COMMON),
}


# ---------------------------------------------------------------------- positions and costs
def _map_positions(points: np.ndarray) -> np.ndarray:
    """Node coordinates of a point-based map, rounded to 4 decimals (pictures need no more; files stay small)."""
    return np.round(points, 4) + 0.0  # + 0.0 turns a rounded -0.0 into 0.0


def roadmap_base_costs(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Euclidean edge lengths scaled to mean 1, rounded to 4 decimals, at least 1e-4."""
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    mean = float(length.mean())
    scaled = length / mean if mean > 0 else np.ones_like(length)
    return np.maximum(np.round(scaled, 4), _MIN_COST)


# ---------------------------------------------------------------------- the shared decoration
def _decorate(family: str, n: int, num_agents: int, edges: np.ndarray, base: np.ndarray,
              rng: np.random.Generator, risky_fraction: float, support_size: int, hub_fraction: float,
              num_hubs: int | None, support_cost: float, positions: np.ndarray | None = None) -> Instance:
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
    placed = {} if positions is None else {"positions": positions.tolist()}
    return Instance.from_dict({
        **placed,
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
        adj = adjacency(n, edges).tocsr()
        indptr, indices = adj.indptr.astype(np.int64), adj.indices.astype(np.int64)
        deg = np.diff(indptr)
        cand_owner = np.concatenate([np.repeat(np.arange(r), deg[ru]), np.repeat(np.arange(r), deg[rv])])
        cand = indices[np.concatenate([ragged_range(indptr[ru], deg[ru]), ragged_range(indptr[rv], deg[rv])])]
        ok = (cand != ru[cand_owner]) & (cand != rv[cand_owner])
        keys = sorted_unique(cand_owner[ok] * n + cand[ok])  # the pool of each edge, without repeats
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
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or a numpy.random.Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _check_common(num_nodes, num_agents, risky_fraction, support_size, hub_fraction, num_hubs, support_cost) -> None:
    if not is_integer(num_nodes) or num_nodes < MIN_NODES:
        raise ValueError(f"num_nodes must be an integer >= {MIN_NODES}, got {num_nodes!r}")
    if not is_integer(num_agents) or num_agents < 1:
        raise ValueError(f"num_agents must be an integer >= 1, got {num_agents!r}")
    if not is_finite_number(risky_fraction) or not 0.0 <= risky_fraction <= 1.0:
        raise ValueError(f"risky_fraction must be in [0, 1], got {risky_fraction!r}")
    if not is_integer(support_size) or support_size < 0:
        raise ValueError(f"support_size must be an integer >= 0, got {support_size!r}")
    if not is_finite_number(hub_fraction) or not 0.0 <= hub_fraction <= 1.0:
        raise ValueError(f"hub_fraction must be in [0, 1], got {hub_fraction!r}")
    if num_hubs is not None and (not is_integer(num_hubs) or not 1 <= num_hubs <= num_nodes):
        raise ValueError(f"num_hubs must be None or an integer in [1, num_nodes], got {num_hubs!r}")
    if not is_finite_number(support_cost) or support_cost < 0:
        raise ValueError(f"support_cost must be a finite number >= 0, got {support_cost!r}")


def _check_jitter(cost_jitter) -> None:
    if not is_finite_number(cost_jitter) or not 0.0 <= cost_jitter < 1.0:
        raise ValueError(f"cost_jitter must be in [0, 1), got {cost_jitter!r}")


def _jittered_unit_costs(m: int, cost_jitter: float, rng: np.random.Generator) -> np.ndarray:
    if not cost_jitter:
        return np.ones(m)
    return np.maximum(np.round(rng.uniform(1 - cost_jitter, 1 + cost_jitter, size=m), 4), _MIN_COST)
