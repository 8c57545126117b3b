"""Problem files: the validated problem (:class:`ProblemSpec`) and the objects it builds.

The README's "Problem files" section is the reference of the format (every table,
key and default).  :func:`validate` turns a document (nested dicts) into a
:class:`ProblemSpec`, checked by :mod:`problems.schema`; :mod:`problems.tomlfile`
reads and writes the TOML text.  The builders (``spec.model()``, ``spec.problem()``,
``spec.method()``, ``spec.warm_start()``, ``spec.solver()``, ``spec.schedule()``) turn
the validated tables into the objects of :mod:`models` and :mod:`ocp`.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import defaults
from .checks import Invalid, ProblemFileError, integer
from .herd import evader_positions
from .schema import TABLES, check_document, check_method, table_keys

__all__ = ["ProblemSpec", "validate", "parameter_key", "PARAMETER_TABLES"]

# Which table of the file each builder's class fills: ocp and models name their parameters (ocp.errors.ParameterError's
# owner and parameter), the file names keys, and a parameter's key is "table.parameter" unless PARAMETER_KEYS says otherwise.
PARAMETER_TABLES = {
    "HerdingModel": "model", "Plant": "plant", "Horizon": "horizon", "ControlBounds": "controls",
    "GuidanceProblem": "objective", "StabilizationProblem": "objective", "WaypointsProblem": "objective",
    "DirectCollocation": "method", "MultipleShooting": "method", "SingleShooting": "method", "SolverOptions": "solver", "MPCOptions": "mpc",
    "ConstantWarmStart": "warm_start", "OffBangOffWarmStart": "warm_start", "PiecewiseWarmStart": "warm_start",
    "FeedbackWarmStart": "warm_start", "SolutionWarmStart": "warm_start", "BarycenterWarmStart": "warm_start",
    "MultiStartWarmStart": "warm_start", "WorldContinuation": "warm_start", "RouteWarmStart": "warm_start", "ConstantSchedule": "schedule", "OffBangOffSchedule": "schedule",
    "PiecewiseSchedule": "schedule", "HerdingFeedback": "schedule",
    # [world] reports its own keys (world.obstacles[i]...), checked before the objects are built
    **dict.fromkeys(("World", "Obstacle", "Circle", "Polygon", "Fence", "Pen", "PathConstraint", "TerminalConstraint", "RunningCost",
                     "TerminalCost"), "world"),
}
PARAMETER_KEYS = {
    ("HerdingModel", "driver_friction"): "model.friction", ("HerdingModel", "evader_friction"): "model.friction",
    ("Plant", "driver_friction"): "plant.friction", ("Plant", "evader_friction"): "plant.friction",
    ("StabilizationProblem", "final_time"): "horizon.final_time", ("GuidanceProblem", "horizon"): "horizon",
    ("GuidanceProblem", "controls"): "controls", ("StabilizationProblem", "controls"): "controls", ("WaypointsProblem", "controls"): "controls",
    ("HerdingFeedback", "target"): "objective.target", ("HerdingFeedback", "kappa_p"): "controls.pursuit",
    ("MultiStartWarmStart", "max_wall_time"): "warm_start.time_limit",
}


def parameter_key(owner: str, parameter: str) -> str | None:
    """The file's dotted key of the parameter ``parameter`` of the class ``owner`` (``("GuidanceProblem", "target")`` ->
    ``"objective.target"``), or None for a parameter no key of the file sets."""
    if (owner, parameter) in PARAMETER_KEYS:
        return PARAMETER_KEYS[(owner, parameter)]
    table = PARAMETER_TABLES.get(owner)
    return f"{table}.{parameter}" if table is not None and parameter in table_keys(table) else None


def file_error(exc: ValueError, table: str, source: str | None = None) -> ProblemFileError:
    """A builder's ValueError as the file's error, in the words of the file: a ParameterError (``owner``, ``parameter``) on
    its key (``"controls: controls.pursuit = [1.0, 0.0] is inverted ..."``, the parameter's name at the start of the message
    replaced by the key); any other on the builder's ``table`` (``"table: message"``)."""
    owner, parameter = getattr(exc, "owner", None), getattr(exc, "parameter", None)
    key = parameter_key(owner, parameter) if owner and parameter else None
    text = " ".join(str(exc).split())
    if key is None:
        return ProblemFileError(f"{table}: {text}", table, source)
    if text.startswith(parameter):
        text = key + text[len(parameter):]
    return ProblemFileError(f"{key.split('.')[0]}: {text}", key, source)


@dataclass(eq=True)
class ProblemSpec:
    """A validated problem file.

    Attributes
    ----------
    name : str
    tables : dict
        Table name -> dict of plain validated Python values (floats, ints, str,
        bool, lists; defaults filled in), or None for an absent optional table
        (``objective``, ``horizon``, ``warm_start``, ``schedule``, ``plant``, ``mpc``).  ``model``,
        ``controls``, ``method`` and ``solver`` are always present, with every key.
        ``spec["objective"]`` is ``spec.tables["objective"]``.  Treat them as
        read-only: the builders cache the model.
    description, figure : str or None
    source : str
        Where it was read from (not compared).
    base_dir : Path or None
        The problem file's folder: relative paths (``warm_start.path``) start there.
    warnings : list of str
        Non-fatal remarks (e.g. a warm start beyond the stability bound).
    """

    name: str
    tables: dict
    description: str | None = None
    figure: str | None = None
    source: str = field(default="<string>", compare=False)
    base_dir: Path | None = field(default=None, compare=False, repr=False)
    warnings: list = field(default_factory=list, compare=False, repr=False)
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __getitem__(self, table: str):
        return self.tables[table]

    # ------------------------------------------------------------------ what it is
    @property
    def kind(self) -> str:
        """What the file is for: "guidance", "stabilization", "waypoints", "simulation" or "feedback".

        With a ``[schedule]``: "feedback" for a feedback schedule, else "simulation"; otherwise ``objective.kind``.
        """
        schedule = self.tables["schedule"]
        if schedule is not None:
            return "feedback" if schedule["kind"] == "feedback" else "simulation"
        return self.tables["objective"]["kind"]

    @property
    def n_drivers(self) -> int:
        return len(self.tables["agents"]["drivers"])

    @property
    def n_evaders(self) -> int:
        ev = self.tables["agents"]["evaders"]
        return ev["count"] if isinstance(ev, dict) else len(ev)

    @property
    def size(self) -> str:
        """``"MxN"``: drivers by evaders."""
        return f"{self.n_drivers}x{self.n_evaders}"

    @property
    def target(self) -> np.ndarray | None:
        """``objective.target`` (the last waypoint for waypoints; None without an objective)."""
        obj = self.tables["objective"]
        if obj is None:
            return None
        return np.array(obj["target"] if "target" in obj else obj["waypoints"][-1], dtype=float)

    @property
    def waypoints(self) -> np.ndarray | None:
        """``objective.waypoints`` as an array (K, 2), or None."""
        obj = self.tables["objective"]
        return None if obj is None or "waypoints" not in obj else np.array(obj["waypoints"], dtype=float)

    @property
    def reach_tolerance(self) -> float:
        obj = self.tables["objective"]
        return defaults.objective("guidance")["reach_tolerance"] if obj is None else obj["reach_tolerance"]

    @property
    def bounds(self) -> tuple[float, float]:
        """``horizon.bounds`` on a free t_f, or their default (:class:`ocp.Horizon`'s) when the file gives none."""
        return tuple((self.tables["horizon"] or {}).get("bounds", defaults.horizon()["bounds"]))

    def to_dict(self) -> dict:
        """The document as nested plain values (a deep copy; absent tables left out)."""
        out = {"name": self.name}
        if self.description is not None:
            out["description"] = self.description
        if self.figure is not None:
            out["figure"] = self.figure
        for key in TABLES:
            if self.tables.get(key) is not None:
                out[key] = copy.deepcopy(self.tables[key])
        return out

    def _error(self, key, message):
        return ProblemFileError(message, key, self.source)

    @contextlib.contextmanager
    def _building(self, table: str):
        """A builder's ValueError reported on the file's key (:func:`file_error`); the file's own errors pass as they are."""
        try:
            yield
        except ProblemFileError:
            raise
        except ValueError as exc:
            raise file_error(exc, table, self.source) from None

    # ------------------------------------------------------------------ builders
    def model(self):
        """The :class:`models.HerdingModel` (built once per spec)."""
        if "model" not in self._cache:
            from models import HerdingModel, kernel_set

            m = self.tables["model"]
            fr = m["friction"]
            d_fr, e_fr = (fr["drivers"], fr["evaders"]) if isinstance(fr, dict) else (fr, fr)
            with self._building("model"):
                self._cache["model"] = HerdingModel(self.n_drivers, self.n_evaders, kernel_set(m["kernels"]), d_fr, e_fr, m["flocking"])
        return self._cache["model"]

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Initial positions: drivers (M, 2) and evaders (N, 2) (the uniform herd drawn as documented)."""
        return np.array(self.tables["agents"]["drivers"], dtype=float), evader_positions(self.tables["agents"])

    def initial_state(self) -> np.ndarray:
        """The initial state ``x0``, shape ``(4 (M + N),)``, in the layout of :mod:`models.herding`."""
        a = self.tables["agents"]
        dp, ep = self.positions()
        with self._building("agents"):
            return self.model().initial_state(dp, ep, a.get("driver_velocities"), a.get("evader_velocities"))

    def problem(self):
        """The :class:`ocp.GuidanceProblem`, :class:`ocp.StabilizationProblem` or :class:`ocp.WaypointsProblem` of ``[objective]``,
        with the constraints of ``[world]`` (:meth:`world`) among its terms."""
        problem = self._bare_problem()
        world = self.world()
        return problem if world is None else problem.with_terms(*world.terms())

    def _bare_problem(self):
        from ocp import ControlBounds, GuidanceProblem, Horizon, StabilizationProblem, WaypointsProblem

        obj = self.tables["objective"]
        if obj is None:
            raise self._error("objective", f"objective: this problem ({self.kind}) has no [objective], so no optimal control problem; add [objective]")
        c = self.tables["controls"]
        with self._building("controls"):
            controls = ControlBounds(tuple(c["pursuit"]), tuple(c["circumvention"]))
        model, x0 = self.model(), self.initial_state()
        h = self.tables["horizon"] or defaults.horizon()
        with self._building("objective"):
            if obj["kind"] == "waypoints":
                return WaypointsProblem(model, x0, self.waypoints, obj["delta_running"], obj["delta_time"], controls=controls,
                                        reach_tolerance=obj["reach_tolerance"], name=self.name)
            if obj["kind"] == "stabilization":
                return StabilizationProblem(model, x0, np.array(obj["target"]), h["final_time"], obj["delta_running"], obj["delta_state"],
                                            controls, obj["reach_tolerance"], self.name, obj["driver_terms"])
            with self._building("horizon"):
                horizon = Horizon(None if h["final_time"] == "free" else h["final_time"], tuple(h.get("bounds", defaults.horizon()["bounds"])))
            return GuidanceProblem(model, x0, np.array(obj["target"]), obj["delta_running"], obj["delta_time"], horizon, controls,
                                   obj["reach_tolerance"], self.name, obj["driver_terms"])

    def world(self):
        """The :class:`ocp.world.World` of ``[world]`` (obstacles, fences, a pen), or None without the table."""
        w = self.tables.get("world")
        if w is None:
            return None
        from ocp.world import Fence, Obstacle, Pen, World

        from .world_table import world_shape

        obstacles = tuple(Obstacle(world_shape(o), o["agents"], o["clearance"], o.get("name", f"obstacle-{i + 1}"))
                          for i, o in enumerate(w["obstacles"]))
        fences = tuple(Fence(tuple(f["start"]), tuple(f["end"]), f["thickness"]) for f in w["fences"])
        pen = None
        if w.get("pen") is not None:
            p = w["pen"]
            pen = Pen(world_shape(p), p.get("from_time"), p["clearance"])
        return World(obstacles, fences, pen, w["fence_clearance"], w.get("herd_radius"))

    def method(self, transcription=None, intervals=None, degree=None, substeps=None, scheme=None, integrator=None, form=None):
        """The transcription of ``[method]``, with optional overrides (e.g. from the command line).

        Returns :class:`ocp.DirectCollocation`, :class:`ocp.MultipleShooting` or :class:`ocp.SingleShooting`.
        """
        from ocp import DirectCollocation, MultipleShooting, SingleShooting

        raw = dict(self.tables["method"])
        for key, value in (("transcription", transcription), ("intervals", intervals), ("degree", degree),
                           ("substeps", substeps), ("scheme", scheme), ("integrator", integrator), ("form", form)):
            if value is not None:
                raw[key] = value
        try:
            m = check_method(raw)
        except Invalid as exc:
            raise self._error(exc.key, exc.message) from None
        with self._building("method"):
            grading = None if m["start_grading"] == "auto" else m["start_grading"]
            if m["transcription"] == "multiple-shooting":
                return MultipleShooting(m["intervals"], m["substeps"], m["integrator"], grading)
            if m["transcription"] == "single-shooting":
                return SingleShooting(m["intervals"], m["substeps"], grading)
            return DirectCollocation(m["intervals"], m["degree"], m["scheme"], m["form"], grading)

    def warm_start(self):
        """The warm start of ``[warm_start]`` (:mod:`ocp.warmstart`); without the table, the constant-control fit."""
        return self._warm_start(self.tables["warm_start"])

    def _warm_start(self, w):
        """The warm start of one checked ``[warm_start]`` table (or of one of a multi-start's ``starts``)."""
        from ocp import (BarycenterWarmStart, ConstantWarmStart, FeedbackWarmStart, NoWarmStart, OffBangOffWarmStart, PiecewiseWarmStart,
                         SolutionWarmStart)

        if w is None:
            return ConstantWarmStart()
        kind = w["kind"]
        if kind == "constant":
            kc = w.get("kappa_c")
            signs = w.get("signs")
            return ConstantWarmStart(tuple(kc) if isinstance(kc, list) else kc, w.get("final_time"), None if signs is None else tuple(signs))
        if kind == "off-bang-off":
            return OffBangOffWarmStart(w["t_on"], w["kappa_c"], w.get("t_off"), w.get("final_time"), w.get("turns", 0))
        if kind == "piecewise":
            return PiecewiseWarmStart(tuple(w["times"]), np.array(w["kappa_p"], float), np.array(w["kappa_c"], float))
        if kind == "feedback":
            rel = w.get("release")
            return FeedbackWarmStart(w["gain"], None if rel is None else tuple(rel), w.get("final_time"))
        if kind == "solution":
            path = Path(w["path"]).expanduser()
            if not path.is_absolute():
                path = (self.base_dir or Path.cwd()) / path
            if not path.is_file():
                raise self._error("warm_start.path", f'warm_start.path = "{w["path"]}": no such file {path}; solve the source problem first or fix the path')
            return SolutionWarmStart(path)
        if kind == "barycenter":
            return BarycenterWarmStart(w["intervals"], w["kappa_c"], w.get("representatives", 1))
        if kind == "route":
            from ocp.waypoints import RouteWarmStart

            return RouteWarmStart(tuple(map(tuple, w["route"])), w["kappa_c"])
        if kind == "multi-start":
            return self._multi_start(w)
        return NoWarmStart()

    def _multi_start(self, w):
        """``[warm_start] kind = "multi-start"``: each table of ``starts`` built as a ``[warm_start]`` of its own."""
        from ocp.multistart import MultiStartWarmStart, Start

        starts = []
        for entry in w["starts"]:
            one = self._warm_start({k: v for k, v in entry.items() if k != "options"})
            starts.append(Start(one, dict(entry.get("options", {}))))
        return MultiStartWarmStart(tuple(starts), w["defaults"], w.get("max_iter"), w.get("time_limit"))

    def solver(self, max_iter=None, verbose=False, memory_limit_gb=None):
        """:class:`ocp.SolverOptions` of ``[solver]`` (``max_iter`` and ``memory_limit_gb`` override the file's)."""
        from ocp import SolverOptions

        s = self.tables["solver"]
        if max_iter is not None:
            try:
                max_iter = integer(max_iter, "solver.max_iter", 0)
            except Invalid as exc:
                raise self._error(exc.key, exc.message) from None
        with self._building("solver"):
            return SolverOptions(s["max_iter"] if max_iter is None else max_iter, s["tol"], dict(s["options"]), bool(verbose),
                                 hessian=s["hessian"], derivatives=s["derivatives"], parallel=s["parallel"], jit=s["jit"],
                                 memory_limit_gb=s.get("memory_limit_gb") if memory_limit_gb is None else memory_limit_gb,
                                 verify_tolerance=s["verify_tolerance"])

    def schedule(self):
        """``(schedule, final_time)`` of ``[schedule]``, for simulation (:mod:`models.schedules`)."""
        from models import ConstantSchedule, FeedbackSchedule, HerdingFeedback, OffBangOffSchedule, PiecewiseSchedule

        s = self.tables["schedule"]
        if s is None:
            raise self._error("schedule", f"schedule: this problem ({self.kind}) has no [schedule] to simulate; add one, or solve it")
        tup = lambda v: tuple(v) if isinstance(v, list) else v  # noqa: E731
        with self._building("schedule"):
            if s["kind"] == "constant":
                sched = ConstantSchedule(tup(s["kappa_p"]), tup(s["kappa_c"]))
            elif s["kind"] == "off-bang-off":
                sched = OffBangOffSchedule(s["t_on"], s["t_off"], tup(s["kappa_c"]), tup(s["kappa_p"]))
            elif s["kind"] == "piecewise":
                sched = PiecewiseSchedule(tuple(s["times"]), np.array(s["kappa_p"], float), np.array(s["kappa_c"], float))
            else:
                rel = s.get("release")
                law = HerdingFeedback(tuple(self.tables["objective"]["target"]), s["gain"], None if rel is None else tuple(rel),
                                      self.tables["controls"]["pursuit"][1], release_circumvention=s.get("release_circumvention", "law"))
                sched = FeedbackSchedule(law)
            sched.segments(self.n_drivers, s["final_time"])  # shape checks now, not in the integrator
        return sched, s["final_time"]

    def plant(self):
        """The :class:`models.Plant` of ``[plant]`` (gbr mpc); without the table, the model itself, noiseless."""
        from models import Plant

        p = self.tables["plant"]
        if p is None:
            return Plant(self.model())
        fr = p["friction"]
        d_fr, e_fr = (fr["drivers"], fr["evaders"]) if isinstance(fr, dict) else (fr, fr)
        with self._building("plant"):
            return Plant.from_model(self.model(), d_fr, e_fr, p["kernel_gains"], p["acceleration_noise"], p["measurement_noise"], p["seed"])

    def mpc_options(self):
        """The :class:`ocp.mpc.MPCOptions` of ``[mpc]``; without the table, the defaults of its kind (README, Problem files)."""
        from ocp.mpc import MPCOptions

        m = self.tables["mpc"]
        if m is None:
            doc = self.to_dict()
            doc["mpc"] = {}
            m = validate(doc, self.source, self.base_dir).tables["mpc"]  # the one place the defaults are filled in
        with self._building("mpc"):
            return MPCOptions(m["step"], m["horizon"], m.get("window"), m.get("duration"), m.get("max_iter"), m.get("step_time_limit"))


def validate(data, source: str = "<dict>", base_dir=None) -> ProblemSpec:
    """The :class:`ProblemSpec` of a document given as nested dicts (what ``tomllib`` returns).

    Raises :class:`ProblemFileError` (one line naming the key and the fix) when it is not valid.
    ``base_dir``: the folder relative paths in it start at (a problem file's own).
    """
    try:
        fields = check_document(data, source)
    except Invalid as exc:
        raise ProblemFileError(exc.message, exc.key or None, source) from None
    except RecursionError:
        raise ProblemFileError("the document is nested too deeply", None, source) from None
    return ProblemSpec(**fields, source=source, base_dir=None if base_dir is None else Path(base_dir))
