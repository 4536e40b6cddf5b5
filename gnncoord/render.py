"""Pictures of instances and plans: risky edges, support nodes, starts, goals and agents' paths."""

from __future__ import annotations

import io
import os

import numpy as np

from .dynamics import replay

#: Largest instance drawn. The layout (Kamada-Kawai) keeps an n x n distance matrix and costs
from .files import atomic_write_bytes
from .instance import Instance

#: Largest instance drawn. The layout (Kamada-Kawai) keeps an n x n distance matrix and costs
#: O(n^2) per iteration, and a picture of thousands of labelled nodes shows nothing: above this,
#: :func:`layout` raises :class:`RenderSizeError` (``gnncoord render`` exits 2).
RENDER_MAX_NODES = 500

AGENT_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]


class RenderSizeError(ValueError):
    """The instance is too big to draw (more than :data:`RENDER_MAX_NODES` nodes)."""


def layout(inst: Instance) -> np.ndarray:
    """Deterministic 2-D node positions (Kamada-Kawai on hop distances)."""
    if inst.num_nodes > RENDER_MAX_NODES:
        raise RenderSizeError(f"cannot draw {inst.num_nodes:,} nodes: rendering is limited to {RENDER_MAX_NODES} "
                              "(the layout is O(n^2) in memory and time; docs/sizes.md)")
    # imported on use: networkx loads only where a graph algorithm needs it
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(range(inst.num_nodes))
    g.add_edges_from((u, v) for u, v, _ in inst.edges)
    pos = nx.kamada_kawai_layout(g)
    return np.array([pos[i] for i in range(inst.num_nodes)])


def draw(ax, inst: Instance, plan=None, *, xy: np.ndarray | None = None, title: str | None = None) -> None:
    """Draw ``inst`` (and the paths of ``plan``) on a matplotlib axis."""
    xy = layout(inst) if xy is None else xy
    risky = inst.edge_risky
    for e, (u, v, c) in enumerate(inst.edges):
        style = dict(color="#e6550d", lw=2.6, ls="--", zorder=1) if risky[e] else dict(color="#999", lw=1.2, zorder=1)
        ax.plot(*xy[[u, v]].T, **style)
        label = f"{c:g}/{inst.edge_reduced_cost[e]:g}" if risky[e] else f"{c:g}"
        ax.text(*xy[[u, v]].mean(axis=0), label, fontsize=6, color=style["color"], ha="center", va="center",
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8), zorder=2)
    supporters = np.flatnonzero(inst.is_support_node)
    for e, z in inst.support_index.T.tolist():
        if z not in (inst.edge_u[e], inst.edge_v[e]):
            mid = xy[[inst.edge_u[e], inst.edge_v[e]]].mean(axis=0)
            ax.plot(*np.stack([xy[z], mid]).T, color="#fdae6b", lw=0.8, ls=":", zorder=1)
    ax.scatter(*xy.T, s=160, c="white", edgecolors="#333", zorder=3)
    ax.scatter(*xy[supporters].T, s=260, facecolors="none", edgecolors="#e6550d", lw=1.5, zorder=3)
    for i, p in enumerate(xy):
        ax.text(*p, str(i), fontsize=7, ha="center", va="center", zorder=4)
    for s in set(inst.starts):
        ax.scatter(*xy[s], s=420, marker="s", facecolors="none", edgecolors="green", lw=2, zorder=3)
    for g in set(inst.goals):
        ax.scatter(*xy[g], s=520, marker="*", facecolors="none", edgecolors="black", lw=1.2, zorder=3)

    if plan is not None and len(plan):
        traj = replay(inst, plan).positions
        n, N = inst.num_nodes, inst.num_agents
        offsets = (np.arange(N) - (N - 1) / 2) * 0.018
        for k in range(N):
            color = AGENT_COLORS[k % len(AGENT_COLORS)]
            path = xy[traj[:, k]] + offsets[k]
            for t in range(len(plan)):
                if traj[t, k] != traj[t + 1, k]:
                    ax.annotate("", xy=path[t + 1], xytext=path[t], zorder=5,
                                arrowprops=dict(arrowstyle="->", color=color, lw=1.6))
                elif plan[t][k] == n:
                    ax.scatter(*path[t], marker="P", s=70, color=color, zorder=6)
            ax.plot([], [], color=color, label=f"agent {k}")
        ax.legend(loc="best", fontsize=7, frameon=False)
    ax.set_title(title or inst.name or "instance", fontsize=9)
    ax.set_aspect("equal")
    ax.axis("off")


def render_instance(inst: Instance, plan, out_path: str | os.PathLike, title: str | None = None) -> None:
    """Write a PNG of ``inst`` with ``plan``'s paths (arrows; a cross marks a support step)."""
    xy = layout(inst)  # first: an instance too big to draw fails before any figure exists
    # imported on use: matplotlib loads only for figures
    import matplotlib

    matplotlib.use("Agg")
    # imported on use: matplotlib loads only for figures
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    draw(ax, inst, plan, xy=xy, title=title)
    fig.text(0.01, 0.01, "dashed orange: risky (cost/supported)   ring: support node   "
             "square: start   star: goal   cross: support step", fontsize=6)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(out_path, buf.getvalue())


def render_rgb(inst: Instance, positions, size: int = 400) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 picture of the instance with agents at ``positions`` (for envs)."""
    xy = layout(inst)
    # imported on use: matplotlib loads only for figures
    import matplotlib

    matplotlib.use("Agg")
    # imported on use: matplotlib loads only for figures
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(size / 100, size / 100), dpi=100)
    draw(ax, inst, xy=xy)
    for k, v in enumerate(np.asarray(positions)):
        ax.scatter(*(xy[v] + (k - (len(positions) - 1) / 2) * 0.02), s=60,
                   color=AGENT_COLORS[k % len(AGENT_COLORS)], zorder=7)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
