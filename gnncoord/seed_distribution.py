"""The seed paper's multi-EG training distribution: connected graphs on labelled nodes, half the edges risky.

The seed's general-policy code (``algo/transfer_learning/`` of its public repository) builds its
graphs so:

- every subset of the ``n (n - 1) / 2`` node pairs whose graph is connected and whose start (node 0)
  and goal (node ``n - 1``) lie at least ``min_distance`` hops apart (default 2);
- for each such graph, every choice of ``floor(m / 2)`` of its ``m`` edges as the risky ones;
- each risky edge supported from its own endpoints;
- all agents start at node 0 and share the goal ``n - 1``.

At 5 nodes this is enumerated (:func:`seed_instances`); at 10 nodes the power set has 2^45 members,
so :func:`sample_seed_instance` draws from the same distribution: a uniform edge subset (each pair
with probability 1/2) kept if it passes the two tests, then a uniform choice of the risky half. Every
graph and risky choice of the enumeration is equally likely under the sampler too (rejection keeps
uniformity).

The seed's public 10-node script trains on something narrower (:func:`ladder_instances`): one fixed
2 x 5 ladder graph (nodes 0-4 and 5-9 in two rows, rungs between them, start 0 and goal 9), with
every choice of a third of its 13 edges (4) as the risky ones: C(13, 4) = 715 instances.

The seed's environment charges no edge costs; ours needs them, so the costs are the generator's
defaults: 1 for a normal edge, 2 for a risky one, 0.5 when supported, and support is free.
"""

from __future__ import annotations

import itertools
from collections import deque
from math import comb

import numpy as np

from .generator import GeneratorConfig
from .instance import Instance

#: The seed's ``--mim_distance_to_goal`` default.
SEED_MIN_DISTANCE = 2
#: Enumerating the power set past this size is out of reach (2^21 subsets at 7 nodes).
ENUMERATE_MAX_NODES = 6
_COSTS = GeneratorConfig()


def node_pairs(num_nodes: int) -> list[tuple[int, int]]:
    return [(u, v) for u in range(num_nodes) for v in range(u + 1, num_nodes)]


def hops(num_nodes: int, edges, source: int = 0) -> list[int]:
    """Breadth-first hop counts from ``source`` (-1 where unreachable)."""
    neighbours = [[] for _ in range(num_nodes)]
    for u, v in edges:
        neighbours[u].append(v)
        neighbours[v].append(u)
    dist = [-1] * num_nodes
    dist[source] = 0
    queue = deque([source])
    while queue:
        u = queue.popleft()
        for v in neighbours[u]:
            if dist[v] < 0:
                dist[v] = dist[u] + 1
                queue.append(v)
    return dist


def admissible(num_nodes: int, edges, min_distance: int = SEED_MIN_DISTANCE) -> bool:
    """Connected, with the goal at least ``min_distance`` hops from the start."""
    dist = hops(num_nodes, edges)
    return min(dist) >= 0 and dist[num_nodes - 1] >= min_distance


def seed_graphs(num_nodes: int, min_distance: int = SEED_MIN_DISTANCE) -> list[tuple[tuple[int, int], ...]]:
    """Every admissible edge set on ``num_nodes`` labelled nodes, in the power set's order."""
    if not 2 <= num_nodes <= ENUMERATE_MAX_NODES:
        raise ValueError(f"enumeration takes 2..{ENUMERATE_MAX_NODES} nodes, got {num_nodes}; "
                         "sample larger graphs with sample_seed_instance")
    pairs = node_pairs(num_nodes)
    return [edges for r in range(num_nodes - 1, len(pairs) + 1) for edges in itertools.combinations(pairs, r)
            if admissible(num_nodes, edges, min_distance)]


def seed_distribution_size(num_nodes: int, min_distance: int = SEED_MIN_DISTANCE) -> int:
    """How many (graph, risky half) instances the enumeration holds."""
    return sum(comb(len(edges), len(edges) // 2) for edges in seed_graphs(num_nodes, min_distance))


def make_instance(num_nodes: int, edges, risky, num_agents: int = 2, name: str | None = None) -> Instance:
    """The instance of one graph and risky choice: start 0, goal ``n - 1``, endpoints as support."""
    risky = set(risky)
    return Instance.from_dict({
        "num_nodes": num_nodes,
        "edges": [{"u": u, "v": v, "cost": _COSTS.risky_cost if (u, v) in risky else _COSTS.normal_cost}
                  for u, v in edges],
        "risky_edges": [{"u": u, "v": v, "reduced_cost": _COSTS.reduced_cost, "support_nodes": [u, v]}
                        for u, v in edges if (u, v) in risky],
        "support_cost": 0.0, "starts": [0] * num_agents, "goals": [num_nodes - 1] * num_agents,
        "name": name or f"seed-n{num_nodes}-a{num_agents}",
    })


def seed_instances(num_nodes: int = 5, num_agents: int = 2, min_distance: int = SEED_MIN_DISTANCE) -> list[Instance]:
    """The whole enumerated distribution (:func:`seed_distribution_size` instances)."""
    out = []
    for edges in seed_graphs(num_nodes, min_distance):
        for risky in itertools.combinations(edges, len(edges) // 2):
            out.append(make_instance(num_nodes, edges, risky, num_agents))
    return out


def training_pool(num_nodes: int, num_agents: int = 2, seed: int = 0, size: int = 20_000) -> list[Instance]:
    """What a learner trains on: the whole enumeration where enumerable (the seed trains on all of it),
    else ``size`` draws from ``default_rng(seed)`` (never an eval set's stream)."""
    if num_nodes <= ENUMERATE_MAX_NODES:
        return seed_instances(num_nodes, num_agents)
    rng = np.random.default_rng(seed)
    return [sample_seed_instance(num_nodes, rng, num_agents) for _ in range(size)]


#: The seed's public 10-node graph: two rows of five nodes (0-4, 5-9) joined by five rungs.
LADDER_EDGES = ((0, 1), (1, 2), (2, 3), (3, 4), (5, 6), (6, 7), (7, 8), (8, 9),
                (0, 5), (1, 6), (2, 7), (3, 8), (4, 9))


def ladder_instances(num_agents: int = 2) -> list[Instance]:
    """The seed's public 10-node training set: :data:`LADDER_EDGES` with every choice of 13 // 3 = 4
    risky edges (715 instances), supported from their endpoints, start 0 and goal 9."""
    edges = tuple(sorted(LADDER_EDGES))
    return [make_instance(10, edges, risky, num_agents, name=f"seed-ladder-{i}")
            for i, risky in enumerate(itertools.combinations(edges, len(edges) // 3))]


def sample_seed_instance(num_nodes: int, rng: np.random.Generator, num_agents: int = 2,
                         min_distance: int = SEED_MIN_DISTANCE, max_tries: int = 100_000) -> Instance:
    """One draw from the distribution: a uniform admissible edge set, then a uniform risky half."""
    if num_nodes < max(2, min_distance + 1):
        raise ValueError(f"no {num_nodes}-node graph has its goal {min_distance} hops from its start")
    pairs = node_pairs(num_nodes)
    for _ in range(max_tries):
        keep = rng.random(len(pairs)) < 0.5
        edges = [p for p, k in zip(pairs, keep) if k]
        if admissible(num_nodes, edges, min_distance):
            risky_ids = rng.choice(len(edges), size=len(edges) // 2, replace=False)
            return make_instance(num_nodes, edges, [edges[i] for i in risky_ids], num_agents)
    raise RuntimeError(f"no admissible {num_nodes}-node graph in {max_tries} draws")
