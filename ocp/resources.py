"""The resource guard: what a transcription will need, estimated before anything is built.

IPOPT with MUMPS stores the factor of the KKT matrix, whose fill is about a dense block per
interval, ``(d n_x)^2`` numbers for collocation (``(2 n_x)^2`` for multiple shooting), since
the pairwise forces couple every agent at every point.  The constant below is fitted to the
peak memory of the scale study (results/scaling.json, N = 4 ... 64) and errs on the high side.
"""

from __future__ import annotations

import os

from .errors import ParameterError

__all__ = ["estimate", "check_resources", "available_bytes", "ResourceError"]

_BASE = 70e6  # the process itself: Python, numpy, casadi, IPOPT
_FILL = 17.0  # peak bytes per stored double of the per-interval dense blocks (fitted, see the module docstring)


class ResourceError(ParameterError):
    """A problem too large for the memory it may use: the message names the estimate and how to raise the limit
    (``SolverOptions.memory_limit_gb``, the parameter it names)."""

    def __init__(self, message: str):
        super().__init__("SolverOptions", "memory_limit_gb", message)


def estimate(problem, method) -> dict:
    """``{"n_variables", "bytes"}``: the NLP's size and the peak memory of its solve, before it is built."""
    nx, M = problem.model.n_states, problem.model.n_drivers
    K = int(method.intervals) * int(getattr(problem, "n_phases", 1))
    if method.name == "single-shooting":
        # Only the controls are unknowns; the reverse sweep keeps the rollout's states at every RK4 stage
        # (about 10 vectors of n_x per substep), and the L-BFGS memory its pairs.
        n_variables = 2 * M * K
        stages = K * (int(method.substeps) + 1) * 10
        return {"n_variables": int(n_variables), "bytes": float(_BASE + 8.0 * (stages * nx + 2 * int(method.memory) * n_variables))}
    if method.name == "collocation":
        d = int(method.degree)
        rows = nx // 2 if method.form == "second-order" else nx
        n_variables = nx * (K + 1) + rows * d * K + 2 * M * K + 1
        width = d * nx
    else:
        n_variables = nx * (K + 1) + 2 * M * K + 1
        width = 2 * nx
    return {"n_variables": int(n_variables), "bytes": float(_BASE + _FILL * 8.0 * K * width**2)}


def available_bytes() -> float | None:
    """The memory this machine has free now (Linux ``MemAvailable``), or None where it cannot tell."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_resources(problem, method, limit_gb: float | None = None) -> dict:
    """Refuse (:class:`ResourceError`) a solve whose estimate exceeds ``limit_gb`` (default: 90 % of the free memory)."""
    est = estimate(problem, method)
    if limit_gb is None:
        free = available_bytes()
        if free is None:
            return est
        limit, source = 0.9 * free, f"90 % of the {free / 1e9:.1f} GB this machine has free"
    else:
        limit, source = float(limit_gb) * 1e9, f"the limit of {float(limit_gb):g} GB"
    if est["bytes"] > limit:
        raise ResourceError(
            f"this problem needs about {est['bytes'] / 1e9:.1f} GB ({est['n_variables']:,} NLP variables: "
            f"{problem.model.n_drivers} drivers, {problem.model.n_evaders} evaders, K = {int(method.intervals)}), more than {source}; "
            "use fewer intervals or evaders, or raise the memory limit (memory_limit_gb)")
    return est
