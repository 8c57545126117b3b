"""Fast derivatives for the NLP of a transcription, and the recommended settings per problem size.

Structured derivatives
----------------------
A transcription's NLP is a sum of stages (:class:`ocp.methods.Stage`): one small
function per interval, mapped over the K intervals.  CasADi's own AD on the
mapped MX graph differentiates the NLP by directional sweeps, one per colour of
the Jacobian or Hessian, each a full pass through every interval.  For a herd
that is ruinous: the flocking term makes each interval's block dense in the
evaders, so the colours are as many as an interval has variables.

:func:`nlp_derivatives` instead differentiates *one* interval symbolically
(SX: the derivative expressions of the pairwise forces, simplified where the
seeds are zero), maps the Jacobian, the gradient and the Hessian of the
Lagrangian over the intervals (optionally on several threads, optionally
JIT-compiled to C), and scatters their nonzeros into the global sparse matrices
with one constant sparse matrix product.  The functions are handed to
``nlpsol`` as its ``grad_f``, ``jac_g`` and ``hess_lag``.

Measured on 2 cores (Figure 14, 4 drivers x 16 evaders, collocation K = 100,
d = 3): CasADi's AD on the mapped graph took 0.76 s per Hessian and 0.19 s per
Jacobian; the structured functions take a few milliseconds (numbers for every
configuration in the module :mod:`problems.bench` and in the README).

Recommended settings
--------------------
:func:`recommended` picks the transcription and solver options that were
fastest among those that converged reliably in the benchmarks (see its
docstring for the table).
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["nlp_derivatives", "jit_available", "jit_options", "recommended", "StageDerivatives"]


# --------------------------------------------------------------------------- JIT compilation

_JIT_DIR: list[str] = []


def jit_available() -> bool:
    """A C compiler CasADi's "shell" JIT can call (``gcc`` or ``cc`` on the PATH)."""
    return shutil.which("gcc") is not None or shutil.which("cc") is not None


def _jit_dir() -> str:
    # Compiled scratch files go to one private directory, never the working directory.
    if not _JIT_DIR:
        path = tempfile.mkdtemp(prefix="gbr-jit-")
        _JIT_DIR.append(path)
        atexit.register(shutil.rmtree, path, True)
    return _JIT_DIR[0]


def jit_options(flags=("-O1",)) -> dict:
    """CasADi Function options that JIT-compile it with the system C compiler, scratch files in a temp dir."""
    directory = _jit_dir()
    compiler = "gcc" if shutil.which("gcc") else "cc"
    return {
        "jit": True,
        "compiler": "shell",
        "jit_name": os.path.join(directory, "gbr_jit"),
        "jit_temp_suffix": True,
        "jit_cleanup": True,
        "jit_options": {"flags": list(flags), "compiler": compiler, "name": os.path.join(directory, "gbr_jit_lib"), "temp_suffix": True, "verbose": False},
    }


# --------------------------------------------------------------------------- one stage, differentiated


@dataclass
class StageDerivatives:
    """Symbolic derivatives of one stage, as per-column functions (not yet mapped)."""

    jac: ca.Function  # (v, c) -> (r, nonzeros of dr/dv)
    grad: ca.Function  # (v, c) -> (l, dl/dv)
    hess: ca.Function | None  # (v, c, lam, sigma) -> nonzeros of triu(d2(sigma l + lam' r)/dv2)
    jac_sparsity: ca.Sparsity
    hess_sparsity: ca.Sparsity | None


def _differentiate(stage, weights, hessian: bool, fopts: dict) -> StageDerivatives:
    fun = stage.fun
    SYM = ca.SX if fun.is_a("SXFunction") else ca.MX
    n_v, n_r = fun.size1_in(0), fun.size1_out(0)
    v, c = SYM.sym("v", n_v), SYM.sym("c", fun.size1_in(1))
    r, T = fun(v, c)
    l = ca.dot(ca.DM(weights), T)
    J = ca.jacobian(r, v)
    jac = ca.Function(f"{stage.name}_jac", [v, c], [r, J.nz[:] if J.nnz() else SYM(0, 1)], ["v", "c"], ["r", "jac"], fopts)
    grad = ca.Function(f"{stage.name}_grad", [v, c], [l, ca.gradient(l, v)], ["v", "c"], ["l", "grad"], fopts)
    hess, hsp = None, None
    if hessian:
        lam, sigma = SYM.sym("lam", n_r), SYM.sym("sigma")
        lag = sigma * l + (ca.dot(lam, r) if n_r else 0)
        H = ca.triu(ca.hessian(lag, v)[0])
        hsp = H.sparsity()
        hess = ca.Function(f"{stage.name}_hess", [v, c, lam, sigma], [H.nz[:] if H.nnz() else SYM(0, 1)], ["v", "c", "lam", "sigma"], ["hess"], fopts)
    return StageDerivatives(jac, grad, hess, J.sparsity(), hsp)


def _scatter(rows: np.ndarray, cols: np.ndarray, shape) -> tuple[ca.Sparsity, ca.DM]:
    """Sparsity of the matrix with entries at ``(rows, cols)`` (duplicates summed) and the matrix A with ``nz = A @ values``."""
    nrow, ncol = shape
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    keys = cols * nrow + rows
    unique, where = np.unique(keys, return_inverse=True)  # sorted by column, then row: CSC order
    u_cols, u_rows = unique // nrow, unique % nrow
    colind = np.searchsorted(u_cols, np.arange(ncol + 1))
    sp = ca.Sparsity(int(nrow), int(ncol), colind.tolist(), u_rows.tolist())
    n = len(keys)
    A = ca.DM(ca.Sparsity(len(unique), n, list(range(n + 1)), where.astype(np.int64).tolist()), np.ones(n))
    return sp, A


def _mapped(fun: ca.Function, count: int, parallel: int) -> ca.Function:
    if parallel > 1 and count > 1:
        return fun.map(count, "thread", int(parallel))
    return fun.map(count)


def nlp_derivatives(tr, hessian: bool = True, parallel: int = 1, jit: bool = False, jit_flags=("-O1",)) -> dict:
    """``nlpsol`` options ``grad_f``, ``jac_g`` (and ``hess_lag``) built stage by stage.

    Parameters
    ----------
    tr : ocp.methods.Transcription
    hessian : bool
        Also build the exact Hessian of the Lagrangian (not needed with ``limited-memory``).
    parallel : int
        Threads for the mapped per-interval evaluations.
    jit : bool
        JIT-compile each per-interval function with the system C compiler
        (see :func:`jit_options`); falls back to CasADi's virtual machine, with
        a warning, when compilation fails.
    """
    w = tr.nlp["x"]
    nw, ng = w.numel(), tr.nlp["g"].numel()
    p = ca.MX.sym("p", 0, 1)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    fopts = jit_options(jit_flags) if jit else {}
    derivs = []
    for st in tr.stages:
        try:
            derivs.append(_differentiate(st, tr.term_weights, hessian, fopts))
        except Exception as exc:  # pragma: no cover - depends on the compiler
            if not fopts:
                raise
            warnings.warn(f"JIT compilation failed ({exc}); evaluating without it", RuntimeWarning, stacklevel=2)
            fopts = {}
            derivs.append(_differentiate(st, tr.term_weights, hessian, fopts))

    g_parts, j_rows, j_cols, j_vals = [], [], [], []
    f_sum, g_rows, g_vals = 0, [], []
    h_rows, h_cols, h_vals = [], [], []
    for st, D in zip(tr.stages, derivs):
        n_v, count = st.inputs.shape
        n_r = st.n_residuals
        V = ca.reshape(w[st.inputs.ravel(order="F").tolist()], n_v, count)
        C = ca.DM(st.params)
        R, Jnz = _mapped(D.jac, count, parallel)(V, C)
        if n_r:
            g_parts.append(ca.vec(R))
            i, j = D.jac_sparsity.get_triplet()
            j_rows.append(st.rows[np.asarray(i, np.int64)].ravel(order="F"))
            j_cols.append(st.inputs[np.asarray(j, np.int64)].ravel(order="F"))
            j_vals.append(ca.vec(Jnz))
        L, G = _mapped(D.grad, count, parallel)(V, C)
        f_sum = f_sum + ca.sum2(L)
        g_rows.append(st.inputs.ravel(order="F"))
        g_vals.append(ca.vec(G))
        if hessian and D.hess_sparsity.nnz():
            lam = ca.reshape(lam_g[st.rows.ravel(order="F").tolist()], n_r, count) if n_r else ca.MX(0, count)
            Hnz = _mapped(D.hess, count, parallel)(V, C, lam, lam_f)
            i, j = D.hess_sparsity.get_triplet()
            gi = st.inputs[np.asarray(i, np.int64)].ravel(order="F")
            gj = st.inputs[np.asarray(j, np.int64)].ravel(order="F")
            h_rows.append(np.minimum(gi, gj))
            h_cols.append(np.maximum(gi, gj))
            h_vals.append(ca.vec(Hnz))

    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    if j_rows:
        sp, A = _scatter(np.concatenate(j_rows), np.concatenate(j_cols), (ng, nw))
        jac = ca.MX(sp, ca.mtimes(A, ca.vertcat(*j_vals)))
    else:
        jac = ca.MX(ng, nw)
    sp, A = _scatter(np.concatenate(g_rows), np.zeros(sum(len(r) for r in g_rows), np.int64), (nw, 1))
    grad = ca.densify(ca.MX(sp, ca.mtimes(A, ca.vertcat(*g_vals))))
    out = {
        "grad_f": ca.Function("nlp_grad_f", [w, p], [f_sum, grad], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [w, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
    }
    if hessian:
        if h_rows:
            sp, A = _scatter(np.concatenate(h_rows), np.concatenate(h_cols), (nw, nw))
            H = ca.MX(sp, ca.mtimes(A, ca.vertcat(*h_vals)))
        else:
            H = ca.MX(nw, nw)
        out["hess_lag"] = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return out


# --------------------------------------------------------------------------- recommended settings


def recommended(problem):
    """``(method, SolverOptions, warm_start)``: the fastest reliable settings found for this kind and size of problem.

    * Guidance: Radau collocation (K = 100, d = 3), IPOPT's defaults, the
      constant-control fit (unchanged: Figure 7 builds and solves in ~0.4 s).
    * Stabilisation: Radau collocation in second-order form (K = 100, d = 3,
      the first interval graded when agents start close), structured exact
      derivatives, METIS ordering, ``theta_max_fact = 10`` (IPOPT otherwise
      accepts first steps that multiply the infeasibility by 1e4 and then
      crawls), and the constant warm start kappa_c = 0 (one evader) or the
      barycenter warm start (a herd).
    """
    from .methods import DirectCollocation
    from .problem import StabilizationProblem
    from .solve import SolverOptions
    from .warmstart import BarycenterWarmStart, ConstantWarmStart

    if not isinstance(problem, StabilizationProblem):
        return DirectCollocation(), SolverOptions(), ConstantWarmStart()
    method = DirectCollocation(100, 3, "radau", "second-order")
    solver = SolverOptions(options={"theta_max_fact": 10.0})
    if problem.model.n_evaders == 1:
        warm = ConstantWarmStart(0.0, problem.final_time)
    else:
        warm = BarycenterWarmStart()
    return method, solver, warm
