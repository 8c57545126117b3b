"""results/README.md, assembled from what ``gbr reproduce`` (and ``gbr bench``, ``gbr sweep``) left in the results folder.

Its sections, in order: the paper's numbers beside ours, every experiment, the local optima of the multi-started
experiments and the notes (:mod:`problems.app.results_notes`), herding in a world (the scenarios with a ``[world]``, their
constraints and notes), all from each experiment's summary.json; the timings
and the scale study (bench.json, scaling.json); the seed studies, fixed-time and t_f-bound sweeps (their
``sweeps/<name>/table.csv``); the closed-loop comparisons and each optimum against a feedback law (their comparison.json).  Only what is there is written:
a section whose files are missing is left out.  Nothing here runs a solve.
"""

from __future__ import annotations

import json
from pathlib import Path

from ocp.solution import near_bound

from .. import catalog
from ..catalog import PAPER_NUMBERS
from .results_notes import note, with_readings

__all__ = ["text", "read_summaries", "local_optima", "world", "timings", "seed_studies", "fixed_time_sweep", "bound_sweep", "closed_loop", "held"]


def text(out: Path, summaries: dict) -> str:
    """results/README.md's text for the results folder ``out`` and the experiments' ``summaries`` (alias -> summary.json)."""
    return (_experiments(summaries, PAPER_NUMBERS) + world(summaries) + timings(out) + seed_studies(out) + fixed_time_sweep(out)
            + bound_sweep(out) + closed_loop(out) + held(out))


def _experiments(summaries: dict, paper: dict) -> str:
    """The sections read from the summaries: the paper's numbers beside ours, every experiment, the local optima, the notes."""
    order = [a for a in catalog.aliases() if a in summaries]
    lines = [
        "# Results: the paper's experiments reproduced by gbr",
        "",
        "Written by `gbr reproduce` (regenerate with `gbr reproduce --out results`). One folder per experiment with",
        "`trajectory.csv`, `summary.json` and PNG figures; `fig2/` holds the kernels. Every optimum was re-simulated",
        "by CVODES from its piecewise-constant controls: the gap is `verification.max_position_error`.",
        "",
        "## The paper's numbers beside ours",
        "",
        "| experiment | quantity | paper | gbr (its solution) | gbr (its controls re-simulated) | gap (re-simulated) | verified |",
        "|---|---|---|---|---|---|---|",
    ]
    for alias in order:
        s = summaries[alias]
        for key, value in paper.get(alias, {}).items():
            ours, again = _ours(s, key), _resimulated(s, key)
            gap = "–" if again is None else f"{100 * (again - value) / value:+.2f} %"
            lines.append(f"| {alias} | {key} | {value:g} | {_fmt(ours)} | {_fmt(again)} | {gap} | {_verified(s)} |")
    lines += [
        "",
        "A solution's own numbers are its transcription's; the re-simulated ones are what its piecewise-constant",
        "controls do when CVODES simulates them from x0 (`verification.resimulated`): the numbers gbr stands by.",
        "They differ noticeably only where the solve is not verified (**NO**); elsewhere by no more than the verification",
        "tolerance allows. The gap is the re-simulated number's.",
        "",
        "`final_time` is the paper's control time t_f; `running_unweighted` its running cost (1/M) Σ∫κc² dt; `final_error` its",
        "final position error, read as (1/N) Σ|u_ei(t_f) − u_f|² (the squared distance: Figure 11's pair fits it, see fig11);",
        "`miss` is the largest evader distance to the target at t_f. fig13-sum sums the drivers' cost terms",
        "instead of averaging them. For fig16a the paper's numbers are compared with the feedback run's",
        "closest approach (time, ∫κc² up to then).",
        "",
        "The re-simulation gap is the largest position gap between a solution and one CVODES simulation of its controls",
        "from x0; the local gap simulates every interval from the solution's own state at its start (the",
        "transcription's error alone). They differ when the optimal trajectory is unstable (fig12). A solve is",
        "verified when its re-simulation gap is at most its `verify_tolerance` (1e-3 by default); **NO** marks a",
        "converged solve whose controls do not reproduce it, whose numbers are the transcription's, not the controls'.",
        "",
        "## Every experiment",
        "",
        "| experiment | size | kind | status | verified | J | J re-simulated | t_f | running (unweighted) | miss | miss re-simulated | final error | final error re-simulated | iterations | seconds | re-simulation gap | local gap |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for alias in order:
        s = summaries[alias]
        J = s.get("cost", {}).get("total") if isinstance(s.get("cost"), dict) else None
        secs = sum(s.get("seconds", {}).values()) if isinstance(s.get("seconds"), dict) else None
        verification = s.get("verification") if isinstance(s.get("verification"), dict) else {}
        gap, local = verification.get("max_position_error"), verification.get("max_interval_error")
        again = verification.get("resimulated") or {}
        J_again = (again.get("cost") or {}).get("total")
        lines.append(
            f"| {alias} | {s.get('size', '–')} | {s.get('kind', '–')} | {s.get('status')} | {_verified(s)} | {_fmt(J)} | {_fmt(J_again)} | {_fmt(s.get('final_time'))} | "
            f"{_fmt(s.get('running_unweighted'))} | {_fmt(s.get('miss'))} | {_fmt(again.get('miss'))} | {_fmt(s.get('final_error'))} | {_fmt(again.get('final_error'))} | "
            f"{_fmt(s.get('iterations'))} | {_fmt(secs)} | {_fmt(gap)} | {_fmt(local)} |"
        )
    missing = [a for a in catalog.aliases() if a not in summaries]
    if missing:
        lines += ["", f"Not in this run (no results folder yet): {', '.join(missing)}."]
    lines += ["", *local_optima(summaries), "## Where we differ from the paper, and why", ""]
    read, notes = with_readings(summaries), catalog.notes()
    for alias in order:
        if alias in notes and alias not in _in_a_world(summaries):
            lines += [f"**{alias}.** {note(alias, read, notes)}", ""]
    return "\n".join(lines) + "\n"


def _in_a_world(summaries: dict) -> list[str]:
    """The experiments with a ``[world]`` (obstacles, fences, a pen, a herd radius), in the catalogue's order: beyond the paper."""
    return [a for a in catalog.aliases() if isinstance(summaries.get(a, {}).get("world"), dict)]


def world(summaries: dict) -> str:
    """The section on herding in a world: each scenario's solve and each of its constraints on the re-simulation, then its note."""
    names = _in_a_world(summaries)
    if not names:
        return ""
    lines = ["## Herding in a world (beyond the paper)", "",
             "Each constraint's largest value is read on the CVODES re-simulation of the controls, at 32 rows per control",
             "interval (> 0: violated; the solve is verified only when every one is within `verify_tolerance`); its multiplier",
             "is the largest at the solution (> 0: the constraint is active, and removing it changes the optimum).", "",
             "| scenario | size | status | verified | J | J re-simulated | t_f | miss re-simulated | iterations | seconds | constraint: largest value (multiplier) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for alias in names:
        s = summaries[alias]
        check = s.get("verification") if isinstance(s.get("verification"), dict) else {}
        again = check.get("resimulated") or {}
        secs = sum(s.get("seconds", {}).values()) if isinstance(s.get("seconds"), dict) else None
        held = "; ".join(f"{name}: {c['largest']:.2g} ({_fmt(c.get('multiplier'))})" for name, c in sorted(check.get("constraints", {}).items())) or "–"
        lines.append(f"| {alias} | {s.get('size', '–')} | {s.get('status')} | {_verified(s)} | {_fmt((s.get('cost') or {}).get('total'))} | "
                     f"{_fmt((again.get('cost') or {}).get('total'))} | {_fmt(s.get('final_time'))} | {_fmt(again.get('miss'))} | "
                     f"{_fmt(s.get('iterations'))} | {_fmt(secs)} | {held} |")
    lines.append("")
    read, notes = with_readings(summaries), catalog.notes()
    lines += [line for alias in names if alias in notes for line in (f"**{alias}.** {note(alias, read, notes)}", "")]
    return "\n".join(lines) + "\n"


def held(out: Path) -> str:
    """Each optimum against its counterpart's feedback law (``gbr compare fig19-optimal``), from its comparison.json."""
    lines = []
    for name in catalog.HELD:
        path = out / name / "comparison.json"
        if not path.is_file():
            continue
        data = json.loads(path.read_text())
        if not lines:
            lines += ["## An optimum against a feedback law on the same set-up (`gbr compare fig19-optimal`)", "",
                      "Time to target: the first time the barycenter is within the reach tolerance; the herd radius: the largest",
                      "max_i |u_ei − u_ec| along the run (the optimum's by its controls re-simulated).", "",
                      "| comparison | run | status | J | t_f | time to target | largest herd radius | miss | iterations | seconds |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
        for r in data["variants"]:
            lines.append(f"| {name} | {r['variant']} | {r['status']} | {_fmt(r['J'])} | {_fmt(r['final_time'])} | {_fmt(r['time_to_target'])} | "
                         f"{_fmt(r['max_herd_radius'])} | {_fmt(r['miss'])} | {_fmt(r['iterations'])} | {_fmt(r['seconds'])} |")
    return "\n".join(lines + [""]) + "\n" if lines else ""


def _ours(summary: dict, key: str):
    if key in ("t_off", "kappa_c") and "fit" in summary:
        return summary["fit"].get(key)
    if summary.get("kind") == "feedback" and "closest_approach" in summary:
        ca = summary["closest_approach"]
        return {"final_time": ca["time"], "running_unweighted": ca["running_unweighted"]}.get(key, summary.get(key))
    if key == "final_time" and "fit" in summary:
        return summary["fit"].get("final_time", summary.get("final_time"))
    return summary.get(key)


def _resimulated(summary: dict, key: str):
    """The number as the re-simulated controls give it (``verification.resimulated``); a simulation's own
    numbers are already those of its controls, and t_f and the running cost depend on the controls alone."""
    again = (summary.get("verification") or {}).get("resimulated") if isinstance(summary.get("verification"), dict) else None
    if again is None or key not in ("final_error", "miss"):
        return _ours(summary, key)
    return again.get(key)


def _verified(s: dict) -> str:
    """A solve's verdict for the table: yes, **NO** (converged, yet its controls do not reproduce it), – (no solve)."""
    if "verified" not in s:
        return "–"
    return "yes" if s["verified"] else "**NO**"


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def local_optima(summaries: dict) -> list[str]:
    """The spread of local optima of each multi-started experiment: what every start reached."""
    lines = []
    for alias in [a for a in catalog.aliases() if a in summaries]:
        w = summaries[alias].get("warm_start") or {}
        if w.get("kind") != "multi-start" or "starts" not in w:
            continue
        runs = w["starts"]
        # each optimum once (6 digits), marked * when no start that reached it is verified
        reached = {}
        for r in runs:
            if r.get("success") and r.get("J") is not None:
                key = float(f"{r['J']:.6g}")
                reached[key] = reached.get(key, False) or bool(r.get("verified", True))
        found = [f"{j:g}" + ("" if ok else "*") for j, ok in sorted(reached.items())]
        chosen = w.get("chosen")
        kind = (runs[chosen].get("start") or {}).get("kind", "?") if chosen is not None else "–"
        # a start that raised (mostly a guess that cannot be made: an off-bang-off fit with more turns than the bounds
        # allow) is an error, not IPOPT failing to converge
        errors = sum(1 for r in runs if str(r.get("status", "")).startswith("error:"))
        failed = sum(1 for r in runs if not r.get("success")) - errors
        best = _fmt(runs[chosen].get("J")) if chosen is not None else "–"  # the choice rule's: verified optima first
        lines.append(f"| {alias} | {len(runs)} | {errors} | {failed} | {', '.join(found) or '–'} | {best} | "
                     f"{chosen if chosen is not None else '–'} ({kind}) |")
    if not lines:
        return []
    return ["## Local optima: the guidance experiments of one or two evaders and the one-evader stabilisations from several starts", "",
            "`gbr reproduce` solves each of them from gbr's default starts and its own warm start in turn",
            "(`warm_start.kind = \"multi-start\"`, docs/outputs.md) and keeps the best verified one; the optima the starts reached",
            "(* : converged, but no start that reached it is verified: its controls do not reproduce it):", "",
            "| experiment | starts | errors | not converged | J of the optima reached | best | chosen start |", "|---|---|---|---|---|---|---|",
            *lines, ""]


def timings(out: Path) -> str:
    """The benchmark and scale-study sections, from bench.json and scaling.json when they are there."""
    lines = []
    bench = out / "bench.json"
    if bench.is_file():
        data = json.loads(bench.read_text())
        lines += ["## Timings (`gbr bench`, 2 cores; each solve in its own process)", "",
                  "| problem | transcription | build + warm start + solve [s] | target [s] | met | iterations | peak memory [GB] | status | runs |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for row in data.get("guidance", []) + data.get("stabilization", []) + data.get("world", []):
            if "error" in row:
                lines.append(f"| {row['problem']} | {row.get('transcription', '')} | error: {row['error']} | | | | | | |")
                continue
            lines.append(f"| {row['problem']} | {row['transcription']} | {row['total_s']:.2f} | {_fmt(row.get('target_s'))} | "
                         f"{'–' if row.get('target_s') is None else ('yes' if row.get('met') else 'no')} | {row['iterations']} | {row['peak_gb']:.2f} | {row['status']} | {row['runs']} |")
        lines.append("")
        if data.get("mpc"):
            lines += ["MPC (`gbr bench`'s `mpc` rows: the closed loop of `ocp.mpc`, no mismatch; one IPOPT solve per step):", "",
                      "| problem | step [s] | intervals | steps | step solve median [s] | max [s] | target median [s] | met | failed steps |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for row in data["mpc"]:
                if "error" in row:
                    lines.append(f"| {row['problem']} | error: {row['error']} | | | | | | | |")
                    continue
                lines.append(f"| {row['problem']} | {row['step']:g} | {_fmt(row.get('intervals'))} | {row['steps']} | {row['median_s']:.3f} | {row['max_s']:.3f} | "
                             f"{row['target_s']:g} | {'yes' if row['met'] else 'no'} | {row['failed_steps']} |")
            lines.append("")
    scaling = out / "scaling.json"
    if scaling.is_file():
        study = json.loads(scaling.read_text())
        lines += ["## Scale study (`gbr bench --scale`): Figure 14's set-up with N evaders", "",
                  "The herd is the plain seeded uniform draw (no minimum separation: 128 evaders cannot keep fig14's 0.04 apart in",
                  "the square), so its N = 16 row is not fig14's herd.", "",
                  "![scaling](scaling.png)", "",
                  "| method | N | variables | status | iterations | total [s] | s / iteration | peak memory [GB] | J | miss | local gap | measured (UTC) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in study["rows"]:
            method = r.get("transcription", "collocation")  # rows from before issue 18 are collocation's
            if "error" in r:
                lines.append(f"| {method} | {r['N']} | | error: {r['error']} | | | | | | | | |")
                continue
            lines.append(f"| {method} | {r['N']} | {r['n_variables']} | {r['status']} | {r['iterations']} | {r['total_s']:.1f} | "
                         f"{r['seconds_per_iteration']:.2f} | {r['peak_gb']:.2f} | {r['J']:.4f} | {r['miss']:.4f} | {r['max_interval_error']:.1e} | "
                         f"{r.get('measured', '–')}{_run_note(r)} |")
        exps = [f"{name} N^{study[key]:.2f}" for key, name in (("time_exponent", "total time"), ("iteration_time_exponent", "time per iteration"),
                                                               ("memory_exponent", "peak memory")) if key in study]
        if exps:
            lines += ["", "Fitted over the converged sizes: " + ", ".join(exps) + "."]
        t = study["target"]
        verdicts = [f"{name} {'met' if e['target_met'] else 'NOT met'}" for name, e in study.get("methods", {}).items() if "target_met" in e]
        if not verdicts and "target_met" in study:  # a study from before the methods were split
            verdicts = ["met" if study["target_met"] else "NOT met"]
        if verdicts:
            lines += ["", f"Target (N = {t['N']}: converged, verified, <= {t['seconds']:.0f} s and <= {t['peak_gb']:.0f} GB): " + "; ".join(verdicts) + "."]
        lines.append("")
    return "\n".join(lines) + ("\n" if lines else "")


def _run_note(row: dict) -> str:
    """A run stopped by its wall-clock limit says which limit; a row's ``note`` (conditions of the run, added by hand) follows."""
    out = f" (stopped at the {row['wall_limit_s']:.0f}-s limit)" if row.get("status") == "Maximum_WallTime_Exceeded" and "wall_limit_s" in row else ""
    return out + (f"; {row['note']}" if row.get("note") else "")


# The paper's reading of Figures 18 and 19: when the herd radius first passes 0.3 (Section 5).
SEED_STUDY_PAPER = {f"{alias}-seeds": t for alias, t in catalog.PAPER_RADIUS_FIRST_PASS.items()}


def _quartiles(values) -> str:
    import statistics

    if len(values) < 4:
        return ", ".join(f"{v:.4g}" for v in values) or "–"
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return f"{q2:.4g} [{q1:.4g}, {q3:.4g}]"


def seed_studies(out: Path) -> str:
    """The seed sweeps (`gbr sweep fig14-seeds`, `fig18-seeds`, `fig19-seeds`) from their table.csv: medians and quartiles."""
    lines = []
    for name, column, what in (("fig18-seeds", "t_radius_exceeds", "first time the herd radius passes 0.3"),
                               ("fig19-seeds", "t_radius_exceeds", "first time the herd radius passes 0.3"),
                               ("fig14-seeds", "J", "J")):
        rows = _sweep_table(out, name)
        if rows is None:
            continue
        done = [r for r in rows if r.get("status") == "done"]
        values = [float(r[column]) for r in done if r.get(column) not in (None, "")]
        paper = SEED_STUDY_PAPER.get(name)
        lines.append(f"| {name} | {len(done)} of {len(rows)} | {what} | {len(values)} | {_quartiles(values)} | {'–' if paper is None else f'≈ {paper:g}'} |")
    if not lines:
        return ""
    return "\n".join(["## Seed studies (`gbr sweep`; the herd uniform in [-0.2, 0.2]^2, at least 0.04 apart)", "",
                      "| sweep | points done | quantity | points with a value | median [quartiles] | paper |", "|---|---|---|---|---|---|",
                      *lines, "", "A point without a value: the radius never passed 0.3 before the run ended (its arrival or t = 25).", ""]) + "\n"


def fixed_time_sweep(out: Path, name: str = "fig10b-tf") -> str:
    """fig10b at fixed final times (`gbr sweep fig10b-tf`), from its table.csv: the least J at each t_f."""
    rows = _sweep_table(out, name)
    if rows is None:
        return ""
    rows.sort(key=lambda r: float(r["horizon.final_time"]))
    lines = ["## fig10b at fixed final times (`gbr sweep fig10b-tf`)", "",
             "Each point solves fig10b with t_f fixed (its catalogue warm start at that t_f); J includes the price of time 0.1 t_f.", "",
             "| t_f | status | J | miss | verified |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {float(r['horizon.final_time']):g} | {r['status']} | {_fmt(_float(r.get('J')))} | {_fmt(_float(r.get('miss')))} | "
                     f"{r.get('verified') or '–'} |")
    done = [r for r in rows if r["status"] == "done" and _float(r.get("J")) is not None]
    if done:
        best = min(done, key=lambda r: float(r["J"]))
        lines += ["", f"The least J on the grid: {float(best['J']):.5g} at t_f = {float(best['horizon.final_time']):g}."]
    return "\n".join(lines + [""]) + "\n"


def bound_sweep(out: Path, name: str = "tf-bound") -> str:
    """The delta_2 = 0 experiments against the upper bound of their free t_f (`gbr sweep tf-bound`), from each part's table.csv."""
    from ..sweeps import TF_BOUND_EXPERIMENTS

    lines = []
    for alias in TF_BOUND_EXPERIMENTS:
        for r in sorted(_sweep_table(out, name, alias) or [], key=lambda r: float(r["horizon.bounds.1"])):
            bound, tf = float(r["horizon.bounds.1"]), _float(r.get("final_time"))
            at = "–" if tf is None else ("yes" if near_bound(bound - tf, bound) else "no")
            lines.append(f"| {alias} | {bound:g} | {_fmt(tf)} | {at} | {_fmt(_float(r.get('running_unweighted')))} | {r['status']} |")
    if not lines:
        return ""
    return "\n".join(["## Free final time against its upper bound (`gbr sweep tf-bound`)", "",
                      "With delta_2 = 0 the final time has no price: each experiment solved from its catalogue warm start (one start,",
                      "not the multi-start) with the upper bound of t_f at each value; at the bound: t_f ends there (within the tolerance",
                      "of summary.json's active_bounds). The running cost is the paper's (1/M) sum_j int kappa_c_j^2. With one start a",
                      "point may stop at a worse local optimum than the multi-started experiments (compare fig8a at bound 12 with",
                      "fig8a-tf, whose t_f is fixed below it).", "",
                      "| experiment | upper bound | t_f | at the bound | running (unweighted) | status |", "|---|---|---|---|---|---|",
                      *lines, ""]) + "\n"


def _sweep_table(out: Path, *parts: str) -> list[dict] | None:
    """The rows of a sweep's table.csv (``out/sweeps/<name>[/<part>]``), or None when that sweep has not run there."""
    import csv

    table = out.joinpath("sweeps", *parts, "table.csv")
    if not table.is_file():
        return None
    with table.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def closed_loop(out: Path) -> str:
    """The closed-loop section of results/README.md, from each comparison's comparison.json."""
    lines = []
    for name in catalog.COMPARISONS:
        path = out / name / "comparison.json"
        if not path.is_file():
            continue
        data = json.loads(path.read_text())
        if not lines:
            lines += ["## Closed loop: open loop and feedback laws against MPC on a mismatched plant (`gbr compare NAME-mpc`)", "",
                      "Every run acts on the same plant, whose evaders have 1 % more friction than the model the plans are made with.",
                      "J is the problem's cost of the plant's trajectory (a feedback law's at its closest approach, as `gbr compare --feedback`",
                      "judges it); time to target: the first time the evaders' barycenter is within the reach tolerance; herd radius: the",
                      "largest max_i |u_ei − u_ec| of the run; step solve: the median and largest IPOPT time of one MPC step.", "",
                      "| comparison | run | J | t_end | time to target | largest herd radius | final miss | failed steps | step solve median / max [s] | largest constraint value |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
        for r in data["variants"]:
            steps = "–" if r.get("step_solve_median_s") is None else f"{r['step_solve_median_s']:.3f} / {r['step_solve_max_s']:.3f}"
            lines.append(f"| {name} | {r['variant']} | {_fmt(r['J'])} | {_fmt(r['final_time'])} | {_fmt(r['time_to_target'])} | "
                         f"{_fmt(r['max_herd_radius'])} | {_fmt(r['miss'])} | {_fmt(r.get('failed_steps'))} | {steps} | {_fmt(r.get('largest_violation'))} |")
    return "\n".join(lines + [""]) + "\n" if lines else ""


def read_summaries(out: Path) -> dict:
    """Every experiment's summary.json in the results folder ``out`` (``out/<alias>/summary.json``; an unreadable one is skipped),
    with the readings study written beside it (``readings.json``, e.g. fig19's) under ``study``."""
    found = {}
    for path in sorted(out.glob("*/summary.json")):
        try:
            found[path.parent.name] = json.loads(path.read_text())
            study = path.parent / "readings.json"
            if study.is_file():
                found[path.parent.name]["study"] = json.loads(study.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    return found
