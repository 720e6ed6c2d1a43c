"""Built-in MAVLink autopilot simulator (ArduCopter and PX4 personalities).

A separate program that ships in the package: it speaks MAVLink 2 (and, as
personalities, PX4's DDS and a MAVROS node) from the autopilot side on real
sockets. From the rest of nectar_async it imports only ``nectar_async.mavcodec``
(the wire codec) and ``nectar_async.interfaces.*`` (the generated DDS types, the
thread bridge, the rclpy node runner), which import nothing else of the package:
a client bug must not be mirrored by its simulator. tests/unit/test_import_graph.py
enforces it.

Layers: :mod:`.autopilot` and its firmware personalities (:mod:`.ardupilot`,
:mod:`.px4`) compute the vehicle's state and answer commands without I/O;
:mod:`.mavlink_out` / :mod:`.mavlink_in` turn that state into MAVLink messages and
MAVLink messages into calls; :mod:`.px4_dds` and :mod:`.mavros` are link
personalities over the same autopilot.

::

    from nectar_async.sim import Simulator

    async with Simulator(firmware="ardupilot", count=2) as sim:
        print(sim.vehicles[0].connection_string)   # tcp:127.0.0.1:5760
        sim.vehicles[1].gps_loss(True)
"""

from .config import Obstacle, ProximitySensor, VehicleOptions
from .simulator import Simulator
from .vehicle import SimVehicle

__all__ = ["Obstacle", "ProximitySensor", "SimVehicle", "Simulator", "VehicleOptions"]
