"""Stabilisation and herds: the fast derivatives against CasADi's AD, the transcriptions against each other, the named problems."""

from __future__ import annotations

import warnings
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from models import ConstantSchedule, HerdingModel, simulate, simulate_intervals
from ocp import (
    BarycenterWarmStart,
    ConstantWarmStart,
    DirectCollocation,
    MultipleShooting,
    SolverOptions,
    StabilizationProblem,
    solve,
)
from ocp.transcription.grading import initial_stiffness
from ocp.barycenter import herd_clusters
from ocp.derivatives import jit_available, nlp_derivatives
from ocp.entry import recommended
from ocp.warmstart import WarmStartError
from problems import catalog
from problems.app.output import solution_summary

# A small herd with flocking: 2 drivers, 3 evaders, friction 10 as in the paper's Section 4.2.
HERD = HerdingModel(2, 3, driver_friction=10.0, evader_friction=10.0)
HERD_X0 = HERD.initial_state([[1.0, 0.0], [-1.0, 0.0]], [[0.0, 0.05], [0.05, -0.05], [-0.05, -0.05]])
PAIR = HerdingModel(2, 1, driver_friction=10.0, evader_friction=10.0)
PAIR_X0 = PAIR.initial_state([[-1.0, 1.0], [1.0, -1.0]], [[0.0, 0.0]])


def herd_problem(final_time=8.0):
    return StabilizationProblem(HERD, HERD_X0, [0.5, 0.5], final_time, 0.1, 0.1)


def pair_problem(final_time=10.0):
    return StabilizationProblem(PAIR, PAIR_X0, [0.5, 0.5], final_time, 0.01, 0.01)


def dense_state_term(sol, samples=8001, dense=None):
    """delta_3 int (1/N) sum_i |u_ei'|^2 + (factor / M) sum_j (|u_dj - u_f|^2 + |u_dj'|^2) dt by the trapezoidal rule on
    the dense solution: independent of the transcription's quadrature; factor = M for driver_terms = "sum".
    ``dense``: ``sol.dense`` on those ``samples`` times, when the caller has it already (it is seconds on 8001 times)."""
    problem = sol.problem
    model, L = problem.model, problem.model.layout
    t = np.linspace(0.0, problem.final_time, samples)
    if dense is None:
        dense = sol.dense(t)
    np.testing.assert_array_equal(dense.times, t)
    X = dense.states
    evaders = sum(np.sum(X[:, L.evader_velocity(i)] ** 2, axis=1) for i in range(model.n_evaders)) / model.n_evaders
    drivers = sum(np.sum((X[:, L.driver_position(j)] - problem.target) ** 2 + X[:, L.driver_velocity(j)] ** 2, axis=1)
                  for j in range(model.n_drivers)) / model.n_drivers
    factor = model.n_drivers if problem.driver_terms == "sum" else 1
    return problem.delta_state * np.trapezoid(evaders + factor * drivers, t)


# --------------------------------------------------------------------------- structured derivatives


@pytest.mark.parametrize("method", [MultipleShooting(8, 2), DirectCollocation(6, 3), DirectCollocation(6, 2, form="first-order"),
                                    DirectCollocation(6, 3, start_grading=2)], ids=["ms", "radau2nd", "radau1st", "graded"])
def test_structured_derivatives_equal_casadis_ad(method):
    """The per-interval symbolic Jacobian, gradient and Hessian, scattered into the NLP's, are CasADi's AD of the whole NLP."""
    tr = method.transcribe(herd_problem())
    rng = np.random.default_rng(3)
    K = method.intervals
    w = tr.initial_guess(8.0, np.full((2, K), 0.8), rng.uniform(-1, 1, (2, K)))
    w = w + 1e-3 * rng.standard_normal(w.size)
    lam_g = rng.standard_normal(tr.nlp["g"].numel())
    sigma = 0.7
    fast = nlp_derivatives(tr)
    x = tr.nlp["x"]
    f, g = tr.nlp["f"], tr.nlp["g"]
    lam = ca.MX.sym("lam", g.numel())
    ref_jac = ca.Function("J", [x], [ca.jacobian(g, x)])
    ref_grad = ca.Function("G", [x], [ca.gradient(f, x)])
    ref_hess = ca.Function("H", [x, lam], [ca.triu(ca.hessian(sigma * f + ca.dot(lam, g), x)[0])])
    p = np.zeros(0)
    f_fast, grad_fast = fast["grad_f"](w, p)
    g_fast, jac_fast = fast["jac_g"](w, p)
    hess_fast = fast["hess_lag"](w, p, sigma, lam_g)
    assert float(f_fast) == pytest.approx(float(ca.Function("f", [x], [f])(w)), rel=1e-12)
    np.testing.assert_allclose(np.asarray(g_fast).ravel(), np.asarray(ca.Function("g", [x], [g])(w)).ravel(), atol=1e-12)
    np.testing.assert_allclose(np.asarray(grad_fast).ravel(), np.asarray(ref_grad(w)).ravel(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ca.DM(jac_fast).full(), ref_jac(w).full(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ca.DM(hess_fast).full(), ref_hess(w, lam_g).full(), rtol=1e-8, atol=1e-9)


def test_structured_and_casadi_derivatives_reach_the_same_optimum():
    p = pair_problem()
    a = solve(p, DirectCollocation(20), ConstantWarmStart(0.0, 10.0), SolverOptions())
    b = solve(p, DirectCollocation(20), ConstantWarmStart(0.0, 10.0), SolverOptions(derivatives="casadi"))
    assert a.success and b.success
    assert a.cost["total"] == pytest.approx(b.cost["total"], rel=1e-7)


# --------------------------------------------------------------------------- transcriptions agree


@pytest.fixture(scope="module")
def pair_solutions():
    p = pair_problem()
    warm = ConstantWarmStart(0.0, 10.0)
    return {
        "second-order": solve(p, DirectCollocation(40), warm),
        "first-order": solve(p, DirectCollocation(40, form="first-order"), warm),
        "multiple-shooting": solve(p, MultipleShooting(80, 4), warm),
    }


def test_second_and_first_order_collocation_are_the_same_discretisation(pair_solutions):
    a, b = pair_solutions["second-order"], pair_solutions["first-order"]
    assert a.success and b.success
    assert a.cost["total"] == pytest.approx(b.cost["total"], rel=1e-6)
    np.testing.assert_allclose(a.states, b.states, atol=1e-5)
    # half the collocation variables
    assert a.raw["n_variables"] < b.raw["n_variables"]


def test_collocation_and_multiple_shooting_agree_on_a_stabilisation(pair_solutions):
    a, b = pair_solutions["second-order"], pair_solutions["multiple-shooting"]
    assert b.success
    assert abs(a.cost["total"] - b.cost["total"]) / b.cost["total"] < 0.01
    for sol in (a, b):
        assert sol.verification["max_position_error"] < 1e-3
        assert sol.verification["max_interval_error"] <= sol.verification["max_position_error"] + 1e-9


def test_cost_terms_add_up_and_match_a_resimulation(pair_solutions):
    sol = pair_solutions["second-order"]
    c = sol.cost
    assert c["total"] == pytest.approx(c["evaders"] + c["state"] + c["running"], rel=1e-12)
    # the running cost by quadrature of the re-simulated controls: (1/M) sum int kappa_c^2
    traj = sol.sample(np.linspace(0.0, 10.0, 401))
    assert traj.running_cost() == pytest.approx(sol.running_unweighted, rel=1e-6)
    assert c["running"] == pytest.approx(0.01 * sol.running_unweighted, rel=1e-9)
    # the state term (drivers averaged, M = 2) integrated on the dense solution
    assert c["state"] == pytest.approx(dense_state_term(sol), rel=2e-3)


# --------------------------------------------------------------------------- verification


def test_interval_simulation_reproduces_a_simulated_trajectory():
    sched = ConstantSchedule(1.0, 0.7)
    times = np.linspace(0.0, 5.0, 21)
    traj = simulate(PAIR, PAIR_X0, sched, 5.0, times=times)
    ends = simulate_intervals(PAIR, traj.states[:-1], times, np.ones((20, 2)), np.full((20, 2), 0.7))
    np.testing.assert_allclose(ends, traj.states[1:], atol=1e-8)
    with pytest.raises(ValueError, match="increasing"):
        simulate_intervals(PAIR, traj.states[:-1], times[::-1], np.ones((20, 2)), np.zeros((20, 2)))


def test_fig12_is_an_unstable_balance_that_the_local_gap_separates_from_discretisation_error():
    """Figure 12's optimum pins the evader between the two drivers: an open-loop re-simulation drifts, the local error stays small."""
    spec = catalog.get("fig12")
    sol = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver())
    assert sol.success
    v = sol.verification
    assert v["max_interval_error"] < 1e-3
    assert v["max_position_error"] > 20 * v["max_interval_error"]
    # the gap grows over time (instability), it is not spread evenly (discretisation)
    traj = sol.sample(sol.times)
    gap = np.linalg.norm(sol.layout.evader_positions(sol.states) - traj.evader_positions(), axis=-1).max(axis=1)
    half = len(gap) // 2
    assert gap[half] < 1e-3 < gap[-1]
    # the solution's own dense output (each time simulated from the node before it) stays on its states
    fine = np.linspace(0.0, sol.final_time, 1201)
    dense = sol.dense(fine)
    np.testing.assert_allclose(dense.states[::6], sol.states, atol=1e-3)
    assert np.max(np.abs(sol.trajectory().sample(fine).states - dense.states)) == 0.0


# --------------------------------------------------------------------------- named problems, warm starts, options


def test_fig13_with_the_recommended_settings():
    spec = catalog.get("fig13")
    problem = spec.problem()
    method, solver, warm = recommended(problem)
    assert spec.method() == method and isinstance(spec.warm_start(), ConstantWarmStart)
    sol = solve(problem, spec.method(), spec.warm_start(), spec.solver())
    assert sol.success and sol.iterations < 60
    assert sol.verification["max_position_error"] < 1e-3
    assert sol.reached and sol.miss < 0.02
    assert set(sol.cost) == {"total", "evaders", "state", "running"}


def test_barycenter_warm_start_reduces_the_herd_to_one_evader():
    problem = herd_problem()
    reduced = BarycenterWarmStart().reduced_problem(problem)
    L, L1 = HERD.layout, reduced.model.layout
    assert reduced.model.n_evaders == 1 and reduced.model.n_drivers == 2
    np.testing.assert_allclose(L1.evader_positions(reduced.x0)[0], L.evader_positions(HERD_X0).mean(axis=0))
    np.testing.assert_allclose(L1.driver_positions(reduced.x0), L.driver_positions(HERD_X0))
    assert reduced.final_time == problem.final_time and reduced.delta_state == problem.delta_state
    summed = BarycenterWarmStart().reduced_problem(replace(problem, driver_terms="sum"))
    assert summed.driver_terms == "sum" and summed.running_weight == problem.running_weight * 2


def test_herd_clusters_split_separate_groups_the_same_way_every_time():
    rng = np.random.default_rng(5)
    blobs = [rng.normal(centre, 0.02, (6, 2)) for centre in ([0.0, 0.0], [1.0, 0.0], [0.0, 1.0])]
    P = np.vstack(blobs)
    labels = herd_clusters(P, 3)
    # each blob is one cluster, whatever its number
    assert sorted(len(set(labels[6 * b : 6 * b + 6])) for b in range(3)) == [1, 1, 1] and len(set(labels)) == 3
    np.testing.assert_array_equal(herd_clusters(P, 3), labels)
    assert set(herd_clusters(P, 1)) == {0}


def test_representatives_replace_the_herd_by_its_clusters_means():
    problem = herd_problem()
    reduced = BarycenterWarmStart(representatives=2).reduced_problem(problem)
    L, L2 = HERD.layout, reduced.model.layout
    labels = herd_clusters(L.evader_positions(HERD_X0), 2)
    means = np.array([L.evader_positions(HERD_X0)[labels == j].mean(axis=0) for j in range(2)])
    assert reduced.model.n_evaders == 2 and reduced.model.flocking
    np.testing.assert_allclose(L2.evader_positions(reduced.x0), means)
    np.testing.assert_allclose(L2.driver_positions(reduced.x0), L.driver_positions(HERD_X0))
    assert BarycenterWarmStart(representatives=2).describe()["representatives"] == 2
    assert "representatives" not in BarycenterWarmStart().describe()
    with pytest.raises(WarmStartError, match="representatives = 3 is not fewer than the herd's 3 evaders"):
        BarycenterWarmStart(representatives=3).reduced_problem(problem)
    with pytest.raises(WarmStartError, match="representatives = 0 must be >= 1"):
        BarycenterWarmStart(representatives=0)


def test_a_herd_solves_from_its_representatives():
    problem = herd_problem()
    sol = solve(problem, DirectCollocation(30), BarycenterWarmStart(intervals=15, representatives=2), SolverOptions(options={"theta_max_fact": 10.0}))
    assert sol.success and sol.warm_start["representatives"] == 2 and sol.warm_start["kind"] == "barycenter"
    assert sol.verification["max_position_error"] < 1e-3


def test_a_reduced_problem_that_does_not_converge_is_reported(monkeypatch):
    import ocp.barycenter

    real = ocp.barycenter.solve_problem
    monkeypatch.setattr(ocp.barycenter, "solve_problem", lambda p, m, w, s, d: real(p, m, w, SolverOptions(max_iter=1), d))
    with pytest.warns(RuntimeWarning) as record:
        final_time, schedule = BarycenterWarmStart(intervals=10, representatives=2).initial(herd_problem())
    said = [str(w.message) for w in record]
    # both reduced problems are reported: the barycenter's (2 x 1), then the representatives' (2 x 2)
    assert [m.split("problem")[0] for m in said] == ["barycenter warm start: the reduced 2 x 1 ", "barycenter warm start: the reduced 2 x 2 "]
    assert all("ended with Maximum_Iterations_Exceeded; its last iterate is used" in m for m in said)
    assert final_time == 8.0


def test_a_herd_solves_from_the_barycenter_warm_start():
    problem = herd_problem()
    sol = solve(problem, DirectCollocation(30), BarycenterWarmStart(intervals=15), SolverOptions(options={"theta_max_fact": 10.0}))
    assert sol.success
    assert sol.warm_start["kind"] == "barycenter"
    assert sol.verification["max_position_error"] < 1e-3


def test_grading_follows_the_initial_stiffness():
    from problems.tomlfile import from_dict

    plain = catalog.get("fig14").to_dict()
    plain["agents"]["evaders"]["min_separation"] = 0.0
    fig13, fig14 = catalog.get("fig13").problem(), from_dict(plain).problem()
    # the plain seed-0 draw has two evaders 0.006 apart; fig13 has no close agents, nor fig14's separated herd
    assert initial_stiffness(fig14) > 100 * initial_stiffness(fig13)
    assert initial_stiffness(catalog.get("fig14").problem()) < initial_stiffness(fig14) / 10
    assert DirectCollocation().grading(fig13) == 0 and MultipleShooting().grading(fig13) == 0
    assert DirectCollocation().grading(fig14) >= 6
    assert DirectCollocation(start_grading=2).grading(fig14) == 2


def test_continuation_and_limited_memory_reach_the_same_optimum(pair_solutions):
    ref = pair_solutions["second-order"]
    p = pair_problem()
    warm = ConstantWarmStart(0.0, 10.0)
    bound = []  # the grids a warm start is bound to (a multi-start solves its starts on it): the coarse solve's, not K = 40

    class Recording(ConstantWarmStart):
        def for_solve(self, method, solver, progress=None):
            bound.append(method.intervals)
            return self

    cont = solve(p, DirectCollocation(40), Recording(0.0, 10.0), continuation=4)
    assert cont.success and cont.warm_start["kind"] == "continuation" and cont.warm_start["from"][0]["intervals"] == 10
    assert bound == [10]
    assert "continuation" in cont.seconds
    assert cont.cost["total"] == pytest.approx(ref.cost["total"], rel=1e-5)
    lbfgs = solve(p, DirectCollocation(40), warm, SolverOptions(hessian="limited-memory", tol=1e-6, max_iter=1000))
    assert lbfgs.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert lbfgs.cost["total"] == pytest.approx(ref.cost["total"], rel=1e-3)
    with pytest.raises(ValueError, match="continuation grids"):
        solve(p, DirectCollocation(40), warm, continuation=[50])


def test_threads_give_the_same_optimum(pair_solutions):
    sol = solve(pair_problem(), DirectCollocation(40), ConstantWarmStart(0.0, 10.0), SolverOptions(parallel=2))
    assert sol.cost["total"] == pytest.approx(pair_solutions["second-order"].cost["total"], rel=1e-9)


@pytest.mark.skipif(not jit_available(), reason="no C compiler on the PATH")
def test_jit_gives_the_same_optimum(pair_solutions):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a failed compilation falls back with a warning: that must not happen here
        sol = solve(pair_problem(), DirectCollocation(40), ConstantWarmStart(0.0, 10.0), SolverOptions(jit=True))
    assert sol.cost["total"] == pytest.approx(pair_solutions["second-order"].cost["total"], rel=1e-9)


def test_bad_solver_options_are_refused():
    with pytest.raises(ValueError, match="hessian"):
        SolverOptions(hessian="bfgs")
    with pytest.raises(ValueError, match="derivatives"):
        SolverOptions(derivatives="numeric")
    with pytest.raises(ValueError, match="parallel"):
        SolverOptions(parallel=0)


# --------------------------------------------------------------------------- the driver sums of the cost


def test_summed_driver_terms_of_guidance_are_the_mean_at_M_times_delta_1():
    # fig8b with driver_terms = "sum" (delta_1 sum_j) is fig8b (delta_1 / M sum_j) with delta_1 doubled: the same NLP
    spec = catalog.get("fig8b")
    plain = spec.problem()
    summed = replace(plain, driver_terms="sum")
    doubled = replace(plain, delta_running=2 * plain.delta_running)
    assert summed.running_weight == doubled.running_weight == 0.002 and plain.running_weight == 0.001
    a = solve(summed, spec.method(intervals=40), spec.warm_start(), spec.solver())
    b = solve(doubled, spec.method(intervals=40), spec.warm_start(), spec.solver())
    assert a.success and b.success and a.iterations == b.iterations
    assert a.cost["total"] == pytest.approx(b.cost["total"], rel=1e-10)
    np.testing.assert_allclose(a.kappa_c, b.kappa_c, atol=1e-8)
    assert a.cost["running"] == pytest.approx(0.002 * a.running_unweighted, rel=1e-12)
    assert a.final_error == pytest.approx(a.cost["terminal"], rel=1e-9)


@pytest.mark.slow
def test_fig13_summed_reproduces_the_papers_pair():
    # The paper's Figure 13: final error 0.001306 (the squared distance), running cost 13.94.
    spec = catalog.get("fig13-sum")
    problem = spec.problem()
    assert problem.driver_terms == "sum" and problem.driver_factor == 4.0
    sol = solve(problem, spec.method(), spec.warm_start(), spec.solver())
    assert sol.success and sol.verification["max_position_error"] < 1e-3
    assert sol.final_error == pytest.approx(0.001306, rel=0.02)
    assert sol.running_unweighted == pytest.approx(13.94, rel=0.02)
    # J's terms as they enter: delta_1 sum_j int kappa_c^2 = delta_1 M (running), and the state term
    # integrated independently of the transcription's quadrature, from the dense solution
    assert sol.cost["running"] == pytest.approx(0.1 * 4 * sol.running_unweighted, rel=1e-12)
    # The dense solution on the 8001 times, once for the three integrals below: it is the model, nodes and controls
    # simulated between the nodes, which the cost's driver_terms do not enter.
    t = np.linspace(0.0, problem.final_time, 8001)
    dense = sol.dense(t)
    assert sol.cost["state"] == pytest.approx(dense_state_term(sol, dense=dense), rel=2e-3)
    # summary.json says which cost it is
    summary = solution_summary(sol, spec.name)
    assert summary["objective"] == {"kind": "stabilization", "target": [1.0, 1.0], "delta_running": 0.1, "delta_state": 0.1, "driver_terms": "sum"}
    assert summary["final_error"] == sol.final_error == pytest.approx(sol.miss**2, rel=1e-12)  # one evader
    # ... and what the same controls cost under the printed cost (the driver sums divided by M): only the drivers' part
    # of the state term changes, the evaders' speeds are a mean over the evaders in both
    printed = summary["cost_as_printed"]
    mean = replace(problem, driver_terms="mean")
    assert replace(sol, problem=mean).model is sol.model  # the same dense solution
    assert printed["running"] == pytest.approx(0.1 * sol.running_unweighted, rel=1e-9)
    assert printed["evaders"] == pytest.approx(sol.cost["evaders"], rel=1e-3)
    assert printed["state"] == pytest.approx(dense_state_term(replace(sol, problem=mean), dense=dense), rel=2e-3)
    # not the summed term divided by M: that would divide the evaders' speed term delta_3 int (1/N) sum |u_ei'|^2 by M too
    speeds = np.trapezoid(np.sum(dense.states[:, sol.layout.evader_velocity(0)] ** 2, axis=1), t) * problem.delta_state
    assert printed["state"] - sol.cost["state"] / 4 == pytest.approx(0.75 * speeds, rel=0.02)
    assert printed["total"] == pytest.approx(printed["evaders"] + printed["state"] + printed["running"], rel=1e-12)


def test_driver_terms_are_checked_where_the_problem_is_made():
    with pytest.raises(ValueError, match=r'driver_terms = "summed": give "mean" .* or "sum"'):
        StabilizationProblem(PAIR, PAIR_X0, [1.0, 1.0], driver_terms="summed")
    assert StabilizationProblem(PAIR, PAIR_X0, [1.0, 1.0], delta_running=0.3, driver_terms="sum").running_weight == pytest.approx(0.6)


def test_fig11_meets_the_papers_pair_read_as_a_squared_final_error():
    # One driver: no reading of the driver sums can differ. The paper: final error 0.12362, running 229.0.
    spec = catalog.get("fig11")
    sol = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver())
    assert sol.success and sol.verification["max_interval_error"] < 1e-3
    assert sol.final_error == pytest.approx(0.12362, rel=0.03)
    assert sol.running_unweighted == pytest.approx(229.0, rel=0.02)
    assert sol.miss > 2.5 * 0.12362  # read as a distance, the paper's number would be far off


def test_the_resimulated_terms_are_cvodes_quadratures_of_the_cost(pair_solutions):
    """verification.resimulated integrates the cost along the re-simulation (CVODES quadratures of the pricing):
    against an independent integral -- the controls re-simulated on 64 points per interval, the state term by
    composite Simpson of its formula written here -- it agrees to the quadrature's own error."""
    sol = pair_solutions["second-order"]
    problem, L = sol.problem, sol.layout
    K, panels = len(sol.times) - 1, 64
    t = np.concatenate([sol.times[:1]] + [np.linspace(a, b, panels + 1)[1:] for a, b in zip(sol.times[:-1], sol.times[1:])])
    X = sol.sample(t).states
    speeds = sum(np.sum(X[:, L.evader_velocity(i)] ** 2, axis=1) for i in range(PAIR.n_evaders)) / PAIR.n_evaders
    drivers = sum(np.sum((X[:, L.driver_position(j)] - problem.target) ** 2 + X[:, L.driver_velocity(j)] ** 2, axis=1)
                  for j in range(PAIR.n_drivers)) / PAIR.n_drivers
    f = problem.delta_state * (speeds + drivers)
    w = np.tile(np.r_[1.0, np.tile([4.0, 2.0], panels // 2)[:-1], 1.0], (K, 1))  # Simpson on each interval's 64 panels
    h = np.diff(sol.times)
    state = sum(h[k] / (3 * panels) * w[k] @ f[k * panels:(k + 1) * panels + 1] for k in range(K))
    again = sol.verification["resimulated"]
    assert again["cost"]["state"] == pytest.approx(state, rel=1e-8)
    assert again["running_unweighted"] == pytest.approx(sol.running_unweighted, rel=1e-9)  # the controls' own integral
    assert sol.verification["converged"] and sol.verification["convergence"]["tolerances"] == [1e-12, 1e-10]


def test_an_unstable_optimums_gap_does_not_depend_on_the_output_grid():
    """Figure 12's optimum is an unstable balance: its re-simulation amplifies every error of the integrator.  One CVODES
    run per control interval, whatever the rows reported inside it: the node states with 2, 8 and 16 output points per
    interval are the same, and so is the gap (it moved 0.222 / 0.2525 / 0.290 when every output row restarted CVODES)."""
    spec = catalog.get("fig12", {"intervals": 60})
    sol = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver())
    gaps = []
    for points in (2, 8, 16):
        t = np.concatenate([sol.times[:1]] + [np.linspace(a, b, points + 1)[1:] for a, b in zip(sol.times[:-1], sol.times[1:])])
        traj = sol.sample(t)
        nodes = traj.states[np.searchsorted(traj.times, sol.times - 1e-12)]
        gaps.append(sol.layout.position_gap(sol.states, nodes))
    assert gaps[0] > 0.05  # unstable: the open-loop re-simulation drifts far from the plan
    assert max(gaps) - min(gaps) <= 0.01 * min(gaps)
    assert sol.verification["max_position_error"] == pytest.approx(gaps[0], rel=0.01)


def test_a_verified_solution_is_confirmed_by_its_resimulated_terms(pair_solutions):
    """The re-simulated terms (verification.resimulated) agree with the transcription's when the solve verifies;
    the running term, a function of the controls alone, is the same number."""
    for name in ("second-order", "multiple-shooting"):
        sol = pair_solutions[name]
        again = sol.verification["resimulated"]
        assert sol.verified
        assert again["cost"]["running"] == pytest.approx(sol.cost["running"], rel=1e-9)
        for term in ("evaders", "state", "total"):
            assert again["cost"][term] == pytest.approx(sol.cost[term], rel=2e-4), (name, term)
        assert again["final_error"] == pytest.approx(sol.final_error, rel=1e-3, abs=1e-9)
        assert again["miss"] == pytest.approx(sol.miss, abs=1e-3)
