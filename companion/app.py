"""The companion's imperative shell: serial ports, the autopilot link, the clock, the logs.

One asyncio loop owns every deadline:
- the LIDAR UARTs are polled every ``poll_period_s``; a control tick runs as soon as a LIDAR
  frame arrives once the control period has elapsed (so the latency from frame to thruster
  command is one tick's work, not up to a period), or on the timer if the LIDARs fall silent,
  so that failsafes still run;
- the Pozyx tag is a request/response device: a worker thread polls it and hands readings
  over through a deque;
- mode requests that wait for an ack (offboard start, mode restore) run as tasks beside the
  loop, one at a time; the mode machine sees their effect in the autopilot's reported mode.

Whatever ends the run (SIGINT, SIGTERM, the duration, an exception), ``_safe_stop`` zeroes the
thrusters and leaves OFFBOARD for the pilot's mode before exit.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import math
import signal
import threading
import time
from pathlib import Path

from companion.config import CompanionConfig
from companion.core import CompanionCore, LinkInputs, TickResult
from companion.link import AutopilotLink, LinkError
from companion.logger import EventLog, TickLog
from companion.outputs import make_thruster_output
from flight_modes.modes import Request
from sensors.readings import AccelSample, AttitudeSample
from sensors.serial_readers import PozyxReader, TfminiReader

LIDAR_FRAME_S = 0.01  # TFMini frames at 100 Hz
REQUEST_RETRY_S = 0.5  # a refused mode request is asked again after this
WARM_UP_S = 3.0  # after connecting, wait this long at most for RC and attitude before ticking


class Companion:
    def __init__(self, config: CompanionConfig, log_dir: Path, *, clock=time.monotonic):
        self.config = config
        self.clock = clock
        self.core = CompanionCore(config)
        self.settings = self.core.link
        self.link = AutopilotLink(self.settings.url, clock=clock, settings=self.settings)
        self.fallback_mode = self.settings.flavour.fallback_mode
        self.lidars = [
            TfminiReader(m.port, m.baudrate, m.model, index=i) for i, m in enumerate(config.lidars)
        ]
        self.uwb = PozyxReader(config.uwb.port, config.uwb.baudrate, config.uwb, config.uwb.mode)
        self.uwb_queue: collections.deque = collections.deque(maxlen=64)
        self.events = EventLog(log_dir / "events.jsonl")
        self.ticks = TickLog(log_dir / "ticks.csv", self.core.log_columns)
        self.output = None
        self.stop = asyncio.Event()
        self._request_task: asyncio.Task | None = None
        self._next_request_t = -math.inf
        self._last_send_error = ""
        self._last_tick = -math.inf
        self._newest_lidar_t = -math.inf
        self._attitude_t = -math.inf
        self._accel_t = -math.inf
        self._telemetry_tick = 0
        self._telemetry_every = max(
            1, round(self.settings.control_rate_hz / self.settings.telemetry_rate_hz)
        )

    # --- run ------------------------------------------------------------------------------

    async def run(self, duration_s: float | None = None) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._on_signal, sig)
        self.events.write(self.clock(), "start", url=self.link.url)
        try:
            await self.link.connect(self.settings.connect_timeout_s)
        except LinkError as e:
            self.events.write(self.clock(), "error", message=str(e))
            self._close_logs()
            raise
        self.output = make_thruster_output(self.config, self.link)
        self.events.write(self.clock(), "connected")
        worker = threading.Thread(target=self._uwb_worker, name="pozyx", daemon=True)
        worker.start()
        end = math.inf if duration_s is None else self.clock() + duration_s
        code = 0
        # Start-up's objects (modules, solvers, MAVSDK) out of the garbage collector's sight:
        # a full collection then scans what the loop made since, not ~40k objects (10-15 ms
        # idle, more on a busy machine, landing inside a tick).
        gc.freeze()
        try:
            await self._loop(end)
        except Exception as e:  # the vehicle must be made safe whatever went wrong
            self.events.write(self.clock(), "exception", message=f"{type(e).__name__}: {e}")
            code = 1
        finally:
            self.stop.set()
            await self._safe_stop()
            worker.join(timeout=1.0)
            self._close_logs()
        return code

    def _on_signal(self, sig) -> None:
        self.events.write(self.clock(), "signal", name=signal.Signals(sig).name)
        self.stop.set()

    async def _loop(self, end: float) -> None:
        period = 1.0 / self.settings.control_rate_hz
        warm_up_end = self.clock() + WARM_UP_S
        while not self.stop.is_set() and self.clock() < end:
            now = self.clock()
            fresh_lidar = self._read_sensors(now)
            if now < warm_up_end and not self._link_heard_fully():
                await asyncio.sleep(self.settings.poll_period_s)
                continue
            since = now - self._last_tick
            # On a LIDAR frame once the period is nearly up (frames come every 10 ms, so the
            # tick lands on every other one at 50 Hz); on the timer if they stop coming.
            if (
                fresh_lidar and since >= period - LIDAR_FRAME_S / 2
            ) or since >= period + LIDAR_FRAME_S:
                self._tick(now, on_lidar=fresh_lidar)
            await asyncio.sleep(self.settings.poll_period_s)

    def _link_heard_fully(self) -> bool:
        """RC_CHANNELS and attitude have arrived once: before that, right after connecting, a
        tick would take their absence for a failsafe."""
        return self.link.state.rc_channels != () and self.link.state.attitude is not None

    def _read_sensors(self, now: float) -> bool:
        fresh = False
        for reader in self.lidars:
            for sample in reader.poll(now):
                self.core.on_lidar(sample)
                fresh = True
                self._newest_lidar_t = max(self._newest_lidar_t, sample.t)
        while self.uwb_queue:
            self.core.on_uwb(self.uwb_queue.popleft())
        state = self.link.state
        if state.attitude is not None and state.attitude_t > self._attitude_t:
            self._attitude_t = state.attitude_t
            self.core.on_attitude(AttitudeSample(state.attitude_t, *state.attitude))
        # after the attitude: the estimator rotates the accelerometer with the newest one
        if state.accel_frd is not None and state.accel_t > self._accel_t:
            self._accel_t = state.accel_t
            self.core.on_accel(AccelSample(state.accel_t, state.accel_frd))
        return fresh

    def _uwb_worker(self) -> None:
        period = 1.0 / self.config.uwb.rate_hz
        while not self.stop.is_set():
            started = self.clock()
            self.uwb_queue.extend(self.uwb.poll(started))
            time.sleep(max(0.0, period - (self.clock() - started)))

    # --- one control tick -----------------------------------------------------------------

    def _tick(self, now: float, *, on_lidar: bool = False, stopping: bool = False) -> TickResult:
        s = self.link.state
        inputs = LinkInputs(
            t=now,
            flight_mode=s.flight_mode,
            armed=s.armed,
            in_air=s.in_air,
            heartbeat_t=s.heartbeat_t,
            rc_channels=s.rc_channels,
            rc_t=s.rc_t,
            rc_receiver_ok=s.rc_receiver_ok is not False,
            local_ned=s.local_ned,
            local_t=s.local_t,
            stopping=stopping,
        )
        result = self.core.tick(inputs)
        self._apply(result, now, stopping=stopping)
        if s.last_send_error != self._last_send_error:  # log the first of each new kind
            self._last_send_error = s.last_send_error
            self.events.write(now, "send_error", message=s.last_send_error, counts=s.send_errors)
        self._last_tick = now
        # Frame-to-command latency, for ticks a LIDAR frame triggered (timer ticks have none).
        latency_ms = 1000.0 * (self.clock() - self._newest_lidar_t) if on_lidar else math.nan
        self.ticks.write({**result.log_row, "loop_latency_ms": latency_ms})
        return result

    def _apply(self, result: TickResult, now: float, *, stopping: bool = False) -> None:
        link = self.link
        link.keep_ekf_origin(now)
        link.keep_imu_stream(now)
        self.output.send(result.thruster_commands)
        if result.attitude_setpoint is not None:
            link.send_attitude_setpoint(*result.attitude_setpoint)
        e = result.estimate
        if result.vision_ok:
            link.send_vision(
                int(e.t * 1e6), e.position_ned, e.yaw_rad, e.covariance_ned, e.reset_counter
            )
        for text in result.statustexts:
            link.send_statustext(int(text.severity), text.text)
            self.events.write(now, "statustext", severity=int(text.severity), text=text.text)
        for failsafe in result.failsafes:
            self.events.write(now, "failsafe", reason=failsafe)
        self._telemetry(result, now)
        idle = self._request_task is None or self._request_task.done()
        # The last tick's hand-back is _safe_stop's: one mode change, the exit's own choice
        if result.request is not None and idle and now >= self._next_request_t and not stopping:
            self._next_request_t = now + REQUEST_RETRY_S
            self._request_task = asyncio.ensure_future(self._request(*result.request))

    def _telemetry(self, result: TickResult, now: float) -> None:
        """Ground-station telemetry at telemetry_rate_hz: the ranges and the NWPS values."""
        self._telemetry_tick += 1
        if self._telemetry_tick % self._telemetry_every:
            return
        boot_ms = int(now * 1000) & 0xFFFFFFFF
        for i, range_m in enumerate(result.lidar_ranges_m):
            self.link.send_distance_sensor(i, range_m, boot_ms)
        e = result.estimate
        for name, value in (
            ("nwps_dist", e.wall_distance_m),
            ("nwps_yaw", e.wall_yaw_rad),
            ("nwps_sigma", e.sigma_m),
        ):
            if math.isfinite(value):
                self.link.send_named_float(name, value, boot_ms)

    async def _request(self, kind: Request, restore_mode: str) -> None:
        try:
            if kind == Request.ENTER_OFFBOARD:
                await self.link.start_offboard()
            else:  # a position mode is refused without a position estimate: fall back
                await self._set_first_accepted(self._hand_back_modes(restore_mode))
            self.events.write(self.clock(), "request", request=kind, restore=restore_mode, ok=True)
        except LinkError as e:
            self.events.write(self.clock(), "request", request=kind, ok=False, message=str(e))

    def _hand_back_modes(self, restore_mode: str) -> tuple[str, ...]:
        """The pilot's mode, then the flavour's fallback (PX4 ALTCTL, ArduCopter ALT_HOLD)."""
        fallback = self.fallback_mode
        return (restore_mode,) + ((fallback,) if restore_mode != fallback else ())

    async def _set_first_accepted(self, modes: tuple[str, ...]) -> str:
        """DO_SET_MODE to the first of modes the autopilot accepts; LinkError if none."""
        for mode in modes:
            try:
                await self.link.set_mode(mode)
                return mode
            except LinkError as e:
                self.events.write(self.clock(), "mode_refused", mode=mode, message=str(e))
        raise LinkError(f"no mode of {', '.join(modes)} accepted")

    # --- stopping -------------------------------------------------------------------------

    async def _safe_stop(self) -> None:
        """Thrusters to zero, then hand the autopilot back to the pilot's mode if we held it."""
        if self.output is None:
            return
        with contextlib.suppress(Exception):  # the last tick tells the mode machine and the log
            self._tick(self.clock(), stopping=True)
        zeros = [0.0] * len(self.config.vehicle.thrusters)
        for _ in range(3):  # datagrams can be lost: repeat the zero command
            self.output.send(zeros)
            await asyncio.sleep(0.02)
        restore = self._exit_mode()
        if restore:
            with contextlib.suppress(LinkError, asyncio.TimeoutError):
                restore = await asyncio.wait_for(
                    self._set_first_accepted(self._hand_back_modes(restore)), timeout=5.0
                )
            self.events.write(self.clock(), "left_offboard", mode=restore)
        self.output.close()
        self.events.write(self.clock(), "counters", **self._counters())
        self.events.write(self.clock(), "stopped", ticks=self.ticks.rows)
        await self.link.close()

    def _exit_mode(self) -> str:
        """The mode to leave the autopilot in as we exit ("" = leave it alone): the pilot's
        if we hold it in OFFBOARD; but without GNSS ([link].ekf_origin) our vision is its only
        position and ends with us, so a flying vehicle in a position mode goes to the
        fallback (PX4 ALTCTL) now, not to a failsafe descent later. Not where that failsafe
        is the fallback itself (ArduCopter: Flavour.position_loss_descends)."""
        mode, state = self.link.state.flight_mode, self.link.state
        flavour = self.settings.flavour
        vision_only = self.settings.ekf_origin is not None and flavour.position_loss_descends
        if vision_only and state.armed and mode in flavour.position_modes:
            return self.fallback_mode
        return self.core.restore_mode_if_offboard(mode)

    def _counters(self) -> dict:
        """What the drivers dropped and the link refused over the run."""
        lidars = [
            {
                "port": r.port,
                "frames_ok": r.parser.frames_ok,
                "frames_dropped": r.parser.frames_dropped,
                "bytes_skipped": r.parser.bytes_skipped,
                "invalid": dict(r.parser.invalid_readings),
                "disconnects": r.disconnects,
            }
            for r in self.lidars
        ]
        uwb = {"failed_polls": self.uwb.failed_polls, "errors": self.uwb.errors}
        link = {
            "received": dict(self.link.state.counters),
            "send_errors": self.link.state.send_errors,
        }
        return {"lidars": lidars, "uwb": uwb, "link": link}

    def _close_logs(self) -> None:
        self.ticks.close()
        self.events.close()
