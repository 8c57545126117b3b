"""The feedback laws of Section 5: the formula, its guards, the hysteresis, the named runs, and the comparison with the OCP."""

import gc

import numpy as np
import pytest

from models import ConstantSchedule, FeedbackSchedule, HerdingModel, simulate
from models.feedback import HerdingFeedback, feedback_report
from models.simulation import Simulator
from problems import catalog



def run(alias, final_time=None, samples_per_time=100):
    """A feedback experiment of the catalogue, as `gbr simulate` runs it (to ``final_time`` if given)."""
    spec = catalog.get(alias)
    schedule, tf = spec.schedule()
    tf = tf if final_time is None else final_time
    return spec, simulate(spec.model(), spec.initial_state(), schedule, tf, samples=int(samples_per_time * tf) + 1)


def report(spec, traj):
    return feedback_report(traj, spec.target, spec.reach_tolerance)


def _law_numpy(model, x, target, gain):
    """feedback1 as printed in the paper, in numpy."""
    L = model.layout
    c = L.evader_positions(x).mean(axis=0)
    a = np.asarray(target) - c
    out = []
    for w in L.driver_positions(x) - c:
        w_perp = np.array([-w[1], w[0]])
        out.append(-gain * a @ w_perp / (np.linalg.norm(a) * np.linalg.norm(w)))
    return np.array(out)


def test_law_is_feedback1_for_any_number_of_drivers():
    rng = np.random.default_rng(1)
    model = HerdingModel(3, 4)
    law = HerdingFeedback((2.0, -1.0), gain=2.5)
    for _ in range(20):
        x = rng.normal(size=model.n_states)
        kp, kc = law.evaluate(model, x)
        np.testing.assert_allclose(kc, _law_numpy(model, x, (2.0, -1.0), 2.5), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(kp, np.ones(3))
        assert np.all(np.abs(kc) <= 2.5)


def test_driver_left_of_target_turns_counterclockwise():
    # The paper: a driver on the left of the target (seen from the barycenter) gets kappa_c > 0.
    model = HerdingModel(1, 1)
    x = model.layout.pack([[0.0, 1.0]], [[0.0, 0.0]])
    _, kc = HerdingFeedback((1.0, 0.0), gain=3.0).evaluate(model, x)
    assert kc[0] == pytest.approx(3.0)


def test_guards_where_the_law_is_undefined():
    law = HerdingFeedback((-1.0, 1.0), gain=3.0)
    model = HerdingModel(2, 1)
    # Barycenter exactly on the target.
    x = model.layout.pack([[-3.0, 0.0], [0.5, 2.0]], [[-1.0, 1.0]])
    _, kc = law.evaluate(model, x)
    assert np.all(np.isfinite(kc)) and np.all(kc == 0.0)
    # A driver exactly on the barycenter (two evaders on either side of it).
    model = HerdingModel(1, 2)
    x = model.layout.pack([[0.0, 0.0]], [[-0.5, 0.0], [0.5, 0.0]])
    _, kc = law.evaluate(model, x)
    assert np.all(np.isfinite(kc)) and np.all(kc == 0.0)
    traj = simulate(model, model.initial_state([[0.0, 0.0]], [[-0.5, 0.0], [0.5, 0.0]]), FeedbackSchedule(law), 1.0, samples=11)
    assert np.all(np.isfinite(traj.states)) and np.all(np.isfinite(traj.kappa_c))


def test_bad_laws_are_refused():
    with pytest.raises(ValueError, match="gain"):
        HerdingFeedback((0.0, 0.0), gain=-1.0)
    with pytest.raises(ValueError, match="lower < upper"):
        HerdingFeedback((0.0, 0.0), release=(0.27, 0.3))
    with pytest.raises(ValueError, match="target"):
        HerdingFeedback((0.0, np.nan))


def test_laws_are_never_confused_by_the_simulator_cache():
    # The simulator caches integrators under id(law); a collected law's id is reused by the next one.
    model = HerdingModel(1, 1)
    x0 = model.initial_state([[-3.0, 0.0]], [[0.0, 0.0]])
    fresh = {t: Simulator(model).run(x0, FeedbackSchedule(HerdingFeedback(t)), 1.0, samples=3).final_state for t in ((-1.0, 1.0), (4.0, 4.0))}
    # The objects made before the loop (the whole session's, late in the suite) are frozen out of the collections: each
    # gc.collect() then collects what the loop made, laws included, without walking the session's heap 30 times.
    gc.freeze()
    try:
        for k in range(30):
            target = (-1.0, 1.0) if k % 2 == 0 else (4.0, 4.0)
            law = HerdingFeedback(target)
            xf = simulate(model, x0, FeedbackSchedule(law), 1.0, samples=3).final_state
            np.testing.assert_allclose(xf, fresh[target], atol=1e-9)
            del law
            gc.collect()
    finally:
        gc.unfreeze()


def test_running_cost_between_rows_is_exact_for_constant_controls():
    model = HerdingModel(1, 1)
    traj = simulate(model, model.initial_state([[-3.0, 0.0]], [[0.0, 0.0]]), ConstantSchedule(1.0, 0.7), 3.0, samples=7)
    for t in (0.0, 0.3, 1.234, 2.99, 3.0):
        assert traj.running_cost(until=t) == pytest.approx(0.49 * t, abs=1e-12)


def test_fig16a_regression():
    """feedback1 as printed, gain 3: the paper reports control time 7.582 and cost 6.0734; the law gives these."""
    spec, traj = run("fig16a")
    rep = report(spec, traj)
    assert rep["first_pass"] and rep["reached"]
    assert rep["distance"] < 0.05
    assert rep["t_closest"] == pytest.approx(7.2525, abs=2e-3)
    assert rep["distance"] == pytest.approx(0.01355, abs=2e-4)
    assert rep["running"] == pytest.approx(14.3506, abs=5e-3)
    assert rep["max_abs_kappa_c"] <= 3.0
    # The closest approach hardly depends on the sample grid (Hermite refinement between rows); the
    # running cost less so: kappa_c swings within ~0.03 time units as the barycenter passes the target.
    coarse = report(*run("fig16a", samples_per_time=20))
    assert coarse["t_closest"] == pytest.approx(rep["t_closest"], abs=1e-6)
    assert coarse["distance"] == pytest.approx(rep["distance"], abs=1e-8)
    assert coarse["running"] == pytest.approx(rep["running"], abs=2e-3)


def test_fig16b_regression():
    rep = report(*run("fig16b"))
    assert rep["distance"] < 0.05
    assert rep["t_closest"] == pytest.approx(7.1050, abs=2e-3)
    assert rep["distance"] == pytest.approx(0.02405, abs=2e-4)
    assert rep["running"] == pytest.approx(14.556, abs=5e-3)


@pytest.fixture(scope="module")
def herd_runs():
    return run("fig17", final_time=15.0) + run("fig18", final_time=15.0)


def test_release_holds_the_herd_and_changes_nothing_before_the_first_event(herd_runs):
    fig17, t17, fig18, t18 = herd_runs
    assert t18.events, "the release never triggered"
    assert t18.herd_radius().max() < t17.herd_radius().max()
    assert report(fig18, t18)["max_herd_radius_run"] < 0.5
    t_event = t18.events[0][0]
    before17 = t17.times < t_event
    common = np.intersect1d(t17.times[before17], t18.times)
    i17 = np.searchsorted(t17.times, common)
    i18 = np.searchsorted(t18.times, common)
    assert common.size > 10
    assert np.max(np.abs(t17.states[i17] - t18.states[i18])) < 1e-8


def test_hysteresis_switches_only_at_the_thresholds(herd_runs):
    _, _, fig18, t18 = herd_runs
    upper, lower = fig18.tables["schedule"]["release"]
    radius = t18.herd_radius()
    modes = [0]
    for t_event, mode in t18.events:
        assert mode == 1 - modes[-1], "modes must alternate"
        modes.append(mode)
        k = int(np.argmin(np.abs(t18.times - t_event)))
        assert t18.times[k] == pytest.approx(t_event, abs=1e-12)
        assert radius[k] == pytest.approx(upper if mode == 1 else lower, abs=1e-6)
    times = [t for t, _ in t18.events]
    assert np.all(np.diff(times) > 0.1), "chattering"
    # Between events: pursuing below the upper threshold, releasing above the lower one.
    mode_at = np.zeros(len(t18.times), dtype=int)
    for t_event, mode in t18.events:
        mode_at[t18.times >= t_event] = mode
    np.testing.assert_array_equal(t18.kappa_p[:, 0], np.where(mode_at == 1, 0.0, 1.0))
    assert np.all(radius[mode_at == 0] <= upper + 1e-6)
    assert np.all(radius[mode_at == 1] >= lower - 1e-6)
    rep = report(fig18, t18)
    assert rep["releases_run"] == sum(1 for _, m in t18.events if m == 1)


def test_three_drivers_with_release_run():
    rep = report(*run("fig19", final_time=8.0, samples_per_time=50))
    assert rep["releases_run"] >= 1
    assert rep["first_radius_exceeds"] == pytest.approx(rep["events"][0][0], abs=1e-3)


def test_feedback_against_the_optimal_control():
    from dataclasses import replace

    from ocp import MultipleShooting
    from ocp.feedback_compare import compare_feedback_optimal

    problem = replace(catalog.get("fig16a").problem(), delta_time=1e-2)  # fig6's set-up with the price of time of fig7
    out = compare_feedback_optimal(problem, MultipleShooting(intervals=40, substeps=4), gain=3.0)
    fb, opt = out["feedback"], out["optimal"]
    assert fb["final_time"] == pytest.approx(7.2525, abs=2e-3)
    assert fb["running_unweighted"] == pytest.approx(14.3506, abs=5e-3)
    assert set(fb["cost"]) == set(opt["cost"]) >= {"total", "terminal", "running", "time"}
    assert opt["success"], opt["status"]
    assert opt["verification"]["max_position_error"] < 1e-3
    assert opt["cost"]["total"] <= fb["cost"]["total"]
    assert opt["final_time"] < fb["final_time"]
    assert opt["running_unweighted"] < fb["running_unweighted"]


def test_fig16a_readings_of_the_paper_cost(monkeypatch, tmp_path):
    """The readings study at the paper's gain: its closest-approach running cost is the run's own, none matches."""
    import json

    from problems.app import feedback_readings as fr

    monkeypatch.setattr(fr, "GAINS", (3.0,))
    spec, traj = run("fig16a", samples_per_time=500)
    readings = fr.fig16a_readings(spec)
    rows = {r["reading"]: r for r in readings["rows"]}
    own = rows["int kappa_c^2 up to the closest approach"]
    # The closest approach found by brute force on the test's own run (2 ms rows): the first sampled local minimum of
    # |barycenter - target| within the tolerance, refined by the vertex of the parabola through d^2 at its three rows.
    t, d = np.asarray(traj.times), np.linalg.norm(traj.barycenter() - np.asarray(spec.target), axis=1)
    k = next(k for k in range(1, len(t) - 1) if d[k - 1] > d[k] <= d[k + 1] and d[k] <= spec.reach_tolerance)
    y0, y1, y2 = d[k - 1 : k + 2] ** 2
    curvature = y0 - 2 * y1 + y2
    t_c = t[k] + (t[k + 1] - t[k]) * (y0 - y2) / (2 * curvature)
    assert own["first_pass"] and own["time"] == pytest.approx(t_c, abs=1e-6) and abs(t_c - 7.2525) < 1e-3
    assert own["distance"] == pytest.approx(np.sqrt(y1 - (y0 - y2) ** 2 / (8 * curvature)), abs=1e-6)
    # its cost: the trapezoid rule on the rows' (1/M) sum_j kappa_c_j^2 up to t_c
    rate = np.sum(np.asarray(traj.kappa_c) ** 2, axis=1) / spec.n_drivers
    m = t <= t_c
    cost = np.trapezoid(rate[m], t[m]) + 0.5 * (t_c - t[m][-1]) * (rate[m][-1] + np.interp(t_c, t, rate))
    assert own["cost"] == pytest.approx(cost, rel=1e-5)
    # |kappa_c| <= gain, so its integral is at most gain * time, and at least int kappa_c^2 / gain
    absolute = rows["int |kappa_c| up to the closest approach"]["cost"]
    assert own["cost"] / 3.0 - 1e-6 <= absolute <= 3.0 * own["time"]
    assert readings["matches"] == [] and not any(r["cost_matches"] for r in readings["rows"])
    fr.write_readings(tmp_path, readings)
    assert json.loads((tmp_path / "readings.json").read_text())["paper"]["cost"] == 6.0734
    assert "None of these readings matches both numbers." in (tmp_path / "readings.md").read_text()


@pytest.mark.parametrize("stop", ["arrival", "horizon"])
def test_a_feedback_run_ends_at_its_control_time(stop, tmp_path):
    import json

    from problems.app.cli import run_here
    from problems.tomlfile import dumps

    d = catalog.get("fig16a").to_dict()
    d["schedule"]["stop"] = stop
    path = tmp_path / "f.toml"
    path.write_text(dumps(d))
    assert run_here(["simulate", str(path), "--out", str(tmp_path / "out"), "--no-plot", "--quiet"]) == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    if stop == "arrival":
        assert s["horizon"] == {"stop": "arrival", "cap": 12.0, "arrived": True}
        assert s["final_time"] == pytest.approx(s["closest_approach"]["time"], abs=1e-6)
        assert s["miss"] == pytest.approx(s["closest_approach"]["distance"], abs=1e-6) and s["reached"]
    else:
        assert "horizon" not in s and s["final_time"] == 12.0 and not s["reached"]
