"""Asymptotics of one driver and one evader under constant controls (Section 2 of the paper).

With equal friction ``nu`` the relative position ``u = u_d - u_e`` obeys a closed
equation (the paper's eq. (GBR_rel))::

    u'' + f(|u|) u + nu u' = kappa_c u^perp,      f = kappa_p f_d - f_e

and Theorem 2.12 says where it goes:

* pursuit (``kappa_c = 0``): ``|u| -> r_p`` with ``f(r_p) = 0``, and both agents
  move along a line at the common velocity ``-kappa_p f_d(r_p) u* / nu``;
* circumvention (``0 < |kappa_c| < nu sqrt(kappa_p gamma_m)``): ``u`` rotates at
  ``omega = kappa_c / nu`` on radius ``r_c``, ``f(r_c) = omega^2``, and driver and
  evader run on circles of radii ``r_d``, ``r_e`` about a common centre;
* release (``kappa_p = kappa_c = 0``): the driver stops like ``e^{-nu t}``.

Everything here is plain numpy (no scipy): roots are bracketed on a geometric
grid and refined by bisection, so any :class:`~models.kernels.KernelSet` works,
including user kernels that are not vectorised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kernels import KernelSet

__all__ = [
    "CircumventionOrbit",
    "pursuit_radius",
    "stability_bound",
    "circumvention_radius",
    "circumvention_orbit",
    "pursuit_velocity",
    "analyze",
    "QUANTITIES",
]

# Where roots are looked for.  The kernels are singular at 0 and tend to constants
# at infinity, so a wide geometric grid brackets any root of practical interest.
_R_MIN, _R_MAX, _GRID = 1e-8, 1e8, 4001


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0 (got {value})")
    return value


def _check_nonnegative(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0 (got {value})")
    return value


def _relative_force(kernels: KernelSet, kappa_p: float):
    """``f(r) = kappa_p f_d(r) - f_e(r)`` as a float function (kernels may not vectorise)."""

    def f(r: float) -> float:
        return float(kappa_p * kernels.f_d(r) - kernels.f_e(r))

    return f


def _bisect(g, a: float, b: float) -> float:
    """Root of ``g`` in ``[a, b]`` where ``g(a) < 0 <= g(b)``, to machine precision."""
    # Bisection halves the bracket every step: robust for any continuous g, and
    # 100 halvings of a bracket from a geometric grid reach rounding level.
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= a or m >= b or (b - a) <= 4 * np.finfo(float).eps * abs(m):
            break
        gm = g(m)
        if gm < 0:
            a = m
        else:
            b = m
    return float(0.5 * (a + b))


def _first_upcrossing(g, r_from: float = _R_MIN):
    """Smallest ``r >= r_from`` where ``g`` passes from negative to non-negative, or None.

    The first up-crossing is the stable one (``f' > 0`` there, as the paper's
    assumption (eq_f) requires of ``r_p``).
    """
    grid = [float(r) for r in np.geomspace(max(r_from, _R_MIN), _R_MAX, _GRID)]
    with np.errstate(all="ignore"):
        prev_r, prev_g = grid[0], g(grid[0])
        for r in grid[1:]:
            gr = g(r)
            if np.isfinite(prev_g) and np.isfinite(gr) and prev_g < 0 <= gr:
                return _bisect(g, prev_r, r)
            prev_r, prev_g = r, gr
    return None


def pursuit_radius(kernels: KernelSet, kappa_p: float = 1.0) -> float:
    """Pursuit distance ``r_p``: the root of ``f(r) = kappa_p f_d(r) - f_e(r)``.

    Parameters
    ----------
    kernels : KernelSet
    kappa_p : float, > 0

    Returns
    -------
    float
        The smallest ``r > 0`` where ``f`` changes sign from negative to
        non-negative (for the paper's kernels, ``r_p = 1 / sqrt(kappa_p)``).

    Raises
    ------
    ValueError
        If ``kappa_p <= 0`` or ``f`` has no such root on ``[1e-8, 1e8]``.
    """
    kappa_p = _check_positive("kappa_p", kappa_p)
    r = _first_upcrossing(_relative_force(kernels, kappa_p))
    if r is None:
        raise ValueError(
            f"kernel set {kernels.name!r} has no pursuit radius: f(r) = kappa_p f_d(r) - f_e(r) "
            f"(kappa_p = {kappa_p:g}) never changes sign from negative to positive on "
            f"[{_R_MIN:g}, {_R_MAX:g}]; the analysis of Section 2 needs f < 0 near 0 and f >= 0 beyond r_p"
        )
    return r


def stability_bound(kernels: KernelSet, nu: float, kappa_p: float = 1.0) -> float:
    """``nu sqrt(kappa_p gamma_m)``: circumvention converges to an orbit when ``|kappa_c|`` is below it.

    Parameters
    ----------
    kernels : KernelSet
    nu : float, >= 0, friction of both agents (the smallest friction, for several agents)
    kappa_p : float, >= 0
    """
    nu = _check_nonnegative("friction nu", nu)
    kappa_p = _check_nonnegative("kappa_p", kappa_p)
    return nu * math.sqrt(kappa_p * float(kernels.gamma_m))


def circumvention_radius(kernels: KernelSet, kappa_c: float, nu: float, kappa_p: float = 1.0) -> float:
    """Circumvention distance ``r_c``: ``f(r_c) = (kappa_c / nu)^2`` (the paper's eq. (r_c)).

    Parameters
    ----------
    kernels : KernelSet
    kappa_c : float, ``|kappa_c| < nu sqrt(kappa_p gamma_m)``
    nu : float, > 0
    kappa_p : float, > 0

    Returns
    -------
    float
        The smallest root ``>= r_p``; ``r_p`` itself for ``kappa_c = 0``.  For the
        paper's kernels (and ``kappa_p = 1``), ``1 / sqrt(1 - (kappa_c / nu)^2)``.

    Raises
    ------
    ValueError
        If ``|kappa_c|`` is not below the stability bound (Theorem 2.1 then gives
        no bounded orbit), or no root is found.
    """
    kappa_c = float(kappa_c)
    if not math.isfinite(kappa_c):
        raise ValueError(f"kappa_c must be finite (got {kappa_c})")
    bound = stability_bound(kernels, nu, kappa_p)
    if abs(kappa_c) >= bound:
        raise ValueError(
            f"|kappa_c| = {abs(kappa_c):g} is not below the stability bound nu sqrt(kappa_p gamma_m) = {bound:g} "
            f"(nu = {float(nu):g}, kappa_p = {float(kappa_p):g}, gamma_m = {float(kernels.gamma_m):g}): "
            "no circumvention orbit; lower |kappa_c| or raise kappa_p"
        )
    r_p = pursuit_radius(kernels, kappa_p)
    target = (kappa_c / float(nu)) ** 2
    if target == 0:
        return r_p
    f = _relative_force(kernels, float(kappa_p))
    r = _first_upcrossing(lambda r: f(r) - target, r_from=r_p)
    if r is None:
        raise ValueError(
            f"no circumvention radius: f(r) = (kappa_c/nu)^2 = {target:g} has no root beyond r_p = {r_p:g} "
            f"for kernel set {kernels.name!r}"
        )
    return r


@dataclass(frozen=True)
class CircumventionOrbit:
    """The rotating solution of Case 2 (Section 2.2).

    With ``u(t) = u_d - u_e = r_c (cos(omega t + phi1), sin(omega t + phi1))``::

        u_d(t) = c + r_d (cos(omega t + phi_d), sin(omega t + phi_d)),  phi_d = phi1 + phase_d
        u_e(t) = c + r_e (cos(omega t + phi_e), sin(omega t + phi_e)),  phi_e = phi1 + phase_e

    about a common centre ``c`` fixed by the initial data.  For ``kappa_c > 0``,
    ``phase_e = arctan(nu^2 / kappa_c)`` and
    ``phase_d = phase_e - arctan(kappa_c / (kappa_p f_d(r_c)))``.  The paper prints
    ``phi_e = phi1 - arctan(nu^2/kappa_c)`` and ``phi_d = phi_e - arctan(kappa_c/f_d)``
    with the first term's sign slipped; direct simulation confirms the ``+``
    (docs/model.md, Circumvention phases).  Its radii ``r_d``, ``r_e`` are right.

    Attributes
    ----------
    r_c, omega, r_d, r_e, phase_d, phase_e : float
        Phases in radians, in ``(-pi, pi]``.
    """

    r_c: float
    omega: float
    r_d: float
    r_e: float
    phase_d: float
    phase_e: float

    @property
    def period(self) -> float:
        """``2 pi / |omega|``."""
        return 2 * math.pi / abs(self.omega)


def circumvention_orbit(kernels: KernelSet, kappa_c: float, nu: float, kappa_p: float = 1.0) -> CircumventionOrbit:
    """Radii and phases of the circumvention orbit (Theorem 2.12, second case).

    Parameters
    ----------
    kernels : KernelSet
    kappa_c : float, nonzero, ``|kappa_c| < nu sqrt(kappa_p gamma_m)``; negative rotates clockwise
    nu : float, > 0, friction of both agents
    kappa_p : float, > 0

    Returns
    -------
    CircumventionOrbit

    Notes
    -----
    Write vectors of R^2 as complex numbers (``v^perp = i v``) and
    ``u = r_c e^{i(omega t + phi1)}``.  The evader's equation
    ``u_e'' + nu u_e' = -f_e(r_c) u`` has the particular solution ``A e^{i omega t}``,
    ``A = -f_e(r_c) r_c e^{i phi1} / (-omega^2 + i nu omega)``; the driver's,
    ``u_d'' + nu u_d' = (-kappa_p f_d(r_c) + i kappa_c) u``, has
    ``B = (-kappa_p f_d(r_c) + i kappa_c) r_c e^{i phi1} / (-omega^2 + i nu omega)``
    (and ``B - A = u`` by ``f(r_c) = omega^2``, ``nu omega = kappa_c``).  Then
    ``r_e = |A|``, ``r_d = |B|`` and the phases are their arguments less ``phi1``;
    complex arithmetic keeps the quadrant right for either sign of ``kappa_c``,
    where the arctan formulas need case analysis.
    """
    kappa_c, nu, kappa_p = float(kappa_c), float(nu), float(kappa_p)
    if kappa_c == 0:
        raise ValueError(
            "kappa_c = 0 is the pursuit mode: the pair moves along a line, not on an orbit; use pursuit_velocity"
        )
    r_c = circumvention_radius(kernels, kappa_c, nu, kappa_p)
    omega = kappa_c / nu
    denom = complex(-omega**2, nu * omega)
    a = -float(kernels.f_e(r_c)) * r_c / denom
    b = complex(-kappa_p * float(kernels.f_d(r_c)), kappa_c) * r_c / denom
    return CircumventionOrbit(
        r_c=float(r_c),
        omega=float(omega),
        r_d=float(abs(b)),
        r_e=float(abs(a)),
        phase_d=math.atan2(b.imag, b.real),
        phase_e=math.atan2(a.imag, a.real),
    )


def pursuit_velocity(kernels: KernelSet, direction, nu: float, kappa_p: float = 1.0) -> np.ndarray:
    """Common asymptotic velocity of driver and evader in the pursuit mode (eq. (steady_0)).

    Parameters
    ----------
    kernels : KernelSet
    direction : (2,) array
        Direction of ``u* = u_d - u_e`` (normalised here; only its direction counts).
    nu : float, > 0
    kappa_p : float, > 0

    Returns
    -------
    (2,) array
        ``-kappa_p f_d(r_p) u* / nu`` with ``u* = r_p direction / |direction|``:
        the evader runs away from the driver, which follows.
    """
    nu = _check_positive("friction nu", nu)
    d = np.asarray(direction, dtype=float).reshape(2)
    norm = float(np.linalg.norm(d))
    if not math.isfinite(norm) or norm == 0:
        raise ValueError(f"direction must be a finite nonzero 2-vector (got {d.tolist()})")
    r_p = pursuit_radius(kernels, kappa_p)
    u_star = r_p * d / norm
    return -float(kappa_p) * float(kernels.f_d(r_p)) * u_star / nu


# What each entry of analyze() is, in a few words (``gbr analyze`` prints them beside the numbers).
QUANTITIES = {
    "kernels": "the kernel set",
    "nu": "friction of both agents",
    "kappa_p": "pursuit control (constant)",
    "kappa_c": "circumvention control (constant)",
    "r_p": "pursuit distance |u_d - u_e|: f(r_p) = 0",
    "gamma_m": "the kernels' gamma_m = lim f_d (in the stability bound)",
    "stability_bound": "nu sqrt(kappa_p gamma_m): circumvention settles on an orbit when |kappa_c| is below it",
    "pursuit_speed": "speed of both agents in the pursuit mode",
    "r_c": "circumvention distance: f(r_c) = (kappa_c / nu)^2",
    "omega": "angular velocity of the orbit, kappa_c / nu [rad per time unit]",
    "r_d": "radius of the driver's circle about the common centre",
    "r_e": "radius of the evader's circle about the common centre",
    "phase_e": "phase of the evader's position about the centre, relative to u = u_d - u_e [rad]",
    "phase_d": "phase of the driver's position about the centre, relative to u [rad]",
    "note": "why the orbit entries are empty",
}


def analyze(kernels: KernelSet, nu: float = 2.0, kappa_p: float = 1.0, kappa_c: float = 1.0) -> dict:
    """All the one-driver one-evader quantities of Section 2, for ``gbr analyze``.

    Parameters
    ----------
    kernels : KernelSet
    nu : float, friction of both agents
    kappa_p, kappa_c : float, constant controls

    Returns
    -------
    dict
        ``kernels``, ``nu``, ``kappa_p``, ``kappa_c``, ``r_p``, ``gamma_m``,
        ``stability_bound``, ``pursuit_speed`` and, for the circumvention mode,
        ``r_c``, ``omega``, ``r_d``, ``r_e``, ``phase_e``, ``phase_d`` (radians,
        relative to the phase ``phi1`` of ``u = u_d - u_e``).  When ``|kappa_c|`` is
        not below the bound these are None and ``note`` says why; for
        ``kappa_c = 0``, ``r_c = r_p`` and the orbit entries are None.
    """
    r_p = pursuit_radius(kernels, kappa_p)
    bound = stability_bound(kernels, nu, kappa_p)
    out = {
        "kernels": kernels.name,
        "nu": float(nu),
        "kappa_p": float(kappa_p),
        "kappa_c": float(kappa_c),
        "r_p": r_p,
        "gamma_m": float(kernels.gamma_m),
        "stability_bound": bound,
        # |-kappa_p f_d(r_p) u*| / nu: the speed of the pursuit motion.
        "pursuit_speed": abs(float(kappa_p) * float(kernels.f_d(r_p))) * r_p / float(nu),
        "r_c": None,
        "omega": None,
        "r_d": None,
        "r_e": None,
        "phase_e": None,
        "phase_d": None,
    }
    if abs(float(kappa_c)) >= bound:
        out["note"] = (
            f"|kappa_c| = {abs(float(kappa_c)):g} is not below the stability bound nu sqrt(kappa_p gamma_m) = {bound:g}: "
            "Theorem 2.12 gives no circumvention orbit"
        )
    elif float(kappa_c) == 0:
        out["r_c"], out["omega"] = r_p, 0.0
        out["note"] = "kappa_c = 0 is the pursuit mode: linear motion, no orbit"
    else:
        orbit = circumvention_orbit(kernels, kappa_c, nu, kappa_p)
        out.update(
            r_c=orbit.r_c, omega=orbit.omega, r_d=orbit.r_d, r_e=orbit.r_e, phase_e=orbit.phase_e, phase_d=orbit.phase_d
        )
    return out
