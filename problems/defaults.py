"""The problem file's defaults, read from the dataclasses its builders fill (:mod:`ocp` and :mod:`models`).

A key a file leaves out takes the default of the parameter it becomes: ``objective.delta_time``
is :class:`ocp.GuidanceProblem`'s ``delta_time``, ``horizon.bounds`` :class:`ocp.Horizon`'s
``bounds``, ``solver.tol`` :class:`ocp.SolverOptions`' ``tol``, and so on, so that a changed
default reaches a TOML user too.  Each function imports what it reads when called: checking a
file loads only the settings modules, never the solver.
"""

from __future__ import annotations

from dataclasses import MISSING, fields

__all__ = ["field_default", "model", "controls", "horizon", "objective", "method", "waypoints_method", "solver", "driver_terms", "mpc_constants"]


def field_default(cls, name: str):
    """The default of the dataclass field ``cls.name`` (its ``default``, or a fresh ``default_factory()``)."""
    for f in fields(cls):
        if f.name == name:
            if f.default is not MISSING:
                return f.default
            if f.default_factory is not MISSING:
                return f.default_factory()
            raise LookupError(f"{cls.__name__}.{name} has no default")
    raise LookupError(f"{cls.__name__} has no field {name!r}")


def _plain(value):
    """Tuples as lists: a file's values are TOML's."""
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def model() -> dict:
    """``[model]``: ``kernels`` (the name of :class:`models.HerdingModel`'s default kernel set), ``friction``
    (one number when the drivers' and the evaders' defaults agree, else ``{drivers, evaders}``), ``flocking``;
    ``friction_drivers`` and ``friction_evaders`` for a ``[model.friction]`` table's missing halves."""
    from models import HerdingModel

    d, e = field_default(HerdingModel, "driver_friction"), field_default(HerdingModel, "evader_friction")
    return {"kernels": field_default(HerdingModel, "kernels").name, "friction": d if d == e else {"drivers": d, "evaders": e},
            "flocking": field_default(HerdingModel, "flocking"), "friction_drivers": d, "friction_evaders": e}


def controls() -> dict:
    """``[controls]``: :class:`ocp.ControlBounds`' ``pursuit`` and ``circumvention``."""
    from ocp.problem import ControlBounds

    return {k: _plain(field_default(ControlBounds, k)) for k in ("pursuit", "circumvention")}


def horizon() -> dict:
    """``[horizon]``: :class:`ocp.Horizon`'s ``final_time`` (None is ``"free"``) and ``bounds``."""
    from ocp.problem import Horizon

    tf = field_default(Horizon, "final_time")
    return {"final_time": "free" if tf is None else tf, "bounds": _plain(field_default(Horizon, "bounds"))}


def objective(kind: str) -> dict:
    """``[objective]`` of a kind: the weights, ``driver_terms`` and ``reach_tolerance`` of its problem class."""
    from ocp.problem import GuidanceProblem, StabilizationProblem, WaypointsProblem

    cls = {"guidance": GuidanceProblem, "stabilization": StabilizationProblem, "waypoints": WaypointsProblem}[kind]
    names = ("delta_running", "delta_state" if kind == "stabilization" else "delta_time", "driver_terms", "reach_tolerance")
    return {k: field_default(cls, k) for k in names}


def driver_terms() -> tuple:
    """The choices of ``objective.driver_terms`` (:data:`ocp.problem.DRIVER_TERMS`)."""
    from ocp.problem import DRIVER_TERMS

    return DRIVER_TERMS


def method(transcription: str) -> dict:
    """``[method]`` for a transcription: ``intervals`` (and ``substeps``) of its class, ``degree``, ``scheme`` and ``form`` of
    :class:`ocp.DirectCollocation`, ``integrator`` of :class:`ocp.MultipleShooting`; ``start_grading`` None is ``"auto"``."""
    from ocp.methods import DirectCollocation, MultipleShooting, SingleShooting

    cls = {"collocation": DirectCollocation, "multiple-shooting": MultipleShooting, "single-shooting": SingleShooting}[transcription]
    shooting = cls if cls is not DirectCollocation else MultipleShooting
    grading = field_default(cls, "start_grading")
    return {"intervals": field_default(cls, "intervals"), "degree": field_default(DirectCollocation, "degree"),
            "scheme": field_default(DirectCollocation, "scheme"), "form": field_default(DirectCollocation, "form"),
            "substeps": field_default(shooting, "substeps"), "integrator": field_default(MultipleShooting, "integrator"),
            "start_grading": "auto" if grading is None else grading}


def waypoints_method() -> dict:
    """``[method]`` of a waypoints problem where the file gives none: :data:`ocp.methods.WAYPOINTS_METHOD`'s transcription,
    intervals (per phase) and substeps."""
    from ocp.methods import WAYPOINTS_METHOD as m

    return {"transcription": m.name, "intervals": int(m.intervals), "substeps": int(m.substeps)}


def solver() -> dict:
    """``[solver]``: :class:`ocp.SolverOptions`' fields that a file sets."""
    from ocp.options import SolverOptions

    return {k: field_default(SolverOptions, k) for k in ("max_iter", "tol", "hessian", "derivatives", "parallel", "jit", "verify_tolerance")}


def mpc_constants() -> dict:
    """What ``[mpc]``'s defaults are made of (:mod:`ocp.mpc`): ``step`` (a guidance loop's), ``horizons`` (the choices) and
    ``window_fraction`` (a receding window is the final time over it)."""
    from ocp.mpc import DEFAULT_GUIDANCE_STEP, HORIZONS, RECEDING_WINDOW_FRACTION

    return {"step": DEFAULT_GUIDANCE_STEP, "horizons": HORIZONS, "window_fraction": RECEDING_WINDOW_FRACTION}
