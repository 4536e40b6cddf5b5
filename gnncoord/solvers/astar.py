"""The fast exact solver: A* over implicit joint states with provably safe macro steps and symmetry.

Search space
------------
A node of the search is a joint position, generated on the fly from its parent; the joint graph is
never built. Agents that share a goal are interchangeable for the whole remaining problem (the
step rule never looks at who an agent is, only where it stands, and the objective only at where
each agent ends), whatever their starts, so the positions of one goal class are kept as a sorted
tuple: the team is a multiset of positions per goal class (``symmetry=False`` keeps agents apart).

Step restriction (``prune=True``, the default)
---------------------------------------------
Instead of the ``prod(deg + 2)`` joint actions of a state, only these *canonical steps* are
generated; every plan can be rewritten into canonical steps without raising its cost, so the
optimum over canonical steps is the true optimum.

* ``c' = 0``: **one agent moves**, the others stand still, and the move along ``e`` costs ``c~_e``
  when any other agent stands on ``Z_e`` (it supports, for free), else ``c_e``.
  *Proof.* Take any joint step with movers ``M`` and supporters ``S``. Perform the moves of ``M``
  one at a time, each in its own step, with the agents of ``S`` supporting in every one of them.
  Supporters never move, so each mover sees at least the supporters it saw in the original step
  and pays at most what it paid there; support is free, stays are free, and the final positions
  are the same. Repeating this for every step of an optimal plan gives an optimal canonical plan.

* ``c' > 0``: either **one agent moves unsupported** (cost ``c_e``, nobody supports), or a
  **supported step**: exactly one supporter and one or more movers, each along a risky edge with
  ``c~_e < c_e`` that has the supporter's node in ``Z_e``, cost ``c' + sum c~_e``.
  *Proof.* In a joint step, split the movers into covered ones ``M_c`` (some supporter stands on
  their ``Z_e``) and uncovered ones ``M_u``; a covered move with ``c~_e = c_e`` counts as uncovered.
  Each uncovered move can be done alone in a step of its own at the same cost ``c_e``; movers do
  not support, so this changes nobody else's cost. If ``M_c`` is empty the supporters paid ``c'``
  for nothing and the step is dropped. Otherwise assign each covered mover to one supporter that
  covers it and drop the supporters left without movers (saving ``c'`` each); then give each
  remaining supporter a step of its own in which it supports and its movers move. Supporters never
  move, so every mover is still covered, and the cost ``c' |S| + sum c~_e`` is unchanged; final
  positions are the same. (Splitting the movers of *one* supporter apart is *not* safe: every
  extra step makes that supporter pay ``c'`` again.)

Decomposed supported steps (``decompose=True``, ``c' > 0``)
----------------------------------------------------------
A supported step with ``m`` candidate movers has up to ``prod (options + 1)`` outcomes, all generated
at once by the plain rule: with a few dozen agents next to one supporter that is millions. With
``decompose`` the step is built one decision at a time (operator decomposition, Standley 2010):
choosing the supporter (cost ``c'``) enters an *intermediate* state ``(positions, supporter, next
slot, movers so far)``; each of its successors moves one later slot along an edge the supporter
covers (cost ``c~_e``), and ``commit`` (cost 0, only after a move) ends the step in the canonical
state. Every subset of movers with every choice of their edges is reached by exactly one
sequence, in slot order, so the committed-to-committed costs are exactly the supported steps above
and the optimum is unchanged. An intermediate state with ``m`` movers so far gets
``h(positions) - c' (N - 1 - m) / (N - 1)``: the supporter's ``c'`` is charged on entry and paid
back to ``h`` at ``c' / (N - 1)`` per mover, which keeps ``h`` consistent on every part-step
(a move lowers ``h(positions)`` by at most ``w_e <= c~_e + c' / (N - 1)``).

Heuristic
---------
``h = sum_k d_w(v_k, g_k)``, each agent's shortest-path distance to its goal with every risky edge
weighted ``w_e = min(c_e, c~_e + c' / (N - 1))`` (``c_e`` when ``N = 1``). *Admissible and
consistent:* a step's cost is at least the sum of ``w_e`` over its movers, because an unsupported
mover pays ``c_e >= w_e`` and a supported step with ``|S| >= 1`` supporters has at most ``N - 1``
movers, so ``c' |S| >= (number of movers) c' / (N - 1)``; and ``d_w`` obeys the triangle
inequality along every edge. Hence ``h(s) <= cost(s -> s') + h(s')`` for any joint step, and
``h = 0`` at the goal. Distances come from one Dijkstra per goal class.

Ties between equal ``f = g + h`` go to the smaller ``h`` (deeper node). Costs are floats: a state
is closed when first popped and never reopened, which is exact for a consistent heuristic up to
rounding, and ``finish`` replays the plan and checks the claimed cost.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from bisect import insort
from dataclasses import dataclass

from ..instance import Instance
from .base import PROOF_TOLERANCE, SolveResult, finish, walk_plan
from .bounds import DETOUR_SHARE, agent_heuristics, baseline_lower_bound, detour_bound, separation_bound
from .clock import NO_DEADLINE, BudgetExceeded, Deadline
from .naive import agent_paths
from .tables import goal_classes

DEFAULT_MEMORY_BUDGET = 4 * 2**30
#: Estimated bytes held per search entry, from CPython object sizes and checked against the peak
#: RSS of a 2.1-million-state search (6 agents, 50 nodes: 660 MiB over the interpreter's baseline,
#: ~315 B per state): a ``best_g`` entry (dict slot, state tuple of 56 + 8 N bytes, boxed float),
#: a heap entry (5-tuple, two boxed floats, list slot) and a ``closed`` entry (dict slot, 2-tuple).
BYTES_PER_STATE = 130
BYTES_PER_AGENT = 8
BYTES_PER_HEAP_ENTRY = 140
BYTES_PER_CLOSED = 110
#: Memory budgets are checked whenever this many more states have been generated (and every 256 pops);
#: the clock at every expansion.
_CHECK_GENERATED = 2048
#: The clock is also checked every this many agents within one expansion (power of two): on a team of
#: thousands one expansion generates thousands of states of thousands of positions each.
_CHECK_AGENTS = 64
#: Estimated bytes per entry of the per-goal-class successor tables (a 5-tuple and a boxed float), and
#: seconds to build one, optimistic (~1 us on the dev box): tables that cannot be built in the time left
#: are refused before millions of tuples are allocated (a team with hundreds of goals on a big graph).
BYTES_PER_MOVE_ENTRY = 112
SECONDS_PER_MOVE_ENTRY = 0.5e-6
#: Seconds per agent position written into a successor state (a list copy and a tuple; optimistic,
#: ~6 ns on the dev box): an expansion of N agents writes (sum of degrees) x N of them.
SECONDS_PER_POSITION = 3e-9
#: Seconds to free one stored state when the search ends (its tuple, its dict and heap entries), plus per
#: agent in it: ~1 us at 128 agents on the dev box under load, ~0.65 us at 8 agents with 1.5 heap entries per
#: state (2.6 million states of 100 x 8 took 1.7 s). A search under a clock stops early enough to free what it
#: holds within the limit (at 2,000 x 128, freeing took 0.07-0.2 s after focal's deadline).
FREE_SECONDS_PER_STATE = 6e-7
FREE_SECONDS_PER_STATE_AGENT = 6e-9
#: Seconds to free one entry of the successor tables when the search ends (~0.2 us: 700,000 entries of
#: 2,000 x 128's tables took 0.145 s).
FREE_SECONDS_PER_MOVE_ENTRY = 0.25e-6


class SearchModel:
    """Per-instance tables and the successor generators of the search.

    ``clock`` bounds building the distance tables (one Dijkstra per goal class: thousands on a big team);
    a model whose successor tables cannot be built in the time left is refused at once.
    """

    def __init__(self, inst: Instance, symmetry: bool, prune: bool, heuristic_cache: dict | None = None,
                 clock: Deadline = NO_DEADLINE, decompose: bool = False):
        self.inst = inst
        n = self.n = inst.num_nodes
        self.classes = goal_classes(inst, symmetry)
        self.prune = prune
        self._refuse_slow_tables(clock, clock.what)
        self.slot_agent = [k for cls in self.classes for k in cls]  # canonical slot -> agent
        self.blocks = []
        lo = 0
        for cls in self.classes:
            self.blocks.append((lo, lo + len(cls)))
            lo += len(cls)
        per_agent = agent_heuristics(inst, heuristic_cache, clock)
        self.slot_h = [per_agent[k] for k in self.slot_agent]
        self.slot_class = [b for b, (lo, hi) in enumerate(self.blocks) for _ in range(lo, hi)]
        self.support_cost = inst.support_cost

        risky = {(r.u, r.v): r for r in inst.risky_edges}
        # Per node: (target, nominal, reduced, support nodes Z_e); an empty set = support cannot
        # help. Sets, not bitmasks over node ids: those would take n / 8 bytes each on big graphs.
        self.moves: list[list[tuple[int, float, float, frozenset]]] = [[] for _ in range(n)]
        none: frozenset = frozenset()
        for u, v, c in inst.edges:
            r = risky.get((u, v))
            if r is not None and r.reduced_cost < c:
                cr, zs = r.reduced_cost, frozenset(r.support_nodes)
            else:
                cr, zs = c, none
            self.moves[u].append((v, c, cr, zs))
            self.moves[v].append((u, c, cr, zs))
        if self.support_cost > 0:
            self.risky_moves = [[(j, cr, zs) for j, _, cr, zs in self.moves[v] if zs]
                                for v in range(n)]
        # Decomposed supported steps (module docstring): per node, support node -> the moves it covers.
        self.decompose = decompose and prune and self.support_cost > 0 and inst.num_agents >= 2
        if self.decompose:
            self.covered_moves: list[dict[int, tuple[tuple[int, float], ...]]] = []
            for v in range(n):
                by_support: dict[int, list[tuple[int, float]]] = {}
                for j, cr, zs in self.risky_moves[v]:
                    for z in zs:
                        by_support.setdefault(z, []).append((j, cr))
                self.covered_moves.append({z: tuple(options) for z, options in by_support.items()})
        if not prune:  # look-ups of the plain step rule, for the unpruned search only
            self.edge_cost, self.support_nodes = {}, {}
            for u, v, c in inst.edges:
                self.edge_cost[(u, v)] = self.edge_cost[(v, u)] = c
            for (u, v), r in risky.items():
                self.support_nodes[(u, v)] = self.support_nodes[(v, u)] = (frozenset(r.support_nodes),
                                                                           r.reduced_cost)

    # ------------------------------------------------------------------ states
    def canonical(self, positions) -> tuple[int, ...]:
        """Slot-ordered positions with each goal class sorted."""
        out: list[int] = []
        for lo, hi in self.blocks:
            out += sorted(positions[lo:hi])
        return tuple(out)

    def start_state(self) -> tuple[int, ...]:
        return self.canonical([self.inst.starts[k] for k in self.slot_agent])

    def goal_state(self) -> tuple[int, ...]:
        return self.canonical([self.inst.goals[k] for k in self.slot_agent])

    def h(self, state) -> float:
        slot_h = self.slot_h
        return sum(slot_h[i][v] for i, v in enumerate(state))

    # ------------------------------------------------------------------ successors
    def _table_entries(self) -> int:
        """Entries of the ``c' = 0`` successor tables: every move of every node, per goal class."""
        return len(self.classes) * 2 * self.inst.num_edges if self.prune and self.inst.support_cost == 0 else 0

    def _refuse_slow_tables(self, clock: Deadline, what: str) -> None:
        if self._table_entries() * SECONDS_PER_MOVE_ENTRY > clock.remaining():
            raise BudgetExceeded(f"{what}: time budget exceeded: the successor tables of {len(self.classes):,} goal "
                                 f"classes take longer to build than the time left")

    def successor_function(self, clock: Deadline = NO_DEADLINE, memory_budget: float = math.inf,
                           what: str = "astar"):
        """``succ(state) -> list of (step cost, next state, change of h)`` for the hot loop.

        Building its tables and each call check ``clock`` (:class:`BudgetExceeded` once it has passed);
        tables over ``memory_budget`` bytes are refused before they are built.
        """
        if self.prune and self.support_cost == 0:
            return self._single_moves_free_support(clock, memory_budget, what)
        if self.decompose:
            return self._decomposed_paid_support(clock)
        steps, h = self.steps_with_actions, self.h
        return lambda s: [(c, t, h(t) - h(s)) for c, t, _ in steps(s, clock)]

    def _single_moves_free_support(self, clock: Deadline, memory_budget: float, what: str):
        """``c' = 0``: one mover per step; written for speed, it is the search's inner loop.

        Returns ``(cost, next state, change of h)``: sorting within a goal class does not change
        ``h`` (all its slots share one distance table), so ``h`` is updated by one difference.
        """
        table_bytes = self._table_entries() * BYTES_PER_MOVE_ENTRY
        if table_bytes > memory_budget:
            raise BudgetExceeded(f"{what}: memory budget of {memory_budget / 2**20:.0f} MiB exceeded: the successor "
                                 f"tables of {len(self.classes):,} goal classes take ~{table_bytes / 2**20:.0f} MiB")
        self._refuse_slow_tables(clock, what)
        blocks = self.blocks
        single_block = len(blocks) == 1
        block_of = [b for b, (lo, hi) in enumerate(blocks) for _ in range(lo, hi)]
        first_of_block = [lo for lo, hi in blocks for _ in range(lo, hi)]
        block_h = [self.slot_h[lo] for lo, _ in blocks]
        # Per goal class and node: (target, nominal, reduced, support nodes, change of h).
        block_moves = []
        for table in block_h:
            clock.check()
            block_moves.append([[(j, c, cr, zs, table[j] - table[v]) for j, c, cr, zs in self.moves[v]]
                                for v in range(self.n)])
        check_mask = _CHECK_AGENTS - 1

        def succ(s):
            out = []
            append = out.append
            for i, v in enumerate(s):
                if i & check_mask == check_mask:
                    clock.check()
                # Identical agents (same class, same node) give the same successors: expand one.
                if i and s[i - 1] == v and first_of_block[i] < i:
                    continue
                rest = list(s)
                del rest[i]  # where the other agents stand (any of them on Z_e supports, for free)
                if single_block:
                    for j, c, cr, zs, dh in block_moves[block_of[i]][v]:
                        lst = rest[:]
                        insort(lst, j)
                        append((cr if zs and not zs.isdisjoint(rest) else c, tuple(lst), dh))
                else:
                    lo, hi = blocks[block_of[i]]
                    for j, c, cr, zs, dh in block_moves[block_of[i]][v]:
                        lst = list(s)
                        lst[i] = j
                        lst[lo:hi] = sorted(lst[lo:hi])
                        append((cr if zs and not zs.isdisjoint(rest) else c, tuple(lst), dh))
            return out

        return succ

    def _decomposed_paid_support(self, clock: Deadline):
        """``c' > 0`` with decomposed supported steps (module docstring).

        A canonical state (``N`` positions) yields its single unsupported moves and one intermediate
        state per distinct supporter that covers somebody; an intermediate state is the tuple
        ``positions + (supporter slot, next slot, movers so far)``, its positions in the canonical
        parent's slot order.
        """
        n_slots, cs = len(self.slot_agent), self.support_cost
        share = cs / (n_slots - 1)
        blocks, slot_class, slot_h = self.blocks, self.slot_class, self.slot_h
        block_of = slot_class
        first_of_block = [lo for lo, hi in blocks for _ in range(lo, hi)]
        moves, risky_moves, covered_moves = self.moves, self.risky_moves, self.covered_moves
        canonical = self.canonical
        check_mask = _CHECK_AGENTS - 1

        def committed(s):
            out = []
            append = out.append
            covering: dict[int, set[int]] = {}  # support node -> slots with a move it covers
            for i, v in enumerate(s):
                if i & check_mask == check_mask:
                    clock.check()
                for _, _, zs in risky_moves[v]:
                    for z in zs:
                        covering.setdefault(z, set()).add(i)
                if i and s[i - 1] == v and first_of_block[i] < i:
                    continue  # identical agents (same class, same node) give the same single moves
                lo, hi = blocks[block_of[i]]
                table = slot_h[i]
                for j, c, _, _ in moves[v]:
                    lst = list(s)
                    lst[i] = j
                    lst[lo:hi] = sorted(lst[lo:hi])
                    append((c, tuple(lst), table[j] - table[v]))
            seen = set()
            for sup, at in enumerate(s):
                slots = covering.get(at)
                if not slots or (len(slots) == 1 and sup in slots):
                    continue
                key = (slot_class[sup], at)
                if key in seen:  # identical supporters are interchangeable
                    continue
                seen.add(key)
                append((cs, (*s, sup, 0, 0), -cs))
            return out

        def partial(s):
            positions = s[:n_slots]
            sup, start, moved = s[n_slots], s[n_slots + 1], s[n_slots + 2]
            at = positions[sup]
            out = []
            append = out.append
            for i in range(start, n_slots):
                if i & check_mask == check_mask:
                    clock.check()
                if i == sup:
                    continue
                v = positions[i]
                options = covered_moves[v].get(at)
                if options is None:
                    continue
                table = slot_h[i]
                for j, cr in options:
                    lst = list(positions)
                    lst[i] = j
                    append((cr, (*lst, sup, i + 1, moved + 1), table[j] - table[v] + share))
            if moved:
                append((0.0, canonical(positions), share * (n_slots - 1 - moved)))
            return out

        return lambda s: committed(s) if len(s) == n_slots else partial(s)

    def free_support_steps(self, s):
        """``c' = 0`` canonical steps with their slot-ordered joint actions (for plan recovery)."""
        n = self.n
        for i, v in enumerate(s):
            for j, c, cr, zs in self.moves[v]:
                actions = list(s)
                actions[i] = j
                cost = c
                for k, z in enumerate(s):
                    if k != i and z in zs:
                        actions[k] = n
                        cost = cr
                        break
                lst = list(s)
                lst[i] = j
                yield cost, self.canonical(lst), actions

    def paid_support_steps(self, s, clock: Deadline = NO_DEADLINE):
        """``c' > 0`` canonical steps: single unsupported moves, then one-supporter steps."""
        n, cs = self.n, self.support_cost
        canonical = self.canonical
        check_mask = _CHECK_AGENTS - 1
        for i, v in enumerate(s):
            if i & check_mask == check_mask:
                clock.check()
            for j, c, _, _ in self.moves[v]:
                lst = list(s)
                lst[i] = j
                actions = list(s)
                actions[i] = j
                yield c, canonical(lst), actions
        if len(s) < 2:
            return
        slot_class, risky_moves = self.slot_class, self.risky_moves
        made = 0  # supported steps generated from this state
        # Supporter: one slot per distinct (class, node), since identical agents are interchangeable.
        seen = set()
        for sup in range(len(s)):
            if sup & check_mask == check_mask:
                clock.check()
            key = (slot_class[sup], s[sup])
            if key in seen:
                continue
            seen.add(key)
            at = s[sup]
            # Movers grouped by (class, node): a group of m identical agents picks a multiset of
            # m options (None = stay), which avoids generating the same successor m! times.
            groups: dict[tuple[int, int], list[int]] = {}
            for i, v in enumerate(s):
                if i != sup and any(at in zs for _, _, zs in risky_moves[v]):
                    groups.setdefault((slot_class[i], v), []).append(i)
            if not groups:
                continue
            per_group = []
            for (_, v), slots in groups.items():
                opts = [None, *((j, cr) for j, cr, zs in risky_moves[v] if at in zs)]
                per_group.append([(slots, pick) for pick in
                                  itertools.combinations_with_replacement(opts, len(slots))])
            combos = math.prod(len(options) for options in per_group)
            made += combos
            if made > MAX_SUPPORTED_STEPS:
                raise BudgetExceeded(f"astar: a joint state has more than {MAX_SUPPORTED_STEPS:,} supported steps "
                                     f"(paid support, {len(s)} agents): too many to enumerate")
            for choice in itertools.product(*per_group):
                lst = list(s)
                actions = list(s)
                actions[sup] = n
                cost = cs
                moved = False
                for slots, pick in choice:
                    for i, o in zip(slots, pick):
                        if o is not None:
                            lst[i] = actions[i] = o[0]
                            cost += o[1]
                            moved = True
                if moved:
                    yield cost, canonical(lst), actions

    def all_steps(self, s):
        """Every joint action (the unpruned search, for checking the pruning on small cases)."""
        n, cs = self.n, self.support_cost
        options = [[j for j, *_ in self.moves[v]] + [v, n] for v in s]
        for actions in itertools.product(*options):
            cost = 0.0
            for i, (v, a) in enumerate(zip(s, actions)):
                if a == n:
                    cost += cs
                elif a != v:
                    sup = self.support_nodes.get((v, a))
                    helped = sup is not None and any(
                        k != i and b == n and s[k] in sup[0] for k, b in enumerate(actions))
                    cost += sup[1] if helped else self.edge_cost[(v, a)]
            nxt = [v if a == n else a for v, a in zip(s, actions)]
            yield cost, self.canonical(nxt), list(actions)

    def steps_with_actions(self, s, clock: Deadline = NO_DEADLINE):
        if not self.prune:
            return self.all_steps(s)
        if self.support_cost == 0:
            return self.free_support_steps(s)
        return self.paid_support_steps(s, clock)

    # ------------------------------------------------------------------ plan recovery
    def _single_move_joint(self, a, b, step: float, positions: list[int]) -> list[int] | None:
        """The joint action of a step from ``a`` to ``b`` in which exactly one agent moves, alone
        (cost ``c_e``) or covered by one supporter (``c~_e``, plus ``c'`` when support is paid);
        None when ``b`` differs from ``a`` otherwise or no such step costs ``step``."""
        moved = None
        for (lo, hi), cls in zip(self.blocks, self.classes):
            if a[lo:hi] == b[lo:hi]:
                continue
            if moved is not None:
                return None
            removed, added = list(a[lo:hi]), []
            for v in b[lo:hi]:
                if v in removed:
                    removed.remove(v)
                else:
                    added.append(v)
            if len(removed) != 1 or len(added) != 1:
                return None
            moved = (cls, removed[0], added[0])
        if moved is None:
            return None
        cls, v, j = moved
        option = next((o for o in self.moves[v] if o[0] == j), None)
        if option is None:
            return None
        _, c, cr, zs = option
        mover = next(k for k in cls if positions[k] == v)
        supporter = next((k for k in range(len(positions)) if k != mover and positions[k] in zs), None)
        close = lambda x: math.isclose(x, step, rel_tol=1e-9, abs_tol=1e-9)
        if self.support_cost == 0:  # the search's rule: covered whenever someone stands on Z_e
            supported = supporter is not None
            if not close(cr if supported else c):
                return None
        elif close(c):
            supported = False
        elif supporter is not None and close(self.support_cost + cr):
            supported = True
        else:
            return None
        joint = list(positions)
        joint[mover] = j
        if supported:
            joint[supporter] = self.n
        return joint

    def plan(self, chain: list[tuple[tuple[int, ...], float]]) -> list[list[int]]:
        """Agent-ordered joint actions along a chain of ``(state, g)``."""
        n_agents = self.inst.num_agents
        positions = list(self.inst.starts)
        plan = []
        if self.decompose:
            chain = self._merge_partial_steps(chain)
        for (a, ga, *_), (b, gb, *folded) in zip(chain, chain[1:]):
            step = gb - ga
            if folded:  # a decomposed supported step: its slot-ordered joint action is known
                self._append_slot_actions(plan, positions, folded[0])
                continue
            joint = self._single_move_joint(a, b, step, positions)
            if joint is not None:  # the common case, without enumerating every step of ``a``
                for k in range(n_agents):
                    if joint[k] != self.n:
                        positions[k] = joint[k]
                plan.append(joint)
                continue
            best = None
            for cost, t, actions in self.steps_with_actions(a):
                if t == b and (best is None or cost < best[0]):
                    best = (cost, actions)
            if best is None or not math.isclose(best[0], step, rel_tol=1e-9, abs_tol=1e-9):
                raise AssertionError(f"astar: no step from {a} to {b} costs {step}")
            self._append_slot_actions(plan, positions, best[1])
        return plan

    def _append_slot_actions(self, plan: list[list[int]], positions: list[int], slot_actions) -> None:
        """Append a canonical state's slot-ordered joint action as an agent-ordered one and advance
        ``positions``: within a class, agents sorted by position fill the sorted slots."""
        joint = [0] * self.inst.num_agents
        for (lo, hi), cls in zip(self.blocks, self.classes):
            for slot, agent in zip(range(lo, hi), sorted(cls, key=lambda k: positions[k])):
                joint[agent] = slot_actions[slot]
        for k, act in enumerate(joint):
            if act != self.n:
                positions[k] = act
        plan.append(joint)

    def _merge_partial_steps(self, chain):
        """The chain with each run of intermediate states folded into one step ``(state, g, slot
        actions)`` from the canonical state before it."""
        n_slots = len(self.slot_agent)
        merged = [chain[0]]
        actions = None
        for state, g in chain[1:]:
            if len(state) == n_slots:
                merged.append((state, g) if actions is None else (state, g, actions))
                actions = None
                continue
            positions, sup = state[:n_slots], state[n_slots]
            if actions is None:
                actions = list(positions)
                actions[sup] = self.n
            else:
                for i, v in enumerate(positions):
                    if i != sup:
                        actions[i] = v
        return merged


#: Most supported steps (paid support) one joint state may generate; beyond, the search stops
#: with :class:`BudgetExceeded` rather than drop a step (which could lose the optimum). Many agents
#: of different goal classes next to one supporter multiply their options.
MAX_SUPPORTED_STEPS = 100_000
#: From this many nodes ``solve_astar`` first tries :func:`bounds.separation_bound` (a few
#: Dijkstras): agents whose walks cannot meet profitably get the naive plan, proved optimal.
SEPARATION_FROM_NODES = 1_000
#: ``solve_astar``'s restart behind an upper bound: after this many expansions, with this weight and
#: at most this share of the time limit for the weighted search.
INCUMBENT_AFTER_EXPANSIONS = 5_000
INCUMBENT_WEIGHT = 1.5
INCUMBENT_SHARE = 0.1
#: The unit of astar's work limit (its phases together).
WORK_UNIT = "node expansions"


class ExpansionLimit(BudgetExceeded):
    """``max_expansions`` reached: a phase boundary of ``solve_astar``, or a work limit's expansions spent."""


@dataclass
class SearchOutcome:
    """What :func:`best_first_search` found: the goal's chain of ``(state, g)``, or nothing below
    the upper bound it was given (``chain`` None: no plan is cheaper than that bound)."""

    chain: list[tuple[tuple[int, ...], float]] | None
    cost: float
    stats: dict


def best_first_search(model: SearchModel, *, weight: float = 1.0, deadline: float = math.inf,
                      memory_budget: int = DEFAULT_MEMORY_BUDGET, max_states: float = math.inf,
                      upper_bound: float = math.inf, max_expansions: float = math.inf,
                      what: str = "astar") -> SearchOutcome:
    """The search core of ``astar`` and ``focal``: best-first on ``g + weight * h`` over the
    model's canonical steps, states closed once (no reopening).

    ``weight = 1`` is A*: the first goal popped is optimal. ``weight = w > 1`` is weighted A*; with
    a consistent ``h`` and no reopening its plan costs at most ``w`` times the optimum (Likhachev,
    Gordon and Thrun 2003). Successors with ``g + h`` at or above ``upper_bound`` are dropped: they
    cannot lead to a cheaper plan, so an open list that runs dry proves the bound optimal.

    Budgets raise :class:`BudgetExceeded`; with ``weight = 1`` it carries the largest ``f`` expanded,
    a lower bound on the optimum (``f`` never decreases along expansions of a consistent heuristic).
    """
    start, goal = model.start_state(), model.goal_state()
    state_bytes = BYTES_PER_STATE + BYTES_PER_AGENT * model.inst.num_agents
    branching = sum(len(model.moves[v]) for v in start)
    if branching * state_bytes > memory_budget:  # a team of thousands: one expansion alone would not fit
        raise BudgetExceeded(f"{what}: memory budget of {memory_budget / 2**20:.0f} MiB exceeded: one expansion "
                             f"holds ~{branching * state_bytes / 2**20:.0f} MiB of states")
    if branching * len(start) * SECONDS_PER_POSITION > deadline - time.perf_counter():
        raise BudgetExceeded(f"{what}: time budget exceeded: one expansion of {len(start):,} agents takes longer "
                             f"than the time left")
    deadline -= model._table_entries() * FREE_SECONDS_PER_MOVE_ENTRY  # the tables, too, are freed by the end
    succ = model.successor_function(Deadline(None, what, end=deadline), memory_budget, what)
    free_seconds = FREE_SECONDS_PER_STATE + FREE_SECONDS_PER_STATE_AGENT * len(start)
    prune_at = upper_bound - PROOF_TOLERANCE * max(1.0, abs(upper_bound)) if upper_bound < math.inf else math.inf

    h0 = model.h(start)
    best_g = {start: 0.0}
    closed: dict[tuple[int, ...], tuple] = {}  # state -> (parent, g) once expanded
    heap = [(weight * h0, h0, start, 0.0, None)]
    heappush, heappop, inf = heapq.heappush, heapq.heappop, math.inf
    expanded = generated = peak_open = 0
    proved = h0  # largest g + h expanded so far (a lower bound when weight == 1)
    next_check = _CHECK_GENERATED

    def bound_so_far() -> float | None:
        return min(proved, upper_bound) if weight == 1.0 else None

    try:
        while heap:
            _, h, s, g, parent = heappop(heap)
            if s in closed:
                continue
            closed[s] = (parent, g)
            if g + h > proved:
                proved = g + h
            if s == goal:
                break
            expanded += 1
            if expanded > max_expansions:
                raise ExpansionLimit(f"{what}: {max_expansions:,} expansions", lower_bound=bound_so_far())
            # the clock at every expansion (one expansion of a few agents can enumerate thousands of successors
            # that the bound prunes: 256 of them took 0.66 s at 50 x 8); what the search holds must be freed by then
            if time.perf_counter() + len(best_g) * free_seconds > deadline:
                raise BudgetExceeded(f"{what}: time budget exceeded after {expanded:,} expansions",
                                     lower_bound=bound_so_far())
            if generated >= next_check or not expanded & 255:
                next_check = generated + _CHECK_GENERATED
                peak_open = max(peak_open, len(heap))
                held = len(best_g) * state_bytes + len(heap) * BYTES_PER_HEAP_ENTRY + len(closed) * BYTES_PER_CLOSED
                if held > memory_budget:
                    raise BudgetExceeded(f"{what}: memory budget of {memory_budget / 2**20:.0f} MiB exceeded "
                                         f"(~{held / 2**20:.0f} MiB held by {len(best_g):,} states)",
                                         lower_bound=bound_so_far())
                if len(best_g) > max_states:
                    raise BudgetExceeded(f"{what}: node budget of {max_states:,} stored states exceeded",
                                         lower_bound=bound_so_far())
            try:
                successors = succ(s)
            except BudgetExceeded:
                if time.perf_counter() <= deadline:
                    raise  # not the clock: e.g. too many supported steps to enumerate
                # the clock stopped an expansion (thousands of agents)
                raise BudgetExceeded(f"{what}: time budget exceeded after {expanded:,} expansions",
                                     lower_bound=bound_so_far()) from None
            for cost, t, dh in successors:
                g2 = g + cost
                if g2 < best_g.get(t, inf):
                    h2 = h + dh
                    if g2 + h2 >= prune_at:
                        continue
                    best_g[t] = g2
                    generated += 1
                    heappush(heap, (g2 + weight * h2, h2, t, g2, s))
    except BudgetExceeded:
        # Free what the search holds now, within the limit: the exception's frames would keep it alive, and the
        # collector, enabled again when the method returns, would scan millions of states (3 s at 100 x 8).
        heap.clear()
        best_g.clear()
        closed.clear()
        raise
    peak_open = max(peak_open, len(heap))
    stats = {"expanded": expanded, "generated": generated, "peak_open": peak_open,
             "stored": len(best_g), "h_start": h0, "weight": weight}
    if goal not in closed:
        if upper_bound == math.inf:
            raise AssertionError(f"{what}: goal unreachable although every goal is reachable")
        return SearchOutcome(None, upper_bound, stats)

    chain = []
    node = goal
    while node is not None:
        parent, g = closed[node]
        chain.append((node, g))
        node = parent
    chain.reverse()
    return SearchOutcome(chain, closed[goal][1], stats)


def solve_astar(inst: Instance, *, time_limit: float | None = None,
                memory_budget: int = DEFAULT_MEMORY_BUDGET, node_budget: int | None = None,
                symmetry: bool = True, prune: bool = True, incumbent: bool = True, work_limit: float | None = None,
                decompose: bool = True, **_ignored) -> SolveResult:
    """Optimal plan by A* (see the module docstring); raises :class:`BudgetExceeded` when the
    search outgrows ``time_limit`` seconds, ``memory_budget`` bytes, ``node_budget`` stored
    states or ``work_limit`` node expansions (summed over its phases), carrying the lower bound
    proved by then.

    With ``incumbent`` (the default), a search still open after :data:`INCUMBENT_AFTER_EXPANSIONS`
    expansions is restarted behind an upper bound: a weighted-A* plan (``w`` =
    :data:`INCUMBENT_WEIGHT`, at most :data:`INCUMBENT_SHARE` of the time) whose cost ``U`` prunes
    every state with ``g + h >= U``. Those states cannot lead to a cheaper plan, so the optimum is
    unchanged; the open list shrinks to the states that can, and if it runs dry the weighted plan
    is the optimum. ``decompose`` builds paid supported steps one mover at a time (module docstring).

    :func:`~gnncoord.solvers.bounds.detour_bound` (within :data:`~gnncoord.solvers.bounds.DETOUR_SHARE` of the
    limit) is the floor of every bound it reports; it is proved only once the first phase has not settled the
    instance (small instances pay nothing for it), and when it meets the naive cost the naive plan is returned,
    proved optimal, without the later phases.
    """
    started = time.perf_counter()
    deadline = math.inf if time_limit is None else started + time_limit

    def naive_proved_optimal(plan, cost: float, phase: str, expanded: int = 0, **extra) -> SolveResult:
        stats = {"expanded": expanded, "generated": 0, "peak_open": 0, "stored": 0, "h_start": None,
                 "symmetry": symmetry, "prune": prune, "upper_bound": cost, "phases": [phase], **extra,
                 "time_s": time.perf_counter() - started}
        return finish(inst, "astar", plan, optimal=True, started=started, claimed_cost=cost, stats=stats)

    proved_floor = 0.0
    if inst.num_nodes >= SEPARATION_FROM_NODES:
        separation = separation_bound(inst)
        if separation is not None:
            naive, meeting, paths = separation
            if meeting >= naive * (1 - PROOF_TOLERANCE):  # no meeting can pay off: the naive plan is optimal
                return naive_proved_optimal(walk_plan(paths), naive, "agents separated: naive plan proved optimal",
                                            meeting_bound=meeting)
            proved_floor = min(naive, meeting)
    detour = None  # proved when first needed: most instances are settled by the search's first phase alone

    def floor() -> float:
        """The floor of every bound reported: the detour bound, within its share of the time left."""
        nonlocal detour
        if detour is None:
            share = None if time_limit is None else DETOUR_SHARE * time_limit
            detour = detour_bound(inst, None if share is None else
                                  Deadline(share, "astar bound", end=min(deadline, time.perf_counter() + share)))
        return max(detour, proved_floor)

    model = SearchModel(inst, symmetry, prune, decompose=decompose)
    max_states = math.inf if node_budget is None else node_budget
    upper, upper_plan, phases = math.inf, None, []
    work_left = math.inf if work_limit is None else float(work_limit)  # node expansions

    def search(cap: float = math.inf, **kw):
        """The search under the caller's budgets, at most ``cap`` expansions; a budget error names the bound
        proved (the first phase's ``cap`` passes through as it is, the work limit's is a budget error)."""
        nonlocal work_left
        try:
            found = best_first_search(model, deadline=deadline, memory_budget=memory_budget, max_states=max_states,
                                      max_expansions=min(cap, work_left), **kw)
        except ExpansionLimit as exc:
            if cap <= work_left:
                work_left -= cap
                raise
            bound = max(exc.lower_bound or 0.0, baseline_lower_bound(inst), floor())
            raise BudgetExceeded(f"astar: work budget of {work_limit:g} node expansions exceeded (lower bound "
                                 f"{bound:.6g})", lower_bound=bound) from None
        except BudgetExceeded as exc:
            bound = max(exc.lower_bound or 0.0, baseline_lower_bound(inst), floor())
            raise BudgetExceeded(f"{exc} (lower bound {bound:.6g})", lower_bound=bound) from None
        work_left -= found.stats["expanded"]
        return found

    found = None
    if incumbent and inst.num_agents > 1:
        try:
            found = search(cap=INCUMBENT_AFTER_EXPANSIONS)
        except ExpansionLimit:
            if floor() > 0:  # a hard instance: does the detour bound meet the naive cost?
                try:
                    paths = agent_paths(inst, Deadline(time_limit, "astar", end=deadline))
                except BudgetExceeded as exc:
                    raise BudgetExceeded(f"{exc} (lower bound {floor():.6g})", lower_bound=floor()) from None
                if detour >= paths.cost * (1 - PROOF_TOLERANCE):  # the supporters' detours cost more than support saves
                    return naive_proved_optimal(paths.plan(), paths.cost, "detour bound meets the naive cost: naive plan "
                                                "proved optimal", expanded=INCUMBENT_AFTER_EXPANSIONS, detour_bound=detour)
            phases.append("restarted behind a weighted-A* bound")
            share = deadline if time_limit is None else time.perf_counter() + INCUMBENT_SHARE * time_limit
            quick_cap = INCUMBENT_SHARE * work_left  # the weighted search's share of the work left
            try:
                quick = best_first_search(model, weight=INCUMBENT_WEIGHT, deadline=min(deadline, share),
                                          memory_budget=memory_budget, max_states=max_states, max_expansions=quick_cap)
                upper, upper_plan = quick.cost, quick.chain
                work_left -= quick.stats["expanded"]
            except BudgetExceeded as exc:
                phases.append("no weighted-A* plan within its share")
                if isinstance(exc, ExpansionLimit):  # it spent its share of the work (time or memory: nothing counted)
                    work_left -= quick_cap
            found = None
    if found is None:
        found = search(upper_bound=upper)
    chain, cost = found.chain, found.cost
    if chain is None:  # nothing cheaper than the weighted plan: it is optimal
        chain, cost = upper_plan, upper
        phases.append("weighted-A* plan proved optimal")
    plan = model.plan(chain)
    stats = {**found.stats, "symmetry": symmetry, "prune": prune, "upper_bound": None if upper == math.inf else upper,
             "phases": phases, "time_s": time.perf_counter() - started}
    stats.pop("weight")
    return finish(inst, "astar", plan, optimal=True, started=started, claimed_cost=cost, stats=stats)
