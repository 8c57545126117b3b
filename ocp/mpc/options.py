"""The closed loop's settings (:class:`MPCOptions`) and the constants of its defaults; no solver is loaded here."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError

__all__ = ["MPCOptions", "MPCError", "HORIZONS", "DEFAULT_GUIDANCE_STEP", "STEP_IPOPT", "RECEDING_WINDOW_FRACTION", "ROWS_PER_STEP", "REDUCED_STEP_TOL", "REDUCED_STEP_MEMORY", "default_options",
           "receding_window"]

HORIZONS = ("shrinking", "receding")
DEFAULT_GUIDANCE_STEP = 0.1
# IPOPT options of a warm-started step, unless solver.options gives them: a small first barrier (IPOPT's
# default 0.1 would first move a near-optimal guess far away); the guess left at its active bounds (the
# default bound_push 1e-2 pushes kappa_p = 1 to 0.99, which costs iterations to undo); no least-squares
# estimate of the constraint multipliers (one factorisation less).  fig7 at K = 40, step 0.1: median 6
# iterations, about 40 ms a step, against 11 iterations, 67 ms with IPOPT's defaults but mu_init.
STEP_IPOPT = {"mu_init": 1e-4, "bound_push": 1e-8, "bound_frac": 1e-8, "constr_mult_init_max": 0.0}
# The reduced space's step tolerance (IPOPT's tol, unless the solver's is looser): a step's plan is replaced one step
# later, and the limited-memory iterations from here to the solve's 1e-8 take as long again without changing what the
# plant is given before the next measurement (the fig18-mpc comparison in results/ has the closed loop's outcome).
REDUCED_STEP_TOL = 1e-6
# ... and its L-BFGS memory at most: each step's solve starts its memory afresh, and IPOPT's compact limited-memory
# algebra grows with the pairs kept (on a step's 2 M K + 1 unknowns 50 pairs took fewer iterations and less time than 200).
REDUCED_STEP_MEMORY = 50
# The default receding window: this fraction of a stabilisation problem's horizon (fig13: 10 s of 40; at the
# problem's grid spacing, K = 25 instead of 100: a step solve of 0.3 s instead of 1 s, measured on 2 cores).
RECEDING_WINDOW_FRACTION = 4.0
# Output rows of the plant's trajectory: at least this many per step (besides every control switch).
ROWS_PER_STEP = 4


class MPCError(RuntimeError):
    """The loop could not start (its first solve did not converge) or could not go on (the plant failed)."""


@dataclass(frozen=True)
class MPCOptions:
    """Settings of the loop.

    step : Δt > 0, the time between two solves (and the time each plan is applied for)
    horizon : "shrinking" or "receding" (stabilisation only); None: the kind's default, shrinking for guidance,
        receding for stabilisation (module docstring)
    window : receding: the horizon length (default: the problem's final_time)
    duration : receding: how long the loop runs (default: the problem's final_time)
    max_iter : IPOPT's iteration limit per step (default: the solver's)
    step_time_limit : IPOPT's wall-clock limit per step, seconds (default: none); a step over it falls back
    """

    step: float
    horizon: str | None = None
    window: float | None = None
    duration: float | None = None
    max_iter: int | None = None
    step_time_limit: float | None = None

    def __post_init__(self):
        for name in ("step", "window", "duration", "step_time_limit"):
            v = getattr(self, name)
            if v is None and name != "step":
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise ParameterError("MPCOptions", name, f"{name} = {v!r} must be a number > 0")
            object.__setattr__(self, name, float(v))
        if self.horizon is not None and self.horizon not in HORIZONS:
            raise ParameterError("MPCOptions", "horizon", f"horizon = {self.horizon!r} is unknown: give one of {', '.join(HORIZONS)}")
        if self.max_iter is not None and (isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 0):
            raise ParameterError("MPCOptions", "max_iter", f"max_iter = {self.max_iter!r} must be an integer >= 0")
        if self.horizon == "shrinking" and (self.window is not None or self.duration is not None):
            raise ParameterError("MPCOptions", "window", 'window and duration belong to horizon = "receding"; remove them or set horizon = "receding"')

    def describe(self) -> dict:
        return {"step": self.step, "horizon": self.horizon, "window": self.window, "duration": self.duration, "max_iter": self.max_iter,
                "step_time_limit": self.step_time_limit}


def default_options(problem, method) -> MPCOptions:
    """Without an ``[mpc]`` table: guidance steps of 0.1 on a shrinking t_f; stabilisation steps of one interval of the
    problem's grid (t_f / K) on a receding window of a quarter of its horizon."""
    if problem.kind == "guidance":
        return MPCOptions(step=DEFAULT_GUIDANCE_STEP)
    return MPCOptions(step=problem.final_time / int(method.intervals), horizon="receding")


def receding_window(problem, options: MPCOptions) -> float:
    """The receding horizon's length: ``options.window``, by default a quarter of the problem's final time."""
    return options.window or problem.final_time / RECEDING_WINDOW_FRACTION
