"""``train.py``'s command line: a preset from ``configs/`` plus one flag per :class:`gnncoord.training.ppo.Args` field."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from .arguments import (
    Parser,
    UsageError,
    add_dataclass_flags,
    interrupted,
    printable,
    read_json_file,
    require_writable,
    terminate_as_interrupt,
)
from .executor import ExecutorError
from .instance import MAX_AGENTS, MAX_NODES, InstanceError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def _args_class():
    # imported on use: torch loads only on learned paths
    from .training.ppo import Args

    return Args


def build_parser() -> argparse.ArgumentParser:
    Args = _args_class()
    parser = Parser(prog="train.py", description="Train the GNN policy with masked PPO on random EGs.")
    parser.add_argument("--preset", default="quick", help="configs/<preset>.json: smoke, quick, full or wide")
    parser.add_argument("--resume", action="store_true", help="continue the run in --run-dir from last.pt")
    parser.add_argument("--print-args", action="store_true", help="print the resolved options and exit")
    add_dataclass_flags(parser, Args, defaults=False)
    return parser


def _read_json(path: Path, what: str) -> dict:
    values = read_json_file(path, str(path), what)
    if not isinstance(values, dict):
        raise UsageError(f"{path}: {what} must be a JSON object")
    return values


def resolve_args(ns: argparse.Namespace):
    """Preset (or, with --resume, the run's own args.json), then every flag given explicitly."""
    Args = _args_class()
    names = {f.name for f in dataclasses.fields(Args)}
    if ns.resume:
        if not ns.run_dir:
            raise UsageError("--resume needs --run-dir (the run to continue)")
        run_dir = Path(ns.run_dir)
        if not (run_dir / "last.pt").exists():
            raise UsageError(f"--resume: no checkpoint {run_dir / 'last.pt'}")
        values = _read_json(run_dir / "args.json", "the run's options")
        values.pop("policy_config", None)
        source = run_dir / "args.json"
    else:
        source = CONFIG_DIR / f"{ns.preset}.json"
        if not source.exists():
            known = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.json")))
            raise UsageError(f"--preset: no preset {ns.preset!r} (known: {known})")
        values = _read_json(source, "a preset")
    unknown = sorted(set(values) - names)
    if unknown:
        raise UsageError(f"{source}: unknown option(s) {', '.join(unknown)}")
    for name in names:
        if getattr(ns, name) is not None:
            values[name] = getattr(ns, name)
    args = Args(**values)
    if not args.run_dir:
        args.run_dir = f"runs/TeamCoord-v0__{args.exp_name}__{args.seed}__{int(time.time())}"
    require_writable(args.run_dir, "--run-dir", folder=True)
    if not ns.resume and (Path(args.run_dir) / "last.pt").exists():
        raise UsageError(f"--run-dir {args.run_dir}: holds a run already (continue it with --resume, "
                         "or pick a new folder)")

    if args.init_from and not Path(args.init_from).exists():
        raise UsageError(f"--init-from: no such checkpoint {args.init_from}")
    for path in args.eval_sets:
        if not Path(path).exists():
            raise UsageError(f"eval_sets: no such file {path}")
    if args.total_timesteps < 1 or args.num_envs < 1 or args.num_steps < 1:
        raise UsageError("total_timesteps, num_envs and num_steps must be >= 1")
    check_distribution(args, "")
    try:
        args.validate()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    # Every distribution a stage trains on, mixed-in ones included, fails here rather than mid-run.
    for i, stage in enumerate([args.stage_options(i) for i in range(len(args.curriculum))] or [args]):
        for k, (_, part) in enumerate(stage.mixed_distributions()):
            if k == 0 and not args.curriculum:  # the run's own distribution, checked above
                continue
            where = (f"curriculum stage {i + 1}: " if args.curriculum else "") + (f"mix entry {k}: " if k else "")
            check_distribution(part, where)
    # imported on use: torch loads only on learned paths
    from .policy.network import CONV_LAYERS

    if args.conv not in CONV_LAYERS:
        raise UsageError(f"--conv: unknown layer {args.conv!r} ({', '.join(CONV_LAYERS)})")
    # imported on use: torch loads only on learned paths
    from .policy.device import DeviceError, resolve_device

    try:
        resolve_device(args.device)
    except DeviceError as exc:
        raise UsageError(str(exc)) from None
    return args


def check_distribution(args, where: str) -> None:
    """A usage error, prefixed by ``where``, unless ``args``'s own training distribution can be drawn from."""
    if args.max_nodes > MAX_NODES or args.max_agents > MAX_AGENTS:
        raise UsageError(f"{where}max_nodes / max_agents: at most {MAX_NODES:,} nodes and {MAX_AGENTS:,} agents "
                         f"(got {args.max_nodes:,} and {args.max_agents:,})")
    if not (2 <= args.min_nodes <= args.max_nodes and 1 <= args.min_agents <= args.max_agents):
        raise UsageError(f"{where}need 2 <= min_nodes <= max_nodes and 1 <= min_agents <= max_agents")
    try:
        # imported on use: torch loads only on learned paths
        from .envs import InstanceSampler
        from .training.rollout import generator_options

        InstanceSampler(**generator_options(dataclasses.replace(args, mix=[])))
    except (TypeError, ValueError) as exc:
        raise UsageError(f"{where}generator_options: {exc}") from None


@terminate_as_interrupt()
def main(argv: list[str] | None = None) -> int:
    try:
        ns = build_parser().parse_args(argv)
        args = resolve_args(ns)
        if ns.print_args:
            print(json.dumps(dataclasses.asdict(args), indent=2))
            return 0
        # imported on use: torch loads only on learned paths
        from .policy.checkpoint import CheckpointError
        from .training.ppo import train

        started = time.perf_counter()
        try:
            run_dir = train(args, resume=ns.resume)
        except CheckpointError as exc:
            raise UsageError(str(exc)) from None
        except InstanceError as exc:  # an eval set, read before anything is written
            raise UsageError(f"eval_sets: {exc}") from None
        except ExecutorError as exc:  # --rollout-ray: the cluster refused us (versions, a lost connection)
            raise UsageError(str(exc).replace("--ray", "--rollout-ray", 1)) from None
        print(f"trained in {time.perf_counter() - started:.1f} s; checkpoints in {run_dir}")
        return 0
    except UsageError as exc:
        print(f"error: {printable(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted("the last finished iteration is in last.pt; continue with --resume")
