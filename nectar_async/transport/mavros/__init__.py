"""The MAVROS transport (ROS 2): :class:`MavrosTransport` over a running mavros node.

Needs rclpy and MAVROS's ``mavros_msgs`` at run time (a ROS 2 install with MAVROS, or
the ``ros`` extra plus ``python -m nectar_async.tools.build_ros_interfaces``); this
package imports neither until a transport is created.
"""

from nectar_async.transport.mavros.transport import (
    DistanceSensorSpec,
    MavrosTransport,
    MavrosUrl,
    parse_mavros_url,
)

__all__ = ["DistanceSensorSpec", "MavrosTransport", "MavrosUrl", "parse_mavros_url"]
