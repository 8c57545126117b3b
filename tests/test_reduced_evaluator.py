"""The compiled reduced-space evaluator (ocp.adjoint): its value and gradient against CasADi's AD, its cache, its fallbacks;
and the reduced-space solves that use it (guidance, the refinement of the discretisation, the IPOPT settings).

No timing is asserted: the machine's speed is `gbr bench --scale`'s business.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import casadi as ca
import numpy as np
import pytest

from models import HerdingModel
from models.kernels import ESCOBEDO_2016, KO_ZUAZUA_2020, KernelSet
from ocp import ControlBounds, GuidanceProblem, Horizon, SolverOptions, StabilizationProblem, WaypointsProblem, adjoint, solve
from ocp.options import VERIFY_TOLERANCE
from ocp.methods import SingleShooting
from ocp.reduced import IPOPT_DEFAULTS, OPTIMUM_FRACTION, REFINE_FRACTION, discretisation, ipopt_options
from ocp.rollout import Rollout
from problems import catalog

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _model(M, N, kernels=KO_ZUAZUA_2020, flocking=True, seed=0):
    rng = np.random.default_rng(seed)
    return HerdingModel(M, N, kernels, driver_friction=[1.0 + 0.5 * j for j in range(M)], evader_friction=list(2.0 + rng.uniform(size=N)),
                        flocking=flocking)


def _x0(model, seed=0):
    rng = np.random.default_rng(seed + 100)
    M, N = model.n_drivers, model.n_evaders
    drivers = np.array([[2.0 * np.cos(a), 2.0 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, M, endpoint=False)])
    x0 = model.layout.pack(drivers, rng.uniform(-0.3, 0.3, (N, 2)), rng.normal(size=(M, 2)) * 0.1, rng.normal(size=(N, 2)) * 0.1)
    return x0


def _controls(problem, K, seed=0):
    rng = np.random.default_rng(seed + 7)
    c, M = problem.controls, problem.model.n_drivers
    return np.vstack([rng.uniform(*c.pursuit, (M, K)), rng.uniform(*c.circumvention, (M, K))])


def _casadi(problem, K, substeps, grading):
    """J, its gradient (U, then t_f for guidance), the node states and the terms by CasADi's own AD of Rollout."""
    roll = Rollout(problem, K, substeps, grading)
    inputs = [roll.U] + ([roll.tf] if roll.tf is not None else [])
    grad = ca.vertcat(*[ca.vec(ca.gradient(roll.total, v)) for v in inputs])
    return ca.Function("reference", inputs, [roll.total, grad, roll.states, roll.terms])


def _compare(problem, K=5, substeps=2, grading=0, tf=None, seed=0):
    ev = adjoint.evaluator(problem, K, substeps, grading)
    assert ev.kind == "compiled"
    U = _controls(problem, K, seed)
    ref = _casadi(problem, K, substeps, grading)
    out = ref(U, tf) if tf is not None else ref(U)
    J_ref, g_ref = float(out[0]), np.asarray(out[1]).ravel()
    J, gU, gtf = ev.value_grad(U, tf)
    g = np.concatenate([gU.ravel(order="F")] + ([[gtf]] if tf is not None else []))
    # J to 1e-10 as the gradient: -ffast-math may reorder the herd's sums, and how far that moves J depends on the CPU's FMA
    assert J == pytest.approx(J_ref, rel=1e-10)
    assert np.linalg.norm(g - g_ref) <= 1e-10 * np.linalg.norm(g_ref)
    X, T = ev.rollout(U, tf)
    # the states to rounding, as a herd with close evaders amplifies it over the horizon (J's sum averages it out)
    np.testing.assert_allclose(X, np.asarray(out[2]).T, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(T, np.asarray(out[3]).ravel(), rtol=1e-11, atol=1e-14)
    assert ev.value(U, tf) == pytest.approx(J, rel=1e-15)
    return ev


CASES = [  # (M, N, kernels, flocking, driver_terms, grading)
    (1, 1, KO_ZUAZUA_2020, True, "mean", 0),
    (1, 3, ESCOBEDO_2016, True, "mean", 2),
    (2, 3, KO_ZUAZUA_2020, False, "sum", 0),
    (2, 16, KO_ZUAZUA_2020, True, "sum", 3),
    (4, 1, ESCOBEDO_2016, True, "sum", 1),
    (4, 3, KO_ZUAZUA_2020, True, "mean", 0),
    (4, 16, ESCOBEDO_2016, False, "mean", 4),
    (4, 16, KO_ZUAZUA_2020, True, "mean", 2),
]


@pytest.mark.parametrize("M, N, kernels, flocking, driver_terms, grading", CASES)
def test_stabilisation_value_and_gradient_are_casadis(M, N, kernels, flocking, driver_terms, grading):
    model = _model(M, N, kernels, flocking, seed=M + N)
    problem = StabilizationProblem(model, _x0(model, M * N), np.array([1.0, 0.5]), 6.0, delta_running=0.3, delta_state=0.2,
                                   driver_terms=driver_terms)
    _compare(problem, K=5, substeps=2, grading=grading, seed=N)


@pytest.mark.parametrize("M, N, kernels, flocking, driver_terms, grading", CASES[::2])
def test_guidance_value_and_gradient_with_the_final_time_are_casadis(M, N, kernels, flocking, driver_terms, grading):
    model = _model(M, N, kernels, flocking, seed=M + N)
    problem = GuidanceProblem(model, _x0(model, M + N), np.array([-1.0, 1.0]), delta_running=0.02, delta_time=0.05,
                              horizon=Horizon(None, (0.5, 12.0)), driver_terms=driver_terms)
    _compare(problem, K=6, substeps=2, grading=grading, tf=4.3, seed=M)


def test_the_final_time_derivative_is_the_slope_of_J():
    """dJ/dt_f against a central difference of the compiled J itself (t_f enters every step's length)."""
    model = _model(2, 5)
    problem = GuidanceProblem(model, _x0(model), np.array([1.0, 1.0]), horizon=Horizon(None, (0.5, 10.0)))
    ev = adjoint.evaluator(problem, 8, 3, 1)
    U = _controls(problem, 8)
    _, _, gtf = ev.value_grad(U, 5.0)
    e = 1e-5
    assert gtf == pytest.approx((ev.value(U, 5.0 + e) - ev.value(U, 5.0 - e)) / (2 * e), rel=1e-6)


def _user_kernels():
    """A kernel set that is no polynomial in 1/r^2: printed as C from its CasADi expressions."""
    return KernelSet("user", f_d=lambda r: 1.0 + ca.exp(-r), f_e=lambda r: 1.0 / r**3, psi_d=lambda r: 1.0 / (2.0 * r**4),
                     psi_e=lambda r: 0.05 * ca.tanh(r - 0.3) / (r * r), gamma_m=1.0)


def test_a_users_kernels_are_printed_from_their_expressions():
    model = _model(2, 4, _user_kernels())
    code = adjoint.kernel_code(model)
    assert "exp(" in code and "tanh(" in code and "sqrt(" in code  # printed, not fitted
    problem = StabilizationProblem(model, _x0(model), np.array([1.0, 1.0]), 4.0)
    _compare(problem, K=4, substeps=2, grading=1)
    guidance = GuidanceProblem(model, _x0(model), np.array([1.0, 1.0]), horizon=Horizon(None, (0.5, 10.0)))
    _compare(guidance, K=4, substeps=2, grading=0, tf=3.0)


def test_the_papers_kernels_are_polynomials_in_inverse_squares():
    code = adjoint.kernel_code(_model(2, 3))
    assert "sqrt" not in code and "pow" not in code and "1.0 / r2" in code


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    """A private, empty cache directory; the process's loaded libraries and notices forgotten."""
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    monkeypatch.setattr(adjoint, "_LOADED", {})
    monkeypatch.setattr(adjoint, "_SAID", set())
    return cache / "gbr"


def test_the_library_is_built_once_then_loaded_from_the_cache(own_cache):
    model = _model(2, 3)
    said = []
    first = adjoint.library(model, notify=said.append)
    assert len(said) == 1 and "compiling" in said[0]
    second = adjoint.library(model, notify=said.append)
    assert second == first and len(said) == 1  # the second is a load: nothing compiled, nothing said
    assert os.path.dirname(first) == str(own_cache)
    assert sorted(os.listdir(own_cache)) == [os.path.basename(first)]  # no .part, no source, no build folder
    assert oct(os.stat(own_cache).st_mode & 0o777) == "0o700"
    # another kernel set is another library; the same kernels with other flags replace their stale build
    other = adjoint.library(_model(2, 3, ESCOBEDO_2016))
    assert other != first and len(os.listdir(own_cache)) == 2
    refl = adjoint.library(model, flags=adjoint.FLAGS + ("-fno-unroll-loops",))
    assert refl != first and not os.path.exists(first) and os.path.exists(other)


def test_the_key_covers_the_source_the_flags_and_the_machine(monkeypatch):
    text = adjoint.source(_model(1, 2))
    key = adjoint._key(text, adjoint.FLAGS, "gcc")
    assert adjoint._key(text + " ", adjoint.FLAGS, "gcc") != key
    assert adjoint._key(text, adjoint.FLAGS[:-1], "gcc") != key
    assert adjoint._key(text, adjoint.FLAGS + ("-shared",), "gcc") != key  # how it is linked is part of the flags
    monkeypatch.setattr(adjoint, "_machine", lambda: "another machine")
    assert adjoint._key(text, adjoint.FLAGS, "gcc") != key


def test_an_interrupted_build_leaves_nothing_behind(own_cache, monkeypatch):
    model = _model(1, 2)
    os.makedirs(own_cache, mode=0o700)
    dead = own_cache / "rollout-build-999999999-abc"  # a build whose process was killed (no such pid)
    dead.mkdir()
    (dead / "rollout.c").write_text("/* half */")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(adjoint.subprocess, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        adjoint.library(model)
    assert os.listdir(own_cache) == []  # neither its own build folder nor the dead one's
    monkeypatch.undo()


def test_without_a_compiler_the_casadi_path_is_used_and_said_once(own_cache, monkeypatch):
    monkeypatch.setattr(adjoint, "_compiler", lambda: None)
    model = _model(2, 3)
    problem = StabilizationProblem(model, _x0(model), np.array([1.0, 1.0]), 4.0)
    with pytest.warns(RuntimeWarning, match="not available .*no C compiler.*virtual machine") as record:
        ev = adjoint.evaluator(problem, 4, 2, 0)
    assert ev.kind == "casadi" and len([w for w in record if "not available" in str(w.message)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once: a second evaluator is silent
        again = adjoint.evaluator(problem, 4, 2, 0)
    U = _controls(problem, 4)
    ref = _casadi(problem, 4, 2, 0)(U)
    J, g, _ = again.value_grad(U)
    assert J == pytest.approx(float(ref[0]), rel=1e-14) and np.allclose(g.ravel(order="F"), np.asarray(ref[1]).ravel(), rtol=1e-12, atol=1e-14)
    assert not os.path.exists(own_cache) or os.listdir(own_cache) == []


def test_a_failed_build_falls_back_with_the_compilers_complaint(own_cache, monkeypatch):
    monkeypatch.setattr(adjoint, "FLAGS", ("-O3", "-fno-such-flag-gbr"))
    model = _model(1, 2)
    problem = StabilizationProblem(model, _x0(model), np.array([1.0, 1.0]), 4.0)
    with pytest.warns(RuntimeWarning, match="failed"):
        ev = adjoint.evaluator(problem, 3, 2, 0)
    assert ev.kind == "casadi"
    assert [p for p in os.listdir(own_cache) if not p.endswith(".so")] == []


def test_a_kernel_the_printer_cannot_print_falls_back(own_cache, monkeypatch):
    monkeypatch.delitem(adjoint._UNARY, ca.OP_TANH)
    model = _model(2, 2, _user_kernels())
    problem = StabilizationProblem(model, _x0(model), np.array([1.0, 1.0]), 4.0)
    with pytest.warns(RuntimeWarning, match="printer does not know"):
        assert adjoint.evaluator(problem, 3, 2, 0).kind == "casadi"


def test_importing_compiles_and_writes_nothing(tmp_path):
    cache = tmp_path / "cache"
    env = dict(os.environ, XDG_CACHE_HOME=str(cache), PYTHONPATH=ROOT)
    code = "import ocp, ocp.adjoint, ocp.reduced; import sys; sys.exit(0)"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path)
    assert not cache.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"] or sorted(p.name for p in tmp_path.iterdir()) == []


def test_bad_evaluator_names_are_refused_in_one_line():
    with pytest.raises(ValueError, match="evaluator = 'fast'") as err:
        SingleShooting(evaluator="fast")
    assert "\n" not in str(err.value)
    problem = StabilizationProblem(_model(1, 1), _x0(_model(1, 1)), np.array([1.0, 1.0]), 4.0)
    with pytest.raises(ValueError, match="compiled"):
        adjoint.evaluator(problem, 3, 2, 0, kind="fast")
    with pytest.raises(ValueError, match=r"\(2 M, K\)"):
        adjoint.evaluator(problem, 3, 2, 0).value(np.zeros((3, 3)))


# --------------------------------------------------------------------------- the solves


def test_the_reduced_space_adds_its_ipopt_settings_and_the_users_win():
    opts, added = ipopt_options(SolverOptions(), SingleShooting(), 800)
    for key, value in IPOPT_DEFAULTS.items():
        assert opts[f"ipopt.{key}"] == value and added[key] == value
    assert opts["ipopt.hessian_approximation"] == "limited-memory" and opts["ipopt.limited_memory_max_history"] == SingleShooting().memory
    mine, added = ipopt_options(SolverOptions(options={"acceptable_iter": 15, "limited_memory_max_history": 30}), SingleShooting(), 800)
    assert mine["ipopt.acceptable_iter"] == 15 and mine["ipopt.limited_memory_max_history"] == 30 and "acceptable_iter" not in added


def test_the_refinement_grades_the_first_interval_where_its_error_is_made(monkeypatch):
    """The decision rule on a synthetic error model: an error of the first interval (falls with g) and one of the rest (falls with m)."""
    model = _model(1, 1)
    problem = StabilizationProblem(model, _x0(model), np.array([1.0, 1.0]), 4.0)
    target = REFINE_FRACTION * VERIFY_TOLERANCE

    def fake(first, rest):
        def rollout(m, g, U, tf):
            err = first * 2.0 ** (-4 * g) / m**4 + rest / m**4  # RK4: the error of each part falls as its step to the fourth
            X = np.zeros((5, model.n_states))
            X[1:, 0] = err  # the position gap shows at the nodes
            return X
        return rollout

    m, g, rec = discretisation(problem, SingleShooting(4, substeps=4, start_grading=0), None, None, fake(1e3, 1e-4))
    assert (m, g) == (4, 4) and rec["met"] and rec["tried"][-1]["estimate"] <= target  # grading alone
    m, g, rec = discretisation(problem, SingleShooting(4, substeps=4, start_grading=0), None, None, fake(0.0, 1.0))
    expected = next(m for m in (4, 8, 16, 32, 64) if 1.0 / m**4 <= target)
    assert g == 0 and m == expected > 4 and rec["met"]  # substeps alone (grading would not cut the estimate)
    m, g, rec = discretisation(problem, SingleShooting(4, substeps=4, start_grading=0, refine=False), None, None, fake(0.0, 1.0))
    assert (m, g) == (4, 0) and not rec["refined"]


def test_agents_that_start_close_refine_the_first_interval():
    """Two evaders 0.002 apart: the flocking repulsion's transient is the first interval's, and the refinement grades it."""
    model = HerdingModel(4, 3, driver_friction=10.0, evader_friction=10.0)
    x0 = model.layout.pack([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [[0.0, 0.0], [0.002, 0.0], [0.1, 0.1]])
    problem = StabilizationProblem(model, x0, np.array([1.0, 1.0]), 10.0)
    U0 = np.vstack([np.full((4, 20), 0.5), np.zeros((4, 20))])
    m, g, rec = discretisation(problem, SingleShooting(20, substeps=4, start_grading=0), U0)
    assert rec["met"] and g >= 6 and rec["tried"][0]["estimate"] > 1.0
    # the estimate was right: the chosen rollout is within the target of a much finer one
    fine = adjoint.evaluator(problem, 20, 4 * m, g + 4).rollout(U0)[0]
    chosen = adjoint.evaluator(problem, 20, m, g).rollout(U0)[0]
    assert model.layout.position_gap(chosen, fine) <= REFINE_FRACTION * VERIFY_TOLERANCE


def test_guidance_in_the_reduced_space_matches_collocation_on_fig7():
    spec = catalog.get("fig7")
    problem = spec.problem()
    co = solve(problem, spec.method(), spec.warm_start(), spec.solver())
    ss = solve(problem, SingleShooting(int(spec.method().intervals)), spec.warm_start(), spec.solver())
    assert co.status == ss.status == "Solve_Succeeded" and ss.verified
    assert ss.cost["total"] == pytest.approx(co.cost["total"], rel=1e-5)  # two discretisations of one optimum
    assert ss.final_time == pytest.approx(co.final_time, rel=1e-5)
    assert set(ss.cost) == {"total", "terminal", "running", "time"}
    assert ss.cost["total"] == pytest.approx(ss.cost["terminal"] + ss.cost["running"] + ss.cost["time"], rel=1e-14)
    assert ss.cost["time"] == pytest.approx(problem.delta_time * ss.final_time, rel=1e-14)
    np.testing.assert_allclose(ss.times, np.linspace(0, ss.final_time, 101))
    assert ss.verification["resimulated"]["cost"]["total"] == pytest.approx(ss.cost["total"], rel=1e-6)


def test_a_reduced_space_solve_reports_the_clipped_controls_and_succeeds_at_the_tolerance():
    model = HerdingModel(2, 3, evader_friction=10.0, driver_friction=10.0)
    x0 = model.layout.pack([[-1.0, 0.0], [0.0, -1.0]], [[0.0, 0.0], [0.1, 0.05], [-0.05, 0.1]])
    problem = StabilizationProblem(model, x0, np.array([1.0, 1.0]), 10.0, controls=ControlBounds((0.0, 1.0), (-0.2, 0.2)))
    sol = solve(problem, SingleShooting(20))
    assert sol.status == "Solve_Succeeded" and sol.verified
    # both controls reach their bounds; IPOPT's iterates may lie 1e-8 beyond them, the solution's never do
    assert np.all(np.abs(sol.kappa_c) <= 0.2) and np.any(np.abs(sol.kappa_c) == 0.2)
    assert np.all((sol.kappa_p >= 0.0) & (sol.kappa_p <= 1.0)) and np.any(sol.kappa_p == 1.0)
    ev = adjoint.evaluator(problem, 20, sol.method.substeps, sol.method.start_grading)
    U = np.vstack([sol.kappa_p[:-1].T, sol.kappa_c[:-1].T])
    X, T = ev.rollout(U)
    np.testing.assert_allclose(sol.states, X, rtol=0, atol=0)  # the states are the rollout of the reported controls
    assert sol.cost["total"] == pytest.approx(T[0] + T[1] + T[2], rel=1e-15)
    assert sol.raw["solver"]["ipopt_defaults"]["acceptable_iter"] == 0
    assert sol.method.describe()["evaluator"] == "compiled" and sol.raw["timing"]["evaluator"] == "compiled"


def test_single_shooting_refuses_waypoints_in_one_line():
    model = HerdingModel(1, 1)
    problem = WaypointsProblem(model, model.layout.pack([[-3.0, 0.0]], [[0.0, 0.0]]), np.array([[1.0, 1.0], [2.0, 0.0]]))
    with pytest.raises(ValueError, match="waypoints problem") as err:
        SingleShooting().check(problem)
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_a_herd_guidance_in_the_reduced_space_is_verified():
    """fig17's set-up (one driver, 16 evaders to (4, 4)) as a free-time guidance OCP, from the feedback law's controls."""
    from problems.tomlfile import from_dict

    doc = catalog.get("fig17").to_dict()
    law = doc.pop("schedule")
    doc |= {"name": "fig17-ocp", "horizon": {"final_time": "free", "bounds": [0.5, 30.0]},
            "warm_start": {"kind": "feedback", "gain": law["gain"]}}
    doc.pop("figure", None)
    spec = from_dict(doc)
    sol = solve(spec.problem(), SingleShooting(40), spec.warm_start(), spec.solver())
    assert sol.status == "Solve_Succeeded" and sol.verified
    assert 0.5 < sol.final_time < 30.0 and sol.miss < 0.5
    # each solve's optimum was checked; a re-solve followed exactly those above the optimum's target
    solves = sol.raw["discretisation"]["solves"]
    limit = OPTIMUM_FRACTION * VERIFY_TOLERANCE
    assert solves[-1]["estimate"] <= limit and all(s["estimate"] > limit for s in solves[:-1])
    assert (sol.method.substeps, sol.method.start_grading) == (solves[-1]["substeps"], solves[-1]["start_grading"])
    assert sol.iterations == sum(s["iterations"] for s in solves)


def test_the_scale_study_records_the_evaluators_time():
    from problems.app.benchmark import SCALE_COLUMNS, _evaluation_time, _scale_line

    out = _evaluation_time(2)
    assert "evaluation_ms" in SCALE_COLUMNS and out["evaluation_ms"] > 0 and out["evaluation"]["evaluator"] == "compiled"
    assert out["evaluation"]["value_s"] > 0 and out["evaluation"]["repeats"] >= 5
    row = {"transcription": "single-shooting", "N": 2, "status": "Solve_Succeeded", "converged": True, "iterations": 1, "total_s": 1.0,
           "seconds_per_iteration": 1.0, "peak_gb": 0.1, "J": 1.0, "max_position_error": 0.0, "max_interval_error": 0.0} | out
    assert "ms per objective + gradient" in _scale_line(row)


def test_loading_the_library_leaves_the_processors_floating_point_state_alone(tmp_path):
    """A library linked with -ffast-math would switch on flush-to-zero for the whole process (gcc's crtfastmath.o)."""
    code = ("import numpy as np\nfrom models import HerdingModel\nfrom ocp import adjoint\n"
            "assert 5e-324 * 1.0 > 0 and np.float64(5e-324) * np.float64(1.0) > 0\n"
            "adjoint._load(adjoint.library(HerdingModel(1, 2)))\n"
            "assert 5e-324 * 1.0 > 0, 'subnormals flushed'\nassert np.float64(5e-324) * np.float64(1.0) > 0, 'subnormals flushed'\n"
            "from ocp import StabilizationProblem\nm = HerdingModel(1, 2)\n"
            "p = StabilizationProblem(m, m.layout.pack([[-1.0, 0.0]], [[0.0, 0.0], [0.1, 0.0]]), np.array([1.0, 1.0]), 4.0)\n"
            "adjoint.evaluator(p, 4, 2, 0).value_grad(np.ones((2, 4)))\n"
            "assert 5e-324 * 1.0 > 0, 'subnormals flushed after an evaluation'\n")
    for cache in (tmp_path / "cache", None):  # a fresh build, and the user's cache as the other tests find it
        env = dict(os.environ, PYTHONPATH=ROOT) | ({"XDG_CACHE_HOME": str(cache)} if cache else {})
        done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
