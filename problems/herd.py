"""The seeded herds of problem files: ``agents.evaders = { uniform = ..., count = ..., seed = ... }`` drawn into positions.

The draw order is part of the file format's contract (README, Problem files): the same file
gives the same herd in every version, so results and sweep keys stay comparable.
"""

from __future__ import annotations

import numpy as np

from .checks import Invalid, show

__all__ = ["uniform_herd", "evader_positions", "DRAWS_PER_EVADER"]

# Draws the rejection sampling of a separated herd may make per evader before it gives up.
DRAWS_PER_EVADER = 10_000


def uniform_herd(spec: dict) -> np.ndarray:
    """The seeded uniform herd (N, 2) of a checked ``agents.evaders`` table.

    ``numpy.random.default_rng(seed)`` draws ``u`` in ``[0, 1)``, x then y of each evader, mapped
    onto the box.  With ``min_separation`` d > 0: rejection sampling in draw order -- each draw (x
    then y) is kept when it lies at least d from every evader kept so far, until ``count`` are kept;
    a herd that does not fit raises :class:`problems.checks.Invalid` naming the key.
    """
    (xlo, xhi), (ylo, yhi) = spec["uniform"]
    rng = np.random.default_rng(spec["seed"])
    d = spec.get("min_separation", 0.0)
    if d <= 0:
        u = rng.uniform(size=(spec["count"], 2))
        return np.column_stack([xlo + (xhi - xlo) * u[:, 0], ylo + (yhi - ylo) * u[:, 1]])
    kept = np.empty((spec["count"], 2))
    n = 0
    for _ in range(DRAWS_PER_EVADER * spec["count"]):
        u = rng.uniform(size=2)
        p = (xlo + (xhi - xlo) * u[0], ylo + (yhi - ylo) * u[1])
        if n == 0 or np.min(np.hypot(kept[:n, 0] - p[0], kept[:n, 1] - p[1])) >= d:
            kept[n] = p
            n += 1
            if n == spec["count"]:
                return kept
    raise Invalid("agents.evaders.min_separation", f"agents.evaders.min_separation = {show(d)}: {spec['count']} evaders that far apart do not "
                                                  f"fit in the box (only {n} after {DRAWS_PER_EVADER * spec['count']} draws); lower it or widen the box")


def evader_positions(agents: dict) -> np.ndarray:
    """The evaders' start positions (N, 2) of a checked ``[agents]`` table: its list, or its uniform herd drawn."""
    ev = agents["evaders"]
    return uniform_herd(ev) if isinstance(ev, dict) else np.asarray(ev, dtype=float)
