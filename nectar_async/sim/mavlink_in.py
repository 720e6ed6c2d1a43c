"""The simulated autopilot's MAVLink input (docs/simulator.md, "MAVLink layer")."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from .autopilot import Command
from .mavlink_out import CMD_SET_MODE_MESSAGE, MavlinkOut

if TYPE_CHECKING:
    from .autopilot import Autopilot

Msg = Any  # a pymavlink MAVLink_message

_ADDRESSED = frozenset(
    {
        mav.MAVLINK_MSG_ID_COMMAND_LONG,
        mav.MAVLINK_MSG_ID_COMMAND_INT,
        mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
        mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
        mav.MAVLINK_MSG_ID_PARAM_SET,
        mav.MAVLINK_MSG_ID_SET_MODE,
        mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
        mav.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN,
    }
)
VIO_COMPID = 197  # the simulated VIO's own ODOMETRY (MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)


def param_name(param_id: str | bytes) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives str or NUL-padded bytes)."""
    name = param_id if isinstance(param_id, str) else param_id.decode("ascii", "replace")
    return name.rstrip("\x00")


def _sender(m: Msg) -> tuple[int, int]:
    return m.get_srcSystem(), m.get_srcComponent()


def handle(ap: Autopilot, out: MavlinkOut, m: Msg, now: float) -> None:
    """One message from a client, at ``now`` (the simulator's clock)."""
    ap.now = now
    t = m.get_msgId()
    if t in _ADDRESSED and m.target_system not in (0, ap.sysid):
        return  # for another vehicle
    if t == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:  # (the most frequent first)
        ap.local_target(m.coordinate_frame, m.type_mask, (m.x, m.y, m.z), (m.vx, m.vy, m.vz),
                        m.yaw, m.yaw_rate)  # fmt: skip
    elif t == mav.MAVLINK_MSG_ID_COMMAND_LONG:
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        ap.execute(Command(m.command, p, *_sender(m), confirmation=m.confirmation))
    elif t == mav.MAVLINK_MSG_ID_COMMAND_INT:
        p = (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)
        ap.execute(Command(m.command, p, *_sender(m), is_int=True, frame=m.frame))
    elif t == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
        ap.global_target(m.coordinate_frame, m.type_mask,
                         (m.lat_int * 1e-7, m.lon_int * 1e-7, float(m.alt)),
                         (m.vx, m.vy, m.vz), m.yaw, m.yaw_rate)  # fmt: skip
    elif t == mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
        ap.attitude_target()
    elif t == mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
        ap.request_param_list()
    elif t == mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
        ap.read_param(m.param_index, param_name(m.param_id))
    elif t == mav.MAVLINK_MSG_ID_PARAM_SET:
        ap.write_param(param_name(m.param_id), m.param_value, m.param_type)
    elif t == mav.MAVLINK_MSG_ID_SET_MODE:
        result = ap.on_set_mode_message(int(m.custom_mode))
        if result is not None:
            cmd = Command(CMD_SET_MODE_MESSAGE, (0.0,) * 7, *_sender(m))
            out.ack(cmd, result)
    elif t == mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
        ap.on_request_data_stream(int(m.req_stream_id), int(m.req_message_rate), int(m.start_stop))
    elif t == mav.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN:
        ap.on_set_origin(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
    elif t == mav.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE:
        ap.vision(m.x, m.y, m.z)
    elif t == mav.MAVLINK_MSG_ID_ODOMETRY:
        if _sender(m) != (ap.sysid, VIO_COMPID):  # not the simulated VIO's own
            ap.vision(m.x, m.y, m.z)
    elif t == mav.MAVLINK_MSG_ID_TIMESYNC and m.tc1 == 0:
        out.timesync(m.ts1)
