"""Optimal control of the herding model: problems, transcriptions, warm starts, IPOPT solves.

Importing it compiles nothing and changes nothing: ``ocp.blas.activate()`` (which the
``gbr`` command calls) routes MUMPS's BLAS to numpy's optimised OpenBLAS.
"""

from . import blas
from .barycenter import BarycenterWarmStart, herd_clusters
from .methods import METHODS, DirectCollocation, MultipleShooting, Transcription
from .multistart import MultiStartWarmStart
from .options import SolverOptions
from .problem import ControlBounds, GuidanceProblem, Horizon, StabilizationProblem, WaypointsProblem
from .solution import Solution
from .engine import verify
from .reduced import SingleShooting
from .solve import recommended, solve
from .warmstart import (
    ConstantWarmStart,
    FeedbackWarmStart,
    NoWarmStart,
    OffBangOffWarmStart,
    PiecewiseWarmStart,
    SolutionWarmStart,
    WarmStart,
    WarmStartError,
    fit_off_bang_off,
    grid_averages,
    interval_averages,
)
from .waypoints import WaypointWarmStart, solve_waypoints

__all__ = [
    "blas", "GuidanceProblem", "StabilizationProblem", "WaypointsProblem", "Horizon", "ControlBounds",
    "MultipleShooting", "DirectCollocation", "SingleShooting", "Transcription", "METHODS",
    "SolverOptions", "solve", "recommended", "verify", "Solution",
    "WarmStart", "ConstantWarmStart", "OffBangOffWarmStart", "PiecewiseWarmStart", "FeedbackWarmStart",
    "SolutionWarmStart", "BarycenterWarmStart", "MultiStartWarmStart", "NoWarmStart", "WarmStartError", "fit_off_bang_off", "interval_averages", "grid_averages",
    "herd_clusters", "WaypointWarmStart", "solve_waypoints",
]
