"""State-feedback laws for the simulation (Section 5 of the paper).

A law gives ``(kappa_p, kappa_c)`` as CasADi expressions of the state for each
of its discrete modes.  A law with more than one mode (hysteresis) also gives a
switch function per mode: the simulation switches to ``next_mode(mode)`` at
the first time the switch function becomes positive, located by bisection.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

__all__ = ["FeedbackLaw", "HerdingFeedback", "herd_radius"]

# Smoothing of the norms in the denominators: the law is undefined where the
# barycenter sits on the target or a driver sits on the barycenter.  There the
# numerator vanishes too, so the guarded law gives kappa_c = 0.
_GUARD = 1e-9


def herd_radius(model, x):
    """``max_i |u_ei - u_ec|``, as a CasADi expression (or a float for a numpy state)."""
    L = model.layout
    if isinstance(x, np.ndarray):
        e = L.evader_positions(x)
        return float(np.max(np.linalg.norm(e - e.mean(axis=0), axis=1)))
    e = [x[L.evader_position(i)] for i in range(model.n_evaders)]
    c = sum(e[1:], e[0]) / model.n_evaders
    return ca.mmax(ca.vertcat(*[ca.norm_2(p - c) for p in e]))


class FeedbackLaw:
    """Interface of a feedback law; one mode and no switching by default."""

    n_modes = 1

    def controls(self, model, x, mode: int):  # pragma: no cover - interface
        raise NotImplementedError

    def initial_mode(self, model, x0: np.ndarray) -> int:
        return 0

    def switch_function(self, model, x, mode: int):
        return None

    def next_mode(self, mode: int) -> int:
        return mode


@dataclass(frozen=True)
class HerdingFeedback(FeedbackLaw):
    """The paper's feedback1 (circumvention) with the optional feedback2 (release).

    feedback1, for every driver j::

        kappa_c_j = -gain ((u_f - u_ec) . w_j^perp) / (|u_f - u_ec| |w_j|),   |kappa_c_j| <= gain

    feedback2 (``release = (upper, lower)``): mode 0 pursues (kappa_p = 1); when
    the herd radius ``max_i |u_ei - u_ec|`` rises above ``upper`` the drivers
    release (mode 1, kappa_p = 0) until it falls below ``lower``.  The paper
    sets only kappa_p in feedback2, so kappa_c stays that of feedback1.
    """

    target: Sequence[float]
    gain: float = 3.0
    release: tuple[float, float] | None = None
    kappa_p: float = 1.0

    def __post_init__(self):
        if not np.isfinite(self.gain) or self.gain < 0:
            raise ValueError(f"feedback gain must be a finite number >= 0 (got {self.gain})")
        if self.release is not None:
            upper, lower = self.release
            if not (0 < lower < upper):
                raise ValueError(f"feedback release thresholds must satisfy 0 < lower < upper (got upper={upper}, lower={lower})")

    @property
    def n_modes(self) -> int:
        return 1 if self.release is None else 2

    def controls(self, model, x, mode):
        L = model.layout
        e = [x[L.evader_position(i)] for i in range(model.n_evaders)]
        c = sum(e[1:], e[0]) / model.n_evaders
        to_target = ca.DM(self.target) - c
        dist_target = ca.sqrt(ca.sumsqr(to_target) + _GUARD**2)
        kc = []
        for j in range(model.n_drivers):
            w = x[L.driver_position(j)] - c
            w_perp = ca.vertcat(-w[1], w[0])
            kc.append(-self.gain * ca.dot(to_target, w_perp) / (dist_target * ca.sqrt(ca.sumsqr(w) + _GUARD**2)))
        kp_value = 0.0 if mode == 1 else self.kappa_p
        return ca.DM.ones(model.n_drivers) * kp_value, ca.vertcat(*kc)

    def initial_mode(self, model, x0):
        if self.release is not None and herd_radius(model, np.asarray(x0)) > self.release[0]:
            return 1
        return 0

    def switch_function(self, model, x, mode):
        if self.release is None:
            return None
        upper, lower = self.release
        radius = herd_radius(model, x)
        return radius - upper if mode == 0 else lower - radius

    def next_mode(self, mode):
        return 1 - mode if self.release is not None else mode
