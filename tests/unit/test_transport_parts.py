"""The transport contract's parts (nectar_async/transport/base.py), without any I/O: every
feature belongs to exactly one part, a transport without a part has none of its features
and ``Part.of`` refuses it before anything is sent, saying why."""

from __future__ import annotations

import pytest
from transport.fake import FakeTransport

from nectar_async.errors import CapabilityNotSupportedError
from nectar_async.transport.base import (
    ALL_FEATURES,
    PARTS,
    Feature,
    Link,
    Params,
    Payload,
    TransportCapabilities,
    VehicleTransport,
    part_features,
)


def test_every_feature_belongs_to_exactly_one_part() -> None:
    owners = {feature: [p for p in PARTS if feature in p.FEATURES] for feature in ALL_FEATURES}
    assert all(len(parts) == 1 for parts in owners.values()), owners


def test_vehicle_transport_is_link_actions_offboard() -> None:
    assert [c.__name__ for c in VehicleTransport.__mro__[1:4]] == ["Link", "Actions", "Offboard"]
    assert issubclass(VehicleTransport, Link)


def test_a_missing_part_has_no_features_and_refuses_before_sending() -> None:
    t = FakeTransport()  # link, actions, offboard: no parameters, no payload
    assert t.capabilities.features == part_features(t)
    assert Feature.PARAMETERS not in t.capabilities.features
    assert not hasattr(t, "get_param") and not hasattr(t, "set_actuator")
    with pytest.raises(CapabilityNotSupportedError, match="cannot carry parameters"):
        Params.of(t)
    with pytest.raises(CapabilityNotSupportedError, match="actuators"):
        Payload.of(t, Feature.ACTUATORS)
    assert t.sent == []


def test_a_declared_gap_inside_a_part_names_its_note() -> None:
    class NoActuators(FakeTransport, Payload):
        async def set_actuator(self, index: int, value: float) -> None:
            self.sent.append(("actuator", (index, value)))

        async def set_gripper(self, grab: bool, *, instance: int = 1) -> None:
            self.sent.append(("gripper", (instance, grab)))

        @property
        def capabilities(self) -> TransportCapabilities:
            features = part_features(self) - {Feature.ACTUATORS}
            return TransportCapabilities("test", features, {Feature.ACTUATORS: "not here"})

    t = NoActuators()
    assert Payload.of(t, Feature.GRIPPER) is t
    with pytest.raises(CapabilityNotSupportedError, match="cannot carry actuators: not here"):
        Payload.of(t, Feature.ACTUATORS)
