"""The seed's masked PPO with an MLP policy, CleanRL style: single-EG (``positions``) or multi-EG (``full``).

Changes from the seed's recipe, each switchable in :class:`Args` (their effect:
``docs/results/seed_learners*.md``): per-agent heads decide in team order, each seeing the earlier
choices, with the no-idle rule (:class:`Agent`); potential-based shaping towards the goals
(:class:`GoalDistancePotential`); single-EG exploring starts (:func:`exploring_start`) and
self-imitation of the best sampled episodes (:class:`SelfImitationBuffer`); the single-EG answer
is the cheapest greedy rollout seen after any update, over ``restarts`` independent runs. The
greedy rollout never re-enters a joint state (:func:`greedy_rollout`)."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn

from ..arguments import Parser, UsageError, add_dataclass_flags
from ..dynamics import joint_step, replay
from ..envs import TeamCoordEnv
from ..instance import Instance, load_instances
from ..policy.masking import masked_logits
from ..reward import RewardConfig
from ..seed_distribution import ladder_instances, training_pool
from ..solvers.anytime import WRAP_UP_SHARE
from ..solvers.base import SolveResult, finish
from ..solvers.clock import BudgetExceeded
from ..solvers.tables import nominal_shortest_paths
from ..threads import single_thread
from ..training.objective import (
    PPOHyperparameters,
    clipped_ppo_loss,
    explained_variance,
    generalised_advantages,
    gradient_step,
)
from .qlearning import solver_reward


@dataclass
class Args(PPOHyperparameters):
    """Everything one training run depends on; ``python -m gnncoord.seed_learners.ppo_mlp --help`` lists them."""

    exp_name: str = "ppo_mlp"
    """Experiment name, part of the TensorBoard run directory."""
    seed: int = 0
    """Seeds torch and the numpy Generator that seeds the environments and shuffles minibatches."""
    instance: str | None = None
    """Single-EG: path of the instance file (first instance of a ``.jsonl``); None = multi-EG."""
    num_nodes: int = 5
    """Multi-EG: nodes of every random EG (``full`` observations need a fixed ``n``)."""
    num_agents: int = 2
    """Multi-EG: team size of every random EG."""
    density: str = "moderate"
    """Multi-EG: generator density class (sparse, moderate, dense)."""
    distribution: str = "generator"
    """Multi-EG: ``generator`` (random EGs of ``density``), ``seed`` (the seed paper's distribution,
    :mod:`gnncoord.seed_distribution`: all of it at <= 6 nodes, else 20,000 draws from ``seed``) or
    ``ladder`` (the seed's public 10-node code: one 2 x 5 ladder graph, every choice of 4 risky edges)."""
    observation: str = "full"
    """Multi-EG observation mode: ``full`` (dense ADJ and n^3 SUP), ``edges`` (per-pair costs and
    support lists) or ``local`` (``edges`` plus each agent's own moves and whether they are supported
    now); see :mod:`gnncoord.envs.team_coord`."""
    multi_exploring_starts: float = 0.0
    """Multi-EG: probability that a training episode starts from a uniformly random joint state of its
    freshly drawn EG (not the goals) instead of the starts; 0 = off (see ``exploring_starts``)."""
    total_timesteps: int = 1_000_000
    """Most environment steps (summed over the parallel copies) before training stops."""
    time_limit: float | None = None
    """Wall-clock seconds for training plus its greedy rollouts; None = no limit."""
    ent_coef: float = 0.2
    """Weight of the entropy bonus; 20x CleanRL's 0.01, tuned single-EG together with
    ``exploring_starts``: with 0.05 the policy turns deterministic within about 300 updates, before
    the critic has learnt that supported crossings pay, even in states one step from the goals.
    (Multi-EG runs inherit it untuned.)"""
    learning_rate: float = 1e-3
    """Adam step size at the start (annealed linearly to 0 over ``total_timesteps`` when ``anneal_lr``)."""
    num_envs: int = 8
    """Parallel environment copies, stepped in one numpy batch of observations."""
    num_steps: int = 32
    """Steps per copy per rollout; batch size is ``num_envs * num_steps``."""
    anneal_lr: bool = True
    """Anneal the learning rate with the iteration count (not with wall time: keeps runs reproducible)."""
    hidden_size: int = 64
    """Width of the two hidden layers of actor and critic."""
    autoregressive: bool = True
    """Agents decide in team order, each seeing its predecessors' choices, with the no-idle rule
    (see :class:`Agent`); False = the seed's independent per-agent heads."""
    potential_shaping: bool = True
    """Add ``gamma * phi(s') - phi(s)`` with ``phi = -(sum of supported distances to the goals)`` to
    every reward. Potential-based shaping leaves the optimal policies unchanged (Ng, Harada and
    Russell 1999) and turns "walk towards the goals" into the default, which random exploration
    alone does not find on sparse graphs."""
    goal_bonus: float | None = None
    """r_g on reaching the goals. None: single-EG uses qlearning.solver_reward's instance-scaled bonus
    (with SPEC's 10 and gamma 0.95 staying put forever beats a long trip to the goal); multi-EG 10 + 4 n."""
    max_steps: int | None = None
    """Episode truncation horizon; None = the env's default (4 n)."""
    stop_window: int = 100
    """Single-EG stopping rule: stop once the greedy rollouts after the last this-many updates all
    reached the goals with returns within ``stop_tolerance`` of each other."""
    stop_tolerance: float = 0.2
    """See ``stop_window`` (the seed's 0.2, as in the Q-learner)."""
    min_updates: int = 300
    """Never stop by the stopping rule before this many updates."""
    self_imitation: bool = True
    """Single-EG: self-imitation learning (Oh et al. 2018; :class:`SelfImitationBuffer`). After every
    PPO update, one gradient step on the best episodes sampled so far, each step weighted by how
    much its return beats the critic. Without it, the policy commits to the nominal route within
    about 20 updates, and a cheaper supported detour sampled before then is never reinforced. Alone it
    cannot help where random play never samples the whole detour (two leapfrogs in a row); with
    ``exploring_starts`` it rarely has to."""
    sil_episodes: int = 16
    """Distinct goal-reaching episodes the self-imitation buffer keeps (the highest returns)."""
    sil_coef: float = 3.0
    """Weight of the self-imitation policy term ``-log pi(a|s) * max(R - V(s), 0)``; 3 rather than
    the paper's 1: with 1, one development instance (seed 40003) still settled on the nominal route."""
    sil_value_coef: float = 0.01
    """Weight of the self-imitation value term ``max(R - V(s), 0)^2 / 2`` (the paper's 0.01)."""
    exploring_starts: float = 0.8
    """Single-EG: probability that a training episode starts from a uniformly random joint state
    (not the goals) instead of the starts (Sutton and Barto's exploring starts). Without them the
    states along a supported detour are visited only once the policy already takes the detour, so
    the critic never learns that it pays. The greedy answer, the self-imitation buffer and the
    ``charts/`` episode curves still use episodes from the starts only."""
    restarts: int = 2
    """``solve --method ppo-mlp`` only: independent runs (run ``r`` seeded ``seed + r``) sharing the
    time limit; the answer is the cheapest plan of any. A run that misses the supported detour
    commits to the nominal route within a few hundred updates and stays there (entropy gone), so a
    fresh start is a better use of the budget than more updates."""
    log_dir: str | None = "runs"
    """TensorBoard root; the run goes to ``{log_dir}/{env}__{exp_name}__{seed}__{time}``. None = no logging."""


class Agent(nn.Module):
    """Separate actor and critic MLPs; the actor has one categorical head of ``n + 1`` logits per agent.

    ``autoregressive`` (the default): agents decide in team order and agent ``k``'s head also reads
    one-hots of the actions agents ``0..k-1`` chose, so the team can coordinate a support manoeuvre
    (mover and supporter) within one step; with independent heads each agent's marginal is all PPO
    can shape and the greedy team deadlocks or never discovers support. It also enables the "no
    idle team step" rule: a joint step in which nobody moves leaves the state unchanged at a cost
    >= 0, so it is never part of an optimal plan, and the last agent must move when nobody before it
    did. That rule removes "stay forever", the cheapest-looking policy early in training.
    """

    def __init__(self, obs_size: int, num_agents: int, num_actions: int, hidden: int = 64,
                 autoregressive: bool = True):
        super().__init__()
        self.num_agents, self.num_actions, self.autoregressive = num_agents, num_actions, autoregressive
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_size, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, 1), std=1.0))
        self.actor = nn.Sequential(layer_init(nn.Linear(obs_size, hidden)), nn.Tanh(),
                                   layer_init(nn.Linear(hidden, hidden)), nn.Tanh())
        if autoregressive:
            context = num_agents + num_agents * num_actions  # which agent decides + earlier choices
            # small last layer: the first policy is near uniform over each agent's valid actions
            self.head = nn.Sequential(layer_init(nn.Linear(hidden + context, hidden)), nn.Tanh(),
                                      layer_init(nn.Linear(hidden, num_actions), std=0.01))
        else:
            self.head = layer_init(nn.Linear(hidden, num_agents * num_actions), std=0.01)

    def get_value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def masked_log_probs(self, obs: torch.Tensor, masks: torch.Tensor, actions: torch.Tensor | None = None,
                         positions: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, N, n + 1)`` per-agent log-probabilities; invalid actions get probability 0.

        Autoregressive: agent ``k``'s row is conditioned on ``actions[:, :k]`` (teacher forcing;
        default: everyone stays), and ``positions`` (``(B, N)``) switches the no-idle rule on.
        """
        return self.log_probs_from_hidden(self.actor(obs), masks, actions, positions)

    def log_probs_from_hidden(self, hidden: torch.Tensor, masks: torch.Tensor, actions: torch.Tensor | None,
                              positions: torch.Tensor | None) -> torch.Tensor:
        """:meth:`masked_log_probs` given the actor trunk's output (decoding reuses it agent after agent)."""
        if not self.autoregressive:
            logits = self.head(hidden).view(-1, self.num_agents, self.num_actions)
            return masked_log_softmax(logits, masks)
        if actions is None:
            actions = positions if positions is not None else torch.zeros(masks.shape[:2], dtype=torch.long)
        N = self.num_agents
        earlier = torch.tril(torch.ones(N, N, dtype=hidden.dtype), diagonal=-1)  # [k, j] = 1 when j < k
        chosen = nn.functional.one_hot(actions, self.num_actions).to(hidden.dtype)  # (B, N, A)
        context = (earlier[None, :, :, None] * chosen[:, None, :, :]).flatten(2)  # (B, N, N * A)
        who = torch.eye(N, dtype=hidden.dtype).expand(len(hidden), N, N)
        logits = self.head(torch.cat([hidden[:, None, :].expand(-1, N, -1), who, context], dim=-1))
        return masked_log_softmax(logits, self.team_masks(masks, actions, positions))

    def team_masks(self, masks: torch.Tensor, actions: torch.Tensor, positions: torch.Tensor | None) -> torch.Tensor:
        """The env's masks plus the no-idle rule for the last agent (given the earlier agents' ``actions``)."""
        if positions is None:
            return masks
        support = self.num_actions - 1
        moved = (actions != positions) & (actions != support)
        forced = ~moved[:, :-1].any(-1)  # (B,): nobody before the last agent moved
        last = masks[:, -1].clone()
        rows = torch.arange(len(masks))
        last[rows, positions[:, -1]] &= ~forced
        last[:, support] &= ~forced
        return torch.cat([masks[:, :-1], last[:, None]], dim=1)

    def act(self, obs: torch.Tensor, masks: torch.Tensor, positions: torch.Tensor | None = None,
            greedy: bool = False, generator: torch.Generator | None = None) -> torch.Tensor:
        """A joint action per row, sampled (or argmax) agent by agent in team order."""
        hidden = self.actor(obs)
        if not self.autoregressive:
            log_probs = self.log_probs_from_hidden(hidden, masks, None, None)
            return log_probs.argmax(-1) if greedy else sample_actions(log_probs, generator)
        actions = positions.clone() if positions is not None else torch.zeros(masks.shape[:2], dtype=torch.long)
        for k in range(self.num_agents):
            # rows k+1.. are conditioned on placeholders here; only row k is read
            log_probs = self.log_probs_from_hidden(hidden, masks, actions, positions)[:, k]
            actions[:, k] = log_probs.argmax(-1) if greedy else sample_actions(log_probs, generator)
        return actions

    def get_action_and_value(self, obs, masks, action=None, positions=None):
        """Sample (or score the given) joint action: ``(action, joint log-prob, entropy, value)``."""
        if action is None:
            action = self.act(obs, masks, positions)
        log_probs = self.masked_log_probs(obs, masks, action, positions)
        joint_log_prob = log_probs.gather(-1, action.unsqueeze(-1)).squeeze(-1).sum(-1)
        valid = self.team_masks(masks, action, positions) if self.autoregressive else masks
        return action, joint_log_prob, masked_entropy(log_probs, valid).sum(-1), self.get_value(obs)


def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


def masked_log_softmax(logits: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    return torch.log_softmax(masked_logits(logits, masks), dim=-1)


def sample_actions(log_probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """One action per row of the last axis; ``torch.multinomial`` never draws a probability-0 entry."""
    flat = log_probs.exp().reshape(-1, log_probs.shape[-1])
    return torch.multinomial(flat, 1, generator=generator).view(log_probs.shape[:-1])


def masked_entropy(log_probs: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """Entropy of each categorical over its valid actions only (masked entries contribute nothing)."""
    p_log_p = log_probs.exp() * log_probs
    return -torch.where(masks, p_log_p, torch.zeros_like(p_log_p)).sum(-1)


def ppo_update(agent: Agent, optimizer: torch.optim.Optimizer, batch: dict[str, torch.Tensor], args: Args,
               rng: np.random.Generator, deadline: float = math.inf) -> dict[str, float]:
    """``update_epochs`` passes of clipped PPO over one rollout batch (flattened, masks included); after
    the first, none starts once ``deadline`` (a ``time.perf_counter()`` value) has passed."""
    batch_size = len(batch["obs"])
    minibatch_size = max(1, batch_size // args.num_minibatches)
    clipfracs, approx_kl, old_approx_kl = [], torch.tensor(0.0), torch.tensor(0.0)
    for epoch in range(args.update_epochs):
        if epoch and time.perf_counter() > deadline:
            break
        order = rng.permutation(batch_size)
        for start in range(0, batch_size, minibatch_size):
            idx = torch.from_numpy(order[start:start + minibatch_size])
            # the stored masks are re-applied: the new policy is scored on the same valid sets
            _, new_log_prob, entropy, new_value = agent.get_action_and_value(
                batch["obs"][idx], batch["masks"][idx], batch["actions"][idx], batch["positions"][idx])
            loss, terms = clipped_ppo_loss(new_log_prob, batch["log_probs"][idx], batch["advantages"][idx], new_value,
                                           batch["values"][idx], batch["returns"][idx], entropy, args)
            pg_loss, v_loss, entropy_loss = terms["pg"], terms["v"], terms["entropy"]
            approx_kl, old_approx_kl = terms["kl"], terms["old_kl"]
            clipfracs.append(terms["clipfrac"].item())
            gradient_step(optimizer, loss, agent.parameters(), args.max_grad_norm)
        if args.target_kl is not None and approx_kl > args.target_kl:
            break

    return {"value_loss": v_loss.item(), "policy_loss": pg_loss.item(), "entropy": entropy_loss.item(),
            "old_approx_kl": old_approx_kl.item(), "approx_kl": approx_kl.item(),
            "clipfrac": float(np.mean(clipfracs)), "loss": loss.item(),
            "explained_variance": explained_variance(batch["values"].numpy(), batch["returns"].numpy())}


class SelfImitationBuffer:
    """The ``capacity`` distinct goal-reaching episodes with the highest returns, as flat tensors.

    Episodes are compared by their discounted return from the start. Shaping adds the same
    constant ``-phi(start)`` to every episode's return, so the ranking is that of the reward alone.
    An episode is stored with the discounted return from every one of its steps. Duplicates (same
    action sequence) are kept once, so that one lucky route cannot fill the buffer.
    """

    def __init__(self, capacity: int, gamma: float):
        self.capacity, self.gamma = capacity, gamma
        self.episodes: list[tuple[float, tuple, dict[str, torch.Tensor]]] = []
        self._batch: dict[str, torch.Tensor] | None = None

    def add(self, steps: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, float]]) -> None:
        """Offer one finished episode: ``(obs, masks, positions, action, reward)`` per step."""
        returns, running = [], 0.0
        for *_, reward in reversed(steps):
            running = reward + self.gamma * running
            returns.append(running)
        returns.reverse()
        key = tuple(tuple(step[3].tolist()) for step in steps)
        if any(k == key for _, k, _ in self.episodes):
            return
        if len(self.episodes) == self.capacity and returns[0] <= self.episodes[-1][0]:
            return
        tensors = {"obs": torch.stack([s[0] for s in steps]), "masks": torch.stack([s[1] for s in steps]),
                   "positions": torch.stack([s[2] for s in steps]), "actions": torch.stack([s[3] for s in steps]),
                   "returns": torch.tensor(returns, dtype=torch.float32)}
        self.episodes.append((returns[0], key, tensors))
        self.episodes.sort(key=lambda e: -e[0])  # stable: among equal returns the older episode stays first
        del self.episodes[self.capacity:]
        self._batch = None

    def batch(self) -> dict[str, torch.Tensor] | None:
        """Every stored step, concatenated (None while empty)."""
        if self._batch is None and self.episodes:
            self._batch = {k: torch.cat([e[2][k] for e in self.episodes]) for k in self.episodes[0][2]}
        return self._batch


def self_imitation_update(agent: Agent, optimizer: torch.optim.Optimizer, buffer: SelfImitationBuffer,
                          args: Args) -> dict[str, float]:
    """One full-batch step of SIL's loss on the buffer: imitate the stored actions where their return beat V."""
    batch = buffer.batch()
    if batch is None:
        return {"sil_loss": 0.0, "sil_active": 0.0}
    _, log_prob, _, value = agent.get_action_and_value(batch["obs"], batch["masks"], batch["actions"],
                                                       batch["positions"])
    gap = (batch["returns"] - value).clamp(min=0.0)
    loss = -(log_prob * gap.detach()).mean() * args.sil_coef + args.sil_value_coef * 0.5 * (gap ** 2).mean()
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
    optimizer.step()
    return {"sil_loss": loss.item(), "sil_active": float((gap > 0).float().mean())}


def make_envs(args: Args, instance: Instance | None, rng: np.random.Generator) -> list[TeamCoordEnv]:
    if instance is not None:
        bonus = solver_reward(instance).goal_bonus if args.goal_bonus is None else args.goal_bonus
        reward = RewardConfig(goal_bonus=bonus, gamma=args.gamma)
        return [TeamCoordEnv(instance, "positions", max_steps=args.max_steps, reward=reward)
                for _ in range(args.num_envs)]
    bonus = 10.0 + 4.0 * args.num_nodes if args.goal_bonus is None else args.goal_bonus
    reward = RewardConfig(goal_bonus=bonus, gamma=args.gamma)
    if args.distribution not in ("generator", "seed", "ladder"):
        raise ValueError(f"distribution must be generator, seed or ladder, got {args.distribution!r}")
    if args.observation not in ("full", "edges", "local"):
        raise ValueError(f"observation must be full, edges or local, got {args.observation!r}")
    if args.distribution in ("seed", "ladder"):

        if args.distribution == "ladder":
            if args.num_nodes != 10:
                raise ValueError(f"distribution 'ladder' has 10 nodes, got num_nodes={args.num_nodes}")
            pool = ladder_instances(args.num_agents)
        else:
            pool = training_pool(args.num_nodes, args.num_agents, args.seed)
        envs = [TeamCoordEnv(None, args.observation, max_steps=args.max_steps, reward=reward, instances=pool)
                for _ in range(args.num_envs)]
    else:
        envs = [TeamCoordEnv(None, args.observation, max_steps=args.max_steps, reward=reward, num_nodes=args.num_nodes,
                             num_agents=args.num_agents, density=args.density) for _ in range(args.num_envs)]
    for env in envs:  # each copy draws its own sequence of random EGs
        env.reset(seed=int(rng.integers(2**31)))
    return envs


class GoalDistancePotential:
    """``phi(s) = -sum_k d~(v_k, g_k)``, ``d~`` the distance with every risky edge at its reduced cost.

    The optimistic (supported) distance rather than the nominal one: shaping then points along the
    routes that pay off once teammates support, which the nominal distance would steer away from.
    Cached per instance (the multi-EG envs resample theirs).
    """

    def __init__(self):
        self._cache: dict[int, tuple[Instance, np.ndarray]] = {}

    def __call__(self, env: TeamCoordEnv) -> float:
        inst = env.instance
        cached = self._cache.get(id(inst))
        if cached is None or cached[0] is not inst:
            dist, _ = nominal_shortest_paths(inst, inst.edge_reduced_cost)
            cached = (inst, dist[:, inst.goals].T)  # (N, n): distance of each node to agent k's goal
            if len(self._cache) > 1024:
                self._cache.clear()
            self._cache[id(inst)] = cached
        return -float(cached[1][np.arange(inst.num_agents), env.positions].sum())


def exploring_start(rng: np.random.Generator, num_nodes: int, goals: np.ndarray, probability: float) -> np.ndarray | None:
    """With ``probability``, a uniformly random joint state other than ``goals``; else None (the starts)."""
    if probability <= 0 or rng.random() >= probability:
        return None
    while True:  # rejection: the goal state is one of n^N, so this rarely loops
        positions = rng.integers(num_nodes, size=len(goals))
        if not np.array_equal(positions, goals):
            return positions


#: Sampled joint actions tried where the greedy one would re-enter a visited state.
ESCAPE_SAMPLES = 16


def greedy_rollout(agent: Agent, env: TeamCoordEnv, break_cycles: bool = True, deadline: float = math.inf,
                   **reset_options) -> tuple[list[list[int]], float, bool]:
    """Argmax, agent by agent, until the goals, truncation or ``deadline`` (a ``time.perf_counter()``
    value): ``(plan, return, reached)``.

    ``break_cycles``: as in :func:`gnncoord.rollout.run_policy`, a greedy policy that re-enters a
    joint state loops until truncation, and no optimal plan needs a revisit; there the most probable
    of :data:`ESCAPE_SAMPLES` sampled joint actions that leads somewhere new is taken (a generator
    seeded with 0: the rollout stays deterministic and leaves torch's global stream alone).
    """
    obs, _ = env.reset(**reset_options)
    plan, ret = [], 0.0
    visited = {env.positions.tobytes()}
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for _ in range(env.max_steps):
            if time.perf_counter() > deadline:
                break
            state = (torch.from_numpy(obs)[None], torch.from_numpy(env.action_masks())[None],
                     torch.from_numpy(env.positions)[None])
            action = agent.act(*state, greedy=True)[0].numpy()
            if break_cycles and joint_step(env.instance, env.positions, action).next_positions.tobytes() in visited:
                action = escape(agent, env, state, visited, generator, default=action)
            plan.append(action.tolist())
            obs, reward, terminated, truncated, _ = env.step(action)
            visited.add(env.positions.tobytes())
            ret += reward
            if terminated:
                return plan, ret, True
            if truncated:
                break
    return plan, ret, False


def escape(agent: Agent, env: TeamCoordEnv, state, visited: set, generator: torch.Generator,
           default: np.ndarray) -> np.ndarray:
    """The most probable of :data:`ESCAPE_SAMPLES` sampled joint actions leading to an unvisited state."""
    obs, masks, positions = (t.expand(ESCAPE_SAMPLES, *t.shape[1:]) for t in state)
    actions = agent.act(obs, masks, positions, generator=generator)
    _, log_prob, _, _ = agent.get_action_and_value(obs, masks, actions, positions)
    best, best_log_prob = default, -math.inf
    for action, lp in zip(actions.numpy(), log_prob.tolist()):
        if lp > best_log_prob and joint_step(env.instance, env.positions, action).next_positions.tobytes() not in visited:
            best, best_log_prob = action, lp
    return best


def train(args: Args, instance: Instance | None = None) -> tuple[Agent, dict]:
    """Train on ``instance`` (single-EG) or on random EGs (multi-EG, ``instance`` None)."""
    with single_thread():
        return run_training(args, instance)


class Rollouts:
    """The env copies, their rollout storage and the state carried between rollouts (CleanRL's buffers).

    Masks are stored so that the update scores actions against the same valid sets. Episodes that begin
    on the instance's starts (not on an exploring start) are the ones the curves describe and the ones
    self-imitation ranks."""

    def __init__(self, args: Args, instance: Instance | None, envs: list, agent: Agent, rng: np.random.Generator,
                 sil_buffer: SelfImitationBuffer | None):
        self.args, self.envs, self.agent, self.rng, self.sil_buffer = args, envs, agent, rng, sil_buffer
        T, E = args.num_steps, args.num_envs
        self.n, self.N = envs[0].instance.num_nodes, envs[0].instance.num_agents
        n, N = self.n, self.N
        self.obs_size = envs[0].observation_space.shape[0]
        self.obs = torch.zeros((T, E, self.obs_size))
        self.masks = torch.zeros((T, E, N, n + 1), dtype=torch.bool)
        self.actions = torch.zeros((T, E, N), dtype=torch.long)
        self.positions = torch.zeros((T, E, N), dtype=torch.long)
        self.log_probs, self.rewards, self.dones, self.values = (torch.zeros((T, E)) for _ in range(4))
        self.single_goals = np.asarray(instance.goals) if instance is not None else None
        self.from_start = [True] * E  # whether each copy's episode began on the instance's starts
        self.running_episodes: list[list] = [[] for _ in range(E)]  # this episode's steps so far, per copy
        self.potential = GoalDistancePotential()
        self.next_obs = torch.from_numpy(np.stack([self.reset_env(e) for e in range(E)]))
        self.next_mask = torch.from_numpy(np.stack([env.action_masks() for env in envs]))
        self.next_positions = torch.from_numpy(np.stack([env.positions for env in envs]))
        self.next_done = torch.zeros(E)
        self.episode_returns, self.episode_costs, self.episode_success = [], [], []
        self.env_steps = 0

    def reset_env(self, e: int) -> np.ndarray:
        args, env, n = self.args, self.envs[e], self.n
        if self.single_goals is None:  # multi-EG: draw the EG first, then maybe a random state of it
            obs = env.reset()[0]
            start = exploring_start(self.rng, n, np.asarray(env.instance.goals), args.multi_exploring_starts)
            self.from_start[e] = start is None
            if start is None:
                return obs
            return env.reset(options={"instance": env.instance, "positions": start})[0]
        start = exploring_start(self.rng, n, self.single_goals, args.exploring_starts)
        self.from_start[e] = start is None
        return env.reset(options=None if start is None else {"positions": start})[0]

    def collect(self, deadline: float) -> bool:
        """Fill the storage with ``num_steps`` steps of every copy (counted in ``env_steps``); False when
        ``deadline`` passed first (a partial rollout is no batch)."""
        args, agent = self.args, self.agent
        for step in range(args.num_steps):
            if time.perf_counter() > deadline:
                return False
            self.env_steps += args.num_envs
            self.obs[step], self.masks[step], self.dones[step] = self.next_obs, self.next_mask, self.next_done
            self.positions[step] = self.next_positions
            with torch.no_grad():
                action, log_prob, _, value = agent.get_action_and_value(self.next_obs, self.next_mask,
                                                                        positions=self.next_positions)
            self.actions[step], self.log_probs[step], self.values[step] = action, log_prob, value
            self.rewards[step] = torch.from_numpy(self.step_envs(action)).float()
        return True

    def step_envs(self, action: torch.Tensor) -> np.ndarray:
        """One step of every copy (resetting the ones that end); the rewards, time-outs bootstrapped."""
        args, E = self.args, self.args.num_envs
        rewards, dones, observations, masks, truncated_obs = np.zeros(E), np.zeros(E), [], [], {}
        for e, env in enumerate(self.envs):
            phi_before = self.potential(env) if args.potential_shaping else 0.0
            o, r, terminated, truncated, info = env.step(action[e].numpy())
            if args.potential_shaping:
                r += args.gamma * self.potential(env) - phi_before  # phi is 0 on the goals
            rewards[e], dones[e] = r, terminated or truncated
            if self.sil_buffer is not None and self.from_start[e]:  # only episodes from the starts are ranked
                self.running_episodes[e].append((self.next_obs[e], self.next_mask[e], self.next_positions[e],
                                                 action[e], r))
                if terminated:
                    self.sil_buffer.add(self.running_episodes[e])
                if terminated or truncated:
                    self.running_episodes[e] = []
            if (terminated or truncated) and self.from_start[e]:  # curves describe the task, not the exploration
                self.episode_returns.append(info["episode_return"])
                self.episode_success.append(info["is_success"])
                if info["is_success"]:
                    self.episode_costs.append(info["episode_team_cost"])
            if terminated or truncated:
                if truncated and not terminated:
                    truncated_obs[e] = o
                o = self.reset_env(e)
            observations.append(o)
            masks.append(env.action_masks())
        if truncated_obs:
            # A time-out is not a terminal state: bootstrap with the value of where it stopped.
            with torch.no_grad():
                final_values = self.agent.get_value(torch.from_numpy(np.stack(list(truncated_obs.values()))))
            for e, v in zip(truncated_obs, final_values.tolist()):
                rewards[e] += args.gamma * v
        self.next_obs = torch.from_numpy(np.stack(observations))
        self.next_mask = torch.from_numpy(np.stack(masks))
        self.next_positions = torch.from_numpy(np.stack([env.positions for env in self.envs]))
        self.next_done = torch.from_numpy(dones).float()
        return rewards

    def batch(self) -> dict:
        """The rollout as one flat batch with its advantages and returns.

        GAE is bootstrapped from the state after the rollout; ``dones[t]`` (CleanRL's) marks step t as an
        episode's first, so the episode of step t ended there when ``dones[t + 1]`` is set."""
        args, N, n = self.args, self.N, self.n
        size = args.num_steps * args.num_envs
        with torch.no_grad():
            next_value = self.agent.get_value(self.next_obs)
            ended = torch.cat([self.dones[1:], self.next_done[None]])
            advantages, returns = generalised_advantages(self.rewards, self.values, next_value, ended, args.gamma,
                                                         args.gae_lambda)
        return {"obs": self.obs.reshape(size, self.obs_size), "masks": self.masks.reshape(size, N, n + 1),
                "actions": self.actions.reshape(size, N), "positions": self.positions.reshape(size, N),
                "log_probs": self.log_probs.reshape(-1), "advantages": advantages.reshape(-1),
                "returns": returns.reshape(-1), "values": self.values.reshape(-1)}

    def finished_episodes(self) -> tuple[list, list, list]:
        """The returns, costs (of successes) and successes of the episodes from the starts since the last call."""
        out = self.episode_returns, self.episode_costs, self.episode_success
        self.episode_returns, self.episode_costs, self.episode_success = [], [], []
        return out


def make_writer(args: Args, instance: Instance | None, n: int, N: int):
    """A TensorBoard writer under ``args.log_dir`` named after the env (None without a log dir)."""
    if args.log_dir is None:
        return None
    # imported on use: torch loads only on learned paths
    from torch.utils.tensorboard import SummaryWriter

    family = {"seed": "seeddist", "ladder": "ladder"}.get(args.distribution, args.density)
    env_name = f"single-{instance.name or f'n{n}'}" if instance is not None else f"multi-n{n}-N{N}-{family}"
    env_name = "".join(c if c.isalnum() or c in "-_." else "_" for c in env_name)
    writer = SummaryWriter(f"{args.log_dir}/{env_name}__{args.exp_name}__{args.seed}__{int(time.time())}")
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(
        f"|{k}|{v}|" for k, v in dataclasses.asdict(args).items()))
    return writer


def log_update(writer, step: int, optimizer, episodes: tuple[list, list, list], stats: dict, greedy, sps: int) -> None:
    """CleanRL's TensorBoard tags: ``charts/`` for the run (and the greedy rollout), ``losses/`` for the update."""
    episode_returns, episode_costs, episode_success = episodes
    writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], step)
    if episode_returns:
        writer.add_scalar("charts/episodic_return", float(np.mean(episode_returns)), step)
        writer.add_scalar("charts/success_rate", float(np.mean(episode_success)), step)
    if episode_costs:
        writer.add_scalar("charts/episodic_team_cost", float(np.mean(episode_costs)), step)
    if greedy is not None:
        writer.add_scalar("charts/greedy_return", greedy[0], step)
        writer.add_scalar("charts/greedy_reached", float(greedy[1]), step)
    for key in ("value_loss", "policy_loss", "entropy", "old_approx_kl", "approx_kl", "clipfrac",
                "explained_variance", "sil_loss", "sil_active"):
        if key in stats:
            writer.add_scalar(f"losses/{key}", stats[key], step)
    writer.add_scalar("charts/SPS", sps, step)


def converged(args: Args, iteration: int, greedy_history: list[tuple[float, bool]]) -> bool:
    """The stopping rule: the last ``stop_window`` greedy rollouts all reached the goals with returns within
    ``stop_tolerance`` of each other (after at least ``min_updates`` updates)."""
    window = greedy_history[-args.stop_window:]
    return (iteration >= args.min_updates and len(window) == args.stop_window and all(r for _, r in window)
            and max(g for g, _ in window) - min(g for g, _ in window) < args.stop_tolerance)


def run_training(args: Args, instance: Instance | None) -> tuple[Agent, dict]:
    """The CleanRL loop: collect a rollout, GAE, PPO update, log, check the stopping rule."""
    started = time.perf_counter()
    # Training stops at the limit less the anytime methods' wrap-up share, checked at every rollout step;
    # the greedy rollout after each update may run until the limit.
    deadline = math.inf if args.time_limit is None else started + (1 - WRAP_UP_SHARE) * args.time_limit
    limit = math.inf if args.time_limit is None else started + args.time_limit
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    envs = make_envs(args, instance, rng)
    eval_env = TeamCoordEnv(instance, "positions", max_steps=args.max_steps,
                            reward=envs[0].reward_config) if instance is not None else None
    n, N = envs[0].instance.num_nodes, envs[0].instance.num_agents
    agent = Agent(envs[0].observation_space.shape[0], N, n + 1, args.hidden_size, args.autoregressive)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    writer = make_writer(args, instance, n, N)
    sil_buffer = SelfImitationBuffer(args.sil_episodes, args.gamma) if args.self_imitation and instance is not None else None
    rollouts = Rollouts(args, instance, envs, agent, rng, sil_buffer)

    num_iterations = max(1, args.total_timesteps // (args.num_steps * args.num_envs))
    greedy_history, stop_reason = [], "total_timesteps"
    best_plan, best_cost = None, math.inf  # cheapest greedy plan that reached the goals (single-EG)
    stats: dict = {}
    updates = 0
    for iteration in range(1, num_iterations + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = (1.0 - (iteration - 1.0) / num_iterations) * args.learning_rate
        complete = rollouts.collect(deadline)
        global_step = rollouts.env_steps
        if not complete:
            stop_reason = "time_limit"
            break
        stats = ppo_update(agent, optimizer, rollouts.batch(), args, rng, deadline)
        updates += 1
        if sil_buffer is not None:
            stats.update(self_imitation_update(agent, optimizer, sil_buffer, args))

        greedy = None
        if eval_env is not None:
            greedy_plan, greedy_return, reached = greedy_rollout(agent, eval_env, deadline=limit)
            greedy = (greedy_return, reached)
            greedy_history.append(greedy)
            if reached and (cost := replay(instance, greedy_plan).cost) < best_cost:
                best_plan, best_cost = greedy_plan, cost
            stats.update(greedy_return=greedy_return, greedy_reached=float(reached))
        episodes = rollouts.finished_episodes()
        if writer is not None:
            log_update(writer, global_step, optimizer, episodes, stats, greedy,
                       int(global_step / (time.perf_counter() - started)))
        stats.update(success_rate=float(np.mean(episodes[2])) if episodes[2] else 0.0)

        if converged(args, iteration, greedy_history):
            stop_reason = "converged"
            break
        if time.perf_counter() > deadline:
            stop_reason = "time_limit"
            break
    if writer is not None:
        writer.close()
    stats.setdefault("success_rate", 0.0)  # (no update at all: the limit passed during the first rollout)
    stats.update(iterations=updates, global_step=rollouts.env_steps, stop=stop_reason,
                 train_time_s=time.perf_counter() - started, best_plan=best_plan, best_cost=best_cost)
    return agent, stats


def solve_ppo_mlp(inst: Instance, *, time_limit: float | None = None, seed: int = 0,
                  overrides: dict | None = None, **_ignored) -> SolveResult:
    """``gnncoord solve --method ppo-mlp``: ``Args.restarts`` single-EG trainings plus greedy rollouts, timed together.

    ``overrides``: :class:`Args` fields to change (ablations, e.g. ``{"autoregressive": False}``).
    :class:`BudgetExceeded` when no run's greedy rollout reached the goals within the budget.
    """
    started = time.perf_counter()
    if inst.starts == inst.goals:
        return finish(inst, "ppo-mlp", [], optimal=False, started=started, proves=False)
    args = Args(**{"seed": seed, "time_limit": time_limit, "log_dir": None, **(overrides or {})})
    best_plan, best_cost, runs = None, math.inf, []
    with single_thread():
        for run in range(max(1, args.restarts)):
            left = None if time_limit is None else time_limit - (time.perf_counter() - started)
            if run and left is not None and left <= max(0.02 * time_limit, 1.5 * runs[-1]["train_time_s"]
                                                        / max(1, runs[-1]["iterations"])):
                break  # the first run always starts; another one only with time for an update of the last one
            run_args = dataclasses.replace(args, seed=args.seed + run, time_limit=left)
            _, stats = run_training(run_args, inst)
            # The greedy rollout is scored after every update, the final policy's included; the run's answer
            # is the cheapest (PPO's policy can drift away from a plan).
            if stats["best_plan"] is not None and stats["best_cost"] < best_cost:
                best_plan, best_cost = stats["best_plan"], stats["best_cost"]
            runs.append({k: stats[k] for k in ("iterations", "global_step", "stop", "train_time_s", "success_rate")})
    stats = {"runs": len(runs), "iterations": sum(r["iterations"] for r in runs),
             "global_step": sum(r["global_step"] for r in runs), "stop": ",".join(r["stop"] for r in runs),
             "train_time_s": sum(r["train_time_s"] for r in runs), "success_rate": runs[-1]["success_rate"]}
    if best_plan is None:  # no plan is a budget error (SPEC section 5), not an answer
        budget = f"time budget of {time_limit:g} s" if "time_limit" in stats["stop"] else \
            f"budget of {args.total_timesteps:,} timesteps"
        updates, count = stats["iterations"], stats["runs"]
        raise BudgetExceeded(f"ppo-mlp: {budget} ran out before a greedy rollout reached the goals "
                             f"({updates:,} update{'s' * (updates != 1)}, {count} run{'s' * (count != 1)})")
    return finish(inst, "ppo-mlp", best_plan, optimal=False, started=started, stats=stats, proves=False)


def parse_args(argv: list[str] | None = None) -> Args:
    """Command-line flags named after :class:`Args`' fields (``--total-timesteps 100000``)."""

    parser = Parser(prog="python -m gnncoord.seed_learners.ppo_mlp", description=__doc__.splitlines()[0])
    add_dataclass_flags(parser, Args)
    return Args(**vars(parser.parse_args(argv)))


def main(argv: list[str] | None = None) -> None:
    try:
        args = parse_args(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    instance = load_instances(args.instance)[0] if args.instance else None
    agent, stats = train(args, instance)
    print({k: v for k, v in stats.items()})
    if instance is not None:
        plan, _, reached = greedy_rollout(agent, TeamCoordEnv(instance, "positions", max_steps=args.max_steps))
        print({"reached": reached, "plan": plan})


if __name__ == "__main__":
    main()


__all__ = ["Args", "Agent", "masked_log_softmax", "masked_entropy", "sample_actions", "ppo_update",
           "greedy_rollout", "train", "solve_ppo_mlp"]
