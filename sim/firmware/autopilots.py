"""What differs between the real firmwares for the runner (`nwps sitl`): how a ground
station arms, takes off and lands them, what tells that each has happened, which parameter
files configure them and how those take effect, their physics truth, and what the
companion's configuration takes from them. Everything else in sim/firmware is shared.
"""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink import mavutil

from companion import ardupilot as ardupilot_modes
from companion import px4 as px4_modes
from companion.config import DEFAULT_CONFIG
from sim.firmware.gcs import Gcs
from sim.firmware.launch import Firmware
from sim.firmware.px4_physics import HOME

mav = mavutil.mavlink
CONFIGS = Path(__file__).resolve().parents[2] / "sitl_configs"
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_ON_GROUND = 1
ESTIMATOR_HORIZONTAL = 2 | 8  # ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_POS_HORIZ_REL


class _Vehicle:
    """What both firmwares report alike: armed in the heartbeat, landed state in
    EXTENDED_SYS_STATE, arming by command."""

    config = DEFAULT_CONFIG  # the companion's vehicle configuration for this firmware
    param_passes = 1  # loads of the parameter files, a restart after the first
    save_params_command = True  # MAV_CMD_PREFLIGHT_STORAGE before the restart
    estimator_message = "ESTIMATOR_STATUS"
    # the pilot's throttle centred until the take-off has finished, whatever the scenario says
    throttle_centred_until_airborne = False

    @staticmethod
    def prepare(firmware: Firmware) -> None:
        """Anything the firmware needs in its RUNDIR before it starts."""

    def mode(self, gcs: Gcs) -> str:
        """The mode in the newest heartbeat, by this firmware's table (mode_name)."""
        hb = gcs.newest("HEARTBEAT")
        return "UNKNOWN" if hb is None else self.mode_name(hb.custom_mode)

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

    def arm(self, gcs: Gcs) -> int:
        return gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, gcs: Gcs) -> int:
        return gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    @staticmethod
    def prearm_passed(gcs: Gcs) -> bool:
        """SYS_STATUS health bit MAV_SYS_STATUS_PREARM_CHECK (both firmwares set it)."""
        status = gcs.newest("SYS_STATUS", 2.0)
        return status is not None and bool(
            status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        )


class Px4(_Vehicle):
    """PX4 v1.16 SITL with SIH: the project's parameters, then a restart (EKF2 takes its
    aiding sources at start), take-off to MIS_TAKEOFF_ALT where it stands (NaN lat/lon)."""

    name = "px4"
    bytewise_params = True
    truth_message = "HIL_STATE_QUATERNION"
    param_files = (CONFIGS / "px4_nwps.params", CONFIGS / "px4_sih.params")
    restart_after_params = True
    # Streams the runner reads, at the rates it wants them (Hz).
    streams = {
        "ESTIMATOR_STATUS": (230, 10.0),
        "EXTENDED_SYS_STATE": (245, 5.0),
        "LOCAL_POSITION_NED": (32, 10.0),
    }

    mode_name = staticmethod(px4_modes.mode_name)

    @staticmethod
    def horizontal_ratio(message) -> float:
        return message.pos_horiz_ratio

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

    def ready(self, gcs: Gcs) -> bool:
        """Ready to arm, as PX4 reports it: the vision fused and its pre-arm checks passed
        (SYS_STATUS health bit MAV_SYS_STATUS_PREARM_CHECK, about 1 s after the vision)."""
        status = gcs.newest("ESTIMATOR_STATUS", 1.0)
        return status is not None and Px4.vision_fused(status) and self.prearm_passed(gcs)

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


# arducopter-sitl's --home (SITL_HOME, its default): where SITL puts the vehicle, so the EKF
# origin the companion sends (there is no GPS)
ARDUCOPTER_SITL_HOME = (43.3336, -8.4115, 0.0)
# EKF_STATUS_REPORT flags: horizontal velocity, relative horizontal position; constant position
# mode = no aiding at all
EKF_VELOCITY_HORIZ, EKF_POS_HORIZ_REL, EKF_CONST_POS_MODE = 2, 8, 128
USING_VISION = "is using external nav data"  # EKF3's STATUSTEXT


class ArduPilot(_Vehicle):
    """ArduCopter 4.7.0-dev SITL (its built-in quad): the thruster script in RUNDIR/scripts;
    the parameters in two passes (VISO_* and SCR_* exist only after VISO_TYPE / SCR_ENABLE and
    a restart); armed in LOITER with the throttle centred (RC_OPTIONS 32), a take-off with a
    finite altitude 2 s after arming (sim/firmware/pilot.py; NaN stops the SITL, a sooner one
    never spools up); landing in LAND."""

    name = "ardupilot"
    bytewise_params = False
    truth_message = "SIM_STATE"
    config = CONFIGS / "x930_ardupilot.toml"
    param_files = (CONFIGS / "ardupilot_nwps.parm", CONFIGS / "ardupilot_sitl.parm")
    restart_after_params = True
    param_passes = 2
    # ArduPilot stores each PARAM_SET as it takes it, and refuses PREFLIGHT_STORAGE's write
    # (MAV_RESULT_DENIED, measured); the runner checks the values after the restart anyway.
    save_params_command = False
    estimator_message = "EKF_STATUS_REPORT"
    # A NAV_TAKEOFF in LOITER never leaves the ground when the motors have not spooled up
    # before it (ArduCopter master, ArduPilot PR #34440 "Copter: Fix takeoff in LOITER,
    # ALT_HOLD via mavlink takeoff command", open): armed with the throttle at the bottom (the
    # final test's stick), they idle at 1000 us and the take-off asks for full throttle in vain
    # ("Potential Thrust Loss", measured with SITL's own quad and with the nwps physics). With
    # the stick centred from arming the motors spool up and the take-off climbs.
    throttle_centred_until_airborne = True
    streams = {
        "EKF_STATUS_REPORT": (193, 10.0),
        "EXTENDED_SYS_STATE": (245, 5.0),
        "SYS_STATUS": (1, 2.0),
        "LOCAL_POSITION_NED": (32, 10.0),
    }

    @staticmethod
    def prepare(firmware: Firmware) -> None:
        scripts = firmware.rundir / "scripts"
        scripts.mkdir(parents=True, exist_ok=True)
        for script in sorted((CONFIGS / "scripts").glob("*.lua")):
            (scripts / script.name).write_text(script.read_text())

    mode_name = staticmethod(ardupilot_modes.mode_name)

    @staticmethod
    def horizontal_ratio(message) -> float:
        return message.pos_horiz_variance  # the innovation test ratio, as PX4's

    @staticmethod
    def vision_fused(message) -> bool:
        """EKF_STATUS_REPORT: a horizontal velocity and relative position, not the constant
        position of no aiding, the position innovations within their gate."""
        flags = message.flags
        wanted = EKF_VELOCITY_HORIZ | EKF_POS_HORIZ_REL
        return (
            flags & wanted == wanted
            and not flags & EKF_CONST_POS_MODE
            and math.isfinite(message.pos_horiz_variance)
            and message.pos_horiz_variance < 1.0
        )

    def ready(self, gcs: Gcs) -> bool:
        """EKF3 has said it uses the vision, its report agrees, the pre-arm checks passed."""
        said = any(USING_VISION in text for _, _, text in gcs.statustexts)
        status = gcs.newest("EKF_STATUS_REPORT", 1.0)
        return said and status is not None and self.vision_fused(status) and self.prearm_passed(gcs)

    def arm(self, gcs: Gcs) -> int:
        """In LOITER (the pilot's mode the companion hands back to), then arm."""
        result = self.set_mode(gcs, "LOITER")
        return result if result != mav.MAV_RESULT_ACCEPTED else super().arm(gcs)

    @staticmethod
    def set_mode(gcs: Gcs, mode: str) -> int:
        number, _ = ardupilot_modes.COPTER_MODES[mode]
        custom = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return gcs.command(mav.MAV_CMD_DO_SET_MODE, custom, number)

    def takeoff(self, gcs: Gcs, climb_m: float, _types: dict[str, int]) -> int:
        """User take-off in LOITER: param7 m above home, finite."""
        if not math.isfinite(climb_m) or climb_m <= 0:
            raise ValueError(f"take-off altitude must be finite and positive, got {climb_m}")
        return gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, climb_m)

    def takeoff_done(self, gcs: Gcs) -> bool:
        """ArduCopter reports MAV_LANDED_STATE_TAKEOFF until its take-off has finished."""
        return self.airborne(gcs)

    def land(self, gcs: Gcs) -> int:
        return self.set_mode(gcs, "LAND")

    @staticmethod
    def companion_link(_params: dict[str, tuple[float, int]]) -> dict:
        return {"autopilot": "ardupilot", "ekf_origin": list(ARDUCOPTER_SITL_HOME)}

    @staticmethod
    def companion_vehicle(params: dict[str, tuple[float, int]]) -> dict:
        """SITL's quad flies by tilting (no side thrusters), hovering at MOT_THST_HOVER."""
        return {
            "vehicle": {"propulsion": "tilt"},
            "modes": {"altitude": {"hover_thrust": params["MOT_THST_HOVER"][0]}},
        }


class ArduPilotNwpsPhysics(ArduPilot):
    """The same ArduCopter flying the project's simulator through SITL's JSON interface
    (sim/firmware/ardupilot_physics.py): the configuration's own vehicle with its thrusters
    (SERVO9-12 from the Lua script), the X930 as a quad X (ardupilot_nwps_physics.parm:
    the frame, the motors' thrust curve and hover, the physics rate); the truth is the
    simulator's, not SIM_STATE."""

    truth_message = None
    param_files = (*ArduPilot.param_files, CONFIGS / "ardupilot_nwps_physics.parm")

    @staticmethod
    def companion_vehicle(params: dict[str, tuple[float, int]]) -> dict:
        """Its own thrusters; hovering at MOT_THST_HOVER."""
        return {"modes": {"altitude": {"hover_thrust": params["MOT_THST_HOVER"][0]}}}


AUTOPILOTS = {"px4": Px4, "ardupilot": ArduPilot}
# --physics: the firmware's own (SIH, SITL's quad) or the project's simulator.
PHYSICS = {
    "builtin": AUTOPILOTS,
    "nwps": {"px4": Px4NwpsPhysics, "ardupilot": ArduPilotNwpsPhysics},
}
