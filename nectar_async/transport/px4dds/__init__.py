"""PX4 over its uXRCE-DDS bridge, without ROS (the ``dds`` extra; docs/transports.md)."""

from nectar_async.transport.px4dds.transport import (
    DDS_PREFIX,
    DdsAddress,
    Px4DdsTransport,
    parse_dds_url,
)

__all__ = ["DDS_PREFIX", "DdsAddress", "Px4DdsTransport", "parse_dds_url"]
