"""The mock autopilots: PX4 (``px4``) and ArduCopter (``ardupilot``) stand-ins speaking MAVLink 2
on loopback UDP, flying the simulated vehicle, for the tests and `nwps mock-autopilot`."""
