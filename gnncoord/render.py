"""Pictures of instances and plans: risky edges, support nodes, starts, goals and agents' paths."""

from __future__ import annotations

import io
import os

import numpy as np

from .dynamics import replay
from .files import atomic_write_bytes
from .instance import Instance

#: Largest instance drawn without ``positions``. The layout (Kamada-Kawai) keeps an n x n distance
#: matrix and costs O(n^2) per iteration: above this, :func:`layout` raises :class:`RenderSizeError`
#: (``gnncoord render`` exits 2).
RENDER_MAX_NODES = 500
#: Largest instance drawn with ``positions`` (no layout to compute): past a few thousand nodes the
#: edges of a picture a screen wide are shorter than a pixel, and nothing can be read.
RENDER_MAX_PLACED_NODES = 5000
#: Above this many nodes a picture drops node ids and edge-cost labels and thins its lines.
LABELLED_MAX_NODES = 60

#: Most agents whose plans are drawn as arrows with a legend; more are thin lines.
ARROW_MAX_AGENTS = 8


class RenderSizeError(ValueError):
    """The instance is too big to draw (see :data:`RENDER_MAX_NODES` and :data:`RENDER_MAX_PLACED_NODES`)."""


def check_drawable(inst: Instance) -> None:
    """Raise :class:`RenderSizeError` if no readable picture of ``inst`` can be drawn."""
    if inst.positions is not None and inst.num_nodes > RENDER_MAX_PLACED_NODES:
        raise RenderSizeError(f"cannot draw {inst.num_nodes:,} nodes: rendering is limited to "
                              f"{RENDER_MAX_PLACED_NODES:,} with positions (docs/sizes.md)")
    if inst.positions is None and inst.num_nodes > RENDER_MAX_NODES:
        raise RenderSizeError(f"cannot draw {inst.num_nodes:,} nodes: rendering is limited to {RENDER_MAX_NODES} "
                              "for an instance without positions (the layout is O(n^2) in memory and time; "
                              "docs/sizes.md)")


def layout(inst: Instance) -> np.ndarray:
    """2-D node positions: the instance's own ``positions``, else a deterministic Kamada-Kawai layout
    on hop distances."""
    check_drawable(inst)
    if inst.positions is not None:
        return np.asarray(inst.positions, dtype=np.float64)
    # imported on use: networkx loads only where a graph algorithm needs it
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(range(inst.num_nodes))
    g.add_edges_from((u, v) for u, v, _ in inst.edges)
    pos = nx.kamada_kawai_layout(g)
    return np.array([pos[i] for i in range(inst.num_nodes)])


def agent_colors(num_agents: int) -> list[str]:
    """A colour per agent, never the red, green or orange that mark risky-edge states: matplotlib's tab10
    without those for up to 8 agents, evenly spaced hues outside their bands beyond."""
    # imported on use: matplotlib loads only for figures
    from matplotlib.colors import hsv_to_rgb, to_hex

    if num_agents <= len(_DISTINCT):
        return list(_DISTINCT[:num_agents])
    # hues in [0.11, 0.18] (yellows) and [0.45, 0.93] (cyans, blues, purples, pinks): 0.55 of the circle
    x = np.arange(num_agents) / num_agents * 0.55
    hue = np.where(x < 0.07, 0.11 + x, 0.45 + (x - 0.07))
    value = np.where(np.arange(num_agents) % 2 == 0, 0.95, 0.7)  # alternate brightness: neighbours in hue differ
    return [to_hex(hsv_to_rgb((h, 0.85, v))) for h, v in zip(hue, value)]


_DISTINCT = ("#1f77b4", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#393b79", "#7f7f7f")


def agent_offsets(num_agents: int, spacing: float) -> np.ndarray:
    """``(N, 2)`` fixed per-agent offsets on a golden-angle spiral (within a third of ``spacing``), so
    agents sharing a node stay visible and each moves exactly parallel to its edges."""
    k = np.arange(num_agents)
    radius = 0.3 * spacing * np.sqrt((k + 0.5) / num_agents) if num_agents > 1 else np.zeros(1)
    angle = k * np.pi * (3 - np.sqrt(5))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def edge_spacing(inst: Instance, xy: np.ndarray) -> float:
    """The median drawn edge length: the unit for markers and offsets, whatever the coordinates' scale."""
    lengths = np.linalg.norm(xy[inst.edge_u] - xy[inst.edge_v], axis=1)
    positive = lengths[lengths > 0]
    return float(np.median(positive)) if len(positive) else 1.0


def draw(ax, inst: Instance, plan=None, *, xy: np.ndarray | None = None, title: str | None = None) -> None:
    """Draw ``inst`` (and the paths of ``plan``) on a matplotlib axis."""
    xy = layout(inst) if xy is None else xy
    if inst.num_nodes > LABELLED_MAX_NODES:
        _draw_large(ax, inst, xy)
    else:
        _draw_labelled(ax, inst, xy)

    if plan is not None and len(plan):
        traj = replay(inst, plan).positions
        n, N = inst.num_nodes, inst.num_agents
        colors = agent_colors(N)
        arrows = inst.num_nodes <= LABELLED_MAX_NODES and N <= ARROW_MAX_AGENTS
        offsets = (np.arange(N) - (N - 1) / 2) * 0.08 * edge_spacing(inst, xy) if arrows else \
            agent_offsets(N, edge_spacing(inst, xy))
        supports = np.asarray(plan, dtype=np.int64).reshape(-1, N) == n
        for k in range(N):
            path = xy[traj[:, k]] + offsets[k]
            if arrows:
                for t in range(len(plan)):
                    if traj[t, k] != traj[t + 1, k]:
                        ax.annotate("", xy=path[t + 1], xytext=path[t], zorder=5,
                                    arrowprops=dict(arrowstyle="->", color=colors[k], lw=1.6))
                ax.plot([], [], color=colors[k], label=f"agent {k}")
            else:  # many agents: each path one thin line, ending in a dot on the goal
                ax.plot(*path.T, color=colors[k], lw=0.9, alpha=0.85, zorder=5)
                ax.scatter(*path[-1], s=10, color=colors[k], zorder=6)
            ax.scatter(*path[:-1][supports[:, k]].T, marker="P", s=70 if arrows else 14, color=colors[k], zorder=6)
        if arrows:
            ax.legend(loc="best", fontsize=7, frameon=False)
    ax.set_title(title or inst.name or "instance", fontsize=9)
    ax.set_aspect("equal")
    ax.axis("off")


def _draw_labelled(ax, inst: Instance, xy: np.ndarray) -> None:
    """A small instance in full: node ids, edge costs, every support node linked to its edge."""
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


def _draw_large(ax, inst: Instance, xy: np.ndarray) -> None:
    """A large instance thinly: plain edges hairlines, risky edges emphasised, no labels."""
    # imported on use: matplotlib loads only for figures
    from matplotlib.collections import LineCollection

    segments = np.stack([xy[inst.edge_u], xy[inst.edge_v]], axis=1)
    risky = inst.edge_risky
    ax.add_collection(LineCollection(segments[~risky], colors="#bbbbbb", linewidths=0.5, zorder=1))
    ax.add_collection(LineCollection(segments[risky], colors="#e6550d", linewidths=1.3, linestyles="--", zorder=1))
    ax.scatter(*xy.T, s=2, c="#888888", linewidths=0, zorder=2)
    starts, goals = sorted(set(inst.starts)), sorted(set(inst.goals))
    ax.scatter(*xy[starts].T, s=18, marker="s", facecolors="none", edgecolors="green", lw=0.8, zorder=3)
    ax.scatter(*xy[goals].T, s=40, marker="*", facecolors="none", edgecolors="black", lw=0.6, zorder=3)
    ax.autoscale_view()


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
    colors = agent_colors(len(positions))
    spacing = edge_spacing(inst, xy)
    for k, v in enumerate(np.asarray(positions)):
        ax.scatter(*(xy[v] + (k - (len(positions) - 1) / 2) * 0.08 * spacing), s=60,
                   color=colors[k], zorder=7)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
