"""The transcription methods' settings: how a problem becomes an NLP, chosen by name and numbers.

A method object is frozen and stateless: :meth:`transcribe` builds and returns a new
:class:`ocp.transcription.nlp.Transcription` each time (the work is :mod:`ocp.transcription`'s, one
module per method).  Reading the settings loads no solver: casadi is imported when a method transcribes.

Which to pick
-------------
* ``DirectCollocation(scheme="radau")`` (default for guidance): Radau IIA
  points are stiffly accurate (the last point is the interval end) and
  L-stable.  When a driver passes close to an evader, f_e ~ 1/r^2 makes the
  dynamics locally very stiff; Radau damps the resulting fast modes and IPOPT
  converges in tens of iterations.  Its derivatives are cheap (the model's, at
  the collocation points), but each interval adds ``(d + 1) n_x`` variables
  with dense blocks, so the linear algebra grows like ``K (d n_x)^3``.
* ``DirectCollocation(scheme="legendre")``: Gauss--Legendre points have a higher
  order (2d at the nodes instead of 2d - 1) but are only A-stable: the stiff
  modes are not damped (the stability function tends to +-1), the interval end
  is an extrapolation of the collocation polynomial, and the NLP is much harder
  for IPOPT.  Use it on smooth, non-stiff problems, or warm-started from a
  Radau solution.
* ``form="second-order"`` (the default) or ``"first-order"``: the model is
  ``position' = velocity``, so the positions at the collocation points are the
  integral of the velocity polynomial and need not be variables.  The
  second-order form keeps only the velocities there: the same discrete
  solution with half the collocation variables (results/tuning.md times both).
* ``MultipleShooting(substeps=m)``: RK4 substeps per interval; fewer variables,
  a cheap KKT system, but the derivatives of an RK4 step are dense in the
  state, so each Jacobian and Hessian costs ``O(n_x)`` sweeps through
  ``4 m`` model evaluations: fine for a few agents, slow for a herd.
* ``SingleShooting`` (:mod:`ocp.reduced`): the reduced space of the controls, for herds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import ParameterError

__all__ = ["MultipleShooting", "DirectCollocation", "SingleShooting", "METHODS", "WAYPOINTS_METHOD", "HERD_SUBSTEPS", "LBFGS_MEMORY", "EVALUATORS"]


def _check_int(owner, name, value, lo, hi=None, what=""):
    if isinstance(value, bool) or int(value) != value or value < lo or (hi is not None and value > hi):
        span = f">= {lo}" if hi is None else f"between {lo} and {hi}"
        raise ParameterError(owner, name, f"{name} = {value!r} must be an integer {span}{what}")


def _check_grading(owner, value):
    if value is not None:
        _check_int(owner, "start_grading", value, 0, 30, " (or None: automatic)")


@dataclass(frozen=True)
class MultipleShooting:
    """Multiple shooting: states at the K+1 nodes, ``substeps`` RK4 steps per interval.

    Parameters
    ----------
    intervals : int
        K, the number of control intervals.
    substeps : int
        RK4 steps per interval (the integration error falls as ``substeps**-4``).
    integrator : {"rk4", "cvodes"}
        "cvodes" integrates each interval adaptively (slower; for checking).
    start_grading : int or None
        g: the first interval is integrated in ``g + 1`` geometrically graded
        pieces (``h 2^-g, h 2^-g, h 2^-(g-1), ..., h/2``; one control value),
        each a shooting interval of its own with ``substeps`` RK4 steps, to
        follow a stiff initial transient (agents that start very close).  None (default): the least g with
        ``lambda_0 dt <= 0.5`` for the first RK4 step dt and the initial stiffness lambda_0
        (:func:`ocp.transcription.grading.initial_stiffness`), 0 for every problem without close agents.
    """

    intervals: int = 100
    substeps: int = 4
    integrator: str = "rk4"
    start_grading: int | None = None

    name = "multiple-shooting"

    def __post_init__(self):
        _check_int("MultipleShooting", "intervals", self.intervals, 1)
        _check_int("MultipleShooting", "substeps", self.substeps, 1)
        if self.integrator not in ("rk4", "cvodes"):
            raise ParameterError("MultipleShooting", "integrator", f"integrator = {self.integrator!r} is unknown: use 'rk4' or 'cvodes'")
        _check_grading("MultipleShooting", self.start_grading)

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "integrator": self.integrator}
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "MultipleShooting":
        return MultipleShooting(int(intervals), self.substeps, self.integrator, self.start_grading)

    def grading(self, problem) -> int:
        """The resolved ``start_grading`` for ``problem``: the first RK4 step ``dt`` with ``lambda_0 dt <= 0.5``."""
        if self.integrator == "cvodes":
            return 0
        from .transcription.grading import horizon_length, resolve_grading

        return resolve_grading(self.start_grading, problem, horizon_length(problem) / int(self.intervals) / int(self.substeps), 0.5)

    def state_times(self, final_time: float) -> np.ndarray:
        return np.linspace(0.0, final_time, self.intervals + 1)

    def interval_function(self, problem):
        """``(x, kappa_p, kappa_c, h) -> (x_next, q)`` over one interval (:func:`ocp.transcription.shooting.interval_function`)."""
        from .transcription import shooting

        return shooting.interval_function(self, problem)

    def stage_function(self, problem):
        from .transcription import shooting

        return shooting.stage_function(self, problem)

    def transcribe(self, problem):
        """The NLP of ``problem`` (:func:`ocp.transcription.shooting.transcribe`)."""
        from .transcription import shooting

        return shooting.transcribe(self, problem)


@dataclass(frozen=True)
class DirectCollocation:
    """Direct collocation: a degree-``d`` polynomial per interval through ``d`` collocation points.

    Parameters
    ----------
    intervals : int
        K, the number of control intervals (one control value per interval).
    degree : int
        d, the number of collocation points per interval.
    scheme : {"radau", "legendre"}
        Radau IIA (default; order 2d - 1 at the nodes, stiffly accurate) or
        Gauss--Legendre (order 2d, only A-stable); see the module docstring.
    form : {"first-order", "second-order"}
        "first-order" collocates the whole state, ``Z`` (n_x, d K);
        "second-order" (default) keeps only the velocities at the collocation points,
        ``Z`` (n_x / 2, d K) (x then y of each agent, drivers first), the
        positions there being the integral of the velocity polynomial.  Both
        give the same discrete solution.
    start_grading : int or None
        g: the first interval is split into ``g + 1`` geometrically graded
        collocation elements (``h 2^-g, h 2^-g, ..., h/2``; one control value),
        to resolve a stiff initial transient (agents that start very close).
        None (default): the least g with ``h 2^-g lambda_0 <= 1`` for the
        initial stiffness lambda_0 (:func:`ocp.transcription.grading.initial_stiffness`); 0 for every
        problem without close agents.
    """

    intervals: int = 100
    degree: int = 3
    scheme: str = "radau"
    form: str = "second-order"
    start_grading: int | None = None

    name = "collocation"

    def __post_init__(self):
        _check_int("DirectCollocation", "intervals", self.intervals, 1)
        _check_int("DirectCollocation", "degree", self.degree, 1, 9)
        if self.scheme not in ("radau", "legendre"):
            raise ParameterError("DirectCollocation", "scheme", f"scheme = {self.scheme!r} is unknown: use 'radau' or 'legendre'")
        if self.form not in ("first-order", "second-order"):
            raise ParameterError("DirectCollocation", "form", f"form = {self.form!r} is unknown: use 'first-order' or 'second-order'")
        _check_grading("DirectCollocation", self.start_grading)

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "degree": int(self.degree), "scheme": self.scheme}
        out["form"] = self.form
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "DirectCollocation":
        return DirectCollocation(int(intervals), self.degree, self.scheme, self.form, self.start_grading)

    def grading(self, problem) -> int:
        """The resolved ``start_grading`` for ``problem``."""
        from .transcription.grading import horizon_length, resolve_grading

        return resolve_grading(self.start_grading, problem, horizon_length(problem) / int(self.intervals), 1.0)

    def coefficients(self):
        """Collocation points tau (d,), derivative matrix C (d+1, d), end weights D (d+1,), quadrature B (d+1,)."""
        from .transcription import collocation

        return collocation.coefficients(self)

    def state_times(self, final_time: float) -> np.ndarray:
        from .transcription import collocation

        return collocation.state_times(self, final_time)

    def interval_function(self, problem):
        """``(x, Z, kappa_p, kappa_c, h) -> (defects, x_end, q)`` on one interval (:func:`ocp.transcription.collocation.interval_function`)."""
        from .transcription import collocation

        return collocation.interval_function(self, problem)

    def stage_function(self, problem):
        from .transcription import collocation

        return collocation.stage_function(self, problem)

    def transcribe(self, problem):
        """The NLP of ``problem`` (:func:`ocp.transcription.collocation.transcribe`)."""
        from .transcription import collocation

        return collocation.transcribe(self, problem)


# The reduced space's L-BFGS memory (pairs of steps kept; IPOPT's limited_memory_max_history): more pairs took fewer
# iterations on the herds (docs/large-herds.md has the measurements).
LBFGS_MEMORY = 200

# RK4's stability interval on the negative real axis (|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 for -2.785 <= z <= 0).
RK4_STABLE = 2.78

# RK4 steps per interval for a herd in the reduced space (single shooting): with 4, RK4's error amplified by an unstable end phase
# left the 4 x 64 herd's optimum unverified; with 8 both its local optima verify (docs/large-herds.md).  The other
# transcriptions keep their own defaults; :func:`discretisation` refines further where its estimate asks.
HERD_SUBSTEPS = 8

# The finest discretisation the reduced space's refinement goes to (ocp.reduced.discretisation): 64 substeps, 30 halvings
# of the first interval.
MAX_SUBSTEPS = 64
MAX_GRADING = 30
# The reduced space's evaluators of its objective and gradient (ocp.adjoint): the C discrete adjoint, or CasADi's reverse mode.
EVALUATORS = ("compiled", "casadi")


@dataclass(frozen=True)
class SingleShooting:
    """Reduced space (single shooting): only the controls (and a guidance problem's t_f) are unknowns.

    The states are the RK4 rollout of the controls (:class:`ocp.rollout.Rollout`, the scheme of
    :class:`MultipleShooting` with the same ``substeps`` and graded first interval, so
    both reach the same discrete optimum).  For herds: the unknowns stay ``2 M K`` whatever N is,
    and one gradient costs a few rollouts, ``O(K N^2)``, where collocation factorises dense
    ``(d n_x)^2`` blocks per interval.  Stabilisation (a fixed horizon) and guidance (t_f free within
    its bounds, or fixed); not waypoints (their phases' ends are more than box constraints).

    Parameters
    ----------
    intervals : int
        K, control intervals (piecewise-constant controls).
    substeps : int
        RK4 steps per interval (:data:`HERD_SUBSTEPS` unless given); with ``refine`` the least used.
    start_grading : int or None
        Halvings of the first interval (None: as :meth:`ocp.methods.MultipleShooting.grading`); with ``refine`` the least used.
    memory : int
        The L-BFGS memory (:data:`LBFGS_MEMORY`, IPOPT's ``limited_memory_max_history``).
    compiled : bool
        Use the system C compiler at all: False evaluates in CasADi's virtual machine (slow; for checking).
    evaluator : {"compiled", "casadi"}
        "compiled" (default): the objective and its gradient by the C discrete adjoint of :mod:`ocp.adjoint`,
        built once per kernel set and cached (CasADi's path, with one warning, where it cannot be built);
        "casadi": CasADi's reverse mode through :class:`ocp.rollout.Rollout`, generated as C and compiled (-O2).
    refine : bool
        Before the solve, refine the first interval's grading and then the substeps until the discretisation
        error of the warm start's rollout is below :data:`ocp.reduced.REFINE_FRACTION` of the verification tolerance
        (:func:`ocp.reduced.discretisation`).  The solution's ``method`` has the values used.
    """

    intervals: int = 100
    substeps: int = HERD_SUBSTEPS
    start_grading: int | None = None
    memory: int = LBFGS_MEMORY
    compiled: bool = True
    evaluator: str = "compiled"
    refine: bool = True

    name = "single-shooting"

    def __post_init__(self):
        self.shooting()  # the discretisation's own checks (intervals, substeps, start_grading)
        _check_int("SingleShooting", "memory", self.memory, 1, what=" (L-BFGS pairs)")
        if self.evaluator not in EVALUATORS:
            raise ParameterError("SingleShooting", "evaluator",
                                 f"evaluator = {self.evaluator!r}: use \"compiled\" (the C discrete adjoint) or \"casadi\" (CasADi's reverse mode)")

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "memory": int(self.memory),
               "evaluator": self.evaluator if self.compiled else "casadi (virtual machine)", "refine": bool(self.refine)}
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "SingleShooting":
        return replace(self, intervals=int(intervals))

    def shooting(self) -> MultipleShooting:
        """The multiple-shooting transcription of the same discretisation."""
        return MultipleShooting(int(self.intervals), int(self.substeps), "rk4", self.start_grading)

    def grading(self, problem) -> int:
        return self.shooting().grading(problem)

    def state_times(self, final_time: float) -> np.ndarray:
        return np.linspace(0.0, final_time, int(self.intervals) + 1)

    def check(self, problem, solver=None) -> None:
        """Refuse a problem this mode cannot solve, or IPOPT options it would ignore (one line, before anything is built)."""
        from .options import check_ipopt_options
        from .transcription.grading import horizon_length

        if problem.kind not in ("stabilization", "guidance"):
            raise ParameterError("SingleShooting", "transcription", f"transcription single-shooting solves stabilisation and guidance problems; this is a {problem.kind} problem: "
                             "use collocation or multiple-shooting")
        if problem.terms:
            raise ParameterError("SingleShooting", "transcription", f"transcription single-shooting does not take a problem's own terms ({', '.join(t.name for t in problem.terms)}); "
                             "use collocation or multiple-shooting")
        if problem.model.driver_repulsion != "mean":
            raise ParameterError("SingleShooting", "transcription", f"transcription single-shooting divides the driver-driver repulsion by M, as the "
                                 f"paper prints it; this model has driver_repulsion = {problem.model.driver_repulsion!r}: use collocation or multiple-shooting")
        # RK4 is stable on the friction modes (rate nu) only for nu dt <= 2.78: beyond, the rollout blows up
        # (J ~ 1e165 from any start) and no optimizer can repair it.  A free t_f: its upper bound, the longest steps.
        nu = max(problem.model.driver_friction + problem.model.evader_friction)
        tf = horizon_length(problem)
        dt = tf / int(self.intervals) / int(self.substeps)
        if nu * dt > RK4_STABLE:
            need = int(np.ceil(nu * tf / int(self.intervals) / RK4_STABLE))
            raise ParameterError("SingleShooting", "substeps", f"single-shooting: the RK4 step t_f / (K substeps) = {dt:.3g} with friction {nu:g} is unstable (friction x step must be "
                             f"<= {RK4_STABLE}); use substeps >= {need} or more intervals")
        if solver is not None:
            check_ipopt_options(solver.options)



METHODS = {"multiple-shooting": MultipleShooting, "collocation": DirectCollocation, "single-shooting": SingleShooting}
# The transcription of a waypoints problem when none is given: 30 intervals per phase, multiple shooting with 4 RK4 steps each.
WAYPOINTS_METHOD = MultipleShooting(intervals=30, substeps=4)
