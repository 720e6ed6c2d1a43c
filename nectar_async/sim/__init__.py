"""Built-in MAVLink autopilot simulator (ArduCopter and PX4 personalities): a separate
program that speaks MAVLink 2 (and PX4's DDS, a MAVROS node) from the autopilot side on
real sockets, importing only ``nectar_async.mavcodec`` and ``nectar_async.interfaces.*``
of the package (tests/unit/test_import_graph.py). Layers and use: docs/simulator.md.

::

    async with Simulator(firmware="ardupilot", count=2) as sim:
        print(sim.vehicles[0].connection_string)   # tcp:127.0.0.1:5760
"""

from .config import Obstacle, ProximitySensor, VehicleOptions
from .simulator import Simulator
from .vehicle import SimVehicle

__all__ = ["Obstacle", "ProximitySensor", "SimVehicle", "Simulator", "VehicleOptions"]
