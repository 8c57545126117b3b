"""The one judgement of a solve: its verdicts, defined here once and read by every reader.

* ``accepted`` -- IPOPT stopped at a solution: ``Solve_Succeeded``, or ``Solved_To_Acceptable_Level``
  (with a warning: IPOPT stopped at its looser acceptable tolerances, not the requested one).  The exit
  status of ``gbr`` follows ``accepted`` (3 when it is false).
* ``converged`` -- ``Solve_Succeeded`` only: the requested tolerance was met.
* ``verified`` -- the solution's controls, re-simulated from x0 by an adaptive integrator, stay within the
  verify tolerance of its states (``verification["max_position_error"] <= verification["tolerance"]``),
  the re-simulation itself converged where it was checked (``verification["converged"]``, absent:
  not checked), and it keeps every hard constraint of the user's (``verification["constraints"]``) to
  within the same tolerance.
* ``met`` -- a benchmark row: converged, verified, and within its time target.

Plus ``reached``: the largest evader distance to the target (the *miss*) within the reach tolerance.
"""

from __future__ import annotations

import math

__all__ = ["SOLVE_SUCCEEDED", "ACCEPTABLE_LEVEL", "ACCEPTED_STATUSES", "accepted", "converged", "verified", "met", "reached",
           "acceptable_warning", "VERDICTS"]

SOLVE_SUCCEEDED = "Solve_Succeeded"
ACCEPTABLE_LEVEL = "Solved_To_Acceptable_Level"
ACCEPTED_STATUSES = (SOLVE_SUCCEEDED, ACCEPTABLE_LEVEL)
# What each verdict means, for summaries and documentation.
VERDICTS = {
    "accepted": "IPOPT ended at Solve_Succeeded or Solved_To_Acceptable_Level (the exit status follows it)",
    "converged": "IPOPT ended at Solve_Succeeded: the requested tolerance was met",
    "verified": "the controls, re-simulated from x0, stay within the verify tolerance of the solution's states",
    "met": "a benchmark row: converged, verified and within its time target",
}


def accepted(status: str) -> bool:
    return status in ACCEPTED_STATUSES


def converged(status: str) -> bool:
    return status == SOLVE_SUCCEEDED


def acceptable_warning(status: str) -> str | None:
    """The warning an accepted but not converged solve carries, or None."""
    if status == ACCEPTABLE_LEVEL:
        return "IPOPT stopped at an acceptable level, not at the requested tolerance (Solved_To_Acceptable_Level)"
    return None


def verified(verification: dict, tolerance: float | None = None) -> bool:
    """The re-simulation stays within ``tolerance`` (default: the one it was made with) of the solution, and converged."""
    gap = verification.get("max_position_error", math.inf)
    tol = verification.get("tolerance") if tolerance is None else tolerance
    if tol is None or gap is None or not gap <= tol:
        return False
    if not all(c["largest"] <= tol for c in verification.get("constraints", {}).values()):
        return False
    return bool(verification.get("converged", True))


def met(status: str, is_verified: bool, seconds: float | None, target: float | None) -> bool:
    """A benchmark row's verdict: converged, verified, and (when it has a target) within it."""
    within = target is None or (seconds is not None and seconds <= target)
    return bool(converged(status) and is_verified and within)


def reached(miss: float, tolerance: float) -> bool:
    return bool(miss <= tolerance)
