"""The seed's general policy: multi-EG PPO with an MLP on random EGs of one size, scored greedily on data/.

    python experiments/general_mlp.py [--nodes 5 10] [--time-limit S]        # ppo_mlp per data/ cell
    python experiments/general_mlp.py --compare --train-seconds 600 --name general_mlp_seed
    python experiments/general_mlp.py --compare --nodes 10 --learners ppo-mlp --train-seconds 1080 \
        --ppo-overrides '{"observation": "edges"}' --name general_mlp_seed_h_edges     # one hypothesis
    python experiments/general_mlp.py --summarize general_mlp_seed=baseline general_mlp_seed_h_edges=edges \
        --name general_mlp_hypotheses                                                 # their table
    python experiments/general_mlp.py --compare --nodes 10 --learners ppo-mlp --seeds 0 1 2 ...  # 3 training seeds

``--compare`` (issue 18) trains the sb3-contrib ``MaskablePPO`` baseline and ``ppo_mlp`` on the
seed's own distribution (``gnncoord.seed_distribution``) for ``--train-seconds`` each, per node
count, and scores them beside naive, JSG and the shipped GNN on the seed-distribution eval sets
(``data/seeddist``) and on data/'s 2-agent sets of the same size: greedy mean optimality, success and
time per instance, with the seed's Fig. 3 view (optimality against 1 / time). With ``--seeds`` every
learner is trained once per seed; the report gives each learner's mean, its spread (the sample standard
deviation over seeds) and every seed's value, and ``--summarize`` tabulates the same.
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
import time
from pathlib import Path

# experiments/ is on sys.path when a script here runs
from table1 import add_override_flags, current_commit, machine, optimality, read_override_flags, write_csv

from gnncoord import load_instances
from gnncoord.dynamics import replay
from gnncoord.executor import open_executor
from gnncoord.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results"
DENSITIES = ("sparse", "moderate", "dense")
FIELDS = ("nodes", "agents", "density", "instances", "optimality", "success", "naive_optimality",
          "train_s", "global_step", "iterations")


def eval_sets(data: Path, nodes: int, agents: int, density: str) -> list[Path]:
    return sorted(data.glob(f"n{nodes}_a{agents}_{density}_s*.jsonl"))


def run_one(job) -> dict:
    """Train one multi-EG policy on ``(nodes, agents, density)`` random EGs, then score it on data/'s set."""
    from gnncoord.envs import TeamCoordEnv
    from gnncoord.methods import solve
    from gnncoord.seed_learners import ppo_mlp
    from gnncoord.threads import single_thread

    nodes, agents, density, args = job
    config = ppo_mlp.Args(**{"seed": args.seed, "num_nodes": nodes, "num_agents": agents, "density": density,
                             "total_timesteps": args.total_timesteps, "time_limit": args.time_limit,
                             "log_dir": args.log_dir, **args.overrides})
    agent, stats = ppo_mlp.train(config)
    scores, reached, naive = [], 0, []
    instances = [inst for path in eval_sets(Path(args.data), nodes, agents, density) for inst in load_instances(path)]
    with single_thread():
        for inst in instances:
            optimal = float(inst.meta["optimal_cost"])
            env = TeamCoordEnv(inst, "full", max_steps=config.max_steps)
            plan, _, ok = ppo_mlp.greedy_rollout(agent, env)
            scores.append(optimality(replay(inst, plan).cost, optimal) if ok else 0.0)
            reached += ok
            naive.append(optimality(solve(inst, "naive").cost, optimal))
    return {"nodes": nodes, "agents": agents, "density": density, "instances": len(instances),
            "optimality": statistics.fmean(scores), "success": reached / len(instances),
            "naive_optimality": statistics.fmean(naive), "train_s": round(stats["train_time_s"], 1),
            "global_step": stats["global_step"], "iterations": stats["iterations"]}


# ---------------------------------------------------------------------- --compare (issue 18)
LEARNERS = ("sb3", "ppo-mlp")


def compare_sets(seeddist: Path, data: Path, nodes: int, agents: int) -> dict[str, list[Path]]:
    """Eval set name -> files: the seed's distribution at ``nodes``, then data/'s cells of that size."""
    sets = {f"seeddist n{nodes}": sorted(seeddist.glob(f"seeddist_n{nodes}_a{agents}_*.jsonl")),
            f"ladder n{nodes}": sorted(seeddist.glob(f"ladder_n{nodes}_a{agents}_*.jsonl"))}
    for density in DENSITIES:
        sets[f"data n{nodes} {density}"] = eval_sets(data, nodes, agents, density)
    return {name: files for name, files in sets.items() if files}


def score(costs: list, times: list, instances: list) -> dict:
    """Mean optimality (0 for a failure), success and median seconds per instance."""
    from gnncoord.policy.decoding import optimality as ratio

    opts = [ratio(float(i.meta["optimal_cost"]), c) for c, i in zip(costs, instances)]
    return {"optimality": statistics.fmean(opts), "success": statistics.fmean(c is not None for c in costs),
            "time_s": statistics.median(times), "instances": len(instances)}


def train_and_score(job) -> list[dict]:
    """One learner trained on the seed's distribution at ``nodes``, then scored greedily on every set."""
    from gnncoord.envs import TeamCoordEnv
    from gnncoord.seed_learners import ppo_mlp, sb3_maskable
    from gnncoord.threads import single_thread

    learner, nodes, agents, seconds, seed, sets, log_dir, overrides = job
    with single_thread():
        if learner == "sb3":
            model, stats = sb3_maskable.train(sb3_maskable.Args(**{
                "num_nodes": nodes, "num_agents": agents, "seed": seed, "total_timesteps": 10**9,
                "time_limit": seconds, "log_dir": log_dir, **overrides.get("sb3", {})}))
            observation = overrides.get("sb3", {}).get("observation", "full")

            def solve_one(inst):
                return sb3_maskable.greedy_cost(model, inst, observation)
        else:
            config = ppo_mlp.Args(**{
                "num_nodes": nodes, "num_agents": agents, "seed": seed, "distribution": "seed",
                "total_timesteps": 10**9, "time_limit": seconds, "log_dir": log_dir, **overrides.get("ppo-mlp", {})})
            agent, stats = ppo_mlp.train(config)

            def solve_one(inst):
                plan, _, ok = ppo_mlp.greedy_rollout(agent, TeamCoordEnv(inst, config.observation))
                return replay(inst, plan).cost if ok else None
        rows = []
        for name, files in sets.items():
            instances = [inst for f in files for inst in load_instances(f)]
            costs, times = [], []
            for inst in instances:
                started = time.perf_counter()
                costs.append(solve_one(inst))
                times.append(time.perf_counter() - started)
            rows.append({"set": name, "nodes": nodes, "method": learner, "seed": seed,
                         **score(costs, times, instances),
                         "train_s": round(stats["train_time_s"], 1), "train_steps": stats["global_step"]})
    return rows


def over_seeds(rows: list[dict]) -> dict:
    """One learner's rows on one set, one per training seed: mean optimality and success, the spread (sample
    standard deviation over seeds, 0 for one seed) and every seed's value in seed order."""
    rows = sorted(rows, key=lambda r: int(r["seed"]) if str(r.get("seed", "")).strip() else 0)
    values = [float(r["optimality"]) for r in rows]
    return {"mean": statistics.fmean(values), "spread": statistics.stdev(values) if len(values) > 1 else 0.0,
            "values": values,
            "success": statistics.fmean(float(r["success"]) for r in rows),
            "time_s": statistics.median(float(r["time_s"]) for r in rows)}


def seeds_entry(agg: dict) -> str:
    """``mean ± spread (seed values)`` for several seeds, the value alone for one."""
    if len(agg["values"]) == 1:
        return f"{agg['mean']:.3f}"
    return f"{agg['mean']:.3f} ± {agg['spread']:.3f} ({', '.join(f'{v:.3f}' for v in agg['values'])})"


def classical_and_gnn_rows(nodes: int, sets: dict, checkpoint: str) -> list[dict]:
    """naive, JSG (exact; its time) and the shipped GNN (greedy, no training on this distribution)."""
    from gnncoord.methods import BudgetExceeded, solve
    from gnncoord.policy.decoding import run_policy
    from gnncoord.policy.solver import load_policy
    from gnncoord.threads import single_thread

    policy = load_policy(checkpoint)
    rows = []
    for name, files in sets.items():
        instances = [inst for f in files for inst in load_instances(f)]
        per_method = {"naive": ([], []), "jsg": ([], []), "gnn": ([], [])}
        with single_thread():
            for inst in instances:
                for method in per_method:
                    started = time.perf_counter()
                    try:
                        if method == "gnn":
                            out = run_policy(policy, [inst])[0]
                            cost = out.cost if out.reached else None
                        else:
                            cost = solve(inst, method, time_limit=30).cost
                    except BudgetExceeded:
                        cost = None
                    per_method[method][0].append(cost)
                    per_method[method][1].append(time.perf_counter() - started)
        for method, (costs, times) in per_method.items():
            rows.append({"set": name, "nodes": nodes, "method": method, "seed": "", **score(costs, times, instances),
                         "train_s": "", "train_steps": ""})
    return rows


COMPARE_FIELDS = ("set", "nodes", "method", "seed", "instances", "optimality", "success", "time_s", "train_s",
                  "train_steps")


def compare_report(rows: list[dict], args, argv: list[str], elapsed: float, commit: str) -> str:
    methods = ["naive", "jsg", *args.learners, "gnn"]
    sets = list(dict.fromkeys(r["set"] for r in rows))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["set"], r["method"]), []).append(r)
    cell = {key: over_seeds(members) for key, members in groups.items()}
    seeds = args.seeds
    lines = ["# The seed's second paradigm: one MLP policy for any N-node EG (2 agents)", "",
             "Generated by `experiments/general_mlp.py --compare`; numbers from one run, nothing edited by hand.", "",
             f"- Command: `python experiments/general_mlp.py {shlex.join(argv)}` (commit {commit}, "
             f"{elapsed / 60:.1f} min of wall time).",
             f"- Machine: {machine()}; {args.jobs} training(s) at a time, one torch thread each.",
             f"- Learners, each trained for {args.train_seconds:g} s per node count on the seed's distribution "
             "(every connected graph with its goal >= 2 hops from its start, half the edges risky, endpoints as "
             "support; all of it at 5 nodes, 20,000 draws at 10), "
             + (f"seed {seeds[0]}" if len(seeds) == 1 else
                f"{len(seeds)} training seeds ({', '.join(map(str, seeds))}): each learner entry is the mean over "
                "seeds ± the spread (sample standard deviation over seeds), then every seed's value in seed order")
             + ": `sb3` = sb3-contrib MaskablePPO, 128x128 MLP, sb3 defaults, plain masked argmax; "
             "`ppo-mlp` = the project's CleanRL-style learner (its multi-EG defaults, greedy with cycle breaking). "
             "Both see `full` observations (one-hot positions and goals, ADJ, SUP) unless an override says otherwise."
             + "".join(f" Overrides for {m}: `{o}`." for m, o in args.all_overrides.items() if o),
             "- `gnn` = `models/default`, greedy, never trained on this distribution. `jsg` is exact "
             "(optimality 1 where it finishes in 30 s). Optimality = optimal / achieved cost, 0 for a team that "
             "never reaches its goals; time = median seconds per instance (inference only for the learners).",
             "- Eval sets: `data/seeddist` (200 instances per size, astar labels, seeds 50,005 and 50,010; at 5 "
             "nodes they are members of the enumeration the learners train on, as in the seed), where present "
             "`ladder n10` (the seed's public 10-node script's set: one 2 x 5 ladder graph, every choice of 4 "
             "risky edges, 715 instances) and data/'s 2-agent sets of the same size.",
             "- The seed reports about 0.70 at 5 nodes and 0.80 at 10 nodes for its general policy.", "",
             "| set | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for name in sets:
        entries = []
        for m in methods:
            r = cell.get((name, m))
            entries.append("" if r is None else f"{seeds_entry(r)} ({100 * r['success']:.0f}%, "
                                                f"{1e3 * r['time_s']:.2f} ms)")
        lines.append(f"| {name} | " + " | ".join(entries) + " |")
    lines += ["", "Each entry: mean optimality (success, median time per instance)"
              + ("; learners: mean over seeds ± spread (every seed's value)." if len(seeds) > 1 else "."), "",
              "| learner | nodes | seed | training (s) | training steps |", "|---|---|---|---|---|"]
    for r in rows:
        if r["method"] in LEARNERS and r["set"].startswith("seeddist"):
            lines.append(f"| {r['method']} | {r['nodes']} | {r['seed']} | {r['train_s']} | {r['train_steps']:,} |")
    lines.append("")
    for n in args.nodes:
        target = {5: 0.70, 10: 0.80}.get(n)
        for m in args.learners:
            r = cell.get((f"seeddist n{n}", m))
            if r is not None and target is not None:
                verdict = "met" if r["mean"] >= target else "missed"
                over = f" (mean of {len(r['values'])} seeds: {seeds_entry(r)})" if len(r["values"]) > 1 else ""
                lines.append(f"- Target at {n} nodes (>= {target:.2f}): {m} {r['mean']:.3f}{over}, **{verdict}**.")
            r = cell.get((f"ladder n{n}", m))
            if r is not None and target is not None:  # the seed's public code's set: context, not the target
                lines.append(f"- On the seed's public {n}-node ladder set (not the target's distribution): {m} "
                             f"{seeds_entry(r)}.")
    lines += ["", f"![optimality against 1 / time]({args.name}.png)", ""]
    return "\n".join(lines)


def compare_figure(rows: list[dict], path: Path) -> None:
    from gnncoord.plots import png_bytes, pyplot

    plt = pyplot()
    sets = [s for s in dict.fromkeys(r["set"] for r in rows) if s.startswith(("seeddist", "ladder"))]
    fig, axes = plt.subplots(1, len(sets), figsize=(5.5 * len(sets), 4), squeeze=False)
    for ax, name in zip(axes[0], sets):
        for r in rows:
            if r["set"] == name:
                ax.scatter(1.0 / max(r["time_s"], 1e-6), r["optimality"], label=r["method"], s=40)
        handles = dict(zip(*ax.get_legend_handles_labels()[::-1]))  # one legend entry per method, not per seed
        ax.legend(handles.values(), handles.keys(), fontsize=8)
        ax.set_xscale("log")
        ax.set_ylim(0, 1.05)
        ax.set_title(name)
        ax.set_xlabel("1 / time per instance (1/s)")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("mean optimality")
    from gnncoord.files import atomic_write_bytes

    atomic_write_bytes(path, png_bytes(fig))


def run_compare(args, given: list[str]) -> int:
    unknown = [m for m in args.learners if m not in LEARNERS]
    if unknown or not args.train_seconds > 0:
        print(f"error: --learners from {', '.join(LEARNERS)} and --train-seconds > 0", file=sys.stderr)
        return 2
    sets = {n: compare_sets(Path(args.seeddist), Path(args.data), n, 2) for n in args.nodes}
    missing = [n for n, s in sets.items() if not any(k.startswith("seeddist") for k in s)]
    if missing:
        print(f"error: --seeddist {args.seeddist}: no seed-distribution set for {missing[0]} nodes (build them with "
              "gnncoord make-eval-set --seed-distribution)", file=sys.stderr)
        return 2
    started, commit, rows = time.perf_counter(), current_commit(), []
    jobs = [(m, n, 2, args.train_seconds, seed, sets[n], args.log_dir, args.all_overrides)
            for n in args.nodes for m in args.learners for seed in args.seeds]
    with open_executor(args.jobs) as engine:
        for learned in engine.imap(train_and_score, jobs, desc="training"):
            rows += learned
            print(f"{learned[0]['method']} n={learned[0]['nodes']} seed {learned[0]['seed']}: " + ", ".join(
                f"{r['set']} {r['optimality']:.3f}" for r in learned), flush=True)
    for n in args.nodes:
        rows += classical_and_gnn_rows(n, sets[n], args.checkpoint)
    out = Path(args.out)
    write_csv(out / f"{args.name}.csv", rows, COMPARE_FIELDS)
    compare_figure(rows, out / f"{args.name}.png")
    atomic_write_text(out / f"{args.name}.md", compare_report(rows, args, given, time.perf_counter() - started,
                                                              commit))
    print(f"wrote {out / (args.name + '.md')}")
    return 0


# ---------------------------------------------------------------------- --summarize (issue 18's hypotheses)
def read_compare_rows(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_summarize(args, given: list[str]) -> int:
    """One row per ``NAME=LABEL`` report: the learner's scores beside the first (the baseline)."""
    runs = []
    for item in args.summarize:
        name, _, label = item.partition("=")
        csv_path, md_path = Path(args.out) / f"{name}.csv", Path(args.out) / f"{name}.md"
        if not csv_path.is_file() or not md_path.is_file():
            print(f"error: --summarize {item}: no {csv_path.name} and {md_path.name} in {args.out}", file=sys.stderr)
            return 2
        command = next((line.split("`")[1] for line in md_path.read_text().splitlines()
                        if line.startswith("- Command: `")), "")
        rows = [r for r in read_compare_rows(csv_path) if r["method"] == args.summary_learner
                and int(r["nodes"]) == args.summary_nodes]
        if not rows:
            print(f"error: --summarize {item}: no {args.summary_learner} rows at {args.summary_nodes} nodes in "
                  f"{csv_path}", file=sys.stderr)
            return 2
        by_set: dict[str, list[dict]] = {}
        for r in rows:
            by_set.setdefault(r["set"], []).append(r)
        runs.append((name, label or name, command, by_set))
    n = args.summary_nodes
    sets = [f"seeddist n{n}", f"ladder n{n}"]
    data_sets = [f"data n{n} {d}" for d in DENSITIES]
    base = over_seeds(runs[0][3][sets[0]])["mean"] if sets[0] in runs[0][3] else None
    lines = [f"# Issue 18's hypotheses: {args.summary_learner} at {n} nodes on the seed's distribution", "",
             "Generated by `python experiments/general_mlp.py " + shlex.join(given) + "` from the reports named below "
             "(each its own run of `general_mlp.py --compare`); nothing edited by hand.", "",
             "- Each row changes what its label says against the first (the baseline). A row over several "
             "training seeds gives the mean, the spread (sample standard deviation over seeds) and every seed's "
             "value; a row of one seed has no spread, so differences smaller than the spread seen elsewhere may be "
             f"noise. Greedy mean optimality (success). The target "
             f"is on `seeddist n{n}`; `ladder n{n}` is the seed's public {n}-node set; `data n{n}` is the mean "
             "over data/'s three 2-agent density sets.", "",
             f"| hypothesis | report | seeds | training (s) | steps | seeddist n{n} mean | spread | every seed | "
             f"change | ladder n{n} | data n{n} |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    def entry(cells: dict, key: str) -> str:
        if key not in cells:
            return ""
        agg = over_seeds(cells[key])
        return f"{seeds_entry(agg)} ({100 * agg['success']:.0f}%)"

    for name, label, _, cells in runs:
        first = (cells.get(sets[0]) or next(iter(cells.values())))[0]
        agg = over_seeds(cells[sets[0]]) if sets[0] in cells else None
        change = "" if agg is None or base is None or name == runs[0][0] else f"{agg['mean'] - base:+.3f}"
        data = [over_seeds(cells[k])["mean"] for k in data_sets if k in cells]
        count = len(agg["values"]) if agg else len(cells[next(iter(cells))])
        seed_cells = ("", "", "") if agg is None else (
            f"{agg['mean']:.3f} ({100 * agg['success']:.0f}%)", f"{agg['spread']:.3f}" if count > 1 else "-",
            ", ".join(f"{v:.3f}" for v in agg["values"]))
        steps = sorted({int(r["train_steps"]) for r in cells.get(sets[0], [first])})
        steps_cell = f"{steps[0]:,}" if len(steps) == 1 else f"{steps[0]:,}-{steps[-1]:,}"
        lines.append(f"| {label} | [{name}]({name}.md) | {count} | {float(first['train_s']):.0f} | {steps_cell} | "
                     + " | ".join(seed_cells) + f" | {change} | {entry(cells, sets[1])} | "
                     + (f"{statistics.fmean(data):.3f}" if data else "") + " |")
    lines += ["", "Commands:", ""] + [f"- {label}: `{command}`"
                                        for _, label, command, _ in runs] + [""]
    out = Path(args.out) / f"{args.name}.md"
    atomic_write_text(out, "\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {out}")
    return 0


def report(rows: list[dict], argv: list[str], elapsed: float, commit: str, args) -> str:
    lines = ["# The seed's general (multi-EG) MLP PPO policy on data/'s labelled sets", "",
             "Generated by `experiments/general_mlp.py`; numbers from one run, nothing edited by hand.", "",
             f"- Command: `python experiments/general_mlp.py {' '.join(argv)}` "
             f"(commit {commit}, {elapsed / 60:.1f} min of wall time).",
             f"- Machine: {machine()}; {args.jobs} training(s) at a time, one torch thread each.",
             "- One policy per row: `gnncoord.seed_learners.ppo_mlp` multi-EG (`full` observations: one-hot positions and "
             "goals, ADJ, SUP), trained on fresh random EGs of that size, team size and density, "
             f"{args.total_timesteps:,} steps at most"
             + (f" or {args.time_limit:g} s" if args.time_limit else "") + f", seed {args.seed}"
             + (f", overrides `{args.overrides}`" if args.overrides else "") + ".",
             "- Scored by greedy decoding (with cycle breaking) on every instance of the matching "
             "`data/n{nodes}_a{agents}_{density}_s*.jsonl` set, against its JSG-optimal labels; "
             "a team that does not reach its goals scores 0. Naive: independent shortest paths.",
             "- The seed reports about 0.70 (5 nodes) and 0.80 (10 nodes) for its general PPO policy "
             "with 2 agents.", "",
             "| nodes | agents | density | instances | optimality | success | naive | training (s) | steps |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['nodes']} | {r['agents']} | {r['density']} | {r['instances']} | {r['optimality']:.3f} | "
                     f"{r['success']:.1%} | {r['naive_optimality']:.3f} | {r['train_s']:.0f} | {r['global_step']:,} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--nodes", type=int, nargs="+", default=[5, 10], help="EG sizes, one policy each")
    parser.add_argument("--agents", type=int, nargs="+", default=[2], help="team sizes, one policy each")
    parser.add_argument("--densities", nargs="+", default=list(DENSITIES), choices=DENSITIES)
    parser.add_argument("--total-timesteps", type=int, default=1_000_000)
    parser.add_argument("--time-limit", type=float, default=None, help="training seconds per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="--compare: train every learner once per seed (default: --seed alone)")
    add_override_flags(parser, ("ppo-mlp", "sb3"))
    parser.add_argument("--data", default=str(ROOT / "data"), help="directory of the labelled sets")
    parser.add_argument("--jobs", type=int, default=2, help="policies trained at once")
    parser.add_argument("--log-dir", default=None, help="TensorBoard root for the trainings (default: none)")
    parser.add_argument("--out", default=str(OUT), help="directory for NAME.md and NAME.csv")
    parser.add_argument("--name", default="general_mlp", help="file stem of the report")
    parser.add_argument("--compare", action="store_true",
                        help="issue 18: sb3 and ppo_mlp on the seed's distribution beside naive, JSG and the GNN")
    parser.add_argument("--train-seconds", type=float, default=600.0, help="--compare: training per learner and size")
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), help="--compare: sb3, ppo-mlp")
    parser.add_argument("--seeddist", default=str(ROOT / "data" / "seeddist"), help="--compare: seed-distribution sets")
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "default"), help="--compare: the GNN")
    parser.add_argument("--summarize", nargs="+", metavar="NAME=LABEL", default=None,
                        help="tabulate earlier --compare reports NAME (in --out), the first as the baseline")
    parser.add_argument("--summary-learner", default="ppo-mlp", help="--summarize: whose rows")
    parser.add_argument("--summary-nodes", type=int, default=10, help="--summarize: at which size")
    args = parser.parse_args(argv)
    given = sys.argv[1:] if argv is None else argv
    if args.seeds is not None and not args.compare and not args.summarize:
        print("error: --seeds applies to --compare only", file=sys.stderr)
        return 2
    args.seeds = list(dict.fromkeys(args.seeds)) if args.seeds else [args.seed]
    if args.summarize:
        return run_summarize(args, given)
    overrides = read_override_flags(args)
    if overrides is None:
        return 2
    args.overrides = overrides["ppo-mlp"]
    args.all_overrides = overrides
    if args.compare:
        return run_compare(args, given)
    if args.jobs < 1 or args.total_timesteps < 1 or (args.time_limit is not None and args.time_limit <= 0):
        print("error: --jobs and --total-timesteps must be >= 1 and --time-limit > 0", file=sys.stderr)
        return 2
    cells = [(n, k, d) for n in args.nodes for k in args.agents for d in args.densities]
    missing = [f"n{n}_a{k}_{d}" for n, k, d in cells if not eval_sets(Path(args.data), n, k, d)]
    if missing:
        print(f"error: {args.data}: no labelled set for {', '.join(missing)}", file=sys.stderr)
        return 2
    started, commit, rows = time.perf_counter(), current_commit(), []
    # One job runs in this process: no fork of a process that may already have run torch's thread pools.
    with open_executor(args.jobs) as engine:
        for row in engine.imap(run_one, [(*cell, args) for cell in cells], progress=False):
            rows.append(row)
            print(f"[{len(rows)}/{len(cells)}] n={row['nodes']} N={row['agents']} {row['density']}: optimality "
                  f"{row['optimality']:.3f}, success {row['success']:.1%} after {row['train_s']:.0f} s", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / f"{args.name}.csv", rows, FIELDS)
    atomic_write_text(out / f"{args.name}.md", report(rows, given, time.perf_counter() - started, commit, args))
    print(f"wrote {out / (args.name + '.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
