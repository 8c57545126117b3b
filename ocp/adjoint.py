"""The reduced-space objective and its exact gradient as compiled C: a discrete adjoint of the RK4 rollout.

Why
---
One objective + gradient of a herd's reduced problem is a few hundred million flops
(4 x 64: about 190 Mflop).  CasADi's generated code of the rollout's reverse mode runs them at about
0.5 GFLOP/s (sparse incidence products, ``casadi_sq`` through the PLT, transposes on every call);
written by hand as a discrete adjoint over structure-of-arrays states, with the pair loops
vectorised, the same arithmetic runs some 50 times faster (docs/large-herds.md has the measurements).

What
----
The discrete problem is :class:`ocp.rollout.Rollout`'s, to rounding: the pieces of the graded first
interval, then intervals 1 .. K-1, each by ``substeps`` RK4 steps; the stabilisation cost by the
same RK4 stages; guidance's terminal miss, running cost and price of time (t_f a variable: each piece
is a fixed fraction of t_f / K).  The C (:data:`ocp.adjoint_source.TEMPLATE`):

* the state as structure of arrays, ``[px | py | vx | vy]``, each block the M drivers, the N evaders
  and padding to a multiple of 8 (so that a block starts on a vector boundary);
* the pair loops of the right-hand side and of its transposed Jacobian-vector product: driver--driver
  and evader--evader pairs each once (both agents' forces from one kernel evaluation), driver--evader
  pairs by drivers, the inner loops over evaders written for the vectoriser;
* kernels as polynomials in ``s = 1/r^2`` (Horner, no square root or pow per pair) where
  :func:`ocp.pairs.inverse_square_polynomial` finds one, else the model's own symbolic kernel
  ``r^2 -> (k, dk/dr^2)`` printed as C from its CasADi expression graph (:func:`kernel_code`);
* the forward sweep stores x, k1, k2, k3 (and k4 when t_f is a variable) of every RK4 step; the
  reverse sweep rebuilds each stage's input from them and runs the adjoint of the step, stage by stage.

Compiled once per kernel set with the system C compiler (``gcc``, else ``cc``) with :data:`FLAGS`,
into the cache of :mod:`ocp.blas` (``$XDG_CACHE_HOME/gbr``, this user's own; else a private temporary
directory for the process), under a key of the source, the flags, the compiler and the machine; the
library is built in a directory of its own named with the process id and moved into place atomically,
and a later build removes what an interrupted one left behind.  Loaded by ctypes.

When it is not used
-------------------
No compiler, a failed build or a kernel the printer does not know: :func:`evaluator` returns the
CasADi evaluator instead and says why once per process (a ``RuntimeWarning``).  Importing this
module compiles nothing and writes nothing.
"""

from __future__ import annotations

import ctypes
import glob
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import replace

import casadi as ca
import numpy as np

from .adjoint_source import TEMPLATE
from .blas import _cache_dir
from .methods import EVALUATORS
from . import rollout
from .pairs import inverse_square_polynomial
from .rollout import Rollout, pieces
from .problem import GuidanceProblem, StabilizationProblem

__all__ = ["evaluator", "CompiledEvaluator", "CasadiEvaluator", "kernel_code", "source", "library", "timing", "FLAGS", "EVALUATORS", "EvaluatorError"]

# -O3 and -march=native vectorise the pair loops (AVX2 / AVX-512 where the machine has them); -ffast-math lets
# the compiler reorder the pair sums, without which they stay scalar; -fno-finite-math-only keeps NaN and Inf
# meaning what they mean (a rollout that blows up must say so).  docs/large-herds.md has each flag's measured effect.
FLAGS = ("-O3", "-march=native", "-ffast-math", "-fno-finite-math-only")
# The rest of the two commands that build the library (in the cache key with FLAGS): compiled with the flags, linked
# without them (see library()).
_COMPILE = ("-fPIC", "-c")
_LINK = ("-shared",)
_ABI = 1
_PAD = 8  # agents per vector block: 8 doubles, one AVX-512 register
# gbr_evaluate's modes (the C's enum).
_VALUE, _TAPE, _GRADIENT, _REVERSE = 0, 1, 2, 3
_KERNELS = ("f_d", "f_e", "psi_d", "psi_e")
_C_NAMES = {"f_d": "gbr_fd", "f_e": "gbr_fe", "psi_d": "gbr_psid", "psi_e": "gbr_psie"}
_LOADED: dict = {}
_SAID: set = set()


class EvaluatorError(RuntimeError):
    """The compiled evaluator cannot be had here (no compiler, a failed build, a kernel it cannot print)."""


# --------------------------------------------------------------------------- the C source


def _polynomial_code(name: str, c) -> str:
    """``k(r2)`` and ``dk/dr2`` of ``k = sum_p c_p s^p``, ``s = 1/r2``, by Horner (the order of :func:`ocp.reduced._kernel_of_r2`)."""
    c = [float(v) for v in c]
    nz = [p for p, v in enumerate(c) if v != 0.0]
    head = f"static inline double {name}(double r2, double* d)\n{{\n"
    if not nz:
        return head + "    (void)r2;\n    *d = 0.0;\n    return 0.0;\n}\n"
    top = max(nz)
    if top == 0:
        return head + f"    (void)r2;\n    *d = 0.0;\n    return {c[0]!r};\n}}\n"
    body = ["    const double s = 1.0 / r2;", f"    double v = {c[top]!r};"]
    for p in range(top - 1, -1, -1):
        body.append(f"    v = v * s + {c[p]!r};" if c[p] != 0.0 else "    v = v * s;")
    # dk/ds = sum_p p c_p s^(p-1); dk/dr2 = -s^2 dk/ds
    body.append(f"    double e = {top * c[top]!r};")
    for p in range(top - 1, 0, -1):
        body.append(f"    e = e * s + {p * c[p]!r};" if c[p] != 0.0 else "    e = e * s;")
    body += ["    *d = -s * s * e;", "    return v;"]
    return head + "\n".join(body) + "\n}\n"


_UNARY = {ca.OP_ASSIGN: "{0}", ca.OP_NEG: "(-{0})", ca.OP_EXP: "exp({0})", ca.OP_LOG: "log({0})", ca.OP_SQRT: "sqrt({0})",
          ca.OP_SQ: "({0} * {0})", ca.OP_TWICE: "(2.0 * {0})", ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})", ca.OP_TAN: "tan({0})",
          ca.OP_ASIN: "asin({0})", ca.OP_ACOS: "acos({0})", ca.OP_ATAN: "atan({0})", ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})",
          ca.OP_FABS: "fabs({0})", ca.OP_SIGN: "(({0} > 0.0) - ({0} < 0.0))", ca.OP_NOT: "(!{0})", ca.OP_ERF: "erf({0})",
          ca.OP_INV: "(1.0 / {0})", ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})", ca.OP_TANH: "tanh({0})", ca.OP_ASINH: "asinh({0})",
          ca.OP_ACOSH: "acosh({0})", ca.OP_ATANH: "atanh({0})", ca.OP_LOG1P: "log1p({0})", ca.OP_EXPM1: "expm1({0})"}
_BINARY = {ca.OP_ADD: "({0} + {1})", ca.OP_SUB: "({0} - {1})", ca.OP_MUL: "({0} * {1})", ca.OP_DIV: "({0} / {1})",
           ca.OP_POW: "pow({0}, {1})", ca.OP_CONSTPOW: "pow({0}, {1})", ca.OP_LT: "({0} < {1})", ca.OP_LE: "({0} <= {1})",
           ca.OP_EQ: "({0} == {1})", ca.OP_NE: "({0} != {1})", ca.OP_AND: "({0} && {1})", ca.OP_OR: "({0} || {1})",
           ca.OP_FMOD: "fmod({0}, {1})", ca.OP_COPYSIGN: "copysign({0}, {1})", ca.OP_IF_ELSE_ZERO: "({0} ? {1} : 0.0)",
           ca.OP_FMIN: "fmin({0}, {1})", ca.OP_FMAX: "fmax({0}, {1})", ca.OP_ATAN2: "atan2({0}, {1})", ca.OP_HYPOT: "hypot({0}, {1})"}


def _expression_code(name: str, kernel) -> str:
    """``r2 -> (kernel(sqrt(r2)), d/dr2)`` printed as C from the kernel's CasADi expression graph (SX)."""
    r2 = ca.SX.sym("r2")
    try:
        k = ca.SX(kernel(ca.sqrt(r2)))
    except Exception as exc:  # noqa: BLE001 - a kernel that is not a CasADi expression: the CasADi path cannot use it either
        raise EvaluatorError(f"its kernel {name} is not a CasADi expression ({exc})") from None
    if k.shape != (1, 1):
        raise EvaluatorError(f"its kernel {name} is not scalar")
    fun = ca.Function(name, [r2], [k, ca.jacobian(k, r2)])
    lines, outputs = [], ["0.0", "0.0"]
    for i in range(fun.n_instructions()):
        op, out, arg = fun.instruction_id(i), fun.instruction_output(i), fun.instruction_input(i)
        if op == ca.OP_INPUT:
            lines.append(f"    w{out[0]} = r2;")
        elif op == ca.OP_OUTPUT:
            outputs[out[0]] = f"w{arg[0]}"
            lines.append(f"    o{out[0]} = w{arg[0]};")
        elif op == ca.OP_CONST:
            value = float(fun.instruction_constant(i))
            if not np.isfinite(value):
                raise EvaluatorError(f"its kernel {name} has a constant {value}")
            lines.append(f"    w{out[0]} = {value!r};")
        elif op in _UNARY:
            lines.append(f"    w{out[0]} = {_UNARY[op].format(f'w{arg[0]}')};")
        elif op in _BINARY:
            lines.append(f"    w{out[0]} = {_BINARY[op].format(f'w{arg[0]}', f'w{arg[1]}')};")
        else:
            raise EvaluatorError(f"its kernel {name} uses an operation ({op}) the C printer does not know")
    work = ", ".join(f"w{j} = 0.0" for j in range(max(1, fun.sz_w())))
    return (f"static inline double {name}(double r2, double* d)\n{{\n    double {work};\n    double o0 = 0.0, o1 = 0.0;\n"
            + "\n".join(lines) + "\n    *d = o1;\n    return o0;\n}\n")


def kernel_code(model) -> str:
    """C of the model's four kernels, each ``static inline double gbr_xx(double r2, double* dk_dr2)``."""

    parts = []
    for kind in _KERNELS:
        kernel = getattr(model.kernels, kind)
        c = inverse_square_polynomial(kernel)
        parts.append(_polynomial_code(_C_NAMES[kind], c) if c is not None else _expression_code(_C_NAMES[kind], kernel))
    return "\n".join(parts)


def source(model) -> str:
    """The whole C source of the evaluator for ``model``'s kernels (the sizes, frictions and weights are run-time data)."""
    return f"/* gbr reduced-space evaluator: the RK4 rollout and its discrete adjoint */\n#define GBR_ABI {_ABI}\n#include <math.h>\n\n" \
           + kernel_code(model) + TEMPLATE


# --------------------------------------------------------------------------- building and loading


def _compiler() -> str | None:
    return next((c for c in ("gcc", "cc") if shutil.which(c)), None)


def _machine() -> str:
    """What -march=native compiles for: the architecture and the CPU's model and feature flags."""
    parts = [platform.machine(), platform.system()]
    try:
        with open("/proc/cpuinfo") as fh:
            seen = set()
            for line in fh:
                key = line.split(":", 1)[0].strip()
                if key in ("model name", "flags", "Features", "CPU part") and key not in seen:
                    seen.add(key)
                    parts.append(line.strip())
    except OSError:
        parts.append(platform.processor())
    return "\n".join(parts)


def _compiler_id(compiler: str) -> str:
    path = shutil.which(compiler) or compiler
    try:
        real = os.path.realpath(path)
        return f"{real}\0{os.stat(real).st_mtime_ns}"
    except OSError:
        return path


def _key(text: str, flags, compiler: str) -> str:
    digest = hashlib.sha256()
    for part in (text, "\0".join(flags), _compiler_id(compiler), _machine()):
        digest.update(part.encode())
        digest.update(b"\0\0")
    return digest.hexdigest()[:20]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_leftovers(directory: str) -> None:
    """Build directories of processes that died mid-build (a SIGKILL skips every ``finally``)."""
    for path in glob.glob(os.path.join(directory, "rollout-build-*")):
        try:
            pid = int(os.path.basename(path).split("-")[2])
        except (IndexError, ValueError):
            continue
        if pid != os.getpid() and not _alive(pid):
            shutil.rmtree(path, ignore_errors=True)


def library(model, flags=None, notify=None) -> str:
    """The path of the compiled evaluator for ``model``'s kernels, built now unless the cache has it.

    ``flags``: the compiler's (default :data:`FLAGS`).  Raises :class:`EvaluatorError` when it cannot be built
    (no compiler, the compiler failed).  ``notify(message)`` is called once, before a build (not for a cached library).
    """
    flags = tuple(FLAGS if flags is None else flags)
    text = source(model)
    compiler = _compiler()
    if compiler is None:
        raise EvaluatorError("no C compiler (gcc or cc) on the PATH")
    cache = _cache_dir()
    # No private cache: build into this process's own temporary directory (never a shared, guessable path).
    directory = cache or _private_dir()
    # Which build a new one replaces: this installation's (its directory: two checkouts keep a build each) for these kernels.
    kernels = hashlib.sha256(f"{os.path.dirname(os.path.abspath(__file__))}\0{kernel_code(model)}".encode()).hexdigest()[:10]
    path = os.path.join(directory, f"rollout-{kernels}-{_key(text, (*flags, *_COMPILE, '|', *_LINK), compiler)}.so")
    if os.path.exists(path):
        return path
    _remove_leftovers(directory)
    if notify is not None:
        notify(f"compiling the reduced-space evaluator once for these kernels, into {directory} (about a second)")
    build = tempfile.mkdtemp(prefix=f"rollout-build-{os.getpid()}-", dir=directory)
    try:
        c_file, o_file, part = (os.path.join(build, f"rollout.{ext}") for ext in ("c", "o", "so"))
        with open(c_file, "w") as fh:
            fh.write(text)
        try:
            # Compiled with the flags, linked without them: linked with -ffast-math, gcc adds crtfastmath.o, whose
            # constructor sets flush-to-zero and denormals-are-zero for the whole process when the library loads.
            subprocess.run([compiler, *flags, *_COMPILE, c_file, "-o", o_file], check=True, capture_output=True, timeout=300)
            subprocess.run([compiler, *_LINK, o_file, "-o", part, "-lm"], check=True, capture_output=True, timeout=300)
        except subprocess.CalledProcessError as exc:
            err = (exc.stderr or b"").decode(errors="replace").strip().splitlines()
            raise EvaluatorError(f"{compiler} failed: {err[-1] if err else exc.returncode}") from None
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise EvaluatorError(f"{compiler} did not run: {exc}") from None
        os.replace(part, path)  # atomic: a concurrent build or load sees all of one library or none
        for stale in glob.glob(os.path.join(directory, f"rollout-{kernels}-*.so")):
            if stale != path:  # this installation's build of these kernels for an older gbr, other flags, compiler or machine
                try:
                    os.remove(stale)
                except OSError:
                    pass
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return path


_PRIVATE: list = []


def _private_dir() -> str:
    if not _PRIVATE:
        import atexit

        _PRIVATE.append(tempfile.mkdtemp(prefix="gbr-rollout-"))
        atexit.register(shutil.rmtree, _PRIVATE[0], True)
    return _PRIVATE[0]


_P = ctypes.POINTER


def _load(path: str):
    if path not in _LOADED:
        lib = ctypes.CDLL(path)
        if lib.gbr_abi() != _ABI:
            raise EvaluatorError(f"{path} is not this version's evaluator")
        d, i = _P(ctypes.c_double), _P(ctypes.c_longlong)
        lib.gbr_evaluate.restype = ctypes.c_double
        lib.gbr_evaluate.argtypes = [i, d, d, d, d, i, d, ctypes.c_double, ctypes.c_int, d, d, d, d, d]
        lib.gbr_work_size.restype = ctypes.c_longlong
        lib.gbr_work_size.argtypes = [i, ctypes.c_int]
        _LOADED[path] = lib
    return _LOADED[path]


# --------------------------------------------------------------------------- the evaluators


class _Base:
    """What both evaluators share: the sizes, and the (2M, K) controls with t_f (guidance) or the fixed horizon."""

    def __init__(self, problem, intervals: int, substeps: int, grading: int):
        if not isinstance(problem, (StabilizationProblem, GuidanceProblem)):
            raise ValueError(f"the reduced-space evaluator takes stabilisation or guidance problems, not {problem.kind}")
        self.problem, self.intervals, self.substeps, self.grading = problem, int(intervals), int(substeps), int(grading)
        self.guidance = isinstance(problem, GuidanceProblem)
        self.shape = (2 * problem.model.n_drivers, self.intervals)

    def set_start(self, x0, final_time: float | None = None) -> None:
        """Roll out from ``x0`` from now on (and, a fixed horizon, over ``final_time``): an MPC step's measured state."""
        changes = {"x0": np.asarray(x0, float)} | ({} if final_time is None or self.guidance else {"final_time": float(final_time)})
        self.problem = replace(self.problem, **changes)
        self._restart()

    def _tf(self, tf) -> float:
        if self.guidance:
            if tf is None:
                raise ValueError("a guidance problem's evaluator needs t_f: give tf=...")
            return float(tf)
        return float(self.problem.final_time)


class CompiledEvaluator(_Base):
    """J, its gradient and the rollout's states from the compiled C (:func:`library`).

    ``value_grad(U, tf=None) -> (J, dJ/dU (2M, K), dJ/dt_f or None)``; ``rollout(U, tf=None) -> (states (K+1, n_x), terms (4,))``.
    """

    kind = "compiled"

    def __init__(self, problem, intervals: int, substeps: int, grading: int, lib):
        super().__init__(problem, intervals, substeps, grading)
        model = problem.model
        M, N = model.n_drivers, model.n_evaders
        A = M + N
        self.Ap = Ap = -(-A // _PAD) * _PAD
        frac, ctrl = pieces(intervals, grading)
        self._ip = np.array([M, N, Ap, frac.size, self.substeps, self.intervals, int(self.guidance), int(model.flocking and N > 1),
                             self.grading], dtype=np.int64)
        dp = np.zeros(9)
        dp[0:2] = problem.target
        dp[2] = 1.0 / N
        if not self.guidance:
            dp[3] = problem.delta_state / N
            dp[4] = problem.delta_state * problem.driver_factor / M
        else:
            dp[6] = problem.delta_time
        dp[5] = problem.running_weight / M
        dp[7], dp[8] = 1.0 / M, 1.0 / N
        self._dp = dp
        self._nu = np.zeros(Ap)
        self._nu[:A] = np.concatenate([model.driver_friction, model.evader_friction])
        self._x0 = self._soa(problem.x0)
        self._frac, self._ctrl = np.ascontiguousarray(frac, float), np.ascontiguousarray(ctrl, np.int64)
        self._lib = lib
        self._work = {}
        self._terms = np.zeros(4)
        self._nodes = np.zeros((self.intervals + 1, 4 * Ap))
        self._grad = np.zeros(self.shape[::-1])  # (K, 2M) in C order: column k of U at 2M k
        self._gtf = np.zeros(1)
        self._U = np.zeros(self.shape[::-1])
        self._taped = None  # (U, tf) of the tape in self._work[True], with its J
        self.A = A

    def _restart(self) -> None:
        self._x0 = self._soa(self.problem.x0)
        self._taped = None

    @staticmethod
    def _ptr(a, kind=ctypes.c_double):
        return a.ctypes.data_as(_P(kind))

    def _soa(self, x) -> np.ndarray:
        agents = np.asarray(x, float).reshape(self.problem.model.n_drivers + self.problem.model.n_evaders, 4)
        out = np.zeros((4, self.Ap))
        out[:, : agents.shape[0]] = agents.T
        return out.ravel()

    def _buffer(self, tape: bool) -> np.ndarray:
        if tape not in self._work:  # allocated on first use: a rollout-only evaluator never needs the tape
            self._work[tape] = np.zeros(int(self._lib.gbr_work_size(self._ptr(self._ip, ctypes.c_longlong), int(tape))))
        return self._work[tape]

    def _call(self, U, tf, mode: int, nodes: bool = False) -> float:
        d = self._ptr
        work = self._buffer(mode != _VALUE)
        return float(self._lib.gbr_evaluate(d(self._ip, ctypes.c_longlong), d(self._dp), d(self._nu), d(self._x0), d(self._frac),
                                            d(self._ctrl, ctypes.c_longlong), d(self._U), self._tf(tf), mode, d(self._terms),
                                            d(self._nodes) if nodes else None, d(self._grad) if mode >= _GRADIENT else None,
                                            d(self._gtf) if mode >= _GRADIENT else None, d(work)))

    def _set(self, U, tf) -> tuple:
        U = np.asarray(U, float)
        if U.shape != self.shape:
            raise ValueError(f"controls of shape {U.shape}: give (2 M, K) = {self.shape}")
        self._U[...] = U.T
        return U.copy(), self._tf(tf)

    def value(self, U, tf=None) -> float:
        """J; the forward sweep's tape is kept, so that :meth:`value_grad` at the same point runs only the reverse sweep."""
        key = self._set(U, tf)
        J = self._call(U, tf, _TAPE)
        self._taped = (key, J)
        return J

    def value_grad(self, U, tf=None):
        key = self._set(U, tf)
        if self._taped is not None and self._taped[0][1] == key[1] and np.array_equal(self._taped[0][0], key[0]):
            J = self._taped[1]
            self._call(U, tf, _REVERSE)
        else:
            J = self._call(U, tf, _GRADIENT)
            self._taped = (key, J)
        return J, self._grad.T.copy(), (float(self._gtf[0]) if self.guidance else None)

    def rollout(self, U, tf=None):
        self._set(U, tf)
        self._call(U, tf, _VALUE, nodes=True)
        A = self.A
        nodes = self._nodes.reshape(self.intervals + 1, 4, self.Ap)[:, :, :A]  # (K+1, component, agent)
        return np.ascontiguousarray(nodes.transpose(0, 2, 1)).reshape(self.intervals + 1, 4 * A), self._terms.copy()


class CasadiEvaluator(_Base):
    """The same three calls by CasADi: :class:`ocp.rollout.Rollout`'s reverse mode, optionally generated as C and compiled (-O2)."""

    kind = "casadi"

    def __init__(self, problem, intervals: int, substeps: int, grading: int, compiled: bool = False, gradient: bool = True):
        super().__init__(problem, intervals, substeps, grading)
        self._options = {"compiled": compiled, "gradient": gradient}
        self._restart()

    def _restart(self) -> None:
        """The rollout's functions for this problem's x0 (it is a constant of them): built again on a new start."""
        problem, compiled, gradient = self.problem, self._options["compiled"], self._options["gradient"]
        roll = Rollout(problem, self.intervals, self.substeps, self.grading)
        inputs = [roll.U] + ([roll.tf] if self.guidance else [])
        self._outputs = ca.Function("gbr_reduced_states", inputs, [roll.states, roll.terms])
        self._value_grad = None
        if gradient:  # (a rollout-only evaluator, for the refinement's estimates, skips the reverse mode's construction)
            grads = [ca.gradient(roll.total, v) for v in inputs]
            self._value_grad = rollout.compiled(ca.Function("gbr_reduced", inputs, [roll.total, *grads]), compiled)

    def _args(self, U, tf):
        return [np.asarray(U, float)] + ([self._tf(tf)] if self.guidance else [])

    def value(self, U, tf=None) -> float:
        terms = self.rollout(U, tf)[1]
        return float(terms[0] + terms[1] + terms[2])

    def value_grad(self, U, tf=None):
        if self._value_grad is None:
            raise ValueError("this evaluator was built for rollouts only (gradient=False)")
        out = self._value_grad(*self._args(U, tf))
        return float(out[0]), np.asarray(out[1], float), (float(out[2]) if self.guidance else None)

    def rollout(self, U, tf=None):
        X, T = self._outputs(*self._args(U, tf))
        return np.asarray(X, float).T.copy(), np.asarray(T, float).ravel()


def _say_once(message: str) -> None:
    if message not in _SAID:
        _SAID.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def evaluator(problem, intervals: int, substeps: int, grading: int, kind: str = "compiled", notify=None, casadi_compiled: bool = True):
    """The reduced-space evaluator of ``problem``: :class:`CompiledEvaluator` (``kind = "compiled"``), or
    :class:`CasadiEvaluator` when asked (``"casadi"``) or when the C cannot be had here (said once per process, a RuntimeWarning).

    ``casadi_compiled``: compile the CasADi path's generated C (-O2) where it is used.
    """
    if kind not in EVALUATORS:
        raise ValueError(f"evaluator = {kind!r}: use \"compiled\" (the C discrete adjoint) or \"casadi\" (CasADi's reverse mode)")
    if kind == "compiled":
        try:
            return CompiledEvaluator(problem, intervals, substeps, grading, _load(library(problem.model, notify=notify)))
        except (EvaluatorError, OSError) as exc:
            casadi_compiled = casadi_compiled and _compiler() is not None
            where = "" if casadi_compiled else " in its virtual machine"
            _say_once(f"single-shooting: the compiled evaluator is not available ({exc}); using CasADi's reverse mode{where} (slower)")
    return CasadiEvaluator(problem, intervals, substeps, grading, casadi_compiled)


def timing(problem, intervals: int, substeps: int, grading: int, kind: str = "compiled", repeats: int = 7, seed: int = 0) -> dict:
    """Seconds per objective + gradient (and per objective alone) of ``kind``'s evaluator: medians of ``repeats``
    calls, each at new random controls within the bounds (so that no call reuses another's tape), after one untimed call."""
    import time

    ev = evaluator(problem, intervals, substeps, grading, kind)
    rng = np.random.default_rng(seed)
    c, M, K = problem.controls, problem.model.n_drivers, int(intervals)
    tf = float(np.mean(problem.horizon.bounds)) if isinstance(problem, GuidanceProblem) and problem.horizon.free else None
    if isinstance(problem, GuidanceProblem) and not problem.horizon.free:
        tf = float(problem.horizon.final_time)

    def controls():
        return np.vstack([rng.uniform(*c.pursuit, (M, K)), rng.uniform(*c.circumvention, (M, K))])

    ev.value_grad(controls(), tf)
    both, alone = [], []
    for _ in range(int(repeats)):
        U = controls()
        t0 = time.perf_counter()
        ev.value_grad(U, tf)
        both.append(time.perf_counter() - t0)
        U = controls()
        t0 = time.perf_counter()
        ev.value(U, tf)
        alone.append(time.perf_counter() - t0)
    return {"evaluator": ev.kind, "value_grad_s": float(np.median(both)), "value_s": float(np.median(alone)), "repeats": int(repeats)}
