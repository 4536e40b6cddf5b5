"""The GNN policy: relabelling equivariance, size independence, masking, and a PPO update that helps."""

import numpy as np
import pytest
import torch

from gnncoord import Instance
from gnncoord.dynamics import action_mask as env_mask
from gnncoord.generator import generate
from gnncoord.policy.features import build_batch
from gnncoord.policy.network import GNNPolicy, PolicyConfig, action_mask, evaluate_actions, masked_distribution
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
                          density=density, seed=s) for s in range(count)]
    return instances, [rng.integers(0, i.num_nodes, size=i.num_agents) for i in instances]


@pytest.mark.parametrize("conv", ["gine", "gatv2", "transformer"])
def test_logits_are_equivariant_under_node_relabelling(conv):
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=3, conv=conv)).eval()
    inst = generate(num_nodes=9, num_agents=3, density="dense", seed=3, support="any", support_cost=0.1,
                    common_endpoints=False, cost_jitter=0.3)
    perm = np.random.default_rng(1).permutation(9)
    twin = relabel(inst, perm)
    positions = np.array([1, 4, 4])
    with torch.no_grad():
        logits, value = policy(build_batch([inst], [positions]))
        logits2, value2 = policy(build_batch([twin], [perm[positions]]))
    n = inst.num_nodes
    mask = env_mask(inst, positions)
    for k in range(3):
        for j in np.flatnonzero(mask[k]):
            mapped = n if j == n else perm[j]
            assert logits[k, j].item() == pytest.approx(logits2[k, mapped].item(), abs=1e-4)
    assert value.item() == pytest.approx(value2.item(), abs=1e-4)


def test_one_set_of_weights_runs_on_any_size_and_team():
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=2)).eval()
    instances = [generate(num_nodes=n, num_agents=k, density="moderate", seed=n + k) for n, k in
                 [(5, 1), (5, 6), (60, 2), (60, 6), (23, 4)]]
    positions = [np.array(i.starts) for i in instances]
    batch = build_batch(instances, positions)
    with torch.no_grad():
        actions, logprob, entropy, value = evaluate_actions(policy, batch, action_mask(batch))
    assert actions.shape == (19,) and logprob.shape == value.shape == (5,)
    assert torch.isfinite(logprob).all() and torch.isfinite(entropy).all() and torch.isfinite(value).all()


def test_masked_actions_have_probability_zero_and_match_the_env():
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(0, 20, (3, 15), "dense")
    batch = build_batch(instances, positions)
    mask = action_mask(batch)
    expected = np.zeros(mask.shape, dtype=bool)
    row = 0
    for inst, pos in zip(instances, positions):
        m = env_mask(inst, pos)
        expected[row: row + inst.num_agents, : inst.num_nodes + 1] = m
        row += inst.num_agents
    assert np.array_equal(mask.numpy(), expected)
    with torch.no_grad():
        logits, _ = policy(batch)
        probs = masked_distribution(logits, mask).probs
    assert torch.all(probs[~mask] == 0)
    assert torch.allclose(probs.sum(dim=1), torch.ones(len(probs)))
    for _ in range(20):
        actions, _, _, _ = evaluate_actions(policy, batch, mask)
        assert mask[torch.arange(len(actions)), actions].all()


def test_ppo_update_on_a_fixed_batch_lowers_its_loss():
    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=32, layers=2))
    args = Args(num_envs=8, num_steps=2)
    instances = [generate(num_nodes=7, num_agents=2, density="moderate", seed=s) for s in range(8)]
    batches = [build_batch(instances, [np.array(i.starts) for i in instances])]
    masks = [action_mask(batches[0])]
    with torch.no_grad():
        actions, old_logprob, _, old_values = evaluate_actions(policy, batches[0], masks[0])
    advantages = torch.linspace(-1, 1, 8)
    returns = old_values + advantages
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    losses, clipfracs = [], []
    for _ in range(15):
        loss, stats = minibatch_loss(policy, args, batches, masks, [actions], old_logprob, advantages, returns,
                                     old_values)
        assert torch.isfinite(loss) and torch.isfinite(stats["kl"])
        losses.append(loss.item())
        clipfracs.append(stats["clipfrac"].item())
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert losses[-1] < losses[0] - 0.05
    assert clipfracs[0] == 0.0 and max(clipfracs) > 0  # the ratio starts at 1, then clipping engages


def test_concatenated_batches_score_like_separate_ones():
    from gnncoord.policy.features import concat_batches, concat_masks

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    groups = [[generate(num_nodes=n, num_agents=k, density="dense", seed=n * k) for n, k in pairs]
              for pairs in ([(5, 2), (8, 3)], [(12, 1)], [(6, 4), (9, 2), (7, 2)])]
    batches = [build_batch(g, [np.array(i.starts) for i in g]) for g in groups]
    masks = [action_mask(b) for b in batches]
    with torch.no_grad():
        separate = [evaluate_actions(policy, b, m, greedy=True) for b, m in zip(batches, masks)]
        actions, logprob, entropy, value = evaluate_actions(policy, concat_batches(batches), concat_masks(masks),
                                                            actions=torch.cat([s[0] for s in separate]))
    assert torch.allclose(logprob, torch.cat([s[1] for s in separate]), atol=1e-5)
    assert torch.allclose(value, torch.cat([s[3] for s in separate]), atol=1e-5)
    assert torch.allclose(entropy, torch.cat([s[2] for s in separate]), atol=1e-5)


def test_decoded_teams_never_idle_and_log_probs_match_teacher_forcing():
    torch.manual_seed(1)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=2)).eval()
    instances, positions = random_team_states(2, 16, (4, 12), "moderate")
    batch = build_batch(instances, positions)
    mask = action_mask(batch)
    generator = torch.Generator().manual_seed(0)
    for _ in range(10):
        with torch.no_grad():
            actions, logprob, _, _ = evaluate_actions(policy, batch, mask, generator=generator)
            _, rescored, _, _ = evaluate_actions(policy, batch, mask, actions=actions)
        assert torch.allclose(logprob, rescored, atol=1e-5)
        assert torch.isfinite(logprob).all()
        moved = (actions != batch.stay_action) & (actions != batch.support_action)
        per_team = torch.zeros(batch.num_graphs).index_add_(0, batch.graph_of_agent, moved.float())
        assert (per_team >= 1).all()  # a joint step in which nobody moves is never chosen


def test_later_agents_see_earlier_support():
    """Flipping agent 0 between stay and support changes agent 1's move scores only on edges it covers."""
    from conftest import make

    torch.manual_seed(0)
    policy = GNNPolicy(PolicyConfig(hidden=16, layers=1)).eval()
    inst = make(4, [(0, 1, 2.0), (1, 2, 1.0), (0, 3, 1.0)], [(0, 1, 0.5, (0,))], starts=(0, 0), goals=(2, 2))
    batch = build_batch([inst], [np.array([0, 0])])
    with torch.no_grad():
        encoded = policy.encode(batch)
        decided = torch.tensor([True, False])
        stay = policy.action_logits(batch, encoded, torch.tensor([0, 0]), decided)
        support = policy.action_logits(batch, encoded, torch.tensor([4, 0]), decided)
    assert torch.equal(stay[0], support[0])  # agent 0 decides first: unaffected
    assert not torch.allclose(stay[1, 1], support[1, 1])  # agent 1's move along the covered risky edge 0-1
