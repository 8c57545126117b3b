"""A warm start that grows the world's obstacles from small to full size, each solve warm-started from the last.

The default starts ignore the world: their simulated path can run through an obstacle or a fence, and
IPOPT must then push the whole trajectory out of it from an infeasible start -- on a herd passing a gate,
hundreds of short steps.  :class:`WorldContinuation` solves the problem with every obstacle and fence that
came from an :class:`ocp.world.World` shrunk about its centre (``steps``: the fractions of its full size;
a fence shrunk about its centre leaves a wider gate), each solve from the solution of the step before, and
hands the last one to the outer solve, which then starts near its optimum.  Like :mod:`ocp.multistart` it
sits above the engine, since it runs solves of its own (:func:`ocp.entry.dispatch`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

from .errors import ParameterError
from .multistart import ChosenStart
from .options import SolverOptions
from .warmstart import SolutionWarmStart, WarmStart

__all__ = ["WorldContinuation", "scaled_world"]


def scaled_world(problem, fraction: float):
    """``problem`` with every term that came from a world obstacle (its ``source``) rebuilt at ``fraction`` of its size."""
    terms = tuple(t.source.scaled(fraction).term() if getattr(t.source, "scaled", None) else t for t in problem.terms)
    return replace(problem, terms=terms)


@dataclass(frozen=True)
class WorldContinuation(WarmStart):
    """Solve with the obstacles at each of ``steps`` (fractions of full size, increasing, below 1) in turn from ``start``,
    then hand the last solution to the outer solve (module docstring).  ``method``, ``solver``, ``progress``: the outer
    solve's (:meth:`for_solve`); ``describe()`` records each step's status, iterations, seconds and J."""

    steps: tuple = (0.25, 0.5, 0.75)
    start: WarmStart | None = None
    method: object = field(default=None, compare=False)
    solver: SolverOptions | None = field(default=None, compare=False)
    progress: object = field(default=None, compare=False, repr=False)
    kind = "world-continuation"

    def __post_init__(self):
        steps = tuple(float(s) for s in self.steps)
        if not steps or any(not 0 < s < 1 for s in steps) or list(steps) != sorted(set(steps)):
            raise ParameterError("WorldContinuation", "steps", f"steps = {list(self.steps)} must increase within (0, 1): the obstacles' sizes before the full one")
        object.__setattr__(self, "steps", steps)

    def for_solve(self, method, solver, progress=None):
        return replace(self, method=self.method or method, solver=self.solver or solver, progress=self.progress or progress)

    def describe(self) -> dict:
        return {"kind": self.kind, "steps": list(self.steps), "start": None if self.start is None else self.start.describe()}

    def resolve(self, problem) -> ChosenStart:
        from .entry import dispatch, recommended

        if not any(getattr(t.source, "scaled", None) for t in problem.terms):
            raise ParameterError("WorldContinuation", "steps", "the world continuation grows a problem's world obstacles; this problem has none "
                                                               "(give it a World, ocp.world, or another warm start)")
        report = self.progress or (lambda event, **info: None)
        rec = recommended(problem)
        method, solver = self.method or rec[0], self.solver or rec[1]
        warm, records = self.start or rec[2], []
        for i, fraction in enumerate(self.steps):
            report("phase", name=f"continuation {i + 1}/{len(self.steps)}: obstacles at {fraction:.0%}")
            t0 = time.perf_counter()
            sol = dispatch(scaled_world(problem, fraction), method, warm, solver)
            records.append({"fraction": fraction, "status": sol.status, "iterations": int(sol.iterations), "J": float(sol.cost["total"]),
                            "seconds": time.perf_counter() - t0})
            if not sol.accepted:
                break
            warm = SolutionWarmStart(sol)
        report("phase", name="warm start")
        return ChosenStart(warm, self.describe() | {"steps_solved": records})

