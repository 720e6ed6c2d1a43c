"""``drone.params``: the autopilot's parameters, by name, on any transport that has them.

::

    speed = await drone.params.get("MPC_XY_VEL_MAX")
    await drone.params.set("MPC_XY_VEL_MAX", 8.0)   # returns the value the autopilot echoed
    every = await drone.params.all()               # name -> value

Names and values are checked before anything reaches the wire (ASCII, 1-16
characters; a finite number); a transport that has no parameter service (PX4's
uXRCE-DDS bridge) raises ``CapabilityNotSupportedError`` at once.
"""

from __future__ import annotations

import math

from nectar_async.transport.base import Feature, Link, Params, ProgressCallback

__all__ = ["VehicleParams", "check_param_name"]

PARAM_NAME_MAX = 16
"""MAVLink parameter ids are at most 16 characters."""


def check_param_name(name: object) -> str:
    """``name`` if it can be a parameter id, else ``ValueError`` saying why."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a parameter name is a non-empty string, got {name!r}")
    if len(name) > PARAM_NAME_MAX or not name.isascii() or not name.isprintable():
        raise ValueError(
            f"parameter name {name!r} is not a parameter id (printable ASCII, at most "
            f"{PARAM_NAME_MAX} characters)"
        )
    return name


class VehicleParams:
    """The parameters of one vehicle (see the module docstring)."""

    __slots__ = ("_transport",)

    def __init__(self, transport: Link) -> None:
        self._transport = transport

    def __repr__(self) -> str:
        return f"VehicleParams({self._transport.url!r})"

    def _part(self) -> Params:
        """The transport's parameter part; ``CapabilityNotSupportedError`` without one."""
        return Params.of(self._transport, Feature.PARAMETERS)

    async def get(self, name: str, *, timeout: float | None = None) -> float:
        """The value of parameter ``name``; ``ParameterError`` if the vehicle has none."""
        check_param_name(name)
        return await self._part().get_param(name, timeout=timeout)

    async def set(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """Set parameter ``name``; returns the value the autopilot echoed (an integer
        parameter rounds). ``ParameterError`` if it does not exist or is not changed."""
        check_param_name(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"parameter {name}: value must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"parameter {name}: value must be finite, got {value!r}")
        return await self._part().set_param(name, float(value), timeout=timeout)

    async def all(
        self, *, timeout: float | None = None, progress: ProgressCallback | None = None
    ) -> dict[str, float]:
        """Every parameter, name -> value (``progress`` gets the fraction received)."""
        return await self._part().get_all_params(timeout=timeout, progress=progress)
