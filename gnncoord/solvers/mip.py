"""``mip``: a time-expanded integer model of the whole team, solved by OR-Tools CP-SAT (anytime).

An anytime method (SPEC section 7): the best valid plan found by the time limit, a proved lower
bound, and ``optimal`` only when the two meet. The naive plan is the first incumbent, so a plan
always exists; CP-SAT's solutions are decoded, replayed and offered to the
:class:`~gnncoord.solvers.anytime.Incumbent` as they come (its trace records them).

The model, in brief: one integer flow per goal class over ``T`` time steps (moves, stays and supports),
reduced traversals covered by supporters on the edge's support nodes, every step moving someone until
everyone is done, and the baseline cost-to-go as the terminal term, so that the model's optimum (and
any dual bound CP-SAT proves) is a lower bound on the team's optimum at every horizon; the horizon
deepens until the bound is exact. Costs are scaled to integers (floored where they cannot be, so the
bound stays a proof). ``docs/mip_model.md`` states the model and proves each of these claims.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..dynamics import replay
from ..instance import Instance
from .anytime import Incumbent, validate_time_limit
from .base import SolveResult, walk_plan
from .clock import NO_DEADLINE, BudgetExceeded, Deadline
from .tables import goal_classes, goal_trees, nominal_shortest_paths, path_from_row

#: A model with more variables than this is not built.
MAX_VARIABLES = 2_000_000
#: Python-side cost of building one variable with its share of the constraints (measured: ~13 us).
BUILD_SECONDS_PER_VARIABLE = 15e-6
#: Largest power of ten tried for an exact integer scale.
MAX_SCALE_EXPONENT = 6
#: ``T_0 = ceil(FIRST_HORIZON_FACTOR * H) + 2`` (docs/mip_model.md).
FIRST_HORIZON_FACTOR = 1.5
#: The unit of mip's work limit: CP-SAT's deterministic time (about a second of one core's work each).
WORK_UNIT = "CP-SAT deterministic time"
#: CP-SAT parameters set on every solve (``cpsat_parameters`` overrides them). ``interleave_search``
#: runs CP-SAT's portfolio (LNS included) deterministically inside ``num_workers`` threads, so one
#: worker gets more than the lone default search; ``linearization_level = 2`` puts more of the model
#: into the LP. Chosen on 36 generated instances (10-30 nodes, 2-6 agents, 8 s): mean cost / optimum
#: 1.08 against 1.13 with CP-SAT's defaults.
DEFAULT_CPSAT_PARAMETERS: dict = {"interleave_search": True, "linearization_level": 2}
_INT_SLACK = 1e-12
_STAY, _SUP, _NOM, _RED = 0, 1, 2, 3


def _near_int(x: float) -> bool:
    return abs(x - round(x)) <= _INT_SLACK * max(1.0, abs(x))


def integer_scale(values) -> tuple[int, bool]:
    """Smallest ``10^k`` (``k <= 6``) making every value integral, and whether one exists."""
    values = [float(v) for v in values]
    for k in range(MAX_SCALE_EXPONENT + 1):
        if all(_near_int(v * 10**k) for v in values):
            return 10**k, True
    return 10**MAX_SCALE_EXPONENT, False


def _scaled(value: float, scale: int) -> int:
    """``value * scale`` rounded when (nearly) integral, else floored: never above the true value."""
    x = float(value) * scale
    return int(round(x)) if _near_int(x) else math.floor(x)


@dataclass
class _StepActions:
    """The action variables of one goal class in one step: index rows, and the variables by the node they
    leave and the node they reach (the next step's inflow)."""

    rows: list = field(default_factory=list)
    out: dict = field(default_factory=dict)
    arrive: dict = field(default_factory=dict)


class _Tables:
    """Per-instance data: integer costs, distances, classes; independent of the horizon."""

    def __init__(self, inst: Instance, clock: Deadline = NO_DEADLINE):
        self.inst = inst
        n = self.n = inst.num_nodes
        N = self.N = inst.num_agents
        risky = {(r.u, r.v): r for r in inst.risky_edges}
        self.eu = [u for u, _, _ in inst.edges]
        self.ev = [v for _, v, _ in inst.edges]
        self.c = [float(c) for _, _, c in inst.edges]
        self.cr = list(self.c)
        self.zs: list[tuple[int, ...]] = [() for _ in inst.edges]
        for i, (u, v, c) in enumerate(inst.edges):
            r = risky.get((u, v))
            if r is not None and N >= 2 and r.reduced_cost < c:
                self.cr[i], self.zs[i] = float(r.reduced_cost), tuple(sorted(set(r.support_nodes)))
        self.cs = float(inst.support_cost)
        self.scale, self.exact = integer_scale([*self.c, *self.cr, self.cs])
        s = self.scale
        self.cn_int = [_scaled(c, s) for c in self.c]
        self.cr_int = [_scaled(c, s) for c in self.cr]
        self.cs_int = _scaled(self.cs, s)
        share = self.cs_int // (N - 1) if N > 1 else 0
        # an edge is useful when support can make it cheaper, in the integer model too
        self.useful = [bool(self.zs[i]) and self.cr_int[i] < self.cn_int[i] for i in range(len(self.c))]
        self.w_int = [min(self.cn_int[i], self.cr_int[i] + share) if self.useful[i] else self.cn_int[i]
                      for i in range(len(self.c))]
        self.w_min = min(self.w_int) if self.w_int else 0
        self.support_nodes = sorted({z for i, zs in enumerate(self.zs) if self.useful[i] for z in zs})
        self.arcs = [(self.eu[i], self.ev[i], i) for i in range(len(self.c))] + \
                    [(self.ev[i], self.eu[i], i) for i in range(len(self.c))]

        self.classes = goal_classes(inst)
        goals = [inst.goals[cls[0]] for cls in self.classes]
        starts = sorted(set(inst.starts))
        sources = sorted(set(goals) | set(starts))
        dist, pred = nominal_shortest_paths(inst, np.asarray(self.w_int, dtype=np.float64), sources=sources,
                                            deadline=clock)
        row = {s: i for i, s in enumerate(sources)}
        self.h = [dist[row[g]] for g in goals]  # integer-valued floats (inf: unreachable)
        self.lb0 = float(sum(self.h[ci][inst.starts[k]] for ci, cls in enumerate(self.classes) for k in cls))
        self.class_size = [len(cls) for cls in self.classes]
        self.goal = goals
        self.agent_class = [0] * N
        for ci, cls in enumerate(self.classes):
            for k in cls:
                self.agent_class[k] = ci
        # per class: a(v) = min_s d_w(s, v) - h(s) over its starts
        self.a, self.start_count = [], []
        for ci, cls in enumerate(self.classes):
            clock.check()
            ss = sorted({inst.starts[k] for k in cls})
            self.a.append(np.min([dist[row[s]] - self.h[ci][s] for s in ss], axis=0))
            counts: dict[int, int] = {}
            for k in cls:
                counts[inst.starts[k]] = counts.get(inst.starts[k], 0) + 1
            self.start_count.append(counts)
        # T_0 = ceil(FIRST_HORIZON_FACTOR * H) + 2, H the largest hop count of an agent's w-shortest path
        longest = 0
        for k in range(N):
            if not k % 256:
                clock.check()
            ci, s = self.agent_class[k], inst.starts[k]
            g = self.goal[ci]
            steps, x = 0, s
            while x != g and x >= 0:
                x = int(pred[row[g], x])  # predecessors towards the goal on the undirected graph
                steps += 1
            longest = max(longest, steps)
        self.t0 = math.ceil(FIRST_HORIZON_FACTOR * longest) + 2
        # S - 1: joint states up to permuting a class, the longest optimal plan without cycles
        states = 1
        for size in self.class_size:
            states *= math.comb(n + size - 1, size)
        self.t_states = states - 1
        # Nominal distances to the goals only (undirected: a row from g gives every d(x, g)): k x n.
        trees = goal_trees(inst, clock)
        self.nom_sources = trees.goals.tolist()
        self.nom_row = {g: i for i, g in enumerate(self.nom_sources)}
        self.nom_dist, self.nom_pred = trees.dist, trees.pred

    def t_exact(self, ub: float) -> float:
        """A horizon at which the model's optimum is the true optimum (docs/mip_model.md)."""
        t_w = math.ceil(ub * self.scale * (1 + 1e-12) / self.w_min) if self.w_min > 0 else math.inf
        return min(t_w, self.t_states)


class _Model:
    """One CP-SAT model at horizon ``T``, with what decoding and hinting need."""

    def __init__(self, tab: _Tables, T: int, ub: float, forced: bool):
        self.tab, self.T, self.ub, self.forced = tab, T, ub, forced
        self.var: dict[tuple, object] = {}  # (class, t, kind, u, v) -> variable
        self.steps: list[list[tuple]] = []  # [t][class] -> (index, kind, u, v, e) arrays
        self.done: list = []  # [t] -> Boolean variable or None (cannot be done at t)
        self.cp = None
        self.estimate: int | None = None  # estimated number of variables

    # ------------------------------------------------------------------ building
    def build(self, deadline: float) -> str | None:
        """Build the model (docs/mip_model.md); the reason when it is not built (size, time)."""
        # imported on use: solve_mip loads OR-Tools once, outside the limit; cached here
        from ortools.sat.python import cp_model

        tab, T = self.tab, self.T
        pruned = self._reachable_arcs(deadline)
        if pruned is None:
            return "time"
        arcs, hops = pruned
        self.estimate = self._estimated_variables(arcs, hops)
        if self.estimate > MAX_VARIABLES:
            return "size"
        if self.estimate * BUILD_SECONDS_PER_VARIABLE > 0.5 * (deadline - time.perf_counter()):
            return "time"  # it would leave CP-SAT too little of the limit to be of use

        self.cp = cp_model.CpModel()
        self._objective: tuple[list, list] = ([], [])  # variables and their coefficients
        inflow: list[dict] = [{v: c for v, c in tab.start_count[ci].items()} for ci in range(len(tab.classes))]
        prev_done = None
        for t in range(T):
            if time.perf_counter() > deadline:
                return "time"
            step = self._add_step(t, arcs, hops, inflow, prev_done, deadline)
            if step is None:
                return "time"
            inflow, prev_done = step
        self._add_objective(inflow)
        proto = self.cp.proto
        self.num_variables, self.num_constraints = len(proto.variables), len(proto.constraints)
        return None

    def _reachable_arcs(self, deadline: float) -> tuple[list, list] | None:
        """Per goal class, the arcs ``(u, v, e, hop(u))`` the incumbent's cost leaves room for (pruning by
        the incumbent) and the hop counts from the class's starts over them; None once ``deadline`` passes."""
        tab = self.tab
        slack = self.ub * tab.scale - tab.lb0
        slack += 1e-9 * max(1.0, abs(self.ub * tab.scale)) + 1e-6  # pruning may only be looser
        arcs, hops = [], []
        for ci in range(len(tab.classes)):  # a pass over the arcs per goal class: hundreds on a big team
            if time.perf_counter() > deadline:
                return None
            a, h = tab.a[ci], tab.h[ci]
            ok = (a + h <= slack) & np.isfinite(h)
            allowed = [(u, v, e) for u, v, e in tab.arcs if ok[u] and ok[v] and a[u] + tab.w_int[e] + h[v] <= slack]
            hop = _bfs(tab.n, allowed, tab.start_count[ci])
            hops.append(hop)
            arcs.append([(u, v, e, hop[u]) for u, v, e in allowed if hop[u] < math.inf])
        return arcs, hops

    def _estimated_variables(self, arcs: list, hops: list) -> int:
        """The number of variables the model at horizon ``T`` would have (stays, supports, moves, reduced moves)."""
        tab, T = self.tab, self.T
        estimate = 0
        for ci in range(len(tab.classes)):
            hop = hops[ci]
            groups = [hop, hop[tab.support_nodes], [x[3] for x in arcs[ci]], [x[3] for x in arcs[ci] if tab.useful[x[2]]]]
            for values in groups:
                if len(values):
                    estimate += int(np.clip(T - np.asarray(values, dtype=np.float64), 0, None).sum())
        return estimate

    def _new_action(self, ci: int, t: int, kind: int, u: int, v: int, e: int, coef: int, step: _StepActions):
        """One action variable: ``kind`` agents of class ``ci`` from ``u`` to ``v`` (edge ``e``) in step ``t``."""
        var = self.cp.new_int_var(0, self.tab.class_size[ci], "")
        step.rows.append((var.index, kind, u, v, e))
        self.var[(ci, t, kind, u, v)] = var
        step.out.setdefault(u, []).append(var)
        step.arrive.setdefault(v, []).append(var)
        if coef:
            self._objective[0].append(var)
            self._objective[1].append(coef)
        return var

    def _add_step(self, t: int, arcs: list, hops: list, inflow: list[dict], prev_done, deadline: float):
        """Step ``t``'s actions, conservation, support cover and done / non-empty rules: the next inflow
        and ``done[t]``, or None once ``deadline`` passes."""
        # imported on use: solve_mip loads OR-Tools once, outside the limit; cached here
        from ortools.sat.python import cp_model

        tab, model, total = self.tab, self.cp, cp_model.LinearExpr.sum
        classes = range(len(tab.classes))
        last = t == self.T - 1
        sup_here = {z for z in tab.support_nodes for ci in classes if hops[ci][z] <= t}
        moves, red_by_edge, sup_by_node, tables = [], {}, {}, []
        next_inflow: list[dict] = []
        for ci in classes:
            if time.perf_counter() > deadline:
                return None
            hop, h = hops[ci], tab.h[ci]
            step = _StepActions()
            for u in np.flatnonzero(hop <= t).tolist():
                term = int(h[u]) if last else 0
                self._new_action(ci, t, _STAY, u, u, -1, term, step)
                if u in sup_here:
                    sup_by_node.setdefault(u, []).append(self._new_action(ci, t, _SUP, u, u, -1, tab.cs_int + term, step))
            for u, v, e, hu in arcs[ci]:
                if hu > t:
                    continue
                term = int(h[v]) if last else 0
                moves.append(self._new_action(ci, t, _NOM, u, v, e, tab.cn_int[e] + term, step))
                if tab.useful[e] and any(z in sup_here for z in tab.zs[e]):
                    var = self._new_action(ci, t, _RED, u, v, e, tab.cr_int[e] + term, step)
                    moves.append(var)
                    red_by_edge.setdefault(e, []).append(var)
            # conservation: what stands on u at time t leaves u (move, stay or support) in step t
            if inflow[ci].keys() != step.out.keys():
                raise AssertionError(f"mip: class {ci} at time {t}: nodes reached and nodes with actions differ")
            for u, src in inflow[ci].items():
                model.add(total(step.out[u]) == (src if isinstance(src, int) else total(src)))
            tables.append(tuple(np.array([r[j] for r in step.rows], dtype=np.int64) for j in range(5)))
            next_inflow.append(step.arrive)
        for e, reds in red_by_edge.items():
            sups = [var for z in tab.zs[e] for var in sup_by_node.get(z, [])]
            model.add(total(reds) <= (tab.N - 1) * total(sups))
        # done[t]: everyone on its goal and staying there (monotone); otherwise someone moves
        stays = [self.var.get((ci, t, _STAY, tab.goal[ci], tab.goal[ci])) for ci in classes]
        if all(s is not None for s in stays):
            done = model.new_bool_var("")
            for ci, s in zip(classes, stays):
                model.add(s == tab.class_size[ci]).only_enforce_if(done)
            model.add(total(moves) >= 1).only_enforce_if(~done)
            if prev_done is not None:
                model.add_implication(prev_done, done)
        else:
            if prev_done is not None:
                raise AssertionError("mip: a goal was reachable before this step but is not now")
            done = None
            model.add(total(moves) >= 1)
        self.done.append(done)
        self.steps.append(tables)
        return next_inflow, done

    def _add_objective(self, inflow: list[dict]) -> None:
        """The forced final positions (exact horizons), the objective and the baseline-bound cut."""
        # imported on use: solve_mip loads OR-Tools once, outside the limit; cached here
        from ortools.sat.python import cp_model

        tab, model, total = self.tab, self.cp, cp_model.LinearExpr.sum
        if self.forced:
            for ci in range(len(tab.classes)):
                for v, src in inflow[ci].items():
                    model.add(total(src) == (tab.class_size[ci] if v == tab.goal[ci] else 0))
        objective = cp_model.LinearExpr.weighted_sum(*self._objective)
        # redundant but valid (h is consistent): every solution costs at least the baseline bound
        model.add(objective >= math.ceil(tab.lb0 - 1e-6))
        model.minimize(objective)

    # ------------------------------------------------------------------ plans <-> flows
    def hint(self, plan) -> None:
        """Hint the flows of ``plan`` (its first ``T`` steps, then everyone stays on its goal)."""
        tab, inst, n = self.tab, self.tab.inst, self.tab.n
        positions = replay(inst, plan).positions
        values: dict[int, int] = {}

        def bump(key):
            var = self.var.get(key)
            if var is not None:
                values[var.index] = values.get(var.index, 0) + 1
                return True
            return False

        for t in range(self.T):
            if t < len(plan):
                pos, actions = positions[t], plan[t]
                supporters = {int(pos[k]) for k in range(tab.N) if actions[k] == n}
                for k in range(tab.N):
                    ci, u, a = tab.agent_class[k], int(pos[k]), int(actions[k])
                    if a == n:
                        bump((ci, t, _SUP, u, u)) or bump((ci, t, _STAY, u, u))
                    elif a == u:
                        bump((ci, t, _STAY, u, u))
                    else:
                        e = int(inst.edge_between(u, a))
                        red = tab.useful[e] and any(z in supporters for z in tab.zs[e])
                        (red and bump((ci, t, _RED, u, a))) or bump((ci, t, _NOM, u, a))
            else:
                for ci in range(len(tab.classes)):
                    g = tab.goal[ci]
                    for _ in range(tab.class_size[ci]):
                        bump((ci, t, _STAY, g, g))
            if self.done[t] is not None:
                self.cp.add_hint(self.done[t], t >= len(plan))
        for var in self.var.values():
            self.cp.add_hint(var, values.get(var.index, 0))

    def decode(self, solution: np.ndarray) -> tuple[list[list[int]], float]:
        """The plan of a solution (docs/mip_model.md) and the cost its flows predict."""
        tab, inst, n = self.tab, self.tab.inst, self.tab.n
        pos = list(inst.starts)
        plan: list[list[int]] = []
        predicted = 0.0
        for t in range(self.T):
            done = self.done[t]
            if done is not None and solution[done.index]:
                break
            actions = list(pos)
            supporters: set[int] = set()
            moves = []
            for ci, (index, kind, uu, vv, ee) in enumerate(self.steps[t]):
                values = solution[index]
                active = np.flatnonzero((values > 0) & (kind != _STAY))
                if not active.size:
                    continue
                standing: dict[int, list[int]] = {}
                for k in tab.classes[ci]:
                    standing.setdefault(pos[k], []).append(k)
                for j in active.tolist():
                    u, count = int(uu[j]), int(values[j])
                    here = standing.get(u, [])
                    if len(here) < count:
                        raise AssertionError(f"mip: step {t} sends {count} agents of class {ci} from {u}, "
                                             f"{len(here)} stand there")
                    for _ in range(count):
                        k = here.pop()
                        if kind[j] == _SUP:
                            actions[k] = n
                            supporters.add(u)
                            predicted += tab.cs
                        else:
                            actions[k] = int(vv[j])
                            moves.append((int(ee[j]), kind[j] == _RED))
            for e, red in moves:
                supported = tab.useful[e] and any(z in supporters for z in tab.zs[e])
                if red and not supported:
                    raise AssertionError(f"mip: step {t} has a reduced traversal of edge {e} without a supporter")
                predicted += tab.cr[e] if supported else tab.c[e]
            plan.append(actions)
            pos = [p if a == n else a for p, a in zip(pos, actions)]
        paths = []
        for k, g in enumerate(inst.goals):
            r = tab.nom_row[g]
            paths.append(path_from_row(tab.nom_pred[r], g, pos[k])[::-1] if pos[k] != g else [g])
            predicted += float(tab.nom_dist[r, pos[k]])
        if any(len(p) > 1 for p in paths):
            plan += walk_plan(paths)
        return plan, predicted


def _bfs(n: int, arcs, sources) -> np.ndarray:
    """Hop distances from ``sources`` over directed ``arcs`` ``(u, v, e)`` (inf: unreached)."""
    succ: list[list[int]] = [[] for _ in range(n)]
    for u, v, _ in arcs:
        succ[u].append(v)
    hop = np.full(n, math.inf)
    frontier = list(sources)
    hop[frontier] = 0
    depth = 0
    while frontier:
        depth += 1
        nxt = []
        for u in frontier:
            for v in succ[u]:
                if hop[v] == math.inf:
                    hop[v] = depth
                    nxt.append(v)
        frontier = nxt
    return hop


def _tidy(inst: Instance, plan: list[list[int]]) -> list[list[int]]:
    """``plan`` without steps in which nobody moves and without joint-state cycles (cost never rises)."""
    positions = replay(inst, plan).positions
    states = [tuple(positions[0].tolist())]
    seen = {states[0]: 0}
    out: list[list[int]] = []
    for t, step in enumerate(plan):
        nxt = tuple(positions[t + 1].tolist())
        if nxt == states[-1]:
            continue
        if nxt in seen:
            i = seen[nxt]
            for s in states[i + 1:]:
                del seen[s]
            del states[i + 1:], out[i:]
            continue
        seen[nxt] = len(states)
        states.append(nxt)
        out.append(step)
    return out


def _make_callback(cp_model, model: _Model, incumbent: Incumbent, errors: list):
    class _OnSolution(cp_model.CpSolverSolutionCallback):
        """Decode every improving solution and offer it to the incumbent."""

        def __init__(self):
            super().__init__()
            self.solutions = 0

        def on_solution_callback(self):
            self.solutions += 1
            try:
                solution = np.asarray(self.response_proto.solution, dtype=np.int64)
                _offer(model, incumbent, solution)
            except Exception as exc:  # surfaced after the solve: CP-SAT's thread must not die
                errors.append(exc)
                self.stop_search()

    return _OnSolution()


def _offer(model: _Model, incumbent: Incumbent, solution: np.ndarray) -> bool:
    """Decode ``solution``, check its replay against the predicted cost, offer the tidied plan."""
    inst = model.tab.inst
    plan, predicted = model.decode(solution)
    rep = replay(inst, plan)
    if not rep.reached or not math.isclose(rep.cost, predicted, rel_tol=1e-9, abs_tol=1e-9):
        raise AssertionError(f"mip: decoded plan replays to {rep.cost} (reached: {rep.reached}), "
                             f"its flows predict {predicted}")
    return incumbent.offer(_tidy(inst, plan))


def solve_mip(inst: Instance, *, time_limit: float | None = None, seed: int = 0, workers: int = 1,
              horizon: int | None = None, deepen: bool = True, cpsat_parameters: dict | None = None,
              work_limit: float | None = None, **_ignored) -> SolveResult:
    """Best plan of the time-expanded CP-SAT model within ``time_limit`` and ``work_limit`` units of CP-SAT's
    deterministic time, summed over the horizons (docs/mip_model.md).

    ``horizon`` overrides the first horizon ``T_0``; ``deepen=False`` solves that one model only.
    Raises :class:`~gnncoord.solvers.base.BudgetExceeded` only when no plan was found at all.
    """
    validate_time_limit(time_limit)
    imported = time.perf_counter()
    from ortools.sat.python import cp_model  # outside the limit (SPEC section 7): about a second the first time

    stats: dict = {"solves": [], "import_s": round(time.perf_counter() - imported, 4)}
    incumbent = Incumbent(inst, "mip", time_limit, work_limit=work_limit, work_unit=WORK_UNIT)
    # CP-SAT's shutdown and decoding (the incumbent's deadline keeps more back); none without a wall clock
    margin = 0.02 + 0.005 * incumbent.time_limit if incumbent.timed() else 0.0
    incumbent.offer_naive()
    if incumbent.solved():
        stats["status"] = "naive meets the baseline bound"
        return incumbent.result(stats)

    build_started = time.perf_counter()
    try:
        tab = _Tables(inst, incumbent.clock)
    except BudgetExceeded as exc:  # a big team's distance tables outlasted the limit: the naive plan stands
        stats["status"] = f"no model ({exc})"
        return incumbent.result(stats)
    # a big team's state count has thousands of digits, beyond what json writes as an integer
    t_states = tab.t_states if tab.t_states < 2**63 else f"~10^{int(tab.t_states.bit_length() * math.log10(2))}"
    stats.update(scale=tab.scale, scale_exact=tab.exact, t_states=t_states, w_min=tab.w_min / tab.scale)
    build_s = time.perf_counter() - build_started
    T = max(1, int(horizon)) if horizon is not None else tab.t0
    errors: list = []
    while not incumbent.solved():
        ub = incumbent.cost
        target = tab.t_exact(ub)
        T = int(min(T, target))
        forced = T >= tab.t_states
        record = {"horizon": T, "forced": forced, "ub": ub}
        stats["solves"].append(record)
        deadline = incumbent.deadline - margin
        if deadline - time.perf_counter() < 0.01:
            record["status"] = "no time left"
            break
        started = time.perf_counter()
        model = _Model(tab, T, ub, forced)
        why = model.build(deadline - 0.01)
        if why is None:
            model.hint(incumbent.plan)
        record["build_s"] = time.perf_counter() - started
        build_s += record["build_s"]
        if why is not None:
            record.update(status=f"not built ({why})", estimated_variables=model.estimate)
            break
        record.update(variables=model.num_variables, constraints=model.num_constraints)
        left = deadline - time.perf_counter()
        if left < 0.01 or incumbent.work_left() <= 0:
            record["status"] = "no time left" if left < 0.01 else "no work left"
            break
        solver = cp_model.CpSolver()
        if math.isfinite(left):
            solver.parameters.max_time_in_seconds = left
            record["cpsat_limit_s"] = left
        if incumbent.work_limit is not None:
            solver.parameters.max_deterministic_time = incumbent.work_left()
        solver.parameters.num_workers = max(1, int(workers))
        solver.parameters.random_seed = int(seed)
        for key, value in {**DEFAULT_CPSAT_PARAMETERS, **(cpsat_parameters or {})}.items():
            setattr(solver.parameters, key, value)
        callback = _make_callback(cp_model, model, incumbent, errors)
        started = time.perf_counter()
        status = solver.solve(model.cp, callback)
        if errors:
            raise errors[0]
        name = solver.status_name(status)
        incumbent.spend(solver.response_proto.deterministic_time)
        record.update(status=name, solve_s=time.perf_counter() - started, solutions=callback.solutions,
                      deterministic_time=solver.response_proto.deterministic_time)
        if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
            bound = min(solver.best_objective_bound / tab.scale, ub)
            record["bound"] = bound
            incumbent.raise_bound(bound)
        elif status == cp_model.INFEASIBLE:
            raise AssertionError(f"mip: the model at horizon {T} is infeasible, yet the hinted plan fits it")
        if status != cp_model.OPTIMAL or not deepen or T >= target:
            break
        T *= 2
    last = stats["solves"][-1] if stats["solves"] else {}
    bounds = [r["bound"] for r in stats["solves"] if "bound" in r]
    stats.update(horizons=[r["horizon"] for r in stats["solves"]], status=last.get("status"),
                 variables=last.get("variables"), constraints=last.get("constraints"),
                 cpsat_bound=max(bounds) if bounds else None, build_s=build_s)
    return incumbent.result(stats)
