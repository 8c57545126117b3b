"""A plant: the herd as it really moves, which may differ from the model a controller plans with.

A controller (:mod:`ocp.mpc`) plans with a :class:`models.HerdingModel`; the plant it acts on may
have other frictions per agent (the paper's first open problem), other kernel gains, random
accelerations of the evaders and a noisy measurement of the state.  :class:`Plant` holds what the
plant is; :meth:`Plant.start` returns a :class:`PlantRun`, which is advanced under piecewise-constant
controls and measured, and gives the run as a :class:`models.Trajectory`.

* **Integration**: CVODES (rtol = atol = 1e-10, as :func:`models.simulate`), one run per piece of
  constant controls (restarted only where the controls switch, so that no step straddles a jump), its
  output rows reported from that run.
* **Process noise** (``acceleration_noise`` = sigma_a): each evader's acceleration gets an additive
  ``N(0, sigma_a^2)`` draw per axis, held constant over each call of :meth:`PlantRun.advance` (one
  control step of the controller: piecewise constant per step, so its effect on the state over a
  step of length dt has standard deviation about sigma_a dt^2 / 2 in position).
* **Measurement noise** (``measurement_noise`` = sigma_m): :meth:`PlantRun.measure` returns the true
  state plus ``N(0, sigma_m^2)`` on every component (positions and velocities alike).
* **Seeds**: the two noises draw from ``numpy.random.default_rng([seed, 0])`` (process) and
  ``default_rng([seed, 1])`` (measurement), so that turning one on does not change the other's draws.

Importing this module builds nothing; the integrators are built by :meth:`Plant.start`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .herding import HerdingModel
from .kernels import KernelSet
from .simulation import DEFAULT_ATOL, DEFAULT_RTOL, SimulationError
from .trajectory import Trajectory

__all__ = ["Plant", "PlantRun", "KERNEL_GAIN_NAMES", "scaled_kernels"]

KERNEL_GAIN_NAMES = ("f_d", "f_e", "psi_d", "psi_e")


def _nonneg(value, what) -> float:
    """A finite number >= 0 (a kernel gain, a standard deviation), or ValueError naming ``what``."""
    x = float(value)
    if not math.isfinite(x) or x < 0:
        raise ValueError(f"{what} = {value} must be a finite number >= 0")
    return x


@dataclass(frozen=True)
class _Scaled:
    """``gain * kernel(r)``, a picklable kernel (plain arithmetic: floats, arrays and CasADi symbols alike)."""

    kernel: object
    gain: float

    def __call__(self, r):
        return self.gain * self.kernel(r)


def scaled_kernels(kernels: KernelSet, gains: dict | None) -> KernelSet:
    """``kernels`` with each of f_d, f_e, psi_d, psi_e multiplied by ``gains[name]`` (1 where not given).

    gamma_m = lim f_d scales with the gain of f_d.  Unknown names are refused (ValueError naming them).
    """
    gains = dict(gains or {})
    unknown = sorted(set(gains) - set(KERNEL_GAIN_NAMES))
    if unknown:
        raise ValueError(f"unknown kernel gain {', '.join(unknown)}: give gains of {', '.join(KERNEL_GAIN_NAMES)}")
    g = {name: _nonneg(gains.get(name, 1.0), f"kernel gain {name}") for name in KERNEL_GAIN_NAMES}
    if all(v == 1.0 for v in g.values()):
        return kernels
    label = ",".join(f"{n}x{g[n]:g}" for n in KERNEL_GAIN_NAMES if g[n] != 1.0)
    return KernelSet(name=f"{kernels.name}[{label}]", f_d=_Scaled(kernels.f_d, g["f_d"]), f_e=_Scaled(kernels.f_e, g["f_e"]),
                     psi_d=_Scaled(kernels.psi_d, g["psi_d"]), psi_e=_Scaled(kernels.psi_e, g["psi_e"]), gamma_m=kernels.gamma_m * g["f_d"])


@dataclass(frozen=True)
class Plant:
    """What the herd really is: its dynamics, and the noise of its motion and of its measurement.

    Parameters
    ----------
    model : HerdingModel
        The plant's true dynamics (frictions per agent, kernels); the same agents as the controller's model.
    acceleration_noise : float
        sigma_a >= 0 of the evaders' additive acceleration noise, held per control step (module docstring).
    measurement_noise : float
        sigma_m >= 0 of the noise on every measured state component.
    seed : int
        Seed of both noises (>= 0).
    kernel_gains : dict
        What :meth:`from_model` scaled the kernels by (for :meth:`describe`; the scaled kernels are in ``model``).
    """

    model: HerdingModel
    acceleration_noise: float = 0.0
    measurement_noise: float = 0.0
    seed: int = 0
    kernel_gains: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not isinstance(self.model, HerdingModel):
            raise TypeError("Plant.model must be a models.HerdingModel")
        object.__setattr__(self, "acceleration_noise", _nonneg(self.acceleration_noise, "acceleration_noise (a standard deviation)"))
        object.__setattr__(self, "measurement_noise", _nonneg(self.measurement_noise, "measurement_noise (a standard deviation)"))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"plant seed = {self.seed!r} must be an integer >= 0")

    @classmethod
    def from_model(cls, model: HerdingModel, driver_friction=None, evader_friction=None, kernel_gains=None, acceleration_noise=0.0,
                   measurement_noise=0.0, seed=0) -> "Plant":
        """The plant of a controller's ``model`` with other frictions (one number or one per agent; None: the model's)
        and kernel gains (``{"f_e": 1.1, ...}``; the rest 1)."""
        plant_model = replace(model, kernels=scaled_kernels(model.kernels, kernel_gains),
                              driver_friction=model.driver_friction if driver_friction is None else driver_friction,
                              evader_friction=model.evader_friction if evader_friction is None else evader_friction)
        return cls(plant_model, acceleration_noise, measurement_noise, int(seed), dict(kernel_gains or {}))

    @property
    def noisy(self) -> bool:
        return self.acceleration_noise > 0 or self.measurement_noise > 0

    def describe(self) -> dict:
        m = self.model
        return {"driver_friction": list(m.driver_friction), "evader_friction": list(m.evader_friction), "kernels": m.kernels.name,
                "kernel_gains": {n: float(self.kernel_gains.get(n, 1.0)) for n in KERNEL_GAIN_NAMES},
                "acceleration_noise": self.acceleration_noise, "measurement_noise": self.measurement_noise, "seed": int(self.seed),
                "integrator": "cvodes", "noise_hold": "per control step"}

    def start(self, x0, quadrature: ca.Function | None = None, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> "PlantRun":
        """A run from the true state ``x0`` at t = 0.

        ``quadrature``: an optional ``(x, kappa_p, kappa_c) -> (q,)`` (or ``x -> (q,)``) CasADi Function integrated along
        the run with the state (a controller's cost integrand); :attr:`PlantRun.integrals` holds its running integral per row.
        """
        return PlantRun(self, x0, quadrature, rtol, atol)


class PlantRun:
    """One run of a :class:`Plant`: ``advance`` it under controls, ``measure`` it, read it as a ``trajectory``."""

    def __init__(self, plant: Plant, x0, quadrature, rtol, atol):
        model = plant.model
        x0 = np.asarray(x0, float).ravel()
        if x0.shape != (model.n_states,):
            raise ValueError(f"plant initial state must have {model.n_states} entries, got {x0.size}")
        self.plant, self.t, self.x = plant, 0.0, x0.copy()
        self._process = np.random.default_rng([plant.seed, 0])
        self._measurement = np.random.default_rng([plant.seed, 1])
        M, N = model.n_drivers, model.n_evaders
        x, kp, kc = model.symbols()
        noise = ca.SX.sym("a", 2 * N)
        h = ca.SX.sym("h")
        f = model.rhs(x, kp, kc)
        L = model.layout
        for i in range(N):  # the evaders' random accelerations enter their velocity rows
            rows = list(range(L.evader_velocity(i).start, L.evader_velocity(i).stop))
            f[rows] = f[rows] + noise[2 * i : 2 * i + 2]
        quad = [ca.sumsqr(kc) / M]
        self._n_extra = 0
        if quadrature is not None:
            extra = ca.vec(quadrature(x, kp, kc) if quadrature.n_in() == 3 else quadrature(x))
            self._n_extra = int(extra.numel())
            quad.append(extra)
        self._dae = {"x": x, "p": ca.vertcat(h, kp, kc, noise), "ode": h * f, "quad": h * ca.vertcat(*quad)}
        self._options = {"reltol": float(rtol), "abstol": float(atol), "max_num_steps": 200000}
        self._steps: dict = {}  # rows per piece -> CVODES over the piece, reporting at each row
        self._rows_t, self._rows_x, self._rows_kp, self._rows_kc, self._rows_q = [0.0], [x0.copy()], [], [], [np.zeros(1 + self._n_extra)]
        self._q = np.zeros(1 + self._n_extra)
        self.noise_draws = []

    def measure(self) -> np.ndarray:
        """The state as measured now: the true state plus the measurement noise."""
        s = self.plant.measurement_noise
        if s == 0:
            return self.x.copy()
        return self.x + self._measurement.normal(0.0, s, size=self.x.shape)

    def advance(self, breaks, kappa_p, kappa_c, max_row_spacing: float | None = None) -> np.ndarray:
        """Apply piecewise-constant controls from the current time: piece k acts over ``[breaks[k], breaks[k + 1])``.

        ``breaks`` (n + 1,) absolute times from the run's current time on; ``kappa_p``, ``kappa_c`` (n, M).
        One process-noise draw holds over the whole call.  Rows are recorded at every break, and inside a
        piece at most ``max_row_spacing`` apart.  Returns the true state at the end.
        """
        model = self.plant.model
        breaks = np.asarray(breaks, float).ravel()
        kp = np.asarray(kappa_p, float).reshape(len(breaks) - 1, model.n_drivers)
        kc = np.asarray(kappa_c, float).reshape(len(breaks) - 1, model.n_drivers)
        if not math.isclose(breaks[0], self.t, rel_tol=0, abs_tol=1e-9) or np.any(np.diff(breaks) <= 0):
            raise ValueError(f"plant: the control pieces must start at the run's time {self.t:g} and increase")
        sa = self.plant.acceleration_noise
        noise = self._process.normal(0.0, sa, size=2 * model.n_evaders) if sa > 0 else np.zeros(2 * model.n_evaders)
        self.noise_draws.append(noise)
        for k in range(len(breaks) - 1):
            a, b = breaks[k], breaks[k + 1]
            n = 1 if not max_row_spacing else max(1, int(math.ceil((b - a) / max_row_spacing - 1e-9)))
            try:
                out = self._step(n)(x0=self.x, p=np.concatenate([[b - a], kp[k], kc[k], noise]))
            except RuntimeError as exc:
                raise SimulationError(f"plant integrator failed at t = {a:.4g}: {exc}") from None
            X = np.asarray(out["xf"]).reshape(-1, n, order="F").T
            Q = np.asarray(out["qf"]).reshape(-1, n, order="F").T
            if not np.all(np.isfinite(X)):
                raise SimulationError(f"the plant's state became non-finite after t = {a:.4g} (agents collided?)")
            for j, t in enumerate(np.linspace(a, b, n + 1)[1:]):
                self._rows_kp.append(kp[k]), self._rows_kc.append(kc[k])
                self._rows_t.append(float(t)), self._rows_x.append(X[j].copy()), self._rows_q.append(self._q + Q[j])
            self.x, self._q, self.t = X[-1].copy(), self._q + Q[-1], float(b)
        return self.x.copy()

    def _step(self, rows: int) -> ca.Function:
        """CVODES over one piece of constant controls in one run, reporting at each of its ``rows`` equal steps."""
        if rows not in self._steps:
            self._steps[rows] = ca.integrator("plant", "cvodes", self._dae, 0.0, [j / rows for j in range(1, rows + 1)], self._options)
        return self._steps[rows]

    @property
    def integrals(self) -> np.ndarray:
        """(n, q) running integrals of the ``quadrature`` at each row (empty columns without one)."""
        return np.asarray(self._rows_q)[:, 1:]

    def trajectory(self) -> Trajectory:
        """The run so far: rows at every control switch (and output row), the last row repeating the last controls."""
        M = self.plant.model.n_drivers
        if self._rows_kp:
            kp, kc = self._rows_kp + [self._rows_kp[-1]], self._rows_kc + [self._rows_kc[-1]]
        else:
            kp, kc = [np.zeros(M)], [np.zeros(M)]
        q = np.asarray(self._rows_q)
        return Trajectory(np.asarray(self._rows_t), np.vstack(self._rows_x), np.vstack(kp), np.vstack(kc), self.plant.model,
                          running_integral=q[:, 0].copy())
