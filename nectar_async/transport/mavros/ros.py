"""The MAVROS transport's rclpy runner: :mod:`nectar_async.interfaces.ros_node` (shared with
the simulator's MAVROS node), under the names the transport uses.

rclpy is imported here only: this module is imported when a MAVROS transport starts.
"""

from nectar_async.interfaces.ros_node import LATCHED_QOS, SENSOR_QOS, RosNode

__all__ = ["LATCHED_QOS", "SENSOR_QOS", "RosNode"]
