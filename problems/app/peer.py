"""Figure 7 in a peer tool, rockit (KU Leuven MECO), to time gbr against it (``gbr bench``).

rockit is an optional dependency (``pip install -e ".[peer]"``, PyPI ``rockit-meco``);
nothing here imports it until a rockit solve is asked for.

The problem is set up as a rockit user would: a free final time (``FreeTime``),
one state vector of driver and evader positions and velocities (gbr's layout),
the controls kappa_p in the pursuit bounds and kappa_c in the circumvention
bounds, the cost ``J = |u_e(t_f) - u_f|^2 + delta_1 int kappa_c^2 + delta_2 t_f``
and the t_f bounds, all read from gbr's own ``fig7`` problem.  The right-hand
side is gbr's symbolic model (:meth:`models.HerdingModel.function`), so the
dynamics are the same expression; the transcriptions are rockit's
``DirectCollocation`` (Radau, the spec's degree and K, rockit's first-order form,
which has the same discrete solution as gbr's second-order one) and
``MultipleShooting`` (``intg='rk'``, rockit's RK4, with the spec's substeps as ``M``).
IPOPT gets gbr's options (tol, max_iter, quiet, gbr's MUMPS settings and theta_max_fact).

The initial guess is gbr's own warm start (:class:`ocp.warmstart.ConstantWarmStart`:
kappa_p at its upper bound, the fitted constant kappa_c and t_f), its states
simulated by gbr's CVODES simulation.  With rockit's default guess instead (every
variable 0; t_f the ``FreeTime`` guess, here the middle of the bounds) the driver
sits on the evader, where f_e = 1/r^2 is singular: IPOPT stops at once with
``Invalid_Number_Detected`` with either transcription (0 iterations, NaN in the
first constraint and gradient evaluations; rockit 0.6.7, CasADi 3.8.2), as issue 3
says.  ``solve_fig7_rockit(..., guess="default")`` reproduces it.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import time

import numpy as np

__all__ = ["rockit_available", "solve_fig7_rockit", "PEER_TRANSCRIPTIONS", "INSTALL_HINT"]

PEER_TRANSCRIPTIONS = ("collocation", "multiple-shooting")
INSTALL_HINT = 'pip install -e ".[peer]"'
# The simulated guess is sampled this many times per interval and interpolated linearly in between.
_GUESS_REFINE = 10


def rockit_available() -> bool:
    """Whether rockit can be imported (without importing it)."""
    return importlib.util.find_spec("rockit") is not None


def _ipopt_options(spec, n_variables: int) -> dict:
    """The IPOPT options gbr's own fig7 solve uses (:func:`ocp.options.nlpsol_options` with
    :func:`ocp.tuning.problem_defaults`: tol, max_iter, quiet, the MUMPS settings, ``theta_max_fact``),
    so that both tools run the same IPOPT (the MUMPS settings matter more to rockit than to gbr).
    """
    from ocp.options import nlpsol_options
    from ocp.tuning import problem_defaults

    problem = spec.problem()
    opts = nlpsol_options(spec.solver(), n_variables, problem_defaults(problem))[0]
    opts.pop("expand", None)  # gbr's expand flag is for its own graph; rockit's default is kept
    opts["record_time"] = True  # the nlpsol call's own wall time (t_wall_total), to time the solve apart from the build
    return opts


def solve_fig7_rockit(transcription: str = "collocation", intervals: int | None = None, guess: str = "simulated",
                      spec=None, ipopt_options: dict | None = None) -> dict:
    """Solve Figure 7 with rockit; times the build and the solve apart.

    Parameters
    ----------
    transcription : {"collocation", "multiple-shooting"}
    intervals : int, optional
        K (default: the spec's, 100).
    guess : {"simulated", "default"}
        "simulated": gbr's warm start, simulated (what makes the solve work);
        "default": rockit's own all-zero guess (fails, see the module docstring).
    spec : ProblemSpec, optional
        Default ``catalog.get("fig7")``.
    ipopt_options : dict, optional
        Added to gbr's IPOPT options (nlpsol keys, ``"ipopt.xyz"``).

    Returns
    -------
    dict with ``status``, ``success``, ``iterations``, ``J``, ``t_f``, ``build_s``
    (problem set-up, transcription and the nlpsol, up to a solver ready to run),
    ``warm_start_s`` (gbr's fit and simulation), ``solve_s`` (IPOPT) and
    ``total_s`` (their sum, as gbr's own total), ``n_variables``, ``method``.
    """
    if transcription not in PEER_TRANSCRIPTIONS:
        raise ValueError(f"transcription {transcription!r}: use one of {', '.join(PEER_TRANSCRIPTIONS)}")
    if guess not in ("simulated", "default"):
        raise ValueError(f"guess {guess!r}: use 'simulated' or 'default'")
    import casadi as ca
    import rockit

    from models import simulate
    from ocp.warmstart import interval_averages

    from .. import catalog

    if spec is None:
        spec = catalog.get("fig7")
    problem, gbr_method = spec.problem(), spec.method()
    K = int(intervals if intervals is not None else gbr_method.intervals)
    model = problem.model
    if model.n_drivers != 1 or model.n_evaders != 1:
        raise ValueError("the rockit set-up is Figure 7's: one driver, one evader")
    if not problem.horizon.free:
        raise ValueError("the rockit set-up is Figure 7's: a free final time")

    nx = model.n_states
    t0 = time.perf_counter()
    if guess == "simulated":  # gbr's warm start (timed as gbr's own warm start is, apart from the build)
        tf0, schedule = spec.warm_start().initial(problem)
        kp0, kc0 = interval_averages(schedule, model, problem.x0, tf0, K)  # (1, K), as gbr's solve
        # Simulated on a fine grid (every node among its points), read in between by linear interpolation.
        fine = np.linspace(0.0, tf0, _GUESS_REFINE * K + 1)
        X0 = simulate(model, problem.x0, schedule, tf0, times=fine).states
    else:  # FreeTime needs a guess; the middle of the bounds, as gbr's NoWarmStart
        tf0 = 0.5 * sum(problem.horizon.bounds)
    warm_start_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    ocp = rockit.Ocp(T=rockit.FreeTime(float(tf0)))
    # One state vector in gbr's layout: driver [x, y, vx, vy], then evader [x, y, vx, vy].
    x = ocp.state(nx)
    kp, kc = ocp.control(), ocp.control()
    ocp.set_der(x, model.function()(x, kp, kc))  # gbr's model: the same expression
    ocp.subject_to(ocp.at_t0(x) == problem.x0)
    ocp.subject_to(problem.controls.pursuit[0] <= (kp <= problem.controls.pursuit[1]))
    ocp.subject_to(problem.controls.circumvention[0] <= (kc <= problem.controls.circumvention[1]))
    ocp.subject_to(problem.horizon.bounds[0] <= (ocp.T <= problem.horizon.bounds[1]))
    evader = x[model.layout.evader_position(0)]
    ocp.add_objective(ocp.at_tf(ca.sumsqr(evader - ca.DM(problem.target))))
    ocp.add_objective(problem.running_weight * ocp.integral(kc**2))  # M = 1: mean and sum of the drivers agree
    ocp.add_objective(problem.delta_time * ocp.T)
    n_variables = (K + 1) * nx + 2 * K + 1
    if transcription == "collocation":
        d = int(gbr_method.degree)
        ocp.method(rockit.DirectCollocation(N=K, M=1, degree=d, scheme=gbr_method.scheme))
        described = {"transcription": "collocation", "intervals": K, "degree": d, "scheme": gbr_method.scheme}
        n_variables += K * d * nx
    else:
        m = int(getattr(gbr_method, "substeps", 4))
        ocp.method(rockit.MultipleShooting(N=K, M=m, intg="rk"))
        described = {"transcription": "multiple-shooting", "intervals": K, "substeps": m, "integrator": "rk"}
    ocp.solver("ipopt", {**_ipopt_options(spec, n_variables), **(ipopt_options or {})})
    if guess == "simulated":
        # As a function of ocp.t, not as an (n_x, K + 1) matrix: rockit 0.6.7's DirectCollocation fails on
        # a matrix guess for a state (NameError: 'kron' in direct_collocation.set_initial); a function of
        # time also puts the simulated states at the collocation points, as gbr's warm start does.
        ocp.set_initial(x, ca.interpolant("guess", "linear", [fine], X0.ravel())(ocp.t))
        ocp.set_initial(kp, kp0[0])
        ocp.set_initial(kc, kc0[0])
    ocp.transcribe()  # rockit transcribes lazily in solve(); done here so that the build is timed apart
    setup_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    try:
        sol = ocp.solve()
    except RuntimeError:  # rockit raises when IPOPT fails; the last iterate and the stats are still there
        sol = ocp.non_converged_solution
    call_s = time.perf_counter() - t0
    stats = sol.stats  # a property of rockit's OcpSolution
    # rockit's solve() also bakes the Opti problem and constructs the nlpsol (with its derivative
    # functions); that is build.  The solve is the nlpsol call alone (record_time's t_wall_total),
    # what gbr's seconds["solve"] times.
    solve_s = float(stats.get("t_wall_total", call_s))
    build_s = setup_s + (call_s - solve_s)
    status = str(stats.get("return_status", "unknown"))
    return {
        "tool": "rockit",
        "rockit_version": importlib.metadata.version("rockit-meco"),
        "status": status,
        "success": bool(stats.get("success", False)),
        "iterations": int(stats.get("iter_count", -1)),
        "J": float(sol.value(ocp.objective)),  # at the last iterate when the solve failed
        "t_f": float(sol.value(ocp.T)),
        "build_s": build_s,
        "warm_start_s": warm_start_s,
        "solve_s": solve_s,
        "total_s": build_s + warm_start_s + solve_s,
        "n_variables": int(ocp._method.opti.nx),  # rockit's Opti (no public accessor)
        "n_constraints": int(ocp._method.opti.ng),
        "guess": guess,
        "method": described,
    }
