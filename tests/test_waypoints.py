"""Figure 4: the evader through six waypoints in order, by concatenated off-bang-off controls and by one multi-phase OCP."""

import numpy as np
import pytest

from models import simulate
from ocp.waypoints import compare_waypoint_methods, concatenated_off_bang_off, figure4_scenario, multiphase_waypoints


@pytest.fixture(scope="module")
def scenario():
    return figure4_scenario()


@pytest.fixture(scope="module")
def off_bang_off(scenario):
    model, x0, waypoints = scenario
    return concatenated_off_bang_off(model, x0, waypoints, kappa_c=1.0)


@pytest.fixture(scope="module")
def multiphase(scenario, off_bang_off):
    model, x0, waypoints = scenario
    return multiphase_waypoints(model, x0, waypoints, intervals_per_phase=30, warm_start=off_bang_off)


def _distances_at(model, x0, schedule, times, waypoints):
    traj = simulate(model, x0, schedule, float(times[-1]), times=np.concatenate([[0.0], times]))
    rows = np.searchsorted(traj.times, times)
    np.testing.assert_allclose(traj.times[rows], times, rtol=0, atol=1e-12)
    return np.linalg.norm(traj.evader_positions()[rows, 0, :] - waypoints, axis=1)


def test_off_bang_off_passes_every_waypoint_in_order(scenario, off_bang_off):
    model, x0, waypoints = scenario
    a = off_bang_off
    assert np.all(np.diff(a.arrival_times) > 0)
    assert np.all(a.misses < 0.05)
    # Independently of the result's own re-simulation.
    assert np.all(_distances_at(model, x0, a.schedule, a.arrival_times, waypoints) < 0.05)
    # Each segment is off-bang-off with |kappa_c| = 1.
    values = np.unique(np.round(np.asarray(a.schedule.kappa_c), 12))
    assert set(values) <= {-1.0, 0.0, 1.0}
    assert len(a.segments) == len(waypoints)
    for s in a.segments:
        assert s.t_start <= s.t_on <= s.t_off <= s.t_arrive
        assert abs(s.kappa_c) == 1.0
    assert a.running == pytest.approx(sum(s.t_off - s.t_on for s in a.segments), rel=1e-9)


def test_multiphase_converges_and_passes_every_waypoint(scenario, off_bang_off, multiphase):
    model, x0, waypoints = scenario
    b = multiphase
    assert b.success, b.status
    assert np.all(np.diff(b.arrival_times) > 0)
    assert np.all(b.misses < 0.05)
    assert np.all(_distances_at(model, x0, b.schedule, b.arrival_times, waypoints) < 0.05)
    assert b.verification["max_position_error"] < 1e-4
    np.testing.assert_allclose(b.own_misses, b.misses, atol=1e-4)
    # Better than its warm start under its own cost.
    a = off_bang_off
    j_a = np.sum(a.misses**2) + 1e-3 * a.running + 1e-2 * a.final_time
    assert b.cost["total"] <= j_a
    assert b.cost["running_unweighted"] == pytest.approx(b.running, rel=1e-3)


def test_comparison(off_bang_off, multiphase):
    out = compare_waypoint_methods(off_bang_off, multiphase)
    assert set(out) == {"off-bang-off", "multiphase", "difference"}
    for side in ("off-bang-off", "multiphase"):
        assert {"final_time", "running_unweighted", "misses", "arrival_times", "seconds"} <= set(out[side])
        assert len(out[side]["misses"]) == 6
    assert out["difference"]["final_time"] == pytest.approx(multiphase.final_time - off_bang_off.final_time)


def test_bad_waypoint_input(scenario):
    model, x0, _ = scenario
    with pytest.raises(ValueError, match="finite"):
        concatenated_off_bang_off(model, x0, [[1.0, np.nan]])
    with pytest.raises(ValueError, match="kappa_c"):
        concatenated_off_bang_off(model, x0, [[1.0, 1.0]], kappa_c=0.0)


def test_compare_waypoints_entry_point():
    import json

    from ocp.waypoints import compare_waypoints

    model, x0, waypoints = figure4_scenario()
    out = compare_waypoints(model, x0, waypoints[:2], intervals_per_phase=15)
    assert out["summary"]["chosen"] in ("multiphase", "off-bang-off")
    json.dumps(out["summary"])  # plain data, for summary.json
    traj = out["trajectory"]
    assert traj.final_time == pytest.approx(out[out["summary"]["chosen"].replace("-", "_")].final_time)
    assert np.all(out["multiphase"].misses < 0.05)
