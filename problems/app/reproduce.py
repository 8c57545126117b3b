"""``gbr reproduce``: every experiment of the paper into ``results/<alias>/`` and ``results/README.md``.

The table in results/README.md puts each number the paper reports beside
ours, with the relative gap; a paragraph per disagreement says why.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

from models.trajectory import atomic_write_text
from ocp.solution import near_bound

from .. import catalog
from ..catalog import PAPER_NUMBERS
from .errors import BadInput
from .output import write_json
from .progress import Items
from ..tomlfile import from_dict
from .runner import run_solve
from .mpc import COMPARISONS
from .staging import staged

# The named closed-loop comparisons, run after the experiments.
CLOSED_LOOP = tuple(COMPARISONS)

__all__ = ["reproduce", "NOTES"]

# Why a number differs from the paper (docs/model.md, The paper's inconsistencies, and what our runs show).
NOTES = {
    "fig3": "The paper fitted t_off and t_f with fmincon on 1000 time steps; we fit the same two numbers (scan, then IPOPT on an RK4 roll-out) and simulate with CVODES. The small gap is the paper's rounding and its coarser integration.",
    "fig5": "The caption's pair (kappa_c = 1.5662, t_f = 5.1727) does not reach (-1, 1) with the paper's kernels: simulated with them (fig5-caption) the evader ends at ({fig5-caption.evaders_final.0.0:.2f}, {fig5-caption.evaders_final.0.1:.2f}); it belongs to the escobedo-2016 kernels (see fig5-escobedo). With the paper's kernels the constant control that reaches the target is kappa_c = {fig5.fit.kappa_c:.4f}, t_f = {fig5.fit.final_time:.4g}, which matches the paper's text (running cost 7.0682, t_f 8.5467; the table above has the gaps).",
    "fig5-caption": "The caption's pair simulated with the paper's kernels (see fig5).",
    "fig5-escobedo": "The caption's pair simulated with the escobedo-2016 kernels (as in the DyCon toolbox) lands on (-1, 1); gbr refits it.",
    "fig6": "With delta_2 = 0 the final time has no price: a longer horizon allows a smaller kappa_c, so IPOPT drives t_f to its upper bound ({fig6.final_time:.4g}, reported as an active bound) and finds running cost {fig6.running_unweighted:.4g}, below the paper's 4.8546; the free-time runs of fig6, fig8a, fig9a and fig10a are products of that bound (the tf-bound sweep below solves each for upper bounds 12 ... 24). Like for like, fig6-tf fixes t_f at the paper's 8.447: running {fig6-tf.running_unweighted:.5g}, so at the paper's own t_f gbr's optimum is cheaper than the paper's solution, which must be another, worse local optimum.",
    "fig6-tf": "fig6 with t_f fixed at the paper's 8.447 (see fig6).",
    "fig8a": "As for fig6: delta_2 = 0, so t_f runs to its upper bound ({fig8a.final_time:.4g}) with running cost {fig8a.running_unweighted:.4g}; at the paper's t_f = 10.1166 (fig8a-tf) the running cost is {fig8a-tf.running_unweighted:.5g} against the paper's 3.0268. The paper describes trajectories like the one-driver case; ours is a pincer: the drivers circle opposite ways (time-averaged kappa_c {fig8a.mean_controls.kappa_c.0:+.3f} and {fig8a.mean_controls.kappa_c.1:+.3f}; at the paper's t_f, {fig8a-tf.mean_controls.kappa_c.0:+.3f} and {fig8a-tf.mean_controls.kappa_c.1:+.3f}).",
    "fig8a-tf": "fig8a with t_f fixed at the paper's 10.1166 (see fig8a).",
    "fig8b": "gbr's best optimum (multi-start) has t_f {fig8b.final_time:.4g} (paper 6.9578) and running cost {fig8b.running_unweighted:.4g} (paper 5.6042), J = {fig8b.cost.total:.5g}. At the paper's t_f (fig8b-tf, K = 300) the least running cost gbr finds is {fig8b-tf.running_unweighted:.4g}, and on K = 100 (fig8b-tf-k100) {fig8b-tf-k100.running_unweighted:.4g}, both verified: the paper's 5.6042 is not a grid effect of our model (the local optima table lists lower optima on K = 100 that are not verified: their controls do not reproduce them). The paper's pair would cost at least {fig8b.readings.paper_cost_at_least:.5g} (delta_1 times its running cost plus delta_2 times its t_f; it does not give its terminal term), {fig8b.readings.than_ours} our J: on the printed cost the paper's pair is no better, and no start of the multi-start reaches it; it is another local optimum, or a trajectory of a slightly different model.",
    "fig8b-tf": "fig8b with t_f fixed at the paper's 6.9578, on K = 300 (see fig8b).",
    "fig8b-tf-k100": "fig8b-tf on K = 100, the grid check of fig8b-tf (see fig8b).",
    "fig9a": "The paper gives pictures only; the caption's target (0, -3) is used (its text says (-3, 0)); delta_2 = 0 lets t_f run to its bound ({fig9a.final_time:.4g}). No run at the paper's t_f: the paper prints none for fig9a and fig10a, and the figures of its source are empty placeholders, so there is nothing to read it from. The paper says all pursuit controls are 1; ours (driver 1, driver 2) are at 1 for {fig9a.readings.pursuit_on_0_3.0:.0%} and {fig9a.readings.pursuit_on_0_3.1:.0%} of [0, 3] and for {fig9a.readings.pursuit_on.0:.0%} and {fig9a.readings.pursuit_on.1:.0%} of [0, t_f]: with running cost only, slack pursuit is free.",
    "fig10a": "Pictures only in the paper; the caption's target (2, 0) is used (its text says (0, 0)). delta_2 = 0, so t_f runs to its bound ({fig10a.final_time:.4g}); as for fig9a, the paper prints no t_f to fix. The warm start is a mirrored constant control (kappa_c = -c for the upper driver, +c for the lower, c and t_f fitted): pure pursuit (kappa_c = 0) puts the drivers between the evaders and splits the herd, a common kappa_c turns both drivers the same way. The evaders, which start 1.0 apart, close in on each other on the way (a bounce against the 1/r^3 short-range repulsion, then they settle near the flocking distance), which makes IPOPT's first steps with its default theta_max_fact = 1e4 multiply the infeasibility and wander (results/tuning.md, theta_max_fact: both transcriptions stop at the wall-clock limit); gbr's guidance default theta_max_fact = 1 and the objective scaling of running-cost problems (x 100) make it converge (results/tuning.md has both settings' iterations), J = {fig10a.cost.total:.5g}. The two evaders end {fig10a.readings.evader_separation:.3g} apart, so the miss, the larger of their distances to the target ({fig10a.miss:.3g}), cannot go below half that (reached at the 0.05 tolerance).",
    "fig10b": "Pictures only in the paper. Warm start and solver defaults as for fig10a. gbr reproduce solves it from every default start and the mirrored one (the local optima table above): J = {fig10b.cost.total:.5g} at t_f = {fig10b.final_time:.4g} (the price of time, delta_2 = 0.1, is large next to the terminal miss: the optimum stops the herd short, miss {fig10b.miss:.3g}, reached = {fig10b.reached}). An earlier gbr once reported J = 0.7953 (t_f 5.61) from pure pursuit with IPOPT's default theta_max_fact = 1e4, not stored; today that setting does not converge on fig10b in either transcription (results/tuning.md, theta_max_fact), and the pure-pursuit start with gbr's defaults reaches the optimum above. With t_f fixed at 4.5, 5, ..., 10 (the fig10b-tf sweep below), no t_f near 5.61 comes close to 0.80: a herd 4 from the target cannot get there in that time. The price of time alone is 0.1 t_f, so J <= 0.80 needs t_f < 8 with almost no miss and running cost, and every point of the sweep below t_f = 8 costs more than 1. The target J <= 0.80 is not met: {fig10b.cost.total:.5g} is the best optimum gbr finds.",
    "fig11": "The paper's \"final position error\" is read as (1/N) sum_i |u_ei(t_f) - u_f|^2 (our `final_error`, the terminal term of OCP0) and its running cost as (1/M) sum int kappa_c^2, the cost being the integral one of Section 4.2 (velocities in the delta_3 terms). With one driver nothing else can differ, and our optimum (second-order Radau, K = 200) is close to the paper's solution: final error {fig11.final_error:.4g} against 0.12362, running cost {fig11.running_unweighted:.4g} against 229.0; read as a distance the final error would be {fig11.miss:.3g} (the miss). The best of the starts of the local optima table (constants kappa_c = 0, +-0.5, 1, the fit, the feedback law with gains 1 and 3) is J = {fig11.cost.total:.5g}; on K = 400 (fig11-k400) the pair is {fig11-k400.final_error:.4g}, {fig11-k400.running_unweighted:.4g}. The paper's driver stops tracking from t = 9 to 15; ours has kappa_p = 0 from t = {fig11.readings.longest_release.0:.3g} to {fig11.readings.longest_release.1:.3g} (its longest arc without pursuit; pursuit below 1 until near t_f after it).",
    "fig12": "Read as for fig11. The transcription's solution is far cheaper than the paper's (running {fig12.running_unweighted:.4g} against 187.7, final error {fig12.final_error:.1g} against 0.0134): the two drivers settle symmetrically on either side of the target and pin the evader there with kappa_c = 0 (no rodeo). That balance is unstable, and no open-loop plan holds it: a CVODES re-simulation of the controls from x0 drifts {fig12.verification.max_position_error:.2g} away (local gap {fig12.verification.max_interval_error:.2g}), and fig12-fine, whose local gap is {fig12-fine.verification.max_interval_error:.1g}, drifts {fig12-fine.verification.max_position_error:.2g}: the drift shrinks far less than the transcription's error, so it is the instability amplifying any error, the integrator's own included. gbr's answer for fig12 is therefore the re-simulated one, unverified: final error {fig12.verification.resimulated.final_error:.3g} and J {fig12.verification.resimulated.cost.total:.5g} (fig12-fine: {fig12-fine.verification.resimulated.final_error:.3g}, {fig12-fine.verification.resimulated.cost.total:.5g}); the closed loop (`gbr mpc`, fig12-mpc) holds the evader at the target.",
    "fig12-fine": "fig12 by multiple shooting with 16 RK4 substeps per interval (see fig12).",
    "fig13": "Read as for fig11, with the cost as the paper prints it (driver sums divided by M). Our best optimum (every start's J in the local optima table) has J = {fig13.cost.total:.5g} with final error {fig13.final_error:.2g} (paper 0.001306) and running cost {fig13.running_unweighted:.4g} (paper 13.94): a much smaller final error for twice the running cost. The paper's pair is the optimum of the cost with the driver sums not divided by M (fig13-sum: {fig13-sum.final_error:.4g} and {fig13-sum.running_unweighted:.4g}); that solution costs J = {fig13-sum.readings.printed_cost.total:.4g} under the printed cost (evaders {fig13-sum.readings.printed_cost.evaders:.4g}, state {fig13-sum.readings.printed_cost.state:.3g}, running {fig13-sum.readings.printed_cost.running:.3g}), {fig13-sum.readings.printed_cost.over_fig13:+.1%} against ours, so on the printed cost ours is no worse than the paper's.",
    "fig13-sum": "fig13 with the driver sums of the cost not divided by M (driver_terms = \"sum\": delta_1 sum_j int kappa_c_j^2 and delta_3 sum_j int |u_dj - u_f|^2 + |u_dj'|^2), K = 200. This reproduces the paper's pair: final error {fig13-sum.final_error:.4g} against 0.001306, running cost {fig13-sum.running_unweighted:.4g} against 13.94 (the best of the local optima table's starts); the pair moves with the grid by more than that gap (fig13-sum-k100: {fig13-sum-k100.final_error:.4g}, {fig13-sum-k100.running_unweighted:.4g}; fig13-sum-k400: {fig13-sum-k400.final_error:.4g}, {fig13-sum-k400.running_unweighted:.4g}). So the paper's optimiser most likely summed the drivers' terms, while the running cost it reports is their mean, (1/M) sum_j int kappa_c_j^2 (the sum would be {fig13-sum.readings.running_summed:.3g}); fig13 keeps the printed cost.",
    "fig14": "Pictures only in the paper. The herd is the seeded uniform draw in [-0.2, 0.2]^2 with evaders at least 0.04 apart (`min_separation`; the plain draw of seed 0 put two evaders much closer, and their short-range repulsion threw one out at once). Warm start: the 4 x 1 problem with the herd replaced by its barycenter, its controls simulated with the whole herd. J = {fig14.cost.total:.5g}; the miss (largest evader distance to the target, {fig14.miss:.3g}) is the herd's own spread.",
    "fig15": "Pictures only in the paper. As fig14 without flocking: J = {fig15.cost.total:.5g} (fig14: {fig14.cost.total:.5g}), miss {fig15.miss:.3g}.",
    "fig16a": "The law as printed (feedback1, gain 3) first passes within the tolerance at t = {fig16a.closest_approach.time:.4g} with int kappa_c^2 = {fig16a.closest_approach.running_unweighted:.4g}, not the paper's 7.582 / 6.0734; the run ends there (its control time). Every other reading we tried (int |kappa_c|, up to the paper's 7.582, other gains, the first entry into the tolerance) is in fig16a/readings.md: none matches both numbers.",
    "fig4": "The paper's method, and gbr's primary result: the off-bang-off chain (kappa_p = 1, kappa_c = +-1 on a fitted window of each leg), through all six waypoints with misses at most {fig4.waypoints.off-bang-off.max_miss:.2g} at t_f = {fig4.waypoints.off-bang-off.final_time:.4g} (running cost {fig4.waypoints.off-bang-off.running_unweighted:.4g}). The multi-phase OCP it warm-starts prices time and running cost (fig4-multiphase): t_f {fig4-multiphase.waypoints.multiphase.final_time:.4g}, running {fig4-multiphase.waypoints.multiphase.running_unweighted:.4g}, largest miss {fig4-multiphase.waypoints.multiphase.max_miss:.2g}. The paper gives no initial data; gbr uses simus1's.",
    "fig4-multiphase": "The multi-phase optimum through fig4's waypoints (see fig4).",
    "fig1a": "The paper gives no initial data; gbr puts the driver at (-3, 0) and five evaders on a pentagon of radius 0.1.",
    "fig17": "The paper gives no initial data for the driver; gbr puts it at (-1, -1). The herd is fig14's (uniform in [-0.2, 0.2]^2, seed 0, at least 0.04 apart). The run ends when the barycenter first passes within the tolerance of (4, 4), or at t = 25.",
}


_PLACEHOLDER = re.compile(r"\{([\w\-]+)\.([\w.\-]+)(?::([^}]+))?\}")


def _note(alias: str, summaries: dict) -> str:
    """NOTES[alias] with every ``{experiment.key.path:format}`` read from that experiment's summary.json."""
    return _note_text(NOTES[alias], summaries)


def _note_text(text: str, summaries: dict) -> str:
    """``text`` with every ``{experiment.key.path:format}`` read from ``summaries`` (a missing one says so)."""

    def value(match):
        source, path, fmt = match.group(1), match.group(2), match.group(3) or ""
        v = summaries.get(source)
        for key in path.split("."):  # a list is indexed by a number: mean_controls.kappa_c.0 is driver 1's
            v = v.get(key) if isinstance(v, dict) else v[int(key)] if isinstance(v, list) and key.isdigit() and int(key) < len(v) else None
        if v is None:
            return f"(not in this run: {source}.{path})"
        return format(v, fmt)

    return _PLACEHOLDER.sub(value, text)


def _time_at(arcs, where: str, t0: float, t1: float) -> float:
    """How long, within [t0, t1], a driver's arcs (summary.json's ``arcs``) sit at ``where``."""
    return sum(max(0.0, min(b, t1) - max(a, t0)) for a, b, w in arcs if w == where)


def _readings(summaries: dict) -> dict:
    """The numbers the notes read off the solutions beyond their summaries' own keys, computed here from them:
    fig8b's paper pair priced by the cost, fig9a's pursuit at its bound (the paper: all pursuit controls are 1), fig11's longest arc without pursuit (the
    paper: no tracking from t = 9 to 15), fig13-sum's solution priced by the printed cost (fig13's)."""
    out = {}
    s = summaries.get("fig9a", {})
    if "arcs" in s:
        tf = s["final_time"]
        out["fig9a"] = {"pursuit_on_0_3": [_time_at(a, "upper", 0.0, 3.0) / 3.0 for a in s["arcs"]["kappa_p"]],
                        "pursuit_on": [_time_at(a, "upper", 0.0, tf) / tf for a in s["arcs"]["kappa_p"]]}
    s = summaries.get("fig11", {})
    off = [[a, b] for a, b, w in s.get("arcs", {}).get("kappa_p", [[]])[0] if w == "lower"]  # kappa_p = 0: no tracking
    if off:
        out["fig11"] = {"longest_release": max(off, key=lambda r: r[1] - r[0])}
    s = summaries.get("fig10a", {})
    if len(s.get("evaders_final", [])) == 2:
        (x1, y1), (x2, y2) = s["evaders_final"]
        out["fig10a"] = {"evader_separation": ((x1 - x2) ** 2 + (y1 - y2) ** 2) ** 0.5}
    s = summaries.get("fig8b", {})
    if {"objective", "paper", "cost"} <= set(s):  # the paper's pair priced by the cost, without its (unprinted) terminal term
        o, paper = s["objective"], s["paper"]
        bound = o["delta_running"] * paper["running_unweighted"] + o["delta_time"] * paper["final_time"]
        out["fig8b"] = {"paper_cost_at_least": bound, "than_ours": "more than" if bound > s["cost"]["total"] else "less than"}
    s, printed = summaries.get("fig13-sum", {}), summaries.get("fig13", {})
    if isinstance(s.get("cost"), dict) and "size" in s:
        M = int(s["size"].split("x")[0])
        c = s["cost"]
        mean = {"evaders": c["evaders"], "running": c["running"] / M, "state": c["state"] / M}
        mean["total"] = sum(mean.values())
        if isinstance(printed.get("cost"), dict):
            mean["over_fig13"] = mean["total"] / printed["cost"]["total"] - 1.0
        out["fig13-sum"] = {"printed_cost": mean, "running_summed": M * s["running_unweighted"]}
    return out


def _with_readings(summaries: dict) -> dict:
    """The summaries, each with its ``readings`` (:func:`_readings`) where it has some: what the notes read from."""
    readings = _readings(summaries)
    return {a: s | ({"readings": readings[a]} if a in readings else {}) for a, s in summaries.items()}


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
    if _multi_starts(spec):
        spec = _multi_started(spec)
    with staged(out / alias) as stage:
        summary, _ = run_solve(spec, args, stage)
        if alias == "fig16a":  # every reading of the paper's feedback cost that was tried, beside the run
            from .feedback_readings import fig16a_readings, write_readings

            write_readings(stage, fig16a_readings(spec))
    return summary


def _multi_starts(spec) -> bool:
    """Which experiments `gbr reproduce` multi-starts: every guidance experiment and every stabilisation of one evader
    (a herd's start is a minute-long solve; its one start is the barycenter's)."""
    return spec.kind == "guidance" or (spec.kind == "stabilization" and spec.n_evaders == 1)


def _multi_started(spec):
    """An experiment solved from gbr's default starts and its own warm start, keeping the best optimum
    (:class:`ocp.multistart.MultiStartWarmStart`): `gbr solve` keeps the single catalogue start, fast; here the best counts."""
    d = spec.to_dict()
    own = d.get("warm_start")
    d["warm_start"] = {"kind": "multi-start", "starts": [own] if own else []}
    return from_dict(d)


def _optima(summaries: dict) -> list[str]:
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
    return ["## Local optima: every guidance experiment and one-evader stabilisation from several starts", "",
            "`gbr reproduce` solves each of them from gbr's default starts and its own warm start in turn",
            "(`warm_start.kind = \"multi-start\"`, docs/outputs.md) and keeps the best verified one; the optima the starts reached",
            "(* : converged, but no start that reached it is verified: its controls do not reproduce it):", "",
            "| experiment | starts | errors | not converged | J of the optima reached | best | chosen start |", "|---|---|---|---|---|---|---|",
            *lines, ""]


def _kernels_figure(out: Path) -> None:
    from models import ESCOBEDO_2016, KO_ZUAZUA_2020

    from .plots import plot_kernels

    (out / "fig2").mkdir(parents=True, exist_ok=True)
    plot_kernels(KO_ZUAZUA_2020, path=out / "fig2" / "kernels.png")
    plot_kernels([KO_ZUAZUA_2020, ESCOBEDO_2016], path=out / "fig2" / "kernels-both.png")


def check_only(only) -> None:
    """``--only``'s names must be experiments (or fig2, or a closed-loop comparison): a one-line error otherwise."""
    unknown = [a for a in only or () if a not in catalog.aliases() and a != "fig2" and a not in CLOSED_LOOP]
    if unknown:
        raise BadInput(f"--only: unknown experiment(s) {', '.join(unknown)}; `gbr list` shows the aliases")


def reproduce(out: Path, only=None, args=None) -> int:
    """Run the experiments (all, or the aliases in ``only``); write results/README.md. Exit 0, or 3 if a solve failed."""
    check_only(only)
    aliases = catalog.aliases()
    if only:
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
    for name in [c for c in CLOSED_LOOP if not only or c in only]:
        t0 = time.perf_counter()
        if not quiet:
            print(f"{name} ...", flush=True)
        try:
            _run_closed_loop(name, out, args)
        except Exception as exc:  # noqa: BLE001 - as for the experiments: say so, go on
            failed.append(name)
            print(f"{name}: error: {exc}", flush=True)
        if not quiet:
            print(f"{name} in {time.perf_counter() - t0:.1f} s", flush=True)
    merged = previous | summaries
    write_json(out / "index.json", {a: _brief(s) for a, s in merged.items()})
    atomic_write_text(out / "README.md", _readme(merged, PAPER_NUMBERS) + _studies(out) + _seed_studies(out) + _fixed_time_sweep(out)
                       + _bound_sweep(out) + _closed_loop(out))
    return 3 if failed else 0


def _run_closed_loop(name: str, out: Path, args) -> None:
    """A named closed-loop comparison (:mod:`problems.app.mpc`) into ``out/name``, replaced whole when it has finished."""
    from .mpc import compare_closed_loop

    with staged(out / name) as stage:
        compare_closed_loop(name, args, stage)


def _closed_loop(out: Path) -> str:
    """The closed-loop section of results/README.md, from each comparison's comparison.json."""
    lines = []
    for name in CLOSED_LOOP:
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
                      "| comparison | run | J | t_end | time to target | largest herd radius | final miss | failed steps | step solve median / max [s] |",
                      "|---|---|---|---|---|---|---|---|---|"]
        for r in data["variants"]:
            steps = "–" if r.get("step_solve_median_s") is None else f"{r['step_solve_median_s']:.3f} / {r['step_solve_max_s']:.3f}"
            lines.append(f"| {name} | {r['variant']} | {_fmt(r['J'])} | {_fmt(r['final_time'])} | {_fmt(r['time_to_target'])} | "
                         f"{_fmt(r['max_herd_radius'])} | {_fmt(r['miss'])} | {_fmt(r.get('failed_steps'))} | {steps} |")
    return "\n".join(lines + [""]) + "\n" if lines else ""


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


# The paper's reading of Figures 18 and 19: when the herd radius first passes 0.3 (Section 5).
SEED_STUDY_PAPER = {"fig18-seeds": 5.0, "fig19-seeds": 12.0}


def _quartiles(values) -> str:
    import statistics

    if len(values) < 4:
        return ", ".join(f"{v:.4g}" for v in values) or "–"
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return f"{q2:.4g} [{q1:.4g}, {q3:.4g}]"


def _seed_studies(out: Path) -> str:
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


def _fixed_time_sweep(out: Path, name: str = "fig10b-tf") -> str:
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


def _bound_sweep(out: Path, name: str = "tf-bound") -> str:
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


def _float(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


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
    lines += ["", *_optima(summaries), "## Where we differ from the paper, and why", ""]
    read = _with_readings(summaries)
    for alias in order:
        if alias in NOTES:
            lines += [f"**{alias}.** {_note(alias, read)}", ""]
    return "\n".join(lines) + "\n"
