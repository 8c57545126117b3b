"""Herding in a world: obstacles, fences with gates, a pen -- a small geometric vocabulary on top of :mod:`ocp.terms`.

:class:`World` turns its shapes into a problem's path and terminal constraints (``world.terms(model)``,
``problem.with_world(world)``).  The formulations, and the error each admits:

* **Circle** (keep out): ``radius + clearance - |p - centre| <= 0`` for every agent it applies to.  Exact;
  smooth wherever an agent can be (away from the centre).
* **Convex polygon** (keep out; a rectangle at any angle is one): outside is ``max_k s_k >= clearance`` with
  ``s_k = n_k . p - b_k`` the signed distances to the edges' lines -- exact but not smooth (the max switches
  at the corners).  gbr uses the smooth maximum ``smax = (1/kappa) log sum_k exp(kappa s_k)``, which lies in
  ``[max, max + log(n)/kappa]``, and asks ``smax - log(n)/kappa >= clearance``: every point it allows is
  outside the exact polygon by ``clearance``, and it forbids at most ``log(n)/kappa`` more (near the corners,
  which it rounds with radius about ``1/kappa``).  ``kappa`` = :data:`SHARPNESS` / (the polygon's smallest
  width), so the extra is a small fraction of the shape.
* **Fence** (a segment with a thickness; a fence with a gate is two segments): keep out of its capsule,
  ``thickness/2 + clearance - dist(p, segment) <= 0``.  Exact, and once differentiable (the distance to a
  convex set is; its curvature jumps between the sides and the round ends).
* **Herd radius** (``herd_radius`` r): every evader within r of the evaders' barycenter at every time,
  ``(|u_ei - u_ec|^2 - r^2) / (2 r) <= 0`` -- exact, smooth everywhere (the square), and a distance near the
  boundary (its gradient there is the unit vector), as the back-off assumes.
* **Pen** (a convex polygon every evader must be inside): ``n_k . p - b_k + clearance <= 0`` for every edge
  and evader, at t_f (a terminal constraint) or from ``from_time`` on (a path constraint, fixed horizons).
  Exact and smooth: inside a convex polygon is the intersection of its half-planes.

Every keep-out row is a distance (gradient of norm one in the agent's position), as the automatic back-off of
:mod:`ocp.terms` assumes; each shape gives its smallest radius of curvature for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .errors import ParameterError
from .terms import PathConstraint, TerminalConstraint

__all__ = ["Circle", "Polygon", "rectangle", "Fence", "Obstacle", "Pen", "World", "AGENTS", "SHARPNESS"]

AGENTS = ("evaders", "drivers", "both")
# The smooth maximum's sharpness, per unit of a polygon's smallest width (module docstring).
SHARPNESS = 40.0


def _point(owner, name, value) -> np.ndarray:
    p = np.asarray(value, float).ravel()
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ParameterError(owner, name, f"{name} = {np.asarray(value).tolist()} must be a point [x, y] of finite numbers")
    return p


def _pair(p) -> tuple:
    return (float(p[0]), float(p[1]))


def _positive(owner, name, value, allow_zero=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ParameterError(owner, name, f"{name} = {value!r} must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return float(value)


@dataclass(frozen=True, eq=False)
class Circle:
    """A disc: ``center`` [x, y], ``radius`` > 0."""

    center: tuple
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", _pair(_point("Circle", "center", self.center)))
        object.__setattr__(self, "radius", _positive("Circle", "radius", self.radius))

    def distance(self, points) -> np.ndarray:
        """The signed distance of each of ``points`` (n, 2) from the disc (negative inside)."""
        return np.linalg.norm(np.asarray(points, float) - np.asarray(self.center), axis=-1) - self.radius

    def keep_out(self, p, clearance: float):
        import casadi as ca

        return self.radius + clearance - ca.norm_2(p - ca.DM(self.center))

    @property
    def curvature_radius(self) -> float:
        return self.radius

    def scaled(self, s: float) -> "Circle":
        return Circle(self.center, s * self.radius)

    def describe(self) -> dict:
        return {"shape": "circle", "center": list(self.center), "radius": self.radius}


@dataclass(frozen=True, eq=False)
class Polygon:
    """A convex polygon: its ``vertices`` (n >= 3) [[x, y], ...] in order (either way round; kept anticlockwise)."""

    vertices: tuple

    def __post_init__(self):
        try:
            V = np.asarray(self.vertices, float)
        except (TypeError, ValueError):
            raise ParameterError("Polygon", "vertices", "vertices must be a list of points [[x, y], ...]") from None
        if V.ndim != 2 or V.shape[1] != 2 or V.shape[0] < 3 or not np.all(np.isfinite(V)):
            raise ParameterError("Polygon", "vertices", f"vertices must be at least 3 points [[x, y], ...] of finite numbers (got shape {list(V.shape)})")
        edges = np.roll(V, -1, axis=0) - V
        cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        scale = float(np.max(np.linalg.norm(edges, axis=1)))
        if np.min(np.linalg.norm(edges, axis=1)) <= 1e-9 * max(scale, 1e-300):
            raise ParameterError("Polygon", "vertices", "vertices has two equal consecutive points (a degenerate polygon); remove one")
        if np.all(cross < 0):
            V = V[::-1]
        elif not np.all(cross > 1e-12 * scale**2):
            raise ParameterError("Polygon", "vertices", "vertices do not make a convex polygon (three collinear points, a reflex corner or a "
                                                        "crossing); give the corners of a convex shape in order")
        area = 0.5 * float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
        if area <= 0:
            raise ParameterError("Polygon", "vertices", "vertices enclose no area; give the corners of a convex shape in order")
        object.__setattr__(self, "vertices", tuple(_pair(v) for v in V))

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self.vertices, float)

    def half_planes(self):
        """``(normals (n, 2), offsets (n,))``: the polygon is ``normals @ p <= offsets`` (outward unit normals)."""
        V = self.array
        edges = np.roll(V, -1, axis=0) - V
        normals = np.column_stack([edges[:, 1], -edges[:, 0]]) / np.linalg.norm(edges, axis=1)[:, None]  # outward, anticlockwise order
        return normals, np.sum(normals * V, axis=1)

    @property
    def width(self) -> float:
        """The smallest width: the least distance between an edge's line and the farthest vertex."""
        n, b = self.half_planes()
        return float(np.min(np.max(b[:, None] - n @ self.array.T, axis=1)))

    @property
    def area(self) -> float:
        V = self.array
        return 0.5 * float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))

    def outside(self, points) -> np.ndarray:
        """``max_k (n_k . p - b_k)`` of each point (n, 2): positive outside (the distance where an edge is nearest), negative inside."""
        n, b = self.half_planes()
        return np.max(np.asarray(points, float) @ n.T - b, axis=-1)

    @property
    def sharpness(self) -> float:
        return SHARPNESS / self.width

    def keep_out(self, p, clearance: float):
        import casadi as ca

        n, b = self.half_planes()
        s = ca.mtimes(ca.DM(n), p) - ca.DM(b)
        k = self.sharpness
        top = ca.mmax(s)  # the shift keeps exp() finite; the smooth maximum does not depend on it
        smooth = top + ca.log(ca.sum1(ca.exp(k * (s - top)))) / k
        return clearance + math.log(len(b)) / k - smooth

    @property
    def curvature_radius(self) -> float:
        return 1.0 / self.sharpness

    def scaled(self, s: float) -> "Polygon":
        c = self.array.mean(axis=0)
        return Polygon(tuple(map(tuple, c + s * (self.array - c))))

    def describe(self) -> dict:
        return {"shape": "polygon", "vertices": [list(v) for v in self.vertices]}


def rectangle(center, width: float, height: float, angle: float = 0.0) -> Polygon:
    """The rectangle of ``width`` x ``height`` about ``center``, turned by ``angle`` (radians, anticlockwise)."""
    c = _point("rectangle", "center", center)
    w, h = _positive("rectangle", "width", width), _positive("rectangle", "height", height)
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    return Polygon(tuple(map(tuple, c + corners @ R.T)))


@dataclass(frozen=True, eq=False)
class Fence:
    """A straight fence from ``start`` to ``end`` with a ``thickness``; agents keep out of it (module docstring)."""

    start: tuple
    end: tuple
    thickness: float = 0.02

    def __post_init__(self):
        a, b = _point("Fence", "start", self.start), _point("Fence", "end", self.end)
        if np.linalg.norm(b - a) <= 0:
            raise ParameterError("Fence", "end", "end = start: a fence needs two different ends")
        object.__setattr__(self, "start", _pair(a)), object.__setattr__(self, "end", _pair(b))
        object.__setattr__(self, "thickness", _positive("Fence", "thickness", self.thickness))

    def distance(self, points) -> np.ndarray:
        """The distance of each point (n, 2) from the fence's capsule (negative inside)."""
        a, b, P = np.asarray(self.start), np.asarray(self.end), np.asarray(points, float)
        d = b - a
        u = np.clip((P - a) @ d / (d @ d), 0.0, 1.0)
        return np.linalg.norm(P - (a + u[..., None] * d), axis=-1) - self.thickness / 2

    def keep_out(self, p, clearance: float):
        import casadi as ca

        a, d = np.asarray(self.start), np.asarray(self.end) - np.asarray(self.start)
        u = ca.fmin(1, ca.fmax(0, ca.dot(p - ca.DM(a), ca.DM(d)) / float(d @ d)))
        return self.thickness / 2 + clearance - ca.norm_2(p - (ca.DM(a) + u * ca.DM(d)))

    @property
    def curvature_radius(self) -> float:
        return self.thickness / 2

    def scaled(self, s: float) -> "Fence":
        c = (np.asarray(self.start) + np.asarray(self.end)) / 2
        return Fence(tuple(c + s * (np.asarray(self.start) - c)), tuple(c + s * (np.asarray(self.end) - c)), self.thickness)

    def describe(self) -> dict:
        return {"shape": "fence", "start": list(self.start), "end": list(self.end), "thickness": self.thickness}


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A shape (:class:`Circle`, :class:`Polygon`, :class:`Fence`) the ``agents`` ("evaders", "drivers" or "both") keep out of, by ``clearance``."""

    shape: object
    agents: str = "evaders"
    clearance: float = 0.0
    name: str = "obstacle"

    def __post_init__(self):
        if not isinstance(self.shape, (Circle, Polygon, Fence)):
            raise ParameterError("Obstacle", "shape", f"shape = {self.shape!r} must be an ocp.world Circle, Polygon or Fence")
        if self.agents not in AGENTS:
            raise ParameterError("Obstacle", "agents", f"agents = {self.agents!r} is unknown: give one of {', '.join(AGENTS)}")
        object.__setattr__(self, "clearance", _positive("Obstacle", "clearance", self.clearance, allow_zero=True))

    def who(self, view) -> list:
        """The positions it applies to, in a view."""
        out = []
        if self.agents in ("drivers", "both"):
            out += view.driver_positions
        if self.agents in ("evaders", "both"):
            out += view.evader_positions
        return out

    def term(self, margin=None) -> PathConstraint:
        import casadi as ca

        return PathConstraint(self.name, lambda v: ca.vertcat(*[self.shape.keep_out(p, self.clearance) for p in self.who(v)]), margin=margin,
                              curvature_radius=self.shape.curvature_radius + self.clearance, source=self)

    def scaled(self, s: float) -> "Obstacle":
        """The obstacle with its shape shrunk about its centre by ``s`` (a continuation's step)."""
        return replace(self, shape=self.shape.scaled(s))

    def violations(self, driver_positions, evader_positions) -> np.ndarray:
        """How far each agent it applies to is inside the shape grown by its clearance (<= 0: outside)."""
        points = [driver_positions] * (self.agents in ("drivers", "both")) + [evader_positions] * (self.agents in ("evaders", "both"))
        P = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points])
        if isinstance(self.shape, Polygon):
            return self.clearance - self.shape.outside(P)
        return self.clearance - self.shape.distance(P)


@dataclass(frozen=True, eq=False)
class Pen:
    """A convex region (:class:`Polygon`) every evader must be inside by ``clearance``: at t_f, or from ``from_time`` on."""

    region: Polygon
    from_time: float | None = None
    clearance: float = 0.0
    name: str = "pen"

    def __post_init__(self):
        if not isinstance(self.region, Polygon):
            raise ParameterError("Pen", "region", "region must be an ocp.world.Polygon (a convex region)")
        if self.from_time is not None:
            object.__setattr__(self, "from_time", _positive("Pen", "from_time", self.from_time, allow_zero=True))
        object.__setattr__(self, "clearance", _positive("Pen", "clearance", self.clearance, allow_zero=True))

    def term(self):
        import casadi as ca

        n, b = self.region.half_planes()

        def inside(view):
            return ca.vertcat(*[ca.mtimes(ca.DM(n), p) - ca.DM(b) + self.clearance for p in view.evader_positions])

        if self.from_time is None:
            return TerminalConstraint(self.name, inside)
        return PathConstraint(self.name, inside, start=self.from_time, curvature_radius=math.inf)


@dataclass(frozen=True, eq=False)
class World:
    """Obstacles (each a shape and who keeps out of it), fences (segments every agent keeps out of) and a pen."""

    obstacles: tuple = ()
    fences: tuple = ()
    pen: Pen | None = None
    fence_clearance: float = 0.0
    herd_radius: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "fences", tuple(self.fences))
        for o in self.obstacles:
            if not isinstance(o, Obstacle):
                raise ParameterError("World", "obstacles", f"obstacles: {o!r} is not an ocp.world.Obstacle")
        for f in self.fences:
            if not isinstance(f, Fence):
                raise ParameterError("World", "fences", f"fences: {f!r} is not an ocp.world.Fence")
        if self.pen is not None and not isinstance(self.pen, Pen):
            raise ParameterError("World", "pen", "pen must be an ocp.world.Pen")
        if self.herd_radius is not None:
            object.__setattr__(self, "herd_radius", _positive("World", "herd_radius", self.herd_radius))

    @property
    def keep_outs(self) -> tuple:
        """Every keep-out: the obstacles, then each fence as an obstacle of every agent."""
        fences = tuple(Obstacle(f, "both", self.fence_clearance, name=f"fence-{i + 1}") for i, f in enumerate(self.fences))
        named = tuple(o if o.name != "obstacle" else replace(o, name=f"obstacle-{i + 1}") for i, o in enumerate(self.obstacles))
        return named + fences

    def terms(self) -> tuple:
        """The world as a problem's terms (:mod:`ocp.terms`): a path constraint per obstacle and fence, the herd's radius, the pen's."""
        out = tuple(o.term() for o in self.keep_outs)
        if self.herd_radius is not None:
            import casadi as ca

            r = self.herd_radius
            out += (PathConstraint("herd-radius", lambda v: ca.vertcat(*[(d2 - r * r) / (2 * r) for d2 in v.squared_spread()]),
                                   curvature_radius=r),)
        return out + ((self.pen.term(),) if self.pen is not None else ())

    def check_start(self, model, x0) -> None:
        """Refuse a start with an agent inside an obstacle or a fence (by its clearance): the constraint could never hold."""
        L = model.layout
        dp, ep = L.driver_positions(np.asarray(x0, float)), L.evader_positions(np.asarray(x0, float))
        for o in self.keep_outs:
            v = o.violations(dp, ep)
            if np.max(v) > 0:
                raise ParameterError("World", o.name, f"{o.name}: an agent starts {float(np.max(v)):.3g} inside it (with its clearance); "
                                                      "move the agent or the obstacle")

    def scaled(self, s: float) -> "World":
        """The world with every obstacle and fence shrunk about its centre by ``s`` in (0, 1] (a continuation's step); the pen as it is."""
        return World(tuple(replace(o, shape=o.shape.scaled(s)) for o in self.obstacles), tuple(f.scaled(s) for f in self.fences), self.pen,
                     self.fence_clearance, self.herd_radius)

    def describe(self) -> dict:
        """Plain data for summary.json and the plots: each obstacle's shape (a rectangle as its polygon), who keeps out and its
        clearance, each fence, the pen's polygon."""
        out = {"obstacles": [o.shape.describe() | {"agents": o.agents, "clearance": o.clearance, "name": name}
                             for o, name in zip(self.obstacles, (k.name for k in self.keep_outs))],
               "fences": [f.describe() for f in self.fences], "fence_clearance": self.fence_clearance, "herd_radius": self.herd_radius}
        if self.pen is not None:
            out["pen"] = self.pen.region.describe() | {"from_time": self.pen.from_time, "clearance": self.pen.clearance}
        return out
