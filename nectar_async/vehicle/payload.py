"""What the drone sends besides motions: actuators, the gripper and an external vision
pose. Each input is checked before anything is sent, and each needs the transport to
carry it (``CapabilityNotSupportedError`` otherwise)."""

from __future__ import annotations

from nectar_async.transport.base import Feature, Payload
from nectar_async.types import LocalPose, require_finite
from nectar_async.vehicle.readings import DroneStatus, require_ready

__all__ = ["DronePayload"]


class DronePayload:
    """One drone's actuators, gripper and vision-pose input."""

    __slots__ = ("_host",)

    def __init__(self, host: DroneStatus) -> None:
        self._host = host

    async def set_actuator(self, index: int, value: float) -> None:
        """Set actuator ``index`` (1-6) to ``value`` in [-1, 1]."""
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= 6:
            raise ValueError(f"actuator index must be an integer 1..6, got {index!r}")
        v = require_finite("value", value)
        if not -1.0 <= v <= 1.0:
            raise ValueError(f"actuator value must be within [-1, 1], got {v}")
        require_ready(self._host, "set_actuator")
        await Payload.of(self._host.transport, Feature.ACTUATORS).set_actuator(index, v)

    async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
        """Grab (True) or release (False) with gripper ``instance``."""
        if not isinstance(grab, bool):
            raise ValueError(f"grab must be True (grab) or False (release), got {grab!r}")
        if isinstance(instance, bool) or not isinstance(instance, int) or instance < 1:
            raise ValueError(f"gripper instance must be an integer >= 1, got {instance!r}")
        require_ready(self._host, "set_gripper")
        gripper = Payload.of(self._host.transport, Feature.GRIPPER)
        await gripper.set_gripper(grab, instance=instance)

    async def send_vision_pose(self, pose: LocalPose) -> None:
        """Forward an external vision pose (world ENU) to the autopilot.

        Position in m, yaw/roll/pitch in rad (ENU); it also becomes the ``vision_pose``
        topic, which the VISION pose source flies on. Checked before it is sent."""
        if not isinstance(pose, LocalPose):
            raise ValueError(f"send_vision_pose needs a LocalPose, got {type(pose).__name__}")
        pose.position.checked("pose.position")
        pose.velocity.checked("pose.velocity")
        for name in ("yaw", "roll", "pitch"):
            require_finite(f"pose.{name}", getattr(pose, name))
        require_ready(self._host, "send_vision_pose")
        transport = self._host.transport
        transport.capabilities.require(Feature.VISION_POSE)
        await transport.send_vision_pose(pose)
