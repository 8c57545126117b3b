"""``gbr mpc NAME|FILE``: the closed loop of :func:`ocp.mpc.run_mpc` on the problem's ``[plant]``, and its outputs.

Writes into the output folder (docs/outputs.md, gbr mpc): ``trajectory.csv`` (the plant's true states with the
controls applied to it), ``summary.json`` (closed-loop cost terms, time to the target, largest herd radius,
step solve times, failed steps and what was applied then, the open-loop plan on the same plant),
``steps.csv`` (one row per step) and, unless ``--no-plot``, ``trajectory.png`` (``herd.png`` for a herd)
and ``open-loop.png`` (the loop against the open-loop plan on the same plant).

Also the named closed-loop comparisons of ``gbr compare`` (:data:`problems.catalog.COMPARISONS`): open loop, feedback
laws and MPC on one mismatched plant.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import catalog
from ..catalog import COMPARISONS, MISMATCH
from ..schema import ProblemFileError
from ..tomlfile import from_dict
from .errors import BadInput
from .flags import number
from .output import objective_summary, write_comparison, write_json, write_rows_csv

__all__ = ["configure_parser", "with_overrides", "run_mpc_spec", "comparison", "compare_closed_loop", "STEP_COLUMNS"]

STEP_COLUMNS = ("step", "time", "horizon", "status", "iterations", "solve_seconds", "warm_seconds", "accepted", "applied")


def configure_parser(p) -> None:
    """The loop's own options on ``gbr mpc``'s sub-parser (the solve options come from the CLI's common ones)."""
    p.add_argument("--step", type=number("a step in seconds", 0, above=True), metavar="DT", help="seconds between two solves (default: [mpc] step)")
    p.add_argument("--horizon", choices=["shrinking", "receding"], help="the horizon policy (default: [mpc] horizon)")
    p.add_argument("--window", type=number("a window in seconds", 0, above=True), metavar="T", help="receding: the horizon's length (default: [mpc] window)")
    p.add_argument("--no-open-loop", action="store_true", help="do not also apply the open-loop plan to the plant for comparison")


def with_overrides(spec, args):
    """The spec with ``--step``, ``--horizon``, ``--window`` put into its ``[mpc]`` table, validated again (so the same checks apply)."""
    _require_loop(spec)
    given = {k: getattr(args, k, None) for k in ("step", "horizon", "window")}
    given = {k: v for k, v in given.items() if v is not None}
    if getattr(args, "samples", None) is not None:
        raise BadInput("--samples does not apply to gbr mpc: its rows are the plant's, at every control switch and at least 4 a step")
    if not given:
        return spec
    doc = spec.to_dict()
    table = dict(doc.get("mpc") or {})
    if "horizon" in given and given["horizon"] != table.get("horizon"):
        table = {k: v for k, v in table.items() if k not in ("window", "duration")}  # the other policy's defaults go
    doc["mpc"] = table | given
    return from_dict(doc, source=spec.source, base_dir=spec.base_dir)


def _require_loop(spec) -> None:
    if spec.kind not in ("guidance", "stabilization"):
        raise ProblemFileError(f"gbr mpc closes the loop around a guidance or stabilisation problem, and {spec.name} is a {spec.kind}; "
                               "give a problem with an [objective] of one of those kinds and no [schedule]", "objective.kind")


def _plan_settings(spec, args):
    from .runner import method_overrides

    method = spec.method(**method_overrides(args))
    solver = spec.solver(max_iter=getattr(args, "max_iter", None), memory_limit_gb=getattr(args, "memory_limit", None))
    return method, spec.warm_start(), solver


def run_mpc_spec(spec, args, out: Path, progress=None) -> tuple[dict, object]:
    """Run the loop of ``spec`` and write its outputs into ``out``; ``(summary, MPCResult)``.

    Raises :class:`ocp.mpc.MPCError` when the first solve does not converge or the plant's simulation fails.
    """
    from ocp.mpc import run_mpc

    from .progress import Progress
    from .runner import plot_run

    _require_loop(spec)
    progress = progress or Progress(quiet=True)
    problem, plant, options = spec.problem(), spec.plant(), spec.mpc_options()
    method, warm, solver = _plan_settings(spec, args)
    t0 = time.perf_counter()
    result = run_mpc(problem, plant, options, method, warm, solver, open_loop=not getattr(args, "no_open_loop", False), progress=progress)
    seconds = time.perf_counter() - t0
    progress.start("writing")
    summary = {"name": spec.name, "kind": "mpc", "problem_kind": problem.kind, "size": spec.size, "success": True,
               "status": f"closed loop: {result.summary['steps']} steps, {result.summary['failed_steps']} failed",
               "objective": objective_summary(problem), "reach_tolerance": problem.reach_tolerance,
               "evaders_final": result.trajectory.layout.evader_positions(result.trajectory.final_state).tolist(),
               "drivers_final": result.trajectory.layout.driver_positions(result.trajectory.final_state).tolist(),
               "seconds": {"loop": seconds}, "warnings": []}
    summary |= result.summary
    if result.summary["failed_steps"]:
        summary["warnings"].append(f"{result.summary['failed_steps']} step solve(s) failed; the plant got the previous plan, shifted (see failures)")
    out.mkdir(parents=True, exist_ok=True)
    result.trajectory.write_csv(out / "trajectory.csv")
    write_json(out / "summary.json", summary)
    write_rows_csv(out / "steps.csv", result.steps, STEP_COLUMNS)
    if not getattr(args, "no_plot", False):
        from .plots import plot_comparison

        progress.start("plots")
        plot_run(spec, result.trajectory, out)
        if result.open_loop is not None:
            plot_comparison({"MPC": result.trajectory, "open loop": result.open_loop}, target=problem.target, path=out / "open-loop.png",
                            title=f"{spec.figure or spec.name}: MPC vs the open-loop plan on the plant")
    progress.end()
    return summary, result


# --------------------------------------------------------------------------- named closed-loop comparisons

def mismatched(doc: dict, factor: float = MISMATCH) -> dict:
    """``[plant]`` with the evaders' friction ``factor`` times the model's (and nothing else different)."""
    fr = doc.get("model", {}).get("friction", 2.0)
    evaders = fr["evaders"] if isinstance(fr, dict) else fr
    drivers = fr["drivers"] if isinstance(fr, dict) else fr
    scale = (lambda v: [factor * x for x in v]) if isinstance(evaders, list) else (lambda v: factor * v)
    return {"friction": {"drivers": drivers, "evaders": scale(evaders)}}


def comparison(name: str):
    """``(spec of the MPC run, what it is compared with, the feedback schedule table or None)`` of a named comparison."""
    c = COMPARISONS[name]
    doc = catalog.get(c.base).to_dict()
    feedback = doc.pop("schedule", None)
    doc["name"], doc["figure"] = name, name
    doc["description"] = c.description
    doc.setdefault("objective", {})
    doc["plant"], doc["mpc"] = mismatched(doc), dict(c.mpc)
    doc["method"] = doc.get("method", {}) | c.method
    if feedback is not None:  # the law steers by a guidance OCP's weights: the problem's objective, its t_f free
        doc["horizon"] = doc.get("horizon") or {"final_time": "free", "bounds": [0.5, 30.0]}
        # The first plan starts from the law it is compared with (a herd's constant-control fit is far from any optimum).
        doc["warm_start"] = {"kind": "feedback", "gain": feedback["gain"], **({"release": feedback["release"]} if "release" in feedback else {})}
    return from_dict(doc, source=f"<comparison {name}>"), c.against, feedback


def _feedback_on_plant(spec, feedback: dict):
    """The feedback law of ``feedback`` (a [schedule] table) run on the plant (its frictions and kernels) until its arrival
    (or the end of its schedule), the problem's cost integrand integrated along: ``(trajectory, closest approach)``."""
    from models import FeedbackSchedule, HerdingFeedback, run_to_arrival
    from ocp.costs import pricing

    plant = spec.plant()
    if plant.noisy:
        raise BadInput("the feedback laws run continuously on the plant; a plant with noise needs a sampled law, which gbr does not have: "
                       "drop plant.acceleration_noise and plant.measurement_noise")
    problem = spec.problem()
    rel = feedback.get("release")
    law = HerdingFeedback(tuple(problem.target), feedback["gain"], None if rel is None else tuple(rel), problem.controls.pursuit[1])
    T = feedback["final_time"]
    return run_to_arrival(plant.model, problem.x0, FeedbackSchedule(law), T, problem.target, problem.reach_tolerance, int(50 * T) + 1,
                          quadrature=pricing(problem).integrand)


COMPARE_COLUMNS = ["variant", "J", "terminal", "running", "time", "evaders", "state", "final_time", "time_to_target", "max_herd_radius", "miss",
                   "failed_steps", "step_solve_median_s", "step_solve_max_s", "largest_violation"]


def compare_closed_loop(name: str, args, out: Path) -> dict:
    """A named comparison: both runs on the same mismatched plant, comparison.csv/.json, comparison.png; returns the JSON
    (its ``columns`` are the table's, which ``gbr compare`` prints)."""
    from ocp.costs import price_run
    from ocp.mpc import time_to_target
    from models import miss

    from .progress import Progress

    spec, against, feedback = comparison(name)
    progress = Progress(getattr(args, "quiet", False), False)
    say = (lambda text: None) if getattr(args, "quiet", False) else (lambda text: print(text, flush=True))
    say(f"{name}: MPC on the plant ({spec.size}, {spec.kind}) ...")
    summary, result = run_mpc_spec(spec, args, out / "mpc", progress)
    problem = spec.problem()
    rows = [_mpc_row("MPC", summary)]
    trajs = {"MPC": result.trajectory}
    if against == "open loop":
        rows.insert(0, _mpc_row("open loop", summary["open_loop"]))
        trajs = {"open loop": result.open_loop, **trajs}
    else:
        say(f"{name}: the feedback law on the plant ...")
        # The law judged as gbr compare judges it: the problem's cost of its run to its arrival (the barycenter's first pass).
        stop, _ = _feedback_on_plant(spec, feedback)
        cost = price_run(problem, stop)
        evaders = stop.layout.evader_positions(stop.final_state)
        rows.insert(0, {"variant": "feedback", "J": cost["total"], "terminal": cost["terminal"], "running": cost["running"], "time": cost["time"],
                        "evaders": None, "state": None, "final_time": stop.final_time,
                        "time_to_target": time_to_target(stop, problem.target, problem.reach_tolerance),
                        "max_herd_radius": float(np.max(stop.herd_radius())), "miss": miss(evaders, problem.target),
                        "failed_steps": None, "step_solve_median_s": None, "step_solve_max_s": None, "largest_violation": None})
        trajs = {"feedback": stop, **trajs}
    data = {"scenario": name, "against": against, "plant": summary["plant"], "mpc": summary["mpc"], "columns": COMPARE_COLUMNS, "variants": rows}
    write_comparison(out, data, COMPARE_COLUMNS, trajs, problem.target, plot=not getattr(args, "no_plot", False))
    return data


def _mpc_row(label, s) -> dict:
    cost = s["cost"]
    steps = s.get("step_solve_seconds") or {}
    return {"variant": label, "J": cost["total"], "terminal": cost.get("terminal"), "running": cost.get("running"), "time": cost.get("time"),
            "evaders": cost.get("evaders"), "state": cost.get("state"), "final_time": s["final_time"], "time_to_target": s["time_to_target"],
            "max_herd_radius": s["max_herd_radius"], "miss": s["miss"], "failed_steps": s.get("failed_steps"),
            "step_solve_median_s": steps.get("median"), "step_solve_max_s": steps.get("max"),
            "largest_violation": max((c["largest"] for c in s.get("constraints", {}).values()), default=None)}
