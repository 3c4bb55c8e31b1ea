"""The mock autopilot's supervision in flight: PX4's failsafes that it models (vision loss,
offboard loss, position loss), the end of a take-off, and the land detector with its
automatic disarm.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sim.mocks.control import Setpoint
from sim.mocks.px4_modes import Px4Mode

LANDED_HEIGHT_M, AIRBORNE_HEIGHT_M = 0.10, 0.30


class SupervisionMixin:
    """MockPx4's supervisor: ``_supervise(t)`` before each control step, ``_detect_landing(t)``
    after it."""

    def _supervise(self, t: float) -> None:
        """PX4's failsafes that the mock models: vision loss, offboard loss, take-off done."""
        if self.estimator.expire(t, float(self._param("EKF2_NOAID_TOUT")) * 1e-6):
            self._statustext(t, "Vision lost: no position estimate", mavlink.MAV_SEVERITY_WARNING)
        has_position = self.estimator.xy_valid
        if not self.armed:
            return  # PX4 only refuses to arm; failsafes act in flight
        if self.mode == Px4Mode.OFFBOARD:
            self._supervise_offboard(t, has_position)
        elif self.mode == Px4Mode.POSCTL and not has_position:
            self._set_mode(t, Px4Mode.ALTCTL, "Position lost")
        elif self.mode in (Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER) and not has_position:
            self._set_mode(t, Px4Mode.AUTO_LAND, "Position lost")
        elif self.mode == Px4Mode.AUTO_TAKEOFF and self._takeoff_reached():
            self._takeoff_done(t)

    def _supervise_offboard(self, t: float, has_position: bool) -> None:
        """Flavour hook: PX4 leaves OFFBOARD after COM_OF_LOSS_T without setpoints."""
        lost = t - self._sp_t > float(self._param("COM_OF_LOSS_T"))
        needs = isinstance(self._offboard_sp, Setpoint)
        if lost or (needs and not has_position):
            position = has_position and int(self._param("COM_OBL_RC_ACT")) == 0
            fallback = Px4Mode.POSCTL if position else Px4Mode.ALTCTL
            reason = "Offboard signal lost" if lost else "No position for offboard"
            self._set_mode(t, fallback, reason)

    def _takeoff_done(self, t: float) -> None:
        """Flavour hook: PX4 hovers in AUTO.LOITER at the take-off altitude."""
        self._set_mode(t, Px4Mode.AUTO_LOITER, "Takeoff done")
        self._hold = self._takeoff_target.copy()

    def _takeoff_reached(self) -> bool:
        return abs(self.estimator.position[2] - self._takeoff_target[2]) < 0.1

    def _detect_landing(self, t: float) -> None:
        on_ground = self._range_m < LANDED_HEIGHT_M and abs(self.estimator.velocity[2]) < 0.3
        if self._range_m > AIRBORNE_HEIGHT_M:
            self._airborne = True
        if not on_ground:
            self._landed_since = None
            return
        if self._landed_since is None:
            self._landed_since = t
        landed_for = t - self._landed_since
        if self.armed and self._airborne and landed_for > float(self._param("COM_DISARM_LAND")):
            self._airborne = False
            self._arm(t, False, "after landing")
