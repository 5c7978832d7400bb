"""The space the vehicle moves in: depth limits and confined-space walls (x, y plane).

Scenario files describe it in a ``[constraints]`` table::

    [constraints]
    depth = [0.5, 20.0]          # min (below the surface) and max depth of the centre [m]
    [[constraints.wall]]         # an infinite wall: free space on the side `normal` points to
    point = [0.0, -0.6]          # a point on the wall [m]
    normal = [0.0, 1.0]          # direction into the free space (normalised on load)
    [[constraints.box]]          # an axis-aligned solid block to stay out of
    x = [-1.0, 9.4]
    y = [0.6, 12.0]

Distances are of the hull surface: the centre's distance minus the hull radius, so a
clearance below zero means the hull touches or penetrates the wall.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from wievle_ocp.models.validation import Fields, InputError


@dataclass(frozen=True)
class Wall:
    """Half-plane wall: free space is {p : normal . (p - point) >= 0}."""

    point: tuple[float, float]
    normal: tuple[float, float]

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 2) from the wall [m], positive in free space."""
        return (np.asarray(xy) - self.point) @ np.asarray(self.normal)


@dataclass(frozen=True)
class Box:
    """Axis-aligned solid block {x_min <= x <= x_max, y_min <= y <= y_max}."""

    x: tuple[float, float]
    y: tuple[float, float]

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 2) from the block [m], negative inside."""
        p = np.asarray(xy, dtype=float)
        centre = np.array([sum(self.x), sum(self.y)]) / 2.0
        half = np.array([self.x[1] - self.x[0], self.y[1] - self.y[0]]) / 2.0
        q = np.abs(p - centre) - half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        return outside + inside

    def faces(self) -> tuple[tuple[np.ndarray, float], ...]:
        """The four outward half-planes (n, c) with n . p - c >= 0 outside that face."""
        return ((np.array([1.0, 0.0]), self.x[1]), (np.array([-1.0, 0.0]), -self.x[0]),
                (np.array([0.0, 1.0]), self.y[1]), (np.array([0.0, -1.0]), -self.y[0]))


@dataclass(frozen=True)
class Environment:
    """Depth limits and walls of a scenario.

    Attributes
    ----------
    depth_min_m, depth_max_m : float
        Allowed depth of the centre [m]; defaults 0 and infinity.
    walls, boxes : tuples
    """

    depth_min_m: float = 0.0
    depth_max_m: float = math.inf
    walls: tuple[Wall, ...] = ()
    boxes: tuple[Box, ...] = ()

    def obstacle_at(self, xy: np.ndarray, hull_radius_m: float,
                    where: str = "constraints") -> str | None:
        """The first wall or block the hull at ``xy`` (2,) [m] touches or enters, as its
        field name (``"constraints.wall[0]"``), or None when it is clear of all."""
        for kind, obstacles in (("wall", self.walls), ("box", self.boxes)):
            for i, obstacle in enumerate(obstacles):
                if float(obstacle.distance(np.asarray(xy, dtype=float))) < hull_radius_m:
                    return f"{where}.{kind}[{i}]"
        return None

    def clearance(self, xy: np.ndarray, hull_radius_m: float) -> np.ndarray:
        """Closest hull-to-wall distance [m] for points (..., 2); +inf with no walls."""
        xy = np.asarray(xy, dtype=float)
        out = np.full(xy.shape[:-1], np.inf)
        for obstacle in (*self.walls, *self.boxes):
            out = np.minimum(out, obstacle.distance(xy) - hull_radius_m)
        return out


class ConstraintError(InputError):
    """A ``[constraints]`` table is invalid; the message names the field."""


def environment_from_dict(raw: Mapping[str, Any] | None, where: str = "constraints"
                          ) -> Environment:
    """Validate a scenario's ``[constraints]`` table.

    Raises
    ------
    ConstraintError
        Naming the field: unknown key (with a "did you mean"), wrong length, NaN or
        infinite numbers (only the maximum depth may be inf), inverted limits, a zero wall
        normal, a box with no extent, a depth limit above the surface.
    """
    if not raw:
        return Environment()
    check = Fields(error=ConstraintError)
    check.table(raw, where, ("depth", "wall", "box"))
    depth_min, depth_max = 0.0, math.inf
    if "depth" in raw:
        depth = raw["depth"]
        if not isinstance(depth, list) or len(depth) != 2:
            raise check.fail(f"{where}.depth", f"expected [min, max] in m, got {depth!r}")
        depth_min = check.number(depth[0], f"{where}.depth[0]")
        depth_max = check.number(depth[1], f"{where}.depth[1]", finite=False)  # inf: none
        if depth_min < 0.0:
            raise check.fail(f"{where}.depth", f"minimum {depth_min} m is above the surface")
        if not depth_min < depth_max:
            raise check.fail(f"{where}.depth",
                             f"need min < max, got [{depth_min}, {depth_max}]")
    walls = []
    for i, entry in enumerate(check.entries(raw, "wall", where)):
        here = f"{where}.wall[{i}]"
        check.table(entry, here, ("point", "normal"), required=("point", "normal"))
        point = check.vector(entry["point"], 2, f"{here}.point")
        normal = check.vector(entry["normal"], 2, f"{here}.normal")
        if np.linalg.norm(normal) == 0.0:
            raise check.fail(f"{here}.normal", "must not be zero")
        normal = normal / np.linalg.norm(normal)
        walls.append(Wall(point=(float(point[0]), float(point[1])),
                          normal=(float(normal[0]), float(normal[1]))))
    boxes = []
    for i, entry in enumerate(check.entries(raw, "box", where)):
        here = f"{where}.box[{i}]"
        check.table(entry, here, ("x", "y"), required=("x", "y"))
        x = tuple(float(v) for v in check.vector(entry["x"], 2, f"{here}.x"))
        y = tuple(float(v) for v in check.vector(entry["y"], 2, f"{here}.y"))
        if not (x[0] < x[1] and y[0] < y[1]):
            raise check.fail(here, f"need x[0] < x[1] and y[0] < y[1], got x={list(x)}, "
                             f"y={list(y)}")
        boxes.append(Box(x=x, y=y))
    return Environment(depth_min, depth_max, tuple(walls), tuple(boxes))

