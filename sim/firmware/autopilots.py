"""What differs between the real firmwares for the runner (`nwps sitl`): how a ground
station arms, takes off and lands them, what tells that each has happened, which parameter
files configure them and how those take effect, their physics truth, and what the
companion's configuration takes from them. Everything else in sim/firmware is shared.
"""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink import mavutil

from companion import px4 as px4_modes
from sim.firmware.gcs import Gcs
from sim.firmware.px4_physics import HOME

mav = mavutil.mavlink
CONFIGS = Path(__file__).resolve().parents[2] / "sitl_configs"
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_ON_GROUND = 1
ESTIMATOR_HORIZONTAL = 2 | 8  # ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_POS_HORIZ_REL


class Px4:
    """PX4 v1.16 SITL with SIH: the project's parameters, then a restart (EKF2 takes its
    aiding sources at start), take-off to MIS_TAKEOFF_ALT where it stands (NaN lat/lon)."""

    name = "px4"
    bytewise_params = True
    truth_message = "HIL_STATE_QUATERNION"
    param_files = (CONFIGS / "px4_nwps.params", CONFIGS / "px4_sih.params")
    restart_after_params = True
    # Streams the runner reads, at the rates it wants them (Hz).
    streams = {"ESTIMATOR_STATUS": (230, 10.0), "EXTENDED_SYS_STATE": (245, 5.0)}

    @staticmethod
    def mode(gcs: Gcs) -> str:
        hb = gcs.newest("HEARTBEAT")
        return "UNKNOWN" if hb is None else px4_modes.mode_name(hb.custom_mode)

    @staticmethod
    def armed(gcs: Gcs) -> bool:
        hb = gcs.newest("HEARTBEAT", 3.0)
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    @staticmethod
    def landed_state(gcs: Gcs) -> int:
        state = gcs.newest("EXTENDED_SYS_STATE", 2.0)
        return 0 if state is None else state.landed_state

    def airborne(self, gcs: Gcs) -> bool:
        return self.landed_state(gcs) == MAV_LANDED_STATE_IN_AIR

    @staticmethod
    def vision_fused(message) -> bool:
        """ESTIMATOR_STATUS: a horizontal velocity and relative position (GNSS off: from the
        vision alone), the position innovations within their gate. (PX4 v1.16 sets bit 128,
        "constant position mode", in every report, with or without aiding: not a sign.)"""
        flags = message.flags
        return (
            flags & ESTIMATOR_HORIZONTAL == ESTIMATOR_HORIZONTAL
            and math.isfinite(message.pos_horiz_ratio)
            and message.pos_horiz_ratio < 1.0
        )

    @staticmethod
    def ready(gcs: Gcs) -> bool:
        """Ready to arm, as PX4 reports it: the vision fused and its pre-arm checks passed
        (SYS_STATUS health bit MAV_SYS_STATUS_PREARM_CHECK, about 1 s after the vision)."""
        status, sys_status = gcs.newest("ESTIMATOR_STATUS", 1.0), gcs.newest("SYS_STATUS", 2.0)
        return (
            status is not None
            and Px4.vision_fused(status)
            and sys_status is not None
            and bool(sys_status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
        )

    def arm(self, gcs: Gcs) -> int:
        return gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, gcs: Gcs) -> int:
        return gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def takeoff(self, gcs: Gcs, climb_m: float, types: dict[str, int]) -> int:
        """MIS_TAKEOFF_ALT = the climb, then NAV_TAKEOFF here (NaN lat/lon: 0, 0 is a place)."""
        gcs.set_param("MIS_TAKEOFF_ALT", climb_m, types["MIS_TAKEOFF_ALT"])
        nan = math.nan
        return gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)

    def takeoff_done(self, gcs: Gcs) -> bool:
        """In the air and the take-off finished (PX4 then holds: AUTO.LOITER)."""
        return self.airborne(gcs) and self.mode(gcs) == "HOLD"

    def land(self, gcs: Gcs) -> int:
        nan = math.nan
        return gcs.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    @staticmethod
    def companion_link(params: dict[str, tuple[float, int]]) -> dict:
        """The [link] the companion needs here: the EKF origin where SIH puts the vehicle,
        the system id of this instance."""
        lat, lon, alt = (params[f"SIH_LOC_{k}"][0] for k in ("LAT0", "LON0", "H0"))
        system_id = int(params["MAV_SYS_ID"][0])
        return {"autopilot": "px4", "ekf_origin": [lat, lon, alt], "autopilot_system_id": system_id}

    @staticmethod
    def companion_vehicle(params: dict[str, tuple[float, int]]) -> dict:
        """SIH flies a quad by tilting (no side thrusters), of SIH_MASS, hovering at
        MPC_THR_HOVER."""
        return {
            "vehicle": {"propulsion": "tilt", "mass_kg": params["SIH_MASS"][0]},
            "modes": {"altitude": {"hover_thrust": params["MPC_THR_HOVER"][0]}},
        }


class Px4NwpsPhysics(Px4):
    """The same PX4 flying the project's simulator through simulator_mavlink (sim/firmware/
    px4_physics.py): the configuration's own vehicle with its thrusters (MAIN 5-8, Actuator
    Set 1-4), the EKF origin at the simulator's home; the truth is the simulator's."""

    truth_message = None

    @staticmethod
    def companion_link(params: dict[str, tuple[float, int]]) -> dict:
        system_id = int(params["MAV_SYS_ID"][0])
        return {"autopilot": "px4", "ekf_origin": list(HOME), "autopilot_system_id": system_id}

    @staticmethod
    def companion_vehicle(params: dict[str, tuple[float, int]]) -> dict:
        return {"modes": {"altitude": {"hover_thrust": params["MPC_THR_HOVER"][0]}}}


AUTOPILOTS = {"px4": Px4}
# --physics: the firmware's own (SIH, SITL's quad) or the project's simulator.
PHYSICS = {"builtin": AUTOPILOTS, "nwps": {"px4": Px4NwpsPhysics}}
