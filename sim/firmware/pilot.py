"""The scenario's pilot and ground-station actions, played to a real autopilot: what a user
does with a transmitter and QGroundControl, timed by what the autopilot reports.

The scenario's clock stops while an action waits for its effect: arming until the autopilot
accepts it (asked again while its pre-arm checks refuse) and reports armed, take-off until it
is in the air and has finished its take-off, so that the pilot's switch to Auto-horizontal
comes after the take-off however long the firmware takes (PX4 needs 4-5 s after its local
position is valid before it takes off). The transmitter (RC_CHANNELS_OVERRIDE at 20 Hz) keeps
sending through the waits, with the sticks where the scenario has them at that moment. A
refused or timed-out action ends the flight with a PilotError naming it and the autopilot's
last words (its STATUSTEXTs). Where the firmware's take-off needs the throttle stick centred
(``autopilot.throttle_centred_until_airborne``: ArduCopter), the transmitter sends it centred
from the start until the take-off has finished, whatever the scenario's stick says then.
"""

from __future__ import annotations

import argparse
import threading
import time

from companion.usage import UsageError
from sim.firmware.gcs import Gcs, GcsError
from sim.scenario import GcsAction, Scenario, load_scenario, scenario_names

RC_PERIOD_S = 0.05
ARM_TIMEOUT_S = 20.0
ARM_RETRY_S = 1.0
TAKEOFF_TIMEOUT_S = 30.0
ARMING_SETTLE_S = {"px4": 0.0, "ardupilot": 2.0}  # ArduPilot ignores a take-off sooner
THROTTLE_CENTRE_US = 1500
PX4_GCS_URL = "udpout:127.0.0.1:18570"  # PX4 SITL's ground-station link (it sends to 14550)


class PilotError(Exception):
    """An action failed; the message names it and what the autopilot said."""


class FirmwarePilot:
    """``on_fault(kind)`` is told of each fault but rc_lost as it starts (companion_sigterm,
    _sigkill, the virtual sensors' uwb_outage, sensors_lost); rc_lost the pilot does itself
    (the transmitter falls silent)."""

    def __init__(
        self, scenario: Scenario, gcs: Gcs, autopilot, param_types: dict[str, int], on_fault=None
    ):
        self.scenario, self.gcs, self.autopilot = scenario, gcs, autopilot
        self.param_types = param_types
        self.on_fault = on_fault or (lambda kind: None)
        self._started: set = set()
        self.log: list[dict] = []  # one entry per action: t, command, result, waited_s
        self._scenario_t = -1.0
        self._lock = threading.Lock()
        self._taken_off = False  # the take-off action has finished

    def scenario_time(self) -> float:
        """The scenario's clock: -1 before the flight starts, frozen while an action waits."""
        with self._lock:
            return self._scenario_t

    def play(self, stop: threading.Event | None = None) -> None:
        stop = stop or threading.Event()
        actions = list(self.scenario.actions)
        clock = self.gcs.clock
        paused_s, start = 0.0, clock()
        while not stop.is_set():
            t = clock() - start - paused_s
            if t >= self.scenario.duration_s:
                break
            with self._lock:
                self._scenario_t = t
            self._start_faults(t)
            self._send_rc(t)
            while actions and t >= actions[0].t:
                waited = clock()
                self._do(actions.pop(0), t)
                paused_s += clock() - waited
            time.sleep(RC_PERIOD_S)

    def active_faults(self) -> str:
        t = self.scenario_time()
        return " ".join(f.kind for f in self.scenario.faults if f.active(t))

    def _start_faults(self, t: float) -> None:
        for fault in self.scenario.faults:
            if fault.active(t) and fault not in self._started:
                self._started.add(fault)
                if fault.kind != "rc_lost":  # the pilot's own
                    self.on_fault(fault.kind)

    def _send_rc(self, t: float) -> None:
        rc_lost = any(f.kind == "rc_lost" and f.active(t) for f in self.scenario.faults)
        if self.scenario.pilot is not None and not rc_lost:
            channels = self.scenario.pilot.channels_at(max(t, 0.0))
            if self.autopilot.throttle_centred_until_airborne and not self._taken_off:
                throttle = self.scenario.pilot.channel_map.throttle - 1
                channels = (*channels[:throttle], THROTTLE_CENTRE_US, *channels[throttle + 1 :])
            self.gcs.rc_override(channels)

    def _do(self, action: GcsAction, t: float) -> None:
        waited = self.gcs.clock()
        try:
            result = self._send(action)
        except GcsError as e:
            raise PilotError(f"{action.command} at t={t:.1f} s: {e}{self._said()}") from None
        self.log.append({
            "t": round(t, 2), "command": action.command, "result": result,
            "waited_s": round(self.gcs.clock() - waited, 2),
        })  # fmt: skip

    def _send(self, action: GcsAction) -> int:
        ap, gcs = self.autopilot, self.gcs
        if action.command == "arm":
            result = self._until_accepted("arm", lambda: ap.arm(gcs), ARM_TIMEOUT_S)
            self._wait(lambda: ap.armed(gcs), ARM_TIMEOUT_S, "armed")
            self.hold_sticks(ARMING_SETTLE_S[ap.name])
            return result
        if action.command == "takeoff":
            climb = action.altitude_m + self.scenario.initial_position_ned[2]  # above home
            result = self._accepted("takeoff", ap.takeoff(gcs, climb, self.param_types))
            self._wait(lambda: ap.takeoff_done(gcs), TAKEOFF_TIMEOUT_S, "take-off finished")
            self._taken_off = True
            return result
        if action.command == "land":
            return self._accepted("land", ap.land(gcs))
        return self._accepted("disarm", ap.disarm(gcs))

    def _until_accepted(self, what: str, send, timeout_s: float) -> int:
        """Arming is refused until the autopilot's checks pass (PX4: a second or so after its
        position is valid): asked again every ARM_RETRY_S until accepted."""
        deadline = self.gcs.clock() + timeout_s
        while (result := send()) != 0 and self.gcs.clock() < deadline:
            self.hold_sticks(ARM_RETRY_S)
        return self._accepted(what, result)

    def _accepted(self, what: str, result: int) -> int:
        if result != 0:  # MAV_RESULT_ACCEPTED
            raise GcsError(f"{what} refused (MAV_RESULT {result})")
        return result

    def _wait(self, done, timeout_s: float, what: str) -> None:
        deadline = self.gcs.clock() + timeout_s
        while not done():
            if self.gcs.clock() > deadline:
                raise GcsError(f"not {what} within {timeout_s:.0f} s")
            self.hold_sticks(RC_PERIOD_S)

    def hold_sticks(self, duration_s: float) -> None:
        """The transmitter goes on sending while an action waits (the sticks as they are)."""
        end = self.gcs.clock() + duration_s
        while self.gcs.clock() < end:
            self._send_rc(self.scenario_time())
            time.sleep(RC_PERIOD_S)

    def _said(self) -> str:
        texts = [text for _, _, text in self.gcs.statustexts[-4:]]
        return f" (autopilot: {' | '.join(texts)})" if texts else ""

    def land_and_disarm(self, timeout_s: float = 30.0) -> bool:
        """After the scenario: land if still flying, wait for the autopilot to disarm (both
        disarm on their own once landed). True once disarmed."""
        ap, gcs = self.autopilot, self.gcs
        if ap.armed(gcs) and ap.airborne(gcs) and ap.mode(gcs) != "LAND":
            ap.land(gcs)
        deadline = gcs.clock() + timeout_s
        while ap.armed(gcs) and gcs.clock() < deadline:
            self.hold_sticks(0.2)
        return not ap.armed(gcs)


def main(argv: list[str]) -> int:
    """`nwps pilot SCENARIO [--url URL] [--autopilot px4|ardupilot]`: a scenario's
    transmitter and ground-station actions to an autopilot SITL, with `nwps run
    --virtual-world SCENARIO` beside it; timed by what the autopilot reports
    (FirmwarePilot), then it lands and waits for the disarm."""
    from sim.firmware.autopilots import AUTOPILOTS

    parser = argparse.ArgumentParser(
        prog="nwps pilot",
        description="fly a scenario's transmitter (RC_CHANNELS_OVERRIDE) and ground-station "
        "actions against an autopilot SITL, with `nwps run --virtual-world SCENARIO` beside it",
    )
    parser.add_argument("scenario", help=f"one of: {', '.join(scenario_names())}, or a file")
    parser.add_argument("--url", default=PX4_GCS_URL, help=f"pymavlink URL (default {PX4_GCS_URL})")
    parser.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default="px4")
    parser.add_argument("--system-id", type=int, default=1, help="the autopilot's MAV_SYS_ID")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    autopilot = AUTOPILOTS[args.autopilot]()
    gcs = Gcs(args.url, bytewise_params=autopilot.bytewise_params, target_system=args.system_id)
    print(f"nwps pilot: {scenario.name}, {scenario.duration_s:.0f} s, to {args.url}")
    try:
        gcs.wait_for(lambda: gcs.newest("HEARTBEAT") is not None, 30.0, "autopilot heartbeat")
        types = {name: kind for name, (_, kind) in gcs.fetch_params().items()}
        pilot = FirmwarePilot(scenario, gcs, autopilot, types)
        pilot.play()
        disarmed = pilot.land_and_disarm()
    except (GcsError, PilotError) as e:
        raise UsageError(str(e)) from None
    finally:
        gcs.close()
    print(f"nwps pilot: {len(pilot.log)} actions, " + ("disarmed" if disarmed else "still armed"))
    return 0
