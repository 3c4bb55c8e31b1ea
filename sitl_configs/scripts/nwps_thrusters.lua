-- nwps: the side thrusters on ArduPilot, driven by the companion, stopped by the autopilot.
--
-- The companion sends the four thruster commands (-1..1, [[vehicle.thrusters]] order) at its
-- control rate (50 Hz) in one COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR (params 1-4), addressed to
-- the autopilot (so not forwarded to the ground station's radio). This script takes that
-- command from ArduPilot (which does not implement it) and sets each output (SERVO9..12) to
-- 1500 us + 500 us x command for TIMEOUT_MS only (SRV_Channels:set_output_pwm_chan_timeout).
-- The main loop counts that timeout down itself: when the companion dies, or this script
-- stops, the outputs fall back to their own function, Script 1..4 (SERVOn_FUNCTION 94..97),
-- held here at 0, which is SERVOn_TRIM (1500 us = stopped), within TIMEOUT_MS.
-- The same stream tells it that the companion lives: in GUIDED_NOGPS (the companion's mode)
-- without a command for COMPANION_TIMEOUT_MS, it hands the vehicle to the pilot in LOITER (or
-- ALT_HOLD if LOITER is refused: no position) rather than leave it holding attitude only
-- (ArduCopter's GUID_TIMEOUT levels it and lets it drift: 9.7 m in 39 s measured). Without
-- GNSS the vision went with the companion: FS_EKF_ACTION then takes ALT_HOLD.
-- Install: copy to the autopilot's APM/scripts/ (SITL: RUNDIR/scripts/), SCR_ENABLE 1, reboot.

local COMMAND_LONG = 76
local MAV_CMD_DO_SET_ACTUATOR = 187
local FIRST_OUTPUT = 9 -- SERVO9 = the first thruster
local FIRST_SCRIPT_FUNCTION = 94 -- Script 1
local THRUSTERS = 4
local TIMEOUT_MS = 200 -- 10 companion ticks at 50 Hz: a dead companion pushes no longer
local TRIM_US, RANGE_US = 1500, 500
local PERIOD_MS = 5
local COMPANION_TIMEOUT_MS = 1500 -- beyond GUID_TIMEOUT (1 s): ArduPilot has stopped following it
local GUIDED_NOGPS, LOITER, ALT_HOLD = 20, 5, 2
local last_command_ms = nil -- none yet: nothing to lose

for index = 1, THRUSTERS do
  SRV_Channels:set_output_scaled(FIRST_SCRIPT_FUNCTION + index - 1, 0)
end

mavlink:init(8, 1)
mavlink:register_rx_msgid(COMMAND_LONG)
mavlink:block_command(MAV_CMD_DO_SET_ACTUATOR)

-- COMMAND_LONG from the in-memory mavlink_message_t: 12 header bytes, then the payload
-- (param1..7 float, command uint16, target system, component, confirmation uint8);
-- MAVLink 2 strips trailing zero bytes: pad them back.
local function decode(message)
  local length = string.byte(message, 4)
  local payload = string.sub(message, 13, 12 + length) .. string.rep("\0", 33)
  return string.unpack("<fffffffI2", payload)
end

local function pulse_us(command)
  if command ~= command then -- NaN: stopped
    command = 0
  end
  command = math.max(-1, math.min(1, command))
  return math.floor(TRIM_US + RANGE_US * command + 0.5)
end

local function update()
  while true do
    local message = mavlink:receive_chan()
    if not message then
      break
    end
    local values = { decode(message) }
    if values[8] == MAV_CMD_DO_SET_ACTUATOR and values[7] == 0 then -- param7 0: set 1-6
      for index = 1, THRUSTERS do
        local output = FIRST_OUTPUT + index - 2 -- 0-based
        SRV_Channels:set_output_pwm_chan_timeout(output, pulse_us(values[index]), TIMEOUT_MS)
      end
      last_command_ms = millis()
    end
  end
  local silent = last_command_ms and (millis() - last_command_ms) > COMPANION_TIMEOUT_MS
  if silent and vehicle:get_mode() == GUIDED_NOGPS then
    local mode = vehicle:set_mode(LOITER) and "LOITER" or (vehicle:set_mode(ALT_HOLD) and "ALT_HOLD")
    gcs:send_text(2, "nwps: companion lost, " .. (mode or "no mode change"))
    last_command_ms = nil
  end
  return update, PERIOD_MS
end

gcs:send_text(6, "nwps thrusters: SERVO9-12, " .. TIMEOUT_MS .. " ms")
return update, PERIOD_MS
