"""Learning curves from TensorBoard event files: eval optimality per set and training success.

    python experiments/learning_curves.py runs/full runs/ppo_only --out docs/results/learning_curves.png
    python experiments/learning_curves.py runs/general_mlp_seed_hours runs/general_mlp_seed_h_edges \
        --tags charts/success_rate charts/episodic_team_cost losses/entropy --out docs/results/curves.png

A run folder's events are read recursively (a ``--log-dir`` root with one run below it works).
``--tags``: one panel per scalar tag instead of the default two (GNN eval optimality, success).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from gnncoord.files import atomic_write_bytes  # noqa: E402
from gnncoord.plots import png_bytes, pyplot  # noqa: E402


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {}
    for events in sorted(run_dir.rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})  # 0 = keep every point, not a sample
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            out.setdefault(tag, []).extend((e.step, e.value) for e in acc.Scalars(tag))
    return {k: sorted(v) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", default=str(REPO / "docs" / "results" / "learning_curves.png"))
    parser.add_argument("--tags", nargs="+", default=None, help="scalar tags, one panel each")
    parser.add_argument("--smooth", type=int, default=1, help="--tags: running mean over this many points")
    parser.add_argument("--labels", nargs="+", default=None, help="--tags: legend names, one per run")
    args = parser.parse_args(argv)
    if args.labels is not None and len(args.labels) != len(args.runs):
        print(f"error: --labels: {len(args.labels)} names for {len(args.runs)} runs", file=sys.stderr)
        return 2
    missing = [run for run in args.runs if not any(Path(run).rglob("events.out.tfevents.*"))]
    if missing:
        print(f"error: {missing[0]}: no TensorBoard event files below it", file=sys.stderr)
        return 2
    if args.tags:
        return tag_panels(args)
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run in args.runs:
        data = scalars(Path(run))
        name = Path(run).name
        if "eval/optimality/mean" in data:
            steps, values = zip(*data["eval/optimality/mean"])
            axes[0].plot(steps, values, "o-", label=name)
        if "charts/success_rate" in data:
            steps, values = zip(*data["charts/success_rate"])
            axes[1].plot(steps, values, label=name)
        for tag, values in data.items():
            if tag.startswith("eval/optimality/") and tag != "eval/optimality/mean":
                print(f"{name} {tag}: first {values[0][1]:.3f} at {values[0][0]}, last {values[-1][1]:.3f} at "
                      f"{values[-1][0]}, best {max(v for _, v in values):.3f}")
    axes[0].set(xlabel="PPO environment steps after the warm start",
                ylabel="greedy mean optimality on eval sets", ylim=(0, 1.02))
    axes[1].set(xlabel="environment steps", ylabel="training-episode success (sampled actions)", ylim=(0, 1.02))
    for ax in axes:
        ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    atomic_write_bytes(args.out, png_bytes(fig))
    print(f"wrote {args.out}")
    return 0


def tag_panels(args) -> int:
    """One panel per tag, one line per run (a running mean over ``--smooth`` points)."""
    import numpy as np

    plt = pyplot()
    fig, axes = plt.subplots(1, len(args.tags), figsize=(4.6 * len(args.tags), 3.8), squeeze=False)
    for run, label in zip(args.runs, args.labels or [Path(run).name for run in args.runs]):
        data = scalars(Path(run))
        for ax, tag in zip(axes[0], args.tags):
            if tag not in data:
                continue
            steps, values = map(np.asarray, zip(*data[tag]))
            k = max(1, min(args.smooth, len(values)))
            smoothed = np.convolve(values, np.ones(k) / k, mode="valid")
            ax.plot(steps[k - 1:], smoothed, label=label, lw=1)
            print(f"{label} {tag}: first {values[0]:.3f}, last {smoothed[-1]:.3f} at step {steps[-1]:,}")
    for ax, tag in zip(axes[0], args.tags):
        ax.set(xlabel="environment steps", title=tag)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    atomic_write_bytes(args.out, png_bytes(fig))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
