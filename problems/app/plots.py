"""The figures in the paper's visual language (Ko & Zuazua, Figures 1-19): one function per kind of figure.

Every function builds a :class:`matplotlib.figure.Figure` (no display, no pyplot state), saves it as a PNG
when given ``path`` and returns it.  They are assembled from the primitives of :mod:`problems.app.drawing`:
all planes are drawn by :func:`~problems.app.drawing.draw_agents`, all control histories by
:func:`~problems.app.drawing.draw_controls`, with the markers' ``gid`` described there.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import NullFormatter

from models.kernels import KO_ZUAZUA_2020

from .drawing import (
    DPI, DRIVER_COLORS, EVADER_COLORS, dense_trajectory, draw_agents, draw_closest_approach, draw_controls, draw_world, driver_color, mark_times,
    marks_label, plane_legend, save_figure, variant_look,
)

__all__ = [
    "plot_trajectory", "plot_herd", "plot_kernels", "plot_comparison", "plot_waypoints", "plot_all", "plot_scaling",
    "stabilization_windows", "SCALE_METHOD_NAMES",
    # the primitives the figures are drawn with, here too for scripts that drew with them from this module
    "draw_agents", "draw_controls", "draw_closest_approach", "mark_times", "DPI", "DRIVER_COLORS", "EVADER_COLORS",
]


def _summary(traj, target):
    """Default title: agents, final time, and the miss at the target."""
    M, N = traj.model.n_drivers, traj.model.n_evaders
    text = f"{M} driver{'s' * (M > 1)}, {N} evader{'s' * (N > 1)}, $t_f$ = {traj.final_time:.4g}"
    if target is not None:
        miss = np.max(np.linalg.norm(traj.evader_positions()[-1] - np.asarray(target, float), axis=-1))
        text += f", miss {miss:.3g}"
    return text


def _controls_column(fig, spec, traj_items):
    """Two stacked axes (kappa_p over kappa_c) in ``spec``; ``traj_items`` = [(traj, look or None, suffix)]."""
    sub = spec.subgridspec(2, 1, hspace=0.08)
    ax_p = fig.add_subplot(sub[0])
    ax_c = fig.add_subplot(sub[1], sharex=ax_p)
    for traj, look, suffix in traj_items:
        draw_controls(ax_p, traj, "kappa_p", look=look, suffix=suffix)
        draw_controls(ax_c, traj, "kappa_c", look=look, suffix=suffix, labels=False)
    ax_p.set_title("pursuit $\\kappa^p$ and circumvention $\\kappa^c$")
    ax_p.tick_params(labelbottom=False)
    ax_p.set_xlabel("")
    return ax_p, ax_c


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


def plot_trajectory(traj, target=None, title=None, path=None, integer_marks=True, time_windows=None,
                    driver_linestyle=None, reach_tolerance=None, world=None):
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
    world : summary.json's ``world`` (obstacles, fences, a pen), drawn behind the paths

    Returns
    -------
    Figure with ``len(time_windows or [None]) + 2`` axes: the plane panels, then kappa_p and kappa_c.
    """
    windows = list(time_windows) if time_windows else [None]
    marks = mark_times(traj, integer_marks)
    edges = [t for w in windows if w is not None for t in w]
    dense = dense_trajectory(traj, np.concatenate([marks, edges]))
    n = len(windows)
    fig = Figure(figsize=(4.8 * n + 5.2, 5.0), layout="constrained")
    grid = fig.add_gridspec(1, n + 1, width_ratios=[1.0] * n + [1.1])
    for k, window in enumerate(windows):
        ax = fig.add_subplot(grid[0, k])
        draw_world(ax, world)
        a, b = draw_agents(ax, dense, window=window, marks=marks, target=target, driver_linestyle=driver_linestyle,
                           labels=True)
        ax.set_title("trajectories" if window is None else f"trajectories, $t \\in [{a:g}, {b:g}]$")
        if target is not None and reach_tolerance is not None:
            draw_closest_approach(ax, traj, target, reach_tolerance, window)
        if k == 0:
            plane_legend(ax, marks_label(marks))
    _controls_column(fig, grid[0, n], [(traj, None, "")])
    fig.suptitle(title or _summary(traj, target))
    return save_figure(fig, path)


def plot_herd(traj, target=None, thresholds=None, path=None, title=None, integer_marks=False, world=None):
    """The four panels of Figures 17-19: trajectories, herd radius, driver-barycenter distance, controls.

    Parameters
    ----------
    traj : models.Trajectory (any M, N; meant for herds)
    target : (x, y), optional
    thresholds : float or sequence of float, optional
        Horizontal lines on the herd-radius panel (e.g. ``(0.3, 0.27)``, the
        release and resume levels of feedback2).
    integer_marks : circles at integer times on the drivers' and barycenter's paths
    world : summary.json's ``world`` (obstacles, fences, a pen), drawn behind the paths

    Returns
    -------
    Figure with 4 axes in a 2 x 2 grid.
    """
    marks = mark_times(traj, integer_marks)
    dense = dense_trajectory(traj, marks)
    t = dense.times
    fig = Figure(figsize=(11.0, 8.6), layout="constrained")
    axes = fig.subplots(2, 2)
    ax_plane, ax_diam, ax_dist, ax_ctrl = axes.ravel()
    draw_world(ax_plane, world)
    draw_agents(ax_plane, dense, marks=marks, target=target, barycenter=dense.model.n_evaders > 1)
    ax_plane.set_title("trajectories")
    plane_legend(ax_plane, marks_label(marks))

    # The paper calls it the herd's diameter; what it plots (and the release law tests) is the radius about the barycenter.
    ax_diam.plot(t, dense.herd_radius(), color=EVADER_COLORS[0], linewidth=1.6, label="herd radius", gid="radius")
    levels = [] if thresholds is None else np.atleast_1d(np.asarray(thresholds, dtype=float))
    for level, style in zip(levels, ("--", ":", "-.", "--")):
        ax_diam.axhline(level, color="gray", linestyle=style, linewidth=1.2, label=f"threshold {level:g}")
    for k, (r0, r1) in enumerate(_release_intervals(traj)):
        ax_diam.axvspan(r0, r1, color="gray", alpha=0.15, linewidth=0, label=r"release ($\kappa^p = 0$)" if k == 0 else None)
    ax_diam.set_title(r"herd radius $\max_i\,|u_{ei} - u_{ec}|$ (about the barycenter $u_{ec}$)")
    ax_diam.set_ylim(bottom=0)

    for j, dist in enumerate(dense.driver_barycenter_distance().T):
        label = "driver" if dense.model.n_drivers == 1 else f"driver {j + 1}"
        ax_dist.plot(t, dist, color=driver_color(j), linewidth=1.6, label=label, gid=f"distance:{j}")
    ax_dist.set_title(r"distance $|u_{dj} - u_{ec}|$")
    ax_dist.set_ylim(bottom=0)

    # Solid and dotted tell the two controls apart, so every driver draws each in that style (drivers told apart by
    # colour); the key, one entry per driver and one per style, goes under the panel, off the curves.
    draw_controls(ax_ctrl, traj, "kappa_c", linestyle="-", labels=False)
    draw_controls(ax_ctrl, traj, "kappa_p", linestyle=":", labels=False)
    ax_ctrl.autoscale(axis="y")  # undo the fixed kappa_p range: kappa_c shares this panel
    ax_ctrl.set_ylabel("control")
    ax_ctrl.set_title(r"controls $\kappa^c$ (solid), $\kappa^p$ (dotted)")
    M = traj.model.n_drivers
    key = [Line2D([], [], color=driver_color(j), linewidth=2.0, label="driver" if M == 1 else f"driver {j + 1}") for j in range(M)]
    key += [Line2D([], [], color="dimgray", linestyle=style, linewidth=2.0, label=name) for style, name in (("-", r"$\kappa^c$"), (":", r"$\kappa^p$"))]
    ax_ctrl.legend(handles=key, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=min(len(key), 4), fontsize=8, frameon=False)
    for ax in (ax_diam, ax_dist):
        ax.set_xlabel("t")
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title or _summary(traj, target))
    return save_figure(fig, path)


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
    return save_figure(fig, path)


def plot_comparison(trajs, target=None, path=None, title=None, integer_marks=False):
    """Several trajectories overlaid (e.g. ``{"running cost": a, "minimum time": b}``).

    Each variant has its own look (:data:`problems.app.drawing.VARIANT_LOOKS`: plain lines, a wide translucent
    band, dotted, dash-dotted) in the plane and in the control histories alike, every driver of a variant in it;
    agents keep their colours.  The key under the plane names each variant's look.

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
        look = variant_look(k)
        marks = mark_times(traj, integer_marks)
        draw_agents(ax, dense_trajectory(traj, marks), marks=marks, target=target if k == 0 else None, look=look,
                    labels=k == 0, gid_suffix=f":{k}")
        proxies.append(Line2D([], [], color="dimgray", linestyle=look.linestyle, linewidth=look.linewidth or 1.6, alpha=look.alpha,
                              label=f"{name} ($t_f$ = {traj.final_time:.4g})", gid=f"variant:{k}"))
    ax.set_title("trajectories")
    plane_legend(ax, marks_label(mark_times(items[0][1], integer_marks)), extra=proxies)
    ax_p, ax_c = _controls_column(fig, grid[0, 1], [(traj, variant_look(k), name) for k, (name, traj) in enumerate(items)])
    t_end = max(traj.final_time for _, traj in items)
    ax_p.set_xlim(0.0, t_end)
    fig.suptitle(title or "comparison: " + ", ".join(name for name, _ in items))
    return save_figure(fig, path)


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
    dense = dense_trajectory(traj, switches)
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
    plane_legend(ax, "switching times")
    ax_c = fig.add_subplot(grid[0, 1])
    draw_controls(ax_c, traj, "kappa_c")
    for s in switches:
        ax_c.axvline(s, color="gray", linestyle=":", linewidth=0.8)
    ax_c.set_title(r"circumvention $\kappa^c$")
    fig.suptitle(title or f"{len(w)} waypoints, {len(switches)} switches, $t_f$ = {traj.final_time:.4g}")
    return save_figure(fig, path)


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
    return save_figure(fig, path)
