"""Figures 17 to 19's feedback herding: which reading of the paper gives its first passes of the herd radius.

The paper (Section 5.2) runs the feedback law feedback1 with the release hysteresis feedback2 on a
16-evader herd, with one driver (Figure 18) and with three (Figure 19), and says the herd's radius
``max_i |u_ei - u_ec|`` first exceeds 0.3 near t = 5 with one driver and near t = 12 with three.
The paper gives neither the herd nor the one driver's start, and some of its printed equations can
be read more than one way.  Each *reading* here is one such choice: the driver's start (Figure 18),
the gain, the friction, the 1/M of the driver--driver repulsion
(:attr:`models.HerdingModel.driver_repulsion`) and kappa_c during the release
(:attr:`models.HerdingFeedback.release_circumvention`).  Each is simulated for the same seeded
herds as the seed studies ``fig18-seeds`` / ``fig19-seeds`` (the catalogue's box and minimum
separation, seeds 0, 1, ...), each run ending as the catalogue's does: at the barycenter's first
pass within the tolerance of (4, 4) (:meth:`models.Trajectory.closest_approach`), or at the cap.

Figure 17 (feedback1 alone) is read from the catalogue's start and from one off the line behind the
herd; the paper gives it no time.  For each reading, over the herds: the median and quartiles of the first pass of the radius above
0.3 (a herd whose radius never passes it counts as later than every other), how many herds arrive
and when, the largest radius, how long the drivers are released (kappa_p = 0) and how often they
resume, the largest |kappa_c| (feedback1 acts only where it is not small), and the lateral spread
of the drivers across the direction to the target (three drivers side by side or in a chain).
:func:`herding_readings` computes them; :func:`write_readings` writes ``readings.json`` and
``readings.md``, whose sentences read every number from the computed rows.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from models import FeedbackSchedule, HerdingFeedback, simulate
from models.trajectory import atomic_write_text
from problems import catalog
from problems.spec import validate

__all__ = ["Reading", "READINGS", "SEEDS", "PAPER_FIRST_PASS", "NEAR", "CHAIN_TIMES", "OFF_LINE", "herd_run", "reading_row", "herding_readings",
           "write_readings", "quantiles"]

# The paper: the radius first exceeds 0.3 "near t = 5" (Figure 18) and "near t = 12" (Figure 19).
PAPER_FIRST_PASS = catalog.PAPER_RADIUS_FIRST_PASS
RADIUS = 0.3  # the paper's reference value (feedback2's release threshold)
# A reading's median is "near" the paper's time when within this fraction of it: the paper reads its times off plots.
NEAR = 0.1
SEEDS = tuple(range(11))  # the herds: seeds 0..10 of the catalogue's seeded draw
_ROWS_PER_UNIT = 100  # output rows per unit of time; the first pass is linear between rows
# A start of the one driver off the line from the herd to the target (45 degrees off it, the first of Figure 19's drivers),
# where feedback1 acts; the catalogue's (-1, -1) lies on that line.
OFF_LINE = (-1.0, 0.0)
# Times at which the radius and the drivers' lateral spread are read (the three drivers' chain forms between them).
CHAIN_TIMES = (6.0, 8.0)


_MODELS: dict = {}


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's set-up: a figure and what differs from the catalogue's entry.

    ``drivers`` None keeps the catalogue's start; ``friction`` applies to every agent.
    """

    label: str
    figure: str  # "fig18" (one driver) or "fig19" (three)
    drivers: tuple | None = None
    gain: float = 3.0
    friction: float = 2.0
    driver_repulsion: str = "mean"
    release_circumvention: str = "law"

    def changes(self) -> str:
        """What differs from the catalogue's entry, in words."""
        parts = []
        if self.drivers is not None:
            parts.append("driver start " + ", ".join(_point(p) for p in self.drivers))
        if self.gain != 3.0:
            parts.append(f"gain {self.gain:g}")
        if self.friction != 2.0:
            parts.append(f"friction {self.friction:g}")
        if self.driver_repulsion != "mean":
            parts.append(f"driver repulsion {self.driver_repulsion}")
        if self.release_circumvention != "law":
            parts.append(f"release kappa_c {self.release_circumvention}")
        return "; ".join(parts) or "as catalogued"


def _readings() -> tuple:
    # Figure 17 (no release) only as the catalogue's start and the off-line start: the paper gives it no time.
    out = [Reading("catalogue", "fig17"), Reading(f"start {_point(OFF_LINE)}", "fig17", drivers=(OFF_LINE,))]
    out.append(Reading("catalogue", "fig18"))
    for start in ((-0.75, -0.75), (-0.5, -0.5), OFF_LINE, (-1.0, -0.5), (-0.5, -1.0)):
        out.append(Reading(f"start {_point(start)}", "fig18", drivers=(start,)))
    for gain in (1.0, 2.0, 2.5, 4.0):
        out.append(Reading(f"gain {gain:g}", "fig18", gain=gain))
    for nu in (1.5, 3.0):
        out.append(Reading(f"friction {nu:g}", "fig18", friction=nu))
    out.append(Reading("release kappa_c zero", "fig18", release_circumvention="zero"))
    out.append(Reading(f"start {_point(OFF_LINE)}, release kappa_c zero", "fig18", drivers=(OFF_LINE,), release_circumvention="zero"))
    out.append(Reading("catalogue", "fig19"))
    for gain in (1.0, 2.0, 2.5, 4.0):
        out.append(Reading(f"gain {gain:g}", "fig19", gain=gain))
    for nu in (1.5, 3.0):
        out.append(Reading(f"friction {nu:g}", "fig19", friction=nu))
    out.append(Reading("driver repulsion sum", "fig19", driver_repulsion="sum"))
    out.append(Reading("release kappa_c zero", "fig19", release_circumvention="zero"))
    out.append(Reading("driver repulsion sum, release kappa_c zero", "fig19", driver_repulsion="sum", release_circumvention="zero"))
    out.append(Reading("driver repulsion sum, gain 2.5", "fig19", driver_repulsion="sum", gain=2.5))
    return tuple(out)


def _point(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _starts(setting: dict):
    """A reading's driver starts as a tuple of (x, y) tuples (None: the catalogue's), also when read back from JSON."""
    d = setting["drivers"]
    return None if d is None else tuple((float(x), float(y)) for x, y in d)


READINGS = _readings()


def _spec(reading: Reading, seed: int, final_time=None):
    """The catalogue's entry with this herd seed, the reading's start, and optionally another cap."""
    d = catalog.get(reading.figure).to_dict()
    d["agents"]["evaders"]["seed"] = int(seed)
    if reading.drivers is not None:
        d["agents"]["drivers"] = [list(map(float, p)) for p in reading.drivers]
    if final_time is not None:
        d["schedule"]["final_time"] = float(final_time)
    return validate(d, source=f"{reading.figure} seed {seed}")


def _lateral_spread(traj, target, t) -> float:
    """Extent of the drivers across the direction from the barycenter to the target, at time ``t`` (0 for a chain)."""
    k = int(np.clip(np.searchsorted(traj.times, t), 0, len(traj.times) - 1))
    c = traj.barycenter()[k]
    to = np.asarray(target, float) - c
    across = np.array([-to[1], to[0]]) / np.linalg.norm(to)
    s = traj.driver_positions()[k] @ across
    return float(s.max() - s.min())


def _mean_abs(traj, end: float) -> float:
    """The time average of abs(kappa_c) over [0, end], over the drivers (trapezoids on the rows: under feedback a row holds the
    control at its time).  The largest abs(kappa_c) comes near the target, where the direction to it turns fast; this says how much
    feedback1 acts on the way."""
    t, kc = traj.times, np.abs(traj.kappa_c).mean(axis=1)
    inside = t <= end
    return float(np.trapezoid(kc[inside], t[inside]) / end)


def _angle_off_line(traj, target) -> float:
    """Degrees between the first driver's start and the line behind the herd (from the target through the barycenter), at t = 0."""
    c = traj.barycenter()[0]
    behind, start = c - np.asarray(target, float), traj.driver_positions()[0, 0] - c
    cos = behind @ start / (np.linalg.norm(behind) * np.linalg.norm(start))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _released(traj, end: float) -> tuple[float, int, int]:
    """Time with kappa_p = 0 on [0, end], the number of releases and of resumes on it (from the law's mode switches)."""
    switches = [(t, m) for t, m in traj.events if t <= end]
    mode = 1 if np.all(traj.kappa_p[0] == 0) else 0
    t0, off = float(traj.times[0]), 0.0
    for t, m in switches:
        if mode == 1:
            off += t - t0
        t0, mode = t, m
    if mode == 1:
        off += end - t0
    releases = sum(1 for _, m in switches if m == 1) + (1 if np.all(traj.kappa_p[0] == 0) else 0)
    return off, int(releases), sum(1 for _, m in switches if m == 0)


def herd_run(reading: Reading, seed: int, final_time=None) -> dict:
    """One herd under one reading: the run's numbers up to its end (arrival, or the cap)."""
    spec = _spec(reading, seed, final_time)
    s = spec.tables["schedule"]
    model = replace(spec.model(), driver_friction=reading.friction, evader_friction=reading.friction, driver_repulsion=reading.driver_repulsion)
    # models.simulate keeps a model's integrators while the model lives: one model per setting, kept, serves every herd.
    model = _MODELS.setdefault(model, model)
    release = s.get("release")
    law = HerdingFeedback(tuple(spec.target), reading.gain, None if release is None else tuple(release), spec.tables["controls"]["pursuit"][1],
                          release_circumvention=reading.release_circumvention)
    cap = float(s["final_time"])
    traj = simulate(model, spec.initial_state(), FeedbackSchedule(law), cap, samples=int(cap * _ROWS_PER_UNIT) + 1)
    approach = traj.closest_approach(spec.target, spec.reach_tolerance)
    end = approach["time"] if approach["first_pass"] else cap
    inside = traj.times <= end + 1e-12
    radius = traj.herd_radius()
    first = traj.first_radius_exceeds(RADIUS)
    off, releases, resumes = _released(traj, end)
    return {
        "seed": int(seed),
        "cap": cap,
        "first_pass": None if first is None or first > end else first,
        "arrived": bool(approach["first_pass"]),
        "end": float(end),
        "max_radius": float(radius[inside].max()),
        "released_time": off,
        "released_fraction": off / end,
        "releases": releases,
        "resumes": resumes,
        "max_abs_kappa_c": float(np.abs(traj.kappa_c[inside]).max()),
        "mean_abs_kappa_c": _mean_abs(traj, end),
        "start_off_line": _angle_off_line(traj, spec.target),
        "radius_at": {f"{t:g}": float(np.interp(t, traj.times, radius)) for t in CHAIN_TIMES if t <= end},
        "lateral_spread_at": {f"{t:g}": _lateral_spread(traj, spec.target, t) for t in CHAIN_TIMES if t <= end}
        if model.n_drivers > 1 else {},
    }


def quantiles(values) -> list:
    """Lower quartile, median, upper quartile of ``values`` (numpy's linear rule); None entries count as later than every value
    and a quantile that falls on or next to one is None ("never")."""
    finite = sorted(v for v in values if v is not None)
    n, out = len(values), []
    for q in (0.25, 0.5, 0.75):
        pos = q * (n - 1)
        lo, hi = int(np.floor(pos)), int(np.ceil(pos))
        if hi >= len(finite):
            out.append(None)
        else:
            out.append(float(finite[lo] + (pos - lo) * (finite[hi] - finite[lo])))
    return out


def reading_row(reading: Reading, runs: list) -> dict:
    """The numbers of one reading over its herds (``runs``, from :func:`herd_run`)."""
    first = [r["first_pass"] for r in runs]
    q1, median, q3 = quantiles(first)
    passed = [f for f in first if f is not None]
    arrival = quantiles([r["end"] if r["arrived"] else None for r in runs])
    arrived = sum(r["arrived"] for r in runs)
    paper = PAPER_FIRST_PASS.get(reading.figure)
    near = None if paper is None else median is not None and abs(median - paper) <= NEAR * paper

    def median_at(key):
        return {t: float(np.median([r[key][t] for r in runs if t in r[key]]))
                for t in (f"{t:g}" for t in CHAIN_TIMES) if any(t in r[key] for r in runs)}

    return {
        "reading": reading.label,
        "figure": reading.figure,
        "changes": reading.changes(),
        "setting": asdict(reading),
        "herds": len(runs),
        "first_pass": {"q1": q1, "median": median, "q3": q3, "passed": len(passed),
                       "median_of_passed": float(np.median(passed)) if passed else None},
        "paper_first_pass": paper,
        "near_paper": near,
        # The paper's runs lead the herd to (4, 4): a reading matches when its median is near and most of its herds arrive.
        "matches": None if near is None else bool(near and 2 * arrived > len(runs)),
        "arrived": arrived,
        "arrival": {"q1": arrival[0], "median": arrival[1], "q3": arrival[2]},
        "max_radius": dict(zip(("q1", "median", "q3"), quantiles([r["max_radius"] for r in runs]))),
        "released_fraction": float(np.median([r["released_fraction"] for r in runs])),
        "resumed": sum(r["resumes"] > 0 for r in runs),
        "resumes": int(sum(r["resumes"] for r in runs)),
        "max_abs_kappa_c": float(np.median([r["max_abs_kappa_c"] for r in runs])),
        "mean_abs_kappa_c": float(np.median([r["mean_abs_kappa_c"] for r in runs])),
        "start_off_line": float(np.median([r["start_off_line"] for r in runs])),
        "radius_at": median_at("radius_at"),
        "lateral_spread_at": median_at("lateral_spread_at"),
        "runs": runs,
    }


def herding_readings(seeds=SEEDS, readings=READINGS, final_time=None) -> dict:
    """Every reading over the herds ``seeds``: ``{"paper", "seeds", "radius", "near", "rows"}``.

    ``final_time`` replaces the catalogue's cap (a short horizon for a quick look)."""
    rows = [reading_row(r, [herd_run(r, s, final_time) for s in seeds]) for r in readings]
    return {"paper": PAPER_FIRST_PASS, "seeds": [int(s) for s in seeds], "radius": RADIUS, "near": NEAR, "rows": rows}


# --------------------------------------------------------------------------- the note


def _t(v) -> str:
    return "never" if v is None else f"{v:.2f}"


def _spread(q: dict) -> str:
    return f"{_t(q['median'])} [{_t(q['q1'])}, {_t(q['q3'])}]"


def _at(values: dict) -> str:
    return " / ".join(f"{values[f'{t:g}']:.3f}" if f"{t:g}" in values else "–" for t in CHAIN_TIMES)


def _yes(v) -> str:
    return "–" if v is None else ("yes" if v else "no")


def _first_herd(row) -> str:
    run = row["runs"][0]
    return f"{_t(run['first_pass'])} (seed {run['seed']})"


def _table(rows) -> list[str]:
    times = " / ".join(f"{t:g}" for t in CHAIN_TIMES)
    lines = [f"| figure | reading | herds | first pass of {RADIUS:g}: median [quartiles] | passed | median of those passed | first herd | "
             f"paper | near | arrived | arrival: median [quartiles] | largest radius: median | released share: median | herds that resume | "
             f"resumes | largest abs(kappa_c): median | mean abs(kappa_c): median | radius at t = {times} | drivers' lateral spread at t = {times} |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fp = r["first_pass"]
        paper = "–" if r["paper_first_pass"] is None else f"≈ {r['paper_first_pass']:g}"
        lines.append(f"| {r['figure']} | {r['changes']} | {r['herds']} | {_spread(fp)} | {fp['passed']} | {_t(fp['median_of_passed'])} | "
                     f"{_first_herd(r)} | {paper} | {_yes(r['near_paper'])} | {r['arrived']} | {_spread(r['arrival'])} | "
                     f"{r['max_radius']['median']:.3f} | {r['released_fraction']:.0%} | {r['resumed']} | {r['resumes']} | "
                     f"{r['max_abs_kappa_c']:.3g} | {r['mean_abs_kappa_c']:.3g} | {_at(r['radius_at'])} | {_at(r['lateral_spread_at']) if r['lateral_spread_at'] else '–'} |")
    return lines


def _shared(setting: dict) -> tuple:
    """What one reading of both figures shares: the gain, the friction and the release's kappa_c (the start is Figure 18's
    alone: the paper gives Figure 19's; the driver--driver repulsion does nothing with one driver)."""
    return setting["gain"], setting["friction"], setting["release_circumvention"]


# The hysteresis "holds" a herd when its largest radius stays within this fraction above the release threshold.
HELD = 0.1


def _held(one, three, radius) -> str:
    held = [r["max_radius"]["median"] <= (1 + HELD) * radius for r in (one, three)]
    which = {(True, True): "with one driver and with three", (False, False): "with neither one driver nor three",
             (True, False): "with one driver, not with three", (False, True): "with three drivers, not with one"}[tuple(held)]
    return f": the hysteresis holds the herd within {HELD:.0%} above its threshold {which}"


def _fp(row) -> str:
    fp = row["first_pass"]
    return f"{_t(fp['median'])}, {fp['passed']} of {row['herds']} herds passing, {row['arrived']} arriving"


def _sentences(readings: dict) -> list[str]:
    rows, near = readings["rows"], readings["near"]
    by = {(r["figure"], r["reading"]): r for r in rows}
    out = []
    one, three = by.get(("fig18", "catalogue")), by.get(("fig19", "catalogue"))
    if one and three:
        m1, m3 = one["first_pass"]["median"], three["first_pass"]["median"]
        order = ("later with three drivers, as in the paper" if m1 is not None and m3 is not None and m3 > m1
                 else "not later with three drivers: the paper's order is reversed")
        out.append(f"As catalogued, the herd radius first passes {readings['radius']:g} at a median t = {_t(m1)} with one driver and "
                   f"t = {_t(m3)} with three (the paper: near {one['paper_first_pass']:g} and {three['paper_first_pass']:g}): {order}.")
        out.append(f"The release ends before arrival (the drivers resume) in {one['resumed']} of {one['herds']} herds with one driver and "
                   f"{three['resumed']} of {three['herds']} with three; the drivers are released for a median {one['released_fraction']:.0%} "
                   f"and {three['released_fraction']:.0%} of the run, and the largest radius is a median {one['max_radius']['median']:.3f} "
                   f"and {three['max_radius']['median']:.3f}" + _held(one, three, readings["radius"]) + ".")
        kc, mean, gain = one["max_abs_kappa_c"], one["mean_abs_kappa_c"], one["setting"]["gain"]
        out.append(f"The catalogue's start of Figure 18 is a median {one['start_off_line']:.2g} degrees off the line behind the herd; "
                   f"the largest abs(kappa_c) before arrival is a median {kc:.3g} ({kc / gain:.0%} of the gain {gain:g}) and its mean "
                   f"{mean:.2g}: feedback1 " + ("barely acts there and the run is close to a pure pursuit." if kc < 0.1 * gain else "acts."))
    off = [r for r in rows if r["figure"] == "fig18" and _starts(r["setting"]) == (OFF_LINE,) and r["setting"]["release_circumvention"] == "law"
           and r["setting"]["gain"] == 3.0 and r["setting"]["friction"] == 2.0]
    if off:
        r = off[0]
        out.append(f"From {_point(OFF_LINE)}, {r['start_off_line']:.2g} degrees off that line, the largest abs(kappa_c) is a median "
                   f"{r['max_abs_kappa_c']:.3g} (mean {r['mean_abs_kappa_c']:.2g}) and the radius "
                   f"first passes {readings['radius']:g} at a median {_t(r['first_pass']['median'])}.")
    free = by.get(("fig17", "catalogue"))
    if free and one:
        out.append(f"Without the release (fig17) the largest radius up to the end of the run is a median {free['max_radius']['median']:.3f}, "
                   f"with it (fig18) {one['max_radius']['median']:.3f}; the first pass is the same run until the release "
                   f"({_t(free['first_pass']['median'])} and {_t(one['first_pass']['median'])}).")
    starts = sorted((r for r in rows if r["figure"] == "fig18" and r["setting"]["drivers"] is not None and r["setting"]["gain"] == 3.0
                     and r["setting"]["friction"] == 2.0 and r["setting"]["release_circumvention"] == "law"),
                    key=lambda r: np.hypot(*r["setting"]["drivers"][0]))
    if starts:
        out.append("Figure 18's first pass by the driver's start (the paper gives none), nearest the origin first: " + "; ".join(
            f"{_point(r['setting']['drivers'][0])}: {_t(r['first_pass']['median'])}" for r in starts) + ".")
    for figure in ("fig18", "fig19"):
        fig_rows = [r for r in rows if r["figure"] == figure]
        if not fig_rows:
            continue
        paper = fig_rows[0]["paper_first_pass"]
        hits = [r for r in fig_rows if r["near_paper"]]
        if hits:
            out.append(f"Within {near:.0%} of the paper's {paper:g} ({figure}; median, herds passing, herds arriving): "
                       + "; ".join(f"{r['changes']} ({_fp(r)})" for r in hits) + ".")
        else:
            best = min((r for r in fig_rows if r["first_pass"]["median"] is not None), key=lambda r: abs(r["first_pass"]["median"] - paper),
                       default=None)
            out.append(f"No reading of {figure} is within {near:.0%} of the paper's {paper:g}"
                       + (f"; the nearest: {best['changes']} ({_fp(best)})." if best else "."))
    both = [(a, b) for a in rows if a["figure"] == "fig18" and a["matches"] for b in rows
            if b["figure"] == "fig19" and b["matches"] and _shared(a["setting"]) == _shared(b["setting"])]
    if both:
        out.append("Readings of both figures together (the same gain, friction and release kappa_c; each median near the paper's and "
                   "most herds arriving): " + "; ".join(f"Figure 18 with {a['changes']} ({_fp(a)}) and Figure 19 with {b['changes']} ({_fp(b)})"
                                                       for a, b in both) + ".")
    else:
        out.append("No reading of both figures together (the same gain, friction and release kappa_c) has both medians near the paper's "
                   "with most herds arriving.")
    zero = by.get(("fig19", "release kappa_c zero"))
    if zero and three:
        out.append(f"With kappa_c = 0 during the release, {zero['resumed']} of {zero['herds']} herds resume with three drivers "
                   f"(catalogued: {three['resumed']}), and {zero['arrived']} arrive by the cap t = {zero['runs'][0]['cap']:g} "
                   f"(catalogued: {three['arrived']}).")
    chain = sorted((r for r in rows if r["figure"] == "fig19" and r["lateral_spread_at"] and r["setting"]["friction"] == 2.0
                    and r["setting"]["driver_repulsion"] == "mean" and r["setting"]["release_circumvention"] == "law"),
                   key=lambda r: r["setting"]["gain"])
    if chain:
        times = " and ".join(f"{t:g}" for t in CHAIN_TIMES)
        out.append(f"Three drivers by gain: their lateral spread across the direction to the target at t = {times} (median; near 0 "
                   f"is a chain behind the herd), the herd radius then, and how many herds arrive: " + "; ".join(
                       f"gain {r['setting']['gain']:g}: spread {_at(r['lateral_spread_at'])}, radius {_at(r['radius_at'])}, "
                       f"{r['arrived']} of {r['herds']} arriving" for r in chain) + ".")
    return out


def write_readings(folder, readings: dict) -> None:
    """``readings.json`` and ``readings.md`` (the table, and sentences that read their numbers from its rows) in ``folder``."""
    folder = Path(folder)
    atomic_write_text(folder / "readings.json", json.dumps(readings, indent=2) + "\n")
    seeds = readings["seeds"]
    lines = ["# Figures 17 to 19: readings of the feedback herding", "",
             f"The feedback law (feedback1, with the release hysteresis feedback2 in Figures 18 and 19) on the catalogue's 16-evader herd "
             f"drawn with seeds {', '.join(map(str, seeds))} ({len(seeds)} herds), each run ending at the barycenter's first pass within "
             f"the tolerance of the target, or at the cap. A herd whose radius never passes {readings['radius']:g} before that counts as "
             f"later than every other (a quartile on it is \"never\"); \"near\" is within {readings['near']:.0%} of the paper's time; "
             f"\"first herd\" is the first seed's run. The lateral spread is the extent of the drivers across the direction from the "
             f"barycenter to the target.", ""]
    lines += _table(readings["rows"]) + [""] + _sentences(readings) + [""]
    atomic_write_text(folder / "readings.md", "\n".join(lines))
