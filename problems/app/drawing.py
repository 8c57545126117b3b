"""Drawing primitives in the paper's visual language (Ko & Zuazua, Figures 1-19), shared by the figures
(:mod:`problems.app.plots`) and the animations (:mod:`problems.app.animate`).

Drivers are blue and green, evaders red and orange (the Okabe-Ito colours, told apart by
readers with a colour-vision deficiency), the evaders' barycenter black.  A path starts
at a square and ends at a circle; smaller circles mark the positions at the
integer times (Figures 6, 7).  Controls are drawn as steps against physical
time, since row ``k`` of a trajectory's controls acts on ``[t_k, t_{k+1})``.

Every function draws into a given matplotlib Axes (no pyplot state) or, :func:`save_figure`, writes a
Figure.  Markers carry a ``gid`` so that tests and scripts can find them:
``"path:driver:j"``, ``"start:driver:j"``, ``"end:driver:j"``,
``"marks:driver:j"`` (and the same for ``evader`` and ``barycenter``),
``"target"``, ``"closest"`` and ``"waypoints"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D

from models.simulation import SimulationError
from models.trajectory import Trajectory, hermite

__all__ = [
    "DPI", "DRIVER_COLORS", "DRIVER_DASHES", "EVADER_COLORS", "BARYCENTER_COLOR", "Look", "VARIANT_LOOKS", "variant_look", "FEW_EVADERS", "LAYER",
    "driver_color", "evader_color", "mark_times", "hermite_states", "dense_trajectory", "rows_at", "agents_to_draw", "agent_label",
    "draw_target", "draw_agents", "marks_label", "plane_legend", "draw_controls", "draw_closest_approach", "draw_world", "save_figure",
]

DPI = 120
# Okabe-Ito colours (colour-blind safe): the cool ones for drivers, the warm ones for evaders
# (a herd's evaders all share the first).  Drivers also differ in dash pattern and width in a run's
# control strips, where equal controls would otherwise hide one another (in width alone where the dash
# pattern says something else: a comparison's variant, herd.png's kappa_c and kappa_p).
DRIVER_COLORS = ("#0072B2", "#56B4E9", "#009E73", "#CC79A7", "#000000", "#999999")
DRIVER_DASHES = ("-", (0, (5, 2)), (0, (1.5, 1.5)), (0, (6, 2, 1.5, 2)))
EVADER_COLORS = ("#D55E00", "#E69F00", "#8B0000", "#F0E442")
BARYCENTER_COLOR = "black"


@dataclass(frozen=True)
class Look:
    """How one variant of a comparison draws its lines, in the agents' own colours: a line style, and optionally a
    width and an opacity of its own (``under``: drawn beneath the other variants' lines)."""

    linestyle: object = "-"
    linewidth: float | None = None
    alpha: float = 1.0
    under: bool = False


# The variants of a comparison, in order: the first in plain lines; the second as a wide translucent band beneath
# them (so that two runs that coincide for a while, as an open-loop plan and its closed loop do, show as a line inside
# a band, and where they part as two); further ones dotted and dash-dotted.  Every driver of a variant draws its
# controls in the variant's look (drivers told apart by colour), so a key of looks holds in every panel.
VARIANT_LOOKS = (Look("-"), Look("-", linewidth=5.0, alpha=0.35, under=True), Look(":"), Look("-."))
# Paths of herds (more evaders than this) are drawn thin, in one colour, without time marks.
FEW_EVADERS = 4
# Denser grid than this is not needed for a smooth curve.
_SMOOTH_SAMPLES = 600
# Drawing order within each kind of artist (paths, time marks, start/end markers).
LAYER = {"evader": 0.0, "barycenter": 0.3, "driver": 0.6}


def _cycled(palette, k):
    return palette[k % len(palette)]


def driver_color(j):
    return _cycled(DRIVER_COLORS, j)


def evader_color(i, n_evaders):
    return EVADER_COLORS[0] if n_evaders > FEW_EVADERS else _cycled(EVADER_COLORS, i)


def variant_look(k: int) -> Look:
    """The look of the ``k``-th variant of a comparison (:data:`VARIANT_LOOKS`, cycled)."""
    return _cycled(VARIANT_LOOKS, k)


def mark_times(traj, integer_marks=True) -> np.ndarray:
    """Times of the circle marks: integer times and the final time.

    ``integer_marks`` is True (every integer time, or every 2, 5, 10, ... over
    long horizons so that at most 20 marks remain), a number (the spacing), a
    sequence of times (those, e.g. the switching times of Figure 3), or False
    (none).
    """
    if np.ndim(integer_marks) == 1:
        return np.asarray(integer_marks, dtype=float)
    if not integer_marks:
        return np.empty(0)
    t0, tf = float(traj.times[0]), float(traj.final_time)
    if integer_marks is True:
        step = next((s for s in (1, 2, 5, 10, 20, 50) if (tf - t0) / s <= 20), 100)
    else:
        step = float(integer_marks)
    marks = np.arange(math.ceil(t0 / step) * step, tf, step)
    return np.append(marks, tf)


def hermite_states(traj, times):
    """States at ``times``: positions by cubic Hermite interpolation with their velocities, velocities linear."""
    t = traj.times
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None, None]
    h = np.where(h > 0, h, 1.0)
    s = np.clip((times - t[k])[:, None, None], 0.0, h)
    agents = traj.states.reshape(len(t), -1, 4)
    (p0, v0), (p1, v1) = ((agents[r, :, :2], agents[r, :, 2:]) for r in (k, k + 1))
    pos = hermite(p0, p1, v0, v1, h, s)
    vel = v0 + s / h * (v1 - v0)
    return np.concatenate([pos, vel], axis=-1).reshape(len(times), -1)


def dense_trajectory(traj, extra_times=()):
    """The trajectory on a grid fine enough for smooth curves that holds ``extra_times``.

    A coarse trajectory (an optimal control's nodes) that can re-simulate is
    sampled anew on a fine grid (``traj.sample``).  Otherwise the missing times
    are filled in by cubic Hermite interpolation of the positions with the
    velocities in the state, accurate to O(h^4) between samples (also the
    fallback when a re-simulation fails).  Returns
    ``traj`` itself when nothing is missing.
    """
    t0, tf = float(traj.times[0]), float(traj.final_time)
    coarse = len(traj.times) < _SMOOTH_SAMPLES
    extra = [t for t in extra_times if t0 <= t <= tf]
    grid = np.union1d(traj.times, np.concatenate([extra, np.linspace(t0, tf, _SMOOTH_SAMPLES) if coarse else []]))
    if coarse and traj.resample_fn is not None:
        try:
            return traj.sample(grid)
        except SimulationError:  # the re-simulation broke down: draw what the trajectory holds
            pass
    if grid.size == traj.times.size:
        return traj
    rows = np.clip(np.searchsorted(traj.times, grid, side="right") - 1, 0, len(traj.times) - 1)
    return Trajectory(grid, hermite_states(traj, grid), traj.kappa_p[rows], traj.kappa_c[rows], traj.model)


def rows_at(times, wanted):
    """Indices of the rows of ``times`` closest to each time in ``wanted``."""
    wanted = np.atleast_1d(np.asarray(wanted, dtype=float))
    return np.abs(times[None, :] - wanted[:, None]).argmin(axis=1)


def agents_to_draw(traj, barycenter):
    """(role, index, color, (n, 2) positions) for every agent to draw."""
    M, N = traj.model.n_drivers, traj.model.n_evaders
    d, e = traj.driver_positions(), traj.evader_positions()
    out = [("driver", j, driver_color(j), d[:, j]) for j in range(M)]
    out += [("evader", i, evader_color(i, N), e[:, i]) for i in range(N)]
    if barycenter:
        out.append(("barycenter", 0, BARYCENTER_COLOR, traj.barycenter()))
    return out


def agent_label(role, index, count):
    if role == "barycenter":
        return "barycenter"
    if count == 1:
        return role
    if role == "evader" and count > FEW_EVADERS:
        return "evaders" if index == 0 else None
    return f"{role} {index + 1}"


def draw_target(ax, target, label="target"):
    """The target ``u_f`` as a gold star edged in black."""
    if target is None:
        return
    x, y = np.asarray(target, dtype=float).ravel()[:2]
    ax.plot([x], [y], marker="*", markersize=15, color="gold", markeredgecolor="black", linestyle="none",
            label=label, gid="target", zorder=20)  # above every path and end marker


def draw_agents(ax, dense, *, window=None, marks=(), target=None, linestyle="-", driver_linestyle=None,
                barycenter=None, labels=True, gid_suffix="", look=None):
    """Draw every agent's path in the plane ``ax``: square at the start, circle at the end.

    Parameters
    ----------
    ax : matplotlib Axes
    dense : Trajectory
        Already on the grid to draw (see :func:`dense_trajectory`): window edges and
        ``marks`` should be among its times.
    window : (a, b), optional
        Draw only ``a <= t <= b``; the square is then the position at ``a`` and
        the circle the position at ``b``.
    marks : times of small circles along the paths (none for a herd's evaders)
    target : (x, y), optional
    linestyle : path style of every agent; ``driver_linestyle`` overrides it for drivers
    barycenter : bool, default: when there are more than two evaders
    labels : put the agents in the legend
    gid_suffix : appended to every gid (to tell overlaid variants apart)
    look : :class:`Look`, optional: a comparison's variant (:func:`variant_look`), which overrides ``linestyle``
    """
    t = dense.times
    a, b = (float(t[0]), float(t[-1])) if window is None else (max(window[0], t[0]), min(window[1], t[-1]))
    i0, i1 = rows_at(t, [a, b])
    inside = slice(i0, i1 + 1)
    M, N = dense.model.n_drivers, dense.model.n_evaders
    if barycenter is None:
        barycenter = N > 2
    mark_rows = rows_at(t, [m for m in marks if a <= m <= b]) if len(marks) else np.empty(0, int)
    for role, k, color, p in agents_to_draw(dense, barycenter):
        count = {"driver": M, "evader": N, "barycenter": 1}[role]
        herd = role == "evader" and N > FEW_EVADERS
        style = driver_linestyle if (role == "driver" and driver_linestyle) else linestyle
        width = 0.8 if herd else (2.0 if role == "barycenter" else 1.6)
        alpha = 1.0
        if look is not None:
            style, width, alpha = look.linestyle, look.linewidth or width, look.alpha
        tag = f"{role}:{k}{gid_suffix}"
        # Drivers over the barycenter over the evaders: a driver trailing its herd stays visible.
        layer = LAYER[role] - (1.0 if look is not None and look.under else 0.0)
        ax.plot(p[inside, 0], p[inside, 1], linestyle=style, color=color, linewidth=width, alpha=alpha * (0.6 if herd else 1.0),
                label=agent_label(role, k, count) if labels else None, gid=f"path:{tag}", zorder=2 + layer)
        size = 4 if herd else 7
        for end, marker in ((i0, "s"), (i1, "o")):
            ax.plot([p[end, 0]], [p[end, 1]], marker=marker, markersize=size, color=color, markeredgecolor="black",
                    markeredgewidth=0.6, linestyle="none", alpha=alpha, gid=f"{'start' if end == i0 else 'end'}:{tag}",
                    zorder=6 + layer)
        if mark_rows.size and not herd:
            ax.plot(p[mark_rows, 0], p[mark_rows, 1], marker="o", markersize=3.5, color=color, markerfacecolor="white",
                    markeredgewidth=1.0, linestyle="none", alpha=alpha, gid=f"marks:{tag}", zorder=4 + layer)
    draw_target(ax, target)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    ax.margins(0.08)
    return a, b


def marks_label(marks):
    """Legend text of the small circles at ``marks`` (from :func:`mark_times`)."""
    if len(marks) < 2:
        return None
    head = np.asarray(marks[:-1], dtype=float)
    step = float(head[1] - head[0]) if head.size > 1 else 1.0
    regular = np.allclose(np.diff(head), step) and np.allclose(head / step, np.round(head / step))
    if not regular:
        return "marked times"
    return "integer times" if step == 1 else f"t = {step:g}, {2 * step:g}, ..."


def plane_legend(ax, marks_label=None, extra=()):
    """The plane's legend, under the plane: ``extra`` (e.g. the variants), the labelled lines, the markers."""
    handles, _ = ax.get_legend_handles_labels()
    proxies = [Line2D([], [], marker="s", color="gray", markeredgecolor="black", linestyle="none", label="start"),
               Line2D([], [], marker="o", color="gray", markeredgecolor="black", linestyle="none", label="end")]
    if marks_label:
        proxies.append(Line2D([], [], marker="o", markersize=3.5, color="gray", markerfacecolor="white",
                              linestyle="none", label=marks_label))
    handles = list(extra) + handles + proxies
    ax.legend(handles=handles, labels=[h.get_label() for h in handles], loc="upper center",
              bbox_to_anchor=(0.5, -0.12), ncol=min(4, len(handles)), fontsize=8, frameon=False)


def draw_controls(ax, traj, which, *, linestyle=None, look=None, suffix="", labels=True, legend=True):
    """``traj.kappa_p`` or ``traj.kappa_c`` (``which``) per driver as steps against time.

    Drivers differ in colour and width and, unless ``linestyle`` (for every driver) or a comparison's ``look``
    (:class:`Look`) is given, in dash pattern, so that equal controls all show; ``legend`` puts the labelled lines
    in a legend inside the panel."""
    values = getattr(traj, which)
    M = traj.model.n_drivers
    for j in range(M):
        name = "" if M == 1 else f"driver {j + 1}"
        label = (f"{name} {suffix}".strip() or None) if labels else None
        style = DRIVER_DASHES[j % len(DRIVER_DASHES)] if linestyle is None else linestyle
        width, alpha, z = max(2.6 - 0.5 * j, 1.0), 1.0, 3 - 0.1 * j
        if look is not None:
            style, width, alpha, z = look.linestyle, look.linewidth or width, look.alpha, z - (1.0 if look.under else 0.0)
        ax.plot(traj.times, values[:, j], drawstyle="steps-post", linestyle=style, color=driver_color(j),
                linewidth=width, alpha=alpha, label=label, gid=f"{which}:{j}{suffix}", zorder=z)
    symbol = {"kappa_p": r"$\kappa^p$", "kappa_c": r"$\kappa^c$"}[which]
    ax.set_ylabel(symbol)
    ax.set_xlabel("t")
    ax.grid(True, alpha=0.3)
    ax.set_xlim(float(traj.times[0]), float(traj.final_time))
    if which == "kappa_p":
        ax.set_ylim(-0.08, 1.08)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")


def draw_closest_approach(ax, traj, target, tolerance, window=None):
    """Mark where the evaders' barycenter comes closest to ``target`` (:meth:`Trajectory.closest_approach`), if inside ``window``."""
    approach = traj.closest_approach(target, tolerance)
    t = approach["time"]
    if window is not None and not window[0] <= t <= window[1]:
        return None
    point = hermite_states(traj, np.array([t])).reshape(-1, 4)[traj.model.n_drivers:, :2].mean(axis=0)
    what = "first pass" if approach["first_pass"] else "closest approach"
    ax.plot([point[0]], [point[1]], marker="X", markersize=10, color="black", markeredgecolor="white", linestyle="none",
            label=f"{what}: t = {t:.4g}, {approach['distance']:.3g} away", gid="closest", zorder=19)
    return approach


WORLD_COLOR, PEN_COLOR = "#7f7f7f", "#2ca02c"


def draw_world(ax, world: dict | None) -> None:
    """The world of a run (summary.json's ``world``, :meth:`ocp.world.World.describe`): obstacles filled grey, fences as
    grey bars of their thickness, the pen outlined in green; behind the paths, and in the legend once each."""
    if not world:
        return
    from matplotlib.patches import Circle, Polygon

    labels = {"obstacle": "obstacle", "fence": "fence", "pen": "pen"}

    def label(kind):
        return labels.pop(kind, None)

    for o in world.get("obstacles", []):
        if o.get("shape") == "circle":
            patch = Circle(o["center"], o["radius"], facecolor=WORLD_COLOR, edgecolor="none", alpha=0.45, zorder=-2, label=label("obstacle"))
        else:
            patch = Polygon(o["vertices"], closed=True, facecolor=WORLD_COLOR, edgecolor="none", alpha=0.45, zorder=-2, label=label("obstacle"))
        patch.set_gid("obstacle")
        ax.add_patch(patch)
    for f in world.get("fences", []):
        (x0, y0), (x1, y1) = f["start"], f["end"]
        dx, dy = x1 - x0, y1 - y0
        n = np.hypot(dx, dy)
        w = f["thickness"] / 2 * np.array([-dy, dx]) / n
        bar = Polygon([[x0 + w[0], y0 + w[1]], [x1 + w[0], y1 + w[1]], [x1 - w[0], y1 - w[1]], [x0 - w[0], y0 - w[1]]], closed=True,
                      facecolor=WORLD_COLOR, edgecolor=WORLD_COLOR, linewidth=0.8, zorder=-1, label=label("fence"))
        bar.set_gid("fence")
        ax.add_patch(bar)
    pen = world.get("pen")
    if pen:
        outline = Polygon(pen["vertices"], closed=True, fill=False, edgecolor=PEN_COLOR, linestyle="--", linewidth=1.2, zorder=-1, label=label("pen"))
        outline.set_gid("pen")
        ax.add_patch(outline)


def save_figure(fig, path):
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
    return fig
