"""Optimal control of the herding model: problems, transcriptions, warm starts, IPOPT solves.

Importing it compiles nothing, changes nothing and loads no solver: each name below is imported from
its module the first time it is used.  ``ocp.blas.activate()`` (which the ``gbr`` command calls)
routes MUMPS's BLAS to numpy's optimised OpenBLAS.
"""

from models.lazy import lazy_exports

# Each public name and the module that defines it (a module's own name: the module itself).
_EXPORTS = {
    "blas": "blas",
    **dict.fromkeys(("GuidanceProblem", "StabilizationProblem", "WaypointsProblem", "Horizon", "ControlBounds"), "problem"),
    **dict.fromkeys(("MultipleShooting", "DirectCollocation", "SingleShooting", "METHODS"), "methods"),
    "Transcription": "transcription.nlp",
    "SolverOptions": "options",
    "ParameterError": "errors",
    **dict.fromkeys(("solve", "recommended"), "entry"),
    "verify": "engine",
    "Solution": "solution",
    **dict.fromkeys(("WarmStart", "ConstantWarmStart", "OffBangOffWarmStart", "PiecewiseWarmStart", "FeedbackWarmStart", "SolutionWarmStart",
                     "NoWarmStart", "WarmStartError", "fit_off_bang_off", "interval_averages", "grid_averages"), "warmstart"),
    **dict.fromkeys(("BarycenterWarmStart", "herd_clusters"), "barycenter"),
    "MultiStartWarmStart": "multistart",
    "WorldContinuation": "continuation",
    "DetourWarmStart": "warmstart",
    **dict.fromkeys(("WaypointWarmStart", "solve_waypoints"), "waypoints"),
    "View": "view",
    "outcome": "outcome",
    **dict.fromkeys(("PathConstraint", "TerminalConstraint", "RunningCost", "TerminalCost"), "terms"),
    **dict.fromkeys(("World", "Obstacle", "Circle", "Polygon", "rectangle", "Fence", "Pen"), "world"),
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
