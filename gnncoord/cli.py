"""The ``gnncoord`` command line (SPEC section 5): generate, solve, render and the demo job.

Nothing here imports torch at module level: ``generate`` and ``solve`` must start fast.
Every user error leaves through :class:`UsageError` as one ``error:`` line and exit status 2;
a solver out of budget exits 3.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_USAGE = 2
EXIT_BUDGET = 3


class UsageError(Exception):
    """Bad input of any kind: printed as ``error: <message>``, exit status 2."""


class BudgetError(Exception):
    """A solver ran out of budget: ``error: ... budget ...``, exit status 3."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports problems as a single ``error:`` line (no usage dump)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not x > 0 or x != x or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return x


def _nonneg_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 <= x < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return x


def _int_at_least(lowest: int):
    def parse(text: str) -> int:
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if x < lowest:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lowest}, got {x}")
        return x
    return parse


# ---------------------------------------------------------------------- generate
def cmd_generate(args) -> int:
    import numpy as np

    from .generator import GeneratorConfig, generate
    from .instance import atomic_write_text

    config = GeneratorConfig(
        num_nodes=args.nodes, num_agents=args.agents, density=args.density,
        risky_ratio=args.risky_ratio, support=args.support, support_size=args.support_size,
        cost_jitter=args.jitter, support_cost=args.support_cost, common_endpoints=not args.per_agent_goals,
    )
    try:
        config.validate()
    except ValueError as exc:
        raise UsageError(f"generate: {exc}") from None
    rng = np.random.default_rng(args.seed)
    instances = [generate(config, rng) for _ in range(args.count)]
    for i, inst in enumerate(instances):
        instances[i] = inst.with_meta(seed=args.seed, index=i, density=args.density)
    if args.count == 1 and not (args.out and args.out.endswith(".jsonl")):
        text = json.dumps(instances[0].to_dict()) + "\n"
    else:
        text = "".join(json.dumps(inst.to_dict()) + "\n" for inst in instances)
    if args.out:
        try:
            atomic_write_text(args.out, text)
        except OSError as exc:
            raise UsageError(f"--out {args.out}: cannot write ({exc.strerror})") from None
    else:
        sys.stdout.write(text)
    return 0


# ---------------------------------------------------------------------- solve
def _load(path: str):
    from .instance import InstanceError, load_instances

    try:
        return load_instances(path)
    except InstanceError as exc:
        raise UsageError(str(exc)) from None


def cmd_solve(args) -> int:
    from .solvers import SOLVERS, BudgetExceeded, SolverInputError, solve

    if args.method not in SOLVERS:
        raise UsageError(f"--method: unknown method {args.method!r}; choose from {', '.join(SOLVERS)}")
    instances = _load(args.file)
    options = {"time_limit": args.time_limit, "seed": args.seed}
    if args.memory_limit is not None:
        options["memory_budget"] = int(args.memory_limit * 2**20)
    lines = []
    for i, inst in enumerate(instances):
        where = args.file if len(instances) == 1 else f"{args.file} instance {i + 1}"
        try:
            result = solve(inst, args.method, **options)
        except SolverInputError as exc:
            raise UsageError(f"{where}: {exc}") from None
        except BudgetExceeded as exc:
            raise BudgetError(f"{where}: {exc}") from None
        record = {"name": inst.name, **result.to_dict()}
        if args.json:
            lines.append(json.dumps(record))
        elif not result.reached:
            lines.append(f"{inst.name or where}: method={result.method} failed: the greedy rollout never "
                         f"reached the goals (time={result.time_s:.4f}s)")
        else:
            lines.append(f"{inst.name or where}: method={result.method} cost={result.cost:g} "
                         f"steps={result.steps} optimal={'yes' if result.optimal else 'no'} "
                         f"time={result.time_s:.4f}s")
    # Printed only once everything is solved: a budget failure midway leaves nothing partial.
    sys.stdout.write("".join(line + "\n" for line in lines))
    return 0


# ---------------------------------------------------------------------- render
def _read_plan(path: str) -> list:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"--plan {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"--plan {path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"--plan {path}: invalid JSON ({exc.msg} at line {exc.lineno})") from None
    plan = data.get("plan") if isinstance(data, dict) else data
    if not isinstance(plan, list) or not all(
            isinstance(step, list) and all(isinstance(a, int) and not isinstance(a, bool) for a in step)
            for step in plan):
        raise UsageError(f"--plan {path}: expected a list of joint actions [[a_1, ..., a_N], ...] "
                         "or a solve output with a 'plan' key")
    return plan


def cmd_render(args) -> int:
    from .dynamics import InvalidActionError, replay

    instances = _load(args.file)
    if len(instances) != 1:
        raise UsageError(f"{args.file}: render takes one instance, the file holds {len(instances)}")
    inst = instances[0]
    plan = None
    if args.plan:
        plan = _read_plan(args.plan)
        if any(len(step) != inst.num_agents for step in plan):
            raise UsageError(f"--plan {args.plan}: every joint action needs {inst.num_agents} entries")
        try:
            replay(inst, plan)
        except InvalidActionError as exc:
            raise UsageError(f"--plan {args.plan}: {exc}") from None
    elif args.solve:
        from .solvers import solve

        plan = solve(inst, args.solve).plan
    from .render import render_instance

    try:
        render_instance(inst, plan, args.out, title=args.title)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write ({exc.strerror})") from None
    print(f"wrote {args.out}")
    return 0


# ---------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(out_dir=args.out, seed=args.seed)
    return 0


# ---------------------------------------------------------------------- make-eval-set
def cmd_make_eval_set(args) -> int:
    from .datasets import cell_seed, make_eval_set

    for n in args.nodes:
        for k in args.agents:
            for density in args.densities:
                seed = cell_seed(args.seed, n, k, density)
                path = make_eval_set(n, k, density, args.count, seed, args.out_dir, workers=args.workers)
                print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    from .generator import DENSITIES, SUPPORT_POLICIES

    parser = _Parser(prog="gnncoord", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="write one random instance (or --count of them as JSON Lines)")
    g.add_argument("--nodes", type=_int_at_least(2), required=True, help="number of nodes (>= 2)")
    g.add_argument("--agents", type=_int_at_least(1), required=True, help="team size (>= 1)")
    g.add_argument("--density", choices=DENSITIES, required=True)
    g.add_argument("--seed", type=_int_at_least(0), required=True)
    g.add_argument("--out", help="output file (default: stdout)")
    g.add_argument("--count", type=_int_at_least(1), default=1, help="instances to draw (JSON Lines if > 1)")
    g.add_argument("--risky-ratio", type=_nonneg_float, default=0.3, help="fraction of risky edges")
    g.add_argument("--support", choices=SUPPORT_POLICIES, default="endpoints", help="support-node policy")
    g.add_argument("--support-size", type=_int_at_least(1), default=2,
                   help="support nodes drawn by the neighbors/any policies")
    g.add_argument("--support-cost", type=_nonneg_float, default=0.0, help="c', cost of one support step")
    g.add_argument("--jitter", type=_nonneg_float, default=0.0, help="relative cost jitter in [0, 1)")
    g.add_argument("--per-agent-goals", action="store_true", help="random start and goal for each agent")
    g.set_defaults(func=cmd_generate)

    s = sub.add_parser("solve", help="solve an instance file (.json or .jsonl)")
    s.add_argument("file")
    s.add_argument("--method", default="astar", help="solver (default: the fast exact solver)")
    s.add_argument("--time-limit", type=_positive_float, default=None, help="seconds per instance")
    s.add_argument("--memory-limit", type=_positive_float, default=None, help="MiB per instance")
    s.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of learned methods")
    s.add_argument("--json", action="store_true", help="one JSON object per instance")
    s.set_defaults(func=cmd_solve)

    r = sub.add_parser("render", help="draw an instance and optionally a plan to PNG")
    r.add_argument("file")
    r.add_argument("--plan", help="JSON plan file (a list of joint actions or a solve --json output)")
    r.add_argument("--solve", metavar="METHOD", help="solve with METHOD and draw its plan")
    r.add_argument("--out", required=True, help="PNG file to write")
    r.add_argument("--title", default=None)
    r.set_defaults(func=cmd_render)

    e = sub.add_parser("make-eval-set", help="generate instances and label them with the exact solver")
    e.add_argument("--nodes", type=_int_at_least(2), nargs="+", required=True)
    e.add_argument("--agents", type=_int_at_least(1), nargs="+", required=True)
    e.add_argument("--densities", choices=DENSITIES, nargs="+", default=list(DENSITIES))
    e.add_argument("--count", type=_int_at_least(1), default=50, help="instances per file")
    e.add_argument("--seed", type=_int_at_least(0), default=10_000, help="base seed (each file's seed is derived)")
    e.add_argument("--out-dir", default="data")
    e.add_argument("--workers", type=_int_at_least(1), default=2, help="labelling processes")
    e.set_defaults(func=cmd_make_eval_set)

    d = sub.add_parser("demo", help="generate, solve with every method, print a table, draw a picture")
    d.add_argument("--out", default="runs/demo", help="output folder")
    d.add_argument("--seed", type=_int_at_least(0), default=0)
    d.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BudgetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BUDGET
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
