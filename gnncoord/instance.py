"""The TCGRE instance: an immutable, validated environment graph with a team, plus JSON I/O."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

#: Value of ``ADJ`` / ``SUP`` entries where there is no edge (and on the diagonal).
#: Costs are > 0 and reduced costs >= 0, so -1 can never be mistaken for a real cost.
NO_EDGE = -1.0


#: Largest ``num_agents * sum of edge costs (+ c')`` accepted: far enough below float overflow
#: (1.8e308) that sums over any plan a solver keeps stay finite.
MAX_TOTAL_COST = 1e300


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
    so labelled eval-set lines survive a load/save round trip.
    """

    num_nodes: int
    edges: tuple[tuple[int, int, float], ...]
    risky_edges: tuple[RiskyEdge, ...]
    support_cost: float
    starts: tuple[int, ...]
    goals: tuple[int, ...]
    name: str = ""
    meta: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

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
        for k, v in self.meta.items():
            d.setdefault(k, v)
        return d

    def with_meta(self, **extra: Any) -> Instance:
        """A copy whose ``meta`` is updated with ``extra`` (e.g. exact-solver labels)."""
        return Instance(
            self.num_nodes, self.edges, self.risky_edges, self.support_cost,
            self.starts, self.goals, self.name, {**self.meta, **extra},
        )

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
    def edge_id(self) -> np.ndarray:
        """``(n, n)`` edge id of ``{i, j}``, -1 where there is no edge."""
        ids = np.full((self.num_nodes, self.num_nodes), -1, dtype=np.int64)
        ids[self.edge_u, self.edge_v] = np.arange(self.num_edges)
        ids[self.edge_v, self.edge_u] = np.arange(self.num_edges)
        return ids

    @cached_property
    def edge_risky(self) -> np.ndarray:
        risky = np.zeros(self.num_edges, dtype=bool)
        for r in self.risky_edges:
            risky[self.edge_id[r.u, r.v]] = True
        return risky

    @cached_property
    def edge_reduced_cost(self) -> np.ndarray:
        """``c~_e`` for risky edges, ``c_e`` for the others (support changes nothing there)."""
        reduced = self.edge_cost.copy()
        for r in self.risky_edges:
            reduced[self.edge_id[r.u, r.v]] = r.reduced_cost
        return reduced

    @cached_property
    def edge_support(self) -> np.ndarray:
        """``(m, n)`` bool: node ``i`` is a support node of risky edge ``e`` (all False if not risky)."""
        sup = np.zeros((self.num_edges, self.num_nodes), dtype=bool)
        for r in self.risky_edges:
            sup[self.edge_id[r.u, r.v], list(r.support_nodes)] = True
        return sup

    @cached_property
    def support_index(self) -> np.ndarray:
        """``(2, S)`` int64 pairs ``(edge id, support node)``, sorted by edge then node: the sparse ``Z_e``."""
        if not self.risky_edges:
            return np.zeros((2, 0), dtype=np.int64)
        ids = self.edge_between(np.array([r.u for r in self.risky_edges]), np.array([r.v for r in self.risky_edges]))
        counts = np.array([len(r.support_nodes) for r in self.risky_edges])
        pairs = np.stack([np.repeat(ids, counts),
                          np.concatenate([np.asarray(r.support_nodes, dtype=np.int64) for r in self.risky_edges])])
        return pairs[:, np.lexsort((pairs[1], pairs[0]))]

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
        """Sorted neighbour array of every node."""
        return tuple(np.flatnonzero(self.edge_id[i] >= 0) for i in range(self.num_nodes))

    @cached_property
    def degrees(self) -> np.ndarray:
        return (self.edge_id >= 0).sum(axis=1)

    def adjacency_matrix(self) -> np.ndarray:
        """SPEC's ``ADJ``: ``(n, n)`` nominal costs, :data:`NO_EDGE` where there is no edge."""
        adj = np.full((self.num_nodes, self.num_nodes), NO_EDGE)
        adj[self.edge_u, self.edge_v] = self.edge_cost
        adj[self.edge_v, self.edge_u] = self.edge_cost
        return adj

    def support_tensor(self) -> np.ndarray:
        """SPEC's ``SUP``: ``SUP[i, j, k]`` = cost of ``j-k`` while an agent supports from ``i``."""
        n = self.num_nodes
        sup = np.broadcast_to(self.adjacency_matrix(), (n, n, n)).copy()
        for e in np.flatnonzero(self.edge_risky):
            u, v = self.edge_u[e], self.edge_v[e]
            supporters = self.edge_support[e]
            sup[supporters, u, v] = self.edge_reduced_cost[e]
            sup[supporters, v, u] = self.edge_reduced_cost[e]
        return sup

    # ------------------------------------------------------------------ conversions
    def to_networkx(self):
        """An undirected ``networkx.Graph`` with edge attributes cost/risky/reduced_cost/support_nodes."""
        import networkx as nx

        g = nx.Graph(name=self.name, support_cost=self.support_cost,
                     starts=list(self.starts), goals=list(self.goals))
        g.add_nodes_from(range(self.num_nodes))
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
        """Inverse of :meth:`to_networkx`; graph attributes supply whatever is not given."""
        edges, risky = [], []
        for u, v, a in g.edges(data=True):
            edges.append({"u": u, "v": v, "cost": a.get("cost", 1.0)})
            if a.get("risky"):
                risky.append({"u": u, "v": v, "reduced_cost": a["reduced_cost"],
                              "support_nodes": list(a["support_nodes"])})
        return cls.from_dict({
            "num_nodes": g.number_of_nodes(),
            "edges": edges,
            "risky_edges": risky,
            "support_cost": g.graph.get("support_cost", 0.0) if support_cost is None else support_cost,
            "starts": list(g.graph["starts"] if starts is None else starts),
            "goals": list(g.graph["goals"] if goals is None else goals),
            "name": g.graph.get("name", "") if name is None else name,
        })


# ---------------------------------------------------------------------- validation
_INSTANCE_KEYS = {"num_nodes", "edges", "risky_edges", "support_cost", "starts", "goals", "name"}


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _node(x: Any, n: int, where: str) -> int:
    if not _is_int(x):
        raise InstanceError(f"{where}: node must be an integer, got {x!r}")
    if not 0 <= x < n:
        raise InstanceError(f"{where}: unknown node {x} (num_nodes is {n})")
    return int(x)


def _number(x: Any, where: str, *, positive: bool = False) -> float:
    if not _is_num(x) or not math.isfinite(float(x)):
        raise InstanceError(f"{where}: must be a finite number, got {x!r}")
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


def _parse(d: Any) -> Instance:
    if not isinstance(d, dict):
        raise InstanceError(f"instance: must be a JSON object, got {type(d).__name__}")
    if "num_nodes" not in d:
        raise InstanceError("num_nodes: missing")
    n = d["num_nodes"]
    if not _is_int(n) or n < 2:
        raise InstanceError(f"num_nodes: must be an integer >= 2, got {n!r}")
    n = int(n)

    edges: list[tuple[int, int, float]] = []
    index: dict[tuple[int, int], int] = {}
    for i, item in enumerate(_list(d, "edges")):
        where = f"edges[{i}]"
        item = _entry(item, where, ("u", "v", "cost"))
        u, v = _node(item["u"], n, f"{where}.u"), _node(item["v"], n, f"{where}.v")
        if u == v:
            raise InstanceError(f"{where}: self-loop at node {u}")
        key = (min(u, v), max(u, v))
        if key in index:
            raise InstanceError(f"{where}: duplicate edge {{{u}, {v}}} (already edges[{index[key]}])")
        index[key] = i
        edges.append((key[0], key[1], _number(item["cost"], f"{where}.cost", positive=True)))

    risky: list[RiskyEdge] = []
    seen_risky: dict[tuple[int, int], int] = {}
    if "risky_edges" in d and not isinstance(d["risky_edges"], list):
        raise InstanceError(f"risky_edges: must be a list, got {type(d['risky_edges']).__name__}")
    for i, item in enumerate(d.get("risky_edges", [])):
        where = f"risky_edges[{i}]"
        item = _entry(item, where, ("u", "v", "reduced_cost", "support_nodes"))
        u, v = _node(item["u"], n, f"{where}.u"), _node(item["v"], n, f"{where}.v")
        key = (min(u, v), max(u, v))
        if key not in index:
            raise InstanceError(f"{where}: {{{u}, {v}}} is not listed in edges")
        if key in seen_risky:
            raise InstanceError(f"{where}: duplicate risky edge {{{u}, {v}}} (already risky_edges[{seen_risky[key]}])")
        seen_risky[key] = i
        reduced = _number(item["reduced_cost"], f"{where}.reduced_cost")
        cost = edges[index[key]][2]
        if reduced > cost:
            raise InstanceError(f"{where}.reduced_cost: {reduced!r} exceeds the edge's cost {cost!r}")
        support = item["support_nodes"]
        if not isinstance(support, list) or not support:
            raise InstanceError(f"{where}.support_nodes: must be a non-empty list of nodes, got {support!r}")
        nodes = sorted({_node(z, n, f"{where}.support_nodes[{j}]") for j, z in enumerate(support)})
        risky.append(RiskyEdge(key[0], key[1], reduced, tuple(nodes)))

    support_cost = _number(d.get("support_cost", 0.0), "support_cost")
    starts, goals = _list(d, "starts"), _list(d, "goals")
    if not starts:
        raise InstanceError("starts: must list at least one agent")
    if len(starts) != len(goals):
        raise InstanceError(f"goals: {len(goals)} goals for {len(starts)} starts")
    starts_t = tuple(_node(x, n, f"starts[{k}]") for k, x in enumerate(starts))
    goals_t = tuple(_node(x, n, f"goals[{k}]") for k, x in enumerate(goals))

    name = d.get("name", "")
    if not isinstance(name, str):
        raise InstanceError(f"name: must be a string, got {name!r}")

    # Every plan worth keeping costs at most the naive plan (N shortest paths, each at most the
    # sum of all edge costs); sums far below float overflow keep every search's arithmetic exact.
    total = math.fsum(c for _, _, c in edges) * len(starts_t) + support_cost
    if not total <= MAX_TOTAL_COST:
        raise InstanceError(f"edges: costs too large: the agents times the sum of all edge costs is {total:.3g}, "
                            f"above the limit {MAX_TOTAL_COST:g} (team costs could overflow)")

    component = _components(n, edges)
    for k, (s, g) in enumerate(zip(starts_t, goals_t)):
        if component[s] != component[g]:
            raise InstanceError(f"goals[{k}]: node {g} is unreachable from starts[{k}] = {s}")

    meta = {k: v for k, v in d.items() if k not in _INSTANCE_KEYS}
    return Instance(n, tuple(edges), tuple(risky), support_cost, starts_t, goals_t, name, meta)


def _components(n: int, edges: list[tuple[int, int, float]]) -> list[int]:
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for u, v, _ in edges:
        parent[find(u)] = find(v)
    return [find(x) for x in range(n)]


# ---------------------------------------------------------------------- files
def load_instances(path: str | os.PathLike) -> list[Instance]:
    """Read a ``.json`` file (one instance) or a JSON Lines file (one per line).

    Errors are :class:`InstanceError` whose message starts with the path (and line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InstanceError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InstanceError(f"{path}: is a directory, not an instance file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InstanceError(f"{path}: cannot read ({exc})") from None

    stripped = text.strip()
    if not stripped:
        raise InstanceError(f"{path}: empty file")
    if path.suffix != ".jsonl":
        try:
            whole = json.loads(stripped)
        except json.JSONDecodeError as exc:
            if "\n" not in stripped:  # one line that is not JSON: report it as such
                raise InstanceError(f"{path}: invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
            whole = None  # several lines: try JSON Lines below
        if whole is not None:
            return [_load_one(whole, f"{path}")]
    instances = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InstanceError(f"{path} line {lineno}: invalid JSON ({exc.msg} at column {exc.colno})") from None
        instances.append(_load_one(d, f"{path} line {lineno}"))
    return instances


def _load_one(d: Any, where: str) -> Instance:
    try:
        return Instance.from_dict(d)
    except InstanceError as exc:
        raise InstanceError(f"{where}: {exc}") from None


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename, so readers never see half a file."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_instances(path: str | os.PathLike, instances: Iterable[Instance]) -> None:
    """Write instances atomically: JSON Lines for ``.jsonl``, else a single pretty JSON object."""
    instances = list(instances)
    if Path(path).suffix == ".jsonl":
        text = "".join(json.dumps(inst.to_dict()) + "\n" for inst in instances)
    else:
        if len(instances) != 1:
            raise ValueError(f"{path}: a .json file holds exactly one instance, got {len(instances)}")
        text = json.dumps(instances[0].to_dict(), indent=2) + "\n"
    atomic_write_text(path, text)
