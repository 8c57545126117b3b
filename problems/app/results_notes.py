"""The notes of results/README.md: why a number differs from the paper, with the numbers read off the summaries.

The notes themselves are data, one paragraph per experiment (``problems/notes/<alias>.md``, read by
:func:`problems.catalog.notes`); a placeholder ``{experiment.key.path:format}`` in one is replaced here by that
value of ``experiment``'s summary.json, formatted (``{fig6.final_time:.4g}``; a number in the path indexes a
list: ``mean_controls.kappa_c.0`` is driver 1's).  What no summary holds as a key, the notes read from
:func:`readings`, computed from the summaries and put under each summary's ``readings``.
"""

from __future__ import annotations

import re

from .. import catalog

__all__ = ["note", "fill", "readings", "with_readings", "PLACEHOLDER"]

PLACEHOLDER = re.compile(r"\{([\w\-]+)\.([\w.\-]+)(?::([^}]+))?\}")


def note(alias: str, summaries: dict, notes: dict | None = None) -> str:
    """The note of ``alias`` (``notes``, by default the catalogue's) with its placeholders filled from ``summaries``."""
    return fill((catalog.notes() if notes is None else notes)[alias], summaries)


def fill(text: str, summaries: dict) -> str:
    """``text`` with every ``{experiment.key.path:format}`` read from ``summaries`` (a missing one says so)."""

    def value(match):
        source, path, fmt = match.group(1), match.group(2), match.group(3) or ""
        v = summaries.get(source)
        for key in path.split("."):  # a list is indexed by a number: mean_controls.kappa_c.0 is driver 1's
            v = v.get(key) if isinstance(v, dict) else v[int(key)] if isinstance(v, list) and key.isdigit() and int(key) < len(v) else None
        if v is None:
            return f"(not in this run: {source}.{path})"
        return format(v, fmt)

    return PLACEHOLDER.sub(value, text)


def _time_at(arcs, where: str, t0: float, t1: float) -> float:
    """How long, within [t0, t1], a driver's arcs (summary.json's ``arcs``) sit at ``where``."""
    return sum(max(0.0, min(b, t1) - max(a, t0)) for a, b, w in arcs if w == where)


def readings(summaries: dict) -> dict:
    """The numbers the notes read off the solutions beyond their summaries' own keys, computed here from them:
    fig8b's paper pair priced by the cost, fig9a's pursuit at its bound (the paper: all pursuit controls are 1), fig11's
    longest arc without pursuit (the paper: no tracking from t = 9 to 15), fig10a's evaders' end separation, and
    fig13-sum's solution priced by the printed cost (:func:`fig13_sum_repriced`)."""
    out = {}
    for alias, summary in summaries.items():  # how many starts a multi-started optimum is the best of
        warm = summary.get("warm_start") or {}
        if warm.get("kind") == "multi-start" and isinstance(warm.get("starts"), list):
            out.setdefault(alias, {})["starts"] = len(warm["starts"])
    s = summaries.get("fig9a", {})
    if "arcs" in s:
        tf = s["final_time"]
        out.setdefault("fig9a", {})
        out["fig9a"] |= {"pursuit_on_0_3": [_time_at(a, "upper", 0.0, 3.0) / 3.0 for a in s["arcs"]["kappa_p"]],
                        "pursuit_on": [_time_at(a, "upper", 0.0, tf) / tf for a in s["arcs"]["kappa_p"]]}
    s = summaries.get("fig11", {})
    off = [[a, b] for a, b, w in s.get("arcs", {}).get("kappa_p", [[]])[0] if w == "lower"]  # kappa_p = 0: no tracking
    if off:
        out.setdefault("fig11", {})["longest_release"] = max(off, key=lambda r: r[1] - r[0])
    s = summaries.get("fig10a", {})
    if len(s.get("evaders_final", [])) == 2:
        (x1, y1), (x2, y2) = s["evaders_final"]
        out.setdefault("fig10a", {})["evader_separation"] = ((x1 - x2) ** 2 + (y1 - y2) ** 2) ** 0.5
    s = summaries.get("fig8b", {})
    if {"objective", "paper", "cost"} <= set(s):  # the paper's pair priced by the cost, without its (unprinted) terminal term
        o, paper = s["objective"], s["paper"]
        bound = o["delta_running"] * paper["running_unweighted"] + o["delta_time"] * paper["final_time"]
        out.setdefault("fig8b", {}).update(paper_cost_at_least=bound, than_ours="more than" if bound > s["cost"]["total"] else "less than")
    repriced = fig13_sum_repriced(summaries)
    if repriced is not None:
        out.setdefault("fig13-sum", {}).update(repriced)
    herding = herding_readings(summaries)
    if herding:
        out.setdefault("fig19", {}).update(herding)
    return out


# The readings of the feedback-herding study (results/fig19/readings.json, problems.app.feedback_herding) the notes quote,
# by a name a note can write: (figure, the study's reading).
HERDING_READINGS = {
    "fig17": ("fig17", "catalogue"), "fig17_off_line": ("fig17", "start (-1, 0)"),
    "fig18": ("fig18", "catalogue"), "fig18_near": ("fig18", "start (-0.75, -0.75)"), "fig18_off_line": ("fig18", "start (-1, 0)"),
    "fig18_zero": ("fig18", "release kappa_c zero"),
    "fig19": ("fig19", "catalogue"), "fig19_sum": ("fig19", "driver repulsion sum"), "fig19_gain_2_5": ("fig19", "gain 2.5"),
    "fig19_gain_4": ("fig19", "gain 4"), "fig19_zero": ("fig19", "release kappa_c zero"),
}


def herding_readings(summaries: dict) -> dict:
    """The feedback-herding study's rows by the names of :data:`HERDING_READINGS` (from fig19's ``study``), and its herds' count."""
    study = summaries.get("fig19", {}).get("study") or {}
    rows = {(r.get("figure"), r.get("reading")): r for r in study.get("rows", [])}
    out = {name: rows[key] for name, key in HERDING_READINGS.items() if key in rows}
    if out:
        out["herds"] = len(study.get("seeds", []))
    return out


def fig13_sum_repriced(summaries: dict) -> dict | None:
    """fig13-sum's solution under the printed cost (fig13's: driver sums divided by M) -- its summary's
    ``cost_as_printed``, the controls re-simulated and priced by that cost -- and its running cost summed over the
    drivers; None without them."""
    s, printed = summaries.get("fig13-sum", {}), summaries.get("fig13", {})
    if not (isinstance(s.get("cost_as_printed"), dict) and "size" in s):
        return None
    mean = dict(s["cost_as_printed"])
    if isinstance(printed.get("cost"), dict):
        mean["over_fig13"] = mean["total"] / printed["cost"]["total"] - 1.0
    return {"printed_cost": mean, "running_summed": int(s["size"].split("x")[0]) * s["running_unweighted"]}


def with_readings(summaries: dict) -> dict:
    """The summaries, each with its ``readings`` (:func:`readings`) where it has some: what the notes read from."""
    found = readings(summaries)
    return {a: s | ({"readings": found[a]} if a in found else {}) for a, s in summaries.items()}
