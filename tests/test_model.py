"""The symbolic model against a hand-written numpy version of docs/model.md (Equations, Signs), and its input checks."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from models.herding import HerdingModel
from models.kernels import ESCOBEDO_2016, KO_ZUAZUA_2020, kernel_set
from models.schedules import OffBangOffSchedule


def reference_rhs(model, x, kp, kc):
    """docs/model.md (Equations), written independently of models.herding (loops, no symmetry tricks)."""
    M, N, k = model.n_drivers, model.n_evaders, model.kernels
    agents = np.asarray(x, float).reshape(M + N, 4)
    ud, vd = agents[:M, :2], agents[:M, 2:]
    ue, ve = agents[M:, :2], agents[M:, 2:]
    nud, nue = np.asarray(model.driver_friction), np.asarray(model.evader_friction)
    uec = ue.mean(axis=0)
    perp = lambda v: np.array([-v[1], v[0]])
    norm = np.linalg.norm
    ad = np.zeros((M, 2))
    for j in range(M):
        w = ud[j] - uec
        ad[j] = -kp[j] * k.f_d(norm(w)) * w + kc[j] * perp(w) - nud[j] * vd[j]
        for l in range(M):
            if l != j:
                diff = ud[l] - ud[j]
                ad[j] -= k.psi_d(norm(diff)) * diff / M
    ae = np.zeros((N, 2))
    for i in range(N):
        for j in range(M):
            diff = ud[j] - ue[i]
            ae[i] -= k.f_e(norm(diff)) * diff / M
        if model.flocking:
            for m in range(N):
                if m != i:
                    diff = ue[m] - ue[i]
                    ae[i] += k.psi_e(norm(diff)) * diff / N
        ae[i] -= nue[i] * ve[i]
    return np.concatenate([np.hstack([vd, ad]), np.hstack([ve, ae])]).ravel()


@settings(max_examples=20, deadline=None)
@given(
    shape=st.sampled_from([(1, 1), (2, 3), (3, 5)]),
    seed=st.integers(0, 2**32 - 1),
    flocking=st.booleans(),
    kernels=st.sampled_from([KO_ZUAZUA_2020, ESCOBEDO_2016]),
)
# Always cover the largest herd with and without flocking.
@example(shape=(3, 5), seed=1, flocking=True, kernels=KO_ZUAZUA_2020)
@example(shape=(3, 5), seed=2, flocking=False, kernels=ESCOBEDO_2016)
def test_rhs_matches_reference(shape, seed, flocking, kernels):
    M, N = shape
    rng = np.random.default_rng(seed)
    model = HerdingModel(
        M,
        N,
        kernels=kernels,
        driver_friction=rng.uniform(0.0, 5.0, M),
        evader_friction=rng.uniform(0.0, 5.0, N),
        flocking=flocking,
    )
    # Positions spread over [-3, 3]^2 (kept apart by 0.05 so no kernel blows up), velocities O(1).
    while True:
        pos = rng.uniform(-3.0, 3.0, (M + N, 2))
        gaps = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + 10 * np.eye(M + N)
        if gaps.min() > 0.05:
            break
    x = model.initial_state(pos[:M], pos[M:], rng.normal(size=(M, 2)), rng.normal(size=(N, 2)))
    kp, kc = rng.uniform(0.0, 1.0, M), rng.uniform(-5.0, 5.0, M)
    got = np.asarray(model.function()(x, kp, kc)).ravel()
    want = reference_rhs(model, x, kp, kc)
    scale = max(1.0, np.abs(want).max())
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


def test_rhs_works_on_mx_too():
    model = HerdingModel(2, 3)
    x = ca.MX.sym("x", model.n_states)
    kp, kc = ca.MX.sym("kp", 2), ca.MX.sym("kc", 2)
    f = ca.Function("f", [x, kp, kc], [model.rhs(x, kp, kc)])
    x0 = model.initial_state([[-2, 0], [0, -2]], [[0, 0], [0.3, 0.1], [-0.1, 0.4]])
    np.testing.assert_allclose(np.asarray(f(x0, [1, 0.5], [1, -1])).ravel(), reference_rhs(model, x0, [1, 0.5], [1, -1]), rtol=1e-12)


def _flocking_acceleration(distance):
    """Acceleration of evader 1 due to evader 2 alone, by flocking on minus flocking off."""
    on, off = HerdingModel(1, 2, flocking=True), HerdingModel(1, 2, flocking=False)
    x = on.initial_state([[1e3, 1e3]], [[0.0, 0.0], [distance, 0.0]])
    diff = np.asarray(on.function()(x, 1.0, 0.0)).ravel() - np.asarray(off.function()(x, 1.0, 0.0)).ravel()
    L = on.layout
    return diff[L.evader_velocity(0)], diff[L.evader_velocity(1)]


def test_flocking_attracts_at_long_range():
    a1, a2 = _flocking_acceleration(1.0)
    # psi_e(1) = 10 (0.01 - 0.0001) = 0.099; force (1/N) psi_e r (e2 - e1) = 0.0495 towards each other
    np.testing.assert_allclose(a1, [0.0495, 0.0], atol=1e-12)
    np.testing.assert_allclose(a2, [-0.0495, 0.0], atol=1e-12)


def test_flocking_repels_at_short_range():
    a1, a2 = _flocking_acceleration(0.05)
    assert a1[0] < 0 < a2[0]  # pushed apart
    expected = 10 * (0.1**2 / 0.05**2 - 0.1**4 / 0.05**4) * 0.05 / 2
    np.testing.assert_allclose(a1, [expected, 0.0], rtol=1e-12)


def test_function_names():
    model = HerdingModel(2, 3)
    fun = model.function()
    assert isinstance(fun, ca.Function)
    assert fun.name_in() == ["x", "kappa_p", "kappa_c"]
    assert fun.name_out() == ["xdot"]
    assert fun.size_in(0) == (20, 1) and fun.size_in(1) == (2, 1) and fun.size_in(2) == (2, 1)
    x0 = model.initial_state([[-2, 0], [0, -2]], [[0, 0], [0.3, 0.1], [-0.1, 0.4]])
    out = fun(x=x0, kappa_p=[1.0, 1.0], kappa_c=[0.5, -0.5])
    np.testing.assert_allclose(np.asarray(out["xdot"]).ravel(), reference_rhs(model, x0, [1, 1], [0.5, -0.5]), rtol=1e-12)


def test_state_layout_and_pack():
    model = HerdingModel(2, 1)
    x = model.initial_state([[1, 2], [3, 4]], [[5, 6]], driver_velocities=[[7, 8], [9, 10]], evader_velocities=[[11, 12]])
    np.testing.assert_array_equal(x, [1, 2, 7, 8, 3, 4, 9, 10, 5, 6, 11, 12])
    L = model.layout
    assert L.state_names()[:4] == ["driver1_x", "driver1_y", "driver1_vx", "driver1_vy"]
    assert L.state_names()[8:] == ["evader1_x", "evader1_y", "evader1_vx", "evader1_vy"]
    np.testing.assert_array_equal(L.evader_positions(x), [[5, 6]])
    np.testing.assert_array_equal(L.driver_velocities(x), [[7, 8], [9, 10]])


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("M, N, what", [(1, 0, "evaders"), (0, 1, "drivers"), (1.5, 1, "drivers")])
def test_agent_counts_refused(M, N, what):
    with pytest.raises(ValueError, match=f"number of {what} must be an integer >= 1"):
        HerdingModel(M, N)


def test_driver_on_evader_refused():
    model = HerdingModel(2, 2)
    with pytest.raises(ValueError, match="driver 2 starts on evader 1"):
        model.initial_state([[-3, 0], [0.5, 0.5]], [[0.5, 0.5], [1, 1]])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_initial_positions_refused(bad):
    with pytest.raises(ValueError, match="non-finite"):
        HerdingModel(1, 1).initial_state([[bad, 0.0]], [[0.0, 0.0]])


def test_negative_friction_refused():
    with pytest.raises(ValueError, match="driver friction must be >= 0"):
        HerdingModel(1, 1, driver_friction=-1.0)
    with pytest.raises(ValueError, match="evader friction must be >= 0"):
        HerdingModel(1, 3, evader_friction=[2.0, -0.1, 2.0])


def test_friction_of_wrong_length_refused():
    with pytest.raises(ValueError, match="driver friction: expected one number or 2 numbers, got 3"):
        HerdingModel(2, 1, driver_friction=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="evader friction: expected one number or 3 numbers, got 2"):
        HerdingModel(1, 3, evader_friction=[1.0, 2.0])


def test_off_bang_off_backwards_refused():
    with pytest.raises(ValueError, match="t_off = 2.0 is before t_on = 5.0"):
        OffBangOffSchedule(5.0, 2.0)


def test_unknown_kernel_set_refused():
    with pytest.raises(ValueError, match="unknown kernel set 'ko-zuazua'.*escobedo-2016, ko-zuazua-2020"):
        kernel_set("ko-zuazua")
    assert kernel_set("escobedo-2016") is ESCOBEDO_2016
