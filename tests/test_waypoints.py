"""Figure 4 (from the catalogue): the evader through six waypoints in order, by concatenated
off-bang-off controls and by one multi-phase OCP on the shared transcriptions and engine."""

import json

import casadi as ca
import numpy as np
import pytest

from models import simulate
from ocp import ControlBounds, DirectCollocation, MultipleShooting, SolutionWarmStart, SolverOptions, WaypointsProblem
from ocp.derivatives import nlp_derivatives
from ocp.engine import solve_problem
from ocp.waypoints import (
    WaypointWarmStart,
    compare_waypoint_methods,
    compare_waypoints,
    concatenated_off_bang_off,
    solve_waypoints,
    waypoint_comparison,
)
from ocp.tuning import problem_defaults
from problems import catalog, from_dict

K = 12  # intervals per phase: small, for speed (the catalogue's fig4 has 30)


def problem_of(spec, **changes) -> WaypointsProblem:
    """The WaypointsProblem of a waypoints spec: every key of its [objective] and [controls] (as spec.problem() builds it)."""
    o, c = spec.tables["objective"], spec.tables["controls"]
    args = dict(model=spec.model(), x0=spec.initial_state(), waypoints=spec.waypoints, delta_running=o["delta_running"],
                delta_time=o["delta_time"], controls=ControlBounds(tuple(c["pursuit"]), tuple(c["circumvention"])),
                reach_tolerance=o["reach_tolerance"], name=spec.name)
    return WaypointsProblem(**(args | changes))


@pytest.fixture(scope="module")
def fig4():
    return catalog.get("fig4")


@pytest.fixture(scope="module")
def problem(fig4):
    return problem_of(fig4)


@pytest.fixture(scope="module")
def off_bang_off(problem):
    return concatenated_off_bang_off(problem.model, problem.x0, problem.waypoints, kappa_c=1.0)


@pytest.fixture(scope="module")
def solved(problem, off_bang_off):
    return solve_waypoints(problem, MultipleShooting(K, 4), SolverOptions(), off_bang_off=off_bang_off)


def _distances_at(model, x0, schedule, times, waypoints):
    traj = simulate(model, x0, schedule, float(times[-1]), times=np.concatenate([[0.0], times]))
    rows = np.searchsorted(traj.times, times)
    np.testing.assert_allclose(traj.times[rows], times, rtol=0, atol=1e-12)
    return np.linalg.norm(traj.evader_positions()[rows, 0, :] - waypoints, axis=1)


# --------------------------------------------------------------------------- the paper's construction


def test_off_bang_off_passes_every_waypoint_in_order(problem, off_bang_off):
    a, waypoints = off_bang_off, problem.waypoints
    assert np.all(np.diff(a.arrival_times) > 0)
    assert np.all(a.misses < 0.05)
    # Independently of the result's own re-simulation.
    assert np.all(_distances_at(problem.model, problem.x0, a.schedule, a.arrival_times, waypoints) < 0.05)
    # Each segment is off-bang-off with |kappa_c| = 1.
    values = np.unique(np.round(np.asarray(a.schedule.kappa_c), 12))
    assert set(values) <= {-1.0, 0.0, 1.0}
    assert len(a.segments) == len(waypoints)
    for s in a.segments:
        assert s.t_start <= s.t_on <= s.t_off <= s.t_arrive
        assert abs(s.kappa_c) == 1.0
    assert a.running == pytest.approx(sum(s.t_off - s.t_on for s in a.segments), rel=1e-9)


def test_bad_waypoint_input(problem):
    with pytest.raises(ValueError, match="finite"):
        concatenated_off_bang_off(problem.model, problem.x0, [[1.0, np.nan]])
    with pytest.raises(ValueError, match="kappa_c"):
        concatenated_off_bang_off(problem.model, problem.x0, [[1.0, 1.0]], kappa_c=0.0)
    for changes, field in ((dict(waypoints=[[1.0, np.nan]]), "waypoints"), (dict(waypoints=[1.0, 2.0]), "waypoints"),
                           (dict(duration_bounds=(0.0, 1.0)), "duration_bounds"), (dict(delta_time=-1.0), "delta_time"),
                           (dict(reach_tolerance=0.0), "reach_tolerance"), (dict(waypoint_weight=0.0), "waypoint_weight")):
        with pytest.raises(ValueError, match=field):
            WaypointsProblem(**(dict(model=problem.model, x0=problem.x0, waypoints=[[1.0, 1.0]]) | changes))


# --------------------------------------------------------------------------- the multi-phase OCP


def test_multiphase_converges_and_passes_every_waypoint(problem, off_bang_off, solved):
    b, sol = solved.related["multiphase"], solved
    assert b.success, b.status
    assert np.all(np.diff(b.arrival_times) > 0)
    assert np.all(b.misses < 0.05)
    assert np.all(_distances_at(problem.model, problem.x0, b.schedule, b.arrival_times, problem.waypoints) < 0.05)
    assert sol.verification["max_position_error"] < 1e-3
    np.testing.assert_allclose(sol.own_misses, b.misses, atol=1e-3)
    np.testing.assert_allclose(sol.waypoint_misses, b.misses, atol=1e-6)  # two CVODES re-simulations (other output grids)
    # The phase grid: phase p's K intervals have length T_p / K.
    np.testing.assert_allclose(sol.arrival_times, np.cumsum(sol.durations), rtol=1e-12)
    assert sol.final_time == pytest.approx(sol.arrival_times[-1], rel=1e-12)
    for p, T in enumerate(sol.durations):
        np.testing.assert_allclose(np.diff(sol.times[p * K : (p + 1) * K + 1]), T / K, rtol=1e-9)
    # Better than its warm start under its own cost.
    a = off_bang_off
    j_a = np.sum(a.misses**2) + 1e-3 * a.running + 1e-2 * a.final_time
    assert b.cost["total"] <= j_a
    assert b.cost["running_unweighted"] == pytest.approx(b.running, rel=1e-6)
    assert sol.accepted and sol.verified and sol.reached


def test_cost_is_the_multiphase_cost(problem, solved):
    """J = weight sum_p (1/N) sum_i |u_ei(T_1 + ... + T_p) - w_p|^2 + (delta_1/M) sum_j int kappa_c_j^2 + delta_2 sum_p T_p."""
    sol = solved
    L = problem.model.layout
    ends = sol.phase_ends
    misses = np.mean(np.sum((L.evader_positions(sol.states[ends]) - problem.waypoints[:, None, :]) ** 2, axis=-1), axis=1)
    running = np.sum(np.diff(sol.times)[:, None] * sol.kappa_c[:-1] ** 2) / problem.model.n_drivers
    assert sol.cost["waypoints"] == pytest.approx(problem.waypoint_weight * misses.sum(), rel=1e-10)
    assert sol.running_unweighted == pytest.approx(running, rel=1e-10)
    assert sol.cost["running"] == pytest.approx(problem.delta_running * running, rel=1e-10)
    assert sol.cost["time"] == pytest.approx(problem.delta_time * sol.final_time, rel=1e-10)
    assert sol.cost["total"] == pytest.approx(sol.cost["waypoints"] + sol.cost["running"] + sol.cost["time"], rel=1e-12)


def test_both_transcriptions_agree(problem, off_bang_off, solved):
    warm = WaypointWarmStart(chain=off_bang_off)
    dc = solve_problem(problem, DirectCollocation(K), warm, SolverOptions(), problem_defaults(problem))
    ms = solved
    assert dc.success, dc.status
    assert dc.cost["total"] == pytest.approx(ms.cost["total"], rel=1e-3)
    np.testing.assert_allclose(dc.arrival_times, ms.arrival_times, atol=0.05)
    assert [st.name for st in DirectCollocation(K).transcribe(problem).stages] == ["interval", "waypoint"]


def test_a_solution_warm_starts_another_grid_and_method(problem, solved):
    sol = solve_problem(problem, DirectCollocation(8), SolutionWarmStart(solved), SolverOptions(), problem_defaults(problem))
    assert sol.success and sol.iterations < solved.iterations + 5
    assert sol.warm_start["durations_used"] == pytest.approx(list(solved.durations))
    np.testing.assert_allclose(sol.arrival_times, solved.arrival_times, atol=0.1)


@pytest.mark.parametrize("method", [MultipleShooting(3, 2), DirectCollocation(3, 2), DirectCollocation(3, 2, form="first-order")])
def test_structured_derivatives_of_the_multiphase_nlp(problem, method):
    small = WaypointsProblem(problem.model, problem.x0, problem.waypoints[:2], controls=problem.controls)
    tr = method.transcribe(small)
    rng = np.random.default_rng(3)
    w0 = tr.initial_guess([6.0, 4.0], np.ones((1, 6)), rng.uniform(-1, 1, (1, 6)))
    w = w0 + 1e-3 * rng.standard_normal(w0.size)
    lam_g, sigma = rng.standard_normal(tr.nlp["g"].numel()), 0.7
    fast = nlp_derivatives(tr)
    x, f, g = tr.nlp["x"], tr.nlp["f"], tr.nlp["g"]
    lam = ca.MX.sym("lam", g.numel())
    p = np.zeros(0)
    f_fast, grad_fast = fast["grad_f"](w, p)
    _, jac_fast = fast["jac_g"](w, p)
    assert float(f_fast) == pytest.approx(float(ca.Function("f", [x], [f])(w)), rel=1e-12)
    np.testing.assert_allclose(np.asarray(grad_fast).ravel(), np.asarray(ca.Function("G", [x], [ca.gradient(f, x)])(w)).ravel(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ca.DM(jac_fast).full(), ca.Function("J", [x], [ca.jacobian(g, x)])(w).full(), rtol=1e-9, atol=1e-10)
    ref_hess = ca.Function("H", [x, lam], [ca.triu(ca.hessian(sigma * f + ca.dot(lam, g), x)[0])])
    np.testing.assert_allclose(ca.DM(fast["hess_lag"](w, p, sigma, lam_g)).full(), ref_hess(w, lam_g).full(), rtol=1e-8, atol=1e-9)
    # The initial guess is the simulated warm start on the phase grid: T = (6, 4), K = 3 intervals each.
    np.testing.assert_allclose(tr.node_times([6.0, 4.0]), [0, 2, 4, 6, 7 + 1 / 3, 8 + 2 / 3, 10], rtol=1e-12)
    np.testing.assert_allclose(tr.durations(w0), [6.0, 4.0])


def test_comparison_and_summary(off_bang_off, solved):
    out = compare_waypoint_methods(off_bang_off, solved.related["multiphase"])
    assert set(out) == {"off-bang-off", "multiphase", "difference"}
    for side in ("off-bang-off", "multiphase"):
        assert {"final_time", "running_unweighted", "misses", "arrival_times", "seconds"} <= set(out[side])
        assert len(out[side]["misses"]) == 6
    assert out["difference"]["final_time"] == pytest.approx(solved.related["multiphase"].final_time - off_bang_off.final_time)
    summary = waypoint_comparison(solved)
    json.dumps(summary)  # plain data, for summary.json
    assert summary == out  # the solution carries the chain it was warm-started from
    mp = summary["multiphase"]
    assert mp["transcription"]["transcription"] == "multiple-shooting" and mp["transcription"]["intervals"] == K
    assert mp["solver"]["ipopt_defaults"]["theta_max_fact"] == problem_defaults(solved.problem)["theta_max_fact"]
    assert mp["status"] == solved.status and mp["final_time"] == pytest.approx(solved.final_time)


def test_compare_waypoints_is_a_thin_wrapper(fig4):
    out = compare_waypoints(fig4.model(), fig4.initial_state(), fig4.waypoints[:2], intervals_per_phase=10, substeps=3, delta_time=0.02,
                            pursuit=(1.0, 1.0), circumvention=(-4.0, 4.0), max_iter=200, tol=1e-7, ipopt_options={"print_level": 0},
                            reach_tolerance=0.05, kappa_c=1.0, delta_running=0.002)
    sol = out
    assert sol.accepted and set(sol.related) == {"off-bang-off", "multiphase"}
    assert sol.problem.delta_time == 0.02 and sol.problem.delta_running == 0.002 and sol.problem.controls.circumvention == (-4.0, 4.0)
    assert sol.method == MultipleShooting(10, 3) and sol.raw["solver"]["max_iter"] == 200 and sol.raw["solver"]["tol"] == 1e-7
    assert np.all(out.related["multiphase"].misses < 0.05)


# --------------------------------------------------------------------------- every key of a waypoints file reaches the solve


def _two_points(fig4, objective=None, controls=None, method=None, solver=None):
    """Figure 4's first two waypoints as a problem file, with some keys changed, read back through the spec."""
    doc = fig4.to_dict()
    doc["objective"] = doc["objective"] | {"waypoints": doc["objective"]["waypoints"][:2]} | (objective or {})
    doc["controls"] = doc["controls"] | (controls or {})
    doc["method"] = (doc.get("method") or {}) | {"intervals": 10} | (method or {})
    doc["solver"] = (doc.get("solver") or {}) | (solver or {})
    spec = from_dict(doc)
    return problem_of(spec), spec.method(), spec.solver()


@pytest.fixture(scope="module")
def base(fig4):
    problem, method, solver = _two_points(fig4)
    out = solve_waypoints(problem, method, solver)
    assert out.accepted
    return out


def _solve(fig4, base, reuse_chain=True, **changes):
    problem, method, solver = _two_points(fig4, **changes)
    return solve_waypoints(problem, method, solver, off_bang_off=base.related["off-bang-off"] if reuse_chain else None)


def test_objective_keys_reach_the_solve(fig4, base):
    ref = base
    slower = _solve(fig4, base, objective={"delta_time": 0.1})
    assert slower.success and slower.final_time < ref.final_time - 0.1  # time costs more: a shorter trip
    frugal = _solve(fig4, base, objective={"delta_running": 0.01})
    assert frugal.success and frugal.running_unweighted < ref.running_unweighted - 0.1  # kappa_c costs more: less of it
    strict = _solve(fig4, base, reuse_chain=False, objective={"reach_tolerance": 1e-6})
    assert strict.problem.reach_tolerance == 1e-6
    assert strict.accepted and not strict.reached  # the multi-phase optimum misses by ~1e-2: not within 1e-6, and says so


def test_controls_reach_the_solve(fig4, base):
    ref = base
    assert ref.max_abs("kappa_c") > 0.6
    capped = _solve(fig4, base, controls={"circumvention": [-0.4, 0.4]})
    assert capped.success and capped.max_abs("kappa_c") <= 0.4 + 1e-6 and capped.final_time > ref.final_time
    weaker = _solve(fig4, base, reuse_chain=False, controls={"pursuit": [0.8, 0.8]})
    assert np.allclose(weaker.kappa_p, 0.8)
    assert weaker.related["off-bang-off"].final_time != pytest.approx(base.related["off-bang-off"].final_time, rel=1e-3)  # the chain pursues at 0.8 too


def test_method_keys_reach_the_solve(fig4, base):
    ref = base
    assert ref.times.size == 2 * 10 + 1
    finer = _solve(fig4, base, method={"intervals": 14})
    assert finer.times.size == 2 * 14 + 1 and finer.success
    coarse_steps = _solve(fig4, base, method={"substeps": 1})
    assert coarse_steps.method.substeps == 1
    assert coarse_steps.verification["max_interval_error"] > 5 * ref.verification["max_interval_error"]  # RK4's error ~ substeps^-4
    # [method] transcription = "collocation" (and its degree): the same problem by Radau collocation.
    problem, _, solver = _two_points(fig4)
    method = from_dict(fig4.to_dict()).method(transcription="collocation", intervals=10, degree=2)
    dc = solve_waypoints(problem, method, solver, off_bang_off=base.related["off-bang-off"])
    assert dc.success and dc.method.name == "collocation" and dc.method.degree == 2
    assert dc.cost["total"] == pytest.approx(ref.cost["total"], rel=1e-2)


def test_solver_keys_reach_the_solve(fig4, base):
    ref = base
    one = _solve(fig4, base, solver={"max_iter": 1})
    assert one.status == "Maximum_Iterations_Exceeded" and not one.accepted
    loose = _solve(fig4, base, solver={"tol": 1e-2})
    assert loose.success and loose.iterations < ref.iterations
    timed = _solve(fig4, base, solver={"options": {"max_wall_time": 1e-9}})
    assert timed.status == "Maximum_WallTime_Exceeded"
    bfgs = _solve(fig4, base, solver={"hessian": "limited-memory"})
    assert bfgs.raw["solver"]["hessian"] == "limited-memory" and bfgs.iterations != ref.iterations
