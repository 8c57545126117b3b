"""Control schedules: what ``kappa_p`` and ``kappa_c`` do over time in a simulation.

Every schedule splits ``[0, t_f]`` into segments at its switching times, so that
the integrator is restarted at every jump and no step straddles one.  On a
segment the controls are either constant (``values``) or a state feedback
(``law``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["Segment", "Schedule", "ConstantSchedule", "OffBangOffSchedule", "PiecewiseSchedule", "FeedbackSchedule"]


@dataclass(frozen=True)
class Segment:
    """``[t_start, t_end)`` with constant controls (``kappa_p``, ``kappa_c`` arrays of shape (M,)) or a feedback law."""

    t_start: float
    t_end: float
    kappa_p: np.ndarray | None = None
    kappa_c: np.ndarray | None = None
    law: object | None = None


def _finite(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"schedule {name} must be finite numbers (got {np.asarray(value).tolist()})")
    return arr


def _per_driver(name: str, value, n_drivers: int) -> np.ndarray:
    arr = _finite(name, value)
    if arr.ndim == 0:
        return np.full(n_drivers, float(arr))
    if arr.shape != (n_drivers,):
        raise ValueError(f"schedule {name}: expected one number or {n_drivers} (one per driver), got shape {arr.shape}")
    return arr


class Schedule:
    """Base class: subclasses give ``segments(n_drivers, final_time)``."""

    def segments(self, n_drivers: int, final_time: float) -> list[Segment]:  # pragma: no cover - interface
        raise NotImplementedError

    def switch_times(self, n_drivers: int, final_time: float) -> list[float]:
        return [s.t_start for s in self.segments(n_drivers, final_time)[1:]]


@dataclass(frozen=True)
class ConstantSchedule(Schedule):
    """Constant ``kappa_p`` and ``kappa_c`` (one number, or one per driver)."""

    kappa_p: float | Sequence[float] = 1.0
    kappa_c: float | Sequence[float] = 0.0

    def segments(self, n_drivers, final_time):
        return [Segment(0.0, final_time, _per_driver("kappa_p", self.kappa_p, n_drivers), _per_driver("kappa_c", self.kappa_c, n_drivers))]


@dataclass(frozen=True)
class OffBangOffSchedule(Schedule):
    """``kappa_c`` on over ``[t_on, t_off)`` and zero elsewhere; ``kappa_p`` constant."""

    t_on: float
    t_off: float
    kappa_c: float | Sequence[float] = 1.0
    kappa_p: float | Sequence[float] = 1.0

    def __post_init__(self):
        _finite("t_on", self.t_on), _finite("t_off", self.t_off)
        if self.t_on < 0:
            raise ValueError(f"off-bang-off schedule: t_on = {self.t_on} must be >= 0")
        if self.t_off < self.t_on:
            raise ValueError(f"off-bang-off schedule: t_off = {self.t_off} is before t_on = {self.t_on}; give t_on <= t_off")

    def segments(self, n_drivers, final_time):
        kp = _per_driver("kappa_p", self.kappa_p, n_drivers)
        kc = _per_driver("kappa_c", self.kappa_c, n_drivers)
        off = np.zeros(n_drivers)
        cuts = [0.0, min(self.t_on, final_time), min(self.t_off, final_time), final_time]
        values = [off, kc, off]
        return [Segment(a, b, kp, v) for a, b, v in zip(cuts[:-1], cuts[1:], values) if b > a]


@dataclass(frozen=True)
class PiecewiseSchedule(Schedule):
    """Piecewise-constant controls: value ``k`` holds on ``[times[k], times[k+1])``.

    Parameters
    ----------
    times : sequence of K+1 increasing floats, starting at 0
    kappa_p, kappa_c : arrays of shape (M, K) (or (K,) for all drivers alike)
    """

    times: Sequence[float]
    kappa_p: Sequence
    kappa_c: Sequence

    def __post_init__(self):
        t = _finite("times", self.times)
        if t.ndim != 1 or t.size < 2:
            raise ValueError("piecewise schedule: times needs at least two values t0 < t1")
        if np.any(np.diff(t) <= 0):
            raise ValueError("piecewise schedule: times must be strictly increasing")
        if abs(t[0]) > 0:
            raise ValueError(f"piecewise schedule: times must start at 0 (got {t[0]})")

    def _values(self, name, value, n_drivers, k):
        arr = _finite(name, value)
        if arr.ndim == 1:
            arr = np.broadcast_to(arr, (n_drivers, arr.size))
        if arr.shape != (n_drivers, k):
            raise ValueError(f"piecewise schedule: {name} must have shape ({n_drivers}, {k}) (one row per driver, one value per interval), got {arr.shape}")
        return arr

    def segments(self, n_drivers, final_time):
        t = np.asarray(self.times, dtype=float)
        k = t.size - 1
        kp = self._values("kappa_p", self.kappa_p, n_drivers, k)
        kc = self._values("kappa_c", self.kappa_c, n_drivers, k)
        segs = []
        for i in range(k):
            a, b = t[i], (t[i + 1] if i < k - 1 else max(t[i + 1], final_time))
            b = min(b, final_time)
            if b > a:
                segs.append(Segment(float(a), float(b), kp[:, i].copy(), kc[:, i].copy()))
        return segs


@dataclass(frozen=True)
class FeedbackSchedule(Schedule):
    """A state feedback law over the whole horizon (see :mod:`models.feedback`)."""

    law: object

    def segments(self, n_drivers, final_time):
        return [Segment(0.0, final_time, law=self.law)]
