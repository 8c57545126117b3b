"""Problem files, the rules: the tables and keys, their defaults, and the checks of every value.

The README's "Problem files" section is the reference of the format; this module
implements it.  :func:`check_document` checks a document given as nested dicts
(what ``tomllib`` returns) and returns the fields of a :class:`problems.spec.ProblemSpec`;
a violation raises :class:`_Invalid`, turned into :class:`ProblemFileError` (whose
one-line message names the offending key and the fix) by :func:`problems.spec.validate`.
"""

from __future__ import annotations

import difflib
import math
import re
from pathlib import Path

import numpy as np

from ocp.mpc import DEFAULT_GUIDANCE_STEP as DEFAULT_MPC_STEP, HORIZONS as MPC_HORIZONS, RECEDING_WINDOW_FRACTION
from ocp.options import VERIFY_TOLERANCE
from ocp.problem import DRIVER_TERMS

__all__ = ["ProblemFileError", "check_document", "KINDS", "MAX_EVADERS", "TABLES", "DRIVER_TERMS"]

MAX_EVADERS = 1000
KINDS = ("guidance", "stabilization", "waypoints", "simulation", "feedback")

DEFAULT_KERNELS = "ko-zuazua-2020"
DEFAULT_FRICTION = 2.0
DEFAULT_PURSUIT = [0.0, 1.0]
DEFAULT_CIRCUMVENTION = [-5.0, 5.0]
DEFAULT_BOUNDS = [0.5, 30.0]
DEFAULT_REACH_TOLERANCE = 0.05
DEFAULT_METHOD = {"transcription": "collocation", "intervals": 100, "degree": 3, "scheme": "radau", "form": "second-order",
                  "substeps": 4, "integrator": "rk4", "start_grading": "auto"}
# A waypoints problem (objective.kind = "waypoints", no [schedule]): method.intervals counts per waypoint (phase).
WAYPOINTS_METHOD = {"transcription": "multiple-shooting", "intervals": 30}
DEFAULT_SOLVER = {"max_iter": 3000, "tol": 1e-8, "hessian": "exact", "derivatives": "structured", "parallel": 1, "jit": False,
                  "verify_tolerance": VERIFY_TOLERANCE}
MAX_INTERVALS = 100_000  # K per problem: beyond, the NLP outgrows any machine this runs on

TABLES = ("model", "agents", "objective", "horizon", "controls", "warm_start", "method", "solver", "schedule", "plant", "mpc")
TOP_KEYS = ("name", "description", "figure") + TABLES
MODEL_KEYS = ("kernels", "friction", "flocking")
FRICTION_KEYS = ("drivers", "evaders")
AGENT_KEYS = ("drivers", "evaders", "driver_velocities", "evader_velocities")
UNIFORM_KEYS = ("uniform", "count", "seed", "min_separation")
OBJECTIVE_KEYS = {
    "guidance": ("kind", "target", "delta_running", "delta_time", "driver_terms", "reach_tolerance"),
    "stabilization": ("kind", "target", "delta_running", "delta_state", "driver_terms", "reach_tolerance"),
    "waypoints": ("kind", "waypoints", "delta_running", "delta_time", "reach_tolerance", "primary"),
}
# A waypoints problem's reported trajectory: the multi-phase optimum, or the paper's off-bang-off chain (its method).
WAYPOINT_PRIMARY = ("multiphase", "off-bang-off")
HORIZON_KEYS = ("final_time", "bounds")
CONTROL_KEYS = ("pursuit", "circumvention")
WARM_START_KEYS = {
    "constant": ("kind", "kappa_c", "final_time", "signs"),
    "off-bang-off": ("kind", "t_on", "kappa_c", "t_off", "final_time", "turns"),
    "piecewise": ("kind", "times", "kappa_p", "kappa_c"),
    "feedback": ("kind", "gain", "release", "final_time"),
    "solution": ("kind", "path"),
    "barycenter": ("kind", "intervals", "kappa_c", "representatives"),
    "none": ("kind",),
    "multi-start": ("kind", "starts", "defaults", "max_iter", "time_limit"),
}
# A start of warm_start.starts: a [warm_start] table of its own kind (not multi-start), plus IPOPT options for its solve.
START_KEYS = ("options",)
METHOD_KEYS = ("transcription", "intervals", "degree", "scheme", "form", "substeps", "integrator", "start_grading")
SOLVER_KEYS = ("max_iter", "tol", "hessian", "derivatives", "parallel", "jit", "options", "verify_tolerance", "memory_limit_gb")
# [plant] and [mpc]: the closed loop of `gbr mpc` (ocp.mpc, models.plant).
PLANT_KEYS = ("friction", "kernel_gains", "acceleration_noise", "measurement_noise", "seed")
KERNEL_GAIN_KEYS = ("f_d", "f_e", "psi_d", "psi_e")
MPC_KEYS = ("step", "horizon", "window", "duration", "max_iter", "step_time_limit")
SCHEDULE_KEYS = {
    "constant": ("kind", "final_time", "kappa_p", "kappa_c"),
    "off-bang-off": ("kind", "final_time", "kappa_p", "kappa_c", "t_on", "t_off"),
    "piecewise": ("kind", "final_time", "times", "kappa_p", "kappa_c"),
    "feedback": ("kind", "final_time", "gain", "release", "stop"),
}
# single-shooting: the reduced space of the controls, for fixed-horizon (stabilisation) problems (ocp.reduced).
TRANSCRIPTIONS = ("collocation", "multiple-shooting", "single-shooting")
# Where a feedback run ends: at its control time (the barycenter's first pass within the reach tolerance,
# final_time then a cap), or at final_time whatever happens.
FEEDBACK_STOPS = ("arrival", "horizon")
SCHEMES = ("radau", "legendre")
FORMS = ("second-order", "first-order")
HESSIANS = ("exact", "limited-memory")
DERIVATIVES = ("structured", "casadi")
INTEGRATORS = ("rk4", "cvodes")
# Keys that people put in the wrong place: a hint instead of a bare refusal.
_HINTS = {
    "schedule.target": "the feedback law steers to objective.target; set it there",
    "warm_start.target": "the target is objective.target",
    "horizon.free": 'write horizon.final_time = "free"',
    "objective.final_time": "the final time belongs to [horizon] (final_time, bounds)",
    "objective.bounds": "bounds on t_f belong to [horizon]",
    "model.drivers": "positions belong to [agents]",
    "model.evaders": "positions belong to [agents]",
}


class ProblemFileError(ValueError):
    """A problem file (or dict) is not valid; the message names the key and the fix.

    Attributes
    ----------
    key : str or None
        The offending key, dotted (``"objective.delta_time"``).
    source : str or None
        The file (or ``"<string>"``) it came from.
    """

    def __init__(self, message: str, key: str | None = None, source: str | None = None):
        message = " ".join(str(message).split("\n"))
        self.key, self.source, self.detail = key, source, message
        super().__init__(message if not source else f"{source}: {message}")


class _Invalid(Exception):
    """Internal: raised by the checkers, turned into ProblemFileError with the source."""

    def __init__(self, key, message):
        super().__init__(message)
        self.key, self.message = key, message


def _fail(key, text, value=None, show=True):
    raise _Invalid(key, f"{key} = {_show(value)} {text}" if show else f"{key} {text}")


def _show(value) -> str:
    try:
        text = _value_text(value)
    except Exception:  # noqa: BLE001 - only for messages
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


# --------------------------------------------------------------------------- checkers of single values


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v, key) -> float:
    if not _is_number(v):
        _fail(key, f"is {_type_name(v)}; give a number", v)
    try:
        x = float(v)
    except OverflowError:
        _fail(key, "is too large; give a finite number", v)
    if not math.isfinite(x):
        _fail(key, "is not finite; give a finite number", v)
    return x


def _nonneg(v, key, what="") -> float:
    x = _num(v, key)
    if x < 0:
        _fail(key, f"is negative; give a number >= 0{what}", v)
    return x


def _positive(v, key, what="") -> float:
    x = _num(v, key)
    if x <= 0:
        _fail(key, f"must be > 0{what}", v)
    return x


def _int(v, key, lo=None, hi=None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(key, f"is {_type_name(v)}; give an integer", v)
    if lo is not None and v < lo:
        _fail(key, f"must be an integer >= {lo}" + ("" if hi is None else f" and <= {hi}"), v)
    if hi is not None and v > hi:
        _fail(key, f"must be an integer <= {hi}" + ("" if lo is None else f" and >= {lo}"), v)
    return int(v)


def _bool(v, key) -> bool:
    if not isinstance(v, bool):
        _fail(key, f"is {_type_name(v)}; give true or false", v)
    return v


def _str(v, key, empty=False) -> str:
    if not isinstance(v, str):
        _fail(key, f"is {_type_name(v)}; give a string", v)
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        _fail(key, "is not valid text (lone surrogate); give plain text", None, show=False)
    if not empty and not v.strip():
        _fail(key, "is empty; give a non-empty string", v)
    return v


def _choice(v, key, choices, aliases=None) -> str:
    if not isinstance(v, str):
        _fail(key, f"is {_type_name(v)}; give one of " + ", ".join(f'"{c}"' for c in choices), v)
    aliases = aliases or {}
    if v in aliases:
        return aliases[v]
    if v in choices:
        return v
    close = difflib.get_close_matches(v, list(choices) + list(aliases), n=1, cutoff=0.5)
    hint = f'did you mean "{aliases.get(close[0], close[0])}"? ' if close else ""
    _fail(key, f"is unknown; {hint}use one of " + ", ".join(f'"{c}"' for c in choices), v)


def _list(v, key, what) -> list:
    if not isinstance(v, list):
        _fail(key, f"is {_type_name(v)}; give {what}", v)
    return v


# Coordinates beyond this overflow the kernels' powers of distances (1/r^4 of 1e300 is 0, r^2 is inf).
MAX_COORDINATE = 1e6


def _point(v, key) -> list[float]:
    if not isinstance(v, list) or len(v) != 2:
        _fail(key, "is not a point; give a pair [x, y]", v)
    out = [_num(v[0], f"{key}[0]"), _num(v[1], f"{key}[1]")]
    if max(abs(c) for c in out) > MAX_COORDINATE:
        _fail(key, f"is too far out; give coordinates within +-{MAX_COORDINATE:g} (the model's kernels overflow beyond)", v)
    return out


def _points(v, key, what, count=None) -> list[list[float]]:
    _list(v, key, f"an array of [x, y] pairs ({what})")
    if not v:
        _fail(key, f"is empty; give at least one [x, y] ({what})", v)
    if len(v) == 2 and all(_is_number(x) for x in v):
        _fail(key, f"is a single pair; write an array of pairs: [{_show(v)}]", v)
    pts = [_point(p, f"{key}[{i}]") for i, p in enumerate(v)]
    if count is not None and len(pts) != count:
        _fail(key, f"has {len(pts)} pairs; give {count} ({what})", v)
    return pts


def _interval(v, key, strict=False, what="[lower, upper]") -> list[float]:
    if not isinstance(v, list) or len(v) != 2:
        _fail(key, f"is not an interval; give {what}", v)
    lo, hi = _num(v[0], f"{key}[0]"), _num(v[1], f"{key}[1]")
    if lo > hi:
        _fail(key, f"is inverted; give {what} with lower <= upper", v)
    if strict and lo == hi:
        _fail(key, f"is empty; give {what} with lower < upper", v)
    return [lo, hi]


def _per_agent(v, key, count, what, check=_num):
    """One number, or a list of ``count`` numbers (one per driver/evader)."""
    if isinstance(v, list):
        if len(v) != count:
            _fail(key, f"has {len(v)} values; give one number or {count} (one per {what})", v)
        return [check(x, f"{key}[{i}]") for i, x in enumerate(v)]
    return check(v, key)


def _times(v, key) -> list[float]:
    _list(v, key, "an array [0, t1, ..., tK] of increasing times")
    if len(v) < 2:
        _fail(key, "needs at least two values [0, t1]", v)
    t = [_num(x, f"{key}[{i}]") for i, x in enumerate(v)]
    if t[0] != 0:
        _fail(key, "must start at 0", v)
    for i in range(1, len(t)):
        if t[i] <= t[i - 1]:
            _fail(key, f"must be strictly increasing ({key}[{i}] = {t[i]!r} is not after {t[i - 1]!r})", v)
    return t


def _rows(v, key, n_drivers, k):
    """``[K values]`` (all drivers alike) or ``[[K values] per driver]``."""
    _list(v, key, f"[[{k} values] per driver]")
    if v and all(isinstance(r, list) for r in v):
        if len(v) != n_drivers:
            _fail(key, f"has {len(v)} rows; give one row of {k} values per driver ({n_drivers})", v)
        rows = []
        for j, r in enumerate(v):
            if len(r) != k:
                _fail(f"{key}[{j}]", f"has {len(r)} values; give {k} (one per interval of times)", r)
            rows.append([_num(x, f"{key}[{j}][{i}]") for i, x in enumerate(r)])
        return rows
    if len(v) != k:
        _fail(key, f"has {len(v)} values; give {k} (one per interval of times), or one row of {k} per driver", v)
    return [_num(x, f"{key}[{i}]") for i, x in enumerate(v)]


def _release(v, key) -> list[float]:
    if not isinstance(v, list) or len(v) != 2:
        _fail(key, "is not a pair; give [upper, lower] thresholds on the herd radius", v)
    upper, lower = _num(v[0], f"{key}[0]"), _num(v[1], f"{key}[1]")
    if not 0 < lower < upper:
        _fail(key, "must be [upper, lower] with 0 < lower < upper (release above upper, resume below lower)", v)
    return [upper, lower]


# --------------------------------------------------------------------------- checkers of tables


def _check_keys(table: dict, path: str, allowed, kind=None, by_kind=None):
    for k in table:
        if not isinstance(k, str):
            raise _Invalid(path, f"{path or 'the file'} has a non-string key {k!r}")
        if k in allowed:
            continue
        full = f"{path}.{k}" if path else k
        if full in _HINTS:
            raise _Invalid(full, f"unknown key {full}: {_HINTS[full]}")
        if by_kind:
            owners = [kd for kd, keys in by_kind.items() if k in keys]
            if owners:
                kinds = " or ".join(f'"{o}"' for o in owners)
                raise _Invalid(full, f'{full} is not a key of {path}.kind = "{kind}"; it belongs to kind {kinds} (remove it or change {path}.kind)')
        close = difflib.get_close_matches(k, list(allowed), n=1, cutoff=0.6)
        where = f"{path}." if path else ""
        if close:
            raise _Invalid(full, f"unknown key {full}; did you mean {where}{close[0]}?")
        raise _Invalid(full, f"unknown key {full}; {'[' + path + ']' if path else 'the top level'} accepts " + ", ".join(allowed))


def _table(data: dict, key: str, required=False):
    if key not in data:
        if required:
            raise _Invalid(key, f"[{key}] is missing; add the table (see the problem-file reference)")
        return None
    v = data[key]
    if not isinstance(v, dict):
        _fail(key, f"is {_type_name(v)}; [{key}] must be a table", v)
    return v


def _required(table, key, path, fix):
    if key not in table:
        raise _Invalid(f"{path}.{key}", f"{path}.{key} is missing; {fix}")
    return table[key]


# Draws the rejection sampling of a separated herd may make per evader before it gives up.
_DRAWS_PER_EVADER = 10_000


def _uniform_herd(spec: dict) -> np.ndarray:
    """The seeded uniform herd (README, Problem files: the draw order is part of the contract).

    With ``min_separation`` d > 0: rejection sampling in draw order -- each draw (x then y)
    is kept when it lies at least d from every evader kept so far, until ``count`` are kept.
    """
    (xlo, xhi), (ylo, yhi) = spec["uniform"]
    rng = np.random.default_rng(spec["seed"])
    d = spec.get("min_separation", 0.0)
    if d <= 0:
        u = rng.uniform(size=(spec["count"], 2))
        return np.column_stack([xlo + (xhi - xlo) * u[:, 0], ylo + (yhi - ylo) * u[:, 1]])
    kept = np.empty((spec["count"], 2))
    n = 0
    for _ in range(_DRAWS_PER_EVADER * spec["count"]):
        u = rng.uniform(size=2)
        p = (xlo + (xhi - xlo) * u[0], ylo + (yhi - ylo) * u[1])
        if n == 0 or np.min(np.hypot(kept[:n, 0] - p[0], kept[:n, 1] - p[1])) >= d:
            kept[n] = p
            n += 1
            if n == spec["count"]:
                return kept
    raise _Invalid("agents.evaders.min_separation", f"agents.evaders.min_separation = {_show(d)}: {spec['count']} evaders that far apart do not "
                                                   f"fit in the box (only {n} after {_DRAWS_PER_EVADER * spec['count']} draws); lower it or widen the box")


def _check_agents(raw) -> dict:
    _check_keys(raw, "agents", AGENT_KEYS)
    out = {}
    drivers = _required(raw, "drivers", "agents", "give the drivers' positions, e.g. drivers = [[-3.0, 0.0]]")
    if isinstance(drivers, list) and not drivers:
        _fail("agents.drivers", "is empty: give at least one driver [x, y]", drivers)
    out["drivers"] = _points(drivers, "agents.drivers", "one per driver")
    evaders = _required(raw, "evaders", "agents", "give the evaders' positions, e.g. evaders = [[0.0, 0.0]]")
    if isinstance(evaders, dict):
        _check_keys(evaders, "agents.evaders", UNIFORM_KEYS)
        box = _required(evaders, "uniform", "agents.evaders", "give uniform = [[xlo, xhi], [ylo, yhi]]")
        if not isinstance(box, list) or len(box) != 2:
            _fail("agents.evaders.uniform", "is not a box; give [[xlo, xhi], [ylo, yhi]]", box)
        box = [_interval(box[0], "agents.evaders.uniform[0]", strict=True, what="[xlo, xhi]"),
               _interval(box[1], "agents.evaders.uniform[1]", strict=True, what="[ylo, yhi]")]
        count = _int(_required(evaders, "count", "agents.evaders", "give count = 16 (the number of evaders)"), "agents.evaders.count", 1, MAX_EVADERS)
        seed = _int(evaders.get("seed", 0), "agents.evaders.seed", 0)
        out["evaders"] = {"uniform": box, "count": count, "seed": seed}
        if "min_separation" in evaders:
            out["evaders"]["min_separation"] = _nonneg(evaders["min_separation"], "agents.evaders.min_separation")
            _uniform_herd(out["evaders"])  # that the herd fits: refused now, with the key
        n_evaders = count
    else:
        if isinstance(evaders, list) and not evaders:
            _fail("agents.evaders", "is empty: give at least one evader [x, y]", evaders)
        out["evaders"] = _points(evaders, "agents.evaders", "one per evader, or { uniform = ..., count = ..., seed = ... }")
        n_evaders = len(out["evaders"])
    if "driver_velocities" in raw:
        out["driver_velocities"] = _points(raw["driver_velocities"], "agents.driver_velocities", f"one per driver: {len(out['drivers'])}", len(out["drivers"]))
    if "evader_velocities" in raw:
        out["evader_velocities"] = _points(raw["evader_velocities"], "agents.evader_velocities", f"one per evader: {n_evaders}", n_evaders)
    return out


def _evader_positions(agents: dict) -> np.ndarray:
    ev = agents["evaders"]
    return _uniform_herd(ev) if isinstance(ev, dict) else np.asarray(ev, dtype=float)


def _check_positions(agents: dict, flocking: bool):
    """The model's one start-position check (:func:`models.start_conflict`), its finding mapped onto the key."""
    from models import MIN_START_DISTANCE, start_conflict

    dp = np.asarray(agents["drivers"], dtype=float)
    ep = _evader_positions(agents)
    c = start_conflict(dp, ep, flocking)
    if c is None:
        return
    apart = f"closer than {MIN_START_DISTANCE:g} ({c.distance:.3g} apart)"
    if c.agents == "driver-evader":
        raise _Invalid("agents.drivers", f"agents.drivers[{c.first}] = {_show(dp[c.first].tolist())} is on evader {c.second + 1}: "
                                         f"f_e is singular where they meet, {apart}; move the driver or the evader")
    if c.agents == "drivers":
        raise _Invalid("agents.drivers", f"agents.drivers[{c.first}] and agents.drivers[{c.second}] coincide: psi_d is singular, {apart}; move one of them")
    raise _Invalid("agents.evaders", f"agents.evaders: evaders {c.first + 1} and {c.second + 1} coincide: psi_e is singular, {apart}; "
                                     "move one of them (or set model.flocking = false)")


def _check_model(raw, n_drivers, n_evaders) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "model", MODEL_KEYS)
    from models import KERNEL_SETS

    out = {"kernels": _choice(raw.get("kernels", DEFAULT_KERNELS), "model.kernels", tuple(KERNEL_SETS))}
    out["friction"] = _check_friction(raw.get("friction", DEFAULT_FRICTION), "model", n_drivers, n_evaders)
    out["flocking"] = _bool(raw.get("flocking", True), "model.flocking")
    return out


def _check_friction(friction, table, n_drivers, n_evaders):
    """``[table].friction``: one number, or ``{drivers, evaders}`` of one number or one per agent each."""
    fr = lambda v, k: _nonneg(v, k, " (friction is a damping coefficient)")  # noqa: E731
    if isinstance(friction, dict):
        _check_keys(friction, f"{table}.friction", FRICTION_KEYS)
        return {
            "drivers": _per_agent(friction.get("drivers", DEFAULT_FRICTION), f"{table}.friction.drivers", n_drivers, "driver", fr),
            "evaders": _per_agent(friction.get("evaders", DEFAULT_FRICTION), f"{table}.friction.evaders", n_evaders, "evader", fr),
        }
    if isinstance(friction, list):
        _fail(f"{table}.friction", f"is an array; give one number, or a table [{table}.friction] with drivers = ... and evaders = ...", friction)
    return fr(friction, f"{table}.friction")


def _check_plant(raw, model, n_drivers, n_evaders, objective) -> dict:
    """``[plant]``: what the herd of a closed-loop run really is (models.plant); defaults: the model's, no noise."""
    if objective is None or objective["kind"] not in ("guidance", "stabilization"):
        raise _Invalid("plant", "[plant] is the plant of a closed loop (gbr mpc), which needs an [objective] of kind \"guidance\" or "
                                "\"stabilization\"; add one or remove [plant]")
    _check_keys(raw, "plant", PLANT_KEYS)
    out = {"friction": _check_friction(raw["friction"], "plant", n_drivers, n_evaders) if "friction" in raw else model["friction"]}
    gains = raw.get("kernel_gains", {})
    if not isinstance(gains, dict):
        _fail("plant.kernel_gains", "is not a table; give kernel_gains = { f_e = 1.1 } (any of f_d, f_e, psi_d, psi_e; 1 where not given)", gains)
    _check_keys(gains, "plant.kernel_gains", KERNEL_GAIN_KEYS)
    out["kernel_gains"] = {k: _nonneg(gains.get(k, 1.0), f"plant.kernel_gains.{k}", " (a factor on the kernel)") for k in KERNEL_GAIN_KEYS}
    for key in ("acceleration_noise", "measurement_noise"):
        out[key] = _nonneg(raw.get(key, 0.0), f"plant.{key}", " (a standard deviation)")
    out["seed"] = _int(raw.get("seed", 0), "plant.seed", 0)
    return out


def _check_mpc(raw, objective, horizon, method) -> dict:
    """``[mpc]``: the loop of gbr mpc (ocp.mpc.MPCOptions), its defaults by kind filled in."""
    kind = None if objective is None else objective["kind"]
    if kind not in ("guidance", "stabilization"):
        raise _Invalid("mpc", "[mpc] closes the loop around an [objective] of kind \"guidance\" or \"stabilization\"; add one or remove [mpc]")
    _check_keys(raw, "mpc", MPC_KEYS)
    stab = kind == "stabilization"
    if not stab and horizon is not None and horizon["final_time"] != "free":
        raise _Invalid("horizon.final_time", 'horizon.final_time is fixed, but the loop of a guidance problem shrinks a free t_f toward the target; '
                                             'write horizon.final_time = "free" (with bounds) or remove [mpc]')
    tf = horizon["final_time"] if stab else None
    out = {"horizon": _choice(raw.get("horizon", "receding" if stab else "shrinking"), "mpc.horizon", MPC_HORIZONS)}
    if out["horizon"] == "receding" and not stab:
        _fail("mpc.horizon", 'is for stabilisation; a guidance loop shrinks its free t_f toward the target: give "shrinking"', out["horizon"])
    out["step"] = _positive(raw.get("step", tf / method["intervals"] if stab else DEFAULT_MPC_STEP), "mpc.step", " (seconds between two solves)")
    longest = tf if stab else (horizon or {"bounds": DEFAULT_BOUNDS})["bounds"][1]
    if out["step"] >= longest:
        _fail("mpc.step", f"is not shorter than the horizon ({longest!r}); give a step of a fraction of it", out["step"])
    if out["horizon"] == "receding":
        out["window"] = _positive(raw.get("window", tf / RECEDING_WINDOW_FRACTION), "mpc.window", " (the length of the receding horizon)")
        out["duration"] = _positive(raw.get("duration", tf), "mpc.duration", " (how long the loop runs)")
        if out["window"] < out["step"]:
            _fail("mpc.window", f"is shorter than mpc.step = {out['step']!r}; give a window of at least one step", out["window"])
    else:
        for key in ("window", "duration"):
            if key in raw:
                raise _Invalid(f"mpc.{key}", f'mpc.{key} belongs to mpc.horizon = "receding"; remove it or set horizon = "receding"')
    if "max_iter" in raw:
        out["max_iter"] = _int(raw["max_iter"], "mpc.max_iter", 0)
    if "step_time_limit" in raw:
        out["step_time_limit"] = _positive(raw["step_time_limit"], "mpc.step_time_limit", " (seconds of IPOPT per step)")
    return out


def _check_controls(raw) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "controls", CONTROL_KEYS)
    return {
        "pursuit": _interval(raw.get("pursuit", list(DEFAULT_PURSUIT)), "controls.pursuit", what="[lower, upper] on kappa_p"),
        "circumvention": _interval(raw.get("circumvention", list(DEFAULT_CIRCUMVENTION)), "controls.circumvention", what="[lower, upper] on kappa_c"),
    }


def _check_objective(raw) -> dict:
    kind = _choice(raw.get("kind", "guidance"), "objective.kind", tuple(OBJECTIVE_KEYS), {"stabilisation": "stabilization"})
    _check_keys(raw, "objective", OBJECTIVE_KEYS[kind], kind, OBJECTIVE_KEYS)
    out = {"kind": kind}
    if kind == "waypoints":
        out["waypoints"] = _points(_required(raw, "waypoints", "objective", "give waypoints = [[x1, y1], [x2, y2], ...]"), "objective.waypoints", "the points to pass, in order")
        out["primary"] = _choice(raw.get("primary", WAYPOINT_PRIMARY[0]), "objective.primary", WAYPOINT_PRIMARY)
    else:
        out["target"] = _point(_required(raw, "target", "objective", "give target = [x, y]"), "objective.target")
    weight = " (a weight of the cost)"
    if kind in ("guidance", "waypoints"):
        out["delta_running"] = _nonneg(raw.get("delta_running", 0.001), "objective.delta_running", weight)
        out["delta_time"] = _nonneg(raw.get("delta_time", 0.01), "objective.delta_time", weight)
    else:
        out["delta_running"] = _nonneg(raw.get("delta_running", 0.1), "objective.delta_running", weight)
        out["delta_state"] = _nonneg(raw.get("delta_state", 0.1), "objective.delta_state", weight)
    if kind != "waypoints":
        out["driver_terms"] = _choice(raw.get("driver_terms", "mean"), "objective.driver_terms", DRIVER_TERMS)
    out["reach_tolerance"] = _positive(raw.get("reach_tolerance", DEFAULT_REACH_TOLERANCE), "objective.reach_tolerance", " (a distance)")
    return out


def _check_horizon(raw, objective) -> dict | None:
    stab = objective is not None and objective["kind"] == "stabilization"
    if raw is None:
        if stab:
            raise _Invalid("horizon.final_time", "horizon.final_time is missing: stabilization has a fixed horizon; add [horizon] final_time = 40.0")
        return None
    _check_keys(raw, "horizon", HORIZON_KEYS)
    tf = raw.get("final_time", "free")
    if isinstance(tf, str):
        if tf != "free":
            _fail("horizon.final_time", 'is not a time; give "free" or a number > 0', tf)
    else:
        tf = _positive(tf, "horizon.final_time", ' (or "free")')
    if stab and tf == "free":
        _fail("horizon.final_time", "cannot be free for stabilization (a fixed horizon); give a number, e.g. 40.0", tf)
    out = {"final_time": tf}
    # A fixed horizon has no use for bounds: stored only when given.
    if tf == "free" or "bounds" in raw:
        bounds = _interval(raw.get("bounds", list(DEFAULT_BOUNDS)), "horizon.bounds", what="[lower, upper] on t_f")
        if bounds[0] <= 0:
            _fail("horizon.bounds", "must have a lower bound > 0 (t_f = 0 is degenerate)", raw.get("bounds"))
        out["bounds"] = bounds
    return out


def _free_bounds(horizon, objective):
    """``(lo, hi)`` when t_f is free, else None."""
    if objective is None or objective["kind"] == "stabilization":
        return None
    h = horizon or {"final_time": "free", "bounds": list(DEFAULT_BOUNDS)}
    return tuple(h["bounds"]) if h["final_time"] == "free" else None


def _check_in_bounds(t, key, bounds):
    if bounds is not None and not bounds[0] <= t <= bounds[1]:
        raise _Invalid(key, f"{key} = {_show(t)} is outside horizon.bounds = {_show(list(bounds))}; widen the bounds or change {key}")


def _stability_warning(key, kappa_c, model, controls, warnings):
    from models import KERNEL_SETS, stability_bound

    fr = model["friction"]
    values = [fr] if not isinstance(fr, dict) else [v for part in fr.values() for v in (part if isinstance(part, list) else [part])]
    nu = min(values)
    kp = max(controls["pursuit"][1], 0.0)
    kernels = KERNEL_SETS[model["kernels"]]
    bound = stability_bound(kernels, nu, kp)
    kc = max(abs(v) for v in (kappa_c if isinstance(kappa_c, list) else [kappa_c]))
    if kc >= bound:
        warnings.append(
            f"{key} = {_show(kappa_c)} is at or above the stability bound nu*sqrt(kappa_p*gamma_m) = {bound:.4g} "
            f"(nu = {nu:g}, kappa_p = {kp:g}, gamma_m = {kernels.gamma_m:g}): a constant control this strong does not settle "
            "into a rotation (Theorem 2.1), so the warm start may be poor"
        )


def _check_warm_start(raw, n_drivers, n_evaders, bounds, model, controls, warnings) -> dict:
    kind = _choice(raw.get("kind", "constant"), "warm_start.kind", tuple(WARM_START_KEYS))
    _check_keys(raw, "warm_start", WARM_START_KEYS[kind], kind, WARM_START_KEYS)
    out = {"kind": kind}
    if kind == "constant":
        if "kappa_c" in raw:
            out["kappa_c"] = _per_agent(raw["kappa_c"], "warm_start.kappa_c", n_drivers, "driver")
            _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if "final_time" in raw:
            out["final_time"] = _positive(raw["final_time"], "warm_start.final_time")
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
        if "signs" in raw:
            if "kappa_c" in raw:
                raise _Invalid("warm_start.signs", "warm_start.signs multiply a fitted kappa_c; remove kappa_c (or signs)")
            signs = _list(raw["signs"], "warm_start.signs", f"[{n_drivers} values of +1 or -1] (one per driver)")
            if len(signs) != n_drivers:
                _fail("warm_start.signs", f"has {len(signs)} values; give {n_drivers} (+1 or -1, one per driver)", raw["signs"])
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x in (1, -1) for x in signs):
                _fail("warm_start.signs", "must each be +1 or -1 (one per driver)", raw["signs"])
            out["signs"] = [int(x) for x in signs]
    elif kind == "off-bang-off":
        out["t_on"] = _nonneg(raw.get("t_on", 2.0), "warm_start.t_on")
        out["kappa_c"] = _num(raw.get("kappa_c", 1.0), "warm_start.kappa_c")
        _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if bounds is not None and out["t_on"] >= bounds[1]:
            _fail("warm_start.t_on", f"is not before the largest final time horizon.bounds[1] = {bounds[1]!r}; lower t_on or widen the bounds", out["t_on"])
        if "t_off" in raw:
            out["t_off"] = _num(raw["t_off"], "warm_start.t_off")
            if out["t_off"] < out["t_on"]:
                _fail("warm_start.t_off", f"is before warm_start.t_on = {out['t_on']!r}; give t_on <= t_off", out["t_off"])
        if "turns" in raw:
            out["turns"] = _int(raw["turns"], "warm_start.turns", 0)
            if "t_off" in raw:
                raise _Invalid("warm_start.turns", "warm_start.turns picks among fitted switching times; remove t_off (or turns)")
        if "final_time" in raw:
            out["final_time"] = _positive(raw["final_time"], "warm_start.final_time")
            if out["final_time"] < out.get("t_off", out["t_on"]):
                _fail("warm_start.final_time", "is before the switching times; give t_on <= t_off <= final_time", out["final_time"])
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
    elif kind == "piecewise":
        fix = "give times, kappa_p and kappa_c (value k holds on [times[k], times[k+1]))"
        out["times"] = _times(_required(raw, "times", "warm_start", fix), "warm_start.times")
        k = len(out["times"]) - 1
        out["kappa_p"] = _rows(_required(raw, "kappa_p", "warm_start", fix), "warm_start.kappa_p", n_drivers, k)
        out["kappa_c"] = _rows(_required(raw, "kappa_c", "warm_start", fix), "warm_start.kappa_c", n_drivers, k)
        if bounds is not None and not bounds[0] <= out["times"][-1] <= bounds[1]:
            raise _Invalid("warm_start.times", f"warm_start.times ends at {out['times'][-1]!r} (the final time), outside horizon.bounds = {_show(list(bounds))}; widen the bounds or change the times")
    elif kind == "feedback":
        out["gain"] = _nonneg(raw.get("gain", 3.0), "warm_start.gain")
        if "release" in raw:
            out["release"] = _release(raw["release"], "warm_start.release")
        if "final_time" in raw:
            out["final_time"] = _positive(raw["final_time"], "warm_start.final_time")
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
    elif kind == "solution":
        out["path"] = _str(_required(raw, "path", "warm_start", 'give path = "results/fig7/trajectory.csv"'), "warm_start.path")
    elif kind == "barycenter":
        out["intervals"] = _int(raw.get("intervals", 25), "warm_start.intervals", 1)
        out["kappa_c"] = _num(raw.get("kappa_c", 0.0), "warm_start.kappa_c")
        _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if "representatives" in raw:
            n = _int(raw["representatives"], "warm_start.representatives", 1)
            if n > 1 and n >= n_evaders:
                raise _Invalid("warm_start.representatives", f"warm_start.representatives = {n} is not fewer than the herd's {n_evaders} evaders; "
                               f"give fewer (1 is the barycenter)")
            out["representatives"] = n
    elif kind == "multi-start":
        out["defaults"] = _bool(raw.get("defaults", True), "warm_start.defaults")
        if "max_iter" in raw:
            out["max_iter"] = _int(raw["max_iter"], "warm_start.max_iter", 0)
        if "time_limit" in raw:
            out["time_limit"] = _positive(raw["time_limit"], "warm_start.time_limit", " (seconds per start)")
        starts = _list(raw.get("starts", []), "warm_start.starts", 'a list of tables, e.g. [{kind = "constant", signs = [1, -1]}]')
        out["starts"] = [_check_start(entry, i, n_drivers, n_evaders, bounds, model, controls, warnings) for i, entry in enumerate(starts)]
        if not out["starts"] and not out["defaults"]:
            raise _Invalid("warm_start.starts", "warm_start.starts is empty and warm_start.defaults = false: no start to solve from; give starts or set defaults = true")
    return out


def _check_start(entry, i, n_drivers, n_evaders, bounds, model, controls, warnings) -> dict:
    """One table of ``warm_start.starts``: checked as a ``[warm_start]`` table, its keys named ``warm_start.starts[i].key``."""
    key = f"warm_start.starts[{i}]"
    if not isinstance(entry, dict):
        _fail(key, 'is not a table; give e.g. {kind = "feedback", gain = 3.0}', entry)
    if entry.get("kind", "constant") == "multi-start":
        raise _Invalid(f"{key}.kind", f'{key}.kind = "multi-start": a start cannot itself be a multi-start; give another kind')
    inner = {k: v for k, v in entry.items() if k not in START_KEYS}
    try:
        out = _check_warm_start(inner, n_drivers, n_evaders, bounds, model, controls, warnings)
    except _Invalid as exc:
        # The checker names keys "warm_start.x"; inside the list they are "warm_start.starts[i].x".
        raise _Invalid((exc.key or "").replace("warm_start", key, 1), exc.message.replace("warm_start.", f"{key}.").replace("[warm_start]", key)) from None
    if "options" in entry:
        try:  # checked as solver.options are: the same IPOPT names, types and ranges
            options = _check_solver({"options": entry["options"]})["options"]
        except _Invalid as exc:
            raise _Invalid(exc.key.replace("solver.options", f"{key}.options", 1), exc.message.replace("solver.options", f"{key}.options")) from None
        if options:
            out["options"] = options
    return out


def _check_method(raw, waypoints: bool = False, kind: str | None = None) -> dict:
    """``[method]`` with its defaults; ``waypoints``: those of a waypoints problem (:data:`WAYPOINTS_METHOD`);
    ``kind``: the objective's, when known (single shooting needs a fixed horizon without end conditions)."""
    raw = {} if raw is None else raw
    _check_keys(raw, "method", METHOD_KEYS)
    merged = dict(DEFAULT_METHOD) | (WAYPOINTS_METHOD if waypoints else {}) | raw
    out = {
        "transcription": _choice(merged["transcription"], "method.transcription", TRANSCRIPTIONS, {"multiple_shooting": "multiple-shooting", "direct-collocation": "collocation"}),
        "intervals": _int(merged["intervals"], "method.intervals", 1, MAX_INTERVALS),
        "degree": _int(merged["degree"], "method.degree", 1, 9),
        "scheme": _choice(merged["scheme"], "method.scheme", SCHEMES),
        "form": _choice(merged["form"], "method.form", FORMS),
        "substeps": _int(merged["substeps"], "method.substeps", 1),
        "integrator": _choice(merged["integrator"], "method.integrator", INTEGRATORS),
        "start_grading": _grading(merged["start_grading"]),
    }
    if out["transcription"] == "single-shooting" and kind not in (None, "stabilization"):
        raise _Invalid("method.transcription", f'method.transcription = "single-shooting" solves stabilisation problems (a fixed horizon, '
                       f'box-constrained controls); this objective is "{kind}": use "collocation" or "multiple-shooting"')

    return out


def _grading(value):
    if value == "auto":
        return value
    if isinstance(value, str):
        _fail("method.start_grading", 'is a string other than "auto"; give "auto" or an integer 0..30 (halvings of the first interval)', value)
    return _int(value, "method.start_grading", 0, 30)


def _check_solver(raw) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "solver", SOLVER_KEYS)
    out = {
        "max_iter": _int(raw.get("max_iter", DEFAULT_SOLVER["max_iter"]), "solver.max_iter", 0),
        "tol": _positive(raw.get("tol", DEFAULT_SOLVER["tol"]), "solver.tol"),
        "hessian": _choice(raw.get("hessian", DEFAULT_SOLVER["hessian"]), "solver.hessian", HESSIANS),
        "derivatives": _choice(raw.get("derivatives", DEFAULT_SOLVER["derivatives"]), "solver.derivatives", DERIVATIVES),
        "parallel": _int(raw.get("parallel", DEFAULT_SOLVER["parallel"]), "solver.parallel", 1),
        "jit": _bool(raw.get("jit", DEFAULT_SOLVER["jit"]), "solver.jit"),
        "verify_tolerance": _positive(raw.get("verify_tolerance", DEFAULT_SOLVER["verify_tolerance"]), "solver.verify_tolerance"),
    }
    if "memory_limit_gb" in raw:
        out["memory_limit_gb"] = _positive(raw["memory_limit_gb"], "solver.memory_limit_gb")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        _fail("solver.options", "is not a table; give options = { name = value, ... } (IPOPT options)", options)
    opts = {}
    for name, value in options.items():
        key = f"solver.options.{name}"
        _str(name, "solver.options (a name)")
        if isinstance(value, (bool, str)):
            opts[name] = _str(value, key, empty=True) if isinstance(value, str) else value
        elif isinstance(value, int):
            opts[name] = int(value)
        elif isinstance(value, float):
            opts[name] = _num(value, key)
        else:
            _fail(key, f"is {_type_name(value)}; an IPOPT option is a string, an integer, a number or a boolean", value)
    from ocp.options import IpoptOptionError, check_ipopt_options

    try:
        check_ipopt_options(opts)  # IPOPT's own names, types and ranges, before anything is built
    except IpoptOptionError as exc:
        raise _Invalid(f"solver.options.{exc.key}", f"solver.options.{exc}") from None
    out["options"] = opts
    return out


def _check_schedule(raw, n_drivers, objective) -> dict:
    kind = _choice(_required(raw, "kind", "schedule", "give kind = " + ", ".join(f'"{k}"' for k in SCHEDULE_KEYS)), "schedule.kind", tuple(SCHEDULE_KEYS))
    _check_keys(raw, "schedule", SCHEDULE_KEYS[kind], kind, SCHEDULE_KEYS)
    out = {"kind": kind}
    if kind != "piecewise":
        out["final_time"] = _positive(_required(raw, "final_time", "schedule", "give final_time = 15.0 (how long to simulate)"), "schedule.final_time")
    if kind == "constant":
        out["kappa_p"] = _per_agent(raw.get("kappa_p", 1.0), "schedule.kappa_p", n_drivers, "driver")
        out["kappa_c"] = _per_agent(raw.get("kappa_c", 0.0), "schedule.kappa_c", n_drivers, "driver")
    elif kind == "off-bang-off":
        out["kappa_p"] = _per_agent(raw.get("kappa_p", 1.0), "schedule.kappa_p", n_drivers, "driver")
        out["kappa_c"] = _per_agent(raw.get("kappa_c", 1.0), "schedule.kappa_c", n_drivers, "driver")
        out["t_on"] = _nonneg(raw.get("t_on", 2.0), "schedule.t_on")
        out["t_off"] = _num(_required(raw, "t_off", "schedule", "give t_off (when kappa_c switches off)"), "schedule.t_off")
        if out["t_off"] < out["t_on"]:
            _fail("schedule.t_off", f"is before schedule.t_on = {out['t_on']!r}; give t_on <= t_off", out["t_off"])
        if out["t_off"] > out["final_time"]:
            _fail("schedule.t_off", f"is after schedule.final_time = {out['final_time']!r}; give t_off <= final_time", out["t_off"])
    elif kind == "piecewise":
        fix = "give times, kappa_p and kappa_c (value k holds on [times[k], times[k+1]))"
        out["times"] = _times(_required(raw, "times", "schedule", fix), "schedule.times")
        out["final_time"] = _positive(raw.get("final_time", out["times"][-1]), "schedule.final_time")
        k = len(out["times"]) - 1
        out["kappa_p"] = _rows(_required(raw, "kappa_p", "schedule", fix), "schedule.kappa_p", n_drivers, k)
        out["kappa_c"] = _rows(_required(raw, "kappa_c", "schedule", fix), "schedule.kappa_c", n_drivers, k)
    elif kind == "feedback":
        out["gain"] = _nonneg(raw.get("gain", 3.0), "schedule.gain")
        if "release" in raw:
            out["release"] = _release(raw["release"], "schedule.release")
        out["stop"] = _choice(raw.get("stop", FEEDBACK_STOPS[0]), "schedule.stop", FEEDBACK_STOPS)
        if objective is None or "target" not in objective:
            raise _Invalid("schedule.kind", 'schedule.kind = "feedback" steers to objective.target: add [objective] with target = [x, y]')
    return out


# --------------------------------------------------------------------------- the document


def check_document(data, source: str = "<dict>") -> dict:
    """Check a whole document (nested dicts) and fill the defaults.

    Returns the fields of a :class:`problems.spec.ProblemSpec`: ``name``, ``tables``
    (table name -> validated dict, or None for an absent optional table),
    ``description``, ``figure`` and ``warnings``.  Raises :class:`_Invalid`.
    ``source`` names the file (its stem is the default name) or ``"<...>"``.
    """
    if not isinstance(data, dict):
        raise _Invalid("", f"a problem file is a table of tables, not {_type_name(data)}")
    _check_keys(data, "", TOP_KEYS)
    if "name" in data:
        name = _str(data["name"], "name")
    elif source and not source.startswith("<"):
        name = Path(source).stem
    else:
        raise _Invalid("name", 'name is missing; add name = "my-case" at the top')
    if "/" in name or "\\" in name:
        _fail("name", 'must not contain "/" or "\\" (it names an output folder)', name)
    description = _str(data["description"], "description", empty=True) if "description" in data else None
    figure = _str(data["figure"], "figure") if "figure" in data else None

    agents = _check_agents(_table(data, "agents", required=True))
    n_drivers = len(agents["drivers"])
    n_evaders = agents["evaders"]["count"] if isinstance(agents["evaders"], dict) else len(agents["evaders"])
    raw_objective, raw_schedule = _table(data, "objective"), _table(data, "schedule")
    if raw_objective is None and raw_schedule is None:
        raise _Invalid("objective", "objective and schedule are both missing: add [objective] (to optimise) or [schedule] (to simulate)")
    model = _check_model(_table(data, "model"), n_drivers, n_evaders)
    _check_positions(agents, model["flocking"])
    controls = _check_controls(_table(data, "controls"))
    objective = None if raw_objective is None else _check_objective(raw_objective)
    raw_horizon, raw_warm = _table(data, "horizon"), _table(data, "warm_start")
    if objective is None:
        for key, raw in (("horizon", raw_horizon), ("warm_start", raw_warm)):
            if raw is not None:
                raise _Invalid(key, f"[{key}] needs an [objective] (it belongs to an optimisation); add [objective] or remove [{key}]")
    horizon = _check_horizon(raw_horizon, objective)
    warnings: list[str] = []
    bounds = _free_bounds(horizon, objective)
    warm = None if raw_warm is None else _check_warm_start(raw_warm, n_drivers, n_evaders, bounds, model, controls, warnings)
    waypoints = objective is not None and objective["kind"] == "waypoints" and raw_schedule is None
    method = _check_method(_table(data, "method"), waypoints, None if objective is None else objective["kind"])
    solver = _check_solver(_table(data, "solver"))
    schedule = None if raw_schedule is None else _check_schedule(raw_schedule, n_drivers, objective)
    raw_plant, raw_mpc = _table(data, "plant"), _table(data, "mpc")
    plant = None if raw_plant is None else _check_plant(raw_plant, model, n_drivers, n_evaders, objective)
    mpc = None if raw_mpc is None else _check_mpc(raw_mpc, objective, horizon, method)
    tables = {"model": model, "agents": agents, "objective": objective, "horizon": horizon, "controls": controls,
              "warm_start": warm, "method": method, "solver": solver, "schedule": schedule, "plant": plant, "mpc": mpc}
    return {"name": name, "tables": tables, "description": description, "figure": figure, "warnings": warnings}


# --------------------------------------------------------------------------- TOML literals
# Messages quote values as a file would write them; problems.tomlfile's writer uses the same functions.

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r", "\b": "\\b", "\f": "\\f"}


def _string_text(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        elif 0xD800 <= ord(ch) <= 0xDFFF:
            raise ValueError("a lone surrogate cannot be written to TOML")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key_text(k) -> str:
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else _string_text(k)


def _value_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # 'nan', 'inf', '-inf', '1e-08' are TOML floats too
    if isinstance(v, np.generic):
        return _value_text(v.item())
    if isinstance(v, str):
        return _string_text(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_value_text(x) for x in list(v)) + "]"
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_key_text(k)} = {_value_text(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")

