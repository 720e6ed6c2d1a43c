"""The MAVROS transport (docs/transports.md); rclpy is imported when a transport is made."""

from nectar_async.transport.mavros.transport import (
    DistanceSensorSpec,
    MavrosTransport,
    MavrosUrl,
    parse_mavros_url,
)

__all__ = ["DistanceSensorSpec", "MavrosTransport", "MavrosUrl", "parse_mavros_url"]
