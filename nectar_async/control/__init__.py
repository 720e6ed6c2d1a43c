"""Pure control math: the PID loops of the SDK's velocity navigation."""

from __future__ import annotations

from nectar_async.control.pid import PID, AxisName, DerivativeMode, PIDConfig, PositionPIDConfig

__all__ = ["PID", "AxisName", "DerivativeMode", "PIDConfig", "PositionPIDConfig"]
