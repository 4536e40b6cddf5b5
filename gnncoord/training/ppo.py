"""Masked PPO for the GNN policy on random EGs of mixed sizes (CleanRL's ppo.py, read top to bottom).

A rollout steps ``num_envs`` episodes of :class:`gnncoord.envs.BatchedTeamCoordEnv` for ``num_steps``;
every step's state batch (its option lists are the action masks), actions, log-probabilities and values
are kept, GAE runs per environment, and the update re-scores stored actions (minibatches are groups of
rollout steps, each a batch of whole teams). An optional imitation warm start fits the policy to
exact (``astar``) plans first; every run records whether it was used.

Two training signals (``objective``): ``cost``, the objective-aligned one of
:mod:`gnncoord.training.cost_signal` (minus team cost, potential-shaped by the lower bound,
undiscounted, so the RL optimum is the minimum-cost plan), and ``spec``, SPEC section 2's shaped,
discounted reward (the seed's, kept for comparison).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from ..allocator import keep_freed_memory
from ..datasets import check_labels
from ..envs import make_sampler
from ..executor import ExecutorError, check_address
from ..generator import DENSITIES
from ..instance import load_instances
from ..policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ..policy.decoding import optimality, run_policy
from ..policy.device import resolve_device
from ..policy.features import NODE_DIM, NODE_DIM_BASE, concat_batches
from ..policy.network import GNNPolicy, PolicyConfig, evaluate_actions
from ..reward import RewardConfig
from . import imitation
from .cost_signal import TRUNCATION_MODES, CostSignal
from .imitation import TEACHERS
from .objective import (
    PPOHyperparameters,
    clipped_ppo_loss,
    explained_variance,
    generalised_advantages,
    gradient_step,
)
from .rollout import InProcessRollouts, Rollout, generator_options
from .rollout_workers import RayRolloutWorkers, RolloutWorkers

#: What a curriculum stage may change: the training distribution, nothing else.
CURRICULUM_KEYS = ("min_nodes", "max_nodes", "min_agents", "max_agents", "densities", "generator_options", "mix")
#: What a mixed-in distribution may change (see ``Args.mix``).
MIX_KEYS = CURRICULUM_KEYS[:-1]


#: ``(low, high, low_is_strict)`` of each numeric option; a value outside is a usage error.
OPTION_RANGES = {
    "gamma": (0.0, 1.0, True), "gae_lambda": (0.0, 1.0, False), "num_minibatches": (1, math.inf, False),
    "update_epochs": (1, math.inf, False), "clip_coef": (0.0, math.inf, True), "ent_coef": (0.0, math.inf, False),
    "vf_coef": (0.0, math.inf, False), "max_grad_norm": (0.0, math.inf, True), "target_kl": (0.0, math.inf, True),
    "seed": (0, math.inf, False), "torch_threads": (1, 1024, False), "total_timesteps": (1, math.inf, False),
    "num_envs": (1, math.inf, False), "num_steps": (1, math.inf, False), "rollout_workers": (1, 1024, False),
    "learning_rate": (0.0, math.inf, False),
    "goal_bonus": (0.0, math.inf, False), "hidden": (1, math.inf, False), "layers": (1, math.inf, False),
    "imitation_steps": (0, math.inf, False), "imitation_instances": (1, math.inf, False),
    "imitation_batch": (1, math.inf, False), "imitation_learning_rate": (0.0, math.inf, False),
    "dagger_rounds": (0, math.inf, False), "dagger_instances": (1, math.inf, False),
    "teacher_time_limit": (0.0, math.inf, True), "teacher_work_limit": (0.0, math.inf, False),
    "eval_instances": (1, math.inf, False), "eval_every": (1, math.inf, False),
}


def check_mix(mix, where: str) -> None:
    """Raise ``ValueError`` unless ``mix`` is a list of distributions as ``Args.mix`` describes."""
    if not isinstance(mix, list):
        raise ValueError(f"{where}: a list of JSON objects is needed, got {mix!r}")
    total = 0.0
    for k, entry in enumerate(mix):
        if not isinstance(entry, dict) or "share" not in entry:
            raise ValueError(f"{where} entry {k + 1}: a JSON object with \"share\" is needed, got {entry!r}")
        unknown = sorted(set(entry) - set(MIX_KEYS) - {"share"})
        if unknown:
            raise ValueError(f"{where} entry {k + 1}: unknown key(s) {', '.join(unknown)} "
                             f"(allowed: share, {', '.join(MIX_KEYS)})")
        share = entry["share"]
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 < share < 1:
            raise ValueError(f"{where} entry {k + 1}: share must be a number in (0, 1), got {share!r}")
        total += share
    if total >= 1:
        raise ValueError(f"{where}: the shares sum to {total:g}; they must leave the stage's own distribution "
                         "a share (sum < 1)")


@dataclass
class Args(PPOHyperparameters):
    """Every option of a training run; saved as ``args.json`` beside each checkpoint."""

    exp_name: str = "gnn_ppo"
    """Experiment name (part of the run name)."""
    seed: int = 1
    """Seed of the environments, the network initialisation and the sampling."""
    device: str = "auto"
    """cpu, cuda, or auto (CUDA when present)."""
    torch_threads: int = 1
    """CPU threads for torch: with 2 cores, a second thread spin-waits whenever the other core is busy
    (measured: scatter_add 0.7 ms with 1 thread, 120 ms with 2 under load)."""
    total_timesteps: int = 200_000
    """Environment steps (one joint step of one team) to train for."""
    num_envs: int = 64
    """Parallel episodes in the batched environment."""
    num_steps: int = 32
    """Rollout length per environment and iteration."""
    rollout_workers: int = 1
    """Local processes that step the environments, each a shard of num_envs with its own copy of the policy
    (gnncoord.training.rollout_workers); 1: in this process. A run repeats exactly for a given count."""
    async_rollouts: bool = False
    """Collect the next rollout on the rollout workers (worker processes, or Ray actors, even with
    rollout_workers 1) while the learner updates on this one: collection and update overlap, and each rollout's
    actions come from the weights one update older than the learner's (PPO's ratio to the stored
    log-probabilities accounts for it, as in APPO). A run still repeats exactly for a given worker count."""
    rollout_ray: str = ""
    """Run the rollout_workers shards as Ray actors on the cluster at this address ('local': a Ray instance
    started here) instead of local processes; the same rollouts for the same count. Empty: local processes."""
    learning_rate: float = 3e-4
    """Adam step size (annealed linearly to 0 when anneal_lr)."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly over the run."""
    min_nodes: int = 5
    """Smallest training graph."""
    max_nodes: int = 10
    """Largest training graph."""
    min_agents: int = 2
    """Smallest training team."""
    max_agents: int = 4
    """Largest training team."""
    densities: list[str] = field(default_factory=lambda: list(DENSITIES))
    """Training graph densities."""
    generator_options: dict = field(default_factory=dict)
    """More generator options for training EGs, each a value or a list of choices (JSON), e.g.
    {"common_endpoints": [true, false], "support": ["endpoints", "neighbors", "any"]}."""
    mix: list[dict] = field(default_factory=list)
    """Other distributions mixed into the training episodes: each a JSON object with "share" (the fraction of
    episodes drawn from it; the shares sum to less than 1) and any of min_nodes, max_nodes, min_agents,
    max_agents, densities, generator_options (overriding the stage's own). The stage's own distribution keeps
    the remaining share. E.g. small graphs in a large-graph stage, so that the small ones are not forgotten.
    A curriculum stage may set its own. Empty: the stage's distribution only."""
    objective: str = "cost"
    """cost: minus team cost, shaped by phi = -LB, undiscounted (gamma is ignored), see
    gnncoord.training.cost_signal; spec: SPEC section 2's reward with goal_bonus and gamma."""
    truncation: str = "complete"
    """With objective cost, what the step limit means: complete (the plan is finished naively and
    that cost is charged) or bootstrap (the critic's value of the last state is added)."""
    goal_bonus: float = 20.0
    """r_g on arrival under objective spec (SPEC default 10; raised so that arriving beats waiting)."""
    hidden: int = 64
    """Policy width."""
    layers: int = 4
    """Message-passing layers."""
    conv: str = "gine"
    """gine | gatv2 | transformer."""
    node_features: int = NODE_DIM_BASE
    """Node feature columns the network reads: 10, or 12 with the support-demand fields (gnncoord.policy.features)."""
    imitation_steps: int = 0
    """Gradient steps of behaviour cloning on the teacher's plans before PPO, and per DAgger round (0: PPO only)."""
    imitation_instances: int = 1000
    """Training-like instances solved by the teacher for behaviour cloning."""
    imitation_batch: int = 256
    """States per imitation gradient step."""
    imitation_learning_rate: float = 1e-3
    """Adam step size during the imitation warm start (PPO then uses learning_rate)."""
    dagger_rounds: int = 0
    """DAgger rounds after cloning: roll out, label visited states with the teacher, refit."""
    dagger_instances: int = 300
    """Fresh instances rolled out per DAgger round."""
    teacher: str = "astar"
    """Who labels imitation states: astar (exact), or an anytime method (focal, subteam, alns) where astar is too
    slow; alns is the strongest (expert iteration at 200+ nodes)."""
    teacher_time_limit: float = 30.0
    """Seconds the teacher gets per labelled state."""
    teacher_work_limit: float = 0.0
    """With it (> 0), the teacher's work budget per labelled state instead of its time (SPEC section 7's units:
    LNS steps for subteam and alns): no clock, so the labels and the run repeat exactly."""
    curriculum: list[dict] = field(default_factory=list)
    """PPO stages, in order: each a JSON object with "timesteps" and any of min_nodes, max_nodes, min_agents,
    max_agents, densities, generator_options, mix (overriding the run's). Empty: one stage of total_timesteps on
    the run's own distribution (which the imitation warm start always uses). With stages, total_timesteps
    is their sum."""
    eval_sets: list[str] = field(default_factory=list)
    """Labelled JSON Lines files evaluated greedily during training (tags from their names)."""
    eval_instances: int = 30
    """Instances per eval set used during training."""
    eval_every: int = 10
    """Iterations between evaluations (and best-checkpoint checks)."""
    init_from: str = ""
    """A checkpoint (file or run folder) whose weights start the run, e.g. to continue a shipped model on a new
    distribution; its architecture options (hidden, layers, conv) are used, the optimizer starts fresh."""
    run_dir: str = ""
    """Where events and checkpoints go (default runs/{env}__{exp}__{seed}__{time})."""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_iterations(self) -> int:
        if self.curriculum:
            return sum(self.stage_iterations())
        return max(1, self.total_timesteps // self.batch_size)

    def stage_iterations(self) -> list[int]:
        return [max(1, int(stage["timesteps"]) // self.batch_size) for stage in self.curriculum]

    def stage(self, iteration: int) -> tuple[int, Args]:
        """The curriculum stage of PPO iteration ``iteration`` (1-based) and the options it trains on."""
        if not self.curriculum:
            return 0, self
        ends = np.cumsum(self.stage_iterations())
        index = int(min(np.searchsorted(ends, iteration), len(ends) - 1))
        return index, self.stage_options(index)

    def stage_options(self, index: int) -> Args:
        """The options curriculum stage ``index`` (0-based) trains on: the run's, with the stage's overrides."""
        overrides = {k: v for k, v in self.curriculum[index].items() if k != "timesteps"}
        return dataclasses.replace(self, **overrides)

    def policy_config(self) -> PolicyConfig:
        return PolicyConfig(hidden=self.hidden, layers=self.layers, conv=self.conv, node_features=self.node_features)

    @property
    def discount(self) -> float:
        """The GAE discount: 1 for the cost objective (episodic, undiscounted), else ``gamma``."""
        return 1.0 if self.objective == "cost" else self.gamma

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first option outside its range (every number finite)."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"--{f.name.replace('_', '-')}: must be a finite number, got {value!r}")
            if f.name in OPTION_RANGES and value is not None:
                low, high, strict = OPTION_RANGES[f.name]
                if isinstance(value, bool) or not (value > low if strict else value >= low) or value > high:
                    sign = ">" if strict else ">="
                    top = f" and <= {high:g}" if high < math.inf else ""
                    raise ValueError(f"--{f.name.replace('_', '-')}: must be {sign} {low:g}{top}, got {value!r}")
        if self.objective not in ("cost", "spec"):
            raise ValueError(f"objective must be cost or spec, got {self.objective!r}")
        if self.truncation not in TRUNCATION_MODES:
            raise ValueError(f"truncation must be one of {', '.join(TRUNCATION_MODES)}, got {self.truncation!r}")

        if self.rollout_workers > self.num_envs:
            raise ValueError(f"--rollout-workers: at most --num-envs ({self.num_envs}), got {self.rollout_workers}")
        if self.rollout_workers > 1 and resolve_device(self.device).type != "cpu":
            raise ValueError("--rollout-workers: the workers run on the CPU; use 1 with a GPU device")
        if self.async_rollouts and resolve_device(self.device).type != "cpu":
            raise ValueError("--async-rollouts: the workers run on the CPU; drop it with a GPU device")
        if self.rollout_ray:
            if resolve_device(self.device).type != "cpu":
                raise ValueError("--rollout-ray: the actors run on the CPU; drop it with a GPU device")
            try:
                check_address(self.rollout_ray)
            except ExecutorError as exc:
                raise ValueError(str(exc).replace("--ray", "--rollout-ray", 1)) from None
        if self.node_features not in (NODE_DIM_BASE, NODE_DIM):
            raise ValueError(f"--node-features: must be {NODE_DIM_BASE} or {NODE_DIM}, got {self.node_features!r}")
        if self.teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {', '.join(TEACHERS)}, got {self.teacher!r}")
        allowed = set(CURRICULUM_KEYS) | {"timesteps"}
        for i, stage in enumerate(self.curriculum):
            if not isinstance(stage, dict) or "timesteps" not in stage:
                raise ValueError(f"curriculum stage {i + 1}: a JSON object with \"timesteps\" is needed, got {stage!r}")
            unknown = sorted(set(stage) - allowed)
            if unknown:
                raise ValueError(f"curriculum stage {i + 1}: unknown key(s) {', '.join(unknown)} "
                                 f"(allowed: timesteps, {', '.join(CURRICULUM_KEYS)})")
            if not isinstance(stage["timesteps"], int) or stage["timesteps"] < 1:
                raise ValueError(f"curriculum stage {i + 1}: timesteps must be an integer >= 1")
            if "mix" in stage:
                check_mix(stage["mix"], f"curriculum stage {i + 1}: mix")
        check_mix(self.mix, "mix")

    def mixed_distributions(self) -> list[tuple[float, Args]]:
        """``(share, options)`` of each distribution the episodes are drawn from: the run's (or stage's) own
        first, then each of ``mix``'s."""
        own = dataclasses.replace(self, mix=[])
        parts = [(float(entry["share"]), dataclasses.replace(own, **{k: v for k, v in entry.items() if k != "share"}))
                 for entry in self.mix]
        return [(1.0 - sum(share for share, _ in parts), own), *parts]

    def value_signal(self):
        """What the imitation warm start fits the value head to: the training signal's returns."""
        if self.objective == "cost":
            return CostSignal(self.truncation)
        return RewardConfig(goal_bonus=self.goal_bonus, gamma=self.gamma)


# ---------------------------------------------------------------------- helpers
def eval_tag(path: str) -> str:
    """``data/n10_a3_dense_s1001.jsonl`` -> ``n10_a3_dense``."""
    stem = Path(path).stem
    return stem.rsplit("_s", 1)[0] if "_s" in stem else stem


def reference_cost(inst) -> float:
    """The optimum of an exactly labelled line, else the best known cost of a data/hard line."""
    if "optimal_cost" in inst.meta:
        return inst.meta["optimal_cost"]
    if "best_cost" in inst.meta:
        return inst.meta["best_cost"]
    raise ValueError(f"{inst.name}: an eval set line needs optimal_cost or best_cost")


def evaluate_sets(policy: GNNPolicy, sets: dict[str, list]) -> dict[str, tuple[float, float]]:
    """Greedy optimality and success per labelled set (against ``best_cost`` where no optimum is known)."""
    results = {}
    for tag, instances in sets.items():
        outcomes = run_policy(policy, instances)
        ratios = [optimality(reference_cost(inst), o.cost) for inst, o in zip(instances, outcomes)]
        results[tag] = (float(np.mean(ratios)), float(np.mean([o.reached for o in outcomes])))
    return results


def warm_start(policy: GNNPolicy, optimizer, args: Args, writer, rng: np.random.Generator,
               generator: torch.Generator, progress) -> None:
    """Behaviour cloning on the teacher's plans, then ``dagger_rounds`` rounds of DAgger (:mod:`.imitation`)."""

    reward = args.value_signal()
    for group in optimizer.param_groups:
        group["lr"] = args.imitation_learning_rate
    sampler = make_sampler(**generator_options(args))
    draw = lambda count: [sampler.sample(rng) for _ in range(count)]
    work_limit = args.teacher_work_limit or None
    samples = imitation.expert_samples(draw(args.imitation_instances), reward, args.teacher, args.teacher_time_limit,
                                       work_limit)
    step_offset = 0

    def log(step, loss, phase):
        if step % 10 == 0:
            writer.add_scalar("losses/imitation", loss, step_offset + step)
            progress.set_postfix_str(f"{phase} step {step} loss {loss:.3f} ({len(samples)} states)")

    imitation.fit(policy, optimizer, samples, args.imitation_steps, args.imitation_batch, rng, args.max_grad_norm,
                  on_step=lambda s, loss: log(s, loss, "cloning"))
    step_offset += args.imitation_steps
    for round_ in range(args.dagger_rounds):
        fresh = draw(args.dagger_instances)
        samples += imitation.dagger_samples(policy, fresh, reward, generator, teacher=args.teacher,
                                            time_limit=args.teacher_time_limit, work_limit=work_limit)
        imitation.fit(policy, optimizer, samples, args.imitation_steps, args.imitation_batch, rng,
                      args.max_grad_norm, on_step=lambda s, loss, r=round_: log(s, loss, f"dagger {r + 1}"))
        step_offset += args.imitation_steps
    writer.add_scalar("charts/imitation_states", len(samples), 0)


# ---------------------------------------------------------------------- the PPO objective
def minibatch_loss(policy: GNNPolicy, args: Args, batches, actions, old_logprob, advantages, returns,
                   old_values):
    """Clipped PPO loss of stored actions, over a minibatch of rollout steps.

    The steps' graphs are merged into one batch, so the network runs once per minibatch."""
    _, new_logprob, entropy, new_value = evaluate_actions(policy, concat_batches(batches),
                                                          actions=torch.cat(actions))
    new_logprob, entropy, new_value = new_logprob.cpu(), entropy.cpu(), new_value.cpu()
    return clipped_ppo_loss(new_logprob, old_logprob, advantages, new_value, old_values, returns, entropy, args)


# ---------------------------------------------------------------------- training
def ppo_update(policy: GNNPolicy, optimizer, args: Args, rollout: Rollout, advantages: torch.Tensor,
               returns: torch.Tensor, generator: torch.Generator, device) -> dict:
    """``update_epochs`` passes of clipped PPO over the rollout's steps in random minibatches (early stop at
    ``target_kl``); the last minibatch's loss terms and every minibatch's clip fraction."""
    policy.train()
    steps_per_minibatch = max(1, args.num_steps // args.num_minibatches)
    clipfracs, stats = [], {"kl": torch.tensor(0.0)}
    for _epoch in range(args.update_epochs):
        order = torch.randperm(args.num_steps, generator=generator)
        for lo in range(0, args.num_steps, steps_per_minibatch):
            mb = order[lo: lo + steps_per_minibatch].tolist()
            loss, stats = minibatch_loss(
                policy, args, [rollout.batches[t].to(device) for t in mb],
                [rollout.actions[t].to(device) for t in mb], rollout.logprobs[mb].reshape(-1),
                advantages[mb].reshape(-1), returns[mb].reshape(-1), rollout.values[mb].reshape(-1))
            clipfracs.append(stats["clipfrac"].item())
            gradient_step(optimizer, loss, policy.parameters(), args.max_grad_norm)
        if args.target_kl is not None and stats["kl"] > args.target_kl:
            break
    return {**stats, "clipfracs": clipfracs}


def log_iteration(writer, step: int, optimizer, stage_index: int, rollout: Rollout, update: dict,
                  explained_var: float, sps: int) -> None:
    """CleanRL's TensorBoard tags: ``charts/`` for the run, ``losses/`` for the update."""
    writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], step)
    writer.add_scalar("charts/curriculum_stage", stage_index, step)
    if rollout.episode_returns:
        writer.add_scalar("charts/episodic_return", float(np.mean(rollout.episode_returns)), step)
        writer.add_scalar("charts/episodic_team_cost", float(np.mean(rollout.episode_costs)), step)
        writer.add_scalar("charts/success_rate", float(np.mean(rollout.episode_success)), step)
    writer.add_scalar("charts/SPS", sps, step)
    for tag, key in (("value_loss", "v"), ("policy_loss", "pg"), ("entropy", "entropy"), ("approx_kl", "kl")):
        writer.add_scalar(f"losses/{tag}", update[key].item(), step)
    writer.add_scalar("losses/clipfrac", float(np.mean(update["clipfracs"])), step)
    writer.add_scalar("losses/explained_variance", explained_var, step)


def start_policy(args: Args, resume: bool, run_dir: Path, device, rng: np.random.Generator,
                 generator: torch.Generator):
    """The policy, optimizer, run state and NumPy RNG to train with: fresh, from ``init_from``, or restored
    from ``run_dir/last.pt`` on resume (with every RNG state, so the run continues as if uninterrupted)."""
    policy = GNNPolicy(args.policy_config()).to(device)
    if args.init_from and not resume:
        policy, _ = load_checkpoint(args.init_from, str(device))
        args.hidden, args.layers, args.conv = policy.config.hidden, policy.config.layers, policy.config.conv
        args.node_features = policy.config.node_features
    optimizer = torch.optim.Adam(policy.parameters(), lr=args.learning_rate, eps=1e-5)
    state = {"iteration": 0, "global_step": 0, "best_optimality": -1.0, "best_step": -1, "imitation_done": False,
             "train_seconds": 0.0}
    if resume:
        last = run_dir / "last.pt"
        if not last.exists():
            raise CheckpointError(f"--resume: no checkpoint at {last}")
        policy, data = load_checkpoint(last, str(device))
        optimizer = torch.optim.Adam(policy.parameters(), lr=args.learning_rate, eps=1e-5)
        optimizer.load_state_dict(data["optimizer"])
        state = {k: data[k] for k in state}
        rng = np.random.default_rng()
        rng.bit_generator.state = data["numpy_rng_state"]
        generator.set_state(data["torch_rng_state"])
        torch.set_rng_state(data["torch_global_rng_state"])
    policy.objective = args.objective
    return policy, optimizer, state, rng


def load_eval_sets(args: Args) -> dict[str, list]:
    """The labelled eval sets by tag, their labels checked."""
    eval_sets = {}
    for path in args.eval_sets:
        eval_sets[eval_tag(path)] = instances = load_instances(path)[: args.eval_instances]
        check_labels(instances, [f"{path} instance {k + 1}" for k in range(len(instances))])
    return eval_sets


def train(args: Args, resume: bool = False) -> Path:
    """Run PPO (after the optional imitation warm start); returns the run directory."""
    # imported on use: torch loads only on learned paths
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    args.validate()
    run_dir = Path(args.run_dir or f"runs/TeamCoord-v0__{args.exp_name}__{args.seed}__{int(time.time())}")
    device = resolve_device(args.device)
    keep_freed_memory()
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    sample_gen = torch.Generator().manual_seed(args.seed)
    policy, optimizer, state, rng = start_policy(args, resume, run_dir, device, np.random.default_rng(args.seed),
                                                 sample_gen)
    eval_sets = load_eval_sets(args)
    writer = SummaryWriter(str(run_dir))
    if state["iteration"] == 0:
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" +
                        "\n".join(f"|{f.name}|{getattr(args, f.name)}|" for f in fields(args)))

    def checkpoint(name: str) -> None:
        save_checkpoint(run_dir / name, policy, optimizer, args, {
            **state, "numpy_rng_state": rng.bit_generator.state,
            "torch_rng_state": sample_gen.get_state(), "torch_global_rng_state": torch.get_rng_state()})

    def evaluate_and_keep_best(step: int) -> float:
        """Greedy eval on every set; a new best mean optimality is saved as best.pt."""
        results = evaluate_sets(policy, eval_sets)
        for tag, (opt, success) in results.items():
            writer.add_scalar(f"eval/optimality/{tag}", opt, step)
            writer.add_scalar(f"eval/success/{tag}", success, step)
        mean_opt = float(np.mean([r[0] for r in results.values()]))
        writer.add_scalar("eval/optimality/mean", mean_opt, step)
        if mean_opt > state["best_optimality"]:
            state["best_optimality"] = mean_opt
            state["best_step"] = step
            checkpoint("best.pt")
        return mean_opt

    progress = tqdm(total=args.num_iterations, initial=state["iteration"], desc="ppo", unit="it",
                    disable=os.environ.get("GNNCOORD_NO_PROGRESS") == "1")
    if args.imitation_steps and not state["imitation_done"]:
        started = time.perf_counter()
        warm_start(policy, optimizer, args, writer, rng, sample_gen, progress)
        state["imitation_done"] = True
        state["train_seconds"] += time.perf_counter() - started
        if eval_sets:  # step 0 = the warm-started policy, before any PPO update
            progress.set_postfix_str(f"after imitation: eval-opt {evaluate_and_keep_best(0):.3f}")
        checkpoint("last.pt")
    elif args.init_from and eval_sets and state["iteration"] == 0:  # step 0 = the starting weights
        progress.set_postfix_str(f"initial weights: eval-opt {evaluate_and_keep_best(0):.3f}")

    # The env is re-seeded per iteration block on resume: only the interrupted iteration is lost.
    stage_index, stage_args = args.stage(state["iteration"] + 1)
    if args.rollout_ray:
        rollouts = RayRolloutWorkers(policy, args.num_envs, args.rollout_workers, args.rollout_ray, args.torch_threads)
    elif args.rollout_workers > 1 or args.async_rollouts:
        rollouts = RolloutWorkers(policy, args.num_envs, args.rollout_workers, args.torch_threads)
    else:
        rollouts = InProcessRollouts(sample_gen, device)
    with contextlib.closing(rollouts):  # the workers stop however the loop ends
        rollouts.reset(stage_args, rng)
        started = time.perf_counter()
        iter_started_step = state["global_step"]
        while state["iteration"] < args.num_iterations:
            iteration = state["iteration"] + 1
            if args.stage(iteration)[0] != stage_index:
                stage_index, stage_args = args.stage(iteration)
                rollouts.reset(stage_args, rng)
            if args.anneal_lr:
                optimizer.param_groups[0]["lr"] = args.learning_rate * (1.0 - (iteration - 1) / args.num_iterations)

            if args.async_rollouts:
                if not rollouts.pending:
                    rollouts.start_collect(policy, rng)
                rollout = rollouts.finish_collect()
                if iteration < args.num_iterations and args.stage(iteration + 1)[0] == stage_index:
                    rollouts.start_collect(policy, rng)  # the next rollout, stepped while this one updates
            else:
                rollout = rollouts.collect(policy, rng)
            state["global_step"] += args.batch_size
            advantages, returns = generalised_advantages(rollout.rewards, rollout.values, rollout.next_value,
                                                         rollout.dones, args.discount, args.gae_lambda)
            update = ppo_update(policy, optimizer, args, rollout, advantages, returns, sample_gen, device)

            explained_var = explained_variance(rollout.values.reshape(-1).numpy(), returns.reshape(-1).numpy())
            elapsed = time.perf_counter() - started
            sps = int((state["global_step"] - iter_started_step) / max(elapsed, 1e-9))
            step = state["global_step"]
            log_iteration(writer, step, optimizer, stage_index, rollout, update, explained_var, sps)

            state["iteration"] = iteration
            state["train_seconds"] += time.perf_counter() - started
            started = time.perf_counter()
            iter_started_step = state["global_step"]
            success = np.mean(rollout.episode_success) if rollout.episode_success else float("nan")
            postfix = f"SPS {sps} success {success:.2f}"
            if eval_sets and (iteration % args.eval_every == 0 or iteration == args.num_iterations):
                postfix += f" eval-opt {evaluate_and_keep_best(step):.3f}"
                started = time.perf_counter()  # evaluation is not training time
            progress.set_postfix_str(postfix)
            progress.update(1)
            checkpoint("last.pt")
    progress.close()
    writer.close()
    if not (run_dir / "best.pt").exists():
        checkpoint("best.pt")
    return run_dir


def export_policy(checkpoint: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Copy a run's checkpoint into ``out_dir/best.pt`` without optimizer or RNG state (small, for shipping)."""
    policy, data = load_checkpoint(checkpoint)
    out = Path(out_dir)
    args = Args(**data["args"])
    keep = {k: data[k] for k in ("iteration", "global_step", "best_optimality", "best_step", "train_seconds",
                                 "imitation_done") if k in data}
    save_checkpoint(out / "best.pt", policy, None, args, keep)
    return out / "best.pt"
