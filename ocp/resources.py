"""The resource guard: what a run will need, estimated before anything is built, and refused when it cannot fit.

What is estimated
-----------------
* **The NLP.**  IPOPT with MUMPS stores the factor of the KKT matrix, whose fill is about a dense block
  per interval, ``(d n_x)^2`` numbers for collocation (``(2 n_x)^2`` for multiple shooting), since the
  pairwise forces couple every agent at every point.  The constant is fitted to the peak memory of the
  scale study (results/scaling.json, N = 4 ... 64) and of fig7 at K = 5000 and 20000, and errs on the
  high side.
* **The warm start's rollouts.**  The constant-control and off-bang-off fits (and the starts of a
  multi-start, and the barycenter's) roll the model out by fixed-step RK4, 25 steps per time unit of
  the longest final time (``ocp.warmstart``), and differentiate through the rollout: about
  :data:`_ROLLOUT_BYTES` per state entry and step (measured on fig7 with t_f = 1000 and 4000).  A feedback
  warm start simulates 100 rows per time unit.  The rollout's steps are also capped
  (:data:`MAX_ROLLOUT_STEPS`): beyond it the fit takes hours, whatever the memory.
* **A simulation's rows** (``--samples``): the states and controls of every row, their copies and the
  CSV's text.
* **A sweep's points** (:func:`check_points`): each point's problem file and record, held while the
  sweep runs.

Against what
------------
The memory this process may still use: the least of the machine's available memory
(``MemAvailable``) and the room left under the cgroup's limit (``memory.max``: a container's) -- or a
stated limit (``memory_limit_gb``, ``--memory-limit``) in their place; and, whatever is stated, the
address space of ``RLIMIT_AS`` (``ulimit -v``: a solve maps several hundred MB of libraries and
buffers beyond what it keeps resident, :data:`_MAPPED`, and reserves more than it touches,
:data:`_VIRTUAL`) and the largest allocation the kernel grants (``vm.overcommit_memory``), which are
not preferences but walls: past them IPOPT's allocations fail (``Insufficient_Memory`` after minutes
of building, or a retry that never ends).
"""

from __future__ import annotations

import os

from .errors import ParameterError
from .methods import MAX_GRADING, MAX_SUBSTEPS

__all__ = ["estimate", "check_resources", "check_simulation", "check_points", "available_bytes", "memory_room", "rollout_steps",
           "check_fit", "longest_time", "alive", "ResourceError", "SizeError", "MAX_ROLLOUT_STEPS"]

_BASE = 100e6  # the process itself: Python, numpy, casadi, IPOPT (a small solve: 80 to 130 MB resident)
# Peak bytes per stored double of the per-interval dense blocks, for the narrowest block (fig7: d n_x = 24; at K = 20000,
# 2.0 GB), and how it falls as the blocks widen (MUMPS's fronts fill less than a dense block): 18 at d n_x = 144, 13 at
# 816 (4 x 64), fitted with a tenth to spare (module docstring).
_FILL = 23.0
_FILL_WIDTH, _FILL_FALL = 24, 0.12
# The warm start's RK4 steps per time unit: ocp.warmstart's _STEPS_PER_TIME (the fits are tuned with it).
_STEPS_PER_TIME = 25
# Peak bytes per state entry and RK4 step of a warm start's fit: its rollout's values and their derivatives.
_ROLLOUT_BYTES = 500.0
# Rows per time unit of a feedback warm start's simulation (ocp.warmstart.FeedbackWarmStart).
_FEEDBACK_ROWS_PER_TIME = 100
# Bytes per number of a simulation's row: the trajectory's arrays and their copies, and the CSV's text.
_ROW_BYTES = 64.0
# Address space a small solve maps in all (fig7: 526 MB, 78 MB of it resident): Python, casadi's, IPOPT's and MUMPS's
# libraries, OpenBLAS's buffers, thread stacks.  Under ulimit -v below it IPOPT's first allocation fails and it retries forever.
_MAPPED = 560e6
# Address space per byte of a solve's own resident memory: MUMPS reserves its workspace at once and touches a part of it
# (fig7 with K = 5000: 1.24 GB mapped beyond the 0.53 GB of a small solve, for 0.47 GB resident beyond its 0.08; with
# K = 20000: 5.4 GB for 1.9 GB).
_VIRTUAL = 2.9
# The most RK4 steps a warm start may roll out (t_f <= 40,000 at 25 a time unit): the fit's time grows with them.
MAX_ROLLOUT_STEPS = 1_000_000


class ResourceError(ParameterError):
    """A problem too large for the memory it may use: the message names the estimate and how to raise the limit
    (``SolverOptions.memory_limit_gb``, the parameter it names)."""

    def __init__(self, message: str):
        super().__init__("SolverOptions", "memory_limit_gb", message)


class SizeError(ValueError):
    """A run beyond a stated cap (a warm start's rollout longer than :data:`MAX_ROLLOUT_STEPS`): the message names the
    cap and what to change."""


def longest_time(problem) -> float:
    """The longest final time the problem may take (its fixed t_f, the upper bound of a free one, all phases' durations)."""
    horizon = getattr(problem, "horizon", None)
    if horizon is not None:
        return float(horizon.bounds[1] if horizon.free else horizon.final_time)
    bounds = getattr(problem, "duration_bounds", None)
    if bounds is not None:
        return float(bounds[1]) * int(getattr(problem, "phases", 1))
    return 0.0


# The warm starts that fit by rolling the model out (a multi-start's default starts do; the barycenter's reduced problem).
_ROLLING = ("constant", "off-bang-off", "multi-start", "barycenter", "off-bang-off-chain", None)


def rollout_steps(problem, warm_start=None) -> int:
    """The RK4 steps of the warm start's longest rollout (0 when it rolls nothing out: a solution, piecewise, none)."""
    kind = getattr(warm_start, "kind", None)
    if kind not in _ROLLING:
        return 0
    return int(max(50, _STEPS_PER_TIME * longest_time(problem)))


def _warm_start_bytes(problem, warm_start) -> float:
    kind = getattr(warm_start, "kind", None)
    nx = problem.model.n_states
    if kind == "feedback":
        rows = _FEEDBACK_ROWS_PER_TIME * longest_time(problem) + 1
        return rows * (nx + 2 * problem.model.n_drivers + 1) * _ROW_BYTES
    if kind == "barycenter" and problem.model.n_evaders > 1:
        nx = 4 * (problem.model.n_drivers + max(1, int(getattr(warm_start, "representatives", 1))))  # its reduced problem's
    return rollout_steps(problem, warm_start) * nx * _ROLLOUT_BYTES


def estimate(problem, method, warm_start=None) -> dict:
    """``{"n_variables", "bytes", "nlp_bytes", "warm_start_bytes", "rollout_steps"}``: the NLP's size and the peak memory of
    its solve (the larger of the NLP's and the warm start's fit), before anything is built."""
    nx, M = problem.model.n_states, problem.model.n_drivers
    K = int(method.intervals) * int(getattr(problem, "n_phases", 1))
    if method.name == "single-shooting":
        # Only the controls are unknowns; the reverse sweep keeps the rollout's states at every RK4 stage
        # (about 10 vectors of n_x per substep), and the L-BFGS memory its pairs.
        n_variables = 2 * M * K
        substeps = MAX_SUBSTEPS if getattr(method, "refine", False) else int(method.substeps)  # the refinement may go as far
        stages = (K + MAX_GRADING) * (substeps + 1) * 10
        nlp = _BASE + 8.0 * (stages * nx + 2 * int(method.memory) * n_variables)
    else:
        if method.name == "collocation":
            d = int(method.degree)
            rows = nx // 2 if method.form == "second-order" else nx
            n_variables = nx * (K + 1) + rows * d * K + 2 * M * K + 1
            width = d * nx
        else:
            n_variables = nx * (K + 1) + 2 * M * K + 1
            width = 2 * nx
        nlp = _BASE + _FILL * (_FILL_WIDTH / max(width, _FILL_WIDTH)) ** _FILL_FALL * 8.0 * K * width**2
    warm = _BASE + _warm_start_bytes(problem, warm_start) if warm_start is not None else 0.0
    return {"n_variables": int(n_variables), "bytes": float(max(nlp, warm)), "nlp_bytes": float(nlp), "warm_start_bytes": float(warm),
            "rollout_steps": rollout_steps(problem, warm_start) if warm_start is not None else 0}


# --------------------------------------------------------------------------- what this process may use


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists (another user's counts): a scratch file named with a live pid may be in use, one
    named with a dead pid is a leftover (ocp.blas's builds in progress, problems.app.scratch's files)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True



def _meminfo(key: str) -> float | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_bytes() -> float | None:
    """The memory this machine has free now (Linux ``MemAvailable``), or None where it cannot tell."""
    free = _meminfo("MemAvailable")
    if free is not None:
        return free
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _read_number(path: str) -> float | None:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    if not text or text == "max":
        return None
    try:
        return float(text)
    except ValueError:
        return None


def cgroup_room() -> tuple[float, float] | None:
    """``(limit, room)`` of the tightest memory limit of this process's cgroups (v2 ``memory.max`` up the hierarchy, or
    v1 ``memory.limit_in_bytes``), or None when there is none."""
    found = []
    try:
        with open("/proc/self/cgroup") as fh:
            lines = fh.read().splitlines()
    except OSError:
        lines = []
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        hierarchy, controllers, path = parts
        if hierarchy == "0" and controllers == "":  # v2: the limit of this cgroup and of every parent
            rel = path.strip("/")
            while True:
                base = os.path.join("/sys/fs/cgroup", rel)
                limit, used = _read_number(os.path.join(base, "memory.max")), _read_number(os.path.join(base, "memory.current"))
                if limit is not None:
                    found.append((limit, limit - (used or 0.0)))
                if not rel:
                    break
                rel = os.path.dirname(rel)
        elif "memory" in controllers.split(","):  # v1
            base = "/sys/fs/cgroup/memory"
            limit = _read_number(os.path.join(base, path.lstrip("/"), "memory.limit_in_bytes")) or _read_number(os.path.join(base, "memory.limit_in_bytes"))
            used = _read_number(os.path.join(base, path.lstrip("/"), "memory.usage_in_bytes")) or _read_number(os.path.join(base, "memory.usage_in_bytes"))
            if limit is not None and limit < 2**60:  # v1 writes "no limit" as a huge number
                found.append((limit, limit - (used or 0.0)))
    return min(found, key=lambda f: f[1]) if found else None


def address_limit() -> float | None:
    """``RLIMIT_AS`` (``ulimit -v``) in bytes: the address space this process may map, or None when unlimited."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    return float(soft)


def allocation_limit() -> tuple[float, str] | None:
    """The largest allocation the kernel grants (``vm.overcommit_memory``): heuristic (0), about the memory and swap
    there are; strict (2), what is left of the commit limit; always (1): None."""
    try:
        with open("/proc/sys/vm/overcommit_memory") as fh:
            mode = int(fh.read().strip())
    except (OSError, ValueError):
        return None
    if mode == 0:
        total, swap = _meminfo("MemTotal"), _meminfo("SwapTotal") or 0.0
        return None if total is None else (total + swap, f"the {(total + swap) / 1e9:.1f} GB of memory and swap the kernel "
                                                          "grants one allocation (vm.overcommit_memory = 0)")
    if mode == 2:
        limit, used = _meminfo("CommitLimit"), _meminfo("Committed_AS") or 0.0
        return None if limit is None else (limit - used, f"the {(limit - used) / 1e9:.1f} GB left of the kernel's commit limit "
                                                         "(vm.overcommit_memory = 2)")
    return None


def memory_room(limit_gb: float | None = None) -> list:
    """The limits a run must fit in, each ``(bytes, what that is in words, what it bounds)``, where what it bounds is
    ``"resident"`` (the stated limit, or the machine's free memory and the cgroup's room), ``"address"`` (RLIMIT_AS: the
    whole process's address space) or ``"allocation"`` (the largest allocation the kernel grants)."""
    rooms = []
    if limit_gb is not None:
        rooms.append((float(limit_gb) * 1e9, f"the limit of {float(limit_gb):g} GB", "resident"))
    else:
        free = available_bytes()
        if free is not None:
            rooms.append((0.9 * free, f"90 % of the {free / 1e9:.1f} GB this machine has free", "resident"))
        cgroup = cgroup_room()
        if cgroup is not None:
            room = max(cgroup[1], 0.0)
            rooms.append((0.9 * room, f"90 % of the {room / 1e9:.2f} GB left under this process's cgroup limit of "
                                      f"{cgroup[0] / 1e9:.2f} GB (memory.max)", "resident"))
    address = address_limit()
    if address is not None:
        rooms.append((address, f"the address space of ulimit -v {int(address // 1024)} ({address / 1e9:.2f} GB; a solve maps "
                               f"about {_MAPPED / 1e9:.2f} GB of libraries and buffers before its own)", "address"))
    allocation = allocation_limit()
    if allocation is not None:
        rooms.append((*allocation, "allocation"))
    return rooms


def _too_large(need: float, limit_gb) -> tuple[str, str, float] | None:
    """The first limit a run of ``need`` bytes (its peak resident memory) exceeds, ``(in words, what it bounds, the bytes it
    wants of it)``, or None.  Its address space
    is what it maps (:data:`_MAPPED`) and its own memory reserved :data:`_VIRTUAL` times over (MUMPS reserves its
    workspace at once, and touches a part of it)."""
    own = max(need - _BASE, 0.0)
    for room, words, bounds in memory_room(limit_gb):
        wanted = {"resident": need, "address": _MAPPED + _VIRTUAL * own, "allocation": _VIRTUAL * own}[bounds]
        if wanted > room:
            return words, bounds, wanted
    return None


# What to do about each limit, after "use less of it".
_RAISE = {"resident": ", or raise the memory limit (memory_limit_gb)", "address": ", or raise the address-space limit (ulimit -v)",
          "allocation": ""}


def _refuse(what: str, fewer: str, where) -> ValueError:
    """The error for a run of ``what`` beyond ``where`` (:func:`_too_large`): a stated or free-memory limit is the user's to
    raise (:class:`ResourceError`, which names memory_limit_gb); the walls are not (:class:`SizeError`)."""
    words, bounds, wanted = where
    reserves = "" if bounds == "resident" else f" and reserves about {wanted / 1e9:.1f} GB of address space"
    message = f"{what}{reserves}, more than {words}; {fewer}{_RAISE[bounds]}"
    return ResourceError(message) if bounds == "resident" else SizeError(message)


def check_resources(problem, method, limit_gb: float | None = None, warm_start=None) -> dict:
    """Refuse (:class:`ResourceError`) a solve whose estimate exceeds ``limit_gb`` (default: 90 % of the free memory, and the
    cgroup's room) or the address space left (``ulimit -v``); :class:`SizeError` a warm start beyond
    :data:`MAX_ROLLOUT_STEPS`.  ``warm_start``: the solve's, whose fit is estimated too (None: the NLP alone)."""
    est = estimate(problem, method, warm_start)
    _check_steps(est["rollout_steps"], longest_time(problem), f"the {getattr(warm_start, 'kind', '')} warm start")
    where = _too_large(est["bytes"], limit_gb)
    if where is not None:
        what = (f"{est['n_variables']:,} NLP variables: {problem.model.n_drivers} drivers, {problem.model.n_evaders} evaders, "
                f"K = {int(method.intervals)}")
        if est["warm_start_bytes"] > est["nlp_bytes"]:
            what = (f"its {warm_start.kind} warm start rolls {problem.model.n_states} states out over {est['rollout_steps']:,} steps "
                    f"up to t = {longest_time(problem):g}")
        raise _refuse(f"this problem needs about {est['bytes'] / 1e9:.1f} GB ({what})", "use fewer intervals or evaders or a shorter horizon", where)
    return est


def _check_steps(steps: int, longest: float, what: str) -> None:
    if steps > MAX_ROLLOUT_STEPS:
        raise SizeError(f"{what} would roll the model out over t = {longest:g} in {steps:,} RK4 steps "
                        f"({_STEPS_PER_TIME} per time unit), more than the cap of {MAX_ROLLOUT_STEPS:,} (t_f <= "
                        f"{MAX_ROLLOUT_STEPS // _STEPS_PER_TIME:,}); give a shorter final time (or upper bound), or a warm start "
                        'that rolls nothing out ([warm_start] kind = "piecewise" or "solution")')


def check_fit(model, longest_time: float, limit_gb: float | None = None, what: str = "the fit") -> float:
    """Refuse a fit of constant or off-bang-off controls (the paper's fmincon fits, ``ocp.warmstart``) over final times up to
    ``longest_time`` that would exceed :data:`MAX_ROLLOUT_STEPS` or the memory; return its estimate (bytes)."""
    steps = int(max(50, _STEPS_PER_TIME * float(longest_time)))
    _check_steps(steps, float(longest_time), what)
    need = _BASE + steps * model.n_states * _ROLLOUT_BYTES
    where = _too_large(need, limit_gb)
    if where is not None:
        raise _refuse(f"{what} needs about {need / 1e9:.1f} GB (it rolls {model.n_states} states out over {steps:,} steps up to "
                      f"t = {float(longest_time):g})", "give a shorter final time", where)
    return need


def simulation_bytes(model, samples: int) -> float:
    """Peak memory of a simulation written at ``samples`` rows (beside the solver's own)."""
    return _BASE + float(samples) * (model.n_states + 2 * model.n_drivers + 1) * _ROW_BYTES


def check_simulation(model, samples: int, limit_gb: float | None = None) -> float:
    """Refuse (:class:`ResourceError`) a simulation whose ``samples`` rows would not fit; return the estimate (bytes)."""
    need = simulation_bytes(model, samples)
    where = _too_large(need, limit_gb)
    if where is not None:
        raise _refuse(f"this simulation needs about {need / 1e9:.1f} GB ({int(samples):,} rows of {model.n_states} states: "
                      f"{model.n_drivers} drivers, {model.n_evaders} evaders)", "give fewer rows (--samples)", where)
    return need


def check_points(points: int, bytes_per_point: float, limit_gb: float | None = None) -> float:
    """Refuse (:class:`ResourceError`) a sweep whose ``points`` (each ``bytes_per_point`` while held) would not fit."""
    need = _BASE + float(points) * float(bytes_per_point)
    where = _too_large(need, limit_gb)
    if where is not None:
        raise _refuse(f"this sweep needs about {need / 1e9:.1f} GB to hold its {int(points):,} points ({bytes_per_point / 1e3:.0f} kB each)",
                      "give fewer values on its axes", where)
    return need
