"""The table of a sweep: one row per point (``table.csv``, ``table.parquet`` when pyarrow imports) and its statistics."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from pathlib import Path

__all__ = ["COLUMNS", "point_row", "table_columns", "write_table", "statistics", "numeric"]

# The table's columns after the axes.  Always: ...; the cost terms and extras only when some point has them.
COLUMNS = ("key", "status", "exit_code", "message", "verified", "success", "solver_status", "J", "J_terminal", "J_running", "J_time",
           "J_evaders", "J_state", "running_unweighted", "final_time", "miss", "final_error", "reached", "iterations", "resim_gap",
           "local_gap", "seconds", "solve_seconds", "max_herd_radius", "t_radius_exceeds", "closest_time", "closest_distance",
           "evader_x", "evader_y", "fit_t_on", "fit_t_off", "fit_kappa_c", "fit_final_time")
_OPTIONAL = ("J_terminal", "J_running", "J_time", "J_evaders", "J_state", "max_herd_radius", "t_radius_exceeds", "closest_time",
             "closest_distance", "evader_x", "evader_y", "fit_t_on", "fit_t_off", "fit_kappa_c", "fit_final_time", "resim_gap", "local_gap")
_COST_TERMS = {"terminal": "J_terminal", "running": "J_running", "time": "J_time", "evaders": "J_evaders", "state": "J_state"}


def numeric(v) -> bool:
    """A finite number (not a boolean): a value a statistic or a plot can use."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _mean_xy(points):
    if not points:
        return None, None
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    return sum(xs) / len(xs), sum(ys) / len(ys)


def point_row(point, record: dict | None, summary: dict | None) -> dict:
    """The table's row of a point (axes first, then :data:`COLUMNS`)."""
    row = dict(point.values)
    row["key"] = point.key
    if point.error is not None:
        row.update({"status": "invalid", "message": point.error})
        return row
    if record is None:
        row["status"] = "pending"
        return row
    row.update({"status": record.get("status"), "exit_code": record.get("exit_code"), "message": record.get("message") or None,
                "seconds": record.get("seconds")})
    extras = record.get("extras") or {}
    for k in ("max_herd_radius", "t_radius_exceeds"):
        if extras.get(k) is not None:
            row[k] = extras[k]
    if summary:
        cost = summary.get("cost") or {}
        ver = summary.get("verification") or {}
        row.update({
            "verified": summary.get("verified"),
            "success": summary.get("success"),
            "solver_status": summary.get("status"),
            "J": cost.get("total"),
            "running_unweighted": summary.get("running_unweighted"),
            "final_time": summary.get("final_time"),
            "miss": summary.get("miss"),
            "final_error": summary.get("final_error"),
            "reached": summary.get("reached"),
            "iterations": summary.get("iterations"),
            "resim_gap": ver.get("max_position_error"),
            "local_gap": ver.get("max_interval_error"),
            "solve_seconds": sum(v for v in (summary.get("seconds") or {}).values() if isinstance(v, (int, float))) or None,
        })
        for term, col in _COST_TERMS.items():
            if term in cost:
                row[col] = cost[term]
        if summary.get("max_herd_radius") is not None:
            row["max_herd_radius"] = summary["max_herd_radius"]
        ca = summary.get("closest_approach") or {}
        if ca:
            row["closest_time"], row["closest_distance"] = ca.get("time"), ca.get("distance")
        ev = summary.get("evaders_final")
        if ev:
            row["evader_x"], row["evader_y"] = _mean_xy(ev)
        for k, v in (summary.get("fit") or {}).items():
            if f"fit_{k}" in COLUMNS:
                row[f"fit_{k}"] = v
    return row


def table_columns(axes, rows) -> list:
    """The axes, then :data:`COLUMNS` (an optional one only when some row has it)."""
    return list(axes) + [c for c in COLUMNS if c not in _OPTIONAL or any(r.get(c) is not None for r in rows)]


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def write_table(folder: Path, columns, rows) -> list:
    """``table.csv`` (and ``table.parquet`` when pyarrow imports) of ``rows``; returns the files written."""
    from .output import atomic_write as atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    atomic_write_text(folder / "table.csv", buf.getvalue())
    written = [folder / "table.csv"]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    data = {}
    for c in columns:
        col = [r.get(c) for r in rows]
        kinds = {("bool" if isinstance(v, bool) else "num" if isinstance(v, (int, float)) else "str" if isinstance(v, str) else "json")
                 for v in col if v is not None}
        if kinds == {"num"}:
            col = [None if v is None else float(v) for v in col] if any(isinstance(v, float) for v in col) else col
        elif len(kinds) > 1 or kinds == {"json"}:
            col = [None if v is None else v if isinstance(v, str) else json.dumps(v) for v in col]
        data[c] = col
    from . import scratch

    fd, tmp = scratch.scratch_file(folder / "table.parquet")
    os.close(fd)
    tmp = Path(tmp)
    try:
        pq.write_table(pa.table(data), tmp)
        os.replace(tmp, folder / "table.parquet")
        written.append(folder / "table.parquet")
    except Exception as exc:  # noqa: BLE001 - Parquet is a convenience; the CSV is the table
        tmp.unlink(missing_ok=True)
        print(f"gbr: warning: table.parquet not written ({type(exc).__name__}: {exc})", file=sys.stderr)
    return written


def statistics(rows, columns) -> dict:
    """n, median, quartiles, min, max and mean of each numeric column over the ``done`` rows."""
    import numpy as np

    out = {}
    done = [r for r in rows if r.get("status") == "done"]
    for c in columns:
        vals = [r.get(c) for r in done]
        nums = [v for v in vals if numeric(v)]
        if not nums or c in ("exit_code",):
            if c == "reached" and any(isinstance(v, bool) for v in vals):
                out[c] = {"n": len(vals), "true": sum(1 for v in vals if v is True)}
            continue
        a = np.asarray(nums, float)
        q1, med, q3 = np.percentile(a, [25, 50, 75])
        out[c] = {"n": int(a.size), "missing": len(vals) - int(a.size), "median": float(med), "q1": float(q1), "q3": float(q3),
                  "min": float(a.min()), "max": float(a.max()), "mean": float(a.mean())}
    return out
