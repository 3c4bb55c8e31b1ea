"""The simulated room: planes in world NED, UWB anchors, ray casting for the LIDAR beams.

A plane is ``n . p = offset`` with ``n`` a unit normal pointing out of the room into the solid,
so free space has ``n . p < offset``. The default is the paper's lab: a vertical wall, the plane
north = 0, 4 m long (east -2..2) and 6 m tall, with the room south of it; floor at down = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in world NED (m): a hole in a plane, e.g. a window or a doorway."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def contains(self, p: np.ndarray) -> bool:
        return bool(np.all(p >= np.asarray(self.lo)) and np.all(p <= np.asarray(self.hi)))


@dataclass(frozen=True)
class Plane:
    """A planar surface; ``extent`` (optional) bounds it, ``holes`` are boxes rays pass through."""

    name: str
    normal: tuple[float, float, float]
    offset: float
    extent: Box | None = None
    holes: tuple[Box, ...] = ()

    def signed_distance(self, p: np.ndarray) -> float:
        """Distance from p to the plane, positive on the room side (world NED, m)."""
        return self.offset - float(np.dot(self.normal, p))

    def solid_at(self, p: np.ndarray) -> bool:
        if self.extent is not None and not self.extent.contains(p):
            return False
        return not any(h.contains(p) for h in self.holes)


@dataclass(frozen=True)
class Hit:
    range_m: float
    plane: Plane
    cos_incidence: float  # 1 when the beam meets the surface square on


@dataclass(frozen=True)
class World:
    planes: tuple[Plane, ...]
    anchors_ned: tuple[tuple[float, float, float], ...] = ()
    max_range_m: float = 50.0
    extra: dict = field(default_factory=dict)

    def find(self, name: str) -> Plane | None:
        return next((p for p in self.planes if p.name == name), None)

    def wall(self, name: str = "wall") -> Plane:
        plane = self.find(name)
        if plane is None:
            raise ValueError(f"the world has no plane named {name!r}")
        return plane

    def raycast(self, origin: np.ndarray, direction: np.ndarray) -> Hit | None:
        """Nearest solid surface along a unit ray (world NED), or None within max_range_m."""
        best: Hit | None = None
        for plane in self.planes:
            n = np.asarray(plane.normal)
            along = float(np.dot(n, direction))
            if along <= 1e-9:  # parallel, or leaving through the plane's back
                continue
            t = plane.signed_distance(origin) / along
            if t < 0 or t > self.max_range_m or (best is not None and t >= best.range_m):
                continue
            if plane.solid_at(origin + t * direction):
                best = Hit(t, plane, along)
        return best


def along_wall(towards_wall) -> np.ndarray:
    """The horizontal unit vector along the wall (world NED), + to the right of a vehicle
    facing it, for the wall's normal ``towards_wall`` (world NED)."""
    n = np.asarray(towards_wall, float)
    return np.array([-n[1], n[0], 0.0]) / np.hypot(n[0], n[1])


def paper_lab(*, wall_holes: tuple[Box, ...] = (), anchors_ned=None) -> World:
    """The paper's lab (section 5): wall north = 0, 4 m long, 6 m tall, 4 m of room before it."""
    wall_extent = Box((-0.05, -2.0, -6.0), (0.05, 2.0, 0.0))
    planes = (
        Plane("wall", (1.0, 0.0, 0.0), 0.0, extent=wall_extent, holes=wall_holes),
        Plane("floor", (0.0, 0.0, 1.0), 0.0),
        Plane("ceiling", (0.0, 0.0, -1.0), 6.0),
        Plane("back", (-1.0, 0.0, 0.0), 4.0),  # the room ends 4 m south of the wall
        Plane("east", (0.0, 1.0, 0.0), 2.5),
        Plane("west", (0.0, -1.0, 0.0), 2.5),
        Plane("beyond_wall", (1.0, 0.0, 0.0), 3.0),  # what a beam through an opening sees
    )
    return World(planes=planes, anchors_ned=tuple(anchors_ned or ()))


def outdoor() -> World:
    """An airfield (the paper's traverse, section 5.4): a floor and nothing else."""
    return World(planes=(Plane("floor", (0.0, 0.0, 1.0), 0.0),))
