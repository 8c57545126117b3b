"""The named sweeps of ``gbr sweep NAME``: the paper's seed statistics and the reachable-set map.

Each named sweep is a document in the format of a sweep file (:mod:`problems.sweepfile`
documents it; ``gbr sweep --show NAME`` prints one as TOML), returned by :func:`get` as plain
dicts, so that a named sweep and a file are validated and run by the same code.

* ``fig14-seeds``: Figure 14's stabilisation (4 drivers, a 16-evader herd) solved for 20 seeds of
  the herd's uniform draw: the spread of J, of the miss and of the final error.  A long job
  (about 40 s per solve on 2 cores).
* ``fig18-seeds``, ``fig19-seeds``: the feedback law with the release hysteresis (1 and 3 drivers,
  16 evaders), simulated for 30 seeds: when the herd's radius first passes 0.3 (the paper:
  near t = 5 for Figure 18, t = 12 for Figure 19), how large it gets, when the barycenter arrives.
* ``fig10b-tf``: Figure 10b's minimum-time problem with t_f fixed on a grid 4.5 ... 10: the least J at each
  t_f, which bounds where a better optimum than the free-time one could lie.
* ``tf-bound``: the running-cost experiments with delta_2 = 0 (fig6, fig8a, fig9a, fig10a) for upper bounds
  12 ... 24 of their free t_f: where t_f ends and the running cost at each bound.
* ``reachable-set``: for the 1 x 1 set-up, (i) the evader's position at t = 13.0421 (Figure 3's
  final time) under off-bang-off controls (kappa_p = 1, kappa_c = 1 on [t_on, t_off]) over a grid
  of switching times, and (ii) Figure 7's minimum-time guidance problem (delta = (0.001, 0.01),
  t_f free in [0.5, 30]) solved for a 17 x 17 grid of targets in [-4, 4]^2 around the start:
  which are reached within the tolerance, at what t_f and running cost.  ``map.png`` draws both
  in the plane, coloured by t_off and by t_f, with the start positions marked.
"""

from __future__ import annotations

import copy
import difflib

from .schema import ProblemFileError

__all__ = ["get", "names", "entries", "has", "UnknownSweepError", "REPRODUCE", "TF_BOUND_EXPERIMENTS"]


class UnknownSweepError(ProblemFileError):
    """No named sweep has this name; the message lists close matches."""


# The named sweeps `gbr reproduce` runs by default (fig14-seeds is long: ~15 min on 2 cores).
REPRODUCE = ("fig18-seeds", "fig19-seeds", "reachable-set", "fig10b-tf", "tf-bound")

_SEEDS = 30


def _fig14_seeds():
    return {
        "name": "fig14-seeds",
        "description": "fig14 (4x16 stabilisation at (1, 1)) solved for herd seeds 0..19: spread of J, miss, final error (~40 s a solve)",
        "base": "fig14",
        "command": "solve",
        "wall_limit": 1800,
        "axes": {"agents.evaders.seed": {"seeds": 20}},
    }


def _feedback_seeds(alias, drivers):
    return {
        "name": f"{alias}-seeds",
        "description": f"{alias} (feedback law with release, {drivers}x16, target (4, 4)) simulated for herd seeds 0..{_SEEDS - 1}: "
                       "first time the herd radius passes 0.3, its maximum, the barycenter's arrival",
        "base": alias,
        "command": "simulate",
        "wall_limit": 300,
        "radius_threshold": 0.3,
        "axes": {"agents.evaders.seed": {"seeds": _SEEDS}},
    }


def _reachable_set():
    return {
        "name": "reachable-set",
        "description": "1x1: evader positions at t = 13.0421 under off-bang-off controls (kappa_c = 1) over a grid of (t_on, t_off), "
                       "and fig7's minimum-time OCP over a 17x17 grid of targets in [-4, 4]^2 (t_f free in [0.5, 30]): reached? t_f?",
        "parts": {
            "off-bang-off": {
                "base": "fig3",
                "command": "simulate",
                "invalid": "skip",  # t_off < t_on: the schedule is refused; those grid cells are not run
                "wall_limit": 120,
                "set": {"schedule.kappa_c": 1.0, "schedule.kappa_p": 1.0, "schedule.final_time": 13.0421},
                "axes": {"schedule.t_on": {"range": [0.0, 6.5, 0.5]}, "schedule.t_off": {"range": [0.0, 13.5, 0.5]}},
                "map": {"at": "final", "colour": "schedule.t_off"},
            },
            "targets": {
                "base": "fig7",
                "command": "solve",
                "wall_limit": 300,
                "set": {"horizon.bounds": [0.5, 30.0]},
                "axes": {"objective.target.0": {"linspace": [-4.0, 4.0, 17]}, "objective.target.1": {"linspace": [-4.0, 4.0, 17]}},
                "map": {"at": "target", "colour": "final_time"},
            },
        },
    }


def _fig10b_tf():
    # The lower envelope of fig10b's cost over fixed final times: where (and whether) an optimum below the free-time one could lie.
    return {
        "name": "fig10b-tf",
        "description": "fig10b (2x2, minimum time) with t_f fixed at 4.5, 5.0, ..., 10.0: the least J gbr finds at each t_f",
        "base": "fig10b",
        "command": "solve",
        "wall_limit": 600,
        "axes": {"horizon.final_time": {"range": [4.5, 10.5, 0.5]}},
    }


# The running-cost experiments whose free t_f has no price (delta_2 = 0): t_f runs to its upper bound.
TF_BOUND_EXPERIMENTS = ("fig6", "fig8a", "fig9a", "fig10a")


def _tf_bound():
    # How the free-time answers of the delta_2 = 0 experiments depend on the chosen upper bound of t_f.
    return {
        "name": "tf-bound",
        "description": "fig6, fig8a, fig9a, fig10a (running cost, delta_2 = 0) with the upper bound of t_f at 12, 15, 18, 21, 24: "
                       "where t_f ends and what the running cost is",
        "parts": {alias: {"base": alias, "command": "solve", "wall_limit": 600, "axes": {"horizon.bounds.1": [12.0, 15.0, 18.0, 21.0, 24.0]}}
                  for alias in TF_BOUND_EXPERIMENTS},
    }


_FACTORIES = {
    "fig10b-tf": _fig10b_tf,
    "tf-bound": _tf_bound,
    "fig14-seeds": _fig14_seeds,
    "fig18-seeds": lambda: _feedback_seeds("fig18", 1),
    "fig19-seeds": lambda: _feedback_seeds("fig19", 3),
    "reachable-set": _reachable_set,
}


def _normalise(name) -> str:
    return str(name).strip().lower().replace("_", "-")


def has(name) -> bool:
    """Whether ``name`` is a named sweep."""
    return _normalise(name) in _FACTORIES


def get(name) -> dict:
    """The named sweep ``name`` as a sweep document (a fresh deep copy)."""
    key = _normalise(name)
    if key not in _FACTORIES:
        close = difflib.get_close_matches(key, list(_FACTORIES), n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}?" if close else "`gbr sweep --list` shows them"
        raise UnknownSweepError(f"no named sweep {name!r}; {hint}", None)
    return copy.deepcopy(_FACTORIES[key]())


def names() -> list[str]:
    """The names of the named sweeps."""
    return list(_FACTORIES)


def entries() -> list[dict]:
    """One dict per named sweep: ``name``, ``description``, ``parts`` (their names, or [])."""
    return [{"name": n, "description": d["description"], "parts": list(d.get("parts", {}))} for n, d in ((n, get(n)) for n in _FACTORIES)]
