"""Figures in the paper's visual language (Ko & Zuazua, Figures 1-19).

Drivers are blue and green, evaders red and orange (the Okabe-Ito colours, told apart by
readers with a colour-vision deficiency), the evaders' barycenter black.  A path starts
at a square and ends at a circle; smaller circles mark the positions at the
integer times (Figures 6, 7).  Controls are drawn as steps against physical
time, since row ``k`` of a trajectory's controls acts on ``[t_k, t_{k+1})``.

Every function builds a :class:`matplotlib.figure.Figure` (Agg backend, no
display, no pyplot state), saves it as a PNG when given ``path`` and returns
it.  All planes are drawn by one helper, :func:`draw_agents`, and all control
histories by :func:`draw_controls`.

Markers carry a ``gid`` so that tests and scripts can find them:
``"path:driver:j"``, ``"start:driver:j"``, ``"end:driver:j"``,
``"marks:driver:j"`` (and the same for ``evader`` and ``barycenter``),
``"target"`` and ``"waypoints"``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from models.kernels import KO_ZUAZUA_2020  # noqa: E402
from models.simulation import SimulationError  # noqa: E402
from models.trajectory import Trajectory  # noqa: E402

__all__ = [
    "plot_trajectory", "plot_herd", "plot_kernels", "plot_comparison", "plot_waypoints", "plot_all", "plot_scaling",
    "draw_agents", "draw_controls", "draw_closest_approach", "stabilization_windows", "mark_times", "DPI",
]

DPI = 120
# Okabe-Ito colours (colour-blind safe): the cool ones for drivers, the warm ones for evaders
# (a herd's evaders all share the first).  Drivers also differ in dash pattern and width in the
# control strips, where equal controls would otherwise hide one another.
DRIVER_COLORS = ("#0072B2", "#56B4E9", "#009E73", "#CC79A7", "#000000", "#999999")
DRIVER_DASHES = ("-", (0, (5, 2)), (0, (1.5, 1.5)), (0, (6, 2, 1.5, 2)))
EVADER_COLORS = ("#D55E00", "#E69F00", "#8B0000", "#F0E442")
BARYCENTER_COLOR = "black"
VARIANT_STYLES = ("-", "--", ":", "-.")
# Paths of herds (more evaders than this) are drawn thin, in one colour, without time marks.
_FEW_EVADERS = 4
# Denser grid than this is not needed for a smooth curve.
_SMOOTH_SAMPLES = 600
# Drawing order within each kind of artist (paths, time marks, start/end markers).
_LAYER = {"evader": 0.0, "barycenter": 0.3, "driver": 0.6}


# --------------------------------------------------------------------------- helpers


def _color(palette, k):
    return palette[k % len(palette)]


def _driver_color(j):
    return _color(DRIVER_COLORS, j)


def _evader_color(i, n_evaders):
    return EVADER_COLORS[0] if n_evaders > _FEW_EVADERS else _color(EVADER_COLORS, i)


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


def _hermite(traj, times):
    """States at ``times``: positions by cubic Hermite interpolation with their velocities, velocities linear."""
    t = traj.times
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None, None]
    s = ((times - t[k])[:, None, None] / np.where(h > 0, h, 1.0)).clip(0.0, 1.0)
    agents = traj.states.reshape(len(t), -1, 4)
    (p0, v0), (p1, v1) = ((agents[r, :, :2], agents[r, :, 2:]) for r in (k, k + 1))
    pos = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * h * v0
           + (3 * s**2 - 2 * s**3) * p1 + (s**3 - s**2) * h * v1)
    vel = (1 - s) * v0 + s * v1
    return np.concatenate([pos, vel], axis=-1).reshape(len(times), -1)


def _dense(traj, extra_times=()):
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
    return Trajectory(grid, _hermite(traj, grid), traj.kappa_p[rows], traj.kappa_c[rows], traj.model)


def _rows_at(times, wanted):
    """Indices of the rows of ``times`` closest to each time in ``wanted``."""
    wanted = np.atleast_1d(np.asarray(wanted, dtype=float))
    return np.abs(times[None, :] - wanted[:, None]).argmin(axis=1)


def _agents(traj, barycenter):
    """(role, index, color, (n, 2) positions) for every agent to draw."""
    M, N = traj.model.n_drivers, traj.model.n_evaders
    d, e = traj.driver_positions(), traj.evader_positions()
    out = [("driver", j, _driver_color(j), d[:, j]) for j in range(M)]
    out += [("evader", i, _evader_color(i, N), e[:, i]) for i in range(N)]
    if barycenter:
        out.append(("barycenter", 0, BARYCENTER_COLOR, traj.barycenter()))
    return out


def _label(role, index, count):
    if role == "barycenter":
        return "barycenter"
    if count == 1:
        return role
    if role == "evader" and count > _FEW_EVADERS:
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
                barycenter=None, labels=True, gid_suffix=""):
    """Draw every agent's path in the plane ``ax``: square at the start, circle at the end.

    Parameters
    ----------
    ax : matplotlib Axes
    dense : Trajectory
        Already on the grid to draw (see :func:`_dense`): window edges and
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
    """
    t = dense.times
    a, b = (float(t[0]), float(t[-1])) if window is None else (max(window[0], t[0]), min(window[1], t[-1]))
    i0, i1 = _rows_at(t, [a, b])
    inside = slice(i0, i1 + 1)
    M, N = dense.model.n_drivers, dense.model.n_evaders
    if barycenter is None:
        barycenter = N > 2
    mark_rows = _rows_at(t, [m for m in marks if a <= m <= b]) if len(marks) else np.empty(0, int)
    for role, k, color, p in _agents(dense, barycenter):
        count = {"driver": M, "evader": N, "barycenter": 1}[role]
        herd = role == "evader" and N > _FEW_EVADERS
        style = driver_linestyle if (role == "driver" and driver_linestyle) else linestyle
        width = 0.8 if herd else (2.0 if role == "barycenter" else 1.6)
        tag = f"{role}:{k}{gid_suffix}"
        # Drivers over the barycenter over the evaders: a driver trailing its herd stays visible.
        layer = _LAYER[role]
        ax.plot(p[inside, 0], p[inside, 1], linestyle=style, color=color, linewidth=width, alpha=0.6 if herd else 1.0,
                label=_label(role, k, count) if labels else None, gid=f"path:{tag}", zorder=2 + layer)
        size = 4 if herd else 7
        for end, marker in ((i0, "s"), (i1, "o")):
            ax.plot([p[end, 0]], [p[end, 1]], marker=marker, markersize=size, color=color, markeredgecolor="black",
                    markeredgewidth=0.6, linestyle="none", gid=f"{'start' if end == i0 else 'end'}:{tag}",
                    zorder=6 + layer)
        if mark_rows.size and not herd:
            ax.plot(p[mark_rows, 0], p[mark_rows, 1], marker="o", markersize=3.5, color=color, markerfacecolor="white",
                    markeredgewidth=1.0, linestyle="none", gid=f"marks:{tag}", zorder=4 + layer)
    draw_target(ax, target)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    ax.margins(0.08)
    return a, b


def _marks_label(marks):
    """Legend text of the small circles at ``marks`` (from :func:`mark_times`)."""
    if len(marks) < 2:
        return None
    head = np.asarray(marks[:-1], dtype=float)
    step = float(head[1] - head[0]) if head.size > 1 else 1.0
    regular = np.allclose(np.diff(head), step) and np.allclose(head / step, np.round(head / step))
    if not regular:
        return "marked times"
    return "integer times" if step == 1 else f"t = {step:g}, {2 * step:g}, ..."


def _marker_legend(ax, marks_label=None, extra=()):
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


def draw_controls(ax, traj, which, *, linestyle="-", suffix="", labels=True):
    """``traj.kappa_p`` or ``traj.kappa_c`` (``which``) per driver as steps against time."""
    values = getattr(traj, which)
    M = traj.model.n_drivers
    for j in range(M):
        name = "" if M == 1 else f"driver {j + 1}"
        label = (f"{name} {suffix}".strip() or None) if labels else None
        # Later drivers thinner and (unless a variant's style is given) dashed, so equal lines all show.
        style = DRIVER_DASHES[j % len(DRIVER_DASHES)] if linestyle == "-" else linestyle
        ax.plot(traj.times, values[:, j], drawstyle="steps-post", linestyle=style, color=_driver_color(j),
                linewidth=max(2.6 - 0.5 * j, 1.0), label=label, gid=f"{which}:{j}{suffix}", zorder=3 - 0.1 * j)
    symbol = {"kappa_p": r"$\kappa^p$", "kappa_c": r"$\kappa^c$"}[which]
    ax.set_ylabel(symbol)
    ax.set_xlabel("t")
    ax.grid(True, alpha=0.3)
    ax.set_xlim(float(traj.times[0]), float(traj.final_time))
    if which == "kappa_p":
        ax.set_ylim(-0.08, 1.08)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")


def _save(fig, path):
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
    return fig


def _summary(traj, target):
    """Default title: agents, final time, and the miss at the target."""
    M, N = traj.model.n_drivers, traj.model.n_evaders
    text = f"{M} driver{'s' * (M > 1)}, {N} evader{'s' * (N > 1)}, $t_f$ = {traj.final_time:.4g}"
    if target is not None:
        miss = np.max(np.linalg.norm(traj.evader_positions()[-1] - np.asarray(target, float), axis=-1))
        text += f", miss {miss:.3g}"
    return text


def _controls_column(fig, spec, traj_items):
    """Two stacked axes (kappa_p over kappa_c) in ``spec``; ``traj_items`` = [(traj, linestyle, suffix)]."""
    sub = spec.subgridspec(2, 1, hspace=0.08)
    ax_p = fig.add_subplot(sub[0])
    ax_c = fig.add_subplot(sub[1], sharex=ax_p)
    for traj, style, suffix in traj_items:
        draw_controls(ax_p, traj, "kappa_p", linestyle=style, suffix=suffix)
        draw_controls(ax_c, traj, "kappa_c", linestyle=style, suffix=suffix, labels=False)
    ax_p.set_title("pursuit $\\kappa^p$ and circumvention $\\kappa^c$")
    ax_p.tick_params(labelbottom=False)
    ax_p.set_xlabel("")
    return ax_p, ax_c


# --------------------------------------------------------------------------- figures


def stabilization_windows(final_time: float, split: float | None = None) -> list:
    """The two plane panels of a stabilisation figure, ``[0, split]`` and ``[split, t_f]``.

    ``split``: where the paper's caption cuts (``problems.catalog.caption_split``); without
    one, a quarter of the horizon rounded to 0.1.
    """
    if split is None:
        split = round(final_time / 4, 1)
    if not 0.0 < split < final_time:
        raise ValueError(f"time window split {split:g} must lie inside (0, {final_time:g})")
    return [(0.0, float(split)), (float(split), float(final_time))]


def draw_closest_approach(ax, traj, target, tolerance, window=None):
    """Mark where the evaders' barycenter comes closest to ``target`` (:meth:`Trajectory.closest_approach`), if inside ``window``."""
    approach = traj.closest_approach(target, tolerance)
    t = approach["time"]
    if window is not None and not window[0] <= t <= window[1]:
        return None
    point = _hermite(traj, np.array([t])).reshape(-1, 4)[traj.model.n_drivers:, :2].mean(axis=0)
    what = "first pass" if approach["first_pass"] else "closest approach"
    ax.plot([point[0]], [point[1]], marker="X", markersize=10, color="black", markeredgecolor="white", linestyle="none",
            label=f"{what}: t = {t:.4g}, {approach['distance']:.3g} away", gid="closest", zorder=19)
    return approach


def plot_trajectory(traj, target=None, title=None, path=None, integer_marks=True, time_windows=None,
                    driver_linestyle=None, reach_tolerance=None):
    """Paths in the plane (left) and the controls of every driver against time (right).

    Parameters
    ----------
    traj : models.Trajectory
    target : (x, y), optional, marked by a star
    title : str, optional (default: agents, t_f and the miss at the target)
    path : PNG file to write, optional
    integer_marks : circles at the integer times and t_f (see :func:`mark_times`)
    time_windows : list of (a, b), optional
        One plane panel per window, as in the stabilisation Figures 11-15.
    driver_linestyle : e.g. ``"--"`` for the stabilisation figures' dashed drivers
    reach_tolerance : with ``target``, mark the closest approach (the first pass within it, gid ``"closest"``)

    Returns
    -------
    Figure with ``len(time_windows or [None]) + 2`` axes: the plane panels, then kappa_p and kappa_c.
    """
    windows = list(time_windows) if time_windows else [None]
    marks = mark_times(traj, integer_marks)
    edges = [t for w in windows if w is not None for t in w]
    dense = _dense(traj, np.concatenate([marks, edges]))
    n = len(windows)
    fig = Figure(figsize=(4.8 * n + 5.2, 5.0), layout="constrained")
    grid = fig.add_gridspec(1, n + 1, width_ratios=[1.0] * n + [1.1])
    for k, window in enumerate(windows):
        ax = fig.add_subplot(grid[0, k])
        a, b = draw_agents(ax, dense, window=window, marks=marks, target=target, driver_linestyle=driver_linestyle,
                           labels=True)
        ax.set_title("trajectories" if window is None else f"trajectories, $t \\in [{a:g}, {b:g}]$")
        if target is not None and reach_tolerance is not None:
            draw_closest_approach(ax, traj, target, reach_tolerance, window)
        if k == 0:
            _marker_legend(ax, _marks_label(marks))
    _controls_column(fig, grid[0, n], [(traj, "-", "")])
    fig.suptitle(title or _summary(traj, target))
    return _save(fig, path)


def plot_herd(traj, target=None, thresholds=None, path=None, title=None, integer_marks=False):
    """The four panels of Figures 17-19: trajectories, diameter, driver-barycenter distance, controls.

    Parameters
    ----------
    traj : models.Trajectory (any M, N; meant for herds)
    target : (x, y), optional
    thresholds : float or sequence of float, optional
        Horizontal lines on the diameter panel (e.g. ``(0.3, 0.27)``, the
        release and resume levels of feedback2).
    integer_marks : circles at integer times on the drivers' and barycenter's paths

    Returns
    -------
    Figure with 4 axes in a 2 x 2 grid.
    """
    marks = mark_times(traj, integer_marks)
    dense = _dense(traj, marks)
    t = dense.times
    fig = Figure(figsize=(11.0, 8.6), layout="constrained")
    axes = fig.subplots(2, 2)
    ax_plane, ax_diam, ax_dist, ax_ctrl = axes.ravel()
    draw_agents(ax_plane, dense, marks=marks, target=target, barycenter=dense.model.n_evaders > 1)
    ax_plane.set_title("trajectories")
    _marker_legend(ax_plane, _marks_label(marks))

    ax_diam.plot(t, dense.herd_radius(), color=EVADER_COLORS[0], linewidth=1.6, label="diameter", gid="diameter")
    levels = [] if thresholds is None else np.atleast_1d(np.asarray(thresholds, dtype=float))
    for level, style in zip(levels, ("--", ":", "-.", "--")):
        ax_diam.axhline(level, color="gray", linestyle=style, linewidth=1.2, label=f"threshold {level:g}")
    for k, (r0, r1) in enumerate(_release_intervals(traj)):
        ax_diam.axvspan(r0, r1, color="gray", alpha=0.15, linewidth=0, label=r"release ($\kappa^p = 0$)" if k == 0 else None)
    ax_diam.set_title(r"diameter $\max_i |u_{ei} - u_{ec}|$")
    ax_diam.set_ylim(bottom=0)

    for j, dist in enumerate(dense.driver_barycenter_distance().T):
        label = "driver" if dense.model.n_drivers == 1 else f"driver {j + 1}"
        ax_dist.plot(t, dist, color=_driver_color(j), linewidth=1.6, label=label, gid=f"distance:{j}")
    ax_dist.set_title(r"distance $|u_{dj} - u_{ec}|$")
    ax_dist.set_ylim(bottom=0)

    draw_controls(ax_ctrl, traj, "kappa_c", suffix=r"$\kappa^c$")
    draw_controls(ax_ctrl, traj, "kappa_p", linestyle=":", suffix=r"$\kappa^p$")
    ax_ctrl.autoscale(axis="y")  # undo the fixed kappa_p range: kappa_c shares this panel
    ax_ctrl.set_ylabel("control")
    ax_ctrl.set_title(r"controls $\kappa^c$ (solid), $\kappa^p$ (dotted)")
    for ax in (ax_diam, ax_dist):
        ax.set_xlabel("t")
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title or _summary(traj, target))
    return _save(fig, path)


def _release_intervals(traj):
    """The time intervals on which every driver has ``kappa_p = 0`` (the release of feedback2)."""
    off = np.all(traj.kappa_p == 0, axis=1)[:-1].astype(int)
    if not off.any():
        return []
    edges = np.diff(np.concatenate([[0], off, [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(float(traj.times[i]), float(traj.times[j])) for i, j in zip(starts, ends)]


def _zero_crossings(r, f):
    s = np.sign(f)
    k = np.nonzero((s[:-1] * s[1:] < 0) & np.isfinite(f[:-1]) & np.isfinite(f[1:]))[0]
    return r[k] - f[k] * (r[k + 1] - r[k]) / (f[k + 1] - f[k])


def plot_kernels(kernels=KO_ZUAZUA_2020, path=None, r_max=3.0, f_lim=10.0):
    """Figure 2: f_d, f_e and f = f_d - f_e for ``0 < r <= r_max``, clipped to ``|f| <= f_lim``.

    ``kernels`` is a :class:`models.KernelSet` or a sequence of them (one panel
    each).  The zero of f, r_p, is marked.  Returns the Figure.
    """
    sets = [kernels] if hasattr(kernels, "f_d") else list(kernels)
    fig = Figure(figsize=(5.6 * len(sets), 4.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(sets)))
    r = np.linspace(r_max / 2000, r_max, 2000)
    for ax, ks in zip(axes, sets):
        f_d = np.broadcast_to(np.asarray(ks.f_d(r), dtype=float), r.shape)
        f_e = np.broadcast_to(np.asarray(ks.f_e(r), dtype=float), r.shape)
        curves = ((f_d, "$f_d$", DRIVER_COLORS[0], "-"), (f_e, "$f_e$", EVADER_COLORS[0], "-"),
                  (f_d - f_e, "$f = f_d - f_e$", "black", "--"))
        for values, label, color, style in curves:
            # Leave the plotted window cleanly instead of drawing a near-vertical spike.
            shown = np.where(np.abs(values) <= 5 * f_lim, values, np.nan)
            ax.plot(r, shown, color=color, linestyle=style, linewidth=1.8, label=label)
        for rp in _zero_crossings(r, f_d - f_e):
            ax.plot([rp], [0.0], marker="o", color="black", markersize=6, linestyle="none")
            ax.annotate(f"$r_p$ = {rp:.3g}", (rp, 0.0), textcoords="offset points", xytext=(6, -14), fontsize=9)
        ax.axhline(0.0, color="gray", linewidth=0.8)
        ax.set_xlim(0.0, r_max)
        ax.set_ylim(-f_lim, f_lim)
        ax.set_xlabel("r")
        ax.set_ylabel("f(r)")
        ax.set_title(f"interaction kernels: {ks.name}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=9)
    return _save(fig, path)


def plot_comparison(trajs, target=None, path=None, title=None, integer_marks=False):
    """Several trajectories overlaid (e.g. ``{"running cost": a, "minimum time": b}``).

    Each variant has its own line style (solid, dashed, dotted, dash-dot) in
    the plane and in the control histories; agents keep their colours.

    Returns
    -------
    Figure with 3 axes: the plane, kappa_p and kappa_c.
    """
    items = list(trajs.items())
    if not items:
        raise ValueError("plot_comparison needs at least one trajectory")
    fig = Figure(figsize=(11.0, 5.2), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.1])
    ax = fig.add_subplot(grid[0, 0])
    proxies = []
    for k, (name, traj) in enumerate(items):
        style = VARIANT_STYLES[k % len(VARIANT_STYLES)]
        marks = mark_times(traj, integer_marks)
        draw_agents(ax, _dense(traj, marks), marks=marks, target=target if k == 0 else None, linestyle=style,
                    labels=k == 0, gid_suffix=f":{k}")
        proxies.append(Line2D([], [], color="dimgray", linestyle=style, linewidth=1.6,
                              label=f"{name} ($t_f$ = {traj.final_time:.4g})"))
    ax.set_title("trajectories")
    _marker_legend(ax, _marks_label(mark_times(items[0][1], integer_marks)), extra=proxies)
    ax_p, ax_c = _controls_column(fig, grid[0, 1], [(traj, VARIANT_STYLES[k % len(VARIANT_STYLES)], name)
                                                    for k, (name, traj) in enumerate(items)])
    t_end = max(traj.final_time for _, traj in items)
    ax_p.set_xlim(0.0, t_end)
    fig.suptitle(title or "comparison: " + ", ".join(name for name, _ in items))
    return _save(fig, path)


def _switch_times(traj):
    """Times where a control jumps."""
    u = np.hstack([traj.kappa_p, traj.kappa_c])
    jumps = np.nonzero(np.any(np.abs(np.diff(u[:-1], axis=0)) > 1e-9, axis=1))[0] + 1
    return traj.times[jumps]


def plot_waypoints(traj, waypoints, switch_times=None, path=None, title=None):
    """Figure 4: the paths through numbered waypoints (black squares) and kappa_c against time.

    Circles mark the positions at ``switch_times`` (default: every jump of the
    controls); dotted vertical lines mark them on the control panel.

    Returns
    -------
    Figure with 2 axes: the plane and kappa_c.
    """
    switches = np.asarray(_switch_times(traj) if switch_times is None else switch_times, dtype=float)
    dense = _dense(traj, switches)
    fig = Figure(figsize=(11.0, 5.0), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.0])
    ax = fig.add_subplot(grid[0, 0])
    draw_agents(ax, dense, marks=switches)
    w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    ax.plot(w[:, 0], w[:, 1], marker="s", markersize=9, color="black", linestyle="none", label="waypoints",
            gid="waypoints", zorder=6)
    for k, (x, y) in enumerate(w, start=1):
        ax.annotate(str(k), (x, y), textcoords="offset points", xytext=(7, 5), fontsize=10, fontweight="bold")
    ax.set_title("trajectories through the waypoints")
    _marker_legend(ax, "switching times")
    ax_c = fig.add_subplot(grid[0, 1])
    draw_controls(ax_c, traj, "kappa_c")
    for s in switches:
        ax_c.axvline(s, color="gray", linestyle=":", linewidth=0.8)
    ax_c.set_title(r"circumvention $\kappa^c$")
    fig.suptitle(title or f"{len(w)} waypoints, {len(switches)} switches, $t_f$ = {traj.final_time:.4g}")
    return _save(fig, path)


def plot_all(traj, kind="guidance", target=None, path_prefix="", thresholds=None, time_windows=None, title=None):
    """Write the figures that suit a result; return ``{name: path}``.

    Always ``trajectory.png`` (:func:`plot_trajectory`); for
    ``kind="stabilization"`` (or ``"stabilisation"``) with dashed drivers and,
    unless ``time_windows`` is given, the two windows of :func:`stabilization_windows`
    and no integer marks; ``herd.png`` (:func:`plot_herd`) when there is more
    than one evader.  ``path_prefix`` is a folder (existing, or ending with a
    separator) or a file prefix (``out/run`` gives ``out/run_trajectory.png``).
    """
    prefix = str(path_prefix)
    if prefix == "" or prefix.endswith(("/", os.sep)) or Path(prefix).is_dir():
        name_of = lambda name: Path(prefix or ".") / f"{name}.png"  # noqa: E731
    else:
        name_of = lambda name: Path(f"{prefix}_{name}.png")  # noqa: E731
    if kind not in ("guidance", "stabilization", "stabilisation"):
        raise ValueError(f"unknown plot kind {kind!r}: use 'guidance' or 'stabilization'")
    stabilize = kind != "guidance"
    if stabilize and time_windows is None:
        time_windows = stabilization_windows(traj.final_time)
    paths = {"trajectory": name_of("trajectory")}
    plot_trajectory(traj, target=target, title=title, path=paths["trajectory"], integer_marks=not stabilize,
                    time_windows=time_windows, driver_linestyle="--" if stabilize else None)
    if traj.model.n_evaders > 1:
        paths["herd"] = name_of("herd")
        plot_herd(traj, target=target, thresholds=thresholds, path=paths["herd"], title=title)
    return paths


SCALE_METHOD_NAMES = {"collocation": "second-order Radau collocation", "multiple-shooting": "multiple shooting",
                      "single-shooting": "single shooting, the reduced space"}


def plot_scaling(study: dict, path=None):
    """The scale study: solve time and peak memory against the number of evaders, log-log, with fitted exponents."""
    rows = [r for r in study["rows"] if r.get("success")]
    failed = [r for r in study["rows"] if not r.get("success") and "total_s" in r]
    fig = Figure(figsize=(10, 4.2))
    axes = fig.subplots(1, 2)
    target = study.get("target", {})
    for ax, key, label, exp_key, limit in (
        (axes[0], "total_s", "build + warm start + solve [s]", "time_exponent", target.get("seconds")),
        (axes[1], "peak_gb", "peak memory (max RSS) [GB]", "memory_exponent", target.get("peak_gb")),
    ):
        ns = np.array([r["N"] for r in rows], float)
        ys = np.array([r[key] for r in rows], float)
        ax.loglog(ns, ys, "o-", color=DRIVER_COLORS[0], label="converged")
        if failed:  # a run stopped unconverged only bounds its cost from below: an upward arrow, not a point
            fx, fy = [r["N"] for r in failed], [r[key] for r in failed]
            ax.loglog(fx, fy, "_", color=EVADER_COLORS[0], ms=12, mew=2, label="not converged (at least this)", gid="bound")
            for x, y in zip(fx, fy):
                ax.annotate("", xy=(x, y * 2.0), xytext=(x, y), arrowprops={"arrowstyle": "->", "color": EVADER_COLORS[0], "lw": 1.5})
        if exp_key in study and len(ns) >= 2:
            fit = np.exp(np.polyval(np.polyfit(np.log(ns), np.log(ys), 1), np.log(ns)))
            ax.loglog(ns, fit, ":", color="gray", label=f"fit: N^{study[exp_key]:.2f}")
        if limit is not None and target.get("N"):
            ax.plot([target["N"]], [limit], "v", color=EVADER_COLORS[1], ms=9, label=f"target at N = {target['N']}")
        ax.set_xlabel("evaders N (4 drivers)")
        ax.set_ylabel(label)
        ticks = sorted({int(r["N"]) for r in study["rows"]} | ({int(target["N"])} if target.get("N") else set()))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(ticks, [str(n) for n in ticks])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    methods = {r.get("transcription", "collocation") for r in study["rows"]}  # rows from before issue 18 are collocation's
    method = ", ".join(SCALE_METHOD_NAMES.get(m, m) for m in sorted(methods))
    fig.suptitle(f"Scale study: Figure 14's stabilisation with N evaders ({method}, K = 100)")
    fig.tight_layout()
    return _save(fig, path)

