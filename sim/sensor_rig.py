"""The vehicle's NWPS sensors as simulated devices: four TFMinis and a Pozyx tag on
pseudo-terminals, fed from a vehicle pose in a simulated world.

Shared by the real-time SITL (``sim/sitl.py``: the pose is the simulator's truth) and the
virtual-world bridge (``sim/virtual_world.py``: the pose is what an autopilot reports). The
geometry is ``sim.physics.world`` raycasting, the noise ``sim.physics.sensor_models``, the bytes
``sim.devices``; the caller decides when to emit (100 Hz LIDAR, ``[uwb].rate_hz``).
"""

from __future__ import annotations

import math

import numpy as np

from sensors.config import Config
from sensors.geometry import rotation_from_rpy
from sensors.pozyx import anchors_ned
from sim.devices import PozyxDevice, TfminiDevice
from sim.physics.sensor_models import TfminiModel, UwbModel
from sim.physics.vehicle import rng_for
from sim.physics.world import World

LIDAR_PERIOD_S = 0.01  # TFMini: 100 Hz


class SensorRig:
    """The configured LIDARs and UWB tag in ``world``, each model seeded from ``seed``."""

    def __init__(self, config: Config, world: World, seed: int):
        self.world = world
        self.wall = world.wall()
        self.lidar_devices = [TfminiDevice(m.model) for m in config.lidars]
        self.lidar_models = [
            TfminiModel(rng_for(seed, f"lidar{i}")) for i in range(len(config.lidars))
        ]
        self.pozyx = PozyxDevice(config.uwb)
        self.uwb_model = UwbModel(rng_for(seed, "uwb"))
        self.uwb_period_s = 1.0 / config.uwb.rate_hz
        self._mounts = [(np.array(m.position_m), np.array(m.direction)) for m in config.lidars]
        self._tag = np.array(config.uwb.tag_offset_m)
        self._ranges = config.uwb.mode == "ranges"  # two-way ranges for our multilateration
        self._anchors = anchors_ned(config.uwb)

    @property
    def lidar_paths(self) -> list[str]:
        return [device.path for device in self.lidar_devices]

    def emit_lidars(self, position_ned, attitude_rpy, dead: frozenset[int] = frozenset()) -> None:
        """One frame from each LIDAR (except those in ``dead``) for a body pose: position in
        world NED (m), attitude roll, pitch, yaw (rad, FRD w.r.t. NED)."""
        rotation = rotation_from_rpy(*attitude_rpy)
        p = np.asarray(position_ned, float)
        for i, ((s, a), model, device) in enumerate(
            zip(self._mounts, self.lidar_models, self.lidar_devices, strict=True)
        ):
            if i in dead:
                continue
            hit = self.world.raycast(p + rotation @ s, rotation @ a)
            true_range, cos_incidence = (hit.range_m, hit.cos_incidence) if hit else (math.inf, 0.0)
            device.send(*model.measure(true_range, cos_incidence))

    def emit_uwb(self, position_ned, attitude_rpy, t: float, outage: bool = False) -> float:
        """The tag's solution at time t (s) for a body pose (world NED, rad); returns the wall
        distance of the body origin it implies (m), NaN when there is no fix."""
        rotation = rotation_from_rpy(*attitude_rpy)
        tag = np.asarray(position_ned, float) + rotation @ self._tag
        fix = None if outage else self.uwb_model.measure(tag, self.wall, t)
        self.pozyx.set_position_ned(fix)
        if self._ranges:
            ranges = (
                {} if outage else self.uwb_model.measure_ranges(tag, self._anchors, self.wall, t)
            )
            self.pozyx.set_ranges(ranges)
        return math.nan if fix is None else self.wall.signed_distance(fix - rotation @ self._tag)

    def close(self) -> None:
        for device in (*self.lidar_devices, self.pozyx):
            device.close()
