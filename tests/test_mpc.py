"""The closed loop (ocp.mpc, models.plant, gbr mpc): it reproduces the open loop without mismatch, beats it with
mismatch, falls back when a step fails, refuses bad [plant] keys, writes its outputs, and animates."""

import json

import numpy as np
import pytest
from PIL import Image

from models import ConstantSchedule, HerdingModel, Plant, simulate
from ocp.mpc import MPCOptions, run_mpc
from problems import catalog
from problems.app.cli import run_here
from problems.tomlfile import dumps, from_dict

# fig7 on a coarse grid, re-solved every 0.5 s: cheap, and the loop still re-plans 14 times.
FIG7 = {"intervals": 20}
FIG7_STEP = 0.5


@pytest.fixture(scope="module")
def fig7():
    spec = catalog.get("fig7", FIG7)
    return spec, spec.problem()


def _run(spec, problem, plant=None, **options):
    return run_mpc(problem, plant, MPCOptions(step=FIG7_STEP, **options), spec.method(), spec.warm_start(), spec.solver())


def test_without_mismatch_the_loop_reproduces_the_open_loop_optimum(fig7):
    spec, problem = fig7
    r = _run(spec, problem)
    s = r.summary
    assert s["failed_steps"] == 0 and s["steps"] >= 10
    # The principle of optimality: the tail of the optimum is the optimum of the tail.
    assert s["cost"]["total"] == pytest.approx(s["open_loop_plan_cost"], rel=0.01)
    assert s["final_time"] == pytest.approx(r.initial.final_time, rel=0.01)
    assert s["reached"] and s["time_to_target"] <= s["final_time"]


def test_a_failed_step_falls_back_to_the_shifted_previous_plan(fig7, monkeypatch):
    spec, problem = fig7
    # A real failure: IPOPT may not iterate (max_iter = 0), so every step ends in Maximum_Iterations_Exceeded.
    r = _run(spec, problem, max_iter=0)
    s = r.summary
    assert s["failed_steps"] == s["steps"] - 1 > 5
    assert {f["status"] for f in s["failures"]} == {"Maximum_Iterations_Exceeded"}
    assert all("previous plan" in f["applied"] for f in s["failures"])
    # Nothing but the first plan was ever applied: the loop is the open loop, control for control.
    ol = r.open_loop
    assert r.trajectory.final_time == pytest.approx(ol.final_time, abs=1e-12)
    assert np.allclose(r.trajectory.final_state, ol.final_state, atol=1e-9)
    assert s["cost"]["total"] == pytest.approx(s["open_loop"]["cost"]["total"], rel=1e-9)


def test_one_failed_step_is_counted_and_the_loop_goes_on(fig7, monkeypatch):
    from ocp.mpc.controller import Controller

    spec, problem = fig7
    real = Controller.solve_nlp
    calls = []

    def flaky(self, w0, lbx, ubx):
        calls.append(1)
        w, status, it = real(self, w0, lbx, ubx)
        return (w, "Restoration_Failed", it) if len(calls) == 3 else (w, status, it)

    monkeypatch.setattr(Controller, "solve_nlp", flaky)
    s = _run(spec, problem).summary
    assert s["failed_steps"] == 1 and s["failures"][0]["step"] == 3 and s["failures"][0]["status"] == "Restoration_Failed"
    assert s["cost"]["total"] == pytest.approx(s["open_loop_plan_cost"], rel=0.01)  # one shifted plan costs (almost) nothing here


def test_under_mismatch_the_loop_holds_what_the_open_loop_plan_loses():
    # fig12's set-up (two drivers pin the evader at an unstable balance), shortened to 30 s on a coarser grid,
    # the plant's evader with 1 % more friction than the model's.
    doc = catalog.get("fig12").to_dict()
    doc["horizon"]["final_time"] = 30.0
    doc["warm_start"]["final_time"] = 30.0
    doc["method"]["intervals"] = 50
    doc["plant"] = {"friction": {"drivers": 10.0, "evaders": 10.1}}
    spec = from_dict(doc)
    options = spec.mpc_options()
    assert options.horizon == "receding" and options.step == pytest.approx(0.6)
    r = run_mpc(spec.problem(), spec.plant(), options, spec.method(), spec.warm_start(), spec.solver())
    s = r.summary
    assert s["failed_steps"] == 0
    assert s["miss"] < 0.1 * s["open_loop"]["miss"]
    assert s["cost"]["total"] < s["open_loop"]["cost"]["total"]


def test_the_plant_is_the_model_without_mismatch_and_its_noise_is_seeded():
    model = HerdingModel(1, 1)
    x0 = model.initial_state([[-3, 0]], [[0, 0]])
    run = Plant(model).start(x0)
    run.advance([0.0, 1.0, 2.5], [[1.0], [0.5]], [[0.8], [-0.3]])
    ref = simulate(model, x0, ConstantSchedule(1.0, 0.8), 1.0, samples=2).final_state
    ref = simulate(model, ref, ConstantSchedule(0.5, -0.3), 1.5, samples=2).final_state
    assert np.allclose(run.x, ref, atol=1e-8)

    noisy = Plant.from_model(model, evader_friction=2.5, acceleration_noise=0.3, measurement_noise=0.01, seed=7)
    a, b = noisy.start(x0), noisy.start(x0)
    for run in (a, b):
        run.advance([0.0, 1.0], [[1.0]], [[0.8]])
    assert np.array_equal(a.x, b.x) and np.array_equal(a.measure(), b.measure())
    quiet = Plant.from_model(model, evader_friction=2.5).start(x0).advance([0.0, 1.0], [[1.0]], [[0.8]])
    assert not np.allclose(a.x, quiet)  # the acceleration noise moved the evader
    assert 0 < np.linalg.norm(a.measure() - a.x) < 0.1


def test_kernel_gains_scale_the_plants_kernels():
    model = HerdingModel(1, 1, flocking=False)
    x = model.initial_state([[-1.0, 0.5]], [[0.0, 0.0]])  # at rest: the evader's acceleration is f_e's repulsion alone
    plant = Plant.from_model(model, kernel_gains={"f_e": 2.0})
    acc = lambda m: np.asarray(m.function()(x, [1.0], [0.0])).ravel()[6:8]  # noqa: E731 - the evader's acceleration rows
    assert np.allclose(acc(plant.model), 2.0 * acc(model)) and np.linalg.norm(acc(model)) > 0.1
    with pytest.raises(ValueError, match="unknown kernel gain f_x"):
        Plant.from_model(model, kernel_gains={"f_x": 1.0})


@pytest.mark.parametrize("plant, key", [
    ({"frcition": 2.0}, "plant.frcition"),
    ({"friction": {"evaders": [2.0, 2.0]}}, "plant.friction.evaders"),
    ({"kernel_gains": {"f_x": 1.0}}, "plant.kernel_gains.f_x"),
    ({"acceleration_noise": -0.1}, "plant.acceleration_noise"),
    ({"seed": 1.5}, "plant.seed"),
])
def test_bad_plant_keys_are_one_line_errors_with_exit_2(tmp_path, capsys, plant, key):
    doc = catalog.get("fig7").to_dict()
    doc["plant"] = plant
    path = tmp_path / "bad.toml"
    path.write_text(dumps(doc))  # dumps takes a dict as it is: the file is written without being validated
    assert run_here(["mpc", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and err[0].startswith("gbr: error:")
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def mpc_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("mpc") / "fig7"
    assert run_here(["mpc", "fig7", "--intervals", "20", "--step", "1.0", "--out", str(out), "--quiet"]) == 0
    return out


def test_gbr_mpc_writes_its_outputs(mpc_out):
    assert sorted(p.name for p in mpc_out.iterdir()) == [".gbr-output.json", "open-loop.png", "steps.csv", "summary.json", "trajectory.csv",
                                                          "trajectory.png"]
    s = json.loads((mpc_out / "summary.json").read_text())
    assert s["kind"] == "mpc" and s["objective"]["target"] == [-1.0, 1.0] and s["mpc"]["step"] == 1.0
    for key in ("cost", "time_to_target", "max_herd_radius", "step_solve_seconds", "failed_steps", "failures", "open_loop", "plant"):
        assert key in s
    assert set(s["step_solve_seconds"]) == {"median", "max", "mean"}
    rows = (mpc_out / "steps.csv").read_text().splitlines()
    assert len(rows) == s["steps"]  # a header and one row per re-solve (the first plan is not a step's)
    t = np.loadtxt(mpc_out / "trajectory.csv", delimiter=",", skiprows=1)[:, 0]
    assert t[0] == 0 and t[-1] == pytest.approx(s["final_time"]) and np.all(np.diff(t) > 0)


def test_an_mpc_output_animates_with_fps_times_duration_frames(mpc_out, tmp_path):
    from problems.app.animate import animate

    path = animate(mpc_out, tmp_path / "a.gif", fps=5, duration=2)
    with Image.open(path) as im:
        assert im.n_frames == 10


def test_mpc_tables_round_trip_and_take_their_kinds_defaults():
    spec = catalog.get("fig13")
    o = spec.mpc_options()
    assert (o.horizon, o.step, o.window, o.duration) == ("receding", 0.4, 10.0, 40.0)
    doc = spec.to_dict() | {"mpc": {"horizon": "shrinking", "step": 0.8}, "plant": {"kernel_gains": {"f_e": 1.1}}}
    again = from_dict(json.loads(json.dumps(from_dict(doc).to_dict())))
    assert again.mpc_options().horizon == "shrinking" and again.plant().describe()["kernel_gains"]["f_e"] == 1.1
    with pytest.raises(ValueError, match="mpc.window belongs to"):
        from_dict(spec.to_dict() | {"mpc": {"horizon": "shrinking", "window": 5.0}})


def test_a_herd_steps_in_the_reduced_space_and_reproduces_its_open_loop_optimum():
    """Single shooting in the loop (issue 28): each step's NLP is the controls and t_f of the first plan's discretisation, its
    objective rolled out from the measured state; without mismatch the loop again reproduces the open-loop optimum."""
    from ocp import GuidanceProblem, Horizon, SingleShooting
    from ocp.mpc import Controller
    from ocp.mpc.steps import ReducedSteps
    from ocp.warmstart import FeedbackWarmStart

    model = HerdingModel(1, 4)
    x0 = model.layout.pack([[-1.0, -0.6]], [[0.0, 0.0], [0.2, 0.05], [0.05, 0.22], [0.22, 0.2]])
    problem = GuidanceProblem(model, x0, target=(2.0, 2.0), delta_running=0.001, delta_time=0.01, horizon=Horizon(bounds=(0.5, 20.0)))
    options = MPCOptions(step=1.0)
    r = run_mpc(problem, None, options, SingleShooting(20), FeedbackWarmStart(), None, open_loop=False)
    s = r.summary
    assert r.initial.method.name == "single-shooting" and r.initial.verified
    assert s["failed_steps"] == 0 and s["steps"] >= 4
    assert s["cost"]["total"] == pytest.approx(s["open_loop_plan_cost"], rel=0.01)
    assert s["final_time"] == pytest.approx(r.initial.final_time, rel=0.01)
    controller = Controller(problem, SingleShooting(20), None, options, FeedbackWarmStart())
    controller.step(x0, 0.0)
    assert isinstance(controller.nlp, ReducedSteps) and controller.nlp.objective.ev.problem.x0 is not x0
    shifted = controller.plan.states_at([1.0])[0] + 1e-3  # a measurement off the plan: the step rolls out from it
    controller.step(shifted, 1.0)
    np.testing.assert_array_equal(controller.nlp.objective.ev.problem.x0, shifted)
