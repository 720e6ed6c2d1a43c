"""The MAVROS transport (ROS 2, docs/transports.md): rclpy and ``mavros_msgs`` are imported
only when a transport is created."""

from nectar_async.transport.mavros.transport import (
    DistanceSensorSpec,
    MavrosTransport,
    MavrosUrl,
    parse_mavros_url,
)

__all__ = ["DistanceSensorSpec", "MavrosTransport", "MavrosUrl", "parse_mavros_url"]
