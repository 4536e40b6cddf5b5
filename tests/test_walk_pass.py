"""The walk pass: an agent's walk that helps nobody is cut to its shortest path home, never at a cost."""

import numpy as np
import pytest
from conftest import make

from gnncoord.dynamics import plan_positions, replay
from gnncoord.generator import generate
from gnncoord.methods import solve
from gnncoord.solvers.naive import agent_paths
from gnncoord.solvers.tables import CostTables, goal_trees
from gnncoord.solvers.timeline import Geometry, Timeline
from gnncoord.solvers.walk_pass import cut_unpaid_walks

S = 4  # support action on path4 (n = 4)


@pytest.fixture
def path4():
    """0 - 1 = 2 - 3 with {1, 2} risky (2.0, 0.5 supported), support from 1 and 0; both agents start at 0."""
    return make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))])


def test_a_helper_that_never_supports_walks_its_shortest_path(path4):
    wander = [[1, 1], [2, 0], [3, 1], [3, 2], [3, 3]]  # agent 1 steps back to 0 and supports nobody
    assert replay(path4, wander).cost == pytest.approx(10.0)
    cut = cut_unpaid_walks(path4, wander)
    rep = replay(path4, cut)
    assert rep.reached and rep.cost == pytest.approx(agent_paths(path4).cost)  # 8.0: both walk naive paths


def test_a_useful_support_is_kept_and_the_wander_after_it_is_cut(path4):
    # agent 1 supports agent 0's crossing from node 1, then wanders 1 -> 0 -> 1 before crossing unsupported
    plan = [[1, 1], [2, S], [3, 0], [3, 1], [3, 2], [3, 3]]
    assert replay(path4, plan).cost == pytest.approx(1 + 1 + 0.5 + 1 + 1 + 1 + 2 + 1)
    cut = cut_unpaid_walks(path4, plan)
    rep = replay(path4, cut)
    assert rep.reached and rep.cost == pytest.approx(6.5)  # the support stays: 1 + 1 + 0.5 + 1 + 2 + 1
    assert cut[1] == [2, S]


def test_a_cut_that_would_cost_a_support_is_not_kept(path4):
    plan = [[1, 1], [2, S], [3, 2], [3, 3]]  # the supported plan, no wander: nothing to cut
    assert cut_unpaid_walks(path4, plan) == plan


def test_plans_that_do_not_arrive_and_lone_agents_come_back_unchanged(path4):
    short = [[1, 1]]
    assert cut_unpaid_walks(path4, short) == short
    lone = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], starts=(0,))
    walk = [[1], [0], [1], [2], [3]]
    assert cut_unpaid_walks(lone, walk) == walk
    assert cut_unpaid_walks(path4, []) == []


def random_plan(inst, rng):
    """Random moves, waits and supports for a few steps, then every agent's shortest path home."""
    n = inst.num_nodes
    neighbours = [[] for _ in range(n)]
    for u, v in zip(inst.edge_u.tolist(), inst.edge_v.tolist()):
        neighbours[u].append(v)
        neighbours[v].append(u)
    pos = np.array(inst.starts)
    plan = []
    for _ in range(int(rng.integers(1, 8))):
        step = [int(rng.choice(neighbours[v])) if rng.random() < 0.6 else (n if rng.random() < 0.5 else int(v))
                for v in pos]
        plan.append(step)
        pos = np.where(np.array(step) == n, pos, step)
    trees = goal_trees(inst)
    while not np.array_equal(pos, inst.goals):
        step = [int(v) if v == g else int(trees.pred[trees.row_of_agent[k], v])
                for k, (v, g) in enumerate(zip(pos.tolist(), inst.goals))]
        plan.append(step)
        pos = np.array(step)
    return plan


def random_instance(seed):
    return generate(num_nodes=12, num_agents=3, density=["sparse", "moderate", "dense"][seed % 3], seed=seed,
                    support_cost=[0.0, 0.2][seed % 2])


@pytest.mark.parametrize("seed", range(16))
def test_a_replacements_change_read_from_the_tables_is_the_replayed_change(seed):
    """Timeline.replacement_change, which the pass judges cuts by, against replaying both plans: one agent's
    plan swapped for another random plan (longer or shorter, with supports), the timeline left as it was."""
    inst = random_instance(seed)
    rng = np.random.default_rng(seed)
    plan, other = np.array(random_plan(inst, rng)), np.array(random_plan(inst, rng))
    paths = agent_paths(inst)
    timeline = Timeline.from_plan(Geometry.of(inst, CostTables(inst), paths.dist, paths.row), plan)
    tables = (timeline.crossing.copy(), timeline.cover.copy())
    k = int(rng.integers(inst.num_agents))
    positions, n = plan_positions(inst, other)[:, k], inst.num_nodes
    change = timeline.replacement_change(k, positions, other[:, k] == n)
    assert np.array_equal(timeline.crossing, tables[0]) and np.array_equal(timeline.cover, tables[1])
    T = max(len(plan), len(other))
    swapped = np.vstack([plan, np.repeat(plan_positions(inst, plan)[-1:], T - len(plan), axis=0)])
    swapped[:, k] = positions[-1]
    swapped[:len(other), k] = other[:, k]
    assert change == pytest.approx(replay(inst, swapped).cost - replay(inst, plan).cost, abs=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_the_pass_never_raises_the_cost_of_random_plans(seed):
    """Random walks with random supports, then each agent's shortest path home: the pass keeps them valid, home,
    never dearer, never below the optimum, and no agent that supports nobody would lower its cost by walking naive."""
    inst = random_instance(seed)
    rng = np.random.default_rng(seed)
    n, N = inst.num_nodes, inst.num_agents
    paths = agent_paths(inst)
    plan = random_plan(inst, rng)
    before = replay(inst, plan)
    cut = cut_unpaid_walks(inst, plan)
    after = replay(inst, cut)
    assert after.reached and after.invalid == 0
    assert after.cost <= before.cost + 1e-9
    assert solve(inst, "astar").cost <= after.cost + 1e-9
    # a stable plan: no agent that supports nobody would make it cheaper by walking its naive path instead
    actions = np.array(cut)
    for k in range(N):
        if (actions[:, k] == n).any():
            continue
        naive = paths.paths[k][1:]
        T = max(len(actions), len(naive))
        alone = np.vstack([actions, np.repeat(after.positions[-1:], T - len(actions), axis=0)])
        alone[:, k] = inst.goals[k]
        alone[:len(naive), k] = naive
        assert replay(inst, alone).cost >= after.cost - 1e-9


def test_a_crosser_that_bought_a_dear_support_walks_home_and_the_support_goes():
    """0 - 1 = 3 (risky, 2.0 or 0.5 supported from 4) against 0 - 2 - 3 (2.0); c' = 0.8. Agent 0 crosses supported
    by agent 1, who stands on its goal 4: 1 + 0.5 + 0.8 = 2.3 against naive 2.0. Cutting the crosser alone would
    leave the support paying 0.8 for nothing (2.8); with the idle support turned into a wait the cut pays."""
    inst = make(5, [(0, 1, 1.0), (1, 3, 2.0), (0, 2, 1.0), (2, 3, 1.0), (3, 4, 1.0)], [(1, 3, 0.5, (4,))],
                support_cost=0.8, starts=(0, 4), goals=(3, 4))
    plan = [[1, 4], [3, 5]]
    assert replay(inst, plan).cost == pytest.approx(2.3)
    cut = cut_unpaid_walks(inst, plan)
    assert replay(inst, cut).cost == pytest.approx(2.0)
    assert all(step[1] == 4 for step in cut)  # the helper only waits


def test_a_paid_support_that_covers_nothing_becomes_a_wait():
    inst = make(5, [(0, 1, 1.0), (1, 3, 2.0), (0, 2, 1.0), (2, 3, 1.0), (3, 4, 1.0)], [(1, 3, 0.5, (4,))],
                support_cost=0.8, starts=(0, 4), goals=(3, 4))
    plan = [[2, 5], [3, 5]]  # agent 0 walks the ordinary way; agent 1 supports twice, covering nothing
    cut = cut_unpaid_walks(inst, plan)
    assert replay(inst, cut).cost == pytest.approx(2.0) and all(step[1] == 4 for step in cut)
