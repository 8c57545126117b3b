"""Feedback herding (Figures 17-19): the release's kappa_c and the driver--driver 1/M options, and the readings study."""

import json
import re

import numpy as np
import pytest

from models import FeedbackSchedule, HerdingFeedback, HerdingModel, simulate
from problems import catalog
from problems.app.feedback_herding import Reading, herding_readings, quantiles, write_readings
from problems.spec import validate


def _feedback1(model, x, target, gain):
    """feedback1 as printed, in numpy."""
    L = model.layout
    c = L.evader_positions(x).mean(axis=0)
    a = np.asarray(target) - c
    return np.array([-gain * a @ np.array([-w[1], w[0]]) / (np.linalg.norm(a) * np.linalg.norm(w)) for w in L.driver_positions(x) - c])


# ---------------------------------------------------------------- the release's kappa_c


def test_zero_release_has_no_circumvention_while_released_and_the_law_otherwise():
    rng = np.random.default_rng(3)
    model = HerdingModel(2, 3)
    law = HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27))
    zero = HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27), release_circumvention="zero")
    for _ in range(5):
        x = rng.normal(size=model.n_states)
        expected = _feedback1(model, x, (4.0, 4.0), 3.0)
        for which in (law, zero):  # pursuing: both readings are feedback1 with kappa_p = 1
            kp, kc = which.evaluate(model, x, 0)
            np.testing.assert_array_equal(kp, [1.0, 1.0])
            np.testing.assert_allclose(kc, expected, rtol=1e-12)
        kp, kc = law.evaluate(model, x, 1)
        np.testing.assert_array_equal(kp, [0.0, 0.0])
        np.testing.assert_allclose(kc, expected, rtol=1e-12)
        kp, kc = zero.evaluate(model, x, 1)
        np.testing.assert_array_equal(kp, [0.0, 0.0])
        np.testing.assert_array_equal(kc, [0.0, 0.0])


def test_release_circumvention_is_checked_and_part_of_the_law():
    with pytest.raises(ValueError, match="release_circumvention"):
        HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27), release_circumvention="off")
    law = HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27))
    assert law.release_circumvention == "law"
    zero = HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27), release_circumvention="zero")
    # The simulator keys its integrators by the law: two readings must be two keys.
    assert law != zero and len({law, zero}) == 2
    assert law == HerdingFeedback((4.0, 4.0), 3.0, (0.3, 0.27), release_circumvention="law")


@pytest.fixture(scope="module")
def fig18_run():
    """The catalogue's fig18 with its defaults, to t = 13 (past its release, its arrival and its resume)."""
    spec = catalog.get("fig18")
    schedule, _ = spec.schedule()
    return spec, schedule, simulate(spec.model(), spec.initial_state(), schedule, 13.0, samples=1301)


def test_zero_release_rows_of_the_fig18_run(fig18_run):
    spec, _, law_run = fig18_run
    zero = HerdingFeedback(tuple(spec.target), 3.0, (0.3, 0.27), release_circumvention="zero")
    rows = {"law": law_run, "zero": simulate(spec.model(), spec.initial_state(), FeedbackSchedule(zero), 13.0, samples=1301)}
    released = {c: np.all(t.kappa_p == 0, axis=1) for c, t in rows.items()}
    assert released["zero"].any()  # fig18's herd releases before t = 13
    np.testing.assert_array_equal(rows["zero"].kappa_c[released["zero"]], 0.0)
    assert np.all(np.abs(rows["law"].kappa_c[released["law"]]) > 0)
    # Until the release the two readings are one run.
    first = rows["zero"].events[0][0]
    np.testing.assert_array_equal(rows["zero"].states[rows["zero"].times < first], rows["law"].states[rows["law"].times < first])


# ---------------------------------------------------------------- the driver--driver 1/M


def test_sum_doubles_the_repulsion_of_two_drivers():
    d1, d2, e = np.array([0.0, 0.0]), np.array([0.5, 0.2]), np.array([3.0, -1.0])
    r = np.linalg.norm(d2 - d1)
    psi_d = 1 / (2 * r**4)  # the paper's kernel
    acc = {}
    for choice in ("mean", "sum"):
        model = HerdingModel(2, 1, driver_repulsion=choice)
        x = model.layout.pack([d1, d2], [e])
        xdot = np.asarray(model.function()(x, [0.0, 0.0], [0.0, 0.0])).ravel()  # no pursuit, no circumvention, at rest
        acc[choice] = xdot.reshape(3, 4)[:, 2:]
    # a_1 = -(1/M) psi_d (d2 - d1), a_2 = +(1/M) psi_d (d2 - d1), with 1/M = 1/2 ("mean") or 1 ("sum")
    for choice, share in (("mean", 2.0), ("sum", 1.0)):
        np.testing.assert_allclose(acc[choice][0], -psi_d * (d2 - d1) / share, rtol=1e-12)
        np.testing.assert_allclose(acc[choice][1], psi_d * (d2 - d1) / share, rtol=1e-12)
    np.testing.assert_allclose(acc["sum"][:2], 2 * acc["mean"][:2], rtol=1e-12)
    np.testing.assert_array_equal(acc["sum"][2], acc["mean"][2])  # the evader's flight is not the drivers' repulsion


def test_driver_repulsion_is_checked_and_idle_with_one_driver():
    with pytest.raises(ValueError, match="driver_repulsion"):
        HerdingModel(2, 1, driver_repulsion="max")
    rng = np.random.default_rng(0)
    x, kp, kc = rng.normal(size=16), [1.0], [0.7]
    mean, total = HerdingModel(1, 3), HerdingModel(1, 3, driver_repulsion="sum")
    np.testing.assert_array_equal(np.asarray(mean.function()(x, kp, kc)), np.asarray(total.function()(x, kp, kc)))
    assert HerdingModel(3, 4) == HerdingModel(3, 4, driver_repulsion="mean") != HerdingModel(3, 4, driver_repulsion="sum")


def test_defaults_give_fig18_as_before(fig18_run):
    # fig18's release and resume, and its arrival, as gbr gave them before the two options existed.
    spec, schedule, traj = fig18_run
    assert schedule.law.release_circumvention == "law" and spec.model().driver_repulsion == "mean"
    assert [m for _, m in traj.events] == [1, 0]
    np.testing.assert_allclose([t for t, _ in traj.events], [10.38055, 12.94371], atol=1e-4)
    assert traj.first_radius_exceeds(0.3) == pytest.approx(10.38055, abs=1e-4)
    assert traj.closest_approach(spec.target, spec.reach_tolerance)["time"] == pytest.approx(12.52592, abs=1e-4)


# ---------------------------------------------------------------- the readings study


def test_quantiles_count_never_as_latest():
    values = [4.0, 1.0, 3.0, 2.0, 5.0]
    np.testing.assert_allclose(quantiles(values), np.percentile(values, [25, 50, 75]))
    assert quantiles([1.0, 2.0, None, None, None]) == [2.0, None, None]
    assert quantiles([1.0, 2.0, 3.0, None, None])[:2] == [2.0, 3.0]


def _independent(figure, seed, final_time, driver_repulsion="mean"):
    """The run of one herd rebuilt from the catalogue document: its first release (the radius passes 0.3 there) and time released."""
    d = catalog.get(figure).to_dict()
    d["agents"]["evaders"]["seed"] = seed
    spec = validate(d)
    model = HerdingModel(spec.n_drivers, spec.n_evaders, driver_repulsion=driver_repulsion)
    law = HerdingFeedback(tuple(spec.target), 3.0, (0.3, 0.27))
    traj = simulate(model, spec.initial_state(), FeedbackSchedule(law), final_time, samples=int(100 * final_time) + 1)
    e = model.layout.evader_positions(traj.states)
    radius = np.linalg.norm(e - e.mean(axis=1, keepdims=True), axis=-1).max(axis=1)
    released = np.all(traj.kappa_p[:-1] == 0, axis=1)
    first = next((t for t, m in traj.events if m == 1), None)
    if first is not None:  # the release starts where the radius reaches 0.3
        assert radius[np.searchsorted(traj.times, first)] == pytest.approx(0.3, abs=1e-6)
    return first, float(np.sum(np.diff(traj.times)[released])), float(radius.max())


def _cells(md, figure, changes):
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) > 2 and cells[0] == figure and cells[1] == changes:
            return cells
    raise AssertionError(f"no row {figure} / {changes}")


def test_study_on_two_herds(tmp_path):
    # Two herds to t = 7.5: the catalogued three drivers release in both, with the undivided repulsion in neither.
    seeds, cap = (0, 1), 7.5
    readings = (Reading("catalogue", "fig19"), Reading("driver repulsion sum", "fig19", driver_repulsion="sum"))
    out = herding_readings(seeds=seeds, readings=readings, final_time=cap)
    write_readings(tmp_path, out)
    assert json.loads((tmp_path / "readings.json").read_text()) == json.loads(json.dumps(out))
    md = (tmp_path / "readings.md").read_text()
    mine = {}
    for reading, row in zip(readings, out["rows"]):
        mine[reading.label] = [_independent(reading.figure, s, cap, reading.driver_repulsion) for s in seeds]
        for run, (first, off, largest) in zip(row["runs"], mine[reading.label]):
            assert (run["first_pass"] is None) == (first is None)
            if first is not None:
                assert run["first_pass"] == pytest.approx(first, abs=1e-6)
            assert run["released_time"] == pytest.approx(off, abs=1e-9)
            assert not run["arrived"] and run["end"] == cap  # (4, 4) is far off at t = 7.5
        cells = _cells(md, reading.figure, row["changes"])
        firsts = [f for f, _, _ in mine[reading.label]]
        if all(f is not None for f in firsts):
            q1, med, q3 = np.percentile(firsts, [25, 50, 75])
            assert cells[3] == f"{med:.2f} [{q1:.2f}, {q3:.2f}]"
        else:
            assert all(f is None for f in firsts) and cells[3] == "never [never, never]"
        assert cells[4] == str(sum(f is not None for f in firsts))
        assert cells[11] == f"{np.median([m for _, _, m in mine[reading.label]]):.3f}"
    assert all(f is not None for f, _, _ in mine["catalogue"]) and all(f is None for f, _, _ in mine["driver repulsion sum"])
    # The sentences read the rows: the nearest reading to the paper's 12 is the catalogued one, with its median.
    assert f"the nearest: as catalogued ({np.median([f for f, _, _ in mine['catalogue']]):.2f}, 2 of 2 herds passing" in md
    assert re.search(r"\bnan\b", md) is None
