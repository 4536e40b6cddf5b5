"""Animated plans: a plan's replay drawn step by step, as GIF / MP4 frames or one self-contained SVG / HTML.

Frame ``t`` shows the team after step ``t`` (frame 0: the starts), so a plan of ``T`` steps makes
``T + 1`` frames; side by side, the shorter plans hold their last frame. Everything drawn comes from
the replay (:func:`gnncoord.dynamics.replay` and :func:`gnncoord.dynamics.joint_step`): positions, the
running team cost, and which risky crossing was supported by whom.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .dynamics import joint_step, replay
from .files import atomic_path, atomic_write_text
from .instance import Instance
from .render import LABELLED_MAX_NODES, agent_colors, agent_offsets, check_drawable, edge_spacing, layout

#: Output formats, chosen by the output file's extension.
ANIMATION_FORMATS = ("gif", "mp4", "svg", "html")
#: Most agents animated: past this the markers cover the map and no colour tells two agents apart.
MAX_ANIMATION_AGENTS = 256
#: Most plan steps animated (frames = steps + 1): a longer plan is a wandering rollout nobody watches,
#: and a GIF holds every frame in memory until it is written (about 0.45 MB a frame per panel).
MAX_ANIMATION_STEPS = 2000
#: Most plans side by side.
MAX_PANELS = 4

#: States of a risky edge in a frame: the state of its latest crossing so far.
NOT_CROSSED, SUPPORTED, UNSUPPORTED = 0, 1, 2
STATE_COLORS = {NOT_CROSSED: "#fd8d3c", SUPPORTED: "#238b45", UNSUPPORTED: "#cb181d"}
LINK_COLOR = "#238b45"
LEGEND = ("risky edges: dashed orange = not crossed yet, green = last crossed supported, red = last crossed unsupported\n"
          "dotted green: a supporter and the edge it supports;  star: an agent's goal;  line: the step's move")


class AnimationError(ValueError):
    """An animation that cannot be made: an unknown format, too many agents, steps or panels, no writer."""


@dataclass(frozen=True)
class Timeline:
    """One plan step by step, from its replay: where everyone is, the cost so far, who crossed and who supported."""

    plan: np.ndarray  #: ``(T, N)`` joint actions
    positions: np.ndarray  #: ``(T + 1, N)`` nodes, the starts first
    cost: np.ndarray  #: ``(T + 1,)`` team cost after each step (0 at the start)
    risky_state: np.ndarray  #: ``(T + 1, R)`` state of each risky edge (``risky_ids`` order)
    risky_ids: np.ndarray  #: ``(R,)`` edge ids of the risky edges
    crossings: tuple  #: per step, ``(C, 3)`` rows ``(agent, edge id, supported)`` of risky crossings
    links: tuple  #: per step, ``(L, 2)`` rows ``(supporting agent, edge id it supports)``
    reached: bool  #: every agent on its goal after the last step

    @property
    def steps(self) -> int:
        return len(self.plan)

    def at(self, frame: int) -> int:
        """The step shown at ``frame`` (a shorter plan holds its last one)."""
        return min(frame, self.steps)


def timeline(inst: Instance, plan) -> Timeline:
    """Replay ``plan`` on ``inst`` (raising :class:`gnncoord.dynamics.InvalidActionError` at the first
    action that is not allowed) and record what each step did."""
    rep = replay(inst, plan)
    n, num_agents = inst.num_nodes, inst.num_agents
    actions = np.asarray(plan, dtype=np.int64).reshape(-1, num_agents)
    before, after = rep.positions[:-1], rep.positions[1:]
    steps = len(actions)
    step = joint_step(inst, before, actions)  # the dynamics' own costs and supported crossings
    cost = np.concatenate([[0.0], np.cumsum(step.team_cost)])

    risky_ids = np.flatnonzero(inst.edge_risky)
    slot = np.full(inst.num_edges, -1, dtype=np.int64)
    slot[risky_ids] = np.arange(len(risky_ids))
    e, z = inst.support_index
    support_keys = np.sort(e * n + z)
    state = np.zeros((steps + 1, len(risky_ids)), dtype=np.int8)
    crossings, links = [], []
    for t in range(steps):
        state[t + 1] = state[t]
        movers = np.flatnonzero(before[t] != after[t])
        edges = inst.edge_between(before[t, movers], after[t, movers])
        risky = inst.edge_risky[edges]
        crossers, crossed = movers[risky], edges[risky]
        supported = step.supported[t, crossers]
        # the links: which supporter stands on a node of Z_e of which crossed edge e (SPEC section 1)
        helpers = np.flatnonzero(actions[t] == n)
        keys = crossed[None, :] * n + before[t, helpers][:, None]
        at = np.clip(np.searchsorted(support_keys, keys), 0, max(len(support_keys) - 1, 0))
        covers = (support_keys[at] == keys) if len(support_keys) else np.zeros(keys.shape, dtype=bool)
        state[t + 1, slot[crossed]] = np.where(supported, SUPPORTED, UNSUPPORTED)
        crossings.append(np.stack([crossers, crossed, supported.astype(np.int64)], axis=1))
        h, c = np.nonzero(covers)
        links.append(np.unique(np.stack([helpers[h], crossed[c]], axis=1), axis=0))
    return Timeline(actions, rep.positions, cost, state, risky_ids, tuple(crossings), tuple(links), rep.reached)


@dataclass(frozen=True)
class Panel:
    """One plan to animate, with the label its panel shows."""

    label: str
    timeline: Timeline


def animation_format(path: str | os.PathLike) -> str:
    """The format named by ``path``'s extension, one of :data:`ANIMATION_FORMATS`."""
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in ANIMATION_FORMATS:
        shown = f"'.{ext}'" if ext else "no extension"
        raise AnimationError(f"{path}: unknown animation format ({shown}); use one of "
                             f"{', '.join('.' + f for f in ANIMATION_FORMATS)}")
    if ext == "mp4":
        try:
            # imported on use: only MP4 needs imageio and its ffmpeg plugin (an optional extra)
            import imageio  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise AnimationError(f"{path}: MP4 needs imageio-ffmpeg (pip install 'gnncoord[video]'); "
                                 ".gif, .svg and .html need nothing more") from None
    return ext


def check_animation_size(inst: Instance, num_panels: int) -> None:
    """Raise :class:`gnncoord.render.RenderSizeError` or :class:`AnimationError` where ``num_panels``
    plans of ``inst`` cannot be animated readably, whatever the plans (so before any is solved)."""
    check_drawable(inst)
    if num_panels > MAX_PANELS:
        raise AnimationError(f"{num_panels} plans side by side: at most {MAX_PANELS} fit")
    if inst.num_agents > MAX_ANIMATION_AGENTS:
        raise AnimationError(f"cannot animate {inst.num_agents} agents: at most {MAX_ANIMATION_AGENTS} can be told "
                             "apart")


def check_animatable(inst: Instance, panels: list[Panel]) -> None:
    """Raise :class:`gnncoord.render.RenderSizeError` or :class:`AnimationError` where no readable
    animation of ``panels`` can be made."""
    if not panels:
        check_drawable(inst)
        raise AnimationError("nothing to animate: give at least one plan")
    check_animation_size(inst, len(panels))
    for panel in panels:
        if panel.timeline.steps > MAX_ANIMATION_STEPS:
            raise AnimationError(f"{panel.label}: {panel.timeline.steps:,} steps, above the {MAX_ANIMATION_STEPS:,} "
                                 "an animation shows")


def animate(inst: Instance, panels: list[Panel], out_path: str | os.PathLike, *, fps: float = 2.0,
            title: str | None = None, size: int = 640) -> int:
    """Write the animation of ``panels`` (side by side) to ``out_path``, its format from the extension;
    returns the number of frames (the longest plan's steps + 1). The file appears whole or not at all."""
    fmt = animation_format(out_path)
    check_animatable(inst, panels)
    if not (np.isfinite(fps) and 0.1 <= fps <= 60):
        raise AnimationError(f"fps must be in [0.1, 60], got {fps!r}")
    xy = layout(inst)
    frames = max(p.timeline.steps for p in panels) + 1
    title = title or inst.name or "instance"
    if fmt in ("svg", "html"):
        svg = svg_animation(inst, panels, xy, title=title, step_seconds=1.0 / fps, size=size)
        atomic_write_text(out_path, svg if fmt == "svg" else _html_page(svg, title))
        return frames
    scene = RasterScene(inst, panels, xy, title=title, size=size)
    try:
        with atomic_path(out_path) as tmp:
            if fmt == "gif":
                _write_gif(tmp, (scene.frame(f) for f in range(frames)), scene.key_colors, fps)
            else:
                _write_mp4(tmp, (scene.frame(f) for f in range(frames)), fps)
    finally:
        scene.close()
    return frames


def _write_gif(path: str, frames, key_colors: list[str], fps: float) -> None:
    """An endlessly looping GIF through Pillow, every frame mapped to one palette without dithering.

    The palette comes from the first frame plus a swatch of the colours that matter (agents, edge
    states): one palette instead of one per frame is about 40x faster than an adaptive quantiser per frame
    (measured at 500 nodes), and colours stay the same from frame to frame.
    """
    # imported on use: Pillow (matplotlib's own image library) loads only for GIFs
    from matplotlib.colors import to_rgb
    from PIL import Image

    frames = iter(frames)
    first = next(frames)
    # a band of 16 x 16 blocks of the key colours under the first frame, so the palette keeps them all
    width = first.shape[1]
    pixels = np.repeat(np.array([to_rgb(c) for c in key_colors]) * 255, 16, axis=0).astype(np.uint8)
    pixels = np.concatenate([pixels, np.full((-len(pixels) % width, 3), 255, dtype=np.uint8)])
    swatch = np.repeat(pixels.reshape(-1, width, 3), 16, axis=0)
    palette = Image.fromarray(np.concatenate([first, swatch], axis=0)).quantize(
        colors=256, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in (first, *frames)]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def _write_mp4(path: str, frames, fps: float) -> None:
    """An H.264 MP4 through imageio's ffmpeg plugin (the optional ``video`` extra)."""
    # imported on use: only MP4 needs imageio and its ffmpeg plugin
    import imageio

    # veryfast: half the encoding time of the default preset, and a smaller file for these flat pictures
    writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, macro_block_size=16,
                                ffmpeg_log_level="error", output_params=["-preset", "veryfast"])
    try:
        for frame in frames:
            writer.append_data(frame)
    finally:
        writer.close()


# ---------------------------------------------------------------------- shared geometry
def _status(panel: Panel, frame: int) -> str:
    tl = panel.timeline
    t = tl.at(frame)
    done = "  - arrived" if t == tl.steps and tl.reached else ("  - not arrived" if t == tl.steps else "")
    return f"step {t}/{tl.steps}   cost {tl.cost[t]:.2f}{done}"


# ---------------------------------------------------------------------- raster frames (GIF, MP4)
class RasterScene:
    """A matplotlib figure of the panels whose moving parts are updated per frame (the map is drawn once)."""

    def __init__(self, inst: Instance, panels: list[Panel], xy: np.ndarray, *, title: str, size: int = 640):
        # imported on use: matplotlib loads only for figures
        from matplotlib.collections import LineCollection

        from .plots import pyplot

        self.inst, self.panels, self.xy = inst, panels, xy
        plt = self.plt = pyplot()
        dpi = 100
        # sizes in whole multiples of 16 pixels: video encoders work in 16 x 16 blocks
        width, height = 16 * round(size * len(panels) / 16), 16 * round((size + 96) / 16)
        self.fig, axes = plt.subplots(1, len(panels), figsize=(width / dpi, height / dpi), dpi=dpi, squeeze=False)
        self.fig.subplots_adjust(left=0.01, right=0.99, top=1 - 64 / height, bottom=30 / height, wspace=0.02)
        self.fig.suptitle(title, fontsize=10, y=1 - 6 / height, va="top")
        self.fig.text(0.5, 0.008, LEGEND, ha="center", fontsize=7, color="#444")
        spacing = edge_spacing(inst, xy)
        span = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1]), spacing))
        spacing_px = spacing / span * size * 0.9
        diameter_pt = float(np.clip(0.45 * spacing_px, 4, 14)) * 72 / dpi
        self.offsets = agent_offsets(inst.num_agents, spacing)
        colors = agent_colors(inst.num_agents)
        small = inst.num_nodes <= LABELLED_MAX_NODES
        segments = np.stack([xy[inst.edge_u], xy[inst.edge_v]], axis=1)
        risky = inst.edge_risky
        self.midpoints = segments.mean(axis=1)
        self.axes, self.agents, self.risky, self.trails, self.links, self.status = [], [], [], [], [], []
        for ax, panel in zip(axes[0], panels):
            ax.add_collection(LineCollection(segments[~risky], colors="#bbbbbb", linewidths=1.0 if small else 0.5,
                                             zorder=1))
            # every risky edge dashed orange on the map; the crossed ones drawn over it solid, per frame
            width = 2.2 if small else 1.2
            ax.add_collection(LineCollection(segments[panel.timeline.risky_ids], colors=STATE_COLORS[NOT_CROSSED],
                                             linewidths=width, linestyles="--", zorder=2))
            lines = LineCollection([], linewidths=width + 0.6, zorder=2)
            ax.add_collection(lines)
            ax.scatter(*xy.T, s=40 if small else 2, c="white" if small else "#999999",
                       edgecolors="#666666" if small else "none", linewidths=0.6, zorder=3)
            if small:
                for i, p in enumerate(xy):
                    ax.text(*p, str(i), fontsize=6, ha="center", va="center", color="#555555", zorder=3)
            goals = xy[list(inst.goals)] + self.offsets
            ax.scatter(*goals.T, s=(1.6 * diameter_pt) ** 2, marker="*", c=colors, edgecolors="black",
                       linewidths=0.4, alpha=0.55, zorder=4)
            trails = LineCollection([], linewidths=1.4, zorder=5)
            ax.add_collection(trails)
            link_lines = LineCollection([], colors=LINK_COLOR, linewidths=1.6, linestyles=":", zorder=5)
            ax.add_collection(link_lines)
            agents = ax.scatter(*(xy[list(inst.starts)] + self.offsets).T, s=diameter_pt ** 2, c=colors,
                                edgecolors="black", linewidths=0.5, zorder=6)
            ax.set_title(panel.label, fontsize=9, pad=14)
            status = ax.text(0.5, 1.005, "", transform=ax.transAxes, ha="center", va="bottom", fontsize=8)
            pad = 0.05 * span
            ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
            ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
            ax.set_aspect("equal", adjustable="box")
            ax.axis("off")
            self.axes.append(ax)
            self.agents.append(agents)
            self.risky.append(lines)
            self.trails.append(trails)
            self.links.append(link_lines)
            self.status.append(status)
        self.colors = np.array(colors)
        self.state_colors = np.array([STATE_COLORS[k] for k in (NOT_CROSSED, SUPPORTED, UNSUPPORTED)])
        self.key_colors = [*colors, *STATE_COLORS.values(), LINK_COLOR]
        # The map, titles and legend are drawn once; each frame restores that picture and draws only the
        # moving parts on it (matplotlib's blitting): a frame then costs what changes, not the whole map.
        self.moving = [*self.risky, *self.trails, *self.links, *self.agents, *self.status]
        for artist in self.moving:
            artist.set_animated(True)
        self.fig.canvas.draw()
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def frame(self, frame: int) -> np.ndarray:
        """The ``(H, W, 3)`` uint8 picture of ``frame``."""
        for i, panel in enumerate(self.panels):
            tl = panel.timeline
            t = tl.at(frame)
            pos = tl.positions[t]
            self.agents[i].set_offsets(self.xy[pos] + self.offsets)
            state = tl.risky_state[t]
            crossed = np.flatnonzero(state != NOT_CROSSED)
            ids = tl.risky_ids[crossed]
            self.risky[i].set_segments(np.stack([self.xy[self.inst.edge_u[ids]], self.xy[self.inst.edge_v[ids]]], axis=1))
            self.risky[i].set_colors(self.state_colors[state[crossed]].tolist())
            if 1 <= frame <= tl.steps:  # the moves and supports of the step just taken
                prev = tl.positions[t - 1]
                moved = np.flatnonzero(prev != pos)
                self.trails[i].set_segments(np.stack([self.xy[prev[moved]] + self.offsets[moved],
                                                      self.xy[pos[moved]] + self.offsets[moved]], axis=1))
                self.trails[i].set_colors(self.colors[moved].tolist())
                helper, edge = tl.links[t - 1].T if len(tl.links[t - 1]) else (np.zeros(0, int), np.zeros(0, int))
                self.links[i].set_segments(np.stack([self.xy[pos[helper]], self.midpoints[edge]], axis=1))
            else:
                self.trails[i].set_segments([])
                self.links[i].set_segments([])
            self.status[i].set_text(_status(panel, frame))
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for artist in self.moving:
            artist.axes.draw_artist(artist)
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.plt.close(self.fig)


# ---------------------------------------------------------------------- SVG / HTML
HOLD_STEPS = 2  # the last frame stays this many steps before the animation starts over


def svg_animation(inst: Instance, panels: list[Panel], xy: np.ndarray, *, title: str, step_seconds: float = 0.5,
                  size: int = 640) -> str:
    """A self-contained animated SVG (SMIL: no script, plays in any browser) of ``panels`` side by side;
    agents glide along their edges between frames."""
    frames = max(p.timeline.steps for p in panels) + 1
    total = (frames - 1 + HOLD_STEPS) * step_seconds
    dur = f'dur="{total:.3f}s" repeatCount="indefinite"'

    def key(f: float) -> str:  # the time of frame f as a fraction of the loop
        return f"{f * step_seconds / total:.5f}"

    pad, header, footer = 12.0, 52, 30
    span = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1]), 1e-9))
    scale = (size - 2 * pad) / span
    px = np.stack([pad + (xy[:, 0] - xy[:, 0].min()) * scale, pad + (xy[:, 1].max() - xy[:, 1]) * scale], axis=1)
    spacing = edge_spacing(inst, px)
    offsets = agent_offsets(inst.num_agents, spacing)
    radius = float(np.clip(0.22 * spacing, 2.0, 7.0))
    colors = agent_colors(inst.num_agents)
    small = inst.num_nodes <= LABELLED_MAX_NODES
    height = int(np.ceil(px[:, 1].max() + pad)) + header + footer
    width = size * len(panels)

    def fmt(a) -> str:
        return f"{a:.1f}"

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" data-frames="{frames}" font-family="sans-serif">',
           f"<title>{html.escape(title)}</title>",
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2}" y="16" text-anchor="middle" font-size="13">{html.escape(title)}</text>',
           *(f'<text x="{width / 2}" y="{height - 18 + 11 * j}" text-anchor="middle" font-size="9" fill="#444">'
             f"{html.escape(line)}</text>" for j, line in enumerate(LEGEND.splitlines()))]
    u, v = inst.edge_u, inst.edge_v
    risky = inst.edge_risky
    plain = "".join(f'<line x1="{fmt(px[a, 0])}" y1="{fmt(px[a, 1])}" x2="{fmt(px[b, 0])}" y2="{fmt(px[b, 1])}"/>'
                    for a, b in zip(u[~risky].tolist(), v[~risky].tolist()))
    nodes = "".join(f'<circle cx="{fmt(x)}" cy="{fmt(y)}" r="{3.5 if small else 1.2}"/>' for x, y in px.tolist())
    mid = (px[u] + px[v]) / 2
    for i, panel in enumerate(panels):
        tl = panel.timeline
        out.append(f'<g transform="translate({i * size},{header})">')
        out.append(f'<text x="{size / 2}" y="-22" text-anchor="middle" font-size="12" font-weight="bold">'
                   f"{html.escape(panel.label)}</text>")
        out.append(f'<g stroke="#bbbbbb" stroke-width="{1.0 if small else 0.5}">{plain}</g>')
        out.append(f'<g stroke-width="{2.2 if small else 1.2}">')
        for r, e in enumerate(tl.risky_ids.tolist()):
            states = tl.risky_state[:, r]
            change = np.flatnonzero(np.diff(states)) + 1  # frames where the edge's state changes
            line = (f'<line x1="{fmt(px[u[e], 0])}" y1="{fmt(px[u[e], 1])}" x2="{fmt(px[v[e], 0])}" '
                    f'y2="{fmt(px[v[e], 1])}" stroke="{STATE_COLORS[NOT_CROSSED]}" stroke-dasharray="5 3"')
            if not len(change):
                out.append(line + "/>")
                continue
            times = ";".join(["0", *(key(f) for f in change.tolist())])
            stroke = ";".join([STATE_COLORS[NOT_CROSSED], *(STATE_COLORS[int(states[f])] for f in change.tolist())])
            dash = ";".join(["5 3", *("none" for _ in change.tolist())])
            out.append(f'{line}><animate attributeName="stroke" calcMode="discrete" values="{stroke}" '
                       f'keyTimes="{times}" {dur}/><animate attributeName="stroke-dasharray" calcMode="discrete" '
                       f'values="{dash}" keyTimes="{times}" {dur}/></line>')
        out.append("</g>")
        out.append(f'<g fill="{"white" if small else "#999999"}" stroke="{"#666666" if small else "none"}" '
                   f'stroke-width="0.6">{nodes}</g>')
        if small:
            out.append('<g font-size="7" fill="#555555" text-anchor="middle" dominant-baseline="central">'
                       + "".join(f'<text x="{fmt(x)}" y="{fmt(y)}">{j}</text>' for j, (x, y) in enumerate(px.tolist()))
                       + "</g>")
        goals = px[list(inst.goals)] + offsets
        out.append('<g stroke="black" stroke-width="0.4" opacity="0.6">' + "".join(
            f'<rect x="{fmt(x - radius)}" y="{fmt(y - radius)}" width="{fmt(2 * radius)}" height="{fmt(2 * radius)}" '
            f'fill="{c}" transform="rotate(45 {fmt(x)} {fmt(y)})"/>' for (x, y), c in zip(goals.tolist(), colors)) + "</g>")
        # supporters linked to the edge they support while the crossing happens (between frames t - 1 and t)
        out.append(f'<g stroke="{LINK_COLOR}" stroke-width="1.8" stroke-dasharray="2 2" opacity="0">')
        for t, rows in enumerate(tl.links, start=1):
            for helper, e in rows.tolist():
                z = tl.positions[t, helper]
                window = (f'values="1;0" keyTimes="0;{key(t)}"' if t == 1 else
                          f'values="0;1;0" keyTimes="0;{key(t - 1)};{key(t)}"')
                out.append(f'<line x1="{fmt(px[z, 0])}" y1="{fmt(px[z, 1])}" x2="{fmt(mid[e, 0])}" '
                           f'y2="{fmt(mid[e, 1])}"><animate attributeName="opacity" calcMode="discrete" {window} '
                           f"{dur}/></line>")
        out.append("</g>")
        times = ";".join([*(key(f) for f in range(frames)), "1"])
        for k in range(inst.num_agents):
            path = px[tl.positions[[tl.at(f) for f in range(frames)], k]] + offsets[k]
            x0, y0 = path[0]
            motion = ""
            if np.ptp(path, axis=0).any():
                xs = ";".join(fmt(x) for x in [*path[:, 0], path[-1, 0]])
                ys = ";".join(fmt(y) for y in [*path[:, 1], path[-1, 1]])
                motion = (f'<animate attributeName="cx" values="{xs}" keyTimes="{times}" {dur}/>'
                          f'<animate attributeName="cy" values="{ys}" keyTimes="{times}" {dur}/>')
            out.append(f'<circle cx="{fmt(x0)}" cy="{fmt(y0)}" r="{radius:.1f}" fill="{colors[k]}" stroke="black" '
                       f'stroke-width="0.5"><title>agent {k}</title>{motion}</circle>')
        # one status line per frame, each shown while its frame is
        for f in range(frames):
            if frames == 1:
                window = ""
            elif f == 0:
                window = f'<animate attributeName="opacity" calcMode="discrete" values="1;0" keyTimes="0;{key(1)}" {dur}/>'
            elif f == frames - 1:
                window = (f'<animate attributeName="opacity" calcMode="discrete" values="0;1" keyTimes="0;{key(f)}" '
                          f"{dur}/>")
            else:
                window = (f'<animate attributeName="opacity" calcMode="discrete" values="0;1;0" '
                          f'keyTimes="0;{key(f)};{key(f + 1)}" {dur}/>')
            opacity = "1" if f == 0 else "0"
            out.append(f'<text class="step" x="{size / 2}" y="-6" text-anchor="middle" font-size="11" '
                       f'opacity="{opacity}">{html.escape(_status(panel, f))}{window}</text>')
        out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _html_page(svg: str, title: str) -> str:
    """``svg`` in a self-contained page with pause, play and restart buttons."""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:1em}} button{{margin-right:.5em}}</style></head>
<body>
<div><button onclick="s.pauseAnimations()">pause</button><button onclick="s.unpauseAnimations()">play</button>
<button onclick="s.setCurrentTime(0)">restart</button></div>
{svg}<script>const s = document.querySelector("svg");</script>
</body></html>
"""


__all__ = ["ANIMATION_FORMATS", "MAX_ANIMATION_AGENTS", "MAX_ANIMATION_STEPS", "MAX_PANELS", "AnimationError",
           "Timeline", "timeline", "Panel", "animation_format", "check_animation_size", "check_animatable", "animate",
           "RasterScene", "svg_animation"]
