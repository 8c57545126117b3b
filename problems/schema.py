"""Problem files, the rules: the tables and keys, their defaults, and the checks of every value.

The README's "Problem files" section is the reference of the format; this module
implements it.  :func:`check_document` checks a document given as nested dicts
(what ``tomllib`` returns) and returns the fields of a :class:`problems.spec.ProblemSpec`;
a violation raises :class:`Invalid`, turned into :class:`ProblemFileError` (whose
one-line message names the offending key and the fix) by :func:`problems.spec.validate`.
The ``[world]`` table's checks are :mod:`problems.world_table`'s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import defaults
from .checks import (Invalid, ProblemFileError, array, boolean, choice, fail, integer, interval, known_keys, nonnegative, number, per_agent, point,
                     points, positive, release, required, rows, show, string, times, type_name)
from .herd import evader_positions, uniform_herd
from .world_table import WORLD_KEYS, check_world

__all__ = ["ProblemFileError", "check_document", "KINDS", "MAX_EVADERS", "TABLES", "DRIVER_TERMS"]

MAX_EVADERS = 1000
KINDS = ("guidance", "stabilization", "waypoints", "simulation", "feedback")

# The defaults of keys a file leaves out are those of the ocp and models parameters they become (problems.defaults);
# the file format's own choices are these:
DEFAULT_TRANSCRIPTION = "collocation"  # ocp picks a transcription per problem (ocp.recommended); a file's is fixed
MAX_INTERVALS = 100_000  # K per problem: beyond, the NLP outgrows any machine this runs on

TABLES = ("model", "agents", "objective", "horizon", "controls", "warm_start", "method", "solver", "schedule", "plant", "mpc", "world")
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
    "route": ("kind", "route", "kappa_c"),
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
    "feedback": ("kind", "final_time", "gain", "release", "stop", "release_circumvention"),
}
# single-shooting: the reduced space of the controls (and t_f), for stabilisation and guidance problems (ocp.reduced).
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


def table_keys(table: str) -> tuple:
    """The keys a table of the file may hold (those of every kind, for the tables that have kinds)."""
    keys = {"model": MODEL_KEYS, "agents": AGENT_KEYS, "horizon": HORIZON_KEYS, "controls": CONTROL_KEYS, "method": METHOD_KEYS,
            "solver": SOLVER_KEYS, "plant": PLANT_KEYS, "mpc": MPC_KEYS, "objective": OBJECTIVE_KEYS, "warm_start": WARM_START_KEYS,
            "schedule": SCHEDULE_KEYS, "world": WORLD_KEYS}[table]
    return tuple(dict.fromkeys(k for ks in keys.values() for k in ks)) if isinstance(keys, dict) else keys


def __getattr__(name):
    # DRIVER_TERMS is ocp.problem's, read when asked for: importing the file format loads no solver.
    if name == "DRIVER_TERMS":
        return defaults.driver_terms()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------- checkers of tables


def _check_keys(table: dict, path: str, allowed, kind=None, by_kind=None):
    known_keys(table, path, allowed, kind, by_kind, _HINTS)


def _table(data: dict, key: str, required=False):
    if key not in data:
        if required:
            raise Invalid(key, f"[{key}] is missing; add the table (see the problem-file reference)")
        return None
    v = data[key]
    if not isinstance(v, dict):
        fail(key, f"is {type_name(v)}; [{key}] must be a table", v)
    return v


def _check_agents(raw) -> dict:
    _check_keys(raw, "agents", AGENT_KEYS)
    out = {}
    drivers = required(raw, "drivers", "agents", "give the drivers' positions, e.g. drivers = [[-3.0, 0.0]]")
    if isinstance(drivers, list) and not drivers:
        fail("agents.drivers", "is empty: give at least one driver [x, y]", drivers)
    out["drivers"] = points(drivers, "agents.drivers", "one per driver")
    evaders = required(raw, "evaders", "agents", "give the evaders' positions, e.g. evaders = [[0.0, 0.0]]")
    if isinstance(evaders, dict):
        _check_keys(evaders, "agents.evaders", UNIFORM_KEYS)
        box = required(evaders, "uniform", "agents.evaders", "give uniform = [[xlo, xhi], [ylo, yhi]]")
        if not isinstance(box, list) or len(box) != 2:
            fail("agents.evaders.uniform", "is not a box; give [[xlo, xhi], [ylo, yhi]]", box)
        box = [interval(box[0], "agents.evaders.uniform[0]", strict=True, what="[xlo, xhi]"),
               interval(box[1], "agents.evaders.uniform[1]", strict=True, what="[ylo, yhi]")]
        count = integer(required(evaders, "count", "agents.evaders", "give count = 16 (the number of evaders)"), "agents.evaders.count", 1, MAX_EVADERS)
        seed = integer(evaders.get("seed", 0), "agents.evaders.seed", 0)
        out["evaders"] = {"uniform": box, "count": count, "seed": seed}
        if "min_separation" in evaders:
            out["evaders"]["min_separation"] = nonnegative(evaders["min_separation"], "agents.evaders.min_separation")
            uniform_herd(out["evaders"])  # that the herd fits: refused now, with the key
        n_evaders = count
    else:
        if isinstance(evaders, list) and not evaders:
            fail("agents.evaders", "is empty: give at least one evader [x, y]", evaders)
        out["evaders"] = points(evaders, "agents.evaders", "one per evader, or { uniform = ..., count = ..., seed = ... }")
        n_evaders = len(out["evaders"])
    if "driver_velocities" in raw:
        out["driver_velocities"] = points(raw["driver_velocities"], "agents.driver_velocities", f"one per driver: {len(out['drivers'])}", len(out["drivers"]))
    if "evader_velocities" in raw:
        out["evader_velocities"] = points(raw["evader_velocities"], "agents.evader_velocities", f"one per evader: {n_evaders}", n_evaders)
    return out


def _check_positions(agents: dict, flocking: bool):
    """The model's one start-position check (:func:`models.start_conflict`), its finding mapped onto the key."""
    from models import MIN_START_DISTANCE, start_conflict

    dp = np.asarray(agents["drivers"], dtype=float)
    ep = evader_positions(agents)
    c = start_conflict(dp, ep, flocking)
    if c is None:
        return
    apart = f"closer than {MIN_START_DISTANCE:g} ({c.distance:.3g} apart)"
    if c.agents == "driver-evader":
        raise Invalid("agents.drivers", f"agents.drivers[{c.first}] = {show(dp[c.first].tolist())} is on evader {c.second + 1}: "
                                         f"f_e is singular where they meet, {apart}; move the driver or the evader")
    if c.agents == "drivers":
        raise Invalid("agents.drivers", f"agents.drivers[{c.first}] and agents.drivers[{c.second}] coincide: psi_d is singular, {apart}; move one of them")
    raise Invalid("agents.evaders", f"agents.evaders: evaders {c.first + 1} and {c.second + 1} coincide: psi_e is singular, {apart}; "
                                     "move one of them (or set model.flocking = false)")


def _check_model(raw, n_drivers, n_evaders) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "model", MODEL_KEYS)
    from models import KERNEL_SETS

    default = defaults.model()
    out = {"kernels": choice(raw.get("kernels", default["kernels"]), "model.kernels", tuple(KERNEL_SETS))}
    out["friction"] = _check_friction(raw.get("friction", default["friction"]), "model", n_drivers, n_evaders)
    out["flocking"] = boolean(raw.get("flocking", default["flocking"]), "model.flocking")
    return out


def _check_friction(friction, table, n_drivers, n_evaders):
    """``[table].friction``: one number, or ``{drivers, evaders}`` of one number or one per agent each."""
    fr = lambda v, k: nonnegative(v, k, " (friction is a damping coefficient)")  # noqa: E731
    if isinstance(friction, dict):
        _check_keys(friction, f"{table}.friction", FRICTION_KEYS)
        default = defaults.model()
        return {
            "drivers": per_agent(friction.get("drivers", default["friction_drivers"]), f"{table}.friction.drivers", n_drivers, "driver", fr),
            "evaders": per_agent(friction.get("evaders", default["friction_evaders"]), f"{table}.friction.evaders", n_evaders, "evader", fr),
        }
    if isinstance(friction, list):
        fail(f"{table}.friction", f"is an array; give one number, or a table [{table}.friction] with drivers = ... and evaders = ...", friction)
    return fr(friction, f"{table}.friction")


def _check_plant(raw, model, n_drivers, n_evaders, objective) -> dict:
    """``[plant]``: what the herd of a closed-loop run really is (models.plant); defaults: the model's, no noise."""
    if objective is None or objective["kind"] not in ("guidance", "stabilization"):
        raise Invalid("plant", "[plant] is the plant of a closed loop (gbr mpc), which needs an [objective] of kind \"guidance\" or "
                                "\"stabilization\"; add one or remove [plant]")
    _check_keys(raw, "plant", PLANT_KEYS)
    out = {"friction": _check_friction(raw["friction"], "plant", n_drivers, n_evaders) if "friction" in raw else model["friction"]}
    gains = raw.get("kernel_gains", {})
    if not isinstance(gains, dict):
        fail("plant.kernel_gains", "is not a table; give kernel_gains = { f_e = 1.1 } (any of f_d, f_e, psi_d, psi_e; 1 where not given)", gains)
    _check_keys(gains, "plant.kernel_gains", KERNEL_GAIN_KEYS)
    out["kernel_gains"] = {k: nonnegative(gains.get(k, 1.0), f"plant.kernel_gains.{k}", " (a factor on the kernel)") for k in KERNEL_GAIN_KEYS}
    for key in ("acceleration_noise", "measurement_noise"):
        out[key] = nonnegative(raw.get(key, 0.0), f"plant.{key}", " (a standard deviation)")
    out["seed"] = integer(raw.get("seed", 0), "plant.seed", 0)
    return out


def _check_mpc(raw, objective, horizon, method) -> dict:
    """``[mpc]``: the loop of gbr mpc (ocp.mpc.MPCOptions), its defaults by kind filled in."""
    kind = None if objective is None else objective["kind"]
    if kind not in ("guidance", "stabilization"):
        raise Invalid("mpc", "[mpc] closes the loop around an [objective] of kind \"guidance\" or \"stabilization\"; add one or remove [mpc]")
    _check_keys(raw, "mpc", MPC_KEYS)
    stab = kind == "stabilization"
    if not stab and horizon is not None and horizon["final_time"] != "free":
        raise Invalid("horizon.final_time", 'horizon.final_time is fixed, but the loop of a guidance problem shrinks a free t_f toward the target; '
                                             'write horizon.final_time = "free" (with bounds) or remove [mpc]')
    tf = horizon["final_time"] if stab else None
    loop = defaults.mpc_constants()
    out = {"horizon": choice(raw.get("horizon", "receding" if stab else "shrinking"), "mpc.horizon", loop["horizons"])}
    if out["horizon"] == "receding" and not stab:
        fail("mpc.horizon", 'is for stabilisation; a guidance loop shrinks its free t_f toward the target: give "shrinking"', out["horizon"])
    out["step"] = positive(raw.get("step", tf / method["intervals"] if stab else loop["step"]), "mpc.step", " (seconds between two solves)")
    longest = tf if stab else (horizon or defaults.horizon())["bounds"][1]
    if out["step"] >= longest:
        fail("mpc.step", f"is not shorter than the horizon ({longest!r}); give a step of a fraction of it", out["step"])
    if out["horizon"] == "receding":
        out["window"] = positive(raw.get("window", tf / loop["window_fraction"]), "mpc.window", " (the length of the receding horizon)")
        out["duration"] = positive(raw.get("duration", tf), "mpc.duration", " (how long the loop runs)")
        if out["window"] < out["step"]:
            fail("mpc.window", f"is shorter than mpc.step = {out['step']!r}; give a window of at least one step", out["window"])
    else:
        for key in ("window", "duration"):
            if key in raw:
                raise Invalid(f"mpc.{key}", f'mpc.{key} belongs to mpc.horizon = "receding"; remove it or set horizon = "receding"')
    if "max_iter" in raw:
        out["max_iter"] = integer(raw["max_iter"], "mpc.max_iter", 0)
    if "step_time_limit" in raw:
        out["step_time_limit"] = positive(raw["step_time_limit"], "mpc.step_time_limit", " (seconds of IPOPT per step)")
    return out


def _check_controls(raw) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "controls", CONTROL_KEYS)
    default = defaults.controls()
    return {
        "pursuit": interval(raw.get("pursuit", default["pursuit"]), "controls.pursuit", what="[lower, upper] on kappa_p"),
        "circumvention": interval(raw.get("circumvention", default["circumvention"]), "controls.circumvention", what="[lower, upper] on kappa_c"),
    }


def _check_objective(raw) -> dict:
    kind = choice(raw.get("kind", "guidance"), "objective.kind", tuple(OBJECTIVE_KEYS), {"stabilisation": "stabilization"})
    _check_keys(raw, "objective", OBJECTIVE_KEYS[kind], kind, OBJECTIVE_KEYS)
    out = {"kind": kind}
    if kind == "waypoints":
        out["waypoints"] = points(required(raw, "waypoints", "objective", "give waypoints = [[x1, y1], [x2, y2], ...]"), "objective.waypoints", "the points to pass, in order")
        out["primary"] = choice(raw.get("primary", WAYPOINT_PRIMARY[0]), "objective.primary", WAYPOINT_PRIMARY)
    else:
        out["target"] = point(required(raw, "target", "objective", "give target = [x, y]"), "objective.target")
    weight = " (a weight of the cost)"
    default = defaults.objective(kind)
    for key in ("delta_running", "delta_state" if kind == "stabilization" else "delta_time"):
        out[key] = nonnegative(raw.get(key, default[key]), f"objective.{key}", weight)
    if kind != "waypoints":
        out["driver_terms"] = choice(raw.get("driver_terms", default["driver_terms"]), "objective.driver_terms", defaults.driver_terms())
    out["reach_tolerance"] = positive(raw.get("reach_tolerance", default["reach_tolerance"]), "objective.reach_tolerance", " (a distance)")
    return out


def _check_horizon(raw, objective) -> dict | None:
    stab = objective is not None and objective["kind"] == "stabilization"
    if raw is None:
        if stab:
            raise Invalid("horizon.final_time", "horizon.final_time is missing: stabilization has a fixed horizon; add [horizon] final_time = 40.0")
        return None
    _check_keys(raw, "horizon", HORIZON_KEYS)
    tf = raw.get("final_time", defaults.horizon()["final_time"])
    if isinstance(tf, str):
        if tf != "free":
            fail("horizon.final_time", 'is not a time; give "free" or a number > 0', tf)
    else:
        tf = positive(tf, "horizon.final_time", ' (or "free")')
    if stab and tf == "free":
        fail("horizon.final_time", "cannot be free for stabilization (a fixed horizon); give a number, e.g. 40.0", tf)
    out = {"final_time": tf}
    # A fixed horizon has no use for bounds: stored only when given.
    if tf == "free" or "bounds" in raw:
        bounds = interval(raw.get("bounds", defaults.horizon()["bounds"]), "horizon.bounds", what="[lower, upper] on t_f")
        if bounds[0] <= 0:
            fail("horizon.bounds", "must have a lower bound > 0 (t_f = 0 is degenerate)", raw.get("bounds"))
        out["bounds"] = bounds
    return out


def _free_bounds(horizon, objective):
    """``(lo, hi)`` when t_f is free, else None."""
    if objective is None or objective["kind"] == "stabilization":
        return None
    h = horizon or defaults.horizon()
    return tuple(h["bounds"]) if h["final_time"] == "free" else None


def _check_in_bounds(t, key, bounds):
    if bounds is not None and not bounds[0] <= t <= bounds[1]:
        raise Invalid(key, f"{key} = {show(t)} is outside horizon.bounds = {show(list(bounds))}; widen the bounds or change {key}")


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
            f"{key} = {show(kappa_c)} is at or above the stability bound nu*sqrt(kappa_p*gamma_m) = {bound:.4g} "
            f"(nu = {nu:g}, kappa_p = {kp:g}, gamma_m = {kernels.gamma_m:g}): a constant control this strong does not settle "
            "into a rotation (Theorem 2.1), so the warm start may be poor"
        )


def _check_warm_start(raw, n_drivers, n_evaders, bounds, model, controls, warnings) -> dict:
    kind = choice(raw.get("kind", "constant"), "warm_start.kind", tuple(WARM_START_KEYS))
    _check_keys(raw, "warm_start", WARM_START_KEYS[kind], kind, WARM_START_KEYS)
    out = {"kind": kind}
    if kind == "constant":
        if "kappa_c" in raw:
            out["kappa_c"] = per_agent(raw["kappa_c"], "warm_start.kappa_c", n_drivers, "driver")
            _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if "final_time" in raw:
            out["final_time"] = positive(raw["final_time"], "warm_start.final_time")
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
        if "signs" in raw:
            if "kappa_c" in raw:
                raise Invalid("warm_start.signs", "warm_start.signs multiply a fitted kappa_c; remove kappa_c (or signs)")
            signs = array(raw["signs"], "warm_start.signs", f"[{n_drivers} values of +1 or -1] (one per driver)")
            if len(signs) != n_drivers:
                fail("warm_start.signs", f"has {len(signs)} values; give {n_drivers} (+1 or -1, one per driver)", raw["signs"])
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x in (1, -1) for x in signs):
                fail("warm_start.signs", "must each be +1 or -1 (one per driver)", raw["signs"])
            out["signs"] = [int(x) for x in signs]
    elif kind == "off-bang-off":
        out["t_on"] = nonnegative(raw.get("t_on", 2.0), "warm_start.t_on")
        out["kappa_c"] = number(raw.get("kappa_c", 1.0), "warm_start.kappa_c")
        _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if bounds is not None and out["t_on"] >= bounds[1]:
            fail("warm_start.t_on", f"is not before the largest final time horizon.bounds[1] = {bounds[1]!r}; lower t_on or widen the bounds", out["t_on"])
        if "t_off" in raw:
            out["t_off"] = number(raw["t_off"], "warm_start.t_off")
            if out["t_off"] < out["t_on"]:
                fail("warm_start.t_off", f"is before warm_start.t_on = {out['t_on']!r}; give t_on <= t_off", out["t_off"])
        if "turns" in raw:
            out["turns"] = integer(raw["turns"], "warm_start.turns", 0)
            if "t_off" in raw:
                raise Invalid("warm_start.turns", "warm_start.turns picks among fitted switching times; remove t_off (or turns)")
        if "final_time" in raw:
            out["final_time"] = positive(raw["final_time"], "warm_start.final_time")
            if out["final_time"] < out.get("t_off", out["t_on"]):
                fail("warm_start.final_time", "is before the switching times; give t_on <= t_off <= final_time", out["final_time"])
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
    elif kind == "piecewise":
        fix = "give times, kappa_p and kappa_c (value k holds on [times[k], times[k+1]))"
        out["times"] = times(required(raw, "times", "warm_start", fix), "warm_start.times")
        k = len(out["times"]) - 1
        out["kappa_p"] = rows(required(raw, "kappa_p", "warm_start", fix), "warm_start.kappa_p", n_drivers, k)
        out["kappa_c"] = rows(required(raw, "kappa_c", "warm_start", fix), "warm_start.kappa_c", n_drivers, k)
        if bounds is not None and not bounds[0] <= out["times"][-1] <= bounds[1]:
            raise Invalid("warm_start.times", f"warm_start.times ends at {out['times'][-1]!r} (the final time), outside horizon.bounds = {show(list(bounds))}; widen the bounds or change the times")
    elif kind == "feedback":
        out["gain"] = nonnegative(raw.get("gain", 3.0), "warm_start.gain")
        if "release" in raw:
            out["release"] = release(raw["release"], "warm_start.release")
        if "final_time" in raw:
            out["final_time"] = positive(raw["final_time"], "warm_start.final_time")
            _check_in_bounds(out["final_time"], "warm_start.final_time", bounds)
    elif kind == "solution":
        out["path"] = string(required(raw, "path", "warm_start", 'give path = "results/fig7/trajectory.csv"'), "warm_start.path")
    elif kind == "barycenter":
        out["intervals"] = integer(raw.get("intervals", 25), "warm_start.intervals", 1)
        out["kappa_c"] = number(raw.get("kappa_c", 0.0), "warm_start.kappa_c")
        _stability_warning("warm_start.kappa_c", out["kappa_c"], model, controls, warnings)
        if "representatives" in raw:
            n = integer(raw["representatives"], "warm_start.representatives", 1)
            if n > 1 and n >= n_evaders:
                raise Invalid("warm_start.representatives", f"warm_start.representatives = {n} is not fewer than the herd's {n_evaders} evaders; "
                               f"give fewer (1 is the barycenter)")
            out["representatives"] = n
    elif kind == "route":  # the off-bang-off chain through these points, then the target (a way round a world's walls)
        out["route"] = points(required(raw, "route", "warm_start", "give route = [[x, y], ...] (the points to pass before the target)"),
                              "warm_start.route", "the points to pass before the target")
        out["kappa_c"] = positive(raw.get("kappa_c", 1.0), "warm_start.kappa_c", " (the chain's circumvention while on)")
    elif kind == "multi-start":
        out["defaults"] = boolean(raw.get("defaults", True), "warm_start.defaults")
        if "max_iter" in raw:
            out["max_iter"] = integer(raw["max_iter"], "warm_start.max_iter", 0)
        if "time_limit" in raw:
            out["time_limit"] = positive(raw["time_limit"], "warm_start.time_limit", " (seconds per start)")
        starts = array(raw.get("starts", []), "warm_start.starts", 'a list of tables, e.g. [{kind = "constant", signs = [1, -1]}]')
        out["starts"] = [_check_start(entry, i, n_drivers, n_evaders, bounds, model, controls, warnings) for i, entry in enumerate(starts)]
        if not out["starts"] and not out["defaults"]:
            raise Invalid("warm_start.starts", "warm_start.starts is empty and warm_start.defaults = false: no start to solve from; give starts or set defaults = true")
    return out


def _check_start(entry, i, n_drivers, n_evaders, bounds, model, controls, warnings) -> dict:
    """One table of ``warm_start.starts``: checked as a ``[warm_start]`` table, its keys named ``warm_start.starts[i].key``."""
    key = f"warm_start.starts[{i}]"
    if not isinstance(entry, dict):
        fail(key, 'is not a table; give e.g. {kind = "feedback", gain = 3.0}', entry)
    if entry.get("kind", "constant") == "multi-start":
        raise Invalid(f"{key}.kind", f'{key}.kind = "multi-start": a start cannot itself be a multi-start; give another kind')
    inner = {k: v for k, v in entry.items() if k not in START_KEYS}
    try:
        out = _check_warm_start(inner, n_drivers, n_evaders, bounds, model, controls, warnings)
    except Invalid as exc:
        # The checker names keys "warm_start.x"; inside the list they are "warm_start.starts[i].x".
        raise Invalid((exc.key or "").replace("warm_start", key, 1), exc.message.replace("warm_start.", f"{key}.").replace("[warm_start]", key)) from None
    if "options" in entry:
        try:  # checked as solver.options are: the same IPOPT names, types and ranges
            options = _check_solver({"options": entry["options"]})["options"]
        except Invalid as exc:
            raise Invalid(exc.key.replace("solver.options", f"{key}.options", 1), exc.message.replace("solver.options", f"{key}.options")) from None
        if options:
            out["options"] = options
    return out


def check_method(raw, waypoints: bool = False, kind: str | None = None) -> dict:
    """``[method]`` with its defaults; ``waypoints``: those of a waypoints problem (:func:`problems.defaults.waypoints_method`);
    ``kind``: the objective's, when known (single shooting needs a fixed horizon without end conditions)."""
    raw = {} if raw is None else raw
    _check_keys(raw, "method", METHOD_KEYS)
    given = ({"transcription": DEFAULT_TRANSCRIPTION} | (defaults.waypoints_method() if waypoints else {}) | raw)["transcription"]
    transcription = choice(given, "method.transcription", TRANSCRIPTIONS, {"multiple_shooting": "multiple-shooting", "direct-collocation": "collocation"})
    # The defaults of the transcription's own class (ocp's): its intervals and substeps, collocation's degree, scheme and form.
    merged = defaults.method(transcription) | (defaults.waypoints_method() if waypoints else {}) | raw
    out = {
        "transcription": transcription,
        "intervals": integer(merged["intervals"], "method.intervals", 1, MAX_INTERVALS),
        "degree": integer(merged["degree"], "method.degree", 1, 9),
        "scheme": choice(merged["scheme"], "method.scheme", SCHEMES),
        "form": choice(merged["form"], "method.form", FORMS),
        "substeps": integer(merged["substeps"], "method.substeps", 1),
        "integrator": choice(merged["integrator"], "method.integrator", INTEGRATORS),
        "start_grading": _grading(merged["start_grading"]),
    }
    if out["transcription"] == "single-shooting" and kind not in (None, "stabilization", "guidance"):
        raise Invalid("method.transcription", f'method.transcription = "single-shooting" solves stabilisation and guidance problems (only the '
                       f'controls and t_f are unknowns, within their bounds); this objective is "{kind}": use "collocation" or "multiple-shooting"')

    return out


def _grading(value):
    if value == "auto":
        return value
    if isinstance(value, str):
        fail("method.start_grading", 'is a string other than "auto"; give "auto" or an integer 0..30 (halvings of the first interval)', value)
    return integer(value, "method.start_grading", 0, 30)


def _check_solver(raw) -> dict:
    raw = {} if raw is None else raw
    _check_keys(raw, "solver", SOLVER_KEYS)
    default = defaults.solver()
    out = {
        "max_iter": integer(raw.get("max_iter", default["max_iter"]), "solver.max_iter", 0),
        "tol": positive(raw.get("tol", default["tol"]), "solver.tol"),
        "hessian": choice(raw.get("hessian", default["hessian"]), "solver.hessian", HESSIANS),
        "derivatives": choice(raw.get("derivatives", default["derivatives"]), "solver.derivatives", DERIVATIVES),
        "parallel": integer(raw.get("parallel", default["parallel"]), "solver.parallel", 1),
        "jit": boolean(raw.get("jit", default["jit"]), "solver.jit"),
        "verify_tolerance": positive(raw.get("verify_tolerance", default["verify_tolerance"]), "solver.verify_tolerance"),
    }
    if "memory_limit_gb" in raw:
        out["memory_limit_gb"] = positive(raw["memory_limit_gb"], "solver.memory_limit_gb")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        fail("solver.options", "is not a table; give options = { name = value, ... } (IPOPT options)", options)
    opts = {}
    for name, value in options.items():
        key = f"solver.options.{name}"
        string(name, "solver.options (a name)")
        if isinstance(value, (bool, str)):
            opts[name] = string(value, key, empty=True) if isinstance(value, str) else value
        elif isinstance(value, int):
            opts[name] = int(value)
        elif isinstance(value, float):
            opts[name] = number(value, key)
        else:
            fail(key, f"is {type_name(value)}; an IPOPT option is a string, an integer, a number or a boolean", value)
    if opts:  # IPOPT's own names, types and ranges, before anything is built; asking IPOPT loads it, so only when there are options
        from ocp.options import IpoptOptionError, check_ipopt_options

        try:
            check_ipopt_options(opts)
        except IpoptOptionError as exc:
            raise Invalid(f"solver.options.{exc.key}", f"solver.options.{exc}") from None
    out["options"] = opts
    return out


def _check_schedule(raw, n_drivers, objective) -> dict:
    kind = choice(required(raw, "kind", "schedule", "give kind = " + ", ".join(f'"{k}"' for k in SCHEDULE_KEYS)), "schedule.kind", tuple(SCHEDULE_KEYS))
    _check_keys(raw, "schedule", SCHEDULE_KEYS[kind], kind, SCHEDULE_KEYS)
    out = {"kind": kind}
    if kind != "piecewise":
        out["final_time"] = positive(required(raw, "final_time", "schedule", "give final_time = 15.0 (how long to simulate)"), "schedule.final_time")
    if kind == "constant":
        out["kappa_p"] = per_agent(raw.get("kappa_p", 1.0), "schedule.kappa_p", n_drivers, "driver")
        out["kappa_c"] = per_agent(raw.get("kappa_c", 0.0), "schedule.kappa_c", n_drivers, "driver")
    elif kind == "off-bang-off":
        out["kappa_p"] = per_agent(raw.get("kappa_p", 1.0), "schedule.kappa_p", n_drivers, "driver")
        out["kappa_c"] = per_agent(raw.get("kappa_c", 1.0), "schedule.kappa_c", n_drivers, "driver")
        out["t_on"] = nonnegative(raw.get("t_on", 2.0), "schedule.t_on")
        out["t_off"] = number(required(raw, "t_off", "schedule", "give t_off (when kappa_c switches off)"), "schedule.t_off")
        if out["t_off"] < out["t_on"]:
            fail("schedule.t_off", f"is before schedule.t_on = {out['t_on']!r}; give t_on <= t_off", out["t_off"])
        if out["t_off"] > out["final_time"]:
            fail("schedule.t_off", f"is after schedule.final_time = {out['final_time']!r}; give t_off <= final_time", out["t_off"])
    elif kind == "piecewise":
        fix = "give times, kappa_p and kappa_c (value k holds on [times[k], times[k+1]))"
        out["times"] = times(required(raw, "times", "schedule", fix), "schedule.times")
        out["final_time"] = positive(raw.get("final_time", out["times"][-1]), "schedule.final_time")
        k = len(out["times"]) - 1
        out["kappa_p"] = rows(required(raw, "kappa_p", "schedule", fix), "schedule.kappa_p", n_drivers, k)
        out["kappa_c"] = rows(required(raw, "kappa_c", "schedule", fix), "schedule.kappa_c", n_drivers, k)
    elif kind == "feedback":
        out["gain"] = nonnegative(raw.get("gain", 3.0), "schedule.gain")
        if "release" in raw:
            out["release"] = release(raw["release"], "schedule.release")
        out["stop"] = choice(raw.get("stop", FEEDBACK_STOPS[0]), "schedule.stop", FEEDBACK_STOPS)
        if "release_circumvention" in raw:  # written only when given: the default is the printed law's reading
            if "release" not in out:
                raise Invalid("schedule.release_circumvention", "schedule.release_circumvention belongs to a law with a release; add "
                                                                "schedule.release = [upper, lower] or remove it")
            from models.feedback import RELEASE_CIRCUMVENTIONS  # casadi-free: the law's settings

            out["release_circumvention"] = choice(raw["release_circumvention"], "schedule.release_circumvention", RELEASE_CIRCUMVENTIONS)
        if objective is None or "target" not in objective:
            raise Invalid("schedule.kind", 'schedule.kind = "feedback" steers to objective.target: add [objective] with target = [x, y]')
    return out


# --------------------------------------------------------------------------- the document


def check_document(data, source: str = "<dict>") -> dict:
    """Check a whole document (nested dicts) and fill the defaults.

    Returns the fields of a :class:`problems.spec.ProblemSpec`: ``name``, ``tables``
    (table name -> validated dict, or None for an absent optional table),
    ``description``, ``figure`` and ``warnings``.  Raises :class:`Invalid`.
    ``source`` names the file (its stem is the default name) or ``"<...>"``.
    """
    if not isinstance(data, dict):
        raise Invalid("", f"a problem file is a table of tables, not {type_name(data)}")
    _check_keys(data, "", TOP_KEYS)
    if "name" in data:
        name = string(data["name"], "name")
    elif source and not source.startswith("<"):
        name = Path(source).stem
    else:
        raise Invalid("name", 'name is missing; add name = "my-case" at the top')
    if "/" in name or "\\" in name:
        fail("name", 'must not contain "/" or "\\" (it names an output folder)', name)
    description = string(data["description"], "description", empty=True) if "description" in data else None
    figure = string(data["figure"], "figure") if "figure" in data else None

    agents = _check_agents(_table(data, "agents", required=True))
    n_drivers = len(agents["drivers"])
    n_evaders = agents["evaders"]["count"] if isinstance(agents["evaders"], dict) else len(agents["evaders"])
    raw_objective, raw_schedule = _table(data, "objective"), _table(data, "schedule")
    if raw_objective is None and raw_schedule is None:
        raise Invalid("objective", "objective and schedule are both missing: add [objective] (to optimise) or [schedule] (to simulate)")
    model = _check_model(_table(data, "model"), n_drivers, n_evaders)
    _check_positions(agents, model["flocking"])
    controls = _check_controls(_table(data, "controls"))
    objective = None if raw_objective is None else _check_objective(raw_objective)
    raw_horizon, raw_warm = _table(data, "horizon"), _table(data, "warm_start")
    if objective is None:
        for key, raw in (("horizon", raw_horizon), ("warm_start", raw_warm)):
            if raw is not None:
                raise Invalid(key, f"[{key}] needs an [objective] (it belongs to an optimisation); add [objective] or remove [{key}]")
    horizon = _check_horizon(raw_horizon, objective)
    warnings: list[str] = []
    bounds = _free_bounds(horizon, objective)
    warm = None if raw_warm is None else _check_warm_start(raw_warm, n_drivers, n_evaders, bounds, model, controls, warnings)
    waypoints = objective is not None and objective["kind"] == "waypoints" and raw_schedule is None
    method = check_method(_table(data, "method"), waypoints, None if objective is None else objective["kind"])
    solver = _check_solver(_table(data, "solver"))
    schedule = None if raw_schedule is None else _check_schedule(raw_schedule, n_drivers, objective)
    raw_plant, raw_mpc = _table(data, "plant"), _table(data, "mpc")
    plant = None if raw_plant is None else _check_plant(raw_plant, model, n_drivers, n_evaders, objective)
    mpc = None if raw_mpc is None else _check_mpc(raw_mpc, objective, horizon, method)
    raw_world = _table(data, "world")
    world = None if raw_world is None else check_world(raw_world, agents, model, objective, horizon)
    tables = {"model": model, "agents": agents, "objective": objective, "horizon": horizon, "controls": controls,
              "warm_start": warm, "method": method, "solver": solver, "schedule": schedule, "plant": plant, "mpc": mpc, "world": world}
    return {"name": name, "tables": tables, "description": description, "figure": figure, "warnings": warnings}
