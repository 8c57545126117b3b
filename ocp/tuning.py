"""IPOPT settings gbr adds by kind of problem (policy; the measurements behind them: results/tuning.md).

Every solve gets :func:`problem_defaults` of its problem; ``SolverOptions.options`` override them.
"""

from __future__ import annotations

__all__ = ["THETA_MAX_FACT", "RUNNING_COST_OBJECTIVE_SCALE", "problem_defaults"]

# The filter's ceiling on infeasibility, theta_max = theta_max_fact * max(1, theta_0).  IPOPT's
# default 1e4 lets the first steps push an agent through another, where the kernels are
# singular, after which the iterates wander; with 1 every guidance problem of the paper ends in
# Solve_Succeeded.  Stabilisation takes 10: 1 makes a herd's first steps too short; so do waypoints,
# where 1 lands in local optima that miss the waypoints.
THETA_MAX_FACT = {"guidance": 1.0, "stabilization": 10.0, "waypoints": 10.0}

# Running-cost optima (delta_2 = 0) have J ~ 1e-3, whose curvature IPOPT's Hessian
# regularisation swamps: the iterates creep along a flat valley unless the objective is scaled up.
RUNNING_COST_OBJECTIVE_SCALE = 100.0


def problem_defaults(problem) -> dict:
    """IPOPT options gbr sets for this kind of problem: ``theta_max_fact`` (:data:`THETA_MAX_FACT`) and,
    for running-cost guidance (delta_2 = 0), ``obj_scaling_factor`` :data:`RUNNING_COST_OBJECTIVE_SCALE`."""
    out = {"theta_max_fact": THETA_MAX_FACT[problem.kind]}
    if problem.kind == "guidance" and problem.delta_time == 0:
        out["obj_scaling_factor"] = RUNNING_COST_OBJECTIVE_SCALE
    return out
