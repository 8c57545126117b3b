"""Optimal control of the herding model: problems, transcriptions, warm starts, IPOPT solves."""

import os

# IPOPT's MUMPS calls the OpenBLAS bundled with casadi, which starts one thread per core.
# Its idle threads spin: on these KKT systems (many small dense fronts) two threads were
# never faster than one and, with another process on the second core, twice as slow
# (Figure 15: 50 s against 22 s of solve).  OpenBLAS reads the variable when IPOPT's plugin
# is first loaded, which happens at the first nlpsol (after this import); a value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Before anything loads IPOPT: MUMPS's BLAS calls go to numpy's optimised OpenBLAS (ocp/blas.py).
from . import blas as _blas  # noqa: E402

_blas.activate()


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
