"""Seeded random environment graphs: connected EGs with risky edges, support nodes and a team.

Densities are defined by a target average degree ``2m / n``, capped by a fraction of the complete
graph so that small graphs stay graphs rather than cliques (values chosen to match the seed's own
hand-made graphs in ``shared/benchmarks/paper_graphs.jsonl``):

==========  ===========================================  ===============================
density     edges                                        seed graphs (avg degree)
==========  ===========================================  ===============================
sparse      a random tree, path-biased: ``m = n - 1``     paths, 1.6-1.9
moderate    ``avg degree = min(4, 0.5 (n - 1))``         2.0 (n=5) ... 4-5.7
dense       ``avg degree = min(7, 0.7 (n - 1))``         2.4 (n=5) ... 5-7.6
==========  ===========================================  ===============================

Every random choice goes through one ``numpy.random.Generator`` seeded by the caller, and only
operations whose results numpy guarantees across platforms are used, so a seed gives the same
instance on any machine.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from .graphs import DENSITIES, random_graph, target_num_edges  # noqa: F401 (DENSITIES, target_num_edges: re-exported)
from .instance import Instance

SUPPORT_POLICIES = ("endpoints", "neighbors", "any")


@dataclass(frozen=True)
class GeneratorConfig:
    """Options of :func:`generate`; defaults follow the seed's graphs."""

    num_nodes: int = 10
    """Number of nodes ``n`` (>= 2)."""
    num_agents: int = 2
    """Team size ``N`` (>= 1)."""
    density: Literal["sparse", "moderate", "dense"] = "moderate"
    """Target average degree class, see the module docstring."""
    risky_ratio: float = 0.3
    """Fraction of edges made risky (at least one edge is always risky)."""
    support: Literal["endpoints", "neighbors", "any"] = "endpoints"
    """Support nodes ``Z_e``: the edge's endpoints (the seed's graphs); the endpoints plus up to
    ``support_size`` of their neighbours; or ``support_size`` nodes drawn from the whole graph."""
    support_size: int = 2
    """How many support nodes the ``neighbors`` / ``any`` policies draw."""
    normal_cost: float = 1.0
    """Nominal cost of a normal edge."""
    risky_cost: float = 2.0
    """Nominal cost of a risky edge."""
    reduced_cost: float = 0.5
    """Cost of a risky edge while supported."""
    cost_jitter: float = 0.0
    """Each cost is multiplied by ``U(1 - j, 1 + j)`` (the reduced cost never exceeds the nominal)."""
    support_cost: float = 0.0
    """``c'``: what one agent pays per step of supporting."""
    common_endpoints: bool = True
    """All agents share one start and one goal (two far-apart nodes); otherwise each agent gets
    its own random start and goal."""

    def validate(self) -> None:
        if self.num_nodes < 2:
            raise ValueError(f"num_nodes must be >= 2, got {self.num_nodes}")
        if self.num_agents < 1:
            raise ValueError(f"num_agents must be >= 1, got {self.num_agents}")
        if self.density not in DENSITIES:
            raise ValueError(f"density must be one of {', '.join(DENSITIES)}, got {self.density!r}")
        if self.support not in SUPPORT_POLICIES:
            raise ValueError(f"support must be one of {', '.join(SUPPORT_POLICIES)}, got {self.support!r}")
        if not 0.0 <= self.risky_ratio <= 1.0:
            raise ValueError(f"risky_ratio must be in [0, 1], got {self.risky_ratio}")
        if not 0.0 <= self.cost_jitter < 1.0:
            raise ValueError(f"cost_jitter must be in [0, 1), got {self.cost_jitter}")
        if min(self.normal_cost, self.risky_cost) <= 0 or self.reduced_cost < 0 or self.support_cost < 0:
            raise ValueError("costs must be > 0 (reduced and support costs >= 0)")
        if self.reduced_cost > self.risky_cost:
            raise ValueError(f"reduced_cost {self.reduced_cost} exceeds risky_cost {self.risky_cost}")


def generate(config: GeneratorConfig | None = None, seed: int | np.random.Generator | None = 0,
             **overrides) -> Instance:
    """One random instance; ``seed`` is an int or a ``numpy.random.Generator``."""
    config = GeneratorConfig(**{**(asdict(config) if config else {}), **overrides})
    config.validate()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n = config.num_nodes

    # The tree plus uniformly random extra pairs, without listing every node pair (O(m log m)
    # above 1,000,000 pairs; below, the pairs are listed so that old seeds keep their graphs).
    edges = [tuple(e) for e in random_graph(n, rng, config.density).tolist()]
    m = len(edges)
    num_risky = min(m, max(1, int(round(config.risky_ratio * m)))) if config.risky_ratio > 0 else 0
    risky_ids = set(rng.choice(m, size=num_risky, replace=False).tolist())
    jitter = lambda: float(rng.uniform(1 - config.cost_jitter, 1 + config.cost_jitter)) if config.cost_jitter else 1.0

    neighbours = [[] for _ in range(n)]
    for u, v in edges:
        neighbours[u].append(v)
        neighbours[v].append(u)

    edge_dicts, risky_dicts = [], []
    for e, (u, v) in enumerate(edges):
        if e in risky_ids:
            cost = round(config.risky_cost * jitter(), 4)
            reduced = min(cost, round(config.reduced_cost * jitter(), 4))
            risky_dicts.append({"u": u, "v": v, "reduced_cost": reduced,
                                "support_nodes": _support_nodes(u, v, neighbours, config, rng)})
        else:
            cost = round(config.normal_cost * jitter(), 4)
        edge_dicts.append({"u": u, "v": v, "cost": cost})

    if config.common_endpoints:
        start, goal = _far_apart_pair(n, neighbours, rng)
        starts, goals = [start] * config.num_agents, [goal] * config.num_agents
    else:
        starts = rng.integers(0, n, size=config.num_agents).tolist()
        goals = rng.integers(0, n, size=config.num_agents).tolist()

    return Instance.from_dict({
        "num_nodes": n, "edges": edge_dicts, "risky_edges": risky_dicts,
        "support_cost": config.support_cost, "starts": starts, "goals": goals,
        "name": f"random-{config.density}-n{n}-a{config.num_agents}",
    })


def _support_nodes(u: int, v: int, neighbours: list[list[int]], config: GeneratorConfig,
                   rng: np.random.Generator) -> list[int]:
    if config.support == "endpoints":
        return [u, v]
    if config.support == "neighbors":
        pool = sorted(set(neighbours[u]) | set(neighbours[v]) - {u, v})
        k = min(config.support_size, len(pool))
        picked = rng.choice(pool, size=k, replace=False).tolist() if k else []
        return sorted({u, v, *picked})
    k = min(config.support_size, config.num_nodes)
    return sorted(rng.choice(config.num_nodes, size=k, replace=False).tolist())


#: Up to this many nodes the start/goal pair is a uniform draw among *all* pairs at the graph's
#: hop diameter (exact, O(n m) time in scipy, O(chunk n) memory); above, a double sweep finds a
#: far pair in O(m) (docs/sizes.md).
EXACT_DIAMETER_UP_TO = 5_000
_HOPS_CHUNK = 256


def _far_apart_pair(n: int, neighbours: list[list[int]], rng: np.random.Generator) -> tuple[int, int]:
    """A random pair among those at maximal hop distance (a diameter of the graph); above
    :data:`EXACT_DIAMETER_UP_TO` nodes, the far end of a double BFS sweep from a random node."""
    # imported on use: scipy loads only for the graphs that need it
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    src = np.array([u for u in range(n) for _ in neighbours[u]], dtype=np.int64)
    dst = np.array([v for u in range(n) for v in neighbours[u]], dtype=np.int64)
    graph = csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n))
    hops = lambda sources: shortest_path(graph, unweighted=True, directed=False, indices=sources)
    if n > EXACT_DIAMETER_UP_TO:
        row = hops(int(rng.integers(n)))
        far = np.flatnonzero(row == row[np.isfinite(row)].max())
        s = int(far[rng.integers(len(far))])
        row = hops(s)
        far = np.flatnonzero(row == row[np.isfinite(row)].max())
        return s, int(far[rng.integers(len(far))])
    best, pairs = -1.0, []
    for lo in range(0, n, _HOPS_CHUNK):  # row-major order of (s, g), as np.argwhere over all pairs
        block = hops(np.arange(lo, min(n, lo + _HOPS_CHUNK)))
        block[~np.isfinite(block)] = -1
        top = block.max()
        if top > best:
            best, pairs = top, []
        if top == best:
            pairs.append(np.argwhere(block == best) + [lo, 0])
    pairs = np.concatenate(pairs)
    s, g = pairs[int(rng.integers(len(pairs)))]
    return int(s), int(g)


def generate_grid(rows: int, cols: int, num_agents: int, seed: int | np.random.Generator | None = 0, *,
                  risky_ratio: float = 0.3, cost_jitter: float = 0.5, support: str = "neighbors",
                  support_cost: float = 0.0, per_agent_goals: bool = True) -> Instance:
    """A ``rows x cols`` 4-neighbour grid: a graph family the random generator never produces.

    Non-uniform costs by default, per-agent starts on the left column and goals on the right one.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    config = GeneratorConfig(num_nodes=rows * cols, num_agents=num_agents, risky_ratio=risky_ratio,
                             support=support, cost_jitter=cost_jitter, support_cost=support_cost)
    config.validate()
    node = lambda r, c: r * cols + c
    edges = [(node(r, c), node(r, c + 1)) for r in range(rows) for c in range(cols - 1)]
    edges += [(node(r, c), node(r + 1, c)) for r in range(rows - 1) for c in range(cols)]
    n, m = rows * cols, len(edges)
    neighbours = [[] for _ in range(n)]
    for u, v in edges:
        neighbours[u].append(v)
        neighbours[v].append(u)
    jitter = lambda: float(rng.uniform(1 - cost_jitter, 1 + cost_jitter)) if cost_jitter else 1.0
    risky_ids = set(rng.choice(m, size=max(1, int(round(risky_ratio * m))), replace=False).tolist())
    edge_dicts, risky_dicts = [], []
    for e, (u, v) in enumerate(edges):
        if e in risky_ids:
            cost = round(config.risky_cost * jitter(), 4)
            risky_dicts.append({"u": u, "v": v, "reduced_cost": min(cost, round(config.reduced_cost * jitter(), 4)),
                                "support_nodes": _support_nodes(u, v, neighbours, config, rng)})
        else:
            cost = round(config.normal_cost * jitter(), 4)
        edge_dicts.append({"u": u, "v": v, "cost": cost})
    if per_agent_goals:
        starts = [node(int(r), 0) for r in rng.integers(0, rows, size=num_agents)]
        goals = [node(int(r), cols - 1) for r in rng.integers(0, rows, size=num_agents)]
    else:
        starts, goals = [node(0, 0)] * num_agents, [node(rows - 1, cols - 1)] * num_agents
    return Instance.from_dict({"num_nodes": n, "edges": edge_dicts, "risky_edges": risky_dicts,
                               "support_cost": support_cost, "starts": starts, "goals": goals,
                               "name": f"grid-{rows}x{cols}-a{num_agents}"})
