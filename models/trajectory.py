"""Trajectories: states and controls on a time grid, and their CSV form."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Trajectory", "csv_header", "write_trajectory_csv", "read_trajectory_csv", "atomic_write_text", "hermite", "miss", "final_error"]


def _first_crossing(times, excess, inclusive: bool = False) -> float | None:
    """The first time ``excess`` (sampled at ``times``) becomes positive (or zero, ``inclusive``), linear between rows; None if never."""
    t, e = np.asarray(times, float), np.asarray(excess, float)
    above = np.flatnonzero(e >= 0 if inclusive else e > 0)
    if above.size == 0:
        return None
    k = above[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (0.0 - e[k - 1]) / (e[k] - e[k - 1]) * (t[k] - t[k - 1]))


def miss(evaders, target) -> float:
    """Largest evader distance to ``target``; ``evaders`` (N, 2)."""
    return float(np.max(np.linalg.norm(np.asarray(evaders, float) - np.asarray(target, float), axis=1)))


def final_error(evaders, target) -> float:
    """(1/N) sum_i |u_ei - u_f|^2 over ``evaders`` (N, 2): OCP0's terminal term, the paper's "final position error"."""
    return float(np.mean(np.sum((np.asarray(evaders, float) - np.asarray(target, float)) ** 2, axis=1)))


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    An interrupted run leaves either the old file or the new one, never half of one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-{os.getpid()}-", suffix="")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp's 0600 is for the scratch file; the result follows the umask
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def current_umask() -> int:
    """This process's umask (read by setting it and putting it back): what new result files follow."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def csv_header(layout) -> list[str]:
    """Column names of ``trajectory.csv`` (docs/outputs.md)."""
    M = layout.n_drivers
    return ["t"] + layout.state_names() + [f"kappa_p{j}" for j in range(1, M + 1)] + [f"kappa_c{j}" for j in range(1, M + 1)]


def write_trajectory_csv(path, layout, times, states, kappa_p, kappa_c) -> None:
    """Write ``trajectory.csv``: one row per time, columns as in :func:`csv_header`."""
    data = np.column_stack([np.asarray(times, float), np.asarray(states, float), np.asarray(kappa_p, float), np.asarray(kappa_c, float)])
    lines = [",".join(csv_header(layout))]
    lines += [",".join(repr(float(v)) for v in row) for row in data]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_trajectory_csv(path) -> dict[str, np.ndarray]:
    """Read a ``trajectory.csv`` into a dict of columns (the inverse of :func:`write_trajectory_csv`).

    Raises ValueError, naming the file, when it is not one: no ``t`` column, rows of other lengths,
    entries that are not numbers, fewer than two rows.
    """
    fix = "give a trajectory.csv that gbr wrote"
    try:
        with open(path, encoding="utf-8-sig") as fh:
            header = fh.readline().strip().split(",")
            rows = [line.split(",") for line in fh if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as a trajectory.csv ({exc}); {fix}") from None
    if not header or header[0] != "t":
        raise ValueError(f"{path}: not a trajectory.csv (its first column is not t); {fix}")
    bad = next((k for k, r in enumerate(rows) if len(r) != len(header)), None)
    if bad is not None:
        raise ValueError(f"{path}: row {bad + 2} has {len(rows[bad])} fields, the header {len(header)}; {fix}")
    try:
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError:
        raise ValueError(f"{path}: not every entry is a number; {fix}") from None
    if len(data) < 2 or not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: needs at least two rows of finite numbers; {fix}")
    return {name: data[:, k] for k, name in enumerate(header)}


@dataclass
class Trajectory:
    """States and controls of the herd on a time grid.

    Attributes
    ----------
    times : (n,) array, physical time
    states : (n, 4 (M + N)) array, layout of :class:`models.herding.StateLayout`
    kappa_p, kappa_c : (n, M) arrays; row k holds the control acting on ``[t_k, t_{k+1})``
    model : HerdingModel
    resample : callable or None
        ``resample(times) -> Trajectory`` re-simulates on another grid, where the
        trajectory came from a simulation.
    running_integral : (n,) array or None, the cumulative (1/M) sum_j int kappa_c_j^2 of a simulation at each row
    integrals : (n, q) array or None, the cumulative integral of a simulation's ``quadrature`` at each row
    """

    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    model: object
    resample_fn: object = field(default=None, repr=False)
    events: list = field(default_factory=list)
    running_integral: np.ndarray | None = None
    integrals: np.ndarray | None = None  # (n, q): the cumulative integral of a simulation's quadrature at each row

    @property
    def layout(self):
        return self.model.layout

    @property
    def final_state(self) -> np.ndarray:
        return self.states[-1]

    @property
    def final_time(self) -> float:
        return float(self.times[-1])

    def driver_positions(self) -> np.ndarray:
        """(n, M, 2) array."""
        return self.layout.driver_positions(self.states)

    def evader_positions(self) -> np.ndarray:
        """(n, N, 2) array."""
        return self.layout.evader_positions(self.states)

    def barycenter(self) -> np.ndarray:
        """(n, 2) array: the evaders' barycenter u_ec."""
        return self.evader_positions().mean(axis=1)

    def herd_radius(self) -> np.ndarray:
        """(n,) array: the herd's radius max_i |u_ei - u_ec| (what the paper's plots call its diameter)."""
        e = self.evader_positions()
        return np.max(np.linalg.norm(e - e.mean(axis=1, keepdims=True), axis=-1), axis=1)

    def first_radius_exceeds(self, threshold: float) -> float | None:
        """The first time the herd radius exceeds ``threshold`` (linear between rows), or None if it never does."""
        return _first_crossing(self.times, self.herd_radius() - threshold)

    def first_within(self, target, tolerance: float) -> float | None:
        """The first time the evaders' barycenter is within ``tolerance`` of ``target`` (linear between rows), or None.

        The time a closed loop or a feedback law reaches the target; :meth:`closest_approach` is its arrival."""
        distance = np.linalg.norm(self.barycenter() - np.asarray(target, float).ravel(), axis=1)
        return _first_crossing(self.times, tolerance - distance, inclusive=True)

    def closest_approach(self, target, tolerance: float) -> dict:
        """When the evaders' barycenter comes closest to ``target``: gbr's one rule for it.

        The first pass within ``tolerance`` -- the first local minimum of the barycenter's
        distance to the target whose value is at most ``tolerance`` (the short, cheap
        arrival the paper reports, not a later one after more turns) -- or, when no pass
        comes that close, the nearest point of the whole run.  Between rows the barycenter
        is interpolated by cubic Hermite polynomials (positions and velocities are both in
        the state), so the time and the distance do not depend on the sample grid to first
        order.  Returns ``{"time", "distance", "first_pass"}``.
        """
        target = np.asarray(target, dtype=float).ravel()
        t = np.asarray(self.times, float)
        c = self.barycenter()
        v = self.layout.evader_velocities(self.states).mean(axis=1)
        d = np.linalg.norm(c - target, axis=1)
        radial = np.sum((c - target) * v, axis=1)  # d/dt of |c - target|^2 / 2
        # Local minima: the radial speed turns from negative to non-negative inside (t_k, t_{k+1}].
        minima = [_refine_minimum(t, c, v, target, k) for k in range(len(t) - 1) if radial[k] < 0 <= radial[k + 1] and t[k + 1] > t[k]]
        passes = [m for m in minima if m[1] <= tolerance]
        if passes:
            return {"time": passes[0][0], "distance": passes[0][1], "first_pass": True}
        time, distance = min(minima + [(float(t[0]), float(d[0])), (float(t[-1]), float(d[-1]))], key=lambda p: p[1])
        return {"time": time, "distance": distance, "first_pass": False}

    def driver_barycenter_distance(self) -> np.ndarray:
        """(n, M) array: |u_dj - u_ec|."""
        return np.linalg.norm(self.driver_positions() - self.barycenter()[:, None, :], axis=-1)

    def sample(self, times) -> "Trajectory":
        """The trajectory on another grid.

        Simulated trajectories are re-integrated exactly; others are interpolated
        linearly (states) and held piecewise constant (controls).
        """
        times = np.asarray(times, dtype=float)
        if self.resample_fn is not None:
            return self.resample_fn(times)
        states = np.column_stack([np.interp(times, self.times, self.states[:, k]) for k in range(self.states.shape[1])])
        idx = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, len(self.times) - 1)
        return Trajectory(times, states, self.kappa_p[idx], self.kappa_c[idx], self.model)

    def running_cost(self, until: float | None = None) -> float:
        """(1/M) sum_j int kappa_c_j^2 dt over the run (or up to ``until``), the paper's "running cost".

        Exact at the rows (integrated alongside the state) for simulated trajectories, feedback
        included; otherwise from the piecewise-constant control rows.  Between two rows: linear
        where the row's control was held (recognised by the cumulative integral growing exactly
        at the row's rate), otherwise (a feedback: the rows hold the control at t_k) the cubic
        Hermite interpolant of the cumulative integral with the integrand at both rows as slopes.
        """
        if until is None or until >= self.times[-1]:
            if self.running_integral is not None:
                return float(self.running_integral[-1])
            return float(np.sum(np.diff(self.times)[:, None] * self.kappa_c[:-1] ** 2) / self.model.n_drivers)
        t = np.asarray(self.times, float)
        rate = np.sum(self.kappa_c**2, axis=1) / self.model.n_drivers
        if self.running_integral is None:
            q = np.concatenate([[0.0], np.cumsum(np.diff(t) * rate[:-1])])
        else:
            q = np.asarray(self.running_integral, float)
        k = int(np.clip(np.searchsorted(t, until, side="right") - 1, 0, len(t) - 2))
        h, s = t[k + 1] - t[k], until - t[k]
        if h <= 0:
            return float(q[k])
        dq = q[k + 1] - q[k]
        if abs(dq - rate[k] * h) <= 1e-9 * max(abs(dq), 1e-300):
            return float(q[k] + rate[k] * s)
        return float(hermite(q[k], q[k + 1], rate[k], rate[k + 1], h, s))

    def write_csv(self, path) -> None:
        """Write it as ``trajectory.csv`` (columns: :func:`csv_header`; docs/outputs.md)."""
        write_trajectory_csv(path, self.layout, self.times, self.states, self.kappa_p, self.kappa_c)

    def to_csv(self, path=None) -> str | None:
        """The ``trajectory.csv`` text; written to ``path`` when one is given (then None is returned)."""
        if path is not None:
            self.write_csv(path)
            return None
        data = np.column_stack([self.times, self.states, self.kappa_p, self.kappa_c])
        return "\n".join([",".join(csv_header(self.layout))] + [",".join(repr(float(v)) for v in row) for row in data]) + "\n"

    def to_pandas(self):
        """A ``pandas.DataFrame`` with the columns of ``trajectory.csv`` (pandas is optional: ``pip install pandas``)."""
        try:
            import pandas
        except ImportError:
            raise ImportError("Trajectory.to_pandas needs pandas: pip install pandas (or use to_csv / the arrays)") from None
        data = np.column_stack([self.times, self.states, self.kappa_p, self.kappa_c])
        return pandas.DataFrame(data, columns=csv_header(self.layout))

    def __repr__(self) -> str:
        M, N = self.model.n_drivers, self.model.n_evaders
        return (f"<Trajectory {M}x{N}: {len(self.times)} rows, t in [{self.times[0]:g}, {self.times[-1]:g}], "
                f"barycenter ends at ({self.barycenter()[-1][0]:.4g}, {self.barycenter()[-1][1]:.4g})>")


def hermite(p0, p1, v0, v1, h, s):
    """Cubic Hermite interpolant on [0, h] at s (values p, slopes v at the two ends; arrays broadcast): gbr's one Hermite basis."""
    u = s / h
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1


def _refine_minimum(t, c, v, target, k):
    """Time and distance of the minimum of |c(t) - target| on [t_k, t_{k+1}] (Hermite interpolation, golden section)."""
    h = t[k + 1] - t[k]
    if h <= 0:
        return float(t[k]), float(np.linalg.norm(c[k] - target))

    def dist(s):
        return float(np.linalg.norm(hermite(c[k], c[k + 1], v[k], v[k + 1], h, s) - target))

    a, b = 0.0, h
    g = (np.sqrt(5) - 1) / 2
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = dist(x1), dist(x2)
    for _ in range(80):
        if f1 <= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = dist(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = dist(x2)
        if b - a < 1e-13 * max(1.0, abs(t[k])):
            break
    s = 0.5 * (a + b)
    candidates = [(dist(s), s), (dist(0.0), 0.0), (dist(h), h)]
    d, s = min(candidates)
    return float(t[k] + s), float(d)
