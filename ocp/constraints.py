"""A problem's hard constraints (:mod:`ocp.terms`) as CasADi functions, row by row, for the transcriptions and the verification.

* :func:`path_function`: ``(x, kappa_p, kappa_c) -> g`` of every hard :class:`ocp.terms.PathConstraint`, stacked;
  each transcription evaluates it at its constraint points (``g + margin <= 0``).
* :func:`terminal_function`: ``(x) -> g`` of every hard :class:`ocp.terms.TerminalConstraint` at t_f.

Each comes with its *blocks*: ``(term, rows)``, which rows of ``g`` a term owns (for its margin and its report).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .view import View

__all__ = ["Constraints", "path_function", "terminal_function", "largest_values"]


@dataclass(frozen=True)
class Constraints:
    """Stacked constraint rows ``fun(...) <= 0`` and ``blocks``: each term with the slice of the rows it owns."""

    fun: ca.Function
    blocks: tuple

    @property
    def size(self) -> int:
        return int(self.fun.size1_out(0))

    def margins(self, values: dict) -> np.ndarray:
        """(size,) each row's back-off from ``{term name: margin}``."""
        out = np.zeros(self.size)
        for term, rows in self.blocks:
            out[rows] = values.get(term.name, 0.0)
        return out


def _stacked(terms, view: View):
    rows, blocks, start = [], [], 0
    for term in terms:
        g = ca.vec(term.g(view))
        rows.append(g)
        blocks.append((term, slice(start, start + g.numel())))
        start += g.numel()
    return ca.vertcat(*rows), tuple(blocks)


def path_function(problem) -> Constraints | None:
    """The hard path constraints of ``problem``, or None when it has none."""
    terms = [t for t in problem.terms if t.kind == "path" and t.hard]
    if not terms:
        return None
    x, kp, kc = problem.model.symbols()
    g, blocks = _stacked(terms, View(problem.model, x, kp, kc))
    return Constraints(ca.Function("path", [x, kp, kc], [g], ["x", "kappa_p", "kappa_c"], ["g"]), blocks)


def terminal_function(problem) -> Constraints | None:
    """The hard terminal constraints of ``problem`` (functions of the final state), or None when it has none."""
    terms = [t for t in problem.terms if t.kind == "terminal" and t.hard]
    if not terms:
        return None
    x = ca.SX.sym("x", problem.model.n_states)
    g, blocks = _stacked(terms, View(problem.model, x))
    return Constraints(ca.Function("terminal_constraints", [x], [g], ["x"], ["g"]), blocks)


def largest_values(problem, trajectory) -> dict:
    """Each hard constraint's largest value along ``trajectory`` (a re-simulation, a plant's run): ``{name: {"largest", "time",
    "kind"}}``; path constraints at every row from their ``start`` on, terminal ones at the last row.  Positive: violated."""
    out = {}
    path = path_function(problem)
    if path is not None:
        G = np.asarray(path.fun.map(len(trajectory.times))(trajectory.states.T, trajectory.kappa_p.T, trajectory.kappa_c.T), float)
        for term, rows in path.blocks:
            g = np.where(trajectory.times[None, :] >= term.start - 1e-12, G[rows], -np.inf).max(axis=0)
            k = int(np.argmax(g))
            out[term.name] = {"largest": float(g[k]), "time": float(trajectory.times[k]), "kind": "path"}
    final = terminal_function(problem)
    if final is not None:
        G = np.asarray(final.fun(trajectory.states[-1]), float).ravel()
        for term, rows in final.blocks:
            out[term.name] = {"largest": float(np.max(G[rows])), "time": float(trajectory.times[-1]), "kind": "terminal"}
    return out
