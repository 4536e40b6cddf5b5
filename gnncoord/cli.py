"""The ``gnncoord`` command line (SPEC section 5): generate, solve, render and the demo job.

Nothing here imports torch at module level: ``generate`` and ``solve`` must start fast.
Every user error leaves through :class:`UsageError` as one ``error:`` line and exit status 2;
a solver out of budget exits 3.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from .arguments import (
    EXIT_BUDGET,
    EXIT_USAGE,
    BudgetError,
    Parser,
    UsageError,
    add_engine_arguments,
    at_least_one,
    int_at_least,
    interrupted,
    nonneg_float,
    open_engine,
    positive_float,
    printable,
    read_json_file,
    require_writable,
    terminate_as_interrupt,
)
from .dynamics import InvalidActionError, replay
from .families import FAMILIES, MIN_NODES, generate_family
from .files import atomic_write_text
from .generator import DENSITIES, SUPPORT_POLICIES, GeneratorConfig, generate
from .instance import MAX_AGENTS, MAX_NODES, InstanceError, load_instances
from .seed_distribution import SEED_MIN_DISTANCE


# ---------------------------------------------------------------------- generate
def cmd_generate(args) -> int:


    if args.out:
        require_writable(args.out, "--out", folder=False)
    rng = np.random.default_rng(args.seed)
    if args.family is not None:

        where = f"generate --family {args.family}"
        options = {"support_cost": args.support_cost}
        if args.density is not None and args.family != "random":
            raise UsageError(f"{where}: --density applies to --family random only")
        if args.family == "random":
            options["density"] = args.density or "moderate"
        if args.jitter is not None:
            if args.family == "roadmap":
                raise UsageError(f"{where}: --jitter applies to --family random and grid only "
                                 "(roadmap costs are Euclidean lengths)")
            options["cost_jitter"] = args.jitter
        if args.risky_ratio is not None:
            options["risky_fraction"] = args.risky_ratio
        if args.support == "any":
            raise UsageError(f"{where}: --support any is not available with --family "
                             "(support nodes come from the edge's neighbourhood: neighbors or endpoints)")
        if args.support == "endpoints":
            if args.support_size is not None:
                raise UsageError(f"{where}: --support endpoints takes no --support-size")
            options["support_size"] = 0
        elif args.support_size is not None:
            options["support_size"] = args.support_size
        # --per-agent-goals is accepted and changes nothing: family agents always have their own goals.
        try:
            instances = [generate_family(args.family, args.nodes, args.agents, rng, **options)
                         for _ in range(args.count)]
        except ValueError as exc:
            raise UsageError(f"{where}: {exc}") from None
        extra = {"density": options["density"]} if "density" in options else {}
        instances = [inst.with_meta(seed=args.seed, index=i, family=args.family, **extra)
                     for i, inst in enumerate(instances)]
    else:

        if args.density is None:
            raise UsageError("gnncoord generate: the following arguments are required: --density "
                             "(or give --family)")
        config = GeneratorConfig(
            num_nodes=args.nodes, num_agents=args.agents, density=args.density,
            risky_ratio=0.3 if args.risky_ratio is None else args.risky_ratio,
            support=args.support or "endpoints", support_size=2 if args.support_size is None else args.support_size,
            cost_jitter=args.jitter or 0.0, support_cost=args.support_cost, common_endpoints=not args.per_agent_goals,
        )
        try:
            config.validate()
        except ValueError as exc:
            raise UsageError(f"generate: {exc}") from None
        try:
            instances = [generate(config, rng) for _ in range(args.count)]
        except InstanceError as exc:  # options valid alone, but the instance they make is not (huge costs)
            raise UsageError(f"generate: {exc}") from None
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
    try:
        return load_instances(path)
    except InstanceError as exc:
        raise UsageError(str(exc)) from None


def cmd_solve(args) -> int:
    # imported on use: each command loads only what it runs
    from .methods import (
        ANYTIME_METHODS,
        DECENTRALISED,
        METHODS,
        WORK_UNITS,
        BudgetExceeded,
        SolverInputError,
        solve_job,
        solve_many,
    )

    if args.method not in METHODS:
        raise UsageError(f"--method: unknown method {args.method!r}; choose from {', '.join(METHODS)}")
    if args.weight is not None and args.method != "focal":
        raise UsageError(f"--weight: only --method focal takes a weight (got --method {args.method})")
    if args.work_limit is not None and args.method not in WORK_UNITS:
        raise UsageError(f"--work-limit: only --method {', '.join(WORK_UNITS)} take a work limit so far "
                         f"(got --method {args.method})")
    for flag, value in (("--checkpoint", args.checkpoint), ("--device", args.device), ("--inference", args.inference)):
        if value is not None and args.method not in ("gnn", "dec-gnn"):
            raise UsageError(f"{flag}: only --method gnn and dec-gnn take it (got --method {args.method})")
    for flag, value in (("--search", args.search), ("--decisions", args.decisions),
                        ("--cut-walks", args.cut_walks)):
        if value is not None and args.method != "gnn":
            raise UsageError(f"{flag}: only --method gnn takes it (got --method {args.method})")
    for flag, value in (("--view-radius", args.view_radius), ("--message-hops", args.message_hops),
                        ("--message-rounds", args.message_rounds)):
        if value is not None and args.method not in DECENTRALISED:
            raise UsageError(f"{flag}: only the decentralised methods {', '.join(DECENTRALISED)} take it "
                             f"(got --method {args.method})")
    instances = _load(args.file)
    options = {"time_limit": args.time_limit, "seed": args.seed}
    if args.weight is not None:
        options["weight"] = args.weight
    if args.work_limit is not None:
        options["work_limit"] = args.work_limit
    if args.memory_limit is not None:
        options["memory_budget"] = int(args.memory_limit * 2**20)
    if args.method == "gnn":
        options.update(checkpoint=args.checkpoint, device=args.device or "cpu", search=args.search or "sample",
                       decisions=args.decisions or "all", inference=args.inference or "auto",
                       cut_walks=None if args.cut_walks is None else args.cut_walks == "on")
    if args.method == "dec-gnn":
        options.update(checkpoint=args.checkpoint, device=args.device or "cpu", inference=args.inference or "auto")
    if args.method in DECENTRALISED:
        options.update(view_radius=args.view_radius, message_hops=args.message_hops,
                       message_rounds=args.message_rounds)
    if args.ray is not None or (args.workers or 1) > 1:
        if args.method in ("gnn", "dec-gnn") and args.checkpoint:  # the tasks may run in another folder
            options["checkpoint"] = str(Path(args.checkpoint).resolve())
        with open_engine(args) as engine:
            outcomes = engine.map(solve_job, [(inst.to_dict(), args.method, options) for inst in instances],
                                  desc=f"solving with {args.method}")
    elif args.method == "gnn":  # decoded in batches; a failure names the file
        try:
            outcomes = solve_many(instances, "gnn", **options)
        except SolverInputError as exc:
            raise UsageError(str(exc)) from None
        except BudgetExceeded as exc:
            raise BudgetError(f"{args.file}: {exc}") from None
    else:
        outcomes = None
    lines = []
    for i, inst in enumerate(instances):
        where = args.file if len(instances) == 1 else f"{args.file} instance {i + 1}"
        # errors come back as values, so the first failing instance is named as in the serial loop
        try:
            result = solve_job((inst, args.method, options)) if outcomes is None else outcomes[i]
        except MemoryError:  # a solver over this machine's memory is over its budget (SPEC section 5)
            raise BudgetError(f"{where}: --method {args.method} ran out of memory: beyond this machine's memory "
                              "budget (docs/sizes.md)") from None
        if isinstance(result, SolverInputError):
            raise UsageError(f"{where}: {result}")
        if isinstance(result, BudgetExceeded):
            raise BudgetError(f"{where}: {result}")
        record = {"name": inst.name, **result.to_dict()}
        if args.json:
            lines.append(json.dumps(record))
        elif not result.reached:
            lines.append(f"{printable(inst.name or where)}: method={result.method} failed: the greedy rollout never "
                         f"reached the goals (time={result.time_s:.4f}s)")
        else:
            gap = "" if result.proved_gap is None else f" gap={result.proved_gap:.4f}"
            best = f" best_at={result.time_to_best_s:.3f}s" if args.method in ANYTIME_METHODS else ""
            lines.append(f"{printable(inst.name or where)}: method={result.method} cost={result.cost:g} "
                         f"lower_bound={result.lower_bound:g}{gap} steps={result.steps} "
                         f"optimal={'yes' if result.optimal else 'no'} time={result.time_s:.4f}s{best}")
    # Printed only once everything is solved: a budget failure midway leaves nothing partial.
    sys.stdout.write("".join(line + "\n" for line in lines))
    return 0


# ---------------------------------------------------------------------- render
def _read_plan(path: str) -> list:
    data = read_json_file(path, f"--plan {path}", "the plan")
    plan = data.get("plan") if isinstance(data, dict) else data
    if not isinstance(plan, list) or not all(
            isinstance(step, list) and all(isinstance(a, int) and not isinstance(a, bool) for a in step)
            for step in plan):
        raise UsageError(f"--plan {path}: expected a list of joint actions [[a_1, ..., a_N], ...] "
                         "or a solve output with a 'plan' key")
    return plan


def _render_plans(args, inst) -> list[tuple[str, list]]:
    """The ``(label, plan)`` pairs ``render`` draws: each ``--plan`` file, then each ``--solve`` method's plan.
    Every plan is replayed: one for another team, with an action not allowed here or (without
    ``--partial``) that leaves an agent off its goal is a usage error naming it."""
    panels = []
    for path in args.plan or []:
        plan = _read_plan(path)
        if any(len(step) != inst.num_agents for step in plan):
            raise UsageError(f"--plan {path}: every joint action needs {inst.num_agents} entries "
                             "(a plan for another instance?)")
        panels.append((Path(path).stem, plan, f"--plan {path}"))
    if args.solve:
        # imported on use: each command loads only what it runs
        from .methods import METHODS, BudgetExceeded, SolverInputError, solve

        for method in args.solve:
            if method not in METHODS:
                raise UsageError(f"--solve: unknown method {method!r}; choose from {', '.join(METHODS)}")
        for method in args.solve:
            try:
                result = solve(inst, method, **({} if args.time_limit is None else {"time_limit": args.time_limit}))
            except SolverInputError as exc:
                raise UsageError(f"{args.file}: {exc}") from None
            except BudgetExceeded as exc:
                raise BudgetError(f"{args.file}: {exc}") from None
            if not result.reached:
                raise BudgetError(f"{args.file}: --solve {method} found no plan to draw within its budget")
            panels.append((method, result.plan, f"--solve {method}"))
    for _, plan, where in panels:
        try:
            reached = replay(inst, plan).reached
        except InvalidActionError as exc:
            raise UsageError(f"{where}: {exc} (a plan for another instance?)") from None
        if not reached and not args.partial:
            raise UsageError(f"{where}: the plan leaves an agent off its goal (a plan for another instance? "
                             "--partial draws it anyway)")
    if args.labels:
        labels = [label.strip() for label in args.labels.split(",")]
        if len(labels) != len(panels):
            raise UsageError(f"--labels: {len(labels)} labels for {len(panels)} plans")
        panels = [(label, plan, where) for label, (_, plan, where) in zip(labels, panels)]
    return [(label, plan) for label, plan, _ in panels]


def cmd_render(args) -> int:
    instances = _load(args.file)
    if args.index is None and len(instances) != 1:
        raise UsageError(f"{args.file}: render takes one instance, the file holds {len(instances)} "
                         "(--index K picks one)")
    if args.index is not None and not 0 <= args.index < len(instances):
        raise UsageError(f"--index {args.index}: {args.file} holds {len(instances)} instances (0 to "
                         f"{len(instances) - 1})")
    inst = instances[args.index or 0]
    require_writable(args.out, "--out", folder=False)
    count = len(args.plan or []) + len(args.solve or [])
    # imported on use: matplotlib loads only for figures
    from . import render

    # before any solving: a picture that cannot be drawn is known from the instance and the flags alone
    if args.animate:
        # imported on use, like render: the animation writers load only for --animate
        from .animate import AnimationError, animation_format, check_animation_size

        try:
            animation_format(args.out)
        except AnimationError as exc:
            raise UsageError(f"--out {exc}") from None
    try:
        if args.animate:
            check_animation_size(inst, count)
        else:
            render.check_drawable(inst)
    except ValueError as exc:  # RenderSizeError, AnimationError
        raise UsageError(f"{args.file}: {exc}") from None
    if args.animate and not count:
        raise UsageError("--animate needs a plan: --plan FILE or --solve METHOD (repeat either for side by side)")
    if not args.animate:
        if count > 1:
            raise UsageError("a still picture draws one plan: add --animate to show several side by side")
        if Path(args.out).suffix.lower() != ".png":
            raise UsageError(f"--out {args.out}: a still picture is a .png (--animate writes .gif, .mp4, .svg or "
                             ".html)")
    if args.fps is not None and not args.animate:
        raise UsageError("--fps applies to --animate only")
    panels = _render_plans(args, inst)
    try:
        if args.animate:
            from .animate import Panel, animate, timeline  # imported on use, as above

            frames = animate(inst, [Panel(label, timeline(inst, plan)) for label, plan in panels], args.out,
                             fps=2.0 if args.fps is None else args.fps, title=args.title)
            print(f"wrote {args.out} ({frames} frames)")
            return 0
        render.render_instance(inst, panels[0][1] if panels else None, args.out, title=args.title)
    except ValueError as exc:  # RenderSizeError, AnimationError
        raise UsageError(f"{args.file}: {exc}") from None
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write ({exc.strerror})") from None
    print(f"wrote {args.out}")
    return 0


# ---------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    # imported on use: each command loads only what it runs
    from .demo import run_demo

    require_writable(args.out, "--out", folder=True)

    run_demo(out_dir=args.out, seed=args.seed)
    return 0


# ---------------------------------------------------------------------- make-eval-set
#: The kinds of eval set (one flag each; none: the exact cells), their default folders, and the options each
#: takes beyond --count, --seed, --out-dir and the engine flags. One command with a kind flag rather than
#: subcommands: every kind shares the output, seed and engine options, and each invocation stays as it was.
EVAL_SET_KINDS = {
    "exact": ("data", ("nodes", "agents", "densities")),
    "hard": ("data/hard", ("nodes", "agents", "resume", "label_budget", "label_work")),
    "shifted": ("data/shifted", ("families",)),
    "seed_distribution": ("data/seeddist", ("nodes", "agents")),
    "bench": ("data/bench", ("resume",)),
}
_KIND_OPTIONS = sorted({option for _, options in EVAL_SET_KINDS.values() for option in options})


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _kind_name(kind: str) -> str:
    return "the exact cells" if kind == "exact" else _flag(kind)


def eval_set_kind(args) -> str:
    """The kind of eval set ``args`` asks for; an option the kind does not take is a usage error."""
    kinds = [kind for kind in EVAL_SET_KINDS if kind != "exact" and getattr(args, kind)]
    if len(kinds) > 1:
        raise UsageError(f"make-eval-set: choose one of {', '.join(_flag(k) for k in kinds)}")
    kind = kinds[0] if kinds else "exact"
    takes = EVAL_SET_KINDS[kind][1]
    given = [option for option in _KIND_OPTIONS if option not in takes and getattr(args, option)]
    if given:
        option = given[0]
        owners = [_kind_name(k) for k, (_, takes_too) in EVAL_SET_KINDS.items() if option in takes_too]
        raise UsageError(f"make-eval-set: {_flag(option)} does not apply to {_kind_name(kind)} (it is an option of "
                         f"{' and '.join(owners)})")
    return kind


def cmd_make_eval_set(args) -> int:
    kind = eval_set_kind(args)
    out = Path(args.out_dir or EVAL_SET_KINDS[kind][0])
    require_writable(out, "--out-dir", folder=True)  # before any labelling work
    make = {"exact": _make_exact_sets, "hard": _make_hard_sets, "shifted": _make_shifted_sets,
            "seed_distribution": _make_seed_distribution_sets, "bench": _make_bench_suite}[kind]
    try:
        with open_engine(args) as engine:
            for path in make(args, out, engine):
                print(f"wrote {path}")
    except OSError as exc:
        raise UsageError(f"--out-dir {out}: cannot write ({exc.strerror})") from None
    return 0


def _make_exact_sets(args, out: Path, engine):
    # imported on use: each command loads only what it runs
    from .datasets import EVAL_SEED_BASE, cell_seed, make_eval_set

    if args.nodes is None or args.agents is None:
        raise UsageError("make-eval-set: --nodes and --agents are required (or give --hard, --shifted or "
                         "--seed-distribution)")
    for n in args.nodes:
        for k in args.agents:
            for density in args.densities or DENSITIES:
                seed = cell_seed(EVAL_SEED_BASE if args.seed is None else args.seed, n, k, density)
                yield make_eval_set(n, k, density, args.count or 50, seed, out, engine=engine)


def _make_hard_sets(args, out: Path, engine):
    # imported on use: each command loads only what it runs
    from .hard_datasets import (
        DEFAULT_LABEL_BUDGET,
        HARD_AGENTS,
        HARD_NODES,
        LABEL_WORK,
        LABEL_WORK_CAP_S,
        PER_FAMILY,
        make_hard_suite,
    )

    nodes = args.nodes or HARD_NODES
    if min(nodes) < MIN_NODES:
        raise UsageError(f"make-eval-set --hard: --nodes must be >= {MIN_NODES}, got {min(nodes)}")
    yield from make_hard_suite(out, nodes=nodes, agents=args.agents or HARD_AGENTS, per_family=args.count or PER_FAMILY,
                               budget=args.label_budget or (LABEL_WORK_CAP_S if args.label_work else DEFAULT_LABEL_BUDGET),
                               engine=engine, resume=args.resume, work=LABEL_WORK if args.label_work else None)


def _make_shifted_sets(args, out: Path, engine):
    # imported on use: each command loads only what it runs
    from .datasets import SHIFTED_COUNT, SHIFTED_SEED_BASE, make_shifted_sets

    yield from make_shifted_sets(out, count=args.count or SHIFTED_COUNT, engine=engine, families=args.families,
                                 seed_base=SHIFTED_SEED_BASE if args.seed is None else args.seed)


def _make_seed_distribution_sets(args, out: Path, engine):
    # imported on use: each command loads only what it runs
    from .datasets import SEED_DIST_COUNT, SEED_DIST_NODES, SEED_DIST_SEED_BASE, make_seed_dist_sets

    nodes = args.nodes or SEED_DIST_NODES
    if min(nodes) <= SEED_MIN_DISTANCE:
        raise UsageError(f"make-eval-set --seed-distribution: --nodes must be > {SEED_MIN_DISTANCE} (the goal "
                         f"lies {SEED_MIN_DISTANCE}+ hops from the start), got {min(nodes)}")
    for k in args.agents or [2]:
        yield from make_seed_dist_sets(out, nodes=nodes, count=args.count or SEED_DIST_COUNT, agents=k, engine=engine,
                                       seed_base=SEED_DIST_SEED_BASE if args.seed is None else args.seed)


def _make_bench_suite(args, out: Path, engine):
    # imported on use: each command loads only what it runs
    from .bench_suite import PER_FAMILY, make_suite

    if args.seed is not None:
        raise UsageError("make-eval-set --bench: the suite's seeds are fixed by its version; --seed does not apply")
    yield from make_suite(out, per_family=args.count or PER_FAMILY, engine=engine, resume=args.resume)


# ---------------------------------------------------------------------- main
def build_parser() -> Parser:
    # imported on use: each command loads only what it runs
    from .datasets import SHIFTED_FAMILIES

    parser = Parser(prog="gnncoord", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    g = sub.add_parser(
        "generate", help="write one random instance (or --count of them as JSON Lines)",
        description="Without --family: the seed's random generator (--density required). With --family: a "
                    "hard-regime family (gnncoord.families): per-agent goals, shared goal hubs, risky edges "
                    "at 2-3x and 0.3-0.6x of the edge's base cost, support from the edge's neighbourhood.")
    g.add_argument("--family", choices=FAMILIES, default=None,
                   help="hard-regime instance family (default: the seed's random generator)")
    node_count = int_at_least(2, MAX_NODES, "gnncoord.instance.MAX_NODES")
    team_size = int_at_least(1, MAX_AGENTS, "gnncoord.instance.MAX_AGENTS")
    g.add_argument("--nodes", type=node_count, required=True, help="number of nodes (>= 2; >= 4 with --family)")
    g.add_argument("--agents", type=team_size, required=True, help="team size (>= 1)")
    g.add_argument("--density", choices=DENSITIES, default=None,
                   help="edge density; required without --family, with --family random only (default moderate)")
    g.add_argument("--seed", type=int_at_least(0), required=True)
    g.add_argument("--out", help="output file (default: stdout)")
    g.add_argument("--count", type=int_at_least(1), default=1, help="instances to draw (JSON Lines if > 1)")
    g.add_argument("--risky-ratio", type=nonneg_float, default=None,
                   help="fraction of risky edges (default 0.3; with --family: the family's risky fraction)")
    g.add_argument("--support", choices=SUPPORT_POLICIES, default=None,
                   help="support-node policy (default endpoints; with --family the default is neighbors, "
                        "endpoints means support size 0 and any is rejected)")
    g.add_argument("--support-size", type=int_at_least(1), default=None,
                   help="support nodes drawn by the neighbors/any policies (default 2, with --family too)")
    g.add_argument("--support-cost", type=nonneg_float, default=0.0, help="c', cost of one support step")
    g.add_argument("--jitter", type=nonneg_float, default=None,
                   help="relative cost jitter in [0, 1) (default 0; with --family: random and grid only)")
    g.add_argument("--per-agent-goals", action="store_true",
                   help="random start and goal for each agent (always so with --family)")
    g.set_defaults(func=cmd_generate)

    s = sub.add_parser("solve", help="solve an instance file (.json or .jsonl)")
    s.add_argument("file")
    s.add_argument("--method", default="astar", help="solver (default: the fast exact solver)")
    s.add_argument("--time-limit", type=positive_float, default=None,
                   help="seconds per instance (anytime methods focal, subteam, alns, mip: default 10, best plan then; "
                        "gnn: sampled improvements until then, greedy only without it)")
    s.add_argument("--work-limit", type=positive_float, default=None,
                   help="a budget in the method's own unit of work, named in stats (astar and focal: node expansions, "
                        "subteam and alns: LNS steps, mip: CP-SAT deterministic time, gnn: policy decode steps and LNS "
                        "steps, dec-gnn and dec-astar: local decisions); "
                        "alone, a run is a function of the instance, the seed and the limit, on any machine; with "
                        "--time-limit, whichever comes first")
    s.add_argument("--memory-limit", type=positive_float, default=None, help="MiB per instance")
    s.add_argument("--seed", type=int_at_least(0), default=0, help="seed of learned and randomised methods")
    s.add_argument("--weight", type=at_least_one, default=None,
                   help="focal: one weighted-A* search proving cost <= weight * optimum (default: anytime, "
                        "decreasing weights)")
    s.add_argument("--checkpoint", default=None,
                   help="--method gnn: a checkpoint file or folder (default: models/default)")
    s.add_argument("--device", default=None, help="--method gnn: torch device, cpu (default), cuda[:N] or auto")
    s.add_argument("--search", choices=("sample", "beam", "lns", "alns"), default=None,
                   help="--method gnn: what runs after the greedy decode until --time-limit: sampled decodes (default), "
                        "critic-scored beam search, policy-guided sub-team LNS, or the adaptive LNS with the policy's "
                        "decodes as a repair arm (beam, lns and alns: 10 s without a limit)")
    s.add_argument("--decisions", choices=("all", "points"), default=None,
                   help="--method gnn: who the greedy decode asks the policy for: every agent (all, default) or only "
                        "agents at decision points (points: a risky edge ahead, or a support node near one; the others "
                        "walk their shortest paths)")
    s.add_argument("--cut-walks", choices=("on", "off"), default=None,
                   help="--method gnn: the walk cut of the greedy decode's plan (an agent whose walk helps nobody after "
                        "some step goes home from there by its shortest path where that lowers the cost); default on, "
                        "off with --search alns")
    s.add_argument("--inference", choices=("auto", "torch", "numpy"), default=None,
                   help="--method gnn: which implementation of the policy's weights decides: numpy (greedy, GINE "
                        "layers, CPU; starts about 2 s sooner, no torch import), torch, or auto (default: numpy for "
                        "a greedy decode without --time-limit or --work-limit on the CPU, else torch)")
    s.add_argument("--view-radius", type=int_at_least(0), default=None,
                   help="--method dec-gnn, dec-astar (SPEC section 9): each agent sees the nodes within this many hops "
                        "of its own (0: the whole graph; default 2)")
    s.add_argument("--message-hops", type=int_at_least(0), default=None,
                   help="--method dec-gnn, dec-astar: agents within this many hops of each other exchange messages "
                        "(0: everyone; default 2)")
    s.add_argument("--message-rounds", type=int_at_least(1), default=None,
                   help="--method dec-gnn, dec-astar: message rounds per joint step: waypoints first, then the "
                        "decisions of each round but the last (default 2)")
    s.add_argument("--json", action="store_true", help="one JSON object per instance")
    add_engine_arguments(s, default_workers=1, what="instances of a .jsonl file")
    s.set_defaults(func=cmd_solve)

    r = sub.add_parser("render", help="draw an instance and a plan to PNG, or animate plans side by side "
                                      "(GIF, MP4, SVG, HTML)")
    r.add_argument("file", help="instance file (.json, or .jsonl with --index)")
    r.add_argument("--index", type=int_at_least(0), default=None, help="which instance of a .jsonl file (0-based)")
    r.add_argument("--plan", action="append", metavar="PLAN",
                   help="JSON plan file (a list of joint actions or a solve --json output); repeat to animate "
                        "several side by side")
    r.add_argument("--solve", action="append", metavar="METHOD",
                   help="solve with METHOD and draw its plan (after any --plan); repeatable")
    r.add_argument("--time-limit", type=positive_float, default=None, help="--solve: the method's time limit (s)")
    r.add_argument("--animate", action="store_true",
                   help="animate the plans step by step; the format comes from --out's extension "
                        "(.gif, .svg, .html; .mp4 with the video extra)")
    r.add_argument("--fps", type=positive_float, default=None, help="--animate: steps per second [2]")
    r.add_argument("--labels", default=None, help="comma-separated panel labels, one per plan (default: the plan "
                                                  "file's name or the method)")
    r.add_argument("--partial", action="store_true", help="draw a plan that leaves agents off their goals "
                                                          "(otherwise refused as a plan for another instance)")
    r.add_argument("--out", required=True, help="file to write: .png, or with --animate .gif/.mp4/.svg/.html")
    r.add_argument("--title", default=None)
    r.set_defaults(func=cmd_render)

    e = sub.add_parser("make-eval-set",
                       help="generate instances and label them (exactly, --shifted families, or --hard with bounds)",
                       description="Exact sets: every line labelled by astar. --shifted: the shifted small families "
                                   "of gnncoord.datasets.SHIFTED_FAMILIES (data/shifted), 5-30 nodes and 1-4 agents, "
                                   "labelled by astar plus the naive cost. --hard: the hard-regime suites of "
                                   "gnncoord.hard_datasets (data/hard), labelled with lower bounds and the best "
                                   "plans of naive, astar, focal, subteam and mip within --label-budget each.")
    e.add_argument("--hard", action="store_true", help="build the hard-regime suites (defaults: data/hard's cells)")
    e.add_argument("--bench", action="store_true",
                   help="build the benchmark suite of gnncoord.bench_suite (data/bench; --count per family and cell, "
                        "default 8)")
    e.add_argument("--seed-distribution", action="store_true",
                   help="the seed paper's multi-EG distribution (gnncoord.seed_distribution; data/seeddist): "
                        "--nodes (default 5 10), --agents (default 2), --count (default 200)")
    e.add_argument("--shifted", action="store_true",
                   help="build the shifted small-family sets, one file per family (default folder data/shifted)")
    e.add_argument("--families", nargs="+", choices=list(SHIFTED_FAMILIES), default=None,
                   help="--shifted: only these families (default: all)")
    e.add_argument("--nodes", type=node_count, nargs="+", default=None,
                   help="node counts (with --hard default 50 100 200 500)")
    e.add_argument("--agents", type=team_size, nargs="+", default=None,
                   help="team sizes (with --hard default 8 16 32 64)")
    e.add_argument("--densities", choices=DENSITIES, nargs="+", default=None, help="densities (default: all three)")
    e.add_argument("--count", type=int_at_least(1), default=None,
                   help="instances per file (default 50; --shifted: per family, default 40), with --hard per "
                        "family and cell (default 1)")
    e.add_argument("--seed", type=int_at_least(0), default=None,
                   help="base seed, each file's seed is derived (default 10000; --shifted 30000)")
    e.add_argument("--resume", action="store_true", help="--hard, --bench: keep the cells whose files are complete")
    e.add_argument("--label-budget", type=positive_float, default=None,
                   help="--hard: seconds each labelling method gets per instance (default 5; with --label-work "
                        "a cap, default 60)")
    e.add_argument("--label-work", action="store_true",
                   help="--hard: label under the work limits of gnncoord.hard_datasets.LABEL_WORK (reproducible "
                        "labels), --label-budget only capping each method's time")
    e.add_argument("--out-dir", "--out", dest="out_dir", default=None,
                   help="output folder (default data, with --hard data/hard, with --shifted data/shifted)")
    add_engine_arguments(e, default_workers=2, what="labelling")
    e.set_defaults(func=cmd_make_eval_set)

    d = sub.add_parser("demo", help="generate, solve with every method, print a table, draw a picture")
    d.add_argument("--out", default="runs/demo", help="output folder")
    d.add_argument("--seed", type=int_at_least(0), default=0)
    d.set_defaults(func=cmd_demo)
    return parser


@terminate_as_interrupt()
def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as exc:
        print(f"error: {printable(str(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except BudgetError as exc:
        print(f"error: {printable(str(exc))}", file=sys.stderr)
        return EXIT_BUDGET
    except KeyboardInterrupt:
        return interrupted()
    except BrokenPipeError:
        return 0
    except MemoryError:
        print("error: out of memory: the input is beyond this machine's memory (size limits: docs/sizes.md)",
              file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
