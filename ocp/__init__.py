"""Optimal control of the herding model: problems, transcriptions, warm starts, IPOPT solves."""

from .methods import METHODS, DirectCollocation, MultipleShooting, Transcription
from .problem import ControlBounds, GuidanceProblem, Horizon, StabilizationProblem
from .solution import Solution
from .solve import SolverOptions, solve, verify
from .warmstart import (
    BarycenterWarmStart,
    ConstantWarmStart,
    FeedbackWarmStart,
    NoWarmStart,
    OffBangOffWarmStart,
    PiecewiseWarmStart,
    SolutionWarmStart,
    WarmStart,
    WarmStartError,
    fit_off_bang_off,
    interval_averages,
    stability_bound,
)

__all__ = [
    "GuidanceProblem", "StabilizationProblem", "Horizon", "ControlBounds",
    "MultipleShooting", "DirectCollocation", "Transcription", "METHODS",
    "SolverOptions", "solve", "verify", "Solution",
    "WarmStart", "ConstantWarmStart", "OffBangOffWarmStart", "PiecewiseWarmStart", "FeedbackWarmStart",
    "SolutionWarmStart", "BarycenterWarmStart", "NoWarmStart", "WarmStartError", "fit_off_bang_off", "interval_averages", "stability_bound",
]
