"""The OCP core against the paper's numbers, across transcriptions, and against re-simulation."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

from models import HerdingModel, PiecewiseSchedule, simulate
from ocp import (
    ConstantWarmStart,
    DirectCollocation,
    GuidanceProblem,
    Horizon,
    MultipleShooting,
    OffBangOffWarmStart,
    SolutionWarmStart,
    SolverOptions,
    fit_off_bang_off,
    solve,
)

ONE = HerdingModel(1, 1)
X0 = ONE.initial_state([[-3.0, 0.0]], [[0.0, 0.0]])
TWO = HerdingModel(2, 1)
X0_TWO = TWO.initial_state([[-3.0, 0.5], [-3.0, -0.5]], [[0.0, 0.0]])


def fig7(bounds=(0.5, 12.0)):
    return GuidanceProblem(ONE, X0, [-1.0, 1.0], 0.001, 0.01, Horizon(None, bounds))


@pytest.fixture(scope="module")
def fig7_solutions():
    return {m.name: solve(fig7(), m) for m in (DirectCollocation(), MultipleShooting())}


# --------------------------------------------------------------------------- the paper's numbers


@pytest.mark.parametrize("name", ["collocation", "multiple-shooting"])
def test_fig7_reaches_the_papers_local_solution(fig7_solutions, name):
    sol = fig7_solutions[name]
    assert sol.success and sol.status == "Solve_Succeeded"
    assert abs(sol.final_time - 6.9884) / 6.9884 < 0.01
    assert abs(sol.running_unweighted - 6.9923) / 6.9923 < 0.02
    assert sol.cost["total"] <= 1.01 * (0.001 * 6.9923 + 0.01 * 6.9884)
    assert sol.verification["max_position_error"] < 1e-4
    # kappa_p stays at its upper bound, as the paper reports for the minimum-time strategy
    assert sol.active_bounds()["kappa_p"]["upper"] > 0.9
    # The switching structure says where: full pursuit from t = 0, then (the last few tenths) a release before t_f
    arcs = sol.arcs()
    (first, *rest), = arcs["kappa_p"]
    assert first[:1] == [0.0] and first[2] == "upper" and first[1] > 0.9 * sol.final_time
    assert all(a[0] == b[1] for b, a in zip([first, *rest], rest)) and [first, *rest][-1][1] == pytest.approx(sol.final_time)
    assert sum(a[1] - a[0] for a in [first, *rest] if a[2] == "upper") / sol.final_time == pytest.approx(sol.active_bounds()["kappa_p"]["upper"], abs=0.02)
    assert sol.iterations < 100


def test_fig7_transcriptions_agree(fig7_solutions):
    a, b = fig7_solutions["collocation"], fig7_solutions["multiple-shooting"]
    assert abs(a.cost["total"] - b.cost["total"]) / b.cost["total"] < 0.01
    assert abs(a.final_time - b.final_time) < 0.01
    assert np.max(np.abs(a.kappa_c - b.kappa_c)) < 0.05


def test_cost_terms_add_up_and_match_a_recomputation(fig7_solutions):
    sol = fig7_solutions["collocation"]
    c = sol.cost
    assert c["total"] == pytest.approx(c["terminal"] + c["running"] + c["time"], rel=1e-12)
    terminal = np.sum((sol.evaders_final - [-1.0, 1.0]) ** 2)
    assert c["terminal"] == pytest.approx(terminal, rel=1e-9)
    h = np.diff(sol.times)
    assert sol.running_unweighted == pytest.approx(np.sum(h * sol.kappa_c[:-1, 0] ** 2), rel=1e-9)
    assert c["time"] == pytest.approx(0.01 * sol.final_time)
    # The re-simulated running cost (CVODES quadrature) is the same number.
    assert sol.resimulate().running_cost() == pytest.approx(sol.running_unweighted, rel=1e-9)


def test_fig6_delta2_zero_drives_tf_to_its_bound_and_reports_it():
    p = GuidanceProblem(ONE, X0, [-1.0, 1.0], 0.001, 0.0, Horizon(None, (0.5, 12.0)))
    sol = solve(p, DirectCollocation())
    assert sol.success
    assert sol.cost["total"] < 0.001 * 4.8546
    assert sol.active_bounds()["final_time"] == "upper"
    assert any("upper bound" in w for w in sol.warnings)
    assert sol.verification["max_position_error"] < 1e-4


def test_fig8b_two_drivers_minimum_time():
    p = GuidanceProblem(TWO, X0_TWO, [-1.0, 1.0], 0.001, 0.01, Horizon(None, (0.5, 15.0)))
    sol = solve(p, MultipleShooting())
    assert sol.success
    paper_bound = 0.001 * 5.6042 + 0.01 * 6.9578
    assert abs(sol.final_time - 6.9578) / 6.9578 < 0.02 or sol.cost["total"] < paper_bound
    assert sol.verification["max_position_error"] < 1e-4


@pytest.mark.slow
def test_fig10_two_by_two_converges_with_both_transcriptions():
    # Two evaders that merge (a bounce at ~0.06 against the 1/r^3 short-range repulsion): from the
    # mirrored constant warm start and gbr's guidance default theta_max_fact = 1 both transcriptions
    # converge, to a solution the adaptive integrator reproduces, and agree on J.
    from problems import catalog

    sols = {}
    for transcription in ("collocation", "multiple-shooting"):
        spec = catalog.get("fig10b", {"transcription": transcription})
        sol = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver(max_iter=300))
        assert sol.status == "Solve_Succeeded", transcription
        assert sol.verification["max_position_error"] < 1e-4 and sol.verification["max_interval_error"] < 1e-4
        assert sol.warm_start["signs"] == [-1, 1]
        sols[transcription] = sol
    a, b = sols["collocation"].cost["total"], sols["multiple-shooting"].cost["total"]
    assert abs(a - b) / b < 0.01
    assert 0.5 < sols["collocation"].final_time < 15.0  # minimum time: not at a bound


def test_the_users_ipopt_options_override_gbrs_defaults():
    from ocp.options import nlpsol_options
    from ocp.tuning import problem_defaults

    opts, added = nlpsol_options(SolverOptions(), 3000, problem_defaults(fig7()))
    assert opts["ipopt.theta_max_fact"] == 1.0 and added["theta_max_fact"] == 1.0 and added["mumps_scaling"] == 0
    opts, added = nlpsol_options(SolverOptions(options={"theta_max_fact": 1e4, "ipopt.mumps_scaling": 77}), 3000, problem_defaults(fig7()))
    assert opts["ipopt.theta_max_fact"] == 1e4 and opts["ipopt.mumps_scaling"] == 77
    assert "theta_max_fact" not in added and "mumps_scaling" not in added and added["mumps_pivot_order"] == 7
    # What summary.json records is what the solve used.
    sol = solve(fig7(), DirectCollocation(20), solver=SolverOptions(max_iter=2, options={"theta_max_fact": 1e4}))
    assert "theta_max_fact" not in sol.raw["solver"]["ipopt_defaults"] and sol.raw["solver"]["options"] == {"theta_max_fact": 1e4}


def test_problem_defaults_by_kind():
    from ocp.tuning import RUNNING_COST_OBJECTIVE_SCALE, THETA_MAX_FACT, problem_defaults
    from ocp import StabilizationProblem

    assert problem_defaults(fig7()) == {"theta_max_fact": THETA_MAX_FACT["guidance"]}
    running = GuidanceProblem(ONE, X0, [-1.0, 1.0], 0.001, 0.0, Horizon(None, (0.5, 12.0)))
    assert problem_defaults(running)["obj_scaling_factor"] == RUNNING_COST_OBJECTIVE_SCALE
    stab = StabilizationProblem(ONE, X0, [1.0, 1.0], 10.0, 0.01, 0.01)
    assert problem_defaults(stab) == {"theta_max_fact": THETA_MAX_FACT["stabilization"]}


# --------------------------------------------------------------------------- warm starts


def test_constant_warm_start_fits_kappa_c_for_a_given_final_time():
    # A free horizon with the final time given: kappa_c is fitted for that time (the least miss at
    # t = 10; one constant cannot land a 2-D target at a given time), not taken from the first pass.
    p = fig7()
    tf, schedule = ConstantWarmStart(final_time=10.0).initial(p)
    assert tf == 10.0
    first_pass_kc, first_pass_tf = ConstantWarmStart().fit(p)
    assert abs(first_pass_tf - 8.555) < 0.01 and abs(schedule.kappa_c - first_pass_kc) > 0.05

    def miss_at_10(kc):
        tr = simulate(p.model, p.x0, PiecewiseSchedule([0.0, 10.0], [[1.0]], [[kc]]), 10.0)
        return np.linalg.norm(tr.barycenter()[-1] - p.target)

    assert miss_at_10(schedule.kappa_c) < 0.9 * miss_at_10(first_pass_kc)
    assert miss_at_10(schedule.kappa_c) <= min(miss_at_10(schedule.kappa_c + d) for d in (-0.02, 0.02))


def test_constant_warm_start_within_bounds_beyond_the_stability_bound():
    """Circumvention bounds that lie wholly beyond Theorem 2.1's bound (kappa_c fixed at 5, the bound about 2 here) leave the
    fit no stable value: it fits within the problem's own bounds instead of failing (a fuzzed file once ended in IPOPT's
    "LBX > UBX" error)."""
    from ocp import ControlBounds

    p = GuidanceProblem(ONE, X0, [-1.0, 1.0], 0.001, 0.01, Horizon(None, (0.5, 12.0)), ControlBounds(circumvention=(5.0, 5.0)))
    assert ONE.stability_bound(1.0) < 5.0
    kc, tf = ConstantWarmStart().fit(p)
    assert kc == 5.0 and 0.5 <= tf <= 12.0


def test_mirrored_constant_warm_start_lands_the_barycenter():
    from ocp.warmstart import WarmStartError
    from problems import catalog

    p = catalog.get("fig10b").problem()
    tf, schedule = ConstantWarmStart(signs=(-1, 1)).initial(p)
    kc = np.asarray(schedule.kappa_c)
    assert kc[0] == -kc[1] and kc[0] < 0  # the upper driver turns clockwise, the lower one anticlockwise
    tr = simulate(p.model, p.x0, schedule, tf)
    assert np.linalg.norm(tr.barycenter()[-1] - p.target) < 1e-3
    # The other spelling of the same pattern gives the same controls.
    tf2, schedule2 = ConstantWarmStart(signs=(1, -1)).initial(p)
    assert tf2 == pytest.approx(tf) and np.allclose(schedule2.kappa_c, kc)
    # Asymmetric bounds: every driver's signs[j] * c stays within them.
    from dataclasses import replace

    from ocp.problem import ControlBounds

    narrow = replace(p, controls=ControlBounds(circumvention=(-1.0, 0.15)))
    kc_n = np.asarray(ConstantWarmStart(signs=(-1, 1)).initial(narrow)[1].kappa_c)
    assert np.all(kc_n >= -1.0) and np.all(kc_n <= 0.15)
    one_sided = replace(p, controls=ControlBounds(circumvention=(0.0, 5.0)))
    with pytest.raises(WarmStartError, match="c and -c must both lie within the circumvention bounds"):
        ConstantWarmStart(signs=(-1, 1)).initial(one_sided)
    with pytest.raises(ValueError, match="signs apply to a fitted kappa_c"):
        ConstantWarmStart(kappa_c=0.1, signs=(1, -1))
    with pytest.raises(ValueError, match="must each be"):
        ConstantWarmStart(signs=(1, 0))
    with pytest.raises(WarmStartError, match="one per driver"):
        ConstantWarmStart(signs=(1,)).fit(p)


def test_constant_warm_start_fit_matches_the_paper():
    kc, tf = ConstantWarmStart().fit(fig7(bounds=(0.5, 30.0)))
    assert kc == pytest.approx(0.9094, abs=2e-3)
    assert tf == pytest.approx(8.555, abs=1e-2)


def test_off_bang_off_fit_matches_figure_3():
    t_off, tf = fit_off_bang_off(ONE, X0, [-1.0, 1.0], 2.0, 1.0, 1.0, (0.5, 20.0))
    assert t_off == pytest.approx(9.256, abs=0.01)
    assert tf == pytest.approx(13.0421, abs=0.01)


def test_off_bang_off_warm_start_also_converges():
    sol = solve(fig7(), DirectCollocation(), OffBangOffWarmStart())
    assert sol.success
    assert sol.cost["total"] <= 1.01 * 0.07688


def test_solution_warm_start_onto_another_method_and_grid(fig7_solutions):
    source = fig7_solutions["collocation"]
    sol = solve(fig7(), MultipleShooting(intervals=150), SolutionWarmStart(source))
    assert sol.success
    assert sol.iterations < 30
    assert sol.cost["total"] == pytest.approx(source.cost["total"], rel=0.01)


# --------------------------------------------------------------------------- failures are data


def test_iteration_limit_is_a_reported_failure():
    sol = solve(fig7(), DirectCollocation(), solver=SolverOptions(max_iter=3))
    assert not sol.success
    assert sol.status == "Maximum_Iterations_Exceeded"
    assert sol.iterations == 3
    assert np.all(np.isfinite(sol.states))  # the last iterate is kept


def test_acceptable_level_counts_as_success_with_a_warning():
    opts = SolverOptions(tol=1e-30, options={"acceptable_tol": 1e-2, "acceptable_iter": 2, "acceptable_obj_change_tol": 1e20})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = solve(fig7(), DirectCollocation(intervals=40), solver=opts)
    assert sol.status == "Solved_To_Acceptable_Level"
    assert sol.success
    assert any("acceptable" in str(w.message) for w in caught)
    assert any("acceptable" in w for w in sol.warnings)


def test_out_of_reach_target_converges_but_says_it_missed():
    p = GuidanceProblem(ONE, X0, [-8.0, 6.0], 0.001, 0.01, Horizon(None, (0.5, 3.0)))
    sol = solve(p, DirectCollocation(intervals=40), ConstantWarmStart(kappa_c=0.5, final_time=3.0))
    assert sol.success
    assert not sol.reached
    assert sol.miss > 1.0
    assert sol.active_bounds()["final_time"] == "upper"


# --------------------------------------------------------------------------- convergence order


def _fixed_controls(K):
    rng = np.random.default_rng(3)
    return np.full((1, K), 1.0), rng.uniform(-1.0, 1.0, (1, K))


def _reference(tf, kp, kc):
    K = kp.shape[1]
    grid = np.linspace(0.0, tf, K + 1)
    traj = simulate(ONE, X0, PiecewiseSchedule(grid, kp, kc), tf, times=grid, rtol=1e-13, atol=1e-13)
    return traj.states[-1]


def _slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


def test_rk4_substeps_converge_at_order_four():
    tf, K = 4.0, 8
    kp, kc = _fixed_controls(K)
    ref = _reference(tf, kp, kc)
    p = fig7()
    errs, hs = [], []
    for m in (2, 4, 8, 16):
        step = MultipleShooting(intervals=K, substeps=m).interval_function(p)
        x = X0
        for k in range(K):
            x = np.asarray(step(x, kp[:, k], kc[:, k], tf / K)[0]).ravel()
        errs.append(np.max(np.abs(x - ref)))
        hs.append(tf / K / m)
    assert _slope(hs, errs) == pytest.approx(4.0, abs=0.4)


@pytest.mark.parametrize("form", ["second-order", "first-order"])
@pytest.mark.parametrize("degree", [2, 3])
def test_radau_collocation_converges_at_order_2d_minus_1(degree, form):
    tf = 4.0
    ref_K = 48
    kp, kc = np.ones((1, 1)), np.full((1, 1), 0.7)  # constant control: the order is not limited by jumps
    ref = _reference(tf, kp, kc)
    p = fig7()
    errs, hs = [], []
    for K in (12, 16, 24, 32, ref_K) if degree == 2 else (8, 12, 16, 24):
        method = DirectCollocation(intervals=K, degree=degree, form=form)
        rows = ONE.n_states // 2 if form == "second-order" else ONE.n_states
        guess_rows = [2, 3, 6, 7] if form == "second-order" else slice(None)  # velocities, or the whole state
        step = method.interval_function(p)
        x = X0
        for _ in range(K):
            z = ca.MX.sym("z", rows * degree)
            Z = ca.reshape(z, rows, degree)
            defects, x_end, _q, _g = step(x, Z, kp[:, 0], kc[:, 0], tf / K)
            root = ca.rootfinder("r", "newton", ca.Function("g", [z], [defects]), {"abstol": 1e-14})
            zs = root(np.tile(np.asarray(x).ravel()[guess_rows], degree))
            x = np.asarray(ca.Function("end", [z], [x_end])(zs)).ravel()
        errs.append(np.max(np.abs(x - ref)))
        hs.append(tf / K)
    assert _slope(hs, errs) == pytest.approx(2 * degree - 1, abs=0.5)


def test_a_grid_too_coarse_for_the_dynamics_is_reported(fig7_solutions):
    """Four implicit-Euler intervals cannot follow Figure 7: the solve says its states are not a trajectory."""
    coarse = solve(fig7(), DirectCollocation(intervals=4, degree=1))
    assert coarse.verification["max_interval_error"] > 1e-3
    assert any("local error" in w and "more intervals" in w for w in coarse.warnings)
    fine = fig7_solutions["collocation"]  # solve(fig7(), DirectCollocation()), solved once for the module
    assert fine.verification["max_interval_error"] < 1e-6
    assert not any("local error" in w for w in fine.warnings)
