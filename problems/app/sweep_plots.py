"""The plots of a sweep: lines over each numeric axis, a heat map of a two-axis product, and the map of a ``[map]`` in the plane.

Every figure is drawn with fixed margins (a layout engine costs seconds a figure) and saved
through a temporary file and a rename, like every file of a sweep's folder.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
import uuid
from pathlib import Path

from .sweep_table import numeric

__all__ = ["plot_part", "plot_map", "column_label"]

_PLOT_METRICS = ("J", "final_time", "running_unweighted", "miss", "final_error", "t_radius_exceeds", "max_herd_radius", "closest_time",
                 "iterations", "seconds")
_LABELS = {"J": "J", "final_time": "t_f", "miss": "miss", "final_error": "final error", "running_unweighted": "running cost (1/M)∫κc²",
           "t_radius_exceeds": "first t with herd radius > {thr:g}", "max_herd_radius": "max herd radius", "closest_time": "closest approach t",
           "iterations": "iterations", "seconds": "seconds (point)"}


def column_label(column, part) -> str:
    """The axis label of a table column (the herd radius threshold filled in)."""
    return _LABELS.get(column, column).format(thr=part.radius_threshold)


def _metrics(rows, limit=6):
    done = [r for r in rows if r.get("status") == "done"]
    ms = [m for m in _PLOT_METRICS if any(numeric(r.get(m)) for r in done) and len({r.get(m) for r in done}) > 1]
    return ms[:limit]


def _figure(n_panels, width=4.2, height=3.2, cols=3):
    from matplotlib.figure import Figure

    cols = min(cols, max(1, n_panels))
    rows = math.ceil(n_panels / cols)
    fig = Figure(figsize=(width * cols, height * rows))  # fixed margins: a layout engine costs seconds per figure
    fig.subplots_adjust(left=0.75 / (width * cols), right=1 - 0.25 / (width * cols), bottom=0.6 / (height * rows),
                        top=1 - 0.55 / (height * rows), wspace=0.42, hspace=0.45)
    axes = [fig.add_subplot(rows, cols, k + 1) for k in range(n_panels)]
    return fig, axes


def _save(fig, path: Path):
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def plot_part(folder: Path, part, rows, title: str) -> list:
    """The part's plots: lines per numeric axis, a heat map for a two-axis product; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    written = []
    metrics = _metrics(rows)
    if not metrics:
        return written
    numeric_axes = [k for k in part.axes if all(numeric(v) for v in part.axes[k])]
    done = [r for r in rows if r.get("status") == "done"]
    failed = [r for r in rows if r.get("status") not in ("done", "invalid", "pending")]
    # A line per axis (against the first axis for zipped ones); a two-axis product gets its heat map instead.
    line_axes = numeric_axes[:1] if part.combine == "zip" else [] if len(part.axes) == 2 and len(numeric_axes) == 2 else numeric_axes
    for axis in line_axes:
        others = [k for k in part.axes if k != axis] if part.combine == "product" else []
        groups = {}
        for r in done:
            groups.setdefault(tuple(json.dumps(r.get(k)) for k in others), []).append(r)
        fig, axs = _figure(len(metrics))
        aggregate = len(groups) > 8
        for ax, m in zip(axs, metrics):
            if aggregate:
                import numpy as np

                xs = sorted({r[axis] for r in done})
                med = [np.nanmedian([r[m] if numeric(r.get(m)) else np.nan for r in done if r[axis] == x] or [np.nan]) for x in xs]
                ax.plot(xs, med, "o-", color="black", label=f"median over {len(groups)} combinations")
            else:
                for g, rs in sorted(groups.items()):
                    rs = sorted((r for r in rs if numeric(r.get(m))), key=lambda r: r[axis])
                    label = ", ".join(f"{k.split('.')[-1]}={json.loads(v)}" for k, v in zip(others, g)) or None
                    ax.plot([r[axis] for r in rs], [r[m] for r in rs], "o" if axis.endswith("seed") else "o-", ms=3.5, lw=1, label=label)
            if axis.endswith("seed"):
                vals = [r[m] for r in done if numeric(r.get(m))]
                if vals:
                    import numpy as np

                    ax.axhline(float(np.median(vals)), color="grey", ls="--", lw=1, label="median")
            for r in failed:
                if numeric(r.get(axis)):
                    ax.axvline(r[axis], color="red", lw=0.6, alpha=0.4)
            ax.set_xlabel(axis)
            ax.set_ylabel(column_label(m, part))
            if m in ("J", "final_error", "miss") and all(r[m] > 0 for r in done if numeric(r.get(m))):
                vals = [r[m] for r in done if numeric(r.get(m))]
                if vals and max(vals) / min(vals) > 100:
                    ax.set_yscale("log")
            ax.grid(alpha=0.3)
        handles, labels = axs[0].get_legend_handles_labels()
        if labels and len(labels) <= 10:
            axs[0].legend(fontsize=7)
        fig.suptitle(f"{title}: {len(done)} done, {len(failed)} failed" + (" (red lines)" if failed else ""))
        name = "lines.png" if len(line_axes) == 1 else f"lines-{axis.replace('.', '_')}.png"
        _save(fig, folder / name)
        written.append(folder / name)
    if part.combine == "product" and len(part.axes) == 2:
        written += _heatmap(folder, part, rows, metrics[:4], title)
    return written


def _heatmap(folder, part, rows, metrics, title):
    import numpy as np

    (kx, xs), (ky, ys) = list(part.axes.items())
    fig, axs = _figure(len(metrics), width=4.6, height=3.8)
    index = {(json.dumps(r.get(kx)), json.dumps(r.get(ky))): r for r in rows}
    for ax, m in zip(axs, metrics):
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                r = index.get((json.dumps(x), json.dumps(y)))
                if r is not None and r.get("status") == "done" and numeric(r.get(m)):
                    grid[i, j] = r[m]
        mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5, np.ma.masked_invalid(grid), shading="flat", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=column_label(m, part))
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                r = index.get((json.dumps(x), json.dumps(y)))
                if r is not None and r.get("status") not in ("done", "invalid"):
                    ax.plot(j, i, "x", color="red", ms=5)
        step_x, step_y = max(1, len(xs) // 8), max(1, len(ys) // 8)
        ax.set_xticks(range(0, len(xs), step_x), [_short(v) for v in xs[::step_x]])
        ax.set_yticks(range(0, len(ys), step_y), [_short(v) for v in ys[::step_y]])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
    fig.suptitle(f"{title} (red x: failed, blank: invalid or failed)")
    _save(fig, folder / "heatmap.png")
    return [folder / "heatmap.png"]


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _map_points(part, rows):
    """(x, y, colour value, status, reached) per row of a part with a [map]."""
    out = []
    tomls = {p.key: p.toml for p in part.points if p.key}
    for r in rows:
        if r.get("status") in ("invalid", "pending"):
            continue
        if part.map["at"] == "target":
            doc = tomllib.loads(tomls[r["key"]]) if r.get("key") in tomls else None
            target = (doc or {}).get("objective", {}).get("target")
            if target is None:
                continue
            x, y = target
        else:
            if r.get("evader_x") is None:
                continue
            x, y = r["evader_x"], r["evader_y"]
        c = r.get(part.map["colour"])
        out.append((x, y, c if numeric(c) else None, r.get("status"), r.get("reached")))
    return out


def plot_map(path: Path, parts_rows: list, title: str):
    """``map.png``: for each part with a [map], its points in the plane coloured by the map's column; start positions marked.

    Points ``at = "target"`` that are not reached (or did not finish) are grey crosses; every
    other part's points are drawn in light grey behind.
    """
    import matplotlib

    matplotlib.use("Agg")
    from .plots import DRIVER_COLORS, EVADER_COLORS

    mapped = [(part, rows) for part, rows in parts_rows if part.map]
    if not mapped:
        return None
    fig, axs = _figure(len(mapped), width=6.0, height=5.4, cols=2)
    everything = [(part, _map_points(part, rows)) for part, rows in mapped]
    for ax, (part, pts) in zip(axs, everything):
        for other, opts in everything:
            if other is not part and opts:
                ax.scatter([p[0] for p in opts], [p[1] for p in opts], s=6, color="0.85", zorder=1,
                           label=f"{other.name or 'other'} (grey)")
        good = [p for p in pts if p[3] == "done" and (part.map["at"] != "target" or p[4]) and p[2] is not None]
        bad = [p for p in pts if p not in good]
        if good:
            sc = ax.scatter([p[0] for p in good], [p[1] for p in good], c=[p[2] for p in good], s=26 if part.map["at"] == "target" else 12,
                            cmap="viridis", zorder=3, marker="s" if part.map["at"] == "target" else "o")
            fig.colorbar(sc, ax=ax, label=column_label(part.map["colour"], part))
        if bad:
            label = "not reached / failed" if part.map["at"] == "target" else "failed"
            ax.scatter([p[0] for p in bad], [p[1] for p in bad], marker="x", color="0.35", s=22, zorder=2, label=label)
        drivers, evaders = part.base_spec.positions()
        ax.scatter(drivers[:, 0], drivers[:, 1], marker="s", s=70, color=DRIVER_COLORS[0], edgecolor="black", zorder=4, label="driver start")
        ax.scatter(evaders[:, 0], evaders[:, 1], marker="s", s=70, color=EVADER_COLORS[0], edgecolor="black", zorder=4, label="evader start")
        what = "reached targets (squares)" if part.map["at"] == "target" else "evader final positions"
        n_reached = sum(1 for p in pts if p[3] == "done" and p[4]) if part.map["at"] == "target" else len(good)
        ax.set_title(f"{part.name or title}: {what}, {n_reached}/{len(pts)}", fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    _save(fig, path)
    return path
