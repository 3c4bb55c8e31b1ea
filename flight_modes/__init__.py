"""Flight modes: pure logic from RC_CHANNELS and the estimates to mode, references and setpoints.

rc (sticks, mode switch, RC loss), modes (the state machine), altitude (thrust for level
offboard flight), tilt (horizontal force as attitude, for propulsion = "tilt"), settings
(the [modes] configuration). No I/O and no clocks: the companion shell calls these.
"""
