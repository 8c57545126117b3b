"""Forward simulation: the paper's single-driver experiments, accuracy, the trajectory's rows, feedback, CSV."""

import numpy as np
import pytest

from models.feedback import HerdingFeedback, herd_radius
from models.herding import HerdingModel
from models.kernels import ESCOBEDO_2016
from models.schedules import ConstantSchedule, FeedbackSchedule, OffBangOffSchedule, PiecewiseSchedule
from models.simulation import simulate
from models.trajectory import csv_header, read_trajectory_csv

TARGET = np.array([-1.0, 1.0])
T_ON, T_OFF, T_F = 2.0, 9.256, 13.0421  # the paper's simus1 (Figure 3)


def _simus1_model(kernels=None):
    model = HerdingModel(1, 1) if kernels is None else HerdingModel(1, 1, kernels=kernels)
    return model, model.initial_state([[-3.0, 0.0]], [[0.0, 0.0]])


@pytest.fixture(scope="module")
def figure3():
    model, x0 = _simus1_model()
    return simulate(model, x0, OffBangOffSchedule(T_ON, T_OFF, 1.0), T_F)


def test_figure3_off_bang_off_reaches_target(figure3):
    final = figure3.evader_positions()[-1, 0]
    assert np.linalg.norm(final - TARGET) < 0.01
    # the paper's own miss: (-1.0016, 1.0023)
    np.testing.assert_allclose(final, [-1.0016, 1.0023], atol=2e-4)
    assert figure3.final_time == T_F
    assert figure3.running_cost() == pytest.approx(T_OFF - T_ON, rel=1e-9)  # (1/M) int kc^2, kc = 1 on [2, 9.256]


def test_figure5_constant_control_paper_kernels():
    model, x0 = _simus1_model()
    tr = simulate(model, x0, ConstantSchedule(1.0, 0.9094), 8.555)
    assert np.linalg.norm(tr.evader_positions()[-1, 0] - TARGET) < 0.01
    assert tr.running_cost() == pytest.approx(0.9094**2 * 8.555, rel=1e-9)


def test_figure5_caption_pair_belongs_to_escobedo_kernels():
    model, x0 = _simus1_model(ESCOBEDO_2016)
    tr = simulate(model, x0, ConstantSchedule(1.0, 1.5662), 5.1727)
    assert np.linalg.norm(tr.evader_positions()[-1, 0] - TARGET) < 0.01
    # ... and not to the paper's kernels (docs/model.md, The paper's inconsistencies)
    model, x0 = _simus1_model()
    tr = simulate(model, x0, ConstantSchedule(1.0, 1.5662), 5.1727)
    assert np.linalg.norm(tr.evader_positions()[-1, 0] - TARGET) > 0.5


def test_default_tolerance_is_accurate(figure3):
    model, x0 = _simus1_model()
    tight = simulate(model, x0, OffBangOffSchedule(T_ON, T_OFF, 1.0), T_F, samples=2, rtol=1e-12, atol=1e-12)
    L = model.layout
    for agent in (L.driver_position(0), L.evader_position(0)):
        np.testing.assert_allclose(figure3.final_state[agent], tight.final_state[agent], rtol=0, atol=1e-6)


# ---------------------------------------------------------------- the trajectory's rows


def test_switching_times_are_rows_and_controls_act_forward(figure3):
    tr = figure3
    t = tr.times
    assert t[0] == 0.0 and t[-1] == T_F and np.all(np.diff(t) > 0)
    # neither 2.0 nor 9.256 is on the 1001-point grid: both are added
    assert T_ON in t and T_OFF in t
    assert len(t) == 1003
    kc = tr.kappa_c[:, 0]
    on = (t >= T_ON) & (t < T_OFF)
    np.testing.assert_array_equal(kc[on], 1.0)
    np.testing.assert_array_equal(kc[~on], 0.0)
    np.testing.assert_array_equal(tr.kappa_p, 1.0)
    # the last row repeats the last interval's controls
    np.testing.assert_array_equal(tr.kappa_c[-1], tr.kappa_c[-2])
    # Row k's controls, held over [t_k, t_{k+1}) from row k's state, give row k+1's state.
    model = tr.model
    k_on = int(np.flatnonzero(t == T_ON)[0])
    k_off = int(np.flatnonzero(t == T_OFF)[0])
    for k in (k_on - 1, k_on, k_off - 1, k_off, len(t) - 2):
        step = simulate(model, tr.states[k], ConstantSchedule(tr.kappa_p[k], tr.kappa_c[k]), t[k + 1] - t[k], samples=2)
        np.testing.assert_allclose(step.final_state, tr.states[k + 1], atol=1e-9)
    # and the other way round does not: the control switches between rows k_on - 1 and k_on
    wrong = simulate(model, tr.states[k_on - 1], ConstantSchedule(1.0, 1.0), t[k_on] - t[k_on - 1], samples=2)
    assert np.abs(wrong.final_state - tr.states[k_on]).max() > 1e-6


def test_piecewise_matches_off_bang_off(figure3):
    model, x0 = _simus1_model()
    pw = PiecewiseSchedule(times=[0.0, T_ON, T_OFF, T_F], kappa_p=[1.0, 1.0, 1.0], kappa_c=[[0.0, 1.0, 0.0]])
    tr = simulate(model, x0, pw, T_F)
    np.testing.assert_array_equal(tr.times, figure3.times)
    np.testing.assert_allclose(tr.states, figure3.states, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr.kappa_c, figure3.kappa_c)


def test_custom_grid_is_honoured():
    model, x0 = _simus1_model()
    grid = [0.0, 1.0, 5.0, 12.0]
    tr = simulate(model, x0, OffBangOffSchedule(T_ON, T_OFF, 1.0), T_F, times=grid)
    np.testing.assert_array_equal(tr.times, [0.0, 1.0, T_ON, 5.0, T_OFF, 12.0, T_F])


def test_last_row_repeats_last_interval():
    model, x0 = _simus1_model()
    pw = PiecewiseSchedule(times=[0.0, 1.0, 3.0], kappa_p=[1.0, 0.5], kappa_c=[0.0, -0.5])
    tr = simulate(model, x0, pw, 3.0, times=[0.0, 2.0, 3.0])
    np.testing.assert_array_equal(tr.times, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(tr.kappa_p[:, 0], [1.0, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(tr.kappa_c[:, 0], [0.0, -0.5, -0.5, -0.5])


# ---------------------------------------------------------------- feedback with hysteresis


def _herd(n_drivers=1, drivers=((-1.0, 0.0),)):
    model = HerdingModel(n_drivers, 16)
    evaders = np.random.default_rng(0).uniform(-0.2, 0.2, (16, 2))
    return model, model.initial_state(drivers, evaders)


def test_feedback_release_switches_only_at_thresholds():
    model, x0 = _herd()
    upper, lower = 0.3, 0.27
    law = HerdingFeedback((4.0, 4.0), release=(upper, lower))
    tr = simulate(model, x0, FeedbackSchedule(law), 20.0, samples=201)
    events = tr.events
    assert len(events) >= 3
    assert [mode for _, mode in events] == [1, 0] * (len(events) // 2) + [1] * (len(events) % 2)
    radius = np.array([herd_radius(model, x) for x in tr.states])
    for t_event, mode in events:
        rows = np.flatnonzero(tr.times == t_event)
        assert rows.size == 1, "every switch is a row of the trajectory"
        threshold = upper if mode == 1 else lower
        assert abs(radius[rows[0]] - threshold) < 1e-6
        # the row at the event holds the new mode's control
        assert tr.kappa_p[rows[0], 0] == (0.0 if mode == 1 else 1.0)
    # between switches the radius stays on the right side of the active threshold
    pursuing = tr.kappa_p[:, 0] == 1.0
    assert np.all(radius[pursuing] <= upper + 1e-6)
    assert np.all(radius[~pursuing] >= lower - 1e-6)
    assert pursuing.any() and (~pursuing).any()
    # feedback1 bounds |kappa_c| by its gain, and the herd heads for the target
    assert np.abs(tr.kappa_c).max() <= law.gain + 1e-12
    start, end = tr.barycenter()[0], tr.barycenter()[-1]
    assert np.linalg.norm(end - law.target) < np.linalg.norm(start - law.target) - 2.0


# ---------------------------------------------------------------- flocking


def test_flocking_herd_holds_together():
    model, x0 = _herd(drivers=((-50.0, 0.0),))
    tr = simulate(model, x0, ConstantSchedule(0.0, 0.0), 20.0, samples=201)
    e = tr.evader_positions()
    gaps = np.linalg.norm(e[:, :, None] - e[:, None, :], axis=-1) + 10 * np.eye(16)
    closest = gaps.min(axis=(1, 2))
    radius = tr.herd_radius()
    assert radius.max() < 1.0  # no flying apart
    # The random start has two evaders 0.006 apart; short-range repulsion parts them at once
    # and nobody comes that close again.
    assert closest[0] < 0.01
    assert closest[tr.times >= 0.5].min() > 0.01
    assert closest.min() >= closest[0]
    # long-range attraction: the herd is tighter at the end than at the start
    assert radius[-1] < 0.75 * radius[0]


# ---------------------------------------------------------------- CSV


def test_csv_round_trip_and_header(tmp_path, figure3):
    path = tmp_path / "trajectory.csv"
    figure3.write_csv(path)
    header = path.read_text().splitlines()[0]
    assert header == "t,driver1_x,driver1_y,driver1_vx,driver1_vy,evader1_x,evader1_y,evader1_vx,evader1_vy,kappa_p1,kappa_c1"
    cols = read_trajectory_csv(path)
    assert list(cols) == header.split(",")
    np.testing.assert_array_equal(cols["t"], figure3.times)
    names = figure3.layout.state_names()
    np.testing.assert_array_equal(np.column_stack([cols[n] for n in names]), figure3.states)
    np.testing.assert_array_equal(cols["kappa_c1"], figure3.kappa_c[:, 0])
    np.testing.assert_array_equal(cols["kappa_p1"], figure3.kappa_p[:, 0])
    table = np.genfromtxt(path, delimiter=",", names=True)
    assert table.dtype.names == tuple(header.split(","))
    np.testing.assert_array_equal(table["evader1_x"], figure3.states[:, 4])


def test_csv_header_many_agents():
    layout = HerdingModel(2, 3).layout
    expected = ["t"]
    for kind, n in (("driver", 2), ("evader", 3)):
        for a in range(1, n + 1):
            expected += [f"{kind}{a}_{c}" for c in ("x", "y", "vx", "vy")]
    expected += ["kappa_p1", "kappa_p2", "kappa_c1", "kappa_c2"]
    assert csv_header(layout) == expected


def test_first_within_and_first_radius_exceeds_interpolate_between_rows():
    """A barycenter moving at unit speed towards the target: it is within 0.25 from t = 0.75 on (linear between rows)."""
    from models import HerdingModel, Trajectory

    model = HerdingModel(1, 2)
    t = np.linspace(0.0, 2.0, 5)
    states = np.zeros((5, model.n_states))
    L = model.layout
    for k, tk in enumerate(t):
        for i, dy in enumerate((-0.1 * tk, 0.1 * tk)):  # the herd spreads: radius 0.1 t
            states[k, L.evader_position(i)] = [tk, dy]
    traj = Trajectory(t, states, np.ones((5, 1)), np.zeros((5, 1)), model)
    assert traj.first_within([1.0, 0.0], 0.25) == pytest.approx(0.75)
    assert traj.first_within([1.0, 0.0], 0.0) == pytest.approx(1.0)  # touching counts
    assert traj.first_within([5.0, 0.0], 0.25) is None
    assert traj.first_radius_exceeds(0.15) == pytest.approx(1.5)
    assert traj.first_radius_exceeds(0.2) is None  # reaching the threshold is not exceeding it


def _large_herd(n=32):
    model = HerdingModel(2, n)
    rng = np.random.default_rng(3)
    return model, model.initial_state([[-1.0, 0.0], [-1.0, -0.5]], rng.uniform(-0.4, 0.4, (n, 2)))


def test_a_large_herd_is_integrated_by_adams_and_agrees_with_bdf():
    from models import simulation

    model, x0 = _large_herd()
    assert simulation.integration_method(model) == "adams" and simulation.integration_method(HerdingModel(4, 16)) == "bdf"
    schedule = PiecewiseSchedule([0.0, 1.0, 2.0], [[1.0, 1.0], [1.0, 0.5]], [[0.5, -0.5], [0.0, 1.0]])
    adams = simulate(model, x0, schedule, 3.0, samples=7, rtol=1e-10, atol=1e-10)
    bdf_simulator = simulation.Simulator(model, 1e-10, 1e-10)
    bdf_simulator.method = "bdf"
    bdf = bdf_simulator.run(x0, schedule, 3.0, samples=7)
    np.testing.assert_allclose(adams.states, bdf.states, atol=1e-7)
    assert not np.allclose(adams.states[-1], x0)  # the herd moved: the comparison is not of two copies of x0


def test_a_stretch_on_which_adams_fails_is_integrated_again_by_bdf(monkeypatch):
    from models import simulation

    model, x0 = _large_herd()
    schedule = ConstantSchedule(1.0, 0.5)
    bdf = simulation.Simulator(model, 1e-10, 1e-10)
    bdf.method = "bdf"
    expected = bdf.run(x0, schedule, 2.0, samples=3).states
    # Adams allowed one step fails on every stretch: what comes back is BDF's
    monkeypatch.setitem(simulation._METHOD_OPTIONS, "adams", simulation._METHOD_OPTIONS["adams"] | {"max_num_steps": 1})
    failing = simulation.Simulator(model, 1e-10, 1e-10)
    with pytest.raises(RuntimeError):
        failing._integrator(None, 0, None, (1.0,))(x0=x0, p=np.concatenate([[2.0], [1.0, 1.0], [0.5, 0.5]]))
    np.testing.assert_allclose(failing.run(x0, schedule, 2.0, samples=3).states, expected, rtol=0, atol=1e-12)
    ends = simulation.advance(model, x0[None, :], [2.0], [[1.0, 1.0]], [[0.5, 0.5]])
    np.testing.assert_allclose(ends[0], expected[-1], atol=1e-7)


def test_a_cached_simulator_outlives_the_equal_model_it_was_built_for():
    """The simulators are cached per model by equality: one built for a model that has since been collected serves an
    equal one (it read its dead weak reference as None: "'NoneType' object has no attribute 'n_states'")."""
    import gc

    from models import simulation

    first = HerdingModel(1, 1)
    x0 = first.initial_state([[-3.0, 0.0]], [[0.0, 0.0]])
    expected = simulate(first, x0, ConstantSchedule(1.0, 0.9094), 2.0, samples=3).final_state
    second = HerdingModel(1, 1)
    assert second == first and second is not first
    simulator = simulation._simulator(second, simulation.DEFAULT_RTOL, simulation.DEFAULT_ATOL)
    del first
    gc.collect()
    np.testing.assert_allclose(simulator.run(x0, ConstantSchedule(1.0, 0.9094), 2.0, samples=3).final_state, expected, rtol=0, atol=0)
