"""Flight behaviour: the vehicle core and its firmware classes."""

from __future__ import annotations

from nectar_async.vehicle.ardupilot import ArduPilotDrone
from nectar_async.vehicle.capabilities import CAPABILITY_MATRIX, Capabilities, CapabilityRow
from nectar_async.vehicle.connect import Connection, connect, connect_all
from nectar_async.vehicle.drone import TakeoffPose, VehicleDrone
from nectar_async.vehicle.navigator import VehicleNavigator
from nectar_async.vehicle.options import DroneOptions
from nectar_async.vehicle.px4 import Px4Drone
from nectar_async.vehicle.sequencer import FlightSequencer

__all__ = [
    "CAPABILITY_MATRIX",
    "ArduPilotDrone",
    "Capabilities",
    "CapabilityRow",
    "Connection",
    "DroneOptions",
    "FlightSequencer",
    "Px4Drone",
    "TakeoffPose",
    "VehicleDrone",
    "VehicleNavigator",
    "connect",
    "connect_all",
]
