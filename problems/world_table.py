"""Problem files, the ``[world]`` table: obstacles, fences and a pen (:mod:`ocp.world`), checked against the start and the
herd's spacing.  :mod:`problems.schema` checks the rest of a document and calls :func:`check_world`."""

from __future__ import annotations

import numpy as np

from .checks import Invalid, array, choice, fail, known_keys, nonnegative, number, point, points, positive, required, string
from .herd import evader_positions

__all__ = ["check_world", "world_shape", "WORLD_KEYS"]

# [world]: obstacles, fences and a pen (ocp.world), the problem's constraints.
WORLD_KEYS = ("obstacles", "fences", "pen", "fence_clearance", "herd_radius")
SHAPE_KEYS = {"circle": ("shape", "center", "radius"), "rectangle": ("shape", "center", "width", "height", "angle"),
              "polygon": ("shape", "vertices")}
OBSTACLE_KEYS = ("agents", "clearance", "name")
FENCE_KEYS = ("start", "end", "thickness")
PEN_KEYS = ("from_time", "clearance")
WORLD_AGENTS = ("evaders", "drivers", "both")


def _check_shape(raw: dict, key: str, kinds, extra_keys) -> dict:
    """One shape: ``shape = "circle"`` (center, radius), ``"rectangle"`` (center, width, height, angle in degrees) or
    ``"polygon"`` (convex, vertices in order), with the table's own keys ``extra_keys`` beside."""
    shape = choice(required(raw, "shape", key, 'give shape = "' + '", "'.join(kinds) + '"'), f"{key}.shape", tuple(kinds))
    known_keys(raw, key, SHAPE_KEYS[shape] + tuple(extra_keys), shape, {k: SHAPE_KEYS[k] for k in kinds})
    out = {"shape": shape}
    if shape == "circle":
        out["center"] = point(required(raw, "center", key, "give center = [x, y]"), f"{key}.center")
        out["radius"] = positive(required(raw, "radius", key, "give radius = 0.3"), f"{key}.radius")
    elif shape == "rectangle":
        out["center"] = point(required(raw, "center", key, "give center = [x, y]"), f"{key}.center")
        out["width"] = positive(required(raw, "width", key, "give width = 0.5"), f"{key}.width")
        out["height"] = positive(required(raw, "height", key, "give height = 0.5"), f"{key}.height")
        out["angle"] = number(raw.get("angle", 0.0), f"{key}.angle")
    else:
        out["vertices"] = points(required(raw, "vertices", key, "give vertices = [[x1, y1], [x2, y2], [x3, y3], ...]"), f"{key}.vertices",
                                 "the corners of a convex polygon, in order")
    return out


def world_shape(shape: dict):
    """The :mod:`ocp.world` shape of a checked shape table (casadi is not loaded)."""
    from math import radians

    from ocp.world import Circle, Polygon, rectangle

    if shape["shape"] == "circle":
        return Circle(tuple(shape["center"]), shape["radius"])
    if shape["shape"] == "rectangle":
        return rectangle(shape["center"], shape["width"], shape["height"], radians(shape["angle"]))
    return Polygon(tuple(map(tuple, shape["vertices"])))


def _on(key: str, build):
    """``build()``, an ocp.world ParameterError reported on the file's ``key``."""
    from ocp.errors import ParameterError

    try:
        return build()
    except ParameterError as exc:
        raise Invalid(key, f"{key}: {exc}") from None


def _herd_spacing(agents: dict) -> float | None:
    """How far apart the herd keeps its evaders: ``min_separation`` of a uniform draw, else the closest two at the start."""
    ev = agents["evaders"]
    if isinstance(ev, dict) and ev.get("min_separation", 0.0) > 0:
        return float(ev["min_separation"])
    P = evader_positions(agents)
    if len(P) < 2:
        return None
    d = np.linalg.norm(P[:, None] - P[None, :], axis=-1) + np.diag(np.full(len(P), np.inf))
    return float(np.min(d))


def check_world(raw, agents, model, objective, horizon) -> dict:
    """``[world]``: ``[[world.obstacles]]`` (a shape, who keeps out: evaders, drivers or both, a clearance), ``[[world.fences]]``
    (segments with a thickness that every agent keeps out of: a fence with a gate is two) and ``[world.pen]`` (a convex shape
    every evader is inside at t_f, or from ``from_time`` on); checked against the start and the herd's spacing."""
    from ocp.world import Fence

    if objective is None:
        raise Invalid("world", "[world] constrains an optimisation; add an [objective] or remove [world]")
    known_keys(raw, "world", WORLD_KEYS)
    out = {"obstacles": [], "fences": [], "fence_clearance": nonnegative(raw.get("fence_clearance", 0.0), "world.fence_clearance")}
    dp, ep = np.asarray(agents["drivers"], float), evader_positions(agents)
    if "herd_radius" in raw:  # every evader within this of the barycenter at every time
        out["herd_radius"] = positive(raw["herd_radius"], "world.herd_radius", " (a distance from the evaders' barycenter)")
        start = float(np.max(np.linalg.norm(ep - ep.mean(axis=0), axis=1)))
        if start > out["herd_radius"]:
            raise Invalid("world.herd_radius", f"world.herd_radius = {out['herd_radius']:g}: the herd starts wider ({start:.3g} from its "
                                               "barycenter); raise it or start the herd closer")
    for i, entry in enumerate(array(raw.get("obstacles", []), "world.obstacles", 'a list of tables, e.g. [{shape = "circle", center = [0, 0], radius = 0.3}]')):
        key = f"world.obstacles[{i}]"
        if not isinstance(entry, dict):
            fail(key, 'is not a table; give e.g. {shape = "circle", center = [0, 0], radius = 0.3}', entry)
        o = _check_shape(entry, key, ("circle", "rectangle", "polygon"), OBSTACLE_KEYS)
        o["agents"] = choice(entry.get("agents", "evaders"), f"{key}.agents", WORLD_AGENTS)
        o["clearance"] = nonnegative(entry.get("clearance", 0.0), f"{key}.clearance")
        if "name" in entry:
            o["name"] = string(entry["name"], f"{key}.name")
        shape = _on(key, lambda: world_shape(o))
        inside = _inside(shape, o["clearance"], dp if o["agents"] != "evaders" else np.zeros((0, 2)), ep if o["agents"] != "drivers" else np.zeros((0, 2)))
        if inside:
            raise Invalid(key, f"{key}: {inside} starts inside it (with its clearance {o['clearance']:g}); move the agent or the obstacle")
        out["obstacles"].append(o)
    fences = []
    for i, entry in enumerate(array(raw.get("fences", []), "world.fences", "a list of tables, e.g. [{start = [1, -3], end = [1, -0.2], thickness = 0.02}]")):
        key = f"world.fences[{i}]"
        if not isinstance(entry, dict):
            fail(key, "is not a table; give e.g. {start = [1, -3], end = [1, -0.2], thickness = 0.02}", entry)
        known_keys(entry, key, FENCE_KEYS)
        f = {"start": point(required(entry, "start", key, "give start = [x, y]"), f"{key}.start"),
             "end": point(required(entry, "end", key, "give end = [x, y]"), f"{key}.end"),
             "thickness": positive(entry.get("thickness", 0.02), f"{key}.thickness")}
        fence = _on(key, lambda: Fence(tuple(f["start"]), tuple(f["end"]), f["thickness"]))
        inside = _inside(fence, out["fence_clearance"], dp, ep)
        if inside:
            raise Invalid(key, f"{key}: {inside} starts on the fence (with its thickness and clearance); move the agent or the fence")
        fences.append(fence), out["fences"].append(f)
    spacing = _herd_spacing(agents)
    for i, a in enumerate(fences):
        for j in range(i + 1, len(fences)):
            touching = _segment_gap(a, fences[j]) <= -min(a.thickness, fences[j].thickness) / 2  # joined walls: no gate between them
            gap = _segment_gap(a, fences[j]) - 2 * out["fence_clearance"]
            if spacing is not None and not touching and gap < spacing:
                raise Invalid(f"world.fences[{j}]", f"world.fences[{i}] and world.fences[{j}] leave a gate {max(gap, 0.0):.3g} wide, narrower than the "
                                                    f"herd keeps its evaders apart ({spacing:.3g}); widen the gate or close it")
    if "pen" in raw:
        pen = raw["pen"]
        if not isinstance(pen, dict):
            fail("world.pen", 'is not a table; give [world.pen] with shape = "rectangle", center, width, height', pen)
        p = _check_shape(pen, "world.pen", ("rectangle", "polygon"), PEN_KEYS)
        p["clearance"] = nonnegative(pen.get("clearance", 0.0), "world.pen.clearance")
        if "from_time" in pen:
            p["from_time"] = nonnegative(pen["from_time"], "world.pen.from_time")
            if horizon is None or horizon.get("final_time") == "free":
                raise Invalid("world.pen.from_time", "world.pen.from_time needs a fixed final time (the grid moves with a free one); "
                                                     "fix horizon.final_time or remove from_time (the pen then holds at t_f)")
        region = _on("world.pen", lambda: world_shape(p))
        n = len(ep)
        if spacing is not None and (region.width - 2 * p["clearance"] < spacing or region.area < n * spacing**2 * 3**0.5 / 2):
            raise Invalid("world.pen", f"world.pen is too small for {n} evaders kept {spacing:.3g} apart (width {region.width:.3g}, area "
                                       f"{region.area:.3g}); make it larger")
        out["pen"] = p
    return out


def _inside(shape, clearance: float, drivers, evaders) -> str | None:
    """Which agent (if any) starts inside ``shape`` grown by ``clearance``: "driver 1", "evader 3", ..."""
    from ocp.world import Polygon

    for what, P in (("driver", drivers), ("evader", evaders)):
        if len(P) == 0:
            continue
        depth = clearance - (shape.outside(P) if isinstance(shape, Polygon) else shape.distance(P))
        if np.max(depth) > 0:
            return f"{what} {int(np.argmax(depth)) + 1}"
    return None


def _segment_gap(a, b) -> float:
    """The distance between two fences' capsules (their segments' distance less half of each thickness)."""
    A0, A1, B0, B1 = (np.asarray(p, float) for p in (a.start, a.end, b.start, b.end))
    candidates = [a.distance(np.array([B0, B1])) + a.thickness / 2, b.distance(np.array([A0, A1])) + b.thickness / 2]
    d = float(np.min(np.concatenate(candidates)))
    da, db = A1 - A0, B1 - B0
    denom = da[0] * db[1] - da[1] * db[0]
    if abs(denom) > 1e-15:  # crossing segments touch
        t = ((B0 - A0)[0] * db[1] - (B0 - A0)[1] * db[0]) / denom
        u = ((B0 - A0)[0] * da[1] - (B0 - A0)[1] * da[0]) / denom
        if 0 <= t <= 1 and 0 <= u <= 1:
            d = 0.0
    return d - a.thickness / 2 - b.thickness / 2
