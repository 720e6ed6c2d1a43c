"""PX4 over its uXRCE-DDS bridge, without ROS (the ``dds`` extra: ``cyclonedds``).

``nectar_async.connect("px4dds://?domain=0&instance=0")`` flies through
:class:`Px4DdsTransport`; :func:`parse_dds_url` validates such a string without opening
anything.
"""

from nectar_async.transport.px4dds.transport import (
    DDS_PREFIX,
    DdsAddress,
    Px4DdsTransport,
    parse_dds_url,
)

__all__ = ["DDS_PREFIX", "DdsAddress", "Px4DdsTransport", "parse_dds_url"]
