"""MAVLink numbers the transports share (MAVROS's and PX4's ``vehicle_command`` use them too)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The autopilot's final answer to a command (COMMAND_ACK, PX4's ``vehicle_command_ack``)."""

    command: int
    result: int
    progress: int | None = None
    result_param2: int = 0
    attempts: int = 1


# MAV_CMD
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_ACTUATOR = 187
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_GRIPPER = 211
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
ARM_FORCE_MAGIC = 21196.0
"""param2 of COMPONENT_ARM_DISARM that forces arming/disarming."""

SPEED_TYPE: Mapping[str, float] = MappingProxyType({"horizontal": 1.0, "up": 2.0, "down": 3.0})
"""param1 of DO_CHANGE_SPEED by speed kind."""

# MAV_FRAME
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9

# POSITION_TARGET_TYPEMASK (SET_POSITION_TARGET_*, MAVROS PositionTarget)
IGNORE_POS = 0x1 | 0x2 | 0x4
IGNORE_VEL = 0x8 | 0x10 | 0x20
IGNORE_ACC = 0x40 | 0x80 | 0x100
IGNORE_YAW = 0x400
IGNORE_YAW_RATE = 0x800
TYPE_MASK_VELOCITY = IGNORE_POS | IGNORE_ACC
"""A velocity target (add the yaw bits as given)."""
TYPE_MASK_POSITION = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE
"""A position target (add the yaw bit as given)."""

TOPIC_MESSAGES: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "local_pose": (32,),  # LOCAL_POSITION_NED
        "gps": (33,),  # GLOBAL_POSITION_INT
        "gps_info": (24,),  # GPS_RAW_INT
        "attitude": (30,),  # ATTITUDE
        "battery": (1, 147),  # SYS_STATUS, BATTERY_STATUS
        "landed_state": (245,),  # EXTENDED_SYS_STATE
        "home": (242,),  # HOME_POSITION
        "distance_sensors": (132,),  # DISTANCE_SENSOR
        "origin": (49,),  # GPS_GLOBAL_ORIGIN
    }
)
"""The MAVLink messages behind each rate-settable topic (``STREAM_TOPICS``)."""


def stream_messages(
    topic: str, messages: Mapping[str, tuple[int, ...]] = TOPIC_MESSAGES
) -> tuple[int, ...]:
    """The messages whose rate sets ``topic``'s (``ValueError`` for another name)."""
    ids = messages.get(topic)
    if ids is None:
        raise ValueError(f"no stream rate for topic {topic!r}; one of {sorted(messages)}")
    return ids


def message_interval(rate_hz: float) -> float:
    """SET_MESSAGE_INTERVAL's interval (us) for a rate: 0 the default rate, -1 stop."""
    return 1e6 / rate_hz if rate_hz > 0 else (0.0 if rate_hz == 0 else -1.0)
