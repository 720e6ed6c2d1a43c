"""Recorder tests with in-memory peers: real pymavlink packets, real files, pymavlink's reader."""

from __future__ import annotations

import json
import math
import struct
import time
from pathlib import Path

import anyio
import anyio.lowlevel
import pytest
from helpers import settle
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from nectar_async.errors import ConfigError
from nectar_async.recording import (
    FLIGHT_FILE_FORMAT,
    EventStream,
    FlightEvent,
    FlightRecorder,
    RawListener,
    TlogWriter,
    flatten_sample,
    record_flight,
    tlog_record,
)
from nectar_async.telemetry import Topic
from nectar_async.transport.base import TransportTelemetry
from nectar_async.types import (
    DistanceReading,
    GeoPoint,
    LandedState,
    LocalPose,
    SensorOrientation,
    Vec3,
    VehicleState,
)


class _Codec:
    """Encodes real MAVLink2 packets as an autopilot (sys 1) or a GCS (sys 255) would."""

    def __init__(self, system: int) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
        self.mav.robust_parsing = True

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        return bytes(msg.pack(self.mav))


def _heartbeat(codec: _Codec) -> bytes:
    return codec.pack(
        mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR,
            mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            4,
            mavlink2.MAV_STATE_STANDBY,
            3,
        )
    )


def _local_ned(codec: _Codec, t_ms: int, north: float, east: float, down: float) -> bytes:
    return codec.pack(
        mavlink2.MAVLink_local_position_ned_message(t_ms, north, east, down, 0.0, 0.0, 0.0)
    )


class _RawSource:
    """An in-memory raw-packet source with the transport's listener API."""

    def __init__(self) -> None:
        self.listeners: list[RawListener] = []
        self.telemetry = TransportTelemetry()
        self.url = "memory://"

    def add_raw_listener(self, callback: RawListener) -> object:
        self.listeners.append(callback)
        return lambda: self.listeners.remove(callback)

    def emit(self, packet: bytes, incoming: bool) -> None:
        for cb in list(self.listeners):
            cb(packet, time.time(), incoming)


async def test_tlog_roundtrip_with_pymavlink_reader(tmp_path: Path) -> None:
    vehicle, gcs = _Codec(1), _Codec(255)
    source = _RawSource()
    path = tmp_path / "sub" / "flight.tlog"
    async with TlogWriter(path, source) as tlog:
        assert len(source.listeners) == 1
        for i in range(20):
            source.emit(_heartbeat(vehicle), incoming=True)
            source.emit(_local_ned(vehicle, i * 100, 1.0 + i, 2.0, -3.0), incoming=True)
            source.emit(_heartbeat(gcs), incoming=False)
            await anyio.lowlevel.checkpoint()
    assert source.listeners == []  # detached on exit
    assert tlog.records_written == 60
    assert tlog.dropped == 0

    log = mavutil.mavlink_connection(str(path))
    seen: dict[str, int] = {}
    systems: set[int] = set()
    norths: list[float] = []
    stamps: list[float] = []
    while (msg := log.recv_match()) is not None:
        if msg.get_type() == "BAD_DATA":
            pytest.fail(f"tlog contains bad data: {msg}")
        seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
        systems.add(msg.get_srcSystem())
        stamps.append(msg._timestamp)
        if msg.get_type() == "LOCAL_POSITION_NED":
            norths.append(msg.x)
    assert seen == {"HEARTBEAT": 40, "LOCAL_POSITION_NED": 20}
    assert systems == {1, 255}  # both directions recorded
    assert norths == [pytest.approx(1.0 + i) for i in range(20)]
    assert all(abs(s - time.time()) < 60 for s in stamps)


async def test_tlog_direction_filter_and_manual_feed(tmp_path: Path) -> None:
    vehicle, gcs = _Codec(1), _Codec(255)
    path = tmp_path / "in-only.tlog"
    async with TlogWriter(path, outgoing=False) as tlog:
        tlog.write(_heartbeat(vehicle), time.time(), True)
        tlog.write(_heartbeat(gcs), time.time(), False)
        tlog.write(b"", time.time(), True)  # empty packets are skipped
    data = path.read_bytes()
    packet = _heartbeat(vehicle)
    assert len(data) == 8 + len(packet)
    (usec,) = struct.unpack(">Q", data[:8])
    assert abs(usec / 1e6 - time.time()) < 60
    assert data[8:] == packet


def test_tlog_record_layout_and_validation() -> None:
    rec = tlog_record(b"\xfd\x01", 1.5)
    assert rec == struct.pack(">Q", 1_500_000) + b"\xfd\x01"
    with pytest.raises(ValueError, match="timestamp"):
        tlog_record(b"\xfd", math.nan)
    with pytest.raises(ValueError, match="timestamp"):
        tlog_record(b"\xfd", -1.0)


def test_tlog_writer_rejects_sources_without_raw_stream(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="raw MAVLink"):
        TlogWriter(tmp_path / "x.tlog", object())
    with pytest.raises(ValueError, match="incoming/outgoing"):
        TlogWriter(tmp_path / "x.tlog", incoming=False, outgoing=False)


async def test_tlog_backlog_overflow_is_counted(tmp_path: Path) -> None:
    vehicle = _Codec(1)
    async with TlogWriter(tmp_path / "small.tlog", max_backlog=5) as tlog:
        for _ in range(8):  # no await: the writer task cannot drain in between
            tlog.write(_heartbeat(vehicle), time.time(), True)
    assert tlog.dropped == 3
    assert tlog.records_written == 5


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (Linux)")
async def test_write_error_stops_recording_without_cancelling_the_caller(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A full disk must not cancel the flight code running inside ``async with``."""
    vehicle = _Codec(1)
    body_finished = False
    async with TlogWriter(Path("/dev/full")) as tlog:  # every write fails: ENOSPC
        for _ in range(3000):  # more than a write buffer, so the write itself fails
            tlog.write(_heartbeat(vehicle), time.time(), True)
        # the writer task drains (and fails) meanwhile: it flushes every 0.25 s of wall
        # clock (no injected clock, no event to wait on), so poll for the failure
        with anyio.fail_after(30):
            while tlog.write_error is None:  # noqa: ASYNC110
                await anyio.sleep(0.01)
        tlog.write(_heartbeat(vehicle), time.time(), True)  # after the failure: counted
        body_finished = True
    assert body_finished
    assert isinstance(tlog.write_error, OSError)
    assert tlog.records_written == 0
    assert tlog.dropped == 3001
    assert any("write failed, recording stopped" in r.message for r in caplog.records)


async def test_flight_recorder_refuses_non_finite_stamps(tmp_path: Path) -> None:
    async with FlightRecorder(_RawSource(), tmp_path / "f.jsonl", events=False) as rec:
        with pytest.raises(ValueError, match="monotonic stamp must be finite"):
            rec.record("custom", {"a": 1}, monotonic=math.nan)
        rec.record("custom", {"a": 1}, monotonic=time.monotonic())
    assert rec.write_error is None
    rows = [json.loads(line) for line in (tmp_path / "f.jsonl").read_text().splitlines()]
    assert [r["kind"] for r in rows] == ["meta", "custom"]


def test_flight_event_validation_and_freezing() -> None:
    data = {"x": 1.0, "name": "climb", "z": None}
    ev = FlightEvent("target", data, 12.0)
    data["x"] = 99.0
    assert ev.data["x"] == 1.0
    with pytest.raises(TypeError):
        ev.data["x"] = 2.0  # type: ignore[index]
    assert FlightEvent.now("phase", name="climb").timestamp > 0
    with pytest.raises(ValueError, match="kind"):
        FlightEvent("", {})
    with pytest.raises(ValueError, match="reserved"):
        FlightEvent("meta", {})
    with pytest.raises(ValueError, match="reserved"):
        FlightEvent("target", {"t": 1.0})
    with pytest.raises(ValueError, match="float, str or None"):
        FlightEvent("target", {"x": [1, 2]})  # type: ignore[dict-item]


def test_flatten_sample_shapes() -> None:
    pose = LocalPose(position=Vec3(1, 2, 3), yaw=0.5, velocity=Vec3(0.1, 0.2, math.nan))
    flat = flatten_sample(pose)
    assert flat["x"] == 1 and flat["y"] == 2 and flat["z"] == 3 and flat["yaw"] == 0.5
    assert flat["vx"] == 0.1 and flat["vz"] is None  # non-finite -> null (valid JSON)
    gp = flatten_sample(GeoPoint(-35.0, 149.0, 600.0, amsl=580.0, relative_altitude=2.0))
    assert gp == {"lat": -35.0, "lon": 149.0, "alt": 600.0, "amsl": 580.0, "rel_alt": 2.0}
    st = flatten_sample(VehicleState(connected=True, armed=True, mode="GUIDED"))
    assert st["armed"] is True and st["mode"] == "GUIDED" and st["system_status"] == "UNINIT"
    assert flatten_sample(LandedState.IN_AIR) == {"value": "IN_AIR"}
    assert flatten_sample(1.25) == {"value": 1.25}
    reading = DistanceReading(2.5, SensorOrientation.FORWARD, 0.2, 10.0, sensor_id=3)
    assert flatten_sample({3: reading}) == {"forward_3": 2.5}


async def test_flight_recorder_writes_tidy_jsonl(tmp_path: Path) -> None:
    source = _RawSource()
    events: Topic[FlightEvent] = Topic("events")
    source.events = events  # type: ignore[attr-defined]
    path = tmp_path / "flight.jsonl"
    tel = source.telemetry
    async with FlightRecorder(source, path, meta={"vehicle": "test"}) as rec:
        assert "local_pose" in rec.topics and "distance_sensors" not in rec.topics
        await settle()
        for i in range(5):
            tel.local_pose.publish(LocalPose(position=Vec3(i, 0, 1), timestamp=time.monotonic()))
            await settle()
        events.publish(FlightEvent.now("target", x=4.0, y=0.0, z=1.0, yaw=None))
        await settle()
        events.publish(FlightEvent.now("phase", name="settled"))
        await settle()
        tel.landed_state.publish(LandedState.IN_AIR)
        await settle()
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert rows[0]["kind"] == "meta"
    assert rows[0]["format"] == FLIGHT_FILE_FORMAT
    assert rows[0]["vehicle"] == "test" and rows[0]["url"] == "memory://"
    assert rows[0]["events"] is True
    poses = [r for r in rows if r["kind"] == "local_pose"]
    assert [p["x"] for p in poses] == [0, 1, 2, 3, 4]
    assert all(abs(p["t"] - time.time()) < 60 for p in poses)
    assert next(r for r in rows if r["kind"] == "target")["x"] == 4.0
    assert [r["name"] for r in rows if r["kind"] == "phase"] == ["settled"]
    assert [r["value"] for r in rows if r["kind"] == "landed_state"] == ["IN_AIR"]
    times = [r["t"] for r in rows[1:]]
    assert times == sorted(times)
    assert rec.records_written == len(rows)


def test_flight_recorder_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="telemetry"):
        FlightRecorder(object(), tmp_path / "x.jsonl")
    with pytest.raises(ConfigError, match="no topic 'nope'"):
        FlightRecorder(_RawSource(), tmp_path / "x.jsonl", topics=["local_pose", "nope"])
    with pytest.raises(ConfigError, match="events"):
        FlightRecorder(_RawSource(), tmp_path / "x.jsonl", events=True)


async def test_record_flight_writes_both_files(tmp_path: Path) -> None:
    source = _RawSource()
    vehicle = _Codec(1)
    async with record_flight(source, tmp_path / "run") as recording:
        assert recording.tlog_path == tmp_path / "run" / "flight.tlog"
        source.telemetry.local_pose.publish(LocalPose(position=Vec3(1, 2, 3)))
        source.emit(_heartbeat(vehicle), incoming=True)
        await settle()
    assert (tmp_path / "run" / "flight.tlog").stat().st_size > 8
    kinds = [json.loads(x)["kind"] for x in (tmp_path / "run" / "flight.jsonl").open()]
    assert kinds[0] == "meta" and "local_pose" in kinds


async def test_record_flight_without_raw_stream(tmp_path: Path) -> None:
    class _ViewOnly:
        telemetry = TransportTelemetry()

    with pytest.raises(ConfigError, match="raw MAVLink"):
        async with record_flight(_ViewOnly(), tmp_path, tlog=True):
            pass
    async with record_flight(_ViewOnly(), tmp_path / "v") as recording:
        assert recording.tlog is None
    assert (tmp_path / "v" / "flight.jsonl").exists()
    assert not (tmp_path / "v" / "flight.tlog").exists()
    with pytest.raises(ValueError, match="plain file name"):
        async with record_flight(_ViewOnly(), tmp_path, view_name="../x.jsonl"):
            pass


async def test_event_stream_is_lossless_per_reader() -> None:
    stream = EventStream(maxlen=3)
    fast, slow = aiter(stream), aiter(stream)
    assert stream.readers == 2
    for i in range(2):  # same tick, no await in between: a Topic would keep only the last
        stream.publish(FlightEvent("phase", {"i": float(i)}, 1.0))
    assert [(await anext(fast)).data["i"] for _ in range(2)] == [0.0, 1.0]
    for i in range(2, 6):
        stream.publish(FlightEvent("phase", {"i": float(i)}, 1.0))
    # each reader keeps its newest 3 and counts what it lost, independently
    assert [(await anext(slow)).data["i"] for _ in range(3)] == [3.0, 4.0, 5.0]
    assert slow.dropped == 3
    assert [(await anext(fast)).data["i"] for _ in range(3)] == [3.0, 4.0, 5.0]
    assert fast.dropped == 1
    stream.close()
    with pytest.raises(StopAsyncIteration):
        await anext(fast)
    del slow
    import gc

    gc.collect()
    assert stream.readers <= 1  # abandoned readers are not kept alive


async def test_event_stream_wakes_a_waiting_reader_and_feeds_the_recorder(tmp_path: Path) -> None:
    source = _RawSource()
    events = EventStream()
    source.events = events  # type: ignore[attr-defined]
    path = tmp_path / "events.jsonl"
    async with FlightRecorder(source, path, topics=[]):
        await settle()
        assert events.readers == 1
        events.publish(FlightEvent.now("target", x=1.0, y=2.0, z=1.5))
        events.publish(FlightEvent.now("phase", name="navigate"))  # same tick: both kept
        await settle()
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["kind"] for r in rows] == ["meta", "target", "phase"]
    assert rows[1]["y"] == 2.0 and rows[2]["name"] == "navigate"
