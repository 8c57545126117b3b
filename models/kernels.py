"""Interaction kernels of the guidance-by-repulsion model.

A kernel is a function of the distance ``r > 0`` that multiplies a relative
position vector.  Each kernel here is written with plain arithmetic so that it
works unchanged on floats, numpy arrays and CasADi symbols.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["KernelSet", "KERNEL_SETS", "kernel_set", "KO_ZUAZUA_2020", "ESCOBEDO_2016"]

Kernel = Callable[[object], object]


@dataclass(frozen=True)
class KernelSet:
    """The four interaction kernels and the constant ``gamma_m = lim f_d``.

    Parameters
    ----------
    name : str
        Name used in problem files.
    f_d : callable
        Pursuit kernel of a driver towards the evaders' barycenter.
    f_e : callable
        Repulsion of an evader from a driver; singular at ``r = 0``.
    psi_d : callable
        Driver--driver repulsion (positive).
    psi_e : callable
        Evader--evader flocking: positive (attractive) for large ``r``,
        negative (repulsive) for small ``r``.
    gamma_m : float
        ``lim_{r -> inf} f_d(r)``; enters the stability bound
        ``|kappa_c| < nu sqrt(kappa_p gamma_m)``.
    """

    name: str
    f_d: Kernel
    f_e: Kernel
    psi_d: Kernel
    psi_e: Kernel
    gamma_m: float


def _flocking(r):
    return 10.0 * (0.1**2 / r**2 - 0.1**4 / r**4)


def _driver_repulsion(r):
    return 1.0 / (2.0 * r**4)


def _one(r):
    # ``r * 0 + 1`` keeps the type of ``r`` (float, array or CasADi symbol).
    return r * 0 + 1.0


KO_ZUAZUA_2020 = KernelSet(
    name="ko-zuazua-2020",
    f_d=_one,
    f_e=lambda r: 1.0 / r**2,
    psi_d=_driver_repulsion,
    psi_e=_flocking,
    gamma_m=1.0,
)

# As coded in the DyCon toolbox's guidance-by-repulsion example (Escobedo,
# Ibanez & Zuazua 2016).  Its f_d is unbounded below near 0, outside the
# assumptions of the paper's Theorem 2.1, but works from separated starts.
ESCOBEDO_2016 = KernelSet(
    name="escobedo-2016",
    f_d=lambda r: 2.0 + 5.5 / r**2 - 10.0 / r**4,
    f_e=lambda r: 2.0 / r**2,
    psi_d=_driver_repulsion,
    psi_e=_flocking,
    gamma_m=2.0,
)

KERNEL_SETS = {k.name: k for k in (KO_ZUAZUA_2020, ESCOBEDO_2016)}


def kernel_set(name: str) -> KernelSet:
    """Return the kernel set called ``name``; raise ``ValueError`` naming the choices."""
    try:
        return KERNEL_SETS[name]
    except KeyError:
        choices = ", ".join(sorted(KERNEL_SETS))
        raise ValueError(f"unknown kernel set {name!r}: use one of {choices}") from None
