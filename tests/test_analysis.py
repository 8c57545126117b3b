"""Section 2 of the paper: the formulas of models.analysis against direct simulation (Theorem 2.12)."""

import math

import numpy as np
import pytest

from models.analysis import (
    CircumventionOrbit,
    analyze,
    circumvention_orbit,
    circumvention_radius,
    pursuit_radius,
    pursuit_velocity,
    stability_bound,
)
from models.herding import HerdingModel
from models.kernels import ESCOBEDO_2016, KO_ZUAZUA_2020, KernelSet
from models.schedules import ConstantSchedule, PiecewiseSchedule
from models.simulation import simulate

NU = 2.0
TOL = 1e-4


def _c(v):
    """(..., 2) real array -> complex array."""
    v = np.asarray(v)
    return v[..., 0] + 1j * v[..., 1]


def _pair(kernels=KO_ZUAZUA_2020, drivers=((-3.0, 0.0),), evaders=((0.0, 0.0),), **kw):
    model = HerdingModel(1, 1, kernels=kernels, driver_friction=NU, evader_friction=NU)
    return model, model.initial_state(drivers, evaders, **kw)


# ---------------------------------------------------------------- formulas


def test_pursuit_radius_default_and_scaling():
    assert pursuit_radius(KO_ZUAZUA_2020) == pytest.approx(1.0, abs=1e-13)
    # f = kappa_p - 1/r^2: r_p = 1/sqrt(kappa_p)
    assert pursuit_radius(KO_ZUAZUA_2020, kappa_p=4.0) == pytest.approx(0.5, abs=1e-13)
    assert pursuit_radius(KO_ZUAZUA_2020, kappa_p=0.25) == pytest.approx(2.0, abs=1e-12)


def test_pursuit_radius_escobedo_is_root_of_its_f():
    k = ESCOBEDO_2016
    r_p = pursuit_radius(k)
    # f = 2 + 3.5/r^2 - 10/r^4 = 0  <=>  2 s^2 + 3.5 s - 10 = 0, s = r^2
    s = (-3.5 + math.sqrt(3.5**2 + 80.0)) / 4.0
    assert r_p == pytest.approx(math.sqrt(s), abs=1e-12)
    assert abs(k.f_d(r_p) - k.f_e(r_p)) < 1e-12
    assert k.f_d(0.99 * r_p) - k.f_e(0.99 * r_p) < 0 < k.f_d(1.01 * r_p) - k.f_e(1.01 * r_p)


def test_stability_bound():
    assert stability_bound(KO_ZUAZUA_2020, 2.0) == pytest.approx(2.0)
    assert stability_bound(ESCOBEDO_2016, 2.0) == pytest.approx(2.0 * math.sqrt(2.0))
    assert stability_bound(KO_ZUAZUA_2020, 10.0, kappa_p=0.25) == pytest.approx(5.0)


@pytest.mark.parametrize("kc, nu", [(1.0, 2.0), (-1.0, 2.0), (1.9, 2.0), (3.0, 10.0), (0.0, 2.0)])
def test_circumvention_radius_closed_form(kc, nu):
    expected = 1.0 / math.sqrt(1.0 - (kc / nu) ** 2)
    assert circumvention_radius(KO_ZUAZUA_2020, kc, nu) == pytest.approx(expected, rel=1e-12)


def test_circumvention_radius_escobedo_closed_form():
    # 2 + 3.5/r^2 - 10/r^4 = 1/4  <=>  1.75 s^2 + 3.5 s - 10 = 0
    s = (-3.5 + math.sqrt(3.5**2 + 70.0)) / 3.5
    assert circumvention_radius(ESCOBEDO_2016, 1.0, 2.0) == pytest.approx(math.sqrt(s), rel=1e-12)


def test_circumvention_orbit_numbers_and_corrected_phases():
    kc, nu = 1.0, 2.0
    orbit = circumvention_orbit(KO_ZUAZUA_2020, kc, nu)
    assert isinstance(orbit, CircumventionOrbit)
    assert orbit.r_c == pytest.approx(1.1547005383792517, rel=1e-12)
    assert orbit.omega == 0.5
    assert orbit.r_e == pytest.approx(0.8402, abs=1e-4)
    assert orbit.r_d == pytest.approx(1.5842, abs=1e-4)
    # The paper's radii formulas are right ...
    denom = math.sqrt((kc / nu) ** 4 + kc**2)
    f_d, f_e = KO_ZUAZUA_2020.f_d(orbit.r_c), KO_ZUAZUA_2020.f_e(orbit.r_c)
    assert orbit.r_e == pytest.approx(f_e * orbit.r_c / denom, rel=1e-12)
    assert orbit.r_d == pytest.approx(math.sqrt(f_d**2 + kc**2) * orbit.r_c / denom, rel=1e-12)
    # ... its phases have a sign slip: these are the corrected ones (docs/model.md, Circumvention phases).
    assert orbit.phase_e == pytest.approx(math.atan(nu**2 / kc), abs=1e-12)
    assert orbit.phase_d == pytest.approx(math.atan(nu**2 / kc) - math.atan(kc / f_d), abs=1e-12)
    assert orbit.period == pytest.approx(4 * math.pi)
    with pytest.raises(Exception):
        orbit.r_c = 2.0  # frozen


def test_circumvention_orbit_negative_kc_mirrors():
    plus = circumvention_orbit(KO_ZUAZUA_2020, 1.3, 2.0)
    minus = circumvention_orbit(KO_ZUAZUA_2020, -1.3, 2.0)
    assert minus.omega == -plus.omega
    assert (minus.r_c, minus.r_d, minus.r_e) == pytest.approx((plus.r_c, plus.r_d, plus.r_e), rel=1e-12)
    assert (minus.phase_e, minus.phase_d) == pytest.approx((-plus.phase_e, -plus.phase_d), abs=1e-12)


@pytest.mark.parametrize("kernels, kc, kp, nu", [(KO_ZUAZUA_2020, 0.7, 0.5, 3.0), (ESCOBEDO_2016, -2.0, 1.0, 2.0)])
def test_circumvention_orbit_is_consistent(kernels, kc, kp, nu):
    """B - A = u and both particular solutions solve their forced equations."""
    o = circumvention_orbit(kernels, kc, nu, kappa_p=kp)
    w = o.omega
    a = o.r_e * np.exp(1j * o.phase_e)  # u_e / (r_c e^{i phi1} e^{i w t})
    b = o.r_d * np.exp(1j * o.phase_d)
    assert abs(b - a - o.r_c) < 1e-12
    lhs = -(w**2) + 1j * nu * w
    assert abs(lhs * a + kernels.f_e(o.r_c) * o.r_c) < 1e-12
    assert abs(lhs * b - (-kp * kernels.f_d(o.r_c) + 1j * kc) * o.r_c) < 1e-12
    assert abs(kp * kernels.f_d(o.r_c) - kernels.f_e(o.r_c) - w**2) < 1e-12


def test_pursuit_velocity():
    v = pursuit_velocity(KO_ZUAZUA_2020, [0.0, 3.0], 2.0)
    np.testing.assert_allclose(v, [0.0, -0.5], atol=1e-13)
    k = ESCOBEDO_2016
    r_p = pursuit_radius(k)
    v = pursuit_velocity(k, [1.0, 1.0], 4.0)
    np.testing.assert_allclose(v, -k.f_d(r_p) * r_p * np.array([1, 1]) / math.sqrt(2) / 4.0, rtol=1e-12)


def test_analyze_fields():
    a = analyze(KO_ZUAZUA_2020)
    assert a["r_p"] == pytest.approx(1.0)
    assert a["gamma_m"] == 1.0 and a["stability_bound"] == pytest.approx(2.0)
    assert a["r_c"] == pytest.approx(1.1547, abs=1e-4)
    assert a["omega"] == 0.5
    assert a["r_e"] == pytest.approx(0.8402, abs=1e-4) and a["r_d"] == pytest.approx(1.5842, abs=1e-4)
    assert a["phase_e"] == pytest.approx(math.atan(4.0))
    assert a["phase_d"] == pytest.approx(math.atan(4.0) - math.atan(1.0))
    assert "note" not in a
    over = analyze(KO_ZUAZUA_2020, nu=2.0, kappa_c=2.5)
    assert over["r_p"] == pytest.approx(1.0)
    for key in ("r_c", "omega", "r_d", "r_e", "phase_e", "phase_d"):
        assert over[key] is None
    assert "stability bound" in over["note"]


# ---------------------------------------------------------------- errors


def test_kc_above_bound_refused():
    with pytest.raises(ValueError, match=r"stability bound nu sqrt\(kappa_p gamma_m\) = 2"):
        circumvention_radius(KO_ZUAZUA_2020, 2.0, 2.0)
    with pytest.raises(ValueError, match="stability bound"):
        circumvention_orbit(KO_ZUAZUA_2020, -3.0, 2.0)
    with pytest.raises(ValueError, match="stability bound"):
        circumvention_radius(ESCOBEDO_2016, 2.9, 2.0)  # bound 2 sqrt 2 = 2.83


def test_no_pursuit_radius_refused():
    # f = 1/r^3 - 1/r^2 is positive near 0 and negative far away: no r_p.
    wrong_way = KernelSet("wrong-way", lambda r: 1.0 / r**3, lambda r: 1.0 / r**2, lambda r: 0 * r, lambda r: 0 * r, 0.0)
    with pytest.raises(ValueError, match="no pursuit radius"):
        pursuit_radius(wrong_way)
    # no repulsion at all: f = f_d > 0 everywhere
    no_repulsion = KernelSet("no-repulsion", lambda r: r * 0 + 1.0, lambda r: r * 0, lambda r: 0 * r, lambda r: 0 * r, 1.0)
    with pytest.raises(ValueError, match="no pursuit radius"):
        analyze(no_repulsion)


def test_bad_parameters_refused():
    with pytest.raises(ValueError, match="kappa_p must be"):
        pursuit_radius(KO_ZUAZUA_2020, kappa_p=0.0)
    with pytest.raises(ValueError, match="friction nu must be"):
        stability_bound(KO_ZUAZUA_2020, -1.0)
    with pytest.raises(ValueError, match="pursuit mode"):
        circumvention_orbit(KO_ZUAZUA_2020, 0.0, 2.0)
    with pytest.raises(ValueError, match="nonzero"):
        pursuit_velocity(KO_ZUAZUA_2020, [0.0, 0.0], 2.0)


# ---------------------------------------------------------------- Theorem 2.12 by simulation


def test_pursuit_mode_converges_to_linear_motion():
    model, x0 = _pair(drivers=[(-3.0, 1.0)], evaders=[(0.5, -0.2)], driver_velocities=[(0.3, 1.0)], evader_velocities=[(-0.4, 0.1)])
    tf = 60.0
    tr = simulate(model, x0, ConstantSchedule(1.0, 0.0), tf, times=np.linspace(tf - 1.0, tf, 5))
    L = model.layout
    x = tr.final_state
    u = x[L.driver_position(0)] - x[L.evader_position(0)]
    assert abs(np.linalg.norm(u) - pursuit_radius(model.kernels)) < TOL
    v = pursuit_velocity(model.kernels, u, NU)
    assert np.linalg.norm(v) == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(x[L.driver_velocity(0)], v, atol=TOL)
    np.testing.assert_allclose(x[L.evader_velocity(0)], v, atol=TOL)
    # and the direction has settled: u is the same one second earlier
    u_before = tr.states[-5][L.driver_position(0)] - tr.states[-5][L.evader_position(0)]
    np.testing.assert_allclose(u_before, u, atol=TOL)


def _measure_orbit(model, x0, kc, tf):
    """Simulate constant (1, kc) and measure the orbit over the last period."""
    orbit = circumvention_orbit(model.kernels, kc, NU)
    period = orbit.period
    times = np.linspace(tf - period, tf, 65)
    tr = simulate(model, x0, ConstantSchedule(1.0, kc), tf, times=times)
    keep = tr.times >= tf - period - 1e-9
    t = tr.times[keep]
    d = _c(tr.driver_positions()[keep, 0])
    e = _c(tr.evader_positions()[keep, 0])
    assert t.size == 65 and t[-1] == pytest.approx(tf)
    # Mean over one period of equally spaced samples (last one repeats the first): the centre.
    centre = e[:-1].mean()
    u = d - e
    angle = np.unwrap(np.angle(u))
    return orbit, dict(
        r=np.abs(u),
        omega=np.polyfit(t, angle, 1)[0],
        r_e=np.abs(e - centre),
        r_d=np.abs(d - centre),
        phase_e=np.angle((e - centre) / u),  # phi_e - phi1
        phase_d=np.angle((d - centre) / u),  # phi_d - phi1
        centre_d=d[:-1].mean(),
        centre=centre,
    )


@pytest.mark.parametrize("kernels, kc", [(KO_ZUAZUA_2020, 1.0), (KO_ZUAZUA_2020, -1.5), (ESCOBEDO_2016, 1.0)])
def test_circumvention_mode_converges_to_orbit(kernels, kc):
    model, x0 = _pair(kernels)
    orbit, m = _measure_orbit(model, x0, kc, 80.0)
    assert np.max(np.abs(m["r"] - orbit.r_c)) < TOL
    assert abs(m["omega"] - kc / NU) < TOL
    assert np.max(np.abs(m["r_e"] - orbit.r_e)) < TOL
    assert np.max(np.abs(m["r_d"] - orbit.r_d)) < TOL
    assert abs(m["centre_d"] - m["centre"]) < TOL  # a common centre
    assert np.max(np.abs(m["phase_e"] - orbit.phase_e)) < TOL
    assert np.max(np.abs(m["phase_d"] - orbit.phase_d)) < TOL


def test_circumvention_default_numbers_and_paper_sign_slip():
    model, x0 = _pair()
    _, m = _measure_orbit(model, x0, 1.0, 80.0)
    kc, nu = 1.0, NU
    r_c = 1.0 / math.sqrt(1.0 - (kc / nu) ** 2)
    assert np.max(np.abs(m["r"] - r_c)) < TOL
    assert np.max(np.abs(m["r_e"] - 0.840168)) < TOL
    assert np.max(np.abs(m["r_d"] - 1.584236)) < TOL
    corrected_e = math.atan(nu**2 / kc)
    corrected_d = corrected_e - math.atan(kc / KO_ZUAZUA_2020.f_d(r_c))
    assert np.max(np.abs(m["phase_e"] - corrected_e)) < TOL
    assert np.max(np.abs(m["phase_d"] - corrected_d)) < TOL
    # The paper's printed phi_e = phi1 - arctan(nu^2/kc) is off by 2 arctan 4 ~ 2.65 rad.
    paper_e = -math.atan(nu**2 / kc)
    assert np.min(np.abs(np.angle(np.exp(1j * (m["phase_e"] - paper_e))))) > 2.0


def test_release_mode_driver_stops_evader_runs_on():
    model, x0 = _pair()
    t_release, tf = 10.0, 20.0
    schedule = PiecewiseSchedule(times=[0.0, t_release, tf], kappa_p=[1.0, 0.0], kappa_c=[0.0, 0.0])
    tr = simulate(model, x0, schedule, tf, times=np.linspace(t_release, tf, 41))
    L = model.layout
    after = tr.times >= t_release
    t = tr.times[after]
    speed = np.linalg.norm(tr.states[after][:, L.driver_velocity(0)], axis=1)
    assert speed[0] > 0.4  # it was pursuing at speed 1/2
    fit = t <= t_release + 5.0  # keep the speeds well above the integrator's atol
    slope = np.polyfit(t[fit], np.log(speed[fit]), 1)[0]
    assert abs(slope + NU) < 1e-3
    gap = np.linalg.norm(tr.driver_positions()[after, 0] - tr.evader_positions()[after, 0], axis=1)
    assert np.all(np.diff(gap) > 0)
    assert gap[-1] > gap[0] + 0.5
    # the driver has stopped, the evader still drifts away from it
    drift = tr.states[-1][L.evader_velocity(0)]
    away = tr.evader_positions()[-1, 0] - tr.driver_positions()[-1, 0]
    assert speed[-1] < 1e-6
    assert float(np.dot(drift, away)) > 0
