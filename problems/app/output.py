"""What ``gbr`` writes: ``trajectory.csv``, ``summary.json`` and the comparisons' files, each file written atomically.

The keys and their meaning are the contract of docs/outputs.md; a key added here is added there.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from models import final_error, miss, write_trajectory_csv
from ocp.options import VERIFY_TOLERANCE

from . import scratch

__all__ = ["atomic_write", "write_json", "write_rows_csv", "write_comparison", "objective_summary", "solution_summary", "simulation_summary", "write_solution",
           "write_simulation", "jsonable"]


def jsonable(value):
    """Plain JSON values from numpy scalars/arrays; non-finite floats become null."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def atomic_write(path, data) -> None:
    """Write ``data`` (text or bytes) to ``path`` through a scratch file beside it and a rename: the file is whole and old or
    whole and new.  The scratch file's name carries this process's id (:mod:`problems.app.scratch`), so that a run killed
    while writing leaves nothing for good: its parent, or the next run, removes it."""
    import os

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with scratch.replacing(path) as (fd, _), os.fdopen(fd, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        fh.flush()
        os.fsync(fh.fileno())


def write_json(path, data: dict) -> None:
    atomic_write(path, json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n")


def write_rows_csv(path, rows, columns) -> None:
    """A CSV with the header ``columns`` and one line per dict of ``rows`` (its keys beyond ``columns`` left out)."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, buf.getvalue())


def write_comparison(out_dir, data: dict, columns, trajectories: dict, target, plot: bool = True) -> None:
    """What ``gbr compare`` writes (docs/outputs.md): comparison.csv (a row per variant of ``data["variants"]``, ``columns``),
    comparison.json (``data``) and, with ``plot``, comparison.png (the ``trajectories`` overlaid, titled by ``data["scenario"]``)."""
    out_dir = Path(out_dir)
    write_rows_csv(out_dir / "comparison.csv", data["variants"], columns)
    write_json(out_dir / "comparison.json", data)
    if plot:
        from .plots import plot_comparison

        plot_comparison(trajectories, target=target, path=out_dir / "comparison.png", title=f"{data['scenario']}: " + " vs ".join(trajectories))


def objective_summary(problem) -> dict:
    """The cost a solution minimised: kind, target, weights and how the driver sums are taken."""
    weights = ("delta_running", "delta_state") if problem.kind == "stabilization" else ("delta_running", "delta_time")
    return {"kind": problem.kind, "target": problem.target.tolist(), **{w: getattr(problem, w) for w in weights},
            "driver_terms": problem.driver_terms}


def solution_summary(sol, name: str, paper: dict | None = None) -> dict:
    """summary.json of a solve."""
    L = sol.layout
    out = {
        "name": name,
        "kind": sol.problem.kind,
        "size": f"{sol.model.n_drivers}x{sol.model.n_evaders}",
        "success": bool(sol.accepted),
        "accepted": bool(sol.accepted),
        "converged": bool(sol.converged),
        "status": sol.status,
        "method": sol.method.describe(),
        "solver": sol.raw.get("solver", {}),
        "final_time": sol.final_time,
        "cost": dict(sol.cost),
        "running_unweighted": sol.running_unweighted,
        "miss": sol.miss,
        "final_error": sol.final_error,
        "objective": objective_summary(sol.problem),
        "reached": bool(sol.reached),
        "reach_tolerance": sol.problem.reach_tolerance,
        "iterations": sol.iterations,
        "seconds": dict(sol.seconds),
        "evaders_final": L.evader_positions(sol.states[-1]).tolist(),
        "drivers_final": L.driver_positions(sol.states[-1]).tolist(),
        "verification": dict(sol.verification),
        "verified": sol.verified,
        "verify_tolerance": float(sol.verification.get("tolerance", VERIFY_TOLERANCE)),
        "active_bounds": sol.active_bounds(),
        "arcs": sol.arcs(),
        "max_abs_kappa_c": sol.max_abs("kappa_c"),
        "mean_controls": {name: sol.mean_control(name) for name in ("kappa_p", "kappa_c")},
        "warm_start": sol.warm_start,
        "warnings": list(sol.warnings),
    }
    if sol.problem.kind == "stabilization" and sol.problem.driver_terms == "sum":
        # The same controls priced by the cost as the paper prints it (driver sums divided by M), for comparison.
        printed = sol.priced_by(replace(sol.problem, driver_terms="mean"))
        printed.pop("running_unweighted")
        out["cost_as_printed"] = printed
    if paper:
        out["paper"] = dict(paper)
    return out


def simulation_summary(traj, name: str, kind: str = "simulation", target=None, reach_tolerance: float = 0.05, extra: dict | None = None) -> dict:
    """summary.json of a simulation."""
    L = traj.layout
    out = {
        "name": name,
        "kind": kind,
        "size": f"{traj.model.n_drivers}x{traj.model.n_evaders}",
        "success": True,
        "status": "simulated",
        "final_time": traj.final_time,
        "running_unweighted": traj.running_cost(),
        "evaders_final": L.evader_positions(traj.final_state).tolist(),
        "drivers_final": L.driver_positions(traj.final_state).tolist(),
        "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c))),
        "max_herd_radius": float(np.max(traj.herd_radius())),
        "events": [{"time": t, "mode": m} for t, m in traj.events],
        "warnings": [],
    }
    if target is not None:
        target = np.asarray(target, float)
        evaders = L.evader_positions(traj.final_state)
        largest = miss(evaders, target)
        approach = traj.closest_approach(target, reach_tolerance)
        out.update(
            {
                "miss": largest,
                "final_error": final_error(evaders, target),
                "reached": largest <= reach_tolerance,
                "reach_tolerance": reach_tolerance,
                "closest_approach": {"time": approach["time"], "distance": approach["distance"], "first_pass": approach["first_pass"],
                                     "running_unweighted": traj.running_cost(until=approach["time"])},
            }
        )
    if extra:
        out.update(extra)
    return out


def write_solution(out_dir, sol, name: str, paper: dict | None = None, extra: dict | None = None) -> dict:
    """Write ``trajectory.csv`` (K+1 node rows) and ``summary.json`` (with the keys of ``extra`` added); return the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_trajectory_csv(out_dir / "trajectory.csv", sol.layout, sol.times, sol.states, sol.kappa_p, sol.kappa_c)
    summary = solution_summary(sol, name, paper) | dict(extra or {})
    write_json(out_dir / "summary.json", summary)
    return summary


def write_simulation(out_dir, traj, summary: dict) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    traj.write_csv(out_dir / "trajectory.csv")
    write_json(out_dir / "summary.json", summary)
    return summary
