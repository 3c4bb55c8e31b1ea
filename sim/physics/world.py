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


@dataclass(frozen=True)
class Feature:
    """A part of the lab's wall that is not its plane, east_m = (lo, hi) along it (m): a pillar
    standing ``depth_m`` proud of the wall (positive) or a recess ``-depth_m`` deep into it
    (negative), floor to ceiling."""

    east_m: tuple[float, float]
    depth_m: float


def _feature_planes(features: tuple[Feature, ...]) -> tuple[tuple[Plane, ...], tuple[Box, ...]]:
    """Each feature's face (a plane parallel to the wall, bounded) and, for a recess, the hole
    it leaves in the wall."""
    faces, holes = [], []
    for k, f in enumerate(features):
        lo, hi = f.east_m
        north = -f.depth_m
        extent = Box((north - 0.05, lo, -6.0), (north + 0.05, hi, 0.0))
        kind = "pillar" if f.depth_m > 0 else "recess"
        faces.append(Plane(f"{kind}{k}", (1.0, 0.0, 0.0), north, extent=extent))
        if f.depth_m < 0:
            holes.append(Box((-0.05, lo, -6.0), (0.05, hi, 0.0)))
    return tuple(faces), tuple(holes)


def paper_lab(
    *,
    wall_holes: tuple[Box, ...] = (),
    anchors_ned=None,
    wall_east_m: tuple[float, float] = (-2.0, 2.0),
    features: tuple[Feature, ...] = (),
) -> World:
    """The paper's lab (section 5): wall north = 0, 4 m long (wall_east_m), 6 m tall, 4 m of
    room before it; openings (wall_holes) see the surface 3 m behind the wall, and the
    features (pillars, recesses) put other surfaces before or behind it."""
    wall_extent = Box((-0.05, wall_east_m[0], -6.0), (0.05, wall_east_m[1], 0.0))
    faces, recesses = _feature_planes(features)
    planes = (
        Plane("wall", (1.0, 0.0, 0.0), 0.0, extent=wall_extent, holes=wall_holes + recesses),
        *faces,
        Plane("floor", (0.0, 0.0, 1.0), 0.0),
        Plane("ceiling", (0.0, 0.0, -1.0), 6.0),
        Plane("back", (-1.0, 0.0, 0.0), 4.0),  # the room ends 4 m south of the wall
        Plane("east", (0.0, 1.0, 0.0), wall_east_m[1] + 0.5),  # the room's sides
        Plane("west", (0.0, -1.0, 0.0), 0.5 - wall_east_m[0]),
        Plane("beyond_wall", (1.0, 0.0, 0.0), 3.0),  # what a beam through an opening sees
    )
    return World(planes=planes, anchors_ned=tuple(anchors_ned or ()))


def outdoor() -> World:
    """An airfield (the paper's traverse, section 5.4): a floor and nothing else."""
    return World(planes=(Plane("floor", (0.0, 0.0, 1.0), 0.0),))
