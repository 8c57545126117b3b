"""A warm start that solves from several starts in turn and keeps the best local optimum.

The guidance problems of the paper have several local optima (fig10b: J = 0.9796 from the
mirrored constant control, 0.7953 from pure pursuit); which one IPOPT finds depends on the
warm start.  :class:`MultiStartWarmStart` runs the whole solve from each start of a list, keeps
the best and hands its controls to the outer solve, which then starts at that optimum.  Like
:mod:`ocp.barycenter` it sits above :mod:`ocp.engine`, since it runs solves of its own.
"""

from __future__ import annotations

import itertools
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Callable, Mapping

from .methods import DirectCollocation
from .options import SolverOptions, check_ipopt_options
from .barycenter import BarycenterWarmStart
from .warmstart import ConstantWarmStart, DetourWarmStart, FeedbackWarmStart, OffBangOffWarmStart, SolutionWarmStart, WarmStart, WarmStartError

__all__ = ["MultiStartWarmStart", "ChosenStart", "Start", "default_starts", "CHOICE_RULE", "KEPT_RULE"]

# J's this close (relative) count as the same optimum: IPOPT's tolerance leaves differences of this order between two runs to one optimum.
J_TIE = 1e-6
# When the outer solve from the chosen start is not what a multi-start returns (ChosenStart.settle).
KEPT_RULE = ("the chosen start's own solution, as the solve from it ended worse by more than 1e-6 (relative) or unverified; "
             "the solve it replaced is under resolve")
CHOICE_RULE = ("the lowest J among the starts that converged and are verified; if none is verified, the lowest J among those that "
               "converged; J's within 1e-6 (relative) of it are the same optimum, and the earliest such start is kept; "
               "if none converged, the first start's own guess (a warning)")


@dataclass(frozen=True)
class Start:
    """One start of a multi-start: a warm start and IPOPT options for its solve alone.

    ``options`` override the outer solve's ``SolverOptions.options`` for this start's solve (e.g.
    ``{"theta_max_fact": 1e4}``, IPOPT's own default, which lets the first steps go further).
    """

    warm_start: WarmStart
    options: Mapping = field(default_factory=dict)

    def describe(self) -> dict:
        out = self.warm_start.describe()
        if self.options:
            out["options"] = dict(self.options)
        return out


def default_starts(problem) -> tuple[Start, ...]:
    """The default starts for ``problem``'s kind.

    Guidance: the constant-control fit with each sign pattern over the drivers (driver 1's sign
    fixed at +1: a pattern and its negative fit the same controls), the off-bang-off fit with
    kappa_c = +1 and -1 and 0, 1, 2 extra turns, the feedback law (gain 3) and pure pursuit
    (kappa_c = 0, t_f mid-bounds when free).  Stabilisation: the constant kappa_c = 0 over the
    horizon, the constant-control fit and, for a herd, the barycenter warm start (each start of a
    herd costs a full solve); with one evader also the constants kappa_c = +-0.5 and 1, the
    alternating +-1 over the drivers (two or more) and the feedback law with gains 1 and 3.
    """
    M = problem.model.n_drivers
    if problem.kind == "stabilization":
        tf = problem.final_time
        starts = [ConstantWarmStart(0.0, tf), ConstantWarmStart()]
        if problem.model.n_evaders > 1:
            starts.append(BarycenterWarmStart())
        else:
            starts += [ConstantWarmStart(kc, tf) for kc in (0.5, -0.5, 1.0)]
            if M > 1:
                starts.append(ConstantWarmStart(tuple(1.0 if j % 2 == 0 else -1.0 for j in range(M)), tf))
            starts += [FeedbackWarmStart(gain) for gain in (1.0, 3.0)]
        return tuple(Start(w) for w in starts)
    if problem.kind != "guidance":
        raise WarmStartError(f"multi-start warm start: no default starts for a {problem.kind} problem; give starts")
    starts = [ConstantWarmStart(signs=None if all(s == 1 for s in signs) else signs)
              for signs in ((1,) + rest for rest in itertools.product((1, -1), repeat=M - 1))]
    starts += [OffBangOffWarmStart(kappa_c=kc, turns=n) for kc in (1.0, -1.0) for n in (0, 1, 2)]
    lo, hi = problem.horizon.bounds
    starts += [FeedbackWarmStart(), ConstantWarmStart(0.0, 0.5 * (lo + hi) if problem.horizon.free else problem.horizon.final_time)]
    if any(type(getattr(t.source, "shape", None)).__name__ == "Circle" for t in problem.terms):  # a circular obstacle: go round it both ways
        starts += [DetourWarmStart(ConstantWarmStart(), side) for side in (1, -1)]
    return tuple(Start(w) for w in starts)


@dataclass(frozen=True)
class MultiStartWarmStart(WarmStart):
    """Solve from each start in turn; warm-start the outer solve from the best solution.

    The best: the lowest J (the total cost) among the starts that converged and whose
    re-simulation is verified; if none is verified, the lowest J among those that converged;
    ties (J's within :data:`J_TIE`, relative) go to the earlier start.  If no start converged, the first start's own guess is
    used, with a warning.  A start whose guess or solve fails (an error, or IPOPT not
    converging) is recorded, not fatal.

    Each start is solved by the outer solve's method and solver options (given here, or taken
    by :meth:`for_solve`, which :func:`ocp.solve` calls) with the IPOPT defaults of the problem's
    kind (:func:`ocp.tuning.problem_defaults`), as the outer solve is; without them,
    ``DirectCollocation()`` and ``SolverOptions()``.  The outer solve then re-solves from the
    best solution's controls (its states re-simulated from them), which lands at that start's optimum
    up to the tolerance or, on a flat optimum (a running cost with t_f at its bound), slightly lower.

    Parameters
    ----------
    starts : sequence of WarmStart or Start
        User-given starts, solved after the default ones.
    defaults : bool
        Begin with :func:`default_starts` of the problem.
    max_iter : int, optional
        IPOPT's iteration limit for each start (default: the solver's ``max_iter``).
    time_limit : float, optional
        IPOPT's wall-clock limit in seconds for each start (``max_wall_time``; default: none).
    method, solver, progress
        The outer solve's transcription, :class:`SolverOptions` and progress callback
        (``progress("phase", name="start i/n: ...")`` before each start's solve; its IPOPT
        iterations are passed on).

    :meth:`resolve` solves the starts and returns the chosen start (:class:`ChosenStart`), whose
    ``describe()`` (summary.json's ``warm_start``) lists every start's description, J,
    status, iterations, seconds and t_f under ``starts``, and the chosen one's index (0-based)
    under ``chosen``; the multi-start itself is not changed by a solve.
    """

    starts: tuple = ()
    defaults: bool = True
    max_iter: int | None = None
    time_limit: float | None = None
    method: object = field(default=None, compare=False)
    solver: SolverOptions | None = field(default=None, compare=False)
    progress: Callable | None = field(default=None, compare=False, repr=False)
    kind = "multi-start"

    def __post_init__(self):
        starts = tuple(s if isinstance(s, Start) else Start(s) for s in self.starts)
        for s in starts:
            if not isinstance(s.warm_start, WarmStart) or isinstance(s.warm_start, MultiStartWarmStart):
                raise WarmStartError(f"multi-start warm start: a start must be a warm start other than multi-start, not {s.warm_start!r}")
        object.__setattr__(self, "starts", starts)
        if not starts and not self.defaults:
            raise WarmStartError("multi-start warm start: no starts (defaults = false and starts empty); give starts or set defaults = true")
        if self.max_iter is not None and (isinstance(self.max_iter, bool) or int(self.max_iter) != self.max_iter or self.max_iter < 0):
            raise WarmStartError(f"multi-start warm start: max_iter = {self.max_iter!r} must be an integer >= 0")
        if self.time_limit is not None and not float(self.time_limit) > 0:
            raise WarmStartError(f"multi-start warm start: time_limit = {self.time_limit!r} must be > 0 seconds")
        for s in starts:
            check_ipopt_options(dict(s.options))  # a bad option fails now, not after the first starts' solves

    def for_solve(self, method, solver, progress=None):
        """A copy that solves its starts with the outer solve's ``method``, ``solver`` and ``progress`` (those given here win)."""
        return replace(self, method=self.method or method, solver=self.solver or solver, progress=self.progress or progress)

    def all_starts(self, problem) -> tuple[Start, ...]:
        """The starts in the order they are solved: the defaults (when on), then the given ones."""
        return (default_starts(problem) if self.defaults else ()) + self.starts

    def _options(self, start: Start) -> SolverOptions:
        """The outer solve's options with this run's per-start limits and the start's own IPOPT options."""
        solver = self.solver or SolverOptions()
        return replace(solver, max_iter=solver.max_iter if self.max_iter is None else int(self.max_iter), options={**solver.options, **start.options},
                       time_limit=solver.time_limit if self.time_limit is None else float(self.time_limit), verbose=False)

    def initial(self, problem):
        return self.resolve(problem).initial(problem)

    def resolve(self, problem) -> "ChosenStart":
        """Solve every start (:meth:`all_starts`) and return the chosen one (:data:`CHOICE_RULE`) with the record of all."""
        from .entry import dispatch  # the solve each start runs is the outer solve's own route (a transcription or the reduced space)

        if problem.kind == "waypoints":
            raise WarmStartError("multi-start warm start: not for waypoints problems (they are warm-started by the off-bang-off chain)")
        report = self.progress or (lambda event, **info: None)
        method = self.method or DirectCollocation()
        starts = self.all_starts(problem)
        # Only the IPOPT iterations of each start's solve go on: its own phases (build, solve, ...) would hide which start it is.
        iterations = (lambda event, **info: report(event, **info) if event == "iteration" else None) if self.progress else None
        records, solutions = [], []
        for i, start in enumerate(starts):
            report("phase", name=f"start {i + 1}/{len(starts)}: {start.warm_start.kind}")
            t0 = time.perf_counter()
            entry = {"start": start.describe()}
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # a start's warnings are its record's, not the outer solve's
                    sol = dispatch(problem, method, start.warm_start, self._options(start), progress=iterations)
            except (WarmStartError, ValueError, ArithmeticError, RuntimeError) as exc:
                # A start that cannot be built or simulated is one fewer candidate, not the end of the run.
                entry |= {"J": None, "status": f"error: {' '.join(str(exc).split())}", "iterations": 0, "final_time": None, "success": False, "verified": False}
                sol = None
            else:
                entry |= {"J": float(sol.cost["total"]), "status": sol.status, "iterations": int(sol.iterations), "final_time": float(sol.final_time),
                          "success": bool(sol.success), "verified": bool(sol.verified)}
            entry["seconds"] = time.perf_counter() - t0
            records.append(entry)
            solutions.append(sol)
        chosen = _choose(records)
        report("phase", name="warm start")
        if chosen is None:
            warnings.warn("multi-start warm start: no start converged; the outer solve starts from the first start's own guess", RuntimeWarning, stacklevel=2)
            source = starts[0].warm_start
        else:
            source = SolutionWarmStart(solutions[chosen])
        return ChosenStart(source, self._settings() | {"starts": records, "chosen": chosen})

    def _settings(self) -> dict:
        return {"kind": self.kind, "defaults": bool(self.defaults), "max_iter": self.max_iter, "time_limit": self.time_limit, "rule": CHOICE_RULE}

    def describe(self) -> dict:
        """The settings and the given starts (the defaults depend on the problem; a solve records them all: :class:`ChosenStart`)."""
        return self._settings() | {"starts": [{"start": s.describe()} for s in self.starts]}


@dataclass(frozen=True)
class ChosenStart(WarmStart):
    """What a multi-start chose: the guess of ``source`` (the best start's solution, or the first start's own guess when
    none converged), described by ``record`` (the multi-start's settings, every start's outcome and the chosen index)."""

    source: WarmStart
    record: Mapping = field(default_factory=dict, compare=False)
    kind = "multi-start"

    @property
    def simulated(self) -> bool:
        return self.source.simulated

    def initial(self, problem):
        return self.source.initial(problem)

    def guide_states(self, problem, times, states):
        return self.source.guide_states(problem, times, states)

    def describe(self) -> dict:
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self.record.items()}

    def settle(self, solution):
        """The solve from the chosen start, or that start's own solution where it is verified and the solve from it ends
        worse (by more than :data:`J_TIE`, relative) or unverified: the solve re-simulates the start's controls for its
        states and IPOPT's barrier starts afresh, so it can end in a nearby optimum (a pond's constraint points make several).
        The kept solution records the solve it replaced under ``warm_start.kept``, and the seconds of the whole run."""
        best = getattr(self.source, "source", None)
        if not isinstance(self.source, SolutionWarmStart) or not getattr(best, "success", False) or not best.verified:
            return solution
        J, J_best = solution.cost["total"], best.cost["total"]
        if solution.success and solution.verified and not J_best < J - J_TIE * abs(J):
            return solution
        kept = {"rule": KEPT_RULE, "resolve": {"J": J, "status": solution.status, "iterations": solution.iterations, "verified": solution.verified}}
        return replace(best, warm_start=solution.warm_start | {"kept": kept}, seconds=dict(solution.seconds), warnings=list(best.warnings))


def _choose(records: list[dict]) -> int | None:
    """Index of the best record by :data:`CHOICE_RULE`, or None when none converged.

    J's within :data:`J_TIE` (relative) of the lowest are one optimum reached from two starts
    (they differ in rounding only): the earlier start is kept, so the choice does not hang on the last digit.
    """
    for pool in ([i for i, r in enumerate(records) if r["success"] and r["verified"]], [i for i, r in enumerate(records) if r["success"]]):
        if pool:
            low = min(records[i]["J"] for i in pool)
            return min(i for i in pool if records[i]["J"] <= low + J_TIE * abs(low))
    return None
