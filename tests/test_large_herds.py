"""The reduced-space (single-shooting) solve mode for herds (issue 18): its dynamics, its optimum, its problem files.

The long runs (4 x 16 ... 4 x 128) are `gbr bench --scale`'s; these stay small: a 4 x 2 herd on 20 intervals.
"""

from __future__ import annotations

import numpy as np
import pytest

from models import HerdingModel
from models.kernels import ESCOBEDO_2016, KO_ZUAZUA_2020
from ocp import MultipleShooting, PiecewiseWarmStart, SolverOptions, solve
from ocp.methods import DirectCollocation
from ocp.methods import SingleShooting
from ocp.pairs import inverse_square_polynomial, pair_rhs
from ocp.resources import estimate
from problems.app.benchmark import scale_spec
from problems.schema import ProblemFileError
from problems.spec import validate
from problems.tomlfile import from_dict


@pytest.mark.parametrize("M, N, flocking, kernels", [(1, 1, True, KO_ZUAZUA_2020), (3, 1, False, KO_ZUAZUA_2020), (1, 5, True, KO_ZUAZUA_2020),
                                                     (4, 7, True, ESCOBEDO_2016), (2, 6, False, ESCOBEDO_2016)])
def test_pair_rhs_is_the_model(M, N, flocking, kernels):
    model = HerdingModel(M, N, kernels, driver_friction=[1.0 + j for j in range(M)], evader_friction=3.0, flocking=flocking)
    rng = np.random.default_rng(M * 10 + N)
    f, g = model.function(), pair_rhs(model)
    for _ in range(3):
        x, kp, kc = rng.normal(size=model.n_states), rng.uniform(size=M), rng.normal(size=M)
        np.testing.assert_allclose(np.asarray(g(x, kp, kc)).ravel(), np.asarray(f(x, kp, kc)).ravel(), rtol=1e-11, atol=1e-11)


def test_kernels_in_inverse_squares_are_found_and_others_are_left_alone():
    np.testing.assert_allclose(inverse_square_polynomial(KO_ZUAZUA_2020.psi_e), [0, 0.1, -0.001, 0, 0], atol=1e-12)
    np.testing.assert_allclose(inverse_square_polynomial(ESCOBEDO_2016.f_d), [2, 5.5, -10, 0, 0], atol=1e-10)
    assert inverse_square_polynomial(lambda r: 1.0 / r) is None
    assert inverse_square_polynomial(lambda r: r**2) is None


def _small(transcription="single-shooting", intervals=10, evaders=2):
    """Figure 14's set-up with two evaders on a 10-s horizon (RK4 steps of 1/8 s: friction 10 wants no longer)."""
    d = scale_spec(evaders)
    d["horizon"] = {"final_time": 10.0}
    d["method"] = {"transcription": transcription, "intervals": intervals, "substeps": 8}
    return from_dict(d)


@pytest.fixture(scope="module")
def small_solutions():
    """A 4 x 2 herd on 10 intervals by the three methods, from the same barycenter warm start."""
    spec = _small()
    problem = spec.problem()
    _, barycenter = spec.warm_start().initial(problem)  # its reduced solve once, not once per method
    warm = PiecewiseWarmStart(barycenter.times, barycenter.kappa_p, barycenter.kappa_c)
    # refine=False: the discretisation multiple shooting gets (8 substeps, the same graded first interval)
    out = {"single-shooting": solve(problem, SingleShooting(10, substeps=8, refine=False), warm, SolverOptions())}
    out["multiple-shooting"] = solve(problem, MultipleShooting(10, substeps=8), warm, SolverOptions())
    out["collocation"] = solve(problem, DirectCollocation(10), warm, SolverOptions())
    return out


def test_single_shooting_reaches_collocations_optimum(small_solutions):
    ss, co = small_solutions["single-shooting"], small_solutions["collocation"]
    assert ss.status == "Solve_Succeeded" and co.status == "Solve_Succeeded"
    assert ss.raw["optimality_error"] <= 1e-8
    assert abs(ss.cost["total"] - co.cost["total"]) <= 1e-3 * co.cost["total"]
    assert ss.verified and ss.verification["max_interval_error"] <= 1e-3
    # the cost terms add up, and the states start at x0 on the method's grid
    assert ss.cost["total"] == pytest.approx(ss.cost["evaders"] + ss.cost["state"] + ss.cost["running"], rel=1e-12)
    np.testing.assert_allclose(ss.states[0], ss.problem.x0)
    assert ss.states.shape == (11, ss.problem.model.n_states) and ss.kappa_c.shape == (11, 4)


def test_single_and_multiple_shooting_are_the_same_discretisation(small_solutions):
    ss, ms = small_solutions["single-shooting"], small_solutions["multiple-shooting"]
    assert ms.status == "Solve_Succeeded"
    assert ss.cost["total"] == pytest.approx(ms.cost["total"], rel=1e-7)
    np.testing.assert_allclose(ss.states, ms.states, atol=1e-4)


def test_single_shooting_sizes_do_not_grow_with_the_herd():
    small, big = _small(evaders=2), _small(evaders=64)
    a, b = (estimate(s.problem(), s.method()) for s in (small, big))
    assert a["n_variables"] == b["n_variables"] == 2 * 4 * 10
    assert b["bytes"] < 0.5e9


def test_problem_files_select_single_shooting():
    spec = _small()
    m = spec.method()
    assert isinstance(m, SingleShooting) and m.intervals == 10 and m.describe()["transcription"] == "single-shooting"


def test_single_shooting_refuses_what_it_cannot_solve():
    d = from_dict(scale_spec(2)).to_dict()
    waypoints = {"name": "w", "agents": {"drivers": [[-3.0, 0.0]], "evaders": [[0.0, 0.0]]},
                 "objective": {"kind": "waypoints", "waypoints": [[1.0, 1.0], [2.0, 0.0]]}, "method": {"transcription": "single-shooting"}}
    with pytest.raises(ProblemFileError) as err:
        validate(waypoints)
    assert "method.transcription" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ValueError, match="stabilisation and guidance"):
        SingleShooting().check(from_dict({**waypoints, "method": {"transcription": "multiple-shooting"}}).problem())
    with pytest.raises(ValueError, match="substeps"):
        SingleShooting(substeps=0)
    with pytest.raises(ValueError, match="mu_strategy"):  # IPOPT's options reach it, checked before the build as for any solve
        solve(from_dict(d).problem(), SingleShooting(), solver=SolverOptions(options={"mu_strategy": "fastest"}))
    with pytest.raises(ValueError, match="substeps >= 8"):  # friction 10, h = 2: RK4 steps of 0.5 blow up
        solve(from_dict(d).problem(), SingleShooting(20, substeps=4))


def test_herds_take_eight_substeps_in_the_reduced_space_only():
    assert SingleShooting().substeps == 8 and MultipleShooting().substeps == 4
