"""The GNN policy: relabelling equivariance, scale and size independence, options = env mask,
parallel decoding = one-by-one decoding, coordination inputs, and a PPO update that helps."""

import numpy as np
import pytest
import torch
from conftest import scaled

from gnncoord import Instance
from gnncoord.dynamics import action_mask as env_mask
from gnncoord.generator import generate
from gnncoord.policy.features import build_batch, concat_batches
from gnncoord.policy.network import GNNPolicy, PolicyConfig, evaluate_actions
from gnncoord.training.ppo import Args, minibatch_loss


def relabel(inst: Instance, perm: np.ndarray) -> Instance:
    d = inst.to_dict()
    d["edges"] = [{"u": int(perm[e["u"]]), "v": int(perm[e["v"]]), "cost": e["cost"]} for e in d["edges"]]
    d["risky_edges"] = [{"u": int(perm[r["u"]]), "v": int(perm[r["v"]]), "reduced_cost": r["reduced_cost"],
                         "support_nodes": [int(perm[z]) for z in r["support_nodes"]]} for r in d["risky_edges"]]
    d["starts"] = [int(perm[s]) for s in d["starts"]]
    d["goals"] = [int(perm[g]) for g in d["goals"]]
    return Instance.from_dict(d)



def random_team_states(seed: int, count: int, nodes: tuple[int, int], density: str):
    """``count`` random instances (1-4 agents) with every agent at a random node."""
    rng = np.random.default_rng(seed)
    instances = [generate(num_nodes=int(rng.integers(*nodes)), num_agents=int(rng.integers(1, 5)),
                          density=density, seed=s, support=["endpoints", "any"][s % 2], common_endpoints=s % 3 == 0)
                 for s in range(count)]
    return instances, [rng.integers(0, i.num_nodes, size=i.num_agents) for i in instances]


def option_logits(policy, batch) -> list[dict[int, float]]:
    """Each agent's logit per SPEC action, with nobody decided."""
    with torch.no_grad():
        encoded = policy.encode(batch)
        none = torch.full((batch.rank.shape[0],), -1)
        logits = policy.option_logits(batch, encoded, none, torch.ones_like(none, dtype=torch.bool))
    out = []
    for k in range(batch.rank.shape[0]):
        rows = batch.slots[k]
        out.append({int(batch.cand_action[r]): float(logits[k, j]) for j, r in enumerate(rows) if r >= 0})
    return out


@pytest.mark.parametrize("conv", ["gine", "gatv2", "transformer"])
def test_logits_are_equivariant_under_node_relabelling(conv):
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=3, conv=conv)).eval()
    inst = generate(num_nodes=9, num_agents=3, density="dense", seed=3, support="any", support_cost=0.1,
                    common_endpoints=False, cost_jitter=0.3)
    perm = np.random.default_rng(1).permutation(9)
    twin = relabel(inst, perm)
    positions = np.array([1, 4, 4])
    logits = option_logits(policy, build_batch([inst], [positions]))
    logits2 = option_logits(policy, build_batch([twin], [perm[positions]]))
    n = inst.num_nodes
    for k in range(3):
        assert len(logits[k]) == len(logits2[k])
        for action, value in logits[k].items():
            mapped = n if action == n else int(perm[action])
            assert value == pytest.approx(logits2[k][mapped], abs=1e-4)
    with torch.no_grad():
        assert policy(build_batch([inst], [positions])).item() == pytest.approx(
            policy(build_batch([twin], [perm[positions]])).item(), abs=1e-4)


def test_features_and_logits_do_not_change_when_every_cost_is_scaled():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    inst = generate(num_nodes=10, num_agents=3, density="moderate", seed=5, support="any", support_cost=0.2,
                    common_endpoints=False, cost_jitter=0.4)
    positions = np.array([0, 3, 3])
    a, b = build_batch([inst], [positions]), build_batch([scaled(inst, 7.5)], [positions])
    for key in ("x", "edge_attr", "agent_x", "cand_x"):
        assert torch.allclose(getattr(a, key), getattr(b, key), atol=1e-5), key
    for la, lb in zip(option_logits(policy, a), option_logits(policy, b)):
        assert la == pytest.approx(lb, abs=1e-4)


def test_one_set_of_weights_runs_on_any_size_and_team():
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=2)).eval()
    instances = [generate(num_nodes=n, num_agents=k, density="moderate", seed=n + k) for n, k in
                 [(5, 1), (5, 6), (60, 2), (60, 6), (23, 4)]]
    batch = build_batch(instances, [np.array(i.starts) for i in instances])
    with torch.no_grad():
        actions, logprob, entropy, value = evaluate_actions(policy, batch)
    assert actions.shape == (19,) and logprob.shape == value.shape == (5,)
    assert torch.isfinite(logprob).all() and torch.isfinite(entropy).all() and torch.isfinite(value).all()


def test_options_are_exactly_the_env_mask_and_sampled_actions_are_allowed():
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(0, 20, (3, 15), "dense")
    batch = build_batch(instances, positions)
    row = 0
    for inst, pos in zip(instances, positions):
        mask = env_mask(inst, pos)
        for k in range(inst.num_agents):
            listed = sorted(int(batch.cand_action[r]) for r in batch.slots[row + k] if r >= 0)
            assert listed == np.flatnonzero(mask[k]).tolist()
        row += inst.num_agents
    generator = torch.Generator().manual_seed(0)
    for _ in range(10):
        with torch.no_grad():
            actions, _, _, _ = evaluate_actions(policy, batch, generator=generator)
        row = 0
        for inst, pos in zip(instances, positions):
            assert env_mask(inst, pos)[np.arange(inst.num_agents), actions[row: row + inst.num_agents].numpy()].all()
            row += inst.num_agents


def test_ppo_update_on_a_fixed_batch_lowers_its_loss():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=2))
    args = Args(num_envs=8, num_steps=2)
    instances = [generate(num_nodes=7, num_agents=2, density="moderate", seed=s) for s in range(8)]
    batches = [build_batch(instances, [np.array(i.starts) for i in instances])]
    with torch.no_grad():
        actions, old_logprob, _, old_values = evaluate_actions(policy, batches[0])
    advantages = torch.linspace(-1, 1, 8)
    returns = old_values + advantages
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    losses, clipfracs = [], []
    for _ in range(15):
        loss, stats = minibatch_loss(policy, args, batches, [actions], old_logprob, advantages, returns, old_values)
        assert torch.isfinite(loss) and torch.isfinite(stats["kl"])
        losses.append(loss.item())
        clipfracs.append(stats["clipfrac"].item())
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert losses[-1] < losses[0] - 0.05
    assert clipfracs[0] == 0.0 and max(clipfracs) > 0  # the ratio starts at 1, then clipping engages


def test_concatenated_batches_score_like_separate_ones():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    groups = [[generate(num_nodes=n, num_agents=k, density="dense", seed=n * k) for n, k in pairs]
              for pairs in ([(5, 2), (8, 3)], [(12, 1)], [(6, 4), (9, 2), (7, 2)])]
    batches = [build_batch(g, [np.array(i.starts) for i in g]) for g in groups]
    with torch.no_grad():
        separate = [evaluate_actions(policy, b, greedy=True) for b in batches]
        actions, logprob, entropy, value = evaluate_actions(policy, concat_batches(batches),
                                                            actions=torch.cat([s[0] for s in separate]))
    assert torch.allclose(logprob, torch.cat([s[1] for s in separate]), atol=1e-5)
    assert torch.allclose(value, torch.cat([s[3] for s in separate]), atol=1e-5)
    assert torch.allclose(entropy, torch.cat([s[2] for s in separate]), atol=1e-5)


def one_by_one(policy, batch, greedy_pick=True):
    """Reference decoder: agents decide strictly one after another in team order."""
    with torch.no_grad():
        encoded = policy.encode(batch)
        chosen = torch.full((batch.rank.shape[0],), -1)
        for r in range(int(batch.rank.max()) + 1):
            who = batch.rank == r
            logits = policy.option_logits(batch, encoded, chosen, who)
            pick = logits.argmax(dim=1)
            chosen[who] = batch.slots[who].gather(1, pick[:, None]).squeeze(1)
    return batch.cand_action[chosen]


def test_parallel_rounds_decode_exactly_like_one_agent_at_a_time():
    """Uncoupled agents decide at once; the plan and its probability equal strict sequential decoding."""
    torch.manual_seed(3)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(4, 40, (5, 20), "moderate")
    batch = build_batch(instances, positions)
    assert 0 < int(batch.coupled.sum()) < batch.rank.shape[0]  # both kinds occur
    with torch.no_grad():
        actions, _, _, _ = evaluate_actions(policy, batch, greedy=True)
    assert torch.equal(actions, one_by_one(policy, batch))


def test_decoded_teams_never_idle_and_log_probs_match_teacher_forcing():
    torch.manual_seed(1)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(2, 16, (4, 12), "moderate")
    batch = build_batch(instances, positions)
    generator = torch.Generator().manual_seed(0)
    stay = batch.agent_node - torch.repeat_interleave(
        torch.tensor([0] + list(np.cumsum([i.num_nodes for i in instances])[:-1])),
        torch.tensor([i.num_agents for i in instances]))
    support = torch.repeat_interleave(torch.tensor([i.num_nodes for i in instances]),
                                      torch.tensor([i.num_agents for i in instances]))
    for _ in range(10):
        with torch.no_grad():
            actions, logprob, _, _ = evaluate_actions(policy, batch, generator=generator)
            _, rescored, _, _ = evaluate_actions(policy, batch, actions=actions)
        assert torch.allclose(logprob, rescored, atol=1e-5)
        assert torch.isfinite(logprob).all()
        moved = (actions != stay) & (actions != support)
        per_team = torch.zeros(batch.num_graphs).index_add_(0, batch.agent_graph, moved.float())
        assert (per_team >= 1).all()  # a joint step in which nobody moves is never chosen


def test_later_agents_see_earlier_support():
    """Flipping agent 0 between stay and support changes agent 1's scores only on the move it covers."""
    from conftest import make

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=1)).eval()
    inst = make(4, [(0, 1, 2.0), (1, 2, 1.0), (0, 3, 1.0)], [(0, 1, 0.5, (0,))], starts=(0, 0), goals=(2, 2))
    batch = build_batch([inst], [np.array([0, 0])])
    assert batch.coupled.all()
    slot = {int(batch.cand_action[r]): int(r) for r in batch.slots[0] if r >= 0}
    with torch.no_grad():
        encoded = policy.encode(batch)
        second = torch.tensor([False, True])
        stay = policy.option_logits(batch, encoded, torch.tensor([slot[0], -1]), second)[0]
        support = policy.option_logits(batch, encoded, torch.tensor([slot[4], -1]), second)[0]
    actions = [int(batch.cand_action[r]) for r in batch.slots[1] if r >= 0]
    changed = [a for a, x, y in zip(actions, stay, support) if abs(float(x - y)) > 1e-6]
    assert changed == [1]  # agent 1's move along the covered risky edge 0-1, nothing else


def test_two_identical_agents_split_into_mover_and_supporter():
    """Two agents with one start and one goal, a risky edge worth supporting: after a few imitation steps
    greedy decoding sends one across while the other supports (no symmetric deadlock)."""
    from conftest import make

    from gnncoord.dynamics import replay
    from gnncoord.methods import solve
    from gnncoord.policy.decoding import run_policy
    from gnncoord.reward import RewardConfig
    from gnncoord.training.imitation import expert_samples, fit

    torch.manual_seed(0)
    inst = make(2, [(0, 1, 4.0)], [(0, 1, 0.5, (0,))], starts=(0, 0), goals=(1, 1))
    batch = build_batch([inst], [np.array([0, 0])])
    assert not torch.equal(batch.agent_x[0], batch.agent_x[1])  # the rank at the node tells them apart
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=2))
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    samples = expert_samples([inst], RewardConfig())
    fit(policy, optimizer, samples, 150, 8, np.random.default_rng(0), 0.5)
    outcome = run_policy(policy, [inst], break_cycles=False)[0]
    assert outcome.reached and outcome.cost == pytest.approx(solve(inst, "astar").cost)
    first = outcome.plan[0]
    assert sorted(first) == [1, inst.num_nodes]  # one moves to node 1, the other supports
    assert replay(inst, outcome.plan).cost == pytest.approx(outcome.cost)


def test_feature_memory_grows_linearly_with_graph_and_team():
    """Doubling nodes, edges and agents at most doubles the batch (plus slack): no n x N or N^2 tensor."""
    from gnncoord.families import generate_family

    def size(nodes, agents):
        inst = generate_family("roadmap", nodes, agents, seed=7)
        batch = build_batch([inst], [inst.starts])
        return sum(v.element_size() * v.nelement() for v in vars(batch).values() if isinstance(v, torch.Tensor))

    sizes = [size(100 * 2**k, 8 * 2**k) for k in range(4)]  # up to 800 nodes x 64 agents
    for small, large in zip(sizes, sizes[1:]):
        assert large <= 2.3 * small


def test_a_repeated_encoding_scores_like_re_encoding_the_repeated_batch():
    """Escapes sample many joint actions from one encoding: it must equal encoding every copy."""
    from gnncoord.policy.network import repeat_encoding

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(5, 6, (5, 12), "dense")
    batch = build_batch(instances, positions)
    big = concat_batches([batch] * 4)
    with torch.no_grad():
        actions, _, _, _ = evaluate_actions(policy, big, generator=torch.Generator().manual_seed(1))
        _, fresh, _, value = evaluate_actions(policy, big, actions=actions)
        _, reused, _, value2 = evaluate_actions(policy, big, actions=actions,
                                                encoded=repeat_encoding(policy.encode(batch), 4))
    assert torch.allclose(fresh, reused, atol=1e-5) and torch.allclose(value, value2, atol=1e-5)


def test_plain_torch_gine_layer_and_scatter_equal_torch_geometric():
    """The inference path's own GINE layer and scatter compute what torch_geometric's do, on the same weights."""
    pyg_nn = pytest.importorskip("torch_geometric.nn")
    pyg_utils = pytest.importorskip("torch_geometric.utils")
    from gnncoord.policy.network import GINELayer, mlp, scatter

    generator = torch.Generator().manual_seed(0)
    ours = GINELayer(mlp(8, 8, 8))
    theirs = pyg_nn.GINEConv(mlp(8, 8, 8))
    theirs.load_state_dict(ours.state_dict())  # the same names: checkpoints load into either
    x = torch.randn(30, 8, generator=generator)
    edge_index = torch.randint(0, 30, (2, 200), generator=generator)
    edge_attr = torch.randn(200, 8, generator=generator)
    with torch.no_grad():
        ours.eps.fill_(0.25)
        theirs.eps.fill_(0.25)
        assert torch.allclose(ours(x, edge_index, edge_attr), theirs(x, edge_index, edge_attr), atol=1e-5)
    index = torch.randint(0, 40, (200,), generator=generator)  # some of the 40 groups are empty
    for reduce in ("sum", "mean", "max"):
        for values in (edge_attr, edge_attr[:, 0]):
            assert torch.allclose(scatter(values, index, dim=0, dim_size=40, reduce=reduce),
                                  pyg_utils.scatter(values, index, dim=0, dim_size=40, reduce=reduce), atol=1e-6)


def test_the_policy_does_not_import_torch_geometric():
    """A GINE policy loads and decodes without torch_geometric (3 s of start-up here)."""
    import subprocess
    import sys

    code = ("import sys; from gnncoord.policy.solver import load_policy; load_policy(); "
            "print('torch_geometric' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_kept_edge_embeddings_equal_the_edge_mlp_and_follow_the_weights():
    """A single large graph decoded without gradients reuses its edge embeddings; they must be the MLP's,
    for either value of the dynamic column, and a weight update must not see stale ones."""
    from gnncoord.families import generate_family
    from gnncoord.policy.network import EDGE_CACHE_MIN_ROWS

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    inst = generate_family("roadmap", 400, 8, seed=0)
    batch = build_batch([inst], [np.array(inst.starts)])
    assert batch.edge_attr.shape[0] >= EDGE_CACHE_MIN_ROWS and 0 < float(batch.edge_attr[:, -1].mean()) < 1
    with torch.no_grad():
        direct = policy.edge_in(batch.edge_attr)
        assert torch.allclose(policy.edge_embedding(batch), direct, atol=1e-6)
        assert torch.allclose(policy.edge_embedding(batch), direct, atol=1e-6)  # from the kept embeddings
        assert len(policy._edge_cache) == 1
        policy.edge_in[0].bias.add_(1.0)
        assert torch.allclose(policy.edge_embedding(batch), policy.edge_in(batch.edge_attr), atol=1e-6)
    assert not torch.allclose(policy.edge_in(batch.edge_attr), direct)


def test_edge_rows_with_one_embedding_have_equal_attributes_and_its_gradient():
    """The edge MLP runs once per set of rows that ``edge_twin`` says share attributes (both directions of an
    edge, the four rows of a support pair); the twins must really be equal, and the embedding and its gradient
    the per-row MLP's."""
    instances, positions = random_team_states(3, 12, (6, 14), "dense")
    batch = concat_batches([build_batch([i], [p]) for i, p in zip(instances, positions)])
    twin = batch.edge_twin
    m = instances[0].num_edges
    assert torch.equal(twin[m: 2 * m], torch.arange(m))  # v -> u shares u -> v's embedding
    assert bool((twin[2 * m:] != torch.arange(2 * m, len(twin))).any())  # support rows too
    assert torch.equal(twin[twin], twin)  # every twin is a row with its own embedding
    assert torch.equal(batch.edge_attr[twin], batch.edge_attr)
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).train()
    weights = torch.randn(len(twin), 16)
    grads = []
    for embed in (policy.distinct_edge_embedding, lambda b: policy.edge_in(b.edge_attr)):
        policy.zero_grad()
        out = embed(batch)
        (out * weights).sum().backward()
        grads.append((out.detach(), policy.edge_in[0].weight.grad.clone()))
    assert torch.allclose(grads[0][0], grads[1][0], atol=1e-6)
    assert torch.allclose(grads[0][1], grads[1][1], atol=1e-4)


def test_support_demand_marks_the_support_nodes_of_risky_edges_on_the_teams_reduced_routes():
    """Two routes 0 -> 5: via the risky {1, 2} (cheap when supported from 6) or via the plain 3 - 4. The reduced-cost
    route takes {1, 2}, so node 6 is in demand (once per unfinished agent) and the field counts hops to it; an
    arrived agent asks for nothing, and a policy reading 10 columns never gets the trace."""
    from conftest import make

    from gnncoord.policy.features import DEMAND_REACH, NODE_DIM_BASE

    inst = make(8, [(0, 1, 1.0), (1, 2, 3.0), (2, 5, 1.0), (0, 3, 2.0), (3, 4, 1.0), (4, 5, 2.0), (6, 7, 1.0),
                    (7, 0, 1.0)], [(1, 2, 0.5, (6,))], starts=(0, 0), goals=(5, 5))
    x = build_batch([inst], [np.array([0, 0])]).x.numpy()
    demand, to_demand = np.expm1(x[:, NODE_DIM_BASE]), np.expm1(x[:, NODE_DIM_BASE + 1])
    assert np.allclose(demand, [0, 0, 0, 0, 0, 0, 2, 0])
    scale = float(inst.edge_cost.mean())
    assert np.isclose(to_demand[6], 0) and np.isclose(to_demand[7], 1 / scale) and np.isclose(to_demand[0], 2 / scale)
    x = build_batch([inst], [np.array([5, 0])]).x.numpy()  # one agent arrived
    assert np.isclose(np.expm1(x[6, NODE_DIM_BASE]), 1)
    x = build_batch([inst], [np.array([5, 5])]).x.numpy()  # everybody home: no demand, the field reads "none"
    assert np.allclose(x[:, NODE_DIM_BASE], 0) and np.allclose(np.expm1(x[:, NODE_DIM_BASE + 1]), DEMAND_REACH)
    assert build_batch([inst], [np.array([0, 0])], node_features=NODE_DIM_BASE).x.shape[1] == NODE_DIM_BASE


def test_a_policy_reads_the_node_columns_it_was_built_for():
    from gnncoord.policy.features import NODE_DIM, NODE_DIM_BASE

    instances, positions = random_team_states(5, 4, (6, 12), "moderate")
    batch = build_batch(instances, positions)
    assert batch.x.shape[1] == NODE_DIM
    for columns in (NODE_DIM_BASE, NODE_DIM):
        policy = GNNPolicy(PolicyConfig(hidden=16, layers=2, node_features=columns)).eval()
        assert policy.node_in[0].in_features == columns
        with torch.no_grad():
            short = build_batch(instances, positions, node_features=columns)
            assert torch.allclose(policy(batch), policy(short), atol=1e-6)
    with pytest.raises(ValueError, match="node_features"):
        PolicyConfig(node_features=11)
