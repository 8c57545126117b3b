"""The paper's experiments as named problems (their set-ups and numbers: docs/model.md and results/README.md).

Each named problem is a factory that returns a :class:`problems.spec.ProblemSpec`
(validated exactly as a problem file is), reachable by a descriptive name
(``min-time``), by the number of its figure in the paper (``fig7``), and by the
paper's own label (``simus4``).  A bare ``figN`` of a two-variant figure
(``fig1``, ``fig8``, ``fig9``, ``fig10``, ``fig16``) names a scenario:
:func:`scenario` lists its variants, :func:`get` refuses it with a message that
names them.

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
import difflib
import math
import re
from dataclasses import dataclass
from typing import Callable

from .schema import ProblemFileError
from .spec import ProblemSpec
from .tomlfile import from_dict

__all__ = ["get", "names", "entries", "scenario", "scenarios", "aliases", "notes", "comparisons", "UnknownProblemError", "PAPER_NUMBERS",
           "CAPTION_SPLITS", "caption_split", "COMPARISONS", "Comparison", "MISMATCH"]


class UnknownProblemError(ProblemFileError):
    """No named problem has this name; the message lists close matches or the variants of a bare ``figN``."""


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


def _doc(name, alias, description, drivers, evaders, *, kernels="ko-zuazua-2020", friction=2.0, flocking=True):
    return {
        "name": name,
        "description": description,
        "figure": alias,
        "model": {"kernels": kernels, "friction": friction, "flocking": flocking},
        "agents": {"drivers": drivers, "evaders": copy.deepcopy(evaders)},
    }


def _guidance(target, delta_running, delta_time, bounds):
    return {
        "objective": {"kind": "guidance", "target": target, "delta_running": delta_running, "delta_time": delta_time},
        "horizon": {"final_time": "free", "bounds": bounds},
    }


def _stabilization(target, delta, final_time, herd=False, intervals=100):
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


def _fig1a():
    d = _doc("multi-circumvention", "fig1a",
             "fig. multi (left): 1 driver, 5 evaders, circumvention kappa_p = 1, kappa_c = 1 on [0, 15] -> rotation; "
             "initial data not given by the paper: driver at (-3, 0), evaders on a pentagon of radius 0.1 about the origin",
             SIMUS1_DRIVERS, PENTAGON)
    d["schedule"] = {"kind": "constant", "final_time": 15.0, "kappa_p": 1.0, "kappa_c": 1.0}
    return d


def _fig1b():
    d = _doc("multi-circumvention-then-pursuit", "fig1b",
             "fig. multi (right): as fig1a but kappa_c = 1 on [0, 10], then 0 (pursuit) until 15 -> linear motion; "
             "initial data not given by the paper: driver at (-3, 0), evaders on a pentagon of radius 0.1 about the origin",
             SIMUS1_DRIVERS, PENTAGON)
    d["schedule"] = {"kind": "piecewise", "final_time": 15.0, "times": [0.0, 10.0, 15.0], "kappa_p": [[1.0, 1.0]], "kappa_c": [[1.0, 0.0]]}
    return d


def _fig3():
    d = _doc("off-bang-off", "fig3",
             "simus1: off-bang-off control, kappa_c = 1 on [2, t_off], u_d = (-3, 0), u_e = (0, 0), target (-1, 1); "
             "paper: t_off = 9.256, t_f = 13.0421 (refit t_off, t_f with ocp.fit_off_bang_off)",
             SIMUS1_DRIVERS, ORIGIN)
    d |= _guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 20.0])
    d["warm_start"] = {"kind": "off-bang-off", "t_on": 2.0, "kappa_c": 1.0}
    d["schedule"] = {"kind": "off-bang-off", "final_time": 13.0421, "kappa_p": 1.0, "kappa_c": 1.0, "t_on": 2.0, "t_off": 9.256}
    return d


def _fig4():
    d = _doc("multi-target", "fig4",
             "multi_target: one evader led through 6 waypoints by concatenated off-bang-off controls; "
             "initial data not given by the paper: as simus1 (u_d = (-3, 0), u_e = (0, 0)); picture only",
             SIMUS1_DRIVERS, ORIGIN)
    # The paper's method is the chain; the multi-phase OCP it warm-starts is solved beside it (fig4-multiphase reports that).
    d["objective"] = {"kind": "waypoints", "waypoints": [[3.0, 3.0], [4.5, 5.0], [6.0, 1.0], [9.0, 3.0], [7.5, 5.0], [6.0, 7.0]],
                      "primary": "off-bang-off"}
    d["controls"] = {"pursuit": [1.0, 1.0], "circumvention": [-5.0, 5.0]}  # kappa_p = 1, as in the off-bang-off construction
    return d


def _variant(base: dict, name: str, alias: str, description: str) -> dict:
    """A variant of a catalogue document: its own name, alias and description (the caller changes the rest)."""
    base["name"], base["figure"], base["description"] = name, alias, description
    return base


def _fig4_multiphase():
    d = _variant(_fig4(), "multi-target-multiphase", "fig4-multiphase",
                 "multi_target as fig4, reporting the multi-phase OCP through the 6 waypoints (time and running cost priced), "
                 "warm-started from the paper's off-bang-off chain")
    d["objective"]["primary"] = "multiphase"
    return d


def _fixed_time(factory, alias, final_time, intervals=None, suffix="-fixed-time"):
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


def _grid(factory, alias, intervals):
    """An experiment on another grid (K intervals): the grid checks its note cites."""
    d = factory()
    base = d["figure"]
    first = re.sub(r", K = \d+", "", d["description"].split(";")[0])  # the base's grid is not this one's
    d = _variant(d, f"{d['name']}-k{intervals}", alias, f"{first}; on K = {intervals} (the grid check of {base})")
    d["method"] = {**d.get("method", {}), "intervals": intervals}
    return d


def _fig5():
    d = _doc("constant-control", "fig5",
             "simus2: constant control kappa_p = 1, kappa_c = 0.9094 for t_f = 8.555 (the fit with the paper's kernels) "
             "brings the evader to (-1, 1); paper's text: running cost 7.0682, t_f 8.5467",
             SIMUS1_DRIVERS, ORIGIN)
    d |= _guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    d["schedule"] = {"kind": "constant", "final_time": 8.555, "kappa_p": 1.0, "kappa_c": 0.9094}
    return d


def _fig5_escobedo():
    d = _doc("constant-control-escobedo", "fig5-escobedo",
             "simus2 caption: constant control kappa_c = 1.5662 for t_f = 5.1727, which reaches (-1, 1) with the "
             "escobedo-2016 kernels (not the paper's)",
             SIMUS1_DRIVERS, ORIGIN, kernels="escobedo-2016")
    d |= _guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    d["schedule"] = {"kind": "constant", "final_time": 5.1727, "kappa_p": 1.0, "kappa_c": 1.5662}
    return d


def _fig5_caption():
    # Evidence for fig5's note: the caption's pair simulated with the paper's own kernels misses (-1, 1).
    d = _doc("constant-control-caption", "fig5-caption",
             "simus2 caption's constant control kappa_c = 1.5662 for t_f = 5.1727 simulated with the paper's kernels "
             "(ko-zuazua-2020): where the evader ends", SIMUS1_DRIVERS, ORIGIN)
    d["schedule"] = {"kind": "constant", "final_time": 5.1727, "kappa_p": 1.0, "kappa_c": 1.5662}
    return d


def _fig6():
    d = _doc("min-running-cost", "fig6",
             "simus3: 1x1, minimum running cost delta = (0.001, 0), target (-1, 1); t_f free in [0.5, 12] "
             "(delta_2 = 0 prices no time: t_f drifts to its upper bound); paper: running 4.8546, t_f 8.4470",
             SIMUS1_DRIVERS, ORIGIN)
    d |= _guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    return d


def _fig7():
    d = _doc("min-time", "fig7",
             "simus4: 1x1, minimum time delta = (0.001, 0.01), target (-1, 1), t_f free in [0.5, 12]; "
             "paper: t_f 6.9884, running 6.9923, kappa_p = 1",
             SIMUS1_DRIVERS, ORIGIN)
    d |= _guidance([-1.0, 1.0], 0.001, 0.01, [0.5, 12.0])
    d["warm_start"] = {"kind": "constant"}
    return d


def _two_drivers(variant):
    alias = "fig8" + variant
    if variant == "a":
        d = _doc("two-drivers-running-cost", alias,
                 "simus5 (running cost): 2x1, u_d = (-3, +-0.5), target (-1, 1), delta = (0.001, 0), t_f free in [0.5, 15]; "
                 "paper: t_f 10.1166, running 3.0268", [[-3.0, 0.5], [-3.0, -0.5]], ORIGIN)
        d |= _guidance([-1.0, 1.0], 0.001, 0.0, [0.5, 15.0])
    else:
        d = _doc("two-drivers-min-time", alias,
                 "simus5 (minimum time): 2x1, u_d = (-3, +-0.5), target (-1, 1), delta = (0.001, 0.01), t_f free in [0.5, 15]; "
                 "paper: t_f 6.9578, running 5.6042", [[-3.0, 0.5], [-3.0, -0.5]], ORIGIN)
        d |= _guidance([-1.0, 1.0], 0.001, 0.01, [0.5, 15.0])
    # fig8b starts from pure pursuit (t_f mid-bounds): of the multi-start's starts it reaches the best optimum known
    # (results/README.md, local optima), where the constant-control fit stops at a worse one.
    d["warm_start"] = {"kind": "constant"} if variant == "a" else {"kind": "constant", "kappa_c": 0.0, "final_time": 7.75}
    return d


def _opposite_drivers(variant):
    alias = "fig9" + variant
    what = ("running cost", "(0.001, 0)", "running-cost") if variant == "a" else ("minimum time", "(0.001, 0.01)", "min-time")
    d = _doc(f"two-drivers-opposite-{what[2]}", alias,
             f"simus6 ({what[0]}): 2x1, u_d = (-2, -2), (2, -2), u_e = (0, 0), target (0, -3) (the caption's; the text says "
             f"(-3, 0)), delta = {what[1]}, t_f free in [0.5, 15]; paper: symmetric kappa_c, kappa_p = 1; "
             "warm start: a hand guess, kappa_c = -1.5 / +1.5 on [0, 4] then 0 until 10.58",
             [[-2.0, -2.0], [2.0, -2.0]], ORIGIN)
    d |= _guidance([0.0, -3.0], 0.001, 0.0 if variant == "a" else 0.01, [0.5, 15.0])
    d["warm_start"] = {"kind": "piecewise", "times": [0.0, 4.0, 10.58], "kappa_p": [[1.0, 1.0], [1.0, 1.0]], "kappa_c": [[-1.5, 0.0], [1.5, 0.0]]}
    return d


def _two_by_two(variant):
    alias = "fig10" + variant
    what = ("running cost", "(0.01, 0)", "running-cost") if variant == "a" else ("minimum time", "(0.01, 0.1)", "min-time")
    d = _doc(f"two-by-two-{what[2]}", alias,
             f"simus7 ({what[0]}): 2x2, u_d = (-4, +-3), u_e = (-2, +-0.5), target (2, 0) (the caption's; the text says (0, 0)), "
             f"delta = {what[1]}, t_f free in [0.5, 15]; warm start: mirrored constant kappa_c (-c for the upper driver, +c for the "
             f"lower, c and t_f fitted); pictures only",
             [[-4.0, 3.0], [-4.0, -3.0]], [[-2.0, 0.5], [-2.0, -0.5]])
    d |= _guidance([2.0, 0.0], 0.01, 0.0 if variant == "a" else 0.1, [0.5, 15.0])
    # Pure pursuit (kappa_c = 0) puts the drivers between the evaders and splits the herd (its
    # barycenter stops at x = 0.63); a common kappa_c turns both drivers the same way.  Mirrored
    # kappa_c = -c, +c (c = 0.18, t_f = 10.85 by the fit) gathers the evaders and lands them on the target.
    d["warm_start"] = {"kind": "constant", "signs": [-1, 1]}
    # (The evaders merge, 1.0 apart -> a bounce at 0.06 -> 0.1, where the short-range repulsion
    # ~ 1/r^3 is singular: IPOPT's default theta_max_fact let it wander for > 1000 iterations; gbr's
    # guidance default, ocp.tuning.THETA_MAX_FACT, keeps it near the dynamics.)
    return d


def _fig11():
    d = _doc("stabilize-one-driver", "fig11",
             "simus8-0: stabilisation at (1, 1), 1x1, u_d = (-1, 0), u_e = (0, 0), friction 10, delta_1 = delta_3 = 0.01, "
             "t_f = 60; paper: final error 0.12362, running 229.0", [[-1.0, 0.0]], ORIGIN, friction=10.0)
    return d | _stabilization([1.0, 1.0], 0.01, 60.0, intervals=200)


def _fig12():
    d = _doc("stabilize-two-drivers", "fig12",
             "simus8-1: stabilisation at (1, 1), 2x1, u_d = (-1, 1), (1, -1), u_e = (0, 0), friction 10, "
             "delta_1 = delta_3 = 0.01, t_f = 60; paper: final error 0.01340, running 187.7",
             [[-1.0, 1.0], [1.0, -1.0]], ORIGIN, friction=10.0)
    return d | _stabilization([1.0, 1.0], 0.01, 60.0, intervals=200)


def _fig12_fine():
    # Evidence for fig12's note: a local error 2000 times smaller leaves the re-simulation drifting as far.
    d = _variant(_fig12(), "stabilize-two-drivers-fine", "fig12-fine",
                 "simus8-1 as fig12, by multiple shooting with 16 RK4 substeps per interval (K = 200): a far smaller transcription "
                 "error, to show that the open-loop drift comes from the unstable balance, not the grid")
    d["method"] = {"transcription": "multiple-shooting", "intervals": 200, "substeps": 16}
    return d


FOUR_DRIVERS = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
# The herds are solved in the reduced space: at 4 x 16 it reaches collocation's optimum (J within 1e-6)
# in less than half the time (docs/large-herds.md); K = 100 with 4 RK4 substeps.
HERD_METHOD = {"transcription": "single-shooting", "intervals": 100, "substeps": 4}


def _fig13():
    d = _doc("stabilize-four-drivers", "fig13",
             "simus8: stabilisation at (1, 1), 4x1, u_d = (+-1, 0), (0, +-1), u_e = (0, 0), friction 10, "
             "delta_1 = delta_3 = 0.1, t_f = 40; paper: final error 0.001306, running 13.94", FOUR_DRIVERS, ORIGIN, friction=10.0)
    return d | _stabilization([1.0, 1.0], 0.1, 40.0)


def _fig13_sum():
    # The paper's Figure 13 pair is the optimum of the cost with the driver sums not divided by M
    # (results/README.md); K = 200 as fig11 and fig12 (fig13-sum-k100 and -k400 are its grid checks).
    d = _variant(_fig13(), "stabilize-four-drivers-summed", "fig13-sum",
                 "simus8 as fig13 with the driver sums of the cost not divided by M (driver_terms = \"sum\": delta_1 sum_j int kappa_c_j^2 "
                 "and delta_3 sum_j int |u_dj - u_f|^2 + |u_dj'|^2), K = 200; paper: final error 0.001306, running 13.94")
    d["objective"]["driver_terms"] = "sum"
    d["method"]["intervals"] = 200
    return d


def _fig14():
    d = _doc("stabilize-herd", "fig14",
             "simus9: stabilisation at (1, 1), 4x16, drivers as simus8, 16 evaders uniform in [-0.2, 0.2]^2 (seed 0), "
             "friction 10, delta_1 = delta_3 = 0.1, t_f = 40; warm start: the barycenter's 4x1 solution; pictures only", FOUR_DRIVERS, HERD16, friction=10.0)
    return d | _stabilization([1.0, 1.0], 0.1, 40.0, herd=True) | {"method": HERD_METHOD}


def _fig15():
    d = _doc("stabilize-herd-no-flocking", "fig15",
             "simus10: as simus9 (fig14) without flocking (psi_e = 0); pictures only", FOUR_DRIVERS, HERD16, friction=10.0, flocking=False)
    return d | _stabilization([1.0, 1.0], 0.1, 40.0, herd=True) | {"method": HERD_METHOD}


def _fig16(variant):
    base = _fig6() if variant == "a" else _two_drivers("a")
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


def _herd_feedback(name, alias, description, drivers, final_time, release=None):
    d = _doc(name, alias, description, drivers, HERD16)
    d["objective"] = {"kind": "guidance", "target": [4.0, 4.0]}
    d["schedule"] = {"kind": "feedback", "final_time": final_time, "gain": 3.0}
    if release is not None:
        d["schedule"]["release"] = release
    return d


def _fig17():
    return _herd_feedback("feedback-herd", "fig17",
                          "feedback1: 1x16, evaders uniform in [-0.2, 0.2]^2 (seed 0), target (4, 4), feedback gain 3, run until its arrival "
                          f"({ARRIVAL}) or t = 25; driver at (-1, -1) (not given by the paper); the herd radius grows",
                          [[-1.0, -1.0]], 25.0)


def _fig18():
    return _herd_feedback("feedback-herd-release", "fig18",
                          "feedback3: as feedback1 (fig17) plus the release hysteresis feedback2 (release above herd radius 0.3, "
                          "resume below 0.27), until its arrival or t = 25; driver at (-1, -1) (not given by the paper); the herd radius is held",
                          [[-1.0, -1.0]], 25.0, [0.3, 0.27])


def _fig17_optimal():
    """fig17's set-up as an optimal control problem: the one driver leads the herd of 16 to (4, 4) in minimum time, solved in
    the reduced space (only the controls and t_f are unknowns), from the feedback law's controls."""
    d = _fig17()
    law = d.pop("schedule")
    d["name"], d["figure"] = "optimal-one-driver-herd", "fig17-optimal"
    d["description"] = ("the optimal-control counterpart of feedback1 (fig17): 1x16, driver (-1, -1), evaders uniform in [-0.2, 0.2]^2 (seed 0, "
                        "at least 0.04 apart), target (4, 4), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]")
    d |= _guidance([4.0, 4.0], 0.001, 0.01, [0.5, 30.0])
    d["warm_start"] = {"kind": "feedback", "gain": law["gain"]}
    d["method"] = {"transcription": "single-shooting", "intervals": 40}
    return d


def _off_line(factory, alias: str, name_suffix: str = "-off-line"):
    """fig17/fig18 with the driver at (-1, 0), off the line from the herd to the target (4, 4): fig17's (-1, -1)
    lies on that line, where feedback1's circumvention barely acts (its kappa_c stays near 0: a pure pursuit)."""
    d = factory()
    d["name"] += name_suffix
    d["figure"] = alias
    d["agents"]["drivers"] = [[-1.0, 0.0]]
    d["description"] = d["description"].split("; driver at (-1, -1)")[0] + (
        "; driver at (-1, 0), off the line from the herd to the target, so that feedback1 acts")
    return d


def _fig19():
    return _herd_feedback("feedback-three-drivers-release", "fig19",
                          "feedback4: 3x16, drivers (-1, 0), (-1, -2), (0, -1), evaders uniform in [-0.2, 0.2]^2 (seed 0), "
                          "target (4, 4), feedback1 + release [0.3, 0.27], until its arrival or t = 25; "
                          "paper: the herd radius (its \"diameter\") exceeds 0.3 near t = 12",
                          [[-1.0, 0.0], [-1.0, -2.0], [0.0, -1.0]], 25.0, [0.3, 0.27])


def _fig19_optimal():
    """fig19's set-up as an optimal control problem: the three drivers lead the herd to (4, 4) in minimum time, solved in the
    reduced space from the controls of fig19's feedback law without its release.  No radius constraint: held within 0.3 by a
    collocation path constraint the optimum never touched, and that solve did not verify at K = 40 (problems/notes/fig19-optimal.md);
    the comparison with the law reports the herd's largest radius instead."""
    d = _fig19()
    law = d.pop("schedule")
    d["name"], d["figure"] = "optimal-three-drivers-herd", "fig19-optimal"
    d["description"] = ("the optimal-control counterpart of feedback4 (fig19): 3x16, drivers (-1, 0), (-1, -2), (0, -1), evaders uniform in "
                        "[-0.2, 0.2]^2 (seed 0, at least 0.04 apart), target (4, 4), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]")
    d |= _guidance([4.0, 4.0], 0.001, 0.01, [0.5, 30.0])
    # The law without its release: from the law with it IPOPT ends in a local optimum slower than the law itself.
    d["warm_start"] = {"kind": "feedback", "gain": law["gain"]}
    d["method"] = {"transcription": "single-shooting", "intervals": 40}
    return d


# An optimum and the feedback law it is compared with (gbr compare NAME: time to target and the largest herd radius of each).
COUNTERPARTS = {"fig17-optimal": "fig17", "fig19-optimal": "fig19"}
# Where gbr reproduce writes each of those comparisons: fig19-optimal-vs-fig19.
HELD = {f"{ref}-vs-{law}": ref for ref, law in COUNTERPARTS.items()}


# --------------------------------------------------------------------------- herding in a world (gbr's own scenarios)

POND = {"shape": "circle", "center": [-0.25, 0.75], "radius": 0.3, "name": "pond"}


def _obstacle(agents: str = "evaders"):
    """Figure 7's set-up with a circular pond across its optimal path (which bulges north-east of the straight line: a pond
    on that line would never be touched), kept out of by the evader (or, ``agents = "both"``, by the driver too)."""
    d = _fig7()
    alias = "obstacle" if agents == "evaders" else f"obstacle-{agents}"
    d["name"], d["figure"] = alias, alias
    who = "the evader" if agents == "evaders" else "the evader and the driver"
    d["description"] = (f"simus4 (fig7) with a circular pond, centre (-0.25, 0.75), radius 0.3, across its optimal path, that {who} "
                        "keeps out of: 1x1, minimum time delta = (0.001, 0.01), target (-1, 1), t_f free in [0.5, 12]")
    d["world"] = {"obstacles": [POND | {"agents": agents}]}
    return d


HERD8 = HERD16 | {"count": 8}
GATE_DRIVERS = [[-0.8, -0.5], [-0.8, 0.0], [-0.8, 0.5]]
FOUR_GATE_DRIVERS = [[-0.8, -0.6], [-0.8, -0.2], [-0.8, 0.2], [-0.8, 0.6]]


def gate_fences(post: float) -> list:
    """The fence along x = 1.5 (thickness 0.02) with a gate from y = -post to post: two segments."""
    return [{"start": [1.5, -3.0], "end": [1.5, -post], "thickness": 0.02}, {"start": [1.5, post], "end": [1.5, 3.0], "thickness": 0.02}]


# The gate's posts: the herd of 8 passes a gate from -0.235 to 0.235 without touching it (it contracts on its own as the
# drivers push it: both fences' multipliers vanish, problems/notes/gate.md), so its gate is
# narrower, and both posts are active; the herd of 16 touches both posts of that wider gate.
GATE_POST = 0.14
GATE_PEN = {"shape": "rectangle", "center": [2.1, 0.0], "width": 0.8, "height": 0.8}


def _gate(count: int = 8, drivers=GATE_DRIVERS, intervals: int = 40, post: float = GATE_POST):
    """A herd (fig14's draw, ``count`` evaders) led in minimum time through a gate in a straight fence across its way -- from
    y = -post to post, narrower than the herd's initial spread (its radius 0.29, so it must contract to pass) -- into a pen
    behind the fence."""
    alias = "gate" if count == 8 else f"gate-{count}"
    d = _doc(alias, alias, f"herding through a gate: {len(drivers)}x{count}, evaders uniform in [-0.2, 0.2]^2 (seed 0, at least 0.04 apart), "
             f"a fence along x = 1.5 (thickness 0.02) with a gate from y = {-post:g} to {post:g}, a square pen 0.8 wide centred on (2.1, 0) that every evader is in "
             "at t_f, target (2.1, 0), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]", drivers, HERD8 | {"count": count})
    d |= _guidance([2.1, 0.0], 0.001, 0.01, [0.5, 30.0])
    d["world"] = {"fences": gate_fences(post), "pen": dict(GATE_PEN)}
    d["method"] = {"transcription": "collocation", "intervals": intervals}
    return d


# The corridor: centre line from (-1.5, 0) east to (2, 0), then north to (2, 2.5), 0.9 wide (about three radii of the herd's
# initial spread, 0.29).  Each wall is a solid block CORRIDOR_WALL thick on the corridor's outer side, not a thin fence: a thin
# fence is a two-sided keep-out, and an agent of the warm start that has crossed one sits on it with no gradient back (IPOPT
# ends infeasible); a block's keep-out is one-sided and pushes a straying agent back in.  The inner
# wall is two blocks meeting at the bend's inner corner (1.55, 0.45), the outer wall two meeting at (2.45, -0.45).
CORRIDOR_WALL = 0.3


def corridor_walls(half_width: float = 0.45, thickness: float = CORRIDOR_WALL) -> list:
    """The corridor's four wall blocks (rectangles), the centre line from (-1.5, 0) east to (2, 0) then north to (2, 2.5),
    ``half_width`` either side of it."""
    h, t = half_width, thickness
    return [
        {"name": "south-wall", "shape": "rectangle", "center": [(-1.5 + 2 + h + t) / 2, -h - t / 2], "width": 3.5 + h + t, "height": t},
        {"name": "east-wall", "shape": "rectangle", "center": [2 + h + t / 2, (-h - t + 2.5) / 2], "width": t, "height": 2.5 + h + t},
        {"name": "north-wall", "shape": "rectangle", "center": [(-1.5 + 2 - h) / 2, h + t / 2], "width": 3.5 - h, "height": t},
        {"name": "west-wall", "shape": "rectangle", "center": [2 - h - t / 2, (h + 2.5) / 2], "width": t, "height": 2.5 - h},
    ]


CORRIDOR_WALLS = corridor_walls()
# One driver behind the herd on the corridor's centre line.  Three drivers repel each other (psi_d) across a corridor this
# narrow: side by side they are pushed through its walls whatever their controls, and staggered no start tried ended in
# an optimum with every agent kept out (problems/notes/corridor.md).
CORRIDOR_DRIVERS = [[-1.1, 0.0]]


def _corridor():
    d = _doc("corridor", "corridor", "herding along a corridor with one right-angle bend: 1x8, driver (-1.1, 0), "
             "evaders uniform in [-0.2, 0.2]^2 (seed 0, at least 0.04 apart), walls (solid blocks on the corridor's outer sides, kept out of "
             "by the driver and the evaders) east from behind the herd to the bend, then north past the target (2, 2.2), minimum "
             "time delta = (0.001, 0.01), t_f free in [0.5, 30], K = 80 after a solve on K / 2 (method.continuation = 2)", CORRIDOR_DRIVERS, HERD8)
    d |= _guidance([2.0, 2.2], 0.001, 0.01, [0.5, 30.0])
    d["world"] = {"obstacles": [w | {"agents": "both"} for w in copy.deepcopy(CORRIDOR_WALLS)]}
    # Solved on K = 40 first: from the constant fit a solve on K = 80 ends in a slower local optimum.  K = 80's finer points
    # need a smaller back-off, so the refined optimum runs nearer the walls (ocp.terms).
    d["method"] = {"transcription": "collocation", "intervals": 80, "continuation": 2}
    return d


@dataclass(frozen=True)
class _Entry:
    alias: str
    label: str  # the paper's own label (simus4, feedback0, ...); a variant of ours adds a suffix (simus2-escobedo, simus8-summed)
    title: str  # what `gbr list` shows: a few words
    factory: Callable[[], dict]

    def document(self) -> dict:
        return self.factory()


_ENTRIES = [
    _Entry("fig1a", "multi-left", "circumvention with kappa_c = 1: the herd rotates", _fig1a),
    _Entry("fig1b", "multi-right", "circumvention, then pursuit from t = 10: linear motion", _fig1b),
    _Entry("fig3", "simus1", "off-bang-off control fitted to reach (-1, 1)", _fig3),
    _Entry("fig4", "multi_target", "one evader led through six waypoints by off-bang-off controls", _fig4),
    _Entry("fig4-multiphase", "multi_target-multiphase", "as fig4, the multi-phase optimum", _fig4_multiphase),
    _Entry("fig5", "simus2", "constant control fitted to reach (-1, 1)", _fig5),
    _Entry("fig5-escobedo", "simus2-escobedo", "the caption's constant control, escobedo-2016 kernels", _fig5_escobedo),
    _Entry("fig5-caption", "simus2-caption", "the caption's constant control with the paper's kernels (evidence)", _fig5_caption),
    _Entry("fig6", "simus3", "minimum running cost, one driver", _fig6),
    _Entry("fig6-tf", "simus3-fixed", "as fig6, t_f fixed at the paper's 8.447", lambda: _fixed_time(_fig6, "fig6-tf", 8.447)),
    _Entry("fig7", "simus4", "minimum time, one driver", _fig7),
    _Entry("fig8a", "simus5-running", "minimum running cost, two drivers", lambda: _two_drivers("a")),
    _Entry("fig8a-tf", "simus5-running-fixed", "as fig8a, t_f fixed at the paper's 10.1166",
           lambda: _fixed_time(lambda: _two_drivers("a"), "fig8a-tf", 10.1166)),
    _Entry("fig8b", "simus5-time", "minimum time, two drivers", lambda: _two_drivers("b")),
    _Entry("fig8b-tf", "simus5-time-fixed", "as fig8b, t_f fixed at the paper's 6.9578 (K = 300)",
           lambda: _fixed_time(lambda: _two_drivers("b"), "fig8b-tf", 6.9578, intervals=300)),
    _Entry("fig8b-tf-k100", "simus5-time-fixed-k100", "as fig8b-tf on K = 100 (the grid check)",
           lambda: _fixed_time(lambda: _two_drivers("b"), "fig8b-tf-k100", 6.9578, suffix="-fixed-time-k100")),
    _Entry("fig9a", "simus6-running", "minimum running cost, two drivers from opposite sides", lambda: _opposite_drivers("a")),
    _Entry("fig9b", "simus6-time", "minimum time, two drivers from opposite sides", lambda: _opposite_drivers("b")),
    _Entry("fig10a", "simus7-running", "minimum running cost, two drivers and two evaders", lambda: _two_by_two("a")),
    _Entry("fig10b", "simus7-time", "minimum time, two drivers and two evaders", lambda: _two_by_two("b")),
    _Entry("fig11", "simus8-0", "stabilisation at (1, 1), one driver", _fig11),
    _Entry("fig11-k400", "simus8-0-k400", "as fig11 on K = 400 (the grid check)", lambda: _grid(_fig11, "fig11-k400", 400)),
    _Entry("fig12", "simus8-1", "stabilisation at (1, 1), two drivers", _fig12),
    _Entry("fig12-fine", "simus8-1-fine", "as fig12 on a 2000 times finer local error (evidence)", _fig12_fine),
    _Entry("fig13", "simus8", "stabilisation at (1, 1), four drivers", _fig13),
    _Entry("fig13-sum", "simus8-summed", "as fig13, the drivers' cost terms summed (the paper's numbers)", _fig13_sum),
    _Entry("fig13-sum-k100", "simus8-summed-k100", "as fig13-sum on K = 100 (the grid check)", lambda: _grid(_fig13_sum, "fig13-sum-k100", 100)),
    _Entry("fig13-sum-k400", "simus8-summed-k400", "as fig13-sum on K = 400 (the grid check)", lambda: _grid(_fig13_sum, "fig13-sum-k400", 400)),
    _Entry("fig14", "simus9", "stabilisation of a 16-evader herd by four drivers", _fig14),
    _Entry("fig15", "simus10", "as fig14 without flocking", _fig15),
    _Entry("fig16a", "feedback0-one", "the feedback law, one driver", lambda: _fig16("a")),
    _Entry("fig16b", "feedback0-two", "the feedback law, two drivers", lambda: _fig16("b")),
    _Entry("fig17", "feedback1", "the feedback law herding 16 evaders", _fig17),
    _Entry("fig18", "feedback3", "as fig17 with the release hysteresis", _fig18),
    _Entry("fig17-off-line", "feedback1-off-line", "as fig17, the driver off the line behind the herd", lambda: _off_line(_fig17, "fig17-off-line")),
    _Entry("fig18-off-line", "feedback3-off-line", "as fig18, the driver off the line behind the herd", lambda: _off_line(_fig18, "fig18-off-line")),
    _Entry("fig19", "feedback4", "as fig18 with three drivers", _fig19),
    _Entry("fig17-optimal", "feedback1-optimal", "fig17's set-up solved: one driver, the herd to (4, 4) in minimum time", _fig17_optimal),
    _Entry("fig19-optimal", "feedback4-optimal", "fig19's set-up solved: three drivers, the herd to (4, 4) in minimum time", _fig19_optimal),
    _Entry("obstacle", "world-pond", "Figure 7 with a pond across its path", _obstacle),
    _Entry("obstacle-both", "world-pond-both", "as obstacle, the driver keeping out too", lambda: _obstacle("both")),
    _Entry("gate", "world-gate", "a herd of 8 through a gate into a pen", _gate),
    _Entry("gate-16", "world-gate-16", "a herd of 16 through a gate into a pen", lambda: _gate(16, FOUR_GATE_DRIVERS, post=0.235)),
    _Entry("corridor", "world-corridor", "a driver leads a herd of 8 along a corridor with a bend", _corridor),
]

# Bare figN of a two-variant figure: (variant a, its meaning), (variant b, its meaning); and the paper's label.
_SCENARIOS = {
    "fig1": (("fig1a", "left: kappa_c = 1 throughout"), ("fig1b", "right: kappa_c switched off at t = 10"), "multi"),
    "fig8": (("fig8a", RUNNING), ("fig8b", TIME), "simus5"),
    "fig9": (("fig9a", RUNNING), ("fig9b", TIME), "simus6"),
    "fig10": (("fig10a", RUNNING), ("fig10b", TIME), "simus7"),
    "fig16": (("fig16a", "one driver"), ("fig16b", "two drivers"), "feedback0"),
}
_NOT_PROBLEMS = {"fig2": "fig2 is the plot of the kernels f_d, f_e, psi_d, psi_e, not a problem"}


# The paper's reading of the feedback herds: the herd's radius first passes 0.3 near t = 5 with one driver (feedback3,
# fig18) and near t = 12 with three (feedback4, fig19).
PAPER_RADIUS_FIRST_PASS = {"fig18": 5.0, "fig19": 12.0}

# A 1 % friction mismatch: the evaders' friction in the plant of a closed-loop comparison is 1.01 times the model's.
MISMATCH = 1.01


@dataclass(frozen=True)
class Comparison:
    """A named closed-loop comparison (``gbr compare NAME``, run by :mod:`problems.app.mpc`): not a problem, but MPC on
    ``base``'s set-up against ``against`` (its open-loop optimum, or its feedback law), both on a plant whose evaders
    have :data:`MISMATCH` times the model's friction."""

    base: str
    against: str  # "open loop" or "feedback"
    mpc: dict  # the loop's [mpc] table
    method: dict  # [method] overrides of the plans

    @property
    def title(self) -> str:
        return f"{self.base}'s {'open-loop optimum' if self.against == 'open loop' else 'feedback law'} against MPC on a mismatched plant"

    @property
    def description(self) -> str:
        return f"{self.base}'s set-up, {self.against} against MPC, the evaders' friction {MISMATCH:g} x the model's in the plant"


# fig12: the open-loop optimum against MPC; fig16a and fig18: their feedback laws against MPC on the same set-up (a guidance
# problem with the law's target).
COMPARISONS = {
    "fig12-mpc": Comparison("fig12", "open loop", {"step": 0.3}, {}),
    "fig16a-mpc": Comparison("fig16a", "feedback", {"step": 0.1}, {"intervals": 40}),
    # the herd in the reduced space: one step's NLP is the 2 K controls and t_f, whatever the herd
    "fig18-mpc": Comparison("fig18", "feedback", {"step": 1.0}, {"transcription": "single-shooting", "intervals": 40}),
    # a world on the mismatched plant: every evader through the gate, none through the fence (the largest constraint value)
    "gate-mpc": Comparison("gate", "open loop", {"step": 0.5}, {"intervals": 20}),
}

_BY_ALIAS = {e.alias: e for e in _ENTRIES}
_NAMES: dict[str, str] = {}  # descriptive name -> alias, filled lazily (the names live in the documents)


def _names() -> dict[str, str]:
    if not _NAMES:
        for e in _ENTRIES:
            _NAMES[e.document()["name"]] = e.alias
    return _NAMES


def _normalise(name) -> str:
    return str(name).strip().lower().replace("_", "-")


def _resolve(name) -> str:
    """Alias of a named problem, or raise UnknownProblemError (scenarios included)."""
    key = _normalise(name)
    if key in _BY_ALIAS:
        return key
    if key in _names():
        return _names()[key]
    labels = {_normalise(e.label): e.alias for e in _ENTRIES}
    if key in labels:
        return labels[key]
    scen = {s[2]: fig for fig, s in _SCENARIOS.items()}
    if key in scen:
        key = scen[key]
    if key in _SCENARIOS:
        (a, what_a), (b, what_b), _ = _SCENARIOS[key]
        raise UnknownProblemError(f"{key} has two variants: {a} ({what_a}) and {b} ({what_b}); `gbr compare {key}` runs both", key)
    if key in _NOT_PROBLEMS:
        raise UnknownProblemError(_NOT_PROBLEMS[key], key)
    if key in COMPARISONS:
        c = COMPARISONS[key]
        raise UnknownProblemError(f"{key} is a closed-loop comparison ({c.title}), not a problem: `gbr compare {key}` runs it; "
                                  f"`gbr show {c.base}` shows its problem", key)
    choices = list(_BY_ALIAS) + list(_names()) + list(labels) + list(_SCENARIOS) + list(COMPARISONS)
    close = difflib.get_close_matches(key, choices, n=4, cutoff=0.5)
    hint = f"did you mean {', '.join(close)}?" if close else "`gbr list` shows them all"
    raise UnknownProblemError(f"no named problem {name!r}; {hint}", str(name))


def get(name: str, method: dict | None = None) -> ProblemSpec:
    """The named problem ``name`` (descriptive name, figure alias or paper label) as a validated spec.

    Parameters
    ----------
    name : str
        ``"min-time"``, ``"fig7"`` or ``"simus4"`` (case-insensitive).
    method : dict, optional
        Overrides of the ``[method]`` table (``{"transcription": "multiple-shooting", "intervals": 50}``),
        validated like the file's.
    """
    alias = _resolve(name)
    doc = _BY_ALIAS[alias].document()
    if method:
        if not isinstance(method, dict):
            raise ProblemFileError(f"method overrides must be a dict of [method] keys, got {type(method).__name__}", "method")
        doc["method"] = dict(doc.get("method", {})) | dict(method)
    return from_dict(doc, source=f"<named problem {alias}>")


def names() -> list[str]:
    """Descriptive names of every named problem, in the paper's order."""
    return [e.document()["name"] for e in _ENTRIES]


def aliases() -> list[str]:
    """Figure aliases of every named problem, in the paper's order (``fig1a`` ... ``fig19``)."""
    return [e.alias for e in _ENTRIES]


def entries() -> list[dict]:
    """One dict per named problem: ``name``, ``alias``, ``label`` (the paper's), ``title`` (a few words), ``size`` ("MxN"),
    ``kind``, ``description``."""
    out = []
    for e in _ENTRIES:
        spec = from_dict(e.document(), source=f"<named problem {e.alias}>")
        out.append({"name": spec.name, "alias": e.alias, "label": e.label, "title": e.title, "size": spec.size, "kind": spec.kind,
                    "description": spec.description})
    return out


def comparisons() -> list[dict]:
    """One dict per named closed-loop comparison, as :func:`entries` has them (``kind`` "comparison", the base problem's
    ``size``), plus ``base``."""
    out = []
    for alias, c in COMPARISONS.items():
        size = from_dict(_BY_ALIAS[c.base].document(), source=f"<named problem {c.base}>").size
        out.append({"alias": alias, "base": c.base, "size": size, "kind": "comparison", "title": c.title, "description": c.description})
    return out


def scenarios() -> dict[str, tuple[str, str]]:
    """The bare two-variant aliases (``fig8`` -> ``("fig8a", "fig8b")``), which `gbr compare` runs side by side."""
    return {fig: (s[0][0], s[1][0]) for fig, s in _SCENARIOS.items()}


def scenario(name: str) -> list[str]:
    """Figure aliases of a scenario: both variants of a bare two-variant ``figN`` (``fig8`` -> ``[fig8a, fig8b]``),
    or the one alias of a single named problem."""
    key = _normalise(name)
    scen = {s[2]: fig for fig, s in _SCENARIOS.items()}
    key = scen.get(key, key)
    if key in _SCENARIOS:
        return [_SCENARIOS[key][0][0], _SCENARIOS[key][1][0]]
    return [_resolve(name)]


# Why an experiment's numbers differ from the paper (results/README.md's notes): one Markdown paragraph per
# experiment in problems/notes/<alias>.md, wrapped as prose is; its {experiment.key.path:format} placeholders
# are filled in from the summaries by gbr reproduce (problems.app.results_notes).
NOTES_FOLDER = "notes"


def notes() -> dict[str, str]:
    """``{alias: note}`` for every experiment that has a note, in the paper's order; each note is its file's lines
    joined by single spaces (one paragraph), read from the installed package's data."""
    from importlib import resources

    folder = resources.files(__package__).joinpath(NOTES_FOLDER)
    out = {}
    for alias in aliases():
        path = folder.joinpath(f"{alias}.md")
        if path.is_file():
            out[alias] = " ".join(line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip())
    return out
