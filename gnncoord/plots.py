"""Report figures: generalisation curves, optimality versus speed, policy plans beside optimal ones."""

from __future__ import annotations

import io
from statistics import median

import numpy as np

from .render import draw, layout


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed), imported on first use."""
    # imported on use: matplotlib loads only for figures
    import matplotlib

    matplotlib.use("Agg")
    # imported on use: matplotlib loads only for figures
    import matplotlib.pyplot as plt

    return plt


def png_bytes(fig) -> bytes:
    """``fig`` as PNG bytes (dpi 120, tight box); the figure is closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    pyplot().close(fig)
    return buf.getvalue()


def generalization_figure(summary: dict, train_range: tuple[int, int] | None = None) -> bytes:
    """Optimality and success against graph size, one line per team size, training sizes shaded."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    teams = sorted({g["agents"] for g in summary["groups"]})
    for k in teams:
        groups = sorted((g for g in summary["groups"] if g["agents"] == k), key=lambda g: g["nodes"])
        nodes = [g["nodes"] for g in groups]
        axes[0].plot(nodes, [g["mean_optimality"] for g in groups], "o-", label=f"{k} agents")
        axes[0].plot(nodes, [g["naive_optimality"] for g in groups], ":", color=axes[0].lines[-1].get_color(),
                     alpha=0.6)
        axes[1].plot(nodes, [100 * g["success_rate"] for g in groups], "o-", label=f"{k} agents")
    for ax, label in zip(axes, ["mean optimality (dotted: naive)", "success (%)"]):
        if train_range:
            ax.axvspan(train_range[0], train_range[1], color="grey", alpha=0.15, label="training sizes")
        ax.set_xlabel("nodes")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0, 1.02)
    axes[1].set_ylim(0, 102)
    axes[0].legend(fontsize=8)
    return png_bytes(fig)


def optimality_time_figure(rows: list[dict], extra_points: dict | None = None) -> bytes:
    """The seed's Fig. 2/3 view: optimality against 1 / solution time (log), per (nodes, agents) group."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    keys = sorted({(r["nodes"], r["agents"]) for r in rows})
    series = {"policy": ("policy_time_s", "optimality", "o"), "naive": ("naive_time_s", "naive_optimality", "s"),
              "astar": ("exact_time_s", None, "^")}
    for label, (time_key, opt_key, marker) in series.items():
        xs, ys = [], []
        for key in keys:
            members = [r for r in rows if (r["nodes"], r["agents"]) == key and r.get(time_key)]
            if not members:
                continue
            xs.append(1.0 / max(median(r[time_key] for r in members), 1e-6))
            ys.append(1.0 if opt_key is None else float(np.mean([r[opt_key] for r in members])))
        ax.scatter(xs, ys, marker=marker, label=label, alpha=0.8)
    for label, (xs, ys) in (extra_points or {}).items():
        ax.scatter(xs, ys, marker="x", label=label, alpha=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("1 / solution time (1/s), median per (nodes, agents) group")
    ax.set_ylabel("mean optimality")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return png_bytes(fig)


def examples_figure(rows: list[dict], instances, count: int = 3) -> bytes:
    """The worst few instances: the policy's plan (left) beside the optimal plan (right)."""

    plt = pyplot()
    chosen = sorted(rows, key=lambda r: (r["optimality"], -r["nodes"]))[:count]
    fig, axes = plt.subplots(len(chosen), 2, figsize=(9, 4.2 * len(chosen)), squeeze=False)
    for (left, right), row in zip(axes, chosen):
        inst = instances[row["index"]]
        xy = layout(inst)
        policy_title = (f"policy: cost {row['policy_cost']:g}" if row["reached"] else "policy: did not arrive")
        draw(left, inst, row["plan"], xy=xy, title=f"{inst.name} #{row['index']} - {policy_title}")
        draw(right, inst, inst.meta.get("optimal_plan"), xy=xy, title=f"optimal: cost {row['optimal_cost']:g}")
    return png_bytes(fig)


def report_figures(summary: dict, rows: list[dict], instances, train_range=None, examples: int = 3):
    figures = [("generalization.png", generalization_figure(summary, train_range)),
               ("optimality_vs_time.png", optimality_time_figure(rows))]
    if examples:
        figures.append(("examples.png", examples_figure(rows, instances, examples)))
    return figures
