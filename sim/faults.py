"""What each scenario fault (sim.scenario.Fault) does to the simulated world in a SITL run.

The pure part says what a fault makes of a value: a LIDAR reading, the bytes on its line, a
UWB fix, the RC channels, the thruster commands, the force on the vehicle. The shells wrap
the simulated devices (``FaultyTfmini``, ``FaultyPozyx``) so that the sensor rig sends through
them unchanged, and ``FaultInjector`` is what ``sim.sitl.SitlWorld`` calls each loop.

Faults the world does not inject here: ``lidar_dead``, ``uwb_outage`` (the sensor rig leaves
the data out), ``rc_lost``, ``link_lost``, ``pilot_takeover`` (the mock autopilot) and the
``companion_*`` signals (the SITL command). Frames: world local NED; the wall normal points
from the room into the wall, so "towards the wall" is +normal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sensors.pozyx import anchors_ned
from sensors.tfmini import FRAME_LEN, HEADER, checksum, encode_frame
from sim.devices import PozyxDevice, TfminiDevice
from sim.physics.vehicle import rng_for
from sim.physics.world import along_wall
from sim.pilot import DEFAULT_CHANNELS, ChannelMap
from sim.scenario import Fault

FLICKER_PERIOD_S = 0.1  # mode_switch_glitch: one flicker every 0.1 s ...
FLICKER_DWELL_S = 0.04  # ... two 50 Hz RC frames long, the switch at another position
TFMINI_MAX_CM = 1200  # the TFMini's far limit; further readings saturate there

# --- pure: values -------------------------------------------------------------------------


def lidar_reading(
    fault: Fault, distance_cm: int, strength: int, held: tuple[int, int], noise_m: float
) -> tuple[int, int]:
    """The (distance cm, strength) a faulty LIDAR sends for a true reading.

    ``held`` is the frame it sent last before the fault (lidar_stuck); ``noise_m`` a draw of
    unit-variance noise (lidar_noisy: times ``magnitude``). Other kinds pass the reading.
    """
    if fault.kind == "lidar_stuck":
        return held
    if fault.kind == "lidar_noisy":
        shifted = distance_cm + round(100.0 * fault.magnitude * noise_m)
        return min(max(shifted, 0), TFMINI_MAX_CM), strength
    if fault.kind == "lidar_opening":
        return min(distance_cm + round(100.0 * fault.magnitude), TFMINI_MAX_CM), strength
    return distance_cm, strength


def garbage_before(frame: bytes, rng: np.random.Generator) -> bytes:
    """A corrupt frame (header, bad checksum) and a truncated one to send before ``frame``.

    No garbage byte but the two headers is 0x59, and the 9 bytes from the truncated header into
    ``frame`` fail the checksum, so a parser that resynchronises one byte after a bad candidate
    drops exactly two candidates and still finds ``frame``.
    """
    payload = _bytes_without_header(rng, 6)
    corrupt = HEADER + payload
    bad_sum = (checksum(corrupt) + 1 + int(rng.integers(0, 200))) % 256
    corrupt += bytes([bad_sum if bad_sum != HEADER[0] else (bad_sum + 1) % 256])
    truncated = HEADER + _bytes_without_header(rng, int(rng.integers(1, 7)))
    while checksum((truncated + frame)[: FRAME_LEN - 1]) == (truncated + frame)[FRAME_LEN - 1]:
        truncated = HEADER + _bytes_without_header(rng, len(truncated) - len(HEADER))
    return corrupt + truncated


def _bytes_without_header(rng: np.random.Generator, n: int) -> bytes:
    values = rng.integers(0, 255, n)  # 0..254, then 0x59 moved to 255
    return bytes(255 if v == HEADER[0] else int(v) for v in values)


def glitched_channels(
    channels: Sequence[int], t_since: float, channel_map: ChannelMap = DEFAULT_CHANNELS
) -> tuple[int, ...]:
    """RC channels (us) with the mode switch flickering, ``t_since`` s into the glitch.

    Each FLICKER_PERIOD_S the switch reads, for FLICKER_DWELL_S, the next of the other two
    positions (a worn or bouncing switch); the rest of the time its real position.
    """
    i = channel_map.mode_switch - 1
    positions = list(channel_map.mode_us)
    real = min(positions, key=lambda us: abs(us - channels[i]))
    phase, n = math.fmod(t_since, FLICKER_PERIOD_S), int(t_since / FLICKER_PERIOD_S)
    if phase >= FLICKER_DWELL_S:
        return tuple(channels)
    others = [us for us in positions if us != real]
    out = list(channels)
    out[i] = others[n % len(others)]
    return tuple(out)


def thruster_commands(commands: Sequence[float], stuck: set[int]) -> list[float]:
    """Commands (-1..1, config order) as the thrusters act on them: stuck ones give zero."""
    return [0.0 if i in stuck else float(u) for i, u in enumerate(commands)]


def gust_force_ned(faults: Sequence[Fault], towards_wall: np.ndarray) -> np.ndarray:
    """The external force (N, world NED) of the active gusts: ``magnitude`` towards the wall."""
    newtons = sum(f.magnitude for f in faults if f.kind == "gust")
    return newtons * np.asarray(towards_wall, float)


def multipath_shift_ned(faults: Sequence[Fault], towards_wall: np.ndarray) -> np.ndarray:
    """The displacement (world NED, m) the active uwb_multipath faults give every UWB fix:
    ``magnitude`` (signed) along the wall (``along_wall``)."""
    metres = sum(f.magnitude for f in faults if f.kind == "uwb_multipath")
    return metres * along_wall(towards_wall)


def uwb_fix(
    fix: np.ndarray | None,
    faults: Sequence[Fault],
    towards_wall: np.ndarray,
    spike_direction: np.ndarray | None,
) -> np.ndarray | None:
    """A UWB fix (world NED, m) under the active faults: uwb_bias_step moves it ``magnitude``
    towards the wall; uwb_spikes moves it ``magnitude`` along ``spike_direction`` (a unit
    vector when this fix spikes, else None); uwb_multipath moves every fix alike
    (``multipath_shift_ned``)."""
    if fix is None:
        return None
    out = np.array(fix, float) + multipath_shift_ned(faults, towards_wall)
    for f in faults:
        if f.kind == "uwb_bias_step":
            out = out + f.magnitude * np.asarray(towards_wall, float)
        elif f.kind == "uwb_spikes" and spike_direction is not None:
            out = out + f.magnitude * spike_direction
    return out


def uwb_ranges(
    ranges: dict[int, float], faults: Sequence[Fault], spiked_anchor: int | None
) -> dict[int, float]:
    """Two-way ranges (m) under the active faults (ranges mode): uwb_bias_step lengthens every
    range by ``magnitude`` (an antenna-delay bias), uwb_spikes one anchor's (multipath)."""
    out = dict(ranges)
    for f in faults:
        for anchor in out:
            if f.kind == "uwb_bias_step" or (f.kind == "uwb_spikes" and anchor == spiked_anchor):
                out[anchor] += f.magnitude
    return out


def displaced_ranges(
    ranges: dict[int, float],
    shift_ned: np.ndarray,
    tag_ned: np.ndarray,
    anchors_ned: dict[int, np.ndarray],
) -> dict[int, float]:
    """Two-way ranges (m, by anchor id) as a tag seen shift_ned (world NED, m) from tag_ned
    (world NED, m) measures them: each changed by the change in its anchor's distance, so
    that the ranges agree with one displaced position (uwb_multipath in ranges mode)."""
    tag = np.asarray(tag_ned, float)
    moved = tag + np.asarray(shift_ned, float)

    def longer(i: int) -> float:
        return float(np.linalg.norm(moved - anchors_ned[i]) - np.linalg.norm(tag - anchors_ned[i]))

    return {i: r + longer(i) for i, r in ranges.items()}


# --- shells: the devices the sensor rig sends through -------------------------------------


class FaultyTfmini:
    """A TFMini on a stable path (a symlink) whose faults are set each loop (``faults``).

    lidar_port_lost closes the device (the driver's reads fail, as when USB is unplugged) and
    opens a new one on the same path when the fault ends; lidar_garbage writes a corrupt and a
    truncated frame before each good one.
    """

    def __init__(self, model: str, link: Path, rng: np.random.Generator):
        self.model, self.link, self._rng = model, link, rng
        self._device = TfminiDevice(model, link=link)
        self.path = str(link)
        self._faults: tuple[Fault, ...] = ()
        self._last = (0, 0)
        self._held = (0, 0)
        self.replugs = 0

    def set_faults(self, faults: tuple[Fault, ...]) -> None:
        kinds = {f.kind for f in faults}
        was = {f.kind for f in self._faults}
        if "lidar_port_lost" in kinds and "lidar_port_lost" not in was:
            self._device.close()
        elif "lidar_port_lost" in was and "lidar_port_lost" not in kinds:
            self._device = TfminiDevice(self.model, link=self.link)
            self.replugs += 1
        if "lidar_stuck" in kinds and "lidar_stuck" not in was:
            self._held = self._last
        self._faults = faults

    def send(self, distance_cm: int, strength: int, temperature_c: float = 25.0) -> None:
        for fault in self._faults:
            distance_cm, strength = lidar_reading(
                fault, distance_cm, strength, self._held, float(self._rng.standard_normal())
            )
        self._last = (distance_cm, strength)
        if any(f.kind == "lidar_garbage" for f in self._faults):
            frame = encode_frame(distance_cm & 0xFFFF, strength & 0xFFFF)
            self._device.send_raw(garbage_before(frame, self._rng))
        self._device.send(distance_cm, strength, temperature_c)

    def close(self) -> None:
        self._device.close()


class FaultyPozyx:
    """The sensor rig's Pozyx tag with the UWB faults applied to what it is told to serve."""

    def __init__(self, device: PozyxDevice, towards_wall: np.ndarray, period_s: float, rng):
        self._device, self._towards, self._period, self._rng = device, towards_wall, period_s, rng
        self._anchors = anchors_ned(device.uwb)
        self._tag: np.ndarray | None = None  # the rig's latest solution, before the faults
        self.path = device.path
        self.faults: tuple[Fault, ...] = ()

    def _spikes(self) -> bool:
        rate = sum(f.rate_hz for f in self.faults if f.kind == "uwb_spikes")
        return rate > 0 and self._rng.random() < rate * self._period

    def set_position_ned(self, p_ned) -> None:
        self._tag = p_ned
        direction = None
        if self._spikes():
            angle = self._rng.uniform(0.0, 2.0 * math.pi)  # horizontal: where the wall is
            direction = np.array([math.cos(angle), math.sin(angle), 0.0])
        self._device.set_position_ned(uwb_fix(p_ned, self.faults, self._towards, direction))

    def set_ranges(self, ranges_m: dict[int, float]) -> None:
        spiked = None
        if ranges_m and self._spikes():
            spiked = list(ranges_m)[int(self._rng.integers(len(ranges_m)))]
        ranges = uwb_ranges(ranges_m, self.faults, spiked)
        shift = multipath_shift_ned(self.faults, self._towards)
        if self._tag is not None and shift.any():
            ranges = displaced_ranges(ranges, shift, self._tag, self._anchors)
        self._device.set_ranges(ranges)

    def close(self) -> None:
        self._device.close()


class FaultInjector:
    """The scenario's faults on a SITL world's sensor rig, RC feed, thrusters and vehicle.

    Replaces the rig's devices with faulty ones (LIDARs on symlinks under ``link_dir``, so
    that a lost port comes back on the same path); call ``update`` with the active faults
    each loop, before the sensors emit.
    """

    def __init__(self, world, vehicle, rig, link_dir: Path, seed: int):
        self.vehicle, self.rig = vehicle, rig
        self.towards_wall = np.array(world.wall().normal, float)
        self._active: tuple[Fault, ...] = ()
        self._glitch_start: dict[Fault, float] = {}
        if rig is None:  # no simulated sensors (the virtual-world bridge synthesises them)
            return
        link_dir.mkdir(parents=True, exist_ok=True)
        for i, device in enumerate(rig.lidar_devices):
            device.close()
            rng = rng_for(seed, f"lidar{i}_faults")
            rig.lidar_devices[i] = FaultyTfmini(device.model, link_dir.resolve() / f"lidar{i}", rng)
        rig.pozyx = FaultyPozyx(
            rig.pozyx, self.towards_wall, rig.uwb_period_s, rng_for(seed, "uwb_faults")
        )

    def update(self, active: Sequence[Fault], t: float) -> None:
        """The faults active at scenario time t (s)."""
        self._active = tuple(active)
        if self.rig is not None:
            for i, device in enumerate(self.rig.lidar_devices):
                device.set_faults(tuple(f for f in active if f.index == i and "lidar_" in f.kind))
            self.rig.pozyx.faults = tuple(f for f in active if f.kind.startswith("uwb_"))
        self.vehicle.external_force_ned = gust_force_ned(active, self.towards_wall)
        self._glitch_start = {
            f: self._glitch_start.get(f, t) for f in active if f.kind == "mode_switch_glitch"
        }

    def rc_channels(self, channels: Sequence[int], t: float) -> tuple[int, ...]:
        """The transmitter's channels at scenario time t as the autopilot receives them."""
        for start in self._glitch_start.values():
            channels = glitched_channels(channels, t - start)
        return tuple(channels)

    def thrusters(self, commands: Sequence[float]) -> list[float]:
        stuck = {f.index for f in self._active if f.kind == "thruster_stuck"}
        return thruster_commands(commands, stuck)
