"""Built-in MAVLink autopilot simulator (ArduCopter and PX4 personalities).

A separate program that ships in the package: it speaks MAVLink 2 from the
autopilot side on real sockets and imports nothing from the rest of
nectar_async (a client bug must not be mirrored by its simulator).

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
