"""The setpoint types the controllers take and the stream that carries them (pure).

:class:`TiltSetpoint` is the inner loop's setpoint (tilt references, yaw rate, climb or thrust),
whatever made it: the sticks, an offboard attitude target, the position controller.
:class:`SetpointStream` keeps the newest accepted setpoint of one source and its proof of life.
"""
from __future__ import annotations

from dataclasses import dataclass

from fc_firmware.control.position import Setpoint


@dataclass(frozen=True)
class TiltSetpoint:
    """An attitude-level setpoint: tilt references, yaw rate, and the vertical channel as either a
    climb rate for the paper's height loop or a collective thrust from the position loops."""

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    climb_m_s: float = 0.0          # up positive
    thrust_n: float | None = None   # set: u1 [N] directly (the height loop is not used)


class SetpointRejected(ValueError):
    """A setpoint that must not reach the controller (the message says why)."""


class SetpointStream:
    """The newest accepted setpoint and its proof of life (simulation time, us). Sticks give tilt
    setpoints; an offboard stream either kind (the newest wins)."""

    def __init__(self) -> None:
        self.setpoint: TiltSetpoint | Setpoint = TiltSetpoint()
        self.last_us: int | None = None
        self.source = ""
        self.lost = False
        self.accepted = 0
        self.rejected = 0

    def accept(self, sp: TiltSetpoint | Setpoint, now_us: int, source: str) -> None:
        self.setpoint, self.last_us, self.source, self.lost = sp, now_us, source, False
        self.accepted += 1

    def clear(self) -> None:
        """Forget the setpoint (a failsafe took over): only a new one makes the stream fresh again."""
        self.setpoint = TiltSetpoint()
        self.last_us = None
        self.lost = False

    def fresh(self, now_us: int, timeout_s: float) -> bool:
        return self.last_us is not None and now_us - self.last_us <= timeout_s * 1e6

    def check_loss(self, now_us: int, timeout_s: float) -> bool:
        """True once, at the iteration the stream is found lost (the failsafe starts)."""
        if self.last_us is None or self.lost or self.fresh(now_us, timeout_s):
            return False
        self.lost = True
        self.setpoint = TiltSetpoint()          # failsafe: level, hold height, no yaw rate
        return True
