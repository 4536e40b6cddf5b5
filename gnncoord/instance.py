"""The TCGRE instance: an immutable, validated environment graph with a team, plus JSON I/O."""

from __future__ import annotations

import gzip
import json
import math
import os
import sys
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .disjoint_sets import DisjointSets
from .files import atomic_write_bytes, atomic_write_text

#: Value of ``ADJ`` / ``SUP`` entries where there is no edge (and on the diagonal).
#: Costs are > 0 and reduced costs >= 0, so -1 can never be mistaken for a real cost.
NO_EDGE = -1.0


#: Largest ``num_agents * sum of edge costs (+ c')`` accepted: far enough below float overflow
#: (1.8e308) that sums over any plan a solver keeps stay finite.
MAX_TOTAL_COST = 1e300

# Size limits (docs/sizes.md says why): checked by validation before anything is allocated, so
# an oversized instance is an InstanceError naming the field, never a MemoryError.
#: Most nodes: node-indexed arrays (CSR offsets, distances) stay at 80 MB each, and node-pair keys
#: ``u * n + v`` (and the batched env's ``(slot * V + u) * V + v``) stay far inside int64.
MAX_NODES = 10_000_000
#: Most edges (about an average degree of 10 at MAX_NODES): the parsed edge list costs ~150 B an edge.
MAX_EDGES = 50_000_000
#: Most agents: joint actions, plans and masks are per agent, and no solver goes near this.
MAX_AGENTS = 10_000
#: Most support entries ``sum_e |Z_e|`` over all risky edges (the sparse ``support_index``).
MAX_SUPPORT_ENTRIES = 100_000_000
#: Largest instance file :func:`load_instances` reads; Python's JSON objects take ~10x the text.
MAX_FILE_BYTES = 512 * 2**20
#: Above this many nodes, :meth:`Instance.adjacency_matrix` / :meth:`Instance.support_tensor`
#: (the seed's dense ``ADJ`` n^2 and ``SUP`` n^3) refuse: SUP would take over 8 MB.
MAX_DENSE_NODES = 100


class InstanceError(ValueError):
    """A malformed instance; the message names the offending field and value."""


@dataclass(frozen=True)
class RiskyEdge:
    """A risky edge ``{u, v}`` (``u < v``) with its reduced cost and support nodes ``Z_e``."""

    u: int
    v: int
    reduced_cost: float
    support_nodes: tuple[int, ...]


@dataclass(frozen=True)
class Instance:
    """One coordination problem; build it with :meth:`from_dict` to get validation.

    ``edges`` holds ``(u, v, cost)`` with ``u < v`` in file order. ``meta`` keeps every key of the
    source dictionary that is not part of the instance itself (``optimal_cost``, ``density``...),
    so labelled eval-set lines survive a load/save round trip. ``positions`` is the optional
    ``(n, 2)`` read-only array of node coordinates (SPEC section 4): pictures use it, solvers never
    do, and it takes no part in equality.
    """

    num_nodes: int
    edges: tuple[tuple[int, int, float], ...]
    risky_edges: tuple[RiskyEdge, ...]
    support_cost: float
    starts: tuple[int, ...]
    goals: tuple[int, ...]
    name: str = ""
    meta: dict = field(default_factory=dict, compare=False, hash=False, repr=False)
    positions: np.ndarray | None = field(default=None, compare=False, hash=False, repr=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, d: Any) -> Instance:
        """Validate a SPEC section 4 dictionary and build the instance."""
        return _parse(d)

    def to_dict(self) -> dict:
        """The SPEC section 4 dictionary (plus ``meta`` keys), JSON-serialisable."""
        d: dict[str, Any] = {
            "num_nodes": self.num_nodes,
            "edges": [{"u": u, "v": v, "cost": c} for u, v, c in self.edges],
            "risky_edges": [
                {"u": r.u, "v": r.v, "reduced_cost": r.reduced_cost, "support_nodes": list(r.support_nodes)}
                for r in self.risky_edges
            ],
            "support_cost": self.support_cost,
            "starts": list(self.starts),
            "goals": list(self.goals),
        }
        if self.name:
            d["name"] = self.name
        if self.positions is not None:
            d["positions"] = self.positions.tolist()
        for k, v in self.meta.items():
            d.setdefault(k, v)
        return d

    def with_meta(self, **extra: Any) -> Instance:
        """A copy whose ``meta`` is updated with ``extra`` (e.g. exact-solver labels)."""
        return Instance(
            self.num_nodes, self.edges, self.risky_edges, self.support_cost,
            self.starts, self.goals, self.name, {**self.meta, **extra}, self.positions,
        )

    def with_positions(self, positions) -> Instance:
        """A copy with node coordinates ``positions`` (``(n, 2)`` finite numbers), validated as a file's."""
        return Instance(self.num_nodes, self.edges, self.risky_edges, self.support_cost, self.starts, self.goals,
                        self.name, dict(self.meta), _parse_positions(positions, self.num_nodes))

    # ------------------------------------------------------------------ basic facts
    @property
    def num_agents(self) -> int:
        return len(self.starts)

    @property
    def num_edges(self) -> int:
        return len(self.edges)

    # ------------------------------------------------------------------ array views
    @cached_property
    def edge_u(self) -> np.ndarray:
        return np.array([e[0] for e in self.edges], dtype=np.int64)

    @cached_property
    def edge_v(self) -> np.ndarray:
        return np.array([e[1] for e in self.edges], dtype=np.int64)

    @cached_property
    def edge_cost(self) -> np.ndarray:
        """Nominal cost ``c_e`` per edge id."""
        return np.array([e[2] for e in self.edges], dtype=np.float64)

    @cached_property
    def edge_risky(self) -> np.ndarray:
        risky = np.zeros(self.num_edges, dtype=bool)
        risky[self._risky_ids] = True
        return risky

    @cached_property
    def edge_reduced_cost(self) -> np.ndarray:
        """``c~_e`` for risky edges, ``c_e`` for the others (support changes nothing there)."""
        reduced = self.edge_cost.copy()
        reduced[self._risky_ids] = [r.reduced_cost for r in self.risky_edges]
        return reduced

    @cached_property
    def _risky_ids(self) -> np.ndarray:
        """Edge id of every risky edge, in ``risky_edges`` order."""
        return self.edge_between(np.array([r.u for r in self.risky_edges], dtype=np.int64),
                                 np.array([r.v for r in self.risky_edges], dtype=np.int64))

    @cached_property
    def support_index(self) -> np.ndarray:
        """``(2, S)`` int64 pairs ``(edge id, support node)``, sorted by edge then node: the sparse ``Z_e``."""
        if not self.risky_edges:
            return np.zeros((2, 0), dtype=np.int64)
        ids = self._risky_ids
        counts = np.array([len(r.support_nodes) for r in self.risky_edges])
        pairs = np.stack([np.repeat(ids, counts),
                          np.concatenate([np.asarray(r.support_nodes, dtype=np.int64) for r in self.risky_edges])])
        return pairs[:, np.lexsort((pairs[1], pairs[0]))]

    @cached_property
    def support_indptr(self) -> np.ndarray:
        """``(m + 1,)`` offsets: edge ``e``'s support nodes are ``support_index[1, indptr[e]:indptr[e + 1]]``."""
        return np.searchsorted(self.support_index[0], np.arange(self.num_edges + 1)).astype(np.int64)

    @cached_property
    def is_support_node(self) -> np.ndarray:
        """``(n,)`` bool: the node supports at least one risky edge."""
        out = np.zeros(self.num_nodes, dtype=bool)
        out[self.support_index[1]] = True
        return out

    @cached_property
    def csr(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indptr, neighbour, edge)``: node ``i``'s neighbours ascending are
        ``neighbour[indptr[i]:indptr[i + 1]]``, joined by edge ids ``edge[...]``."""
        src = np.concatenate([self.edge_u, self.edge_v])
        dst = np.concatenate([self.edge_v, self.edge_u])
        eid = np.concatenate([np.arange(self.num_edges), np.arange(self.num_edges)])
        order = np.lexsort((dst, src))
        indptr = np.zeros(self.num_nodes + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.num_nodes), out=indptr[1:])
        return indptr, dst[order].astype(np.int64), eid[order].astype(np.int64)

    def edge_between(self, u, v) -> np.ndarray:
        """Edge ids of the node pairs ``(u[i], v[i])`` (any order), -1 where there is no edge; vectorised."""
        u, v = np.asarray(u, dtype=np.int64), np.asarray(v, dtype=np.int64)
        lo, hi = np.minimum(u, v), np.maximum(u, v)
        keys = self._edge_keys
        query = lo * self.num_nodes + hi
        at = np.clip(np.searchsorted(keys[0], query), 0, max(len(keys[0]) - 1, 0))
        if len(keys[0]) == 0:
            return np.full(query.shape, -1, dtype=np.int64)
        return np.where(keys[0][at] == query, keys[1][at], -1)

    @cached_property
    def _edge_keys(self) -> tuple[np.ndarray, np.ndarray]:
        keys = self.edge_u * self.num_nodes + self.edge_v
        order = np.argsort(keys, kind="stable")
        return keys[order], order.astype(np.int64)

    @cached_property
    def neighbors(self) -> tuple[np.ndarray, ...]:
        """Sorted neighbour array of every node (views into ``csr``)."""
        indptr, neighbour, _ = self.csr
        return tuple(np.split(neighbour, indptr[1:-1]))

    @cached_property
    def degrees(self) -> np.ndarray:
        return np.diff(self.csr[0])

    def _check_dense(self, what: str) -> None:
        if self.num_nodes > MAX_DENSE_NODES:
            raise ValueError(f"{what}: the dense n x n view is built only up to {MAX_DENSE_NODES} nodes, "
                             f"the instance has {self.num_nodes} (use the sparse views csr / support_index)")

    def adjacency_matrix(self) -> np.ndarray:
        """SPEC's ``ADJ``: ``(n, n)`` nominal costs, :data:`NO_EDGE` where there is no edge
        (dense: up to :data:`MAX_DENSE_NODES` nodes)."""
        self._check_dense("adjacency_matrix")
        adj = np.full((self.num_nodes, self.num_nodes), NO_EDGE)
        adj[self.edge_u, self.edge_v] = self.edge_cost
        adj[self.edge_v, self.edge_u] = self.edge_cost
        return adj

    def support_tensor(self) -> np.ndarray:
        """SPEC's ``SUP``: ``SUP[i, j, k]`` = cost of ``j-k`` while an agent supports from ``i``
        (dense: up to :data:`MAX_DENSE_NODES` nodes)."""
        self._check_dense("support_tensor")
        n = self.num_nodes
        sup = np.broadcast_to(self.adjacency_matrix(), (n, n, n)).copy()
        e, z = self.support_index
        u, v, reduced = self.edge_u[e], self.edge_v[e], self.edge_reduced_cost[e]
        sup[z, u, v] = reduced
        sup[z, v, u] = reduced
        return sup

    # ------------------------------------------------------------------ conversions
    def to_networkx(self):
        """An undirected ``networkx.Graph`` with edge attributes cost/risky/reduced_cost/support_nodes."""
        # imported on use: networkx loads only where a graph algorithm needs it
        import networkx as nx

        g = nx.Graph(name=self.name, support_cost=self.support_cost,
                     starts=list(self.starts), goals=list(self.goals))
        if self.positions is None:
            g.add_nodes_from(range(self.num_nodes))
        else:  # networkx's drawing functions read node positions from the "pos" attribute
            g.add_nodes_from((i, {"pos": tuple(p)}) for i, p in enumerate(self.positions.tolist()))
        risky = {(r.u, r.v): r for r in self.risky_edges}
        for u, v, c in self.edges:
            r = risky.get((u, v))
            g.add_edge(u, v, cost=c, risky=r is not None,
                       reduced_cost=r.reduced_cost if r else c,
                       support_nodes=list(r.support_nodes) if r else [])
        return g

    @classmethod
    def from_networkx(cls, g, starts: Iterable[int] | None = None, goals: Iterable[int] | None = None,
                      support_cost: float | None = None, name: str | None = None) -> Instance:
        """Inverse of :meth:`to_networkx`; graph attributes supply whatever is not given, and node
        attributes ``pos`` (on every node) the positions."""
        edges, risky = [], []
        for u, v, a in g.edges(data=True):
            edges.append({"u": u, "v": v, "cost": a.get("cost", 1.0)})
            if a.get("risky"):
                risky.append({"u": u, "v": v, "reduced_cost": a["reduced_cost"],
                              "support_nodes": list(a["support_nodes"])})
        pos = [g.nodes[i].get("pos") for i in range(g.number_of_nodes())]
        placed = {"positions": [list(p) for p in pos]} if all(p is not None for p in pos) else {}
        return cls.from_dict({
            **placed,
            "num_nodes": g.number_of_nodes(),
            "edges": edges,
            "risky_edges": risky,
            "support_cost": g.graph.get("support_cost", 0.0) if support_cost is None else support_cost,
            "starts": list(g.graph["starts"] if starts is None else starts),
            "goals": list(g.graph["goals"] if goals is None else goals),
            "name": g.graph.get("name", "") if name is None else name,
        })


# ---------------------------------------------------------------------- validation
_INSTANCE_KEYS = {"num_nodes", "edges", "risky_edges", "support_cost", "starts", "goals", "name", "positions"}


def is_integer(x: Any) -> bool:
    """A Python or numpy integer, not a bool."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def is_finite_number(x: Any) -> bool:
    """A Python or numpy integer or float, not a bool, not NaN or infinite (nor an int beyond float's range)."""
    if not isinstance(x, (int, float, np.integer, np.floating)) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:  # a JSON integer such as 10**400
        return False


def _node(x: Any, n: int, where: str) -> int:
    if not is_integer(x):
        raise InstanceError(f"{where}: node must be an integer, got {x!r}")
    if not 0 <= x < n:
        raise InstanceError(f"{where}: unknown node {x} (num_nodes is {n})")
    return int(x)


def _short(x: Any, limit: int = 60) -> str:
    """``repr(x)``, cut to ``limit`` characters (a 400-digit integer makes a poor error line)."""
    text = repr(x)
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def _number(x: Any, where: str, *, positive: bool = False) -> float:
    if not is_finite_number(x):
        raise InstanceError(f"{where}: must be a finite number, got {_short(x)}")
    x = float(x)
    if positive and x <= 0:
        raise InstanceError(f"{where}: must be > 0, got {x!r}")
    if x < 0:
        raise InstanceError(f"{where}: must be >= 0, got {x!r}")
    return x


def _list(d: dict, key: str) -> list:
    if key not in d:
        raise InstanceError(f"{key}: missing")
    if not isinstance(d[key], list):
        raise InstanceError(f"{key}: must be a list, got {type(d[key]).__name__}")
    return d[key]


def _entry(item: Any, where: str, keys: tuple[str, ...]) -> dict:
    if not isinstance(item, dict):
        raise InstanceError(f"{where}: must be an object with keys {', '.join(keys)}, got {item!r}")
    for k in keys:
        if k not in item:
            raise InstanceError(f"{where}.{k}: missing")
    return item


def _limit(count: int, limit: int, where: str, what: str) -> None:
    if count > limit:
        raise InstanceError(f"{where}: {count:,} {what}, above the limit of {limit:,} (docs/sizes.md)")


def _parse(d: Any) -> Instance:
    """Validate and build; O(m log m) time, a few arrays of O(n + m) memory beyond the input."""
    if not isinstance(d, dict):
        raise InstanceError(f"instance: must be a JSON object, got {type(d).__name__}")
    n = _parse_num_nodes(d)
    us, vs, costs, sorted_keys, order = _parse_edges(d, n)
    risky = _parse_risky_edges(d, n, costs, sorted_keys, order)
    support_cost = _number(d.get("support_cost", 0.0), "support_cost")
    starts, goals = _parse_team(d, n)
    name = _parse_name(d)
    positions = _parse_positions(d["positions"], n) if "positions" in d else None
    _check_cost_range(costs, len(starts), support_cost)
    component = _components(n, us, vs)
    for k, (s, g) in enumerate(zip(starts, goals)):
        if component[s] != component[g]:
            raise InstanceError(f"goals[{k}]: node {g} is unreachable from starts[{k}] = {s}")

    meta = {k: v for k, v in d.items() if k not in _INSTANCE_KEYS}
    edges = tuple(zip(us.tolist(), vs.tolist(), costs.tolist()))
    inst = Instance(n, edges, tuple(risky), support_cost, starts, goals, name, meta, positions)
    # The arrays just built are the cached views (cached_property reads the instance __dict__).
    inst.__dict__.update(edge_u=us, edge_v=vs, edge_cost=costs, _edge_keys=(sorted_keys, order.astype(np.int64)))
    return inst


def _parse_num_nodes(d: dict) -> int:
    if "num_nodes" not in d:
        raise InstanceError("num_nodes: missing")
    n = d["num_nodes"]
    if not is_integer(n) or n < 2:
        raise InstanceError(f"num_nodes: must be an integer >= 2, got {n!r}")
    _limit(int(n), MAX_NODES, "num_nodes", "nodes")
    return int(n)


def _sorted_keys(keys: np.ndarray, raw: list, field_name: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(sorted keys, order)`` of the edge keys ``u * n + v``; a repeated key is an error naming the first
    later occurrence in file order and the entry it repeats."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    repeat = np.flatnonzero(sorted_keys[1:] == sorted_keys[:-1]) + 1
    if len(repeat):
        at = repeat[np.argmin(order[repeat])]
        first = order[np.searchsorted(sorted_keys, sorted_keys[at])]
        i = int(order[at])
        raise InstanceError(f"{field_name}[{i}]: duplicate {what} {{{raw[i]['u']}, {raw[i]['v']}}} "
                            f"(already {field_name}[{first}])")
    return sorted_keys, order


def _parse_edges(d: dict, n: int):
    """``(u, v, cost, sorted keys, order)``: the edges with ``u < v`` in file order, and their keys sorted."""
    raw_edges = _list(d, "edges")
    _limit(len(raw_edges), MAX_EDGES, "edges", "edges")
    m = len(raw_edges)
    us = np.empty(m, dtype=np.int64)
    vs = np.empty(m, dtype=np.int64)
    costs = np.empty(m, dtype=np.float64)
    for i, item in enumerate(raw_edges):
        where = f"edges[{i}]"
        item = _entry(item, where, ("u", "v", "cost"))
        u, v = _node(item["u"], n, f"{where}.u"), _node(item["v"], n, f"{where}.v")
        if u == v:
            raise InstanceError(f"{where}: self-loop at node {u}")
        us[i], vs[i] = (u, v) if u < v else (v, u)
        costs[i] = _number(item["cost"], f"{where}.cost", positive=True)
    sorted_keys, order = _sorted_keys(us * n + vs, raw_edges, "edges", "edge")
    return us, vs, costs, sorted_keys, order


def _parse_risky_edges(d: dict, n: int, costs: np.ndarray, sorted_keys: np.ndarray, order: np.ndarray) -> list:
    """The risky edges, each an edge of the EG with ``reduced_cost <= cost`` and a non-empty support set."""
    if "risky_edges" in d and not isinstance(d["risky_edges"], list):
        raise InstanceError(f"risky_edges: must be a list, got {type(d['risky_edges']).__name__}")
    raw_risky = d.get("risky_edges", [])
    _limit(len(raw_risky), MAX_EDGES, "risky_edges", "risky edges")
    risky_keys = np.empty(len(raw_risky), dtype=np.int64)
    parsed: list[tuple[int, int, float, tuple[int, ...]]] = []
    entries = 0
    for i, item in enumerate(raw_risky):
        where = f"risky_edges[{i}]"
        item = _entry(item, where, ("u", "v", "reduced_cost", "support_nodes"))
        u, v = _node(item["u"], n, f"{where}.u"), _node(item["v"], n, f"{where}.v")
        lo, hi = min(u, v), max(u, v)
        risky_keys[i] = lo * n + hi
        at = np.searchsorted(sorted_keys, risky_keys[i])
        if u == v or at == len(sorted_keys) or sorted_keys[at] != risky_keys[i]:
            raise InstanceError(f"{where}: {{{u}, {v}}} is not listed in edges")
        reduced = _number(item["reduced_cost"], f"{where}.reduced_cost")
        cost = float(costs[order[at]])
        if reduced > cost:
            raise InstanceError(f"{where}.reduced_cost: {reduced!r} exceeds the edge's cost {cost!r}")
        support = item["support_nodes"]
        if not isinstance(support, list) or not support:
            raise InstanceError(f"{where}.support_nodes: must be a non-empty list of nodes, got {support!r}")
        entries += len(support)
        _limit(entries, MAX_SUPPORT_ENTRIES, f"{where}.support_nodes", "support entries in all")
        nodes = sorted({_node(z, n, f"{where}.support_nodes[{j}]") for j, z in enumerate(support)})
        parsed.append((lo, hi, reduced, tuple(nodes)))
    _sorted_keys(risky_keys, raw_risky, "risky_edges", "risky edge")
    return [RiskyEdge(*p) for p in parsed]


def _parse_positions(raw: Any, n: int) -> np.ndarray:
    """``(n, 2)`` float64 node coordinates, read-only: one finite ``[x, y]`` pair per node."""
    if isinstance(raw, np.ndarray):
        raw = raw.tolist()
    if not isinstance(raw, (list, tuple)):
        raise InstanceError(f"positions: must be a list of [x, y] pairs, got {type(raw).__name__}")
    if len(raw) != n:
        raise InstanceError(f"positions: {len(raw)} pairs for {n} nodes (one [x, y] per node)")
    for i, pair in enumerate(raw):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise InstanceError(f"positions[{i}]: must be a pair [x, y], got {_short(pair)}")
        for j, x in enumerate(pair):
            if not is_finite_number(x):
                raise InstanceError(f"positions[{i}][{j}]: must be a finite number, got {_short(x)}")
    out = np.array(raw, dtype=np.float64).reshape(n, 2)
    out.setflags(write=False)
    return out


def _parse_team(d: dict, n: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    starts, goals = _list(d, "starts"), _list(d, "goals")
    if not starts:
        raise InstanceError("starts: must list at least one agent")
    _limit(len(starts), MAX_AGENTS, "starts", "agents")
    if len(starts) != len(goals):
        raise InstanceError(f"goals: {len(goals)} goals for {len(starts)} starts")
    return (tuple(_node(x, n, f"starts[{k}]") for k, x in enumerate(starts)),
            tuple(_node(x, n, f"goals[{k}]") for k, x in enumerate(goals)))


def _parse_name(d: dict) -> str:
    name = d.get("name", "")
    if not isinstance(name, str):
        raise InstanceError(f"name: must be a string, got {name!r}")
    try:
        name.encode("utf-8")
    except UnicodeEncodeError as exc:  # a JSON escape such as "\ud800" decodes to a lone surrogate
        raise InstanceError(f"name: not valid Unicode text (a lone surrogate at character {exc.start})") from None
    return name


def _check_cost_range(costs: np.ndarray, num_agents: int, support_cost: float) -> None:
    """Every plan worth keeping costs at most the naive plan (N shortest paths, each at most the sum of all
    edge costs); sums far below float overflow keep every search's arithmetic exact."""
    try:
        total = math.fsum(costs.tolist()) * num_agents + support_cost
    except OverflowError:  # fsum's partial sums overflowed: far above the limit
        total = math.inf
    if not support_cost <= MAX_TOTAL_COST / 2:
        raise InstanceError(f"support_cost: {support_cost:.3g} is above the limit {MAX_TOTAL_COST / 2:g} "
                            "(team costs could overflow)")
    if not total <= MAX_TOTAL_COST:
        raise InstanceError(f"edges: costs too large: the agents times the sum of all edge costs is {total:.3g}, "
                            f"above the limit {MAX_TOTAL_COST:g} (team costs could overflow)")


def _components(n: int, us: np.ndarray, vs: np.ndarray) -> np.ndarray | list[int]:
    """Connected-component label of every node: scipy's C code for big graphs (O(n + m)), a
    Python union-find below :data:`_SCIPY_COMPONENTS_FROM` nodes (so small loads need no scipy)."""
    if n >= _SCIPY_COMPONENTS_FROM:
        # imported on use: scipy loads only for the graphs that need it
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        graph = csr_matrix((np.ones(len(us), dtype=np.int8), (us, vs)), shape=(n, n))
        return connected_components(graph, directed=False)[1]

    sets = DisjointSets(n)
    for u, v in zip(us.tolist(), vs.tolist()):
        sets.union(u, v)
    return [sets.find(x) for x in range(n)]


_SCIPY_COMPONENTS_FROM = 20_000


# ---------------------------------------------------------------------- files
def load_instances(path: str | os.PathLike) -> list[Instance]:
    """Read a ``.json`` file (one instance) or a JSON Lines file (one per line), either gzip-compressed
    when its name ends in ``.gz`` (``.jsonl.gz``: the benchmark suite's files).

    Errors are :class:`InstanceError` whose message starts with the path (and line): also a file
    over :data:`MAX_FILE_BYTES` (compressed or not), JSON nested deeper than the parser's recursion
    limit, and numbers Python refuses to convert (integers of more than 4300 digits).
    """
    path = Path(path)
    compressed = path.suffix == ".gz"
    try:
        size = path.stat().st_size
        if path.is_file() and size > MAX_FILE_BYTES:
            raise InstanceError(f"{path}: file of {size:,} bytes, above the limit of {MAX_FILE_BYTES:,} bytes "
                                "(docs/sizes.md)")
        text = _read_gzip_text(path) if compressed else path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InstanceError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InstanceError(f"{path}: is a directory, not an instance file") from None
    except (OSError, UnicodeDecodeError, EOFError, zlib.error) as exc:
        raise InstanceError(f"{path}: cannot read ({exc})") from None
    except MemoryError:
        raise InstanceError(f"{path}: out of memory reading the file") from None

    stripped = text.strip()
    if not stripped:
        raise InstanceError(f"{path}: empty file")
    if (path.with_suffix("") if compressed else path).suffix != ".jsonl":
        try:
            whole = decode_json(stripped, f"{path}")
        except json.JSONDecodeError as exc:
            # Several lines whose first is a whole JSON value: JSON Lines, read below. Otherwise it is one
            # document (pretty-printed, perhaps truncated): the error is where the parser stopped in it.
            first = stripped.split("\n", 1)[0]
            if "\n" not in stripped or not _is_json_value(first):
                raise InstanceError(f"{path}: invalid JSON ({exc.msg} at line {exc.lineno + _leading_lines(text)} "
                                    f"column {exc.colno})") from None
            whole = None
        if whole is not None:
            return [_load_one(whole, f"{path}")]
    instances = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = decode_json(line, f"{path} line {lineno}")
        except json.JSONDecodeError as exc:
            raise InstanceError(f"{path} line {lineno}: invalid JSON ({exc.msg} at column {exc.colno})") from None
        instances.append(_load_one(d, f"{path} line {lineno}"))
    return instances


def _read_gzip_text(path: Path) -> str:
    """A gzip file's text, refused past :data:`MAX_FILE_BYTES` once decompressed (read in bounded chunks,
    so a small file that inflates to gigabytes never fills the memory)."""
    chunks, total = [], 0
    with gzip.open(path, "rb") as f:
        while chunk := f.read(2**20):
            total += len(chunk)
            if total > MAX_FILE_BYTES:
                raise InstanceError(f"{path}: over {MAX_FILE_BYTES:,} bytes once decompressed, above the limit "
                                    "(docs/sizes.md)")
            chunks.append(chunk)
    return b"".join(chunks).decode("utf-8")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    """``object_pairs_hook`` that refuses a repeated key (json would silently keep the last value)."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKeyError(key)
        out[key] = value
    return out


class DuplicateKeyError(ValueError):
    """A JSON object that names one key twice."""

    def __init__(self, key: str):
        super().__init__(f"duplicate key {ascii(key)} in a JSON object")


def decode_json(text: str, where: str) -> Any:
    """Strict ``json.loads`` for every file the project reads: a repeated key is an error, and the
    parser's non-syntax failures (nesting, huge numbers, memory) are InstanceErrors naming ``where``.
    Syntax errors stay :class:`json.JSONDecodeError` so callers can say where in the text they are."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError:
        raise
    except DuplicateKeyError as exc:
        raise InstanceError(f"{where}: {exc}") from None
    except RecursionError:
        raise InstanceError(f"{where}: JSON nested too deeply (more than ~{sys.getrecursionlimit()} levels; "
                            "an instance needs 4)") from None
    except MemoryError:
        raise InstanceError(f"{where}: out of memory decoding the JSON") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's 4300-digit conversion limit
        raise InstanceError(f"{where}: invalid JSON ({exc})") from None


def _load_one(d: Any, where: str) -> Instance:
    try:
        return Instance.from_dict(d)
    except InstanceError as exc:
        raise InstanceError(f"{where}: {exc}") from None


def _is_json_value(text: str) -> bool:
    try:
        json.loads(text)
    except (ValueError, RecursionError):
        return False
    return True


def _leading_lines(text: str) -> int:
    """Blank lines before the first non-blank character (``strip`` removed them before parsing)."""
    return text[: len(text) - len(text.lstrip())].count("\n")


def save_instances(path: str | os.PathLike, instances: Iterable[Instance]) -> None:
    """Write instances atomically: JSON Lines for ``.jsonl``, else a single pretty JSON object; a name
    ending in ``.gz`` (``.jsonl.gz``) is gzip-compressed, byte for byte the same for the same instances."""
    instances = list(instances)
    compressed = Path(path).suffix == ".gz"
    if (Path(path).with_suffix("") if compressed else Path(path)).suffix == ".jsonl":
        text = "".join(json.dumps(inst.to_dict()) + "\n" for inst in instances)
    else:
        if len(instances) != 1:
            raise ValueError(f"{path}: a .json file holds exactly one instance, got {len(instances)}")
        text = json.dumps(instances[0].to_dict(), indent=2) + "\n"
    if compressed:  # mtime 0: the file is a function of its content, so a rebuilt suite diffs clean
        atomic_write_bytes(path, gzip.compress(text.encode("utf-8"), mtime=0))
    else:
        atomic_write_text(path, text)
