"""The drone's options object, ``send_vision_pose`` and the delegated public members
(their signatures are the helpers', as the docs and the sync facade show them)."""

from __future__ import annotations

import dataclasses
import inspect
import math

import pytest

from nectar_async.errors import NotConnectedError
from nectar_async.types import LocalPose, PoseSource, Vec3
from nectar_async.vehicle import ArduPilotDrone, Px4Drone, VehicleDrone
from nectar_async.vehicle.actions import Actions
from nectar_async.vehicle.connect import connect, connect_all
from nectar_async.vehicle.motion import Motion
from nectar_async.vehicle.options import DroneOptions
from nectar_async.vehicle.payload import DronePayload

from .kinematic import KinematicFake, driven


def test_options_are_one_frozen_dataclass_with_the_connect_arguments() -> None:
    names = {f.name for f in dataclasses.fields(DroneOptions)}
    connect_args = set(inspect.signature(connect).parameters)
    fleet_args = set(inspect.signature(connect_all).parameters)
    assert names <= connect_args
    assert names - {"on_exit"} <= fleet_args  # connect_all has no on_exit
    opts = DroneOptions(is_indoor=True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.is_indoor = False  # type: ignore[misc]
    assert opts.resolved_pose_source is PoseSource.VISION
    assert DroneOptions().resolved_pose_source is PoseSource.GPS
    with pytest.raises(ValueError, match="on_exit"):
        DroneOptions(on_exit="crash")  # type: ignore[arg-type]
    assert DroneOptions(on_exit="LAND").on_exit == "land"  # type: ignore[arg-type]


def test_a_drone_takes_the_options_object_or_its_fields_by_name() -> None:
    t = KinematicFake()
    by_object = ArduPilotDrone(t, DroneOptions(is_indoor=True, on_exit="hold"))
    assert by_object.is_indoor and by_object.pose_source is PoseSource.VISION
    assert by_object.on_exit == "hold"
    by_name = ArduPilotDrone(t, is_indoor=True, simulator=True)
    assert by_name.pose_source is PoseSource.VISION
    # a field given by name replaces that of the object, the others stay
    both = Px4Drone(t, DroneOptions(on_exit="land"), pose_source=PoseSource.GPS)
    assert both.on_exit == "land" and both.pose_source is PoseSource.GPS
    with pytest.raises(TypeError):
        ArduPilotDrone(t, is_indor=True)


@pytest.mark.parametrize(
    ("name", "helper"),
    [
        ("move_to", Motion.move_to),
        ("move_to_gps", Motion.move_to_gps),
        ("move_velocity", Motion.move_velocity),
        ("set_speed", Motion.set_speed),
        ("takeoff", Actions.takeoff),
        ("land", Actions.land),
        ("rtl", Actions.rtl),
        ("set_actuator", DronePayload.set_actuator),
        ("set_gripper", DronePayload.set_gripper),
        ("send_vision_pose", DronePayload.send_vision_pose),
    ],
)
def test_delegated_members_show_the_helpers_signature_and_doc(name: str, helper: object) -> None:
    member = getattr(VehicleDrone, name)
    assert inspect.iscoroutinefunction(member)
    assert inspect.signature(member) == inspect.signature(helper)  # type: ignore[arg-type]
    assert member.__doc__ and member.__doc__ == helper.__doc__


async def test_send_vision_pose_is_checked_then_forwarded() -> None:
    t = KinematicFake()
    drone = ArduPilotDrone(t, clock=t.clock)
    pose = LocalPose(Vec3(1.0, 2.0, 0.5), yaw=0.3)
    with pytest.raises(NotConnectedError):  # the transport has not started
        await drone.send_vision_pose(pose)
    async with driven(t.clock), t, drone:
        await drone.send_vision_pose(pose)
        assert drone.vision_pose.value == pose
        for bad in (
            LocalPose(Vec3(math.nan, 0.0, 0.0)),
            LocalPose(Vec3(), yaw=math.inf),
            LocalPose(Vec3(), velocity=Vec3(0.0, math.nan, 0.0)),
        ):
            with pytest.raises(ValueError):
                await drone.send_vision_pose(bad)
        with pytest.raises(ValueError, match="LocalPose"):
            await drone.send_vision_pose((1.0, 2.0, 0.5))  # type: ignore[arg-type]
        assert drone.vision_pose.value == pose  # nothing bad was forwarded
