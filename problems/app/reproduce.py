"""``gbr reproduce``: every experiment of the paper into ``results/<alias>/`` and ``results/README.md``.

The table in results/README.md puts each number the paper reports beside
ours, with the relative gap; a paragraph per disagreement says why.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from models.trajectory import atomic_write_text

from .. import catalog
from ..catalog import PAPER_NUMBERS
from .errors import BadInput
from .output import write_json
from .progress import Items
from .runner import run_solve
from .staging import staged

__all__ = ["reproduce", "NOTES"]

# Why a number differs from the paper (docs/model.md, The paper's inconsistencies, and what our runs show).
NOTES = {
    "fig3": "The paper fitted t_off and t_f with fmincon on 1000 time steps; we fit the same two numbers (scan, then IPOPT on an RK4 roll-out) and simulate with CVODES. The small gap is the paper's rounding and its coarser integration.",
    "fig5": "The caption's pair (kappa_c = 1.5662, t_f = 5.1727) does not reach (-1, 1) with the paper's kernels (it ends near (-0.11, 0.50)); it belongs to the escobedo-2016 kernels (see fig5-escobedo). With the paper's kernels the constant control that reaches the target is kappa_c = 0.9094, t_f = 8.555, which matches the paper's text (running cost 7.0682, t_f 8.5467) to within 0.1 %.",
    "fig5-escobedo": "The caption's pair simulated with the escobedo-2016 kernels (as in the DyCon toolbox) lands on (-1, 1); gbr refits it.",
    "fig6": "With delta_2 = 0 the final time has no price: a longer horizon allows a smaller kappa_c, so IPOPT drives t_f to its upper bound (12 here, reported as an active bound) and finds a lower running cost than the paper's 4.8546, which is a local solution near its warm start.",
    "fig8a": "As for fig6: delta_2 = 0, so t_f runs to its upper bound (15) with a far lower running cost than the paper's local solution (t_f 10.1166, running 3.0268).",
    "fig8b": "Our optimum has t_f 6.878 (paper 6.9578) and running cost 6.925 (paper 5.6042), J = 0.07580. The paper's pair would cost at least 0.07518 (it does not give its terminal term), less than ours, but it is not a trajectory of our model: with t_f fixed at 6.9578 the least running cost is 6.307 (K = 300 collocation and K = 200 multiple shooting agree, local gap 1e-9), and 6.229 with the drivers' kappa_c costs summed as in fig13-sum (fig8b with the summed cost has its free-t_f optimum at t_f 7.030, running 5.846). A K = 100 solve at that fixed t_f reaches running 5.55 only by letting a driver pass an evader between nodes (local gap 0.16): the paper's pair may come from such a coarse grid.",
    "fig9a": "The paper gives pictures only; the caption's target (0, -3) is used (its text says (-3, 0)); delta_2 = 0 lets t_f run to its bound.",
    "fig10a": "Pictures only in the paper; the caption's target (2, 0) is used (its text says (0, 0)). delta_2 = 0, so t_f runs to its bound 15. The warm start is a mirrored constant control (kappa_c = -c for the upper driver, +c for the lower, c = 0.18 and t_f = 10.85 fitted): pure pursuit (kappa_c = 0) puts the drivers between the evaders and splits the herd, a common kappa_c turns both drivers the same way. The evaders merge on the way (1.0 apart, a bounce at about 0.06 against the 1/r^3 short-range repulsion, then the flocking distance 0.1), which made IPOPT's first steps multiply the infeasibility by 1e4 and wander for hundreds of iterations into spurious optima (local gap 0.64 in an earlier run); gbr's guidance default theta_max_fact = 1 and the objective scaling of running-cost problems (x 100) make it converge in a few dozen iterations with both transcriptions, to the same J. The two evaders end 0.1 apart, so the miss cannot go below about 0.04 (reached at the 0.05 tolerance).",
    "fig10b": "Pictures only in the paper. Warm start and solver defaults as for fig10a. Both transcriptions reach J = 0.97960 at t_f = 8.173 (the price of time, delta_2 = 0.1, is large next to the terminal miss: the optimum stops the herd short, miss 0.106, reached = false at the 0.05 tolerance). An earlier run from pure pursuit with IPOPT's defaults had found a lower J = 0.7953 (t_f 5.61) after 2056 iterations; we did not find it again from the mirrored warm start, so this J is a local optimum, not the best known.",
    "fig11": "The paper's \"final position error\" is read as (1/N) sum_i |u_ei(t_f) - u_f|^2 (our `final_error`, the terminal term of OCP0) and its running cost as (1/M) sum int kappa_c^2, the cost being the integral one of Section 4.2 (velocities in the delta_3 terms). With one driver nothing else can differ, and our optimum (second-order Radau, K = 200, 72 iterations in about 2 s) is close to the paper's solution: final error 0.1267 against 0.12362 (+2.5 %), running cost 226.5 against 229.0 (-1.1 %); read as a distance the final error would be 0.356, 2.9 times the paper's. Seven different warm starts (constant kappa_c = 0, +-0.5, 1, feedback with gains 1 and 3) all end at the same J = 17.218; at K = 400 the pair is 0.1267, 227.3.",
    "fig12": "Read as for fig11. Ours is far cheaper than the paper's on both reported terms (running 64.8 against 187.7, final error 2e-14 against 0.0134): the two drivers settle symmetrically on either side of the target and pin the evader there with kappa_c = 0 (no rodeo). That balance is unstable: a CVODES re-simulation of the controls from x0 drifts away from it after t = 35 (re-simulation gap 0.22 at t_f), while each interval simulated from the solution's own state agrees with it to 3.3e-4 (the local gap). The paper's rotating drivers are a different, costlier local solution; the summed driver terms (as fig13-sum) pin the evader too (running 56.2, J 16.987, from constant kappa_c = 0, 1, 2, +-3 and feedback warm starts with gains 1 and 3 alike).",
    "fig13": "Read as for fig11, with the cost as the paper prints it (driver sums divided by M). Our optimum (20 iterations, under 3 s) has J = 23.288 with final error 8.0e-5 (paper 0.001306) and running cost 28.59 (paper 13.94): a 16 times smaller final error for twice the running cost. Six of seven warm starts (constant kappa_c = 0, +-0.5, alternating +-1, feedback with gains 1 and 3) end at this same J; the seventh (kappa_c = 1) at a worse 27.59. The paper's pair is the optimum of the cost with the driver sums not divided by M (fig13-sum: 0.001310 and 13.99); that solution costs J = 24.85 under the printed cost (evaders 18.19, state 5.26, running 1.40, integrated from its dense trajectory), 6.7 % more than ours, so on the printed cost ours is no worse than the paper's.",
    "fig13-sum": "fig13 with the driver sums of the cost not divided by M (driver_terms = \"sum\": delta_1 sum_j int kappa_c_j^2 and delta_3 sum_j int |u_dj - u_f|^2 + |u_dj'|^2), K = 200. This reproduces the paper's pair: final error 0.001310 against 0.001306 (+0.3 %), running cost 13.99 against 13.94 (+0.3 %), reached from constant kappa_c = 0, +-0.5 and 1 alike; the pair moves with the grid by more than that gap (K = 100: 0.001253, 14.24; K = 400: 0.001283, 14.11). So the paper's optimiser most likely summed the drivers' terms, while the running cost it reports is their mean, (1/M) sum_j int kappa_c_j^2 (the sum would be 56); fig13 keeps the printed cost.",
    "fig14": "Pictures only in the paper. Warm start: the 4 x 1 problem with the herd replaced by its barycenter (solved in about a second), its controls simulated with the whole herd; the seeded herd has two evaders 0.006 apart, so the first interval is graded (8 halvings) to follow their initial repulsion. The drivers surround the herd at about 0.53 from its barycenter, as in the paper's picture; the miss (largest evader distance to the target, 0.14) is the herd's own spread.",
    "fig15": "Pictures only in the paper. As fig14 without flocking: the herd does not hold together as tightly (miss 0.39) and costs more (J 24.88 against 23.35).",
    "fig16a": "The law as printed (feedback1, gain 3) gives a closest approach at t = 7.25 with int kappa_c^2 = 14.35, not the paper's 7.582 / 6.0734; we report what the law gives and did not tune it.",
    "fig1a": "The paper gives no initial data; gbr puts the driver at (-3, 0) and five evaders on a pentagon of radius 0.1.",
    "fig17": "The paper gives no initial data for the driver; gbr puts it at (-1, -1). The herd is the seeded uniform draw in [-0.2, 0.2]^2.",
}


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


def _run_one(alias: str, out: Path, args) -> dict:
    """One experiment into ``out/alias``, replaced whole when it has finished (:mod:`problems.app.staging`)."""
    spec = catalog.get(alias)
    with staged(out / alias) as stage:
        summary, _ = run_solve(spec, args, stage)
        if alias == "fig16a":  # every reading of the paper's feedback cost that was tried, beside the run
            from .feedback_readings import fig16a_readings, write_readings

            write_readings(stage, fig16a_readings(spec))
    return summary


def _kernels_figure(out: Path) -> None:
    from models import ESCOBEDO_2016, KO_ZUAZUA_2020

    from .plots import plot_kernels

    (out / "fig2").mkdir(parents=True, exist_ok=True)
    plot_kernels(KO_ZUAZUA_2020, path=out / "fig2" / "kernels.png")
    plot_kernels([KO_ZUAZUA_2020, ESCOBEDO_2016], path=out / "fig2" / "kernels-both.png")


def reproduce(out: Path, only=None, args=None) -> int:
    """Run the experiments (all, or the aliases in ``only``); write results/README.md. Exit 0, or 3 if a solve failed."""
    aliases = catalog.aliases()
    if only:
        unknown = [a for a in only if a not in aliases and a != "fig2"]
        if unknown:
            raise BadInput(f"--only: unknown experiment(s) {', '.join(unknown)}; `gbr list` shows the aliases")
        aliases = [a for a in aliases if a in only]
    out.mkdir(parents=True, exist_ok=True)
    quiet = getattr(args, "quiet", False)
    if not only or "fig2" in only:
        _kernels_figure(out)
    summaries, failed = {}, []
    previous = _previous_summaries(out)
    items = Items(len(aliases))
    for alias in aliases:
        t0 = time.perf_counter()
        if not quiet:
            print(f"{alias} ...", end=" ", flush=True)
        try:
            summary = _run_one(alias, out, args)
        except Exception as exc:  # noqa: BLE001 - one broken experiment must not hide the others
            summary = {"name": alias, "success": False, "status": f"error: {exc}"}
        summaries[alias] = summary
        if not summary.get("success", False):
            failed.append(alias)
        if not quiet:
            print(f"{summary.get('status')} in {time.perf_counter() - t0:.1f} s {items.finished()}", flush=True)
    merged = previous | summaries
    write_json(out / "index.json", {a: _brief(s) for a, s in merged.items()})
    atomic_write_text(out / "README.md", _readme(merged, PAPER_NUMBERS) + _studies(out))
    return 3 if failed else 0


def _previous_summaries(out: Path) -> dict:
    found = {}
    for path in sorted(out.glob("*/summary.json")):
        try:
            found[path.parent.name] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    return found


def _brief(s: dict) -> dict:
    keys = ("name", "kind", "size", "success", "status", "verified", "verify_tolerance", "objective", "final_time", "running_unweighted", "miss", "final_error", "reached", "iterations", "cost", "seconds", "verification", "fit", "closest_approach", "max_herd_radius", "events")
    return {k: s[k] for k in keys if k in s}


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


def _studies(out: Path) -> str:
    """The benchmark and scale-study sections, from bench.json and scaling.json when they are there."""
    import json

    lines = []
    bench = out / "bench.json"
    if bench.is_file():
        data = json.loads(bench.read_text())
        lines += ["## Timings (`gbr bench`, 2 cores; each solve in its own process)", "",
                  "| problem | transcription | build + warm start + solve [s] | target [s] | met | iterations | peak memory [GB] | status | runs |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for row in data.get("guidance", []) + data.get("stabilization", []):
            if "error" in row:
                lines.append(f"| {row['problem']} | {row.get('transcription', '')} | error: {row['error']} | | | | | | |")
                continue
            lines.append(f"| {row['problem']} | {row['transcription']} | {row['total_s']:.2f} | {_fmt(row.get('target_s'))} | "
                         f"{'–' if row.get('target_s') is None else ('yes' if row.get('met') else 'no')} | {row['iterations']} | {row['peak_gb']:.2f} | {row['status']} | {row['runs']} |")
        lines.append("")
    scaling = out / "scaling.json"
    if scaling.is_file():
        study = json.loads(scaling.read_text())
        lines += ["## Scale study (`gbr bench --scale`): Figure 14's set-up with N evaders", "",
                  "![scaling](scaling.png)", "",
                  "| N | variables | status | iterations | total [s] | s / iteration | peak memory [GB] | J | miss | local gap | measured (UTC) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in study["rows"]:
            if "error" in r:
                lines.append(f"| {r['N']} | | error: {r['error']} | | | | | | | | |")
                continue
            lines.append(f"| {r['N']} | {r['n_variables']} | {r['status']} | {r['iterations']} | {r['total_s']:.1f} | "
                         f"{r['seconds_per_iteration']:.2f} | {r['peak_gb']:.2f} | {r['J']:.4f} | {r['miss']:.4f} | {r['max_interval_error']:.1e} | "
                         f"{r.get('measured', '–')}{_run_note(r)} |")
        exps = [f"{name} N^{study[key]:.2f}" for key, name in (("time_exponent", "total time"), ("iteration_time_exponent", "time per iteration"),
                                                               ("memory_exponent", "peak memory")) if key in study]
        if exps:
            lines += ["", "Fitted over the converged sizes: " + ", ".join(exps) + "."]
        if "target_met" in study:
            t = study["target"]
            lines += ["", f"Target (N = {t['N']}: <= {t['seconds']:.0f} s and <= {t['peak_gb']:.0f} GB): {'met' if study['target_met'] else 'NOT met'}."]
        lines.append("")
    return "\n".join(lines) + ("\n" if lines else "")


def _run_note(row: dict) -> str:
    """A run stopped by its wall-clock limit says which limit; a row's ``note`` (conditions of the run, added by hand) follows."""
    out = f" (stopped at the {row['wall_limit_s']:.0f}-s limit)" if row.get("status") == "Maximum_WallTime_Exceeded" and "wall_limit_s" in row else ""
    return out + (f"; {row['note']}" if row.get("note") else "")


def _readme(summaries: dict, paper: dict) -> str:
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
        "They differ only where the solve is not verified (**NO**). The gap is the re-simulated number's.",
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
    lines += ["", "## Where we differ from the paper, and why", ""]
    for alias in order:
        if alias in NOTES:
            lines += [f"**{alias}.** {NOTES[alias]}", ""]
    return "\n".join(lines) + "\n"
