"""gbr's own scenarios, herding in a world (not in the paper): Figure 7 with a pond, a herd through a gate into a pen, a
herd along a corridor with a bend.  The factories that :mod:`problems.catalog` names; each returns a document."""

from __future__ import annotations

import copy

from .paper import HERD16, doc, fig7, guidance

__all__ = ["POND", "GATE_POST", "GATE_PEN", "gate_fences", "corridor_walls", "obstacle", "gate", "corridor"]


POND = {"shape": "circle", "center": [-0.25, 0.75], "radius": 0.3, "name": "pond"}


def obstacle(agents: str = "evaders"):
    """Figure 7's set-up with a circular pond across its optimal path (which bulges north-east of the straight line: a pond
    on that line would never be touched), kept out of by the evader (or, ``agents = "both"``, by the driver too)."""
    d = fig7()
    alias = "obstacle" if agents == "evaders" else f"obstacle-{agents}"
    d["name"], d["figure"] = alias, alias
    who = "the evader" if agents == "evaders" else "the evader and the driver"
    d["description"] = (f"simus4 (fig7) with a circular pond, centre (-0.25, 0.75), radius 0.3, across its optimal path, that {who} "
                        "keeps out of: 1x1, minimum time delta = (0.001, 0.01), target (-1, 1), t_f free in [0.5, 12]")
    d["world"] = {"obstacles": [POND | {"agents": agents}]}
    return d


HERD8 = HERD16 | {"count": 8}
GATE_DRIVERS = [[-0.8, -0.5], [-0.8, 0.0], [-0.8, 0.5]]
FOUR_GATE_DRIVERS = [[-0.8, -0.6], [-0.8, -0.2], [-0.8, 0.2], [-0.8, 0.6]]


def gate_fences(post: float) -> list:
    """The fence along x = 1.5 (thickness 0.02) with a gate from y = -post to post: two segments."""
    return [{"start": [1.5, -3.0], "end": [1.5, -post], "thickness": 0.02}, {"start": [1.5, post], "end": [1.5, 3.0], "thickness": 0.02}]


# The gate's posts: the herd of 8 passes a gate from -0.235 to 0.235 without touching it (it contracts on its own as the
# drivers push it: both fences' multipliers vanish, problems/notes/gate.md), so its gate is
# narrower, and both posts are active; the herd of 16 touches both posts of that wider gate.
GATE_POST = 0.14
GATE_PEN = {"shape": "rectangle", "center": [2.1, 0.0], "width": 0.8, "height": 0.8}


def gate(count: int = 8, drivers=GATE_DRIVERS, intervals: int = 40, post: float = GATE_POST):
    """A herd (fig14's draw, ``count`` evaders) led in minimum time through a gate in a straight fence across its way -- from
    y = -post to post, narrower than the herd's initial spread (its radius 0.29, so it must contract to pass) -- into a pen
    behind the fence."""
    alias = "gate" if count == 8 else f"gate-{count}"
    d = doc(alias, alias, f"herding through a gate: {len(drivers)}x{count}, evaders uniform in [-0.2, 0.2]^2 (seed 0, at least 0.04 apart), "
            f"a fence along x = 1.5 (thickness 0.02) with a gate from y = {-post:g} to {post:g}, a square pen 0.8 wide centred on (2.1, 0) that every evader is in "
            "at t_f, target (2.1, 0), minimum time delta = (0.001, 0.01), t_f free in [0.5, 30]", drivers, HERD8 | {"count": count})
    d |= guidance([2.1, 0.0], 0.001, 0.01, [0.5, 30.0])
    d["world"] = {"fences": gate_fences(post), "pen": dict(GATE_PEN)}
    d["method"] = {"transcription": "collocation", "intervals": intervals}
    return d


# The corridor: centre line from (-1.5, 0) east to (2, 0), then north to (2, 2.5), 0.9 wide (about three radii of the herd's
# initial spread, 0.29).  Each wall is a solid block CORRIDOR_WALL thick on the corridor's outer side, not a thin fence: a thin
# fence is a two-sided keep-out, and an agent of the warm start that has crossed one sits on it with no gradient back (IPOPT
# ends infeasible); a block's keep-out is one-sided and pushes a straying agent back in.  The inner
# wall is two blocks meeting at the bend's inner corner (1.55, 0.45), the outer wall two meeting at (2.45, -0.45).
CORRIDOR_WALL = 0.3


def corridor_walls(half_width: float = 0.45, thickness: float = CORRIDOR_WALL) -> list:
    """The corridor's four wall blocks (rectangles), the centre line from (-1.5, 0) east to (2, 0) then north to (2, 2.5),
    ``half_width`` either side of it."""
    h, t = half_width, thickness
    return [
        {"name": "south-wall", "shape": "rectangle", "center": [(-1.5 + 2 + h + t) / 2, -h - t / 2], "width": 3.5 + h + t, "height": t},
        {"name": "east-wall", "shape": "rectangle", "center": [2 + h + t / 2, (-h - t + 2.5) / 2], "width": t, "height": 2.5 + h + t},
        {"name": "north-wall", "shape": "rectangle", "center": [(-1.5 + 2 - h) / 2, h + t / 2], "width": 3.5 - h, "height": t},
        {"name": "west-wall", "shape": "rectangle", "center": [2 - h - t / 2, (h + 2.5) / 2], "width": t, "height": 2.5 - h},
    ]


CORRIDOR_WALLS = corridor_walls()
# One driver behind the herd on the corridor's centre line.  Three drivers repel each other (psi_d) across a corridor this
# narrow: side by side they are pushed through its walls whatever their controls, and staggered no start tried ended in
# an optimum with every agent kept out (problems/notes/corridor.md).
CORRIDOR_DRIVERS = [[-1.1, 0.0]]


def corridor():
    d = doc("corridor", "corridor", "herding along a corridor with one right-angle bend: 1x8, driver (-1.1, 0), "
            "evaders uniform in [-0.2, 0.2]^2 (seed 0, at least 0.04 apart), walls (solid blocks on the corridor's outer sides, kept out of "
            "by the driver and the evaders) east from behind the herd to the bend, then north past the target (2, 2.2), minimum "
            "time delta = (0.001, 0.01), t_f free in [0.5, 30], K = 40", CORRIDOR_DRIVERS, HERD8)
    d |= guidance([2.0, 2.2], 0.001, 0.01, [0.5, 30.0])
    d["world"] = {"obstacles": [w | {"agents": "both"} for w in copy.deepcopy(CORRIDOR_WALLS)]}
    # K = 40: its back-off keeps the driver off the east wall on the way round the bend, so every wall is active
    # (problems/notes/corridor.md: on finer grids the smaller back-off leaves the east wall inactive or IPOPT ends in a slower optimum).
    d["method"] = {"transcription": "collocation", "intervals": 40}
    return d
