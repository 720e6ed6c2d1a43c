"""``nectar-async params`` and ``nectar-async telemetry`` against the built-in simulator."""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from typing import Any

import pytest

from nectar_async.tools import params, telemetry_view
from nectar_async.tools._connect import expand_urls
from nectar_async.transport.base import LinkStats, TransportTelemetry
from nectar_async.types import (
    BatteryState,
    DistanceReading,
    Firmware,
    GeoPoint,
    LandedState,
    LocalPose,
    SensorOrientation,
    Vec3,
    VehicleState,
)

pytest.importorskip("nectar_async.transport.mavlink", reason="the MAVLink transport is missing")
if not hasattr(
    __import__("nectar_async.transport.mavlink").transport.mavlink, "PymavlinkTransport"
):
    pytest.skip("PymavlinkTransport does not exist yet", allow_module_level=True)

StartSim = Callable[..., Any]  # conftest.SimThread factory


# --------------------------------------------------------------------------- params


@pytest.mark.flight
def test_params_list_get_set(sim_thread: StartSim, capsys: pytest.CaptureFixture[str]) -> None:
    (url,) = sim_thread("ardupilot").urls
    assert params.main([url, "--list", "--match", "disarm*", "--timeout", "10"]) == 0
    out, err = capsys.readouterr()
    rows = dict(line.split("\t") for line in out.splitlines())
    assert rows["DISARM_DELAY"] == "10"  # the default (observations.md)
    assert all(name.startswith("DISARM") for name in rows)
    assert "parameters: 100%" in err and f"{len(rows)} of " in err

    assert params.main([url, "--set", "RTL_ALT=2000", "--get", "RTL_ALT"]) == 0
    out, _ = capsys.readouterr()
    assert out.splitlines() == ["RTL_ALT\t2000", "RTL_ALT\t2000"]


@pytest.mark.flight
def test_params_unknown_name_fails_clearly(
    sim_thread: StartSim, capsys: pytest.CaptureFixture[str]
) -> None:
    (url,) = sim_thread("ardupilot").urls
    assert params.main([url, "--get", "NO_SUCH_PARAM", "--timeout", "3"]) == 1
    assert "cannot read NO_SUCH_PARAM" in capsys.readouterr().err


@pytest.mark.flight
def test_params_px4_get(sim_thread: StartSim, capsys: pytest.CaptureFixture[str]) -> None:
    (url,) = sim_thread("px4").urls
    assert params.main([url, "--get", "MPC_XY_CRUISE"]) == 0
    name, value = capsys.readouterr().out.strip().split("\t")
    assert name == "MPC_XY_CRUISE" and float(value) > 0


@pytest.mark.flight
def test_params_no_heartbeat(capsys: pytest.CaptureFixture[str]) -> None:
    # a UDP port nobody sends to: nothing answers
    assert params.main(["udpin://127.0.0.1:0", "--get", "X", "--timeout", "0.5"]) == 1
    assert "no heartbeat" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["tcp://127.0.0.1:5760", "--set", "RTL_ALT"], "NAME=VALUE"),
        (["tcp://127.0.0.1:5760", "--set", "RTL_ALT=abc"], "must be a number"),
        (["tcp://127.0.0.1:5760", "--set", "RTL_ALT=nan"], "must be finite"),
        (["tcp://127.0.0.1:5760", "--get", "A_NAME_LONGER_THAN_16"], "1 to 16"),
        (["tcp://127.0.0.1:5760", "--timeout", "-1"], "--timeout"),
        (["tcp://127.0.0.1:5760", "--match", "X*"], "--match only applies"),
    ],
)
def test_params_bad_arguments(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        params.main(argv)
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_params_bad_url(capsys: pytest.CaptureFixture[str]) -> None:
    assert params.main(["carrier-pigeon://x", "--get", "A"]) == 2
    assert "nectar-async params:" in capsys.readouterr().err


def test_format_value() -> None:
    assert params.format_value(1250.0) == "1250"
    assert params.format_value(0.05000000074505806) == "0.05"  # float32 of 0.05
    assert params.format_value(0.1 + 0.2) == repr(0.1 + 0.2)  # not a float32: exact
    assert params.format_value(math.inf) == "inf"


# --------------------------------------------------------------------------- telemetry


@pytest.mark.flight
def test_telemetry_once_two_vehicles(
    sim_thread: StartSim, capsys: pytest.CaptureFixture[str]
) -> None:
    urls = sim_thread("ardupilot", count=2).urls
    assert telemetry_view.main([*urls, "--once", "--timeout", "10"]) == 0
    out = capsys.readouterr().out
    assert "\x1b[" not in out  # --once prints plain text
    for i, url in enumerate(urls, 1):
        assert f"== {url} " in out
        assert f"sys {i} " in out
    assert out.count("ARDUPILOT") == 2
    assert "mode STABILIZE" in out and "disarmed" in out
    assert "GPS           -35.36" in out
    assert "landed state  ON_GROUND" in out
    assert "link stats    rx " in out


@pytest.mark.flight
def test_telemetry_live_refresh_for_a_duration(sim_thread: StartSim) -> None:
    (url,) = sim_thread("px4").urls

    class _Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    out = _Tty()
    import anyio

    rc = anyio.run(
        lambda: telemetry_view.run([url], duration=1.2, interval=0.3, timeout=10, out=out)
    )
    assert rc == 0
    text = out.getvalue()
    assert text.startswith("\x1b[?25l\x1b[H\x1b[2J")  # hide cursor, clear once
    assert text.count("\x1b[H") >= 3  # then redraw in place
    assert text.endswith("\x1b[?25h")  # cursor restored
    assert "PX4" in text


@pytest.mark.flight
def test_telemetry_no_heartbeat(capsys: pytest.CaptureFixture[str]) -> None:
    assert telemetry_view.main(["udpin://127.0.0.1:0", "--once", "--timeout", "0.5"]) == 1
    assert "no heartbeat" in capsys.readouterr().err


def test_render_vehicle_panel() -> None:
    tel = TransportTelemetry()
    assert "waiting for a heartbeat" in "\n".join(telemetry_view.render_vehicle("v", tel))
    tel.state.publish(VehicleState(True, True, "GUIDED", firmware=Firmware.ARDUPILOT, system_id=3))
    tel.local_pose.publish(LocalPose(position=Vec3(1.0, -2.0, 3.5), yaw=math.pi / 2))
    tel.gps.publish(GeoPoint(-35.0, 149.0, 620.0, amsl=600.0, relative_altitude=3.4))
    tel.rangefinder.publish(3.3)
    tel.landed_state.publish(LandedState.IN_AIR)
    tel.battery.publish(BatteryState(12.1, 5.0, 0.8))
    tel.distance_sensors.publish(
        {
            0: DistanceReading(3.3, SensorOrientation.DOWN, 0.2, 10.0, sensor_id=0),
            1: DistanceReading(12.0, SensorOrientation.FORWARD, 0.2, 10.0, sensor_id=1),
        }
    )
    text = "\n".join(telemetry_view.render_vehicle("v", tel, LinkStats(received=7)))
    assert "ARMED" in text and "GUIDED" in text and "sys 3" in text
    assert "x    +1.00  y    -2.00  z    +3.50 m   yaw   +90.0°" in text
    assert "rel 3.40 m   AMSL 600.00 m   ellipsoid 620.00 m   AGL 3.30 m" in text
    assert "12.10 V  5.0 A  80 %" in text
    assert "#0 down 3.30 m, #1 forward 12.00 m (out of range)" in text
    assert "IN_AIR" in text and "rx 7 " in text


def test_expand_urls() -> None:
    assert expand_urls(["tcp:127.0.0.1:5760"], 3) == [
        "tcp:127.0.0.1:5760",
        "tcp:127.0.0.1:5770",
        "tcp:127.0.0.1:5780",
    ]
    assert expand_urls(["udp://:14540"], 2) == ["udp://:14540", "udp://:14541"]
    assert expand_urls(["udp://:14540"], 2, port_step=10) == ["udp://:14540", "udp://:14550"]
    assert expand_urls(["serial:///dev/ttyACM0:57600"], 1) == ["serial:///dev/ttyACM0:57600"]
    with pytest.raises(ValueError, match="network"):
        expand_urls(["serial:///dev/ttyACM0:57600"], 2)
    with pytest.raises(ValueError, match="65535"):
        expand_urls(["udp://:65535"], 2)
    with pytest.raises(ValueError, match=">= 1"):
        expand_urls(["udp://:14540"], 0)
