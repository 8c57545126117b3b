"""The paper's experiments as problem documents: the factories that :mod:`problems.catalog` names, the paper's reported
numbers (:data:`PAPER_NUMBERS`) and its captions' splits.  Each factory returns a document (nested dicts, validated by
:func:`problems.tomlfile.from_dict` as a problem file is).

Choices of initial data the paper does not give (each also said in the
problem's description):

* ``fig1a``/``fig1b``: the driver at (-3, 0), five evaders on a regular pentagon
  of circumradius 0.1 about the origin (psi_e vanishes at distance 0.1),
  vertices at angles 90 + 72 k degrees, rounded to 4 decimals.
* ``fig4``: the initial data of ``fig3`` (u_d = (-3, 0), u_e = (0, 0)).
* ``fig9a``/``fig9b``: the warm start is a hand guess, kappa_c = -1.5 (driver 1)
  and +1.5 (driver 2) on [0, 4], then 0 until t = 10.58, kappa_p = 1; simulated,
  it brings the evader within 3e-4 of (0, -3).
* ``fig10a``/``fig10b``: the warm start is a mirrored constant kappa_c (``signs = [-1, 1]``:
  -c for the upper driver, +c for the lower, c and t_f fitted); the set-up is symmetric about
  the x axis and the target lies straight ahead.
* ``fig11``...``fig13``: the warm start is constant, kappa_p = 1, kappa_c = 0 over
  the whole horizon (the paper: "constant controls which steer the evader in the
  direction toward (1,1)").  ``fig14``, ``fig15``: the optimal controls of the
  same problem with the herd replaced by one evader at its barycenter (from the
  same constant start), simulated with the whole herd.
* ``fig14``, ``fig15``, ``fig17``...``fig19``: the 16 evaders are the seeded
  uniform herd ``{ uniform = [[-0.2, 0.2], [-0.2, 0.2]], count = 16, seed = 0 }``.
* ``fig17``/``fig18``: the driver at (-1, -1).
"""

from __future__ import annotations

import copy
import math
import re

__all__ = ["PAPER_NUMBERS", "CAPTION_SPLITS", "caption_split", "PAPER_RADIUS_FIRST_PASS", "HERD16", "doc", "guidance", "stabilization"]


# The paper's reported numbers, keyed by figure alias, in
# the vocabulary of summary.json: final_time (t_f, the paper's "control time"),
# running_unweighted ((1/M) sum int kappa_c^2 dt, the paper's "running cost"),
# final_error ((1/N) sum_i |u_ei(t_f) - u_f|^2, the paper's "final position error": Figure 11's
# pair fits this squared reading to 2.5 %, the distance (miss) is 2.9 times its number),
# t_off (off-bang-off switch-off time).
PAPER_NUMBERS: dict[str, dict[str, float]] = {
    "fig3": {"t_off": 9.256, "final_time": 13.0421},
    "fig5": {"running_unweighted": 7.0682, "final_time": 8.5467},
    "fig5-escobedo": {"kappa_c": 1.5662, "final_time": 5.1727},
    "fig6": {"running_unweighted": 4.8546, "final_time": 8.4470},
    "fig6-tf": {"running_unweighted": 4.8546},
    "fig7": {"final_time": 6.9884, "running_unweighted": 6.9923},
    "fig8a": {"final_time": 10.1166, "running_unweighted": 3.0268},
    "fig8b": {"final_time": 6.9578, "running_unweighted": 5.6042},
    "fig8a-tf": {"running_unweighted": 3.0268},
    "fig8b-tf": {"running_unweighted": 5.6042},
    "fig8b-tf-k100": {"running_unweighted": 5.6042},
    "fig11": {"final_error": 0.12362, "running_unweighted": 229.0},
    "fig12": {"final_error": 0.01340, "running_unweighted": 187.7},
    "fig12-fine": {"final_error": 0.01340, "running_unweighted": 187.7},
    "fig13": {"final_error": 0.001306, "running_unweighted": 13.94},
    "fig13-sum": {"final_error": 0.001306, "running_unweighted": 13.94},
    "fig11-k400": {"final_error": 0.12362, "running_unweighted": 229.0},
    "fig13-sum-k100": {"final_error": 0.001306, "running_unweighted": 13.94},
    "fig13-sum-k400": {"final_error": 0.001306, "running_unweighted": 13.94},
    "fig16a": {"running_unweighted": 6.0734, "final_time": 7.582},
}

# Where the paper's captions cut the stabilisation figures' two plane panels ("over the
# subintervals of time t in [0, 10] and [10, 60]", Figures 11-15).
CAPTION_SPLITS = {"fig11": 10.0, "fig11-k400": 10.0, "fig12": 25.0, "fig12-fine": 25.0, "fig13": 15.0, "fig13-sum": 15.0, "fig13-sum-k100": 15.0,
                  "fig13-sum-k400": 15.0, "fig14": 15.0, "fig15": 20.0}


def caption_split(figure, final_time: float) -> float | None:
    """The caption's split of ``figure``'s stabilisation plot, when it lies inside the run's horizon (else None: the default)."""
    split = CAPTION_SPLITS.get(figure)
    return split if split is not None and 0.0 < split < final_time else None


SIMUS1_DRIVERS = [[-3.0, 0.0]]
ORIGIN = [[0.0, 0.0]]
# The paper's herd: 16 evaders uniform in [-0.2, 0.2]^2, at least 0.04 apart (without it, seed 0 puts two evaders
# 0.006 apart, and their short-range repulsion throws one out of the herd at once).
HERD16 = {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 16, "seed": 0, "min_separation": 0.04}
PENTAGON = [[round(0.1 * math.cos(math.radians(90 + 72 * k)), 4), round(0.1 * math.sin(math.radians(90 + 72 * k)), 4)] for k in range(5)]
RUNNING, TIME = "running cost", "minimum time"


def doc(name, alias, description, drivers, evaders, *, kernels="ko-zuazua-2020", friction=2.0, flocking=True):
    return {
        "name": name,
        "description": description,
        "figure": alias,
        "model": {"kernels": kernels, "friction": friction, "flocking": flocking},
        "agents": {"drivers": drivers, "evaders": copy.deepcopy(evaders)},
    }


def guidance(target, delta_running, delta_time, bounds):
    return {
        "objective": {"kind": "guidance", "target": target, "delta_running": delta_running, "delta_time": delta_time},
        "horizon": {"final_time": "free", "bounds": bounds},
    }


def stabilization(target, delta, final_time, herd=False, intervals=100):
    # The settings of ocp.entry.recommended (IPOPT's theta_max_fact = 10 comes with every
    # stabilisation solve, ocp.tuning.problem_defaults): second-order Radau collocation (K = 100);
    # one evader starts from kappa_c = 0, a herd from its barycenter's solution.
    # The 60-s horizons of Figures 11 and 12 take K = 200 (h = 0.3): at K = 100 the largest local
    # error of an interval is 2e-3 on Figure 12, at K = 200 3.3e-4.
    warm = {"kind": "barycenter", "intervals": 25, "kappa_c": 0.0} if herd else {"kind": "constant", "kappa_c": 0.0, "final_time": final_time}
    return {
        "objective": {"kind": "stabilization", "target": target, "delta_running": delta, "delta_state": delta},
        "horizon": {"final_time": final_time},
        "warm_start": warm,
        "method": {"transcription": "collocation", "intervals": intervals, "degree": 3, "form": "second-order"},
    }


# --------------------------------------------------------------------------- the experiments


def fig1a():
    d = doc("multi-circumvention", "fig1a",
            "fig. multi (left): 1 driver, 5 evaders, circumvention kappa_p = 1, kappa_c = 1 on [0, 15] -> rotation; "
            "initial data not given by the paper: driver at (-3, 0), evaders on a pentagon of radius 0.1 about the origin",
            SIMUS1_DRIVERS, PENTAGON)
    d["schedule"] = {"kind": "constant", "final_time": 15.0, "kappa_p": 1.0, "kappa_c": 1.0}
    return d


def fig1b():
    d = doc("multi-circumvention-then-pursuit", "fig1b",
            "fig. multi (right): as fig1a but kappa_c = 1 on [0, 10], then 0 (pursuit) until 15 -> linear motion; "
            "initial data not given by the paper: driver at (-3, 0), evaders on a pentagon of radius 0.1 about the origin",
            SIMUS1_DRIVERS, PENTAGON)
    d["schedule"] = {"kind": "piecewise", "final_time": 15.0, "times": [0.0, 10.0, 15.0], "kappa_p": [[1.0, 1.0]], "kappa_c": [[1.0, 0.0]]}
    return d


def fig3():
    d = doc("off-bang-off", "fig3",
            "simus1: off-bang-off control, kappa_c = 1 on [2, t_off], u_d = (-3, 0), u_e = (0, 0), target (-1, 1); "
            "paper: t_off = 9.256, t_f = 13.0421 (refit t_off, t_f with ocp.fit_off_bang_off)",
            SIMUS1_DRIVERS, ORIGIN)
    d |= guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 20.0])
    d["warm_start"] = {"kind": "off-bang-off", "t_on": 2.0, "kappa_c": 1.0}
    d["schedule"] = {"kind": "off-bang-off", "final_time": 13.0421, "kappa_p": 1.0, "kappa_c": 1.0, "t_on": 2.0, "t_off": 9.256}
    return d


def fig4():
    d = doc("multi-target", "fig4",
            "multi_target: one evader led through 6 waypoints by concatenated off-bang-off controls; "
            "initial data not given by the paper: as simus1 (u_d = (-3, 0), u_e = (0, 0)); picture only",
            SIMUS1_DRIVERS, ORIGIN)
    # The paper's method is the chain; the multi-phase OCP it warm-starts is solved beside it (fig4-multiphase reports that).
    d["objective"] = {"kind": "waypoints", "waypoints": [[3.0, 3.0], [4.5, 5.0], [6.0, 1.0], [9.0, 3.0], [7.5, 5.0], [6.0, 7.0]],
                      "primary": "off-bang-off"}
    d["controls"] = {"pursuit": [1.0, 1.0], "circumvention": [-5.0, 5.0]}  # kappa_p = 1, as in the off-bang-off construction
    return d


def variant(base: dict, name: str, alias: str, description: str) -> dict:
    """A variant of a catalogue document: its own name, alias and description (the caller changes the rest)."""
    base["name"], base["figure"], base["description"] = name, alias, description
    return base


def fig4_multiphase():
    d = variant(fig4(), "multi-target-multiphase", "fig4-multiphase",
                 "multi_target as fig4, reporting the multi-phase OCP through the 6 waypoints (time and running cost priced), "
                 "warm-started from the paper's off-bang-off chain")
    d["objective"]["primary"] = "multiphase"
    return d


def fixed_time(factory, alias, final_time, intervals=None, suffix="-fixed-time"):
    """A guidance experiment with t_f fixed at the paper's value: like for like with its printed running cost."""
    d = factory()
    if intervals is not None:  # a finer grid than the base experiment's (fig8b-tf: K = 300, checked by fig8b-tf-k100)
        d["method"] = {"intervals": intervals}
    base = d["figure"]
    d["name"], d["figure"] = d["name"] + suffix, alias
    first = re.sub(r", t_f free in \[[^\]]*\]", "", d["description"].split(";")[0])  # the base's free horizon is not this one's
    d["description"] = f"{first}; t_f fixed at the paper's {final_time} (a like-for-like variant of {base})"
    d["horizon"] = {"final_time": final_time}
    if "final_time" in d.get("warm_start", {}):  # the warm start covers the fixed horizon
        d["warm_start"]["final_time"] = final_time
    return d


def grid(factory, alias, intervals):
    """An experiment on another grid (K intervals): the grid checks its note cites."""
    d = factory()
    base = d["figure"]
    first = re.sub(r", K = \d+", "", d["description"].split(";")[0])  # the base's grid is not this one's
    d = variant(d, f"{d['name']}-k{intervals}", alias, f"{first}; on K = {intervals} (the grid check of {base})")
    d["method"] = {**d.get("method", {}), "intervals": intervals}
    return d


def fig5():
    d = doc("constant-control", "fig5",
            "simus2: constant control kappa_p = 1, kappa_c = 0.9094 for t_f = 8.555 (the fit with the paper's kernels) "
            "brings the evader to (-1, 1); paper's text: running cost 7.0682, t_f 8.5467",
            SIMUS1_DRIVERS, ORIGIN)
    d |= guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    d["schedule"] = {"kind": "constant", "final_time": 8.555, "kappa_p": 1.0, "kappa_c": 0.9094}
    return d


def fig5_escobedo():
    d = doc("constant-control-escobedo", "fig5-escobedo",
            "simus2 caption: constant control kappa_c = 1.5662 for t_f = 5.1727, which reaches (-1, 1) with the "
            "escobedo-2016 kernels (not the paper's)",
            SIMUS1_DRIVERS, ORIGIN, kernels="escobedo-2016")
    d |= guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    d["schedule"] = {"kind": "constant", "final_time": 5.1727, "kappa_p": 1.0, "kappa_c": 1.5662}
    return d


def fig5_caption():
    # Evidence for fig5's note: the caption's pair simulated with the paper's own kernels misses (-1, 1).
    d = doc("constant-control-caption", "fig5-caption",
            "simus2 caption's constant control kappa_c = 1.5662 for t_f = 5.1727 simulated with the paper's kernels "
            "(ko-zuazua-2020): where the evader ends", SIMUS1_DRIVERS, ORIGIN)
    d["schedule"] = {"kind": "constant", "final_time": 5.1727, "kappa_p": 1.0, "kappa_c": 1.5662}
    return d


def fig6():
    d = doc("min-running-cost", "fig6",
            "simus3: 1x1, minimum running cost delta = (0.001, 0), target (-1, 1); t_f free in [0.5, 12] "
            "(delta_2 = 0 prices no time: t_f drifts to its upper bound); paper: running 4.8546, t_f 8.4470",
            SIMUS1_DRIVERS, ORIGIN)
    d |= guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    return d


def fig7():
    d = doc("min-time", "fig7",
            "simus4: 1x1, minimum time delta = (0.001, 0.01), target (-1, 1), t_f free in [0.5, 12]; "
            "paper: t_f 6.9884, running 6.9923, kappa_p = 1",
            SIMUS1_DRIVERS, ORIGIN)
    d |= guidance([-1.0, 1.0], 0.001, 0.01, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    return d


def two_drivers(variant):
    alias = "fig8" + variant
    if variant == "a":
        d = doc("two-drivers-running-cost", alias,
                "simus5 (running cost): 2x1, u_d = (-3, +-0.5), target (-1, 1), delta = (0.001, 0), t_f free in [0.5, 15]; "
                "paper: t_f 10.1166, running 3.0268", [[-3.0, 0.5], [-3.0, -0.5]], ORIGIN)
        d |= guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 15.0])
    else:
        d = doc("two-drivers-min-time", alias,
                "simus5 (minimum time): 2x1, u_d = (-3, +-0.5), target (-1, 1), delta = (0.001, 0.01), t_f free in [0.5, 15]; "
                "paper: t_f 6.9578, running 5.6042", [[-3.0, 0.5], [-3.0, -0.5]], ORIGIN)
        d |= guidance([-1.0, 1.0], 0.001, 0.01, [0.5, 15.0])
    # fig8b starts from pure pursuit (t_f mid-bounds): of the multi-start's starts it reaches the best optimum known
    # (results/README.md, local optima), where the constant-control fit stops at a worse one.
    d["warm_start"] = {"kind": "constant"} if variant == "a" else {"kind": "constant", "kappa_c": 0.0, "final_time": 7.75}
    return d


def opposite_drivers(variant):
    alias = "fig9" + variant
    what = ("running cost", "(0.001, 0)", "running-cost") if variant == "a" else ("minimum time", "(0.001, 0.01)", "min-time")
    d = doc(f"two-drivers-opposite-{what[2]}", alias,
            f"simus6 ({what[0]}): 2x1, u_d = (-2, -2), (2, -2), u_e = (0, 0), target (0, -3) (the caption's; the text says "
            f"(-3, 0)), delta = {what[1]}, t_f free in [0.5, 15]; paper: symmetric kappa_c, kappa_p = 1; "
            "warm start: a hand guess, kappa_c = -1.5 / +1.5 on [0, 4] then 0 until 10.58",
            [[-2.0, -2.0], [2.0, -2.0]], ORIGIN)
    d |= guidance([0.0, -3.0], 0.001, 0.0 if variant == "a" else 0.01, [0.5, 15.0])
    d["warm_start"] = {"kind": "piecewise", "times": [0.0, 4.0, 10.58], "kappa_p": [[1.0, 1.0], [1.0, 1.0]], "kappa_c": [[-1.5, 0.0], [1.5, 0.0]]}
    return d


def two_by_two(variant):
    alias = "fig10" + variant
    what = ("running cost", "(0.01, 0)", "running-cost") if variant == "a" else ("minimum time", "(0.01, 0.1)", "min-time")
    d = doc(f"two-by-two-{what[2]}", alias,
            f"simus7 ({what[0]}): 2x2, u_d = (-4, +-3), u_e = (-2, +-0.5), target (2, 0) (the caption's; the text says (0, 0)), "
            f"delta = {what[1]}, t_f free in [0.5, 15]; warm start: mirrored constant kappa_c (-c for the upper driver, +c for the "
            f"lower, c and t_f fitted); pictures only",
            [[-4.0, 3.0], [-4.0, -3.0]], [[-2.0, 0.5], [-2.0, -0.5]])
    d |= guidance([2.0, 0.0], 0.01, 0.0 if variant == "a" else 0.1, [0.5, 15.0])
    # Pure pursuit (kappa_c = 0) puts the drivers between the evaders and splits the herd (its
    # barycenter stops at x = 0.63); a common kappa_c turns both drivers the same way.  Mirrored
    # kappa_c = -c, +c (c = 0.18, t_f = 10.85 by the fit) gathers the evaders and lands them on the target.
    d["warm_start"] = {"kind": "constant", "signs": [-1, 1]}
    # (The evaders merge, 1.0 apart -> a bounce at 0.06 -> 0.1, where the short-range repulsion
    # ~ 1/r^3 is singular: IPOPT's default theta_max_fact let it wander for > 1000 iterations; gbr's
    # guidance default, ocp.tuning.THETA_MAX_FACT, keeps it near the dynamics.)
    return d


def fig11():
    d = doc("stabilize-one-driver", "fig11",
            "simus8-0: stabilisation at (1, 1), 1x1, u_d = (-1, 0), u_e = (0, 0), friction 10, delta_1 = delta_3 = 0.01, "
            "t_f = 60; paper: final error 0.12362, running 229.0", [[-1.0, 0.0]], ORIGIN, friction=10.0)
    return d | stabilization([1.0, 1.0], 0.01, 60.0, intervals=200)


def fig12():
    d = doc("stabilize-two-drivers", "fig12",
            "simus8-1: stabilisation at (1, 1), 2x1, u_d = (-1, 1), (1, -1), u_e = (0, 0), friction 10, "
            "delta_1 = delta_3 = 0.01, t_f = 60; paper: final error 0.01340, running 187.7",
            [[-1.0, 1.0], [1.0, -1.0]], ORIGIN, friction=10.0)
    return d | stabilization([1.0, 1.0], 0.01, 60.0, intervals=200)


def fig12_fine():
    # Evidence for fig12's note: a local error 2000 times smaller leaves the re-simulation drifting as far.
    d = variant(fig12(), "stabilize-two-drivers-fine", "fig12-fine",
                 "simus8-1 as fig12, by multiple shooting with 16 RK4 substeps per interval (K = 200): a far smaller transcription "
                 "error, to show that the open-loop drift comes from the unstable balance, not the grid")
    d["method"] = {"transcription": "multiple-shooting", "intervals": 200, "substeps": 16}
    return d


FOUR_DRIVERS = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
# The herds are solved in the reduced space: at 4 x 16 it reaches collocation's optimum (J within 1e-6)
# in less than half the time (docs/large-herds.md); K = 100 with 4 RK4 substeps.
HERD_METHOD = {"transcription": "single-shooting", "intervals": 100, "substeps": 4}


def fig13():
    d = doc("stabilize-four-drivers", "fig13",
            "simus8: stabilisation at (1, 1), 4x1, u_d = (+-1, 0), (0, +-1), u_e = (0, 0), friction 10, "
            "delta_1 = delta_3 = 0.1, t_f = 40; paper: final error 0.001306, running 13.94", FOUR_DRIVERS, ORIGIN, friction=10.0)
    return d | stabilization([1.0, 1.0], 0.1, 40.0)


def fig13_sum():
    # The paper's Figure 13 pair is the optimum of the cost with the driver sums not divided by M
    # (results/README.md); K = 200 as fig11 and fig12 (fig13-sum-k100 and -k400 are its grid checks).
    d = variant(fig13(), "stabilize-four-drivers-summed", "fig13-sum",
                 "simus8 as fig13 with the driver sums of the cost not divided by M (driver_terms = \"sum\": delta_1 sum_j int kappa_c_j^2 "
                 "and delta_3 sum_j int |u_dj - u_f|^2 + |u_dj'|^2), K = 200; paper: final error 0.001306, running 13.94")
    d["objective"]["driver_terms"] = "sum"
    d["method"]["intervals"] = 200
    return d


def fig14():
    d = doc("stabilize-herd", "fig14",
            "simus9: stabilisation at (1, 1), 4x16, drivers as simus8, 16 evaders uniform in [-0.2, 0.2]^2 (seed 0), "
            "friction 10, delta_1 = delta_3 = 0.1, t_f = 40; warm start: the barycenter's 4x1 solution; pictures only", FOUR_DRIVERS, HERD16, friction=10.0)
    return d | stabilization([1.0, 1.0], 0.1, 40.0, herd=True) | {"method": HERD_METHOD}


def fig15():
    d = doc("stabilize-herd-no-flocking", "fig15",
            "simus10: as simus9 (fig14) without flocking (psi_e = 0); pictures only", FOUR_DRIVERS, HERD16, friction=10.0, flocking=False)
    return d | stabilization([1.0, 1.0], 0.1, 40.0, herd=True) | {"method": HERD_METHOD}


def fig16(variant):
    base = fig6() if variant == "a" else two_drivers("a")
    who = "one driver, set-up of simus3 (fig6)" if variant == "a" else "two drivers, set-up of simus5 (fig8a)"
    numbers = "; paper: cost 6.0734, control time 7.582 (not reproduced by the law as printed)" if variant == "a" else ""
    base["name"] = "feedback-one-driver" if variant == "a" else "feedback-two-drivers"
    base["figure"] = "fig16" + variant
    base["description"] = f"feedback0: feedback law (feedback1), gain 3, kappa_p = 1, {who}, target (-1, 1), simulated to t = 12{numbers}"
    base.pop("warm_start", None)
    base["schedule"] = {"kind": "feedback", "final_time": 12.0, "gain": 3.0}
    return base


# Where a feedback run stops (schedule.stop = "arrival", the default; models.Trajectory.closest_approach's rule).
ARRIVAL = "the barycenter's first pass within the reach tolerance of the target"


def herd_feedback(name, alias, description, drivers, final_time, release=None):
    d = doc(name, alias, description, drivers, HERD16)
    d["objective"] = {"kind": "guidance", "target": [4.0, 4.0]}
    d["schedule"] = {"kind": "feedback", "final_time": final_time, "gain": 3.0}
    if release is not None:
        d["schedule"]["release"] = release
    return d


def fig17():
    return herd_feedback("feedback-herd", "fig17",
                          "feedback1: 1x16, evaders uniform in [-0.2, 0.2]^2 (seed 0), target (4, 4), feedback gain 3, run until its arrival "
                          f"({ARRIVAL}) or t = 25; driver at (-1, -1) (not given by the paper); the herd radius grows",
                          [[-1.0, -1.0]], 25.0)


def fig18():
    return herd_feedback("feedback-herd-release", "fig18",
                          "feedback3: as feedback1 (fig17) plus the release hysteresis feedback2 (release above herd radius 0.3, "
                          "resume below 0.27), until its arrival or t = 25; driver at (-1, -1) (not given by the paper); the herd radius is held",
                          [[-1.0, -1.0]], 25.0, [0.3, 0.27])


def fig17_optimal():
    """fig17's set-up as an optimal control problem: the one driver leads the herd of 16 to (4, 4) in minimum time, solved in
    the reduced space (only the controls and t_f are unknowns), from the feedback law's controls."""
    d = fig17()
    law = d.pop("schedule")
    d["name"], d["figure"] = "optimal-one-driver-herd", "fig17-optimal"
    d["description"] = ("the optimal-control counterpart of feedback1 (fig17): 1x16, driver (-1, -1), evaders uniform in [-0.2, 0.2]^2 (seed 0, "
                        "at least 0.04 apart), target (4, 4), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]")
    d |= guidance([4.0, 4.0], 0.001, 0.01, [0.5, 30.0])
    d["warm_start"] = {"kind": "feedback", "gain": law["gain"]}
    d["method"] = {"transcription": "single-shooting", "intervals": 40}
    return d


def off_line(factory, alias: str, name_suffix: str = "-off-line"):
    """fig17/fig18 with the driver at (-1, 0), off the line from the herd to the target (4, 4): fig17's (-1, -1)
    lies on that line, where feedback1's circumvention barely acts (its kappa_c stays near 0: a pure pursuit)."""
    d = factory()
    d["name"] += name_suffix
    d["figure"] = alias
    d["agents"]["drivers"] = [[-1.0, 0.0]]
    d["description"] = d["description"].split("; driver at (-1, -1)")[0] + (
        "; driver at (-1, 0), off the line from the herd to the target, so that feedback1 acts")
    return d


def fig19():
    return herd_feedback("feedback-three-drivers-release", "fig19",
                          "feedback4: 3x16, drivers (-1, 0), (-1, -2), (0, -1), evaders uniform in [-0.2, 0.2]^2 (seed 0), "
                          "target (4, 4), feedback1 + release [0.3, 0.27], until its arrival or t = 25; "
                          "paper: the herd radius (its \"diameter\") exceeds 0.3 near t = 12",
                          [[-1.0, 0.0], [-1.0, -2.0], [0.0, -1.0]], 25.0, [0.3, 0.27])


def fig19_optimal():
    """fig19's set-up as an optimal control problem: the three drivers lead the herd to (4, 4) in minimum time, solved in the
    reduced space from the controls of fig19's feedback law without its release.  No radius constraint: held within 0.3 by a
    collocation path constraint the optimum never touched, and that solve did not verify at K = 40 (problems/notes/fig19-optimal.md);
    the comparison with the law reports the herd's largest radius instead."""
    d = fig19()
    law = d.pop("schedule")
    d["name"], d["figure"] = "optimal-three-drivers-herd", "fig19-optimal"
    d["description"] = ("the optimal-control counterpart of feedback4 (fig19): 3x16, drivers (-1, 0), (-1, -2), (0, -1), evaders uniform in "
                        "[-0.2, 0.2]^2 (seed 0, at least 0.04 apart), target (4, 4), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]")
    d |= guidance([4.0, 4.0], 0.001, 0.01, [0.5, 30.0])
    # The law without its release: from the law with it IPOPT ends in a local optimum slower than the law itself.
    d["warm_start"] = {"kind": "feedback", "gain": law["gain"]}
    d["method"] = {"transcription": "single-shooting", "intervals": 40}
    return d


# The paper's reading of the feedback herds: the herd's radius first passes 0.3 near t = 5 with one driver (feedback3,
# fig18) and near t = 12 with three (feedback4, fig19).
PAPER_RADIUS_FIRST_PASS = {"fig18": 5.0, "fig19": 12.0}
