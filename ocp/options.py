"""IPOPT settings: :class:`SolverOptions` and the ``nlpsol`` options gbr builds from them.

Mechanism only: what a setting means to ``nlpsol``, and the MUMPS settings that depend on
the size of the NLP alone.  Settings that depend on the kind of problem are
:mod:`ocp.tuning`'s; the measurements behind both are in results/tuning.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError

__all__ = ["SolverOptions", "VERIFY_TOLERANCE", "METIS_ABOVE", "MUMPS_DEFAULTS", "mumps_ordering", "nlpsol_options", "check_ipopt_options", "IpoptOptionError"]


# A solve is verified when one re-simulation of its controls from x0 stays this close to it (ocp.evaluation).
VERIFY_TOLERANCE = 1e-3

@dataclass(frozen=True)
class SolverOptions:
    """IPOPT settings, and how the NLP's derivatives are evaluated.

    Parameters
    ----------
    max_iter : int
    tol : float
    options : dict
        Passed to IPOPT as they are (``{"mu_strategy": "adaptive"}``, ...); keys
        without a prefix get ``ipopt.``; keys with one (``"print_time"``,
        ``"ipopt.xyz"``) go to ``nlpsol`` as they are.  They override gbr's own
        defaults (:func:`mumps_ordering`, :data:`MUMPS_DEFAULTS`, :func:`ocp.tuning.problem_defaults`).
    verbose : bool
        Print IPOPT's iteration log.
    expand : bool
        Expand the NLP's MX graph to SX (only with ``derivatives="casadi"``).
        Off by default: the per-interval functions are already SX, and
        expanding the mapped graph costs seconds of construction for a small
        gain per evaluation.
    hessian : {"exact", "limited-memory"}
        The exact Hessian of the Lagrangian, or IPOPT's L-BFGS approximation.
    derivatives : {"structured", "casadi"}
        "structured" (default): differentiate one interval symbolically and
        assemble the NLP's Jacobian and Hessian from the mapped copies
        (:func:`ocp.derivatives.nlp_derivatives`); "casadi": CasADi's AD on the
        whole NLP graph (much slower for herds).
    parallel : int
        Threads for the per-interval derivative evaluations (structured only).
    jit : bool
        JIT-compile the per-interval derivative functions with the system C
        compiler (structured only; ignored, with a warning, without a compiler).
    memory_limit_gb : float or None
        The resource guard's limit (:func:`ocp.resources.check_resources`): a solve estimated to
        need more is refused before anything is built.  None: 90 % of the machine's free memory.
    verify_tolerance : float
        A converged solve is ``verified`` when the CVODES re-simulation of its controls stays
        within this distance of its states (``verification.max_position_error``).
    time_limit : float or None
        IPOPT's wall-clock limit in seconds (its ``max_wall_time``); None: no limit.  A solve that
        reaches it ends with IPOPT's ``Maximum_WallTime_Exceeded`` (not converged).
    """

    max_iter: int = 3000
    tol: float = 1e-8
    options: dict = field(default_factory=dict)
    verbose: bool = False
    expand: bool = False
    hessian: str = "exact"
    derivatives: str = "structured"
    parallel: int = 1
    jit: bool = False
    memory_limit_gb: float | None = None
    verify_tolerance: float = VERIFY_TOLERANCE
    time_limit: float | None = None

    def __post_init__(self):
        def bad(name, text):
            raise ParameterError("SolverOptions", name, f"{name} = {getattr(self, name)!r} {text}")

        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 0:
            bad("max_iter", "must be an integer >= 0")
        if not (np.isfinite(self.tol) and self.tol > 0):
            bad("tol", "must be > 0")
        if self.hessian not in ("exact", "limited-memory"):
            bad("hessian", "is unknown: use 'exact' or 'limited-memory'")
        if self.derivatives not in ("structured", "casadi"):
            bad("derivatives", "is unknown: use 'structured' or 'casadi'")
        if int(self.parallel) < 1:
            bad("parallel", "must be >= 1 (threads)")
        if self.memory_limit_gb is not None and not (np.isfinite(self.memory_limit_gb) and self.memory_limit_gb > 0):
            bad("memory_limit_gb", "must be a number of gigabytes > 0")
        if not (np.isfinite(self.verify_tolerance) and self.verify_tolerance > 0):
            bad("verify_tolerance", "must be a distance > 0")
        if self.time_limit is not None and not (isinstance(self.time_limit, (int, float)) and not isinstance(self.time_limit, bool)
                                                and np.isfinite(self.time_limit) and self.time_limit > 0):
            bad("time_limit", "must be a number of seconds > 0, or None (no limit)")

    def describe(self) -> dict:
        return {"hessian": self.hessian, "derivatives": self.derivatives, "parallel": int(self.parallel), "jit": bool(self.jit),
                "max_iter": int(self.max_iter), "tol": float(self.tol), "options": dict(self.options),
                "memory_limit_gb": self.memory_limit_gb, "verify_tolerance": float(self.verify_tolerance), "time_limit": self.time_limit}

    def own_options(self) -> dict:
        """The ``nlpsol`` options of these settings alone (no gbr defaults); ``options`` win over the fields."""
        opts = {
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": float(self.tol),
            "ipopt.print_level": 5 if self.verbose else 0,
            "ipopt.sb": "yes",
            "print_time": bool(self.verbose),
            "expand": bool(self.expand) and self.derivatives == "casadi",
        }
        if self.hessian == "limited-memory":
            opts["ipopt.hessian_approximation"] = "limited-memory"
        if self.time_limit is not None:
            opts["ipopt.max_wall_time"] = float(self.time_limit)
        for key, value in self.options.items():
            opts[key if "." in key or key in _NLPSOL_KEYS else f"ipopt.{key}"] = value
        return opts


# Options of nlpsol itself (not IPOPT's) that may be given without a prefix.
_NLPSOL_KEYS = {"print_time", "expand", "record_time", "error_on_fail", "verbose_init", "bound_consistency", "calc_lam_x", "calc_lam_p"}

# Above this many variables MUMPS orders the KKT matrix by METIS (nested dissection): on the
# banded, block-dense KKT systems of large transcriptions its automatic choice is far slower,
# on small ones METIS is (results/tuning.md).
METIS_ABOVE = 6000

# No MUMPS scaling: on these transcriptions its MC64 scaling, recomputed at every
# factorisation, makes IPOPT's steps worse rather than better (results/tuning.md).
MUMPS_DEFAULTS = {"mumps_permuting_scaling": 0, "mumps_scaling": 0}


def mumps_ordering(n_variables: int) -> int:
    """MUMPS ``pivot_order``: 5 (METIS) above :data:`METIS_ABOVE` variables, else 7 (MUMPS's automatic choice)."""
    return 5 if n_variables > METIS_ABOVE else 7


def nlpsol_options(solver: SolverOptions, n_variables: int | None = None, defaults: dict | None = None) -> tuple[dict, dict]:
    """The one route by which IPOPT's options are assembled: ``(nlpsol options, the IPOPT options gbr added)``.

    ``solver``'s own settings first (:meth:`SolverOptions.own_options`, its ``options`` winning), then gbr's
    defaults where they give none: for a transcription (``n_variables`` given) the MUMPS ordering by size and
    :data:`MUMPS_DEFAULTS`, then ``defaults`` (IPOPT names without a prefix: the problem kind's,
    :func:`ocp.tuning.problem_defaults`, or a caller's own, such as an MPC step's small barrier)."""
    opts = solver.own_options()
    layered = {} if n_variables is None else {"mumps_pivot_order": mumps_ordering(int(n_variables)), **MUMPS_DEFAULTS}
    layered.update(defaults or {})
    added = {key: value for key, value in layered.items() if f"ipopt.{key}" not in opts}
    opts.update({f"ipopt.{key}": value for key, value in added.items()})
    return opts, added


# --------------------------------------------------------------------------- checking IPOPT's options


class IpoptOptionError(ValueError):
    """An IPOPT option that IPOPT would refuse: its name (``key``) and a one-line message with the fix."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


def check_ipopt_options(options: dict) -> None:
    """Check each IPOPT option's name, type and value against IPOPT itself, before anything is built.

    Raises :class:`IpoptOptionError` naming the first bad option: an unknown name (with IPOPT's
    closest names), a value of the wrong type (an integer option given 2.5 or "lots"), or one
    IPOPT refuses (out of its range, not one of its settings).  Keys with a prefix other than
    ``ipopt.`` are nlpsol's own and are left to it.
    """
    for key, value in options.items():
        name = key[len("ipopt."):] if key.startswith("ipopt.") else key
        if "." in name or name in _NLPSOL_KEYS:
            continue
        kind = _ipopt_type(name)
        if kind is None:
            import difflib

            close = difflib.get_close_matches(name, _ipopt_option_names(), n=3, cutoff=0.6)
            hint = f"did you mean {', '.join(close)}?" if close else "see IPOPT's option list (ipopt.print_options_documentation)"
            raise IpoptOptionError(key, f"{key} is not an IPOPT option; {hint}")
        wanted = {"Integer": "an integer", "Number": "a number", "String": "a string"}[kind]
        ok = (isinstance(value, int) and not isinstance(value, bool) if kind == "Integer"
              else isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) if kind == "Number"
              else isinstance(value, str))
        if not ok:
            raise IpoptOptionError(key, f"{key} = {value!r}: IPOPT's {name} is {wanted} ({kind}); give {wanted}")
        if _try_options({name: value}) is not None:
            detail = _valid_values(_ipopt_printout({name: value}))
            raise IpoptOptionError(key, f"{key} = {value!r} is refused by IPOPT{': ' + detail if detail else ''}")


def _try_options(ipopt: dict) -> str | None:
    """Build a one-variable IPOPT solver with these options: casadi's error, or None when IPOPT takes them."""
    import casadi as ca

    x = ca.MX.sym("x")
    opts = {f"ipopt.{k}": v for k, v in ipopt.items()} | {"ipopt.sb": "yes", "ipopt.print_level": 0, "print_time": False}
    import os
    import sys

    # IPOPT prints an option's documentation on the C library's stdout: keep it off the user's.
    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        ca.nlpsol("gbr_option_check", "ipopt", {"x": x, "f": x**2}, opts)
    except RuntimeError as exc:
        return str(exc)
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
    return None


def _ipopt_printout(ipopt: dict) -> str:
    """What IPOPT prints when a solver is built with these options (its complaints, its documentation).

    In a child process: IPOPT prints on the C library's stdout, which this process may not own.
    """
    import subprocess
    import sys

    code = ("import casadi as ca\nx = ca.MX.sym('x')\n"
            f"opts = {{'ipopt.' + k: v for k, v in {ipopt!r}.items()}}\nopts.setdefault('ipopt.print_level', 0)\n"
            "try:\n    ca.nlpsol('gbr_option_check', 'ipopt', {'x': x, 'f': x**2}, opts)\nexcept RuntimeError:\n    pass\n")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


_TYPES: dict = {}


def _ipopt_type(name: str) -> str | None:
    """"Integer", "Number" or "String" for an IPOPT option, None for no such option (probed once per name).

    A string probe tells them apart: casadi refuses it for an integer or a number option
    (its type assertion names which), IPOPT prints a string option's documentation or takes it.
    """
    if name not in _TYPES:
        error = _try_options({name: "gbr-type-probe"})
        if error is None:
            kind = "String"
        elif "No such IPOPT option" in error:
            kind = None
        elif "is_int()" in error:
            kind = "Integer"
        elif "is_double()" in error:
            kind = "Number"
        else:
            kind = "String"
        _TYPES[name] = kind
    return _TYPES[name]


def _valid_values(printed: str) -> str:
    """IPOPT's own statement of what an option takes, from its complaint: a range or its settings."""
    lines = [line.strip() for line in printed.splitlines()]
    if "Valid Settings:" in lines:
        settings = []
        for line in lines[lines.index("Valid Settings:") + 1:]:
            if not line or line.startswith(("Default", "###")):
                break
            settings.append(line.split(" ")[0])
        return "use one of " + ", ".join(settings)
    ranges = [line for line in lines if "<" in line and "(" in line]
    return f"its range is {ranges[0]} (default in brackets)" if ranges else ""


_NAMES: list = []


def _ipopt_option_names() -> list[str]:
    """Every IPOPT option name, from IPOPT's own documentation printout (read once, only to suggest names)."""
    if not _NAMES:
        import re

        printed = _ipopt_printout({"print_options_documentation": "yes", "print_advanced_options": "yes", "print_level": 5})
        _NAMES.extend(sorted(set(re.findall(r"^([a-z][a-z0-9_]+)\s{2,}", printed, flags=re.M))))
    return _NAMES
