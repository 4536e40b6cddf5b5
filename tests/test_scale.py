"""Sparse instances end to end at 10^5 nodes (docs/sizes.md): solvers, envs, rendering, generators."""

import dataclasses
import resource
import time

import numpy as np
import pytest

from gnncoord.dynamics import action_mask, joint_step, replay
from gnncoord.envs import TeamCoordEnv
from gnncoord.families import generate_family
from gnncoord.generator import generate
from gnncoord.methods import BudgetExceeded, solve
from gnncoord.render import RenderSizeError, render_rgb

pytestmark = pytest.mark.slow
N = 100_000


@pytest.fixture(scope="module")
def roadmap():
    return generate_family("roadmap", N, 2, 0)


def _rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def test_naive_and_astar_on_a_100k_roadmap(roadmap):
    started = time.perf_counter()
    naive = solve(roadmap, "naive")
    assert naive.reached and naive.steps > 0 and time.perf_counter() - started < 30
    # Shared start and goal (the seed's common case): the agents leapfrog, astar proves it.
    common = dataclasses.replace(roadmap, starts=(roadmap.starts[0],) * 2, goals=(roadmap.goals[0],) * 2, meta={})
    started = time.perf_counter()
    exact = solve(common, "astar")
    assert exact.optimal and exact.cost <= solve(common, "naive").cost and time.perf_counter() - started < 60
    # Own goals far apart: exact search is out of reach; the budget error carries a proved bound.
    with pytest.raises(BudgetExceeded) as exc:
        solve(roadmap, "astar", time_limit=2)
    assert exc.value.lower_bound <= naive.cost
    assert _rss_gib() < 2.0


def test_env_graph_mode_and_dynamics_at_scale(roadmap):
    env = TeamCoordEnv(roadmap, "graph")
    obs, info = env.reset(seed=0)
    assert obs["x"].shape == (N, 3) and info["action_mask"].shape == (2, N + 1)
    for _ in range(5):
        obs, reward, *_ = env.step(np.array([np.flatnonzero(m[:N])[-1] for m in env.action_masks()]))
    assert np.isfinite(reward)
    mask = action_mask(roadmap, np.array(roadmap.starts))
    assert mask.sum() == roadmap.degrees[list(roadmap.starts)].sum() + 4
    out = joint_step(roadmap, np.array([roadmap.starts]), np.array([[N, N]]))
    assert out.team_cost[0] == 2 * roadmap.support_cost
    with pytest.raises(ValueError, match="limited to"):
        TeamCoordEnv(roadmap, "full")


def test_render_refuses_big_graphs(roadmap):
    with pytest.raises(RenderSizeError, match="rendering is limited"):
        render_rgb(roadmap, roadmap.starts)


def test_generators_at_scale():
    started = time.perf_counter()
    inst = generate(num_nodes=N, num_agents=2, density="moderate", seed=0, support="neighbors")
    assert inst.num_edges == 2 * N and time.perf_counter() - started < 60
    assert replay(inst, solve(inst, "naive").plan).reached
    grid = generate_family("grid", N, 2, 1)
    assert grid.num_nodes == N
