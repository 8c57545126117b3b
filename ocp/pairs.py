"""The herding model's right-hand side on lists of pairs, in MX: cheap to evaluate and to differentiate for a large herd.

Every pair kind (evader--evader, driver--evader, driver--driver) is a handful of vector operations over all its
pairs (one matrix node per operation instead of one scalar node per pair), the forces summed onto the agents by
constant sparse incidence matrices; kernels that are polynomials in ``1 / r^2`` need no square root or pow() per
pair.  Used by the reduced space's rollout (:mod:`ocp.rollout`) and the first interval's grading
(:func:`ocp.transcription.grading.initial_stiffness`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["pair_rhs", "inverse_square_polynomial"]


# Values of s = 1 / r^2 at which a kernel is fitted, and others at which the fit is checked.
_FIT_S = np.linspace(0.2, 5.0, 9)
_CHECK_S = np.array([0.03, 0.7, 3.3, 40.0, 400.0])


def inverse_square_polynomial(kernel, degree: int = 4):
    """Coefficients ``c`` with ``kernel(r) = sum_p c_p r^(-2 p)`` (p = 0 .. degree), or None when it is not such a polynomial.

    The paper's kernels are (1/r^2, psi_e = 10 (0.1^2/r^2 - 0.1^4/r^4), ...): written in
    s = 1/r^2 they need no square root and no pow() per pair, which is most of the cost of an
    N x N evaluation.  Found by fitting at a few distances and checking the fit far outside them,
    so a kernel of another form keeps its own expression (:func:`_kernel_of_r2`).
    """
    def values(s):
        return np.array([float(kernel(1.0 / np.sqrt(v))) for v in s])

    c = np.polynomial.polynomial.polyfit(_FIT_S, values(_FIT_S), degree)
    c[np.abs(c) < 1e-9 * np.max(np.abs(c))] = 0.0
    exact = values(_CHECK_S)
    if not np.allclose(np.polynomial.polynomial.polyval(_CHECK_S, c), exact, rtol=1e-9, atol=0):
        return None
    return c


def _kernel_of_r2(kernel):
    """``r2 -> kernel(sqrt(r2))``: a polynomial in ``1 / r2`` (Horner) where the kernel is one, else the kernel itself."""
    c = inverse_square_polynomial(kernel)
    if c is None:
        return lambda r2: kernel(ca.sqrt(r2))
    top = int(np.max(np.nonzero(c)[0])) if np.any(c) else 0

    def value(r2):
        if top == 0:
            return float(c[0])
        s = 1 / r2
        v = float(c[top])
        for p in range(top - 1, -1, -1):
            v = v * s + float(c[p]) if c[p] != 0 else v * s
        return v

    return value


def _incidence(rows, signs, n_rows: int) -> ca.DM:
    """The constant sparse ``(n_rows, P)`` matrix that adds pair p's force, times ``signs[k][p]``, to agent ``rows[k][p]``."""
    P = len(rows[0])
    r = np.concatenate([np.asarray(rw, np.int64) for rw in rows])
    c = np.concatenate([np.arange(P)] * len(rows))
    v = np.concatenate([np.broadcast_to(np.asarray(sg, float), (P,)) for sg in signs])
    return ca.DM.triplet(r.tolist(), c.tolist(), ca.DM(v), n_rows, P)


def pair_rhs(model) -> ca.Function:
    """``rhs(x, kappa_p, kappa_c) -> xdot`` of the herding model (MX) on lists of pairs, each pair once.

    The equations of :meth:`models.HerdingModel.rhs` (the tests check it against it), written so that
    the cost does not grow with the number of expression nodes: every pair kind (evader--evader,
    driver--evader, driver--driver) is a handful of vector operations over all its pairs, and the
    forces are summed onto the agents by constant sparse incidence matrices.  Generated C is then a
    few loops whatever N is, and the kernels in ``1 / r^2`` need no square root or pow() per pair.
    """
    if model.driver_repulsion != "mean":  # the compiled adjoint shares the 1/M of f_e: one rule for both evaluators
        raise ValueError(f"the reduced space's dynamics divide the driver-driver repulsion by M (driver_repulsion = \"mean\"), "
                         f"not {model.driver_repulsion!r}: use collocation or multiple-shooting")
    M, N, k = model.n_drivers, model.n_evaders, model.kernels
    A = M + N
    f_d, f_e, psi_d, psi_e = (_kernel_of_r2(fn) for fn in (k.f_d, k.f_e, k.psi_d, k.psi_e))
    x, kp, kc = ca.MX.sym("x", model.n_states), ca.MX.sym("kappa_p", M), ca.MX.sym("kappa_c", M)
    agents = np.arange(A)

    def coord(who, c):  # entry c (0, 1: position; 2, 3: velocity) of the agents ``who``
        return x[(4 * np.asarray(who, np.int64) + c).tolist()]

    vx, vy = coord(agents, 2), coord(agents, 3)
    nu = ca.DM(np.concatenate([model.driver_friction, model.evader_friction]))
    ax, ay = -nu * vx, -nu * vy
    # The drivers' pursuit of the barycenter and their circumvention.
    ev = np.arange(M, A)
    wx = coord(np.arange(M), 0) - ca.sum1(coord(ev, 0)) / N
    wy = coord(np.arange(M), 1) - ca.sum1(coord(ev, 1)) / N
    pull = kp * f_d(wx * wx + wy * wy)
    own = _incidence([np.arange(M)], [1.0], A)
    ax, ay = ax + ca.mtimes(own, -pull * wx - kc * wy), ay + ca.mtimes(own, -pull * wy + kc * wx)
    blocks = []
    if M > 1:  # a_j -= (1/M) psi_d (d_l - d_j), a_l += the same
        j, l = np.triu_indices(M, 1)
        blocks.append((j, l, lambda r2: psi_d(r2) / M, _incidence([j, l], [-1.0, 1.0], A)))
    j, i = np.meshgrid(np.arange(M), np.arange(N), indexing="ij")  # a_i -= (1/M) f_e (d_j - e_i)
    blocks.append((M + i.ravel(), j.ravel(), lambda r2: f_e(r2) / M, _incidence([M + i.ravel()], [-1.0], A)))
    if model.flocking and N > 1:  # a_i += (1/N) psi_e (e_m - e_i), a_m -= the same
        i, m = np.triu_indices(N, 1)
        blocks.append((M + i, M + m, lambda r2: psi_e(r2) / N, _incidence([M + i, M + m], [1.0, -1.0], A)))
    for first, second, kernel, C in blocks:
        dx, dy = coord(second, 0) - coord(first, 0), coord(second, 1) - coord(first, 1)
        strength = kernel(dx * dx + dy * dy)
        ax, ay = ax + ca.mtimes(C, strength * dx), ay + ca.mtimes(C, strength * dy)
    # xdot in the layout's order: (vx, vy, ax, ay) of each agent.
    stacked = ca.vertcat(vx, vy, ax, ay)
    order = np.ravel(np.arange(4)[None, :] * A + agents[:, None])  # xdot[4 a + c] = stacked[c A + a]
    return ca.Function("pair_rhs", [x, kp, kc], [stacked[order.tolist()]], ["x", "kappa_p", "kappa_c"], ["xdot"])
