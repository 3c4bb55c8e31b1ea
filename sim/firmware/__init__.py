"""The real autopilot firmwares as the companion's counterpart: PX4 v1.16 SITL and ArduCopter
SITL from ``../shared/sitl/`` (or a user's own build), started, configured over MAVLink as a
user would, flown by a scripted pilot that waits for what the autopilot reports, and judged
from their own telemetry beside the simulator's truth (`nwps sitl px4|ardupilot`)."""
