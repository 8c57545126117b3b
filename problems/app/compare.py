"""``gbr compare``: the running-cost and minimum-time variants of one scenario, side by side.

A bare two-variant alias (``fig8``) runs its ``a`` (running cost) and ``b``
(minimum time) problems.  Any other guidance problem is run twice: with
``delta_time = 0`` (running cost) and with ``delta_time`` = ``--delta-time``
(default 0.01, the paper's), ``delta_running`` unchanged.  ``--feedback`` adds
the feedback law of Section 5 run to its closest approach.  The named closed-loop comparisons
(``fig12-mpc``: open loop against MPC; ``fig16a-mpc``, ``fig18-mpc``: the feedback laws against MPC, all
on a plant whose evaders have 1 % more friction than the model) are :mod:`problems.app.mpc`'s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import catalog
from ..schema import ProblemFileError
from ..tomlfile import from_dict
from .output import write_comparison
from .progress import Progress
from .runner import load_spec, method_overrides, run_solve, say

__all__ = ["compare", "variants"]

COLUMNS = ["variant", "success", "status", "J", "terminal", "running", "time", "final_time", "running_unweighted", "max_abs_kappa_c", "miss", "iterations", "seconds"]


def variants(ref: str, delta_time: float | None = None, overrides: dict | None = None) -> list[tuple[str, object]]:
    """``[(label, spec), ...]``: the running-cost variant first, then the minimum-time one."""
    try:
        aliases = catalog.scenario(ref)
    except catalog.UnknownProblemError:
        aliases = None
    if aliases and len(aliases) == 2:
        specs = [catalog.get(a, overrides) for a in aliases]
        if delta_time is not None:
            specs[1] = _with_delta_time(specs[1], delta_time)
        return [("running cost", specs[0]), ("minimum time", specs[1])]
    spec = load_spec(ref, overrides)
    if spec.kind != "guidance":
        raise ProblemFileError(f"compare needs a guidance problem (objective.kind = \"guidance\"); {ref} is {spec.kind}", "objective.kind")
    running = _with_delta_time(spec, 0.0)
    timed = _with_delta_time(spec, 0.01 if delta_time is None else delta_time)
    return [("running cost", running), ("minimum time", timed)]


def _with_delta_time(spec, value: float):
    doc = spec.to_dict()
    doc["objective"]["delta_time"] = float(value)
    return from_dict(doc, source=spec.source, base_dir=spec.base_dir)


def _row(label, summary) -> dict:
    cost = summary.get("cost", {})
    return {
        "variant": label,
        "success": summary["success"],
        "status": summary["status"],
        "J": cost.get("total"),
        "terminal": cost.get("terminal"),
        "running": cost.get("running"),
        "time": cost.get("time"),
        "final_time": summary["final_time"],
        "running_unweighted": summary["running_unweighted"],
        "max_abs_kappa_c": summary["max_abs_kappa_c"],
        "miss": summary.get("miss"),
        "iterations": summary.get("iterations"),
        "seconds": sum(summary.get("seconds", {}).values()),
    }


def _feedback_row(spec, out: Path, args) -> tuple[dict, object]:
    """feedback1 (gain 3) on the scenario, run to its arrival (:func:`ocp.feedback_compare.feedback_run`); cost terms as in J."""
    from models import HerdingFeedback, miss
    from ocp.costs import price_run
    from ocp.feedback_compare import feedback_run

    problem = spec.problem()
    law = HerdingFeedback(tuple(problem.target), gain=3.0, kappa_p=problem.controls.pursuit[1])
    hi = problem.horizon.bounds[1]
    traj, _ = feedback_run(problem, law, hi, samples=int(100 * hi) + 1)
    evaders = traj.layout.evader_positions(traj.final_state)
    summary = {
        "success": True,
        "status": "simulated",
        "cost": price_run(problem, traj),
        "final_time": traj.final_time,
        "running_unweighted": traj.running_cost(),
        "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c))),
        "miss": miss(evaders, problem.target),
        "iterations": None,
        "seconds": {},
    }
    return summary, traj


# The columns of an optimum against a feedback law on the same set-up.
HELD_COLUMNS = ["variant", "success", "status", "J", "final_time", "time_to_target", "max_herd_radius", "miss", "iterations", "seconds"]


def optimum_against_feedback(ref: str, args, out: Path) -> dict:
    """A named optimum (:data:`problems.catalog.COUNTERPARTS`: fig19-optimal) against the feedback law of its counterpart (fig19),
    on the same set-up: each one's time to target (the barycenter's first pass within the reach tolerance) and largest herd radius."""
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(getattr(args, "quiet", False), getattr(args, "verbose", False))
    optimum, law = catalog.get(ref, method_overrides(args)), catalog.get(catalog.COUNTERPARTS[ref])
    rows, trajs = [], {}
    for label, spec in (("optimal", optimum), ("feedback", law)):
        say(args, f"{label}: {spec.figure} ...")
        progress.label = label
        summary, run = run_solve(spec, args, out / label, progress)
        traj = run.sample(np.linspace(0.0, run.final_time, 2001)) if hasattr(run, "sample") else run  # a solution: what its controls do
        rows.append({"variant": label, "success": summary["success"], "status": summary["status"], "J": summary.get("cost", {}).get("total"),
                     "final_time": summary["final_time"], "time_to_target": traj.first_within(spec.target, spec.reach_tolerance),
                     "max_herd_radius": float(np.max(traj.herd_radius())), "miss": summary.get("miss"), "iterations": summary.get("iterations"),
                     "seconds": sum(summary.get("seconds", {}).values())})
        trajs[label] = traj
    say(args, _table(rows, HELD_COLUMNS))
    result = {"scenario": ref, "against": catalog.COUNTERPARTS[ref], "columns": HELD_COLUMNS, "variants": rows}
    write_comparison(out, result, HELD_COLUMNS, trajs, optimum.target, plot=not getattr(args, "no_plot", False))
    return result


def default_folder(ref: str) -> Path:
    """``out/compare-<scenario or file stem>``."""
    return Path("out") / f"compare-{Path(ref).stem if ref.endswith('.toml') else ref}"


def compare(ref: str, args, out: Path | None = None) -> dict:
    """Solve both variants, print the table, write comparison.csv/.json and comparison.png; return the JSON.

    A named closed-loop comparison (``fig12-mpc``, ``fig16a-mpc``, ``fig18-mpc``) goes to :func:`problems.app.mpc.compare_closed_loop`."""
    from .mpc import compare_closed_loop

    if ref in catalog.COMPARISONS:
        out = out or default_folder(ref)
        out.mkdir(parents=True, exist_ok=True)
        result = compare_closed_loop(ref, args, out)
        say(args, _table(result["variants"], result["columns"]))
        return result
    if ref in catalog.COUNTERPARTS:
        return optimum_against_feedback(ref, args, out or default_folder(ref))
    pairs = variants(ref, getattr(args, "delta_time", None), method_overrides(args))
    base = pairs[0][1]
    out = out or default_folder(ref)
    out.mkdir(parents=True, exist_ok=True)
    rows, trajs = [], {}
    progress = Progress(getattr(args, "quiet", False), getattr(args, "verbose", False))
    for label, spec in pairs:
        sub = out / label.replace(" ", "-")
        say(args, f"solving {label}: {spec.figure or spec.name} ...")
        progress.label = label
        summary, sol = run_solve(spec, args, sub, progress)
        rows.append(_row(label, summary))
        trajs[label] = sol.trajectory() if hasattr(sol, "trajectory") else sol
    if getattr(args, "feedback", False):
        summary, traj = _feedback_row(pairs[1][1], out, args)
        rows.append(_row("feedback", summary))
        trajs["feedback"] = traj
    say(args, _table(rows))
    result = {"scenario": ref, "variants": rows}
    write_comparison(out, result, COLUMNS, trajs, base.target, plot=not getattr(args, "no_plot", False))
    return result


# How the printed table names its rows (comparison.csv and .json keep the column names), every row in words.
ROW_NAMES = {"success": "success", "status": "status", "J": "J (total)", "terminal": "J: terminal term", "running": "J: running term",
             "time": "J: time term", "evaders": "J: evaders term", "state": "J: state term", "final_time": "final time",
             "running_unweighted": "running cost ∫κc²", "max_abs_kappa_c": "max |κc|", "time_to_target": "time to target",
             "max_herd_radius": "largest herd radius", "miss": "miss", "failed_steps": "failed steps", "iterations": "iterations",
             "seconds": "seconds", "step_solve_median_s": "step solve median [s]", "step_solve_max_s": "step solve max [s]",
             "largest_violation": "world: largest constraint value (> 0 violated)"}
# J's terms: a guidance cost has the terminal and time terms, a stabilisation cost the evaders and state terms, so the
# terms no variant has belong to the other kind and are left out of the table.
J_TERMS = ("terminal", "running", "time", "evaders", "state")


def _table(rows, columns=COLUMNS) -> str:
    """The variants side by side: a column per variant, a row per quantity (:data:`ROW_NAMES`)."""
    fmt = lambda v: "-" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))  # noqa: E731
    keys = [c for c in columns if c != "variant" and not (c in J_TERMS + ("largest_violation",) and all(r.get(c) is None for r in rows))]
    width = max(max(len(r["variant"]) for r in rows) + 2, 16)
    label = max(len(ROW_NAMES.get(k, k)) for k in keys) + 2
    lines = [" " * label + "".join(f"{r['variant']:>{width}}" for r in rows)]
    for k in keys:
        lines.append(f"{ROW_NAMES.get(k, k):<{label}}" + "".join(f"{fmt(r[k]):>{width}}" for r in rows))
    return "\n".join(lines)
