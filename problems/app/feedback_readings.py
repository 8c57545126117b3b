"""Figure 16a's feedback cost: which reading of the paper's "cost 6.0734 at control time 7.582" the law gives.

The paper prints, for the feedback law (feedback1, gain 3) on Figure 6's set-up, a cost of
6.0734 and a control time of 7.582, and compares the cost with the optimal running costs
(1/M) sum_j int kappa_c_j^2 of Figures 6 and 7.  The law as printed gives 14.35 at 7.25.  Here
every reading we tried is computed from a simulation of the law: the running cost (int kappa_c^2)
and the integral of |kappa_c|, each up to the closest approach and up to the paper's 7.582, for
several gains; and the first time inside the tolerance.  `gbr reproduce` writes the table into
``results/fig16a/readings.{json,md}``.  A reading matches when its cost and its own control time
(where the run arrives, not the paper's time imposed) are both within ``MATCH`` of the paper's;
a reading up to the imposed 7.582 can match the cost only.
"""

from __future__ import annotations

import json

import numpy as np

from models import FeedbackSchedule, HerdingFeedback, simulate

from .output import atomic_write as atomic_write_text

__all__ = ["fig16a_readings", "write_readings", "GAINS", "MATCH"]

PAPER_COST, PAPER_TIME = 6.0734, 7.582
GAINS = (1.0, 1.4, 1.5, 2.0, 3.0, 4.0)
MATCH = 0.01  # relative: a reading matches when both its cost and its time are within 1 % of the paper's
_SAMPLES_PER_UNIT = 500  # rows per unit of time: the |kappa_c| integral is a trapezoid sum on them


def _integral_abs(traj, until: float) -> float:
    t, kc = traj.times, np.abs(traj.kappa_c).sum(axis=1) / traj.model.n_drivers
    inside = t <= until
    return float(np.trapezoid(kc[inside], t[inside]) + kc[inside][-1] * (until - t[inside][-1]))


def fig16a_readings(spec) -> dict:
    """Every reading tried, for each gain: ``{"paper": ..., "rows": [...], "matches": [...]}``."""
    model, x0, target = spec.model(), spec.initial_state(), spec.target
    horizon = float(spec.tables["schedule"]["final_time"])
    rows = []
    for gain in GAINS:
        law = HerdingFeedback(tuple(target), gain=gain)
        traj = simulate(model, x0, FeedbackSchedule(law), horizon, samples=int(horizon * _SAMPLES_PER_UNIT) + 1)
        approach = traj.closest_approach(target, spec.reach_tolerance)
        t_c = approach["time"]
        entered = traj.first_within(target, spec.reach_tolerance)
        # (reading, its control time, its cost, whether that time is the run's own or the paper's imposed)
        for reading, time, cost, own_time in (
            ("int kappa_c^2 up to the closest approach", t_c, traj.running_cost(until=t_c), True),
            ("int |kappa_c| up to the closest approach", t_c, _integral_abs(traj, t_c), True),
            ("int kappa_c^2 up to the first time within the tolerance", entered, None if entered is None else traj.running_cost(until=entered), True),
            ("int kappa_c^2 up to the paper's 7.582", PAPER_TIME, traj.running_cost(until=PAPER_TIME), False),
            ("int |kappa_c| up to the paper's 7.582", PAPER_TIME, _integral_abs(traj, PAPER_TIME), False),
        ):
            cost_matches = cost is not None and abs(cost - PAPER_COST) <= MATCH * PAPER_COST
            rows.append({"gain": gain, "reading": reading, "time": time, "cost": cost, "time_is_the_runs": own_time,
                         "closest_approach": t_c, "first_pass": approach["first_pass"], "distance": approach["distance"],
                         "cost_matches": cost_matches, "matches": cost_matches and own_time and abs(time - PAPER_TIME) <= MATCH * PAPER_TIME})
    return {"paper": {"cost": PAPER_COST, "control_time": PAPER_TIME}, "match_tolerance": MATCH, "rows": rows,
            "matches": [r for r in rows if r["matches"]]}


def write_readings(folder, readings: dict) -> None:
    """``readings.json`` and ``readings.md`` (a table, and which reading matches, or that none does)."""
    atomic_write_text(folder / "readings.json", json.dumps(readings, indent=2) + "\n")
    lines = ["# Figure 16a: readings of the paper's feedback cost", "",
             f"The paper: cost {PAPER_COST} at control time {PAPER_TIME} (feedback1, gain 3, Figure 6's set-up).",
             f"A reading matches when its cost and time are both within {MATCH:.0%} of the paper's.", "",
             "| gain | reading | time | cost | the run's closest approach | cost within 1 % | time and cost within 1 % |",
             "|---|---|---|---|---|---|---|"]
    for r in readings["rows"]:
        time = "–" if r["time"] is None else f"{r['time']:.4f}" + ("" if r["time_is_the_runs"] else " (imposed)")
        cost = "–" if r["cost"] is None else f"{r['cost']:.4f}"
        lines.append(f"| {r['gain']:g} | {r['reading']} | {time} | {cost} | {r['closest_approach']:.4f} | "
                     f"{'yes' if r['cost_matches'] else 'no'} | {'yes' if r['matches'] else 'no'} |")
    cost_only = [r for r in readings["rows"] if r["cost_matches"] and not r["matches"]]
    verdict = ("Matching both: " + "; ".join(f"gain {r['gain']:g}, {r['reading']}" for r in readings["matches"])
               if readings["matches"] else "None of these readings matches both numbers.")
    if cost_only:
        verdict += " The cost alone is matched by: " + "; ".join(
            f"gain {r['gain']:g}, {r['reading']} ({r['cost']:.4f}; that run's closest approach is at {r['closest_approach']:.4f})" for r in cost_only) + "."
    atomic_write_text(folder / "readings.md", "\n".join(lines + ["", verdict, ""]))
