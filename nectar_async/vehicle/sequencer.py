"""Takeoff and landing as coroutine state machines (docs/behaviour.md#takeoff).

:class:`FlightSequencer` owns the velocity-based settle/touchdown detection
and the ``is_airborne`` decision tree. It runs on a
:class:`~nectar_async.vehicle.ports.FlightPort` (telemetry readers, a command sink,
an event sink, the link and a clock), not on the drone: the drone hands it one, a
test hands it a vehicle model on a ``ManualClock``.

Settling uses the *mean* vertical speed over a window (the least-squares
slope of the altitude samples of the last ``_SETTLE_WINDOW`` seconds) and the
*median* altitude of that window, so isolated ±0.2–0.3 m spikes from the
rangefinder/EKF/vision neither fake a settle nor restart the detection.

Every sequencer constant (docs/behaviour.md#sequencer-constants) is a class attribute
with its default; a drone can override any of them per instance
(``FlightSequencer(port, _SPIN_UP_DELAY=1.0)`` or
``drone.sequencer.configure(_SPIN_UP_DELAY=1.0)``).
"""

from __future__ import annotations

import logging
import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from nectar_async.errors import CommandRejectedError, CommandTimeoutError, TakeoffError
from nectar_async.types import LandedState, SystemStatus
from nectar_async.vehicle.link import LinkWatch

if TYPE_CHECKING:
    from nectar_async.vehicle.ports import FlightPort

__all__ = ["SEQUENCER_CONSTANTS", "AltitudeSample", "FlightSequencer", "mean_vertical_speed"]

logger = logging.getLogger(__name__)

SEQUENCER_CONSTANTS: dict[str, float] = {
    "_SPIN_UP_DELAY": 2.7,
    "_LIFTOFF_DELTA": 0.08,
    "_SETTLE_WINDOW": 0.8,
    "_SETTLE_VELOCITY": 0.25,
    "_SETTLE_POLL": 0.1,
    "_SETTLE_LOG_INTERVAL": 1.0,
    "_SETTLE_ALT_TOLERANCE": 0.5,
    "_SETTLE_ALT_FRACTION": 0.3,
    "_AIRBORNE_THRESHOLD": 0.9,
    "_LANDED_THRESHOLD": 0.3,
    "_LAND_SETTLE_WINDOW": 1.2,
    "_LAND_STOP_VELOCITY": 0.05,
}
"""Every sequencer constant and its default (seconds, metres, m/s)."""


@dataclass(frozen=True, slots=True)
class AltitudeSample:
    t: float
    alt: float


def mean_vertical_speed(samples: list[AltitudeSample]) -> float | None:
    """Mean vertical speed (m/s) of the samples: their least-squares slope.

    None with fewer than 3 samples or no time spread.
    """
    n = len(samples)
    if n < 3:
        return None
    tm = sum(s.t for s in samples) / n
    am = sum(s.alt for s in samples) / n
    sxx = sum((s.t - tm) ** 2 for s in samples)
    if sxx <= 0.0:
        return None
    return sum((s.t - tm) * (s.alt - am) for s in samples) / sxx


class _Window:
    """Altitude samples of the last ``span`` seconds."""

    def __init__(self, span: float) -> None:
        self.span = span
        self._d: deque[AltitudeSample] = deque()

    def add(self, t: float, alt: float) -> None:
        self._d.append(AltitudeSample(t, alt))
        while self._d and self._d[0].t < t - self.span:
            self._d.popleft()

    def full(self) -> bool:
        return len(self._d) >= 3 and (self._d[-1].t - self._d[0].t) >= 0.75 * self.span

    def speed(self) -> float | None:
        return mean_vertical_speed(list(self._d))

    def median(self) -> float | None:
        return statistics.median(s.alt for s in self._d) if self._d else None


class FlightSequencer:
    """Takeoff, landing and the in-air decision for one drone."""

    _SPIN_UP_DELAY: float = SEQUENCER_CONSTANTS["_SPIN_UP_DELAY"]
    _LIFTOFF_DELTA: float = SEQUENCER_CONSTANTS["_LIFTOFF_DELTA"]
    _SETTLE_WINDOW: float = SEQUENCER_CONSTANTS["_SETTLE_WINDOW"]
    _SETTLE_VELOCITY: float = SEQUENCER_CONSTANTS["_SETTLE_VELOCITY"]
    _SETTLE_POLL: float = SEQUENCER_CONSTANTS["_SETTLE_POLL"]
    _SETTLE_LOG_INTERVAL: float = SEQUENCER_CONSTANTS["_SETTLE_LOG_INTERVAL"]
    _SETTLE_ALT_TOLERANCE: float = SEQUENCER_CONSTANTS["_SETTLE_ALT_TOLERANCE"]
    _SETTLE_ALT_FRACTION: float = SEQUENCER_CONSTANTS["_SETTLE_ALT_FRACTION"]
    _AIRBORNE_THRESHOLD: float = SEQUENCER_CONSTANTS["_AIRBORNE_THRESHOLD"]
    _LANDED_THRESHOLD: float = SEQUENCER_CONSTANTS["_LANDED_THRESHOLD"]
    _LAND_SETTLE_WINDOW: float = SEQUENCER_CONSTANTS["_LAND_SETTLE_WINDOW"]
    _LAND_STOP_VELOCITY: float = SEQUENCER_CONSTANTS["_LAND_STOP_VELOCITY"]

    def __init__(self, port: FlightPort, **overrides: float) -> None:
        self._port = port
        self.configure(**overrides)

    def configure(self, **overrides: float) -> None:
        """Override constants for this drone only (names as in docs/behaviour.md, leading underscore
        optional). Unknown names or non-positive values raise ``ValueError``."""
        for key, value in overrides.items():
            name = key if key.startswith("_") else f"_{key}"
            name = name.upper()
            if name not in SEQUENCER_CONSTANTS:
                raise ValueError(
                    f"unknown sequencer constant {key!r}; known: {', '.join(SEQUENCER_CONSTANTS)}"
                )
            v = float(value)
            if not math.isfinite(v) or v < 0.0 or (v == 0.0 and name != "_SPIN_UP_DELAY"):
                raise ValueError(f"sequencer constant {name} must be > 0, got {value!r}")
            setattr(self, name, v)

    def constants(self) -> dict[str, float]:
        """The constants in force for this drone."""
        return {name: float(getattr(self, name)) for name in SEQUENCER_CONSTANTS}

    # ------------------------------------------------------------------ in-air decision

    def is_airborne(self) -> bool:
        """The in-air decision tree (docs/behaviour.md#airborne), aligned with MAVSDK ``in_air``."""
        tel = self._port.telemetry
        state = tel.state.value
        if state is None or not state.armed:
            return False
        landed = tel.landed_state.value
        if landed is LandedState.ON_GROUND:
            return False
        if landed in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
            return True
        rng = self._port.rangefinder()
        status = state.system_status
        if status is SystemStatus.STANDBY:
            return False
        if status is SystemStatus.ACTIVE:
            return not (rng is not None and rng < self._AIRBORNE_THRESHOLD)
        return rng is not None and rng > self._AIRBORNE_THRESHOLD

    def is_fcu_landed(self) -> bool:
        """FCU confirmation of a landing: ON_GROUND, or STANDBY, or disarmed.

        STANDBY counts only while no landed state says the vehicle is flying.
        """
        state = self._port.telemetry.state.value
        if state is None or not state.armed:
            return True
        landed = self._port.telemetry.landed_state.value
        if landed is LandedState.ON_GROUND:
            return True
        if landed in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
            # A landed state that says "flying" outranks STANDBY (same priority as
            # is_airborne), so land() never returns while is_airborne is still true.
            return False
        return state.system_status is SystemStatus.STANDBY

    # ------------------------------------------------------------------ takeoff

    async def takeoff(
        self,
        altitude: float = 1.5,
        max_retries: int = 2,
        adjust_altitude: bool = True,
        precision: float = 0.12,
        timeout: float = 25.0,
    ) -> bool:
        """Arm, take off, wait for the climb to settle (docs/behaviour.md#takeoff). True on success.

        Raises :class:`TakeoffError` when every attempt failed.
        """
        port = self._port
        if not math.isfinite(altitude) or altitude <= 0.0:
            raise ValueError(
                f"takeoff altitude must be a positive number of metres, got {altitude}"
            )
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        if not math.isfinite(timeout) or timeout <= 0.0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        if not math.isfinite(precision) or precision <= 0.0:
            raise ValueError(f"precision must be > 0 m, got {precision}")
        port.require_ready("takeoff")
        if self.is_airborne():
            tel = port.telemetry
            logger.info(
                "takeoff: already airborne (state %s, landed %s, rangefinder %s); going to %.2f m",
                tel.state.value,
                tel.landed_state.value,
                port.rangefinder(),
                altitude,
            )
            await port.climb_to(altitude, precision)
            port.events.emit("phase", name="takeoff_complete")
            return True
        clock = port.clock
        attempts = max_retries + 1
        last_reason = ""
        ground: float | None = None  # the altitude reading on the ground (first attempt)
        for attempt in range(1, attempts + 1):
            logger.info("takeoff attempt %d/%d to %.2f m", attempt, attempts, altitude)
            port.events.emit("phase", name="arming", attempt=attempt, altitude=altitude)
            deadline = clock.monotonic() + timeout
            try:
                await self._arm_until(deadline)
            except (CommandRejectedError, CommandTimeoutError, TimeoutError) as exc:
                last_reason = f"arming failed: {exc}"
                logger.warning("takeoff attempt %d: %s", attempt, last_reason)
                continue
            # The heartbeats since the arm was accepted: over a lossy link none may have
            # arrived yet, and the last one still says "disarmed" (from before the arm).
            armed_seq = port.telemetry.state.sequence
            port.events.emit("phase", name="spin_up")
            await clock.sleep(self._SPIN_UP_DELAY)
            if attempt == 1 or not port.has_takeoff_pose:
                port.capture_takeoff_pose()
            read_alt = port.altitude_reader(altitude)
            start_alt = read_alt()
            if ground is None:
                ground = start_alt
            if start_alt is None:
                last_reason = "no altitude reading (no rangefinder, local pose or rel_alt)"
                logger.warning("takeoff attempt %d: %s", attempt, last_reason)
                await self._safe_disarm()
                continue
            try:
                await port.commands.takeoff(altitude)
            except (CommandRejectedError, CommandTimeoutError) as exc:
                last_reason = f"takeoff command failed: {exc}"
                logger.warning("takeoff attempt %d: %s", attempt, last_reason)
                await self._safe_disarm()
                continue
            port.events.emit("phase", name="climb", start_alt=start_alt, altitude=altitude)
            # liftoff is awaited for ``timeout`` from the command, the settle for ``timeout``
            # from liftoff: an arming wait does not eat into the climb
            outcome = await self.wait_takeoff_settle(
                altitude,
                start_alt,
                read_alt,
                clock.monotonic() + timeout,
                armed_seq=armed_seq,
                ground=ground,
                settle_timeout=timeout,
            )
            if outcome == "settled":
                if adjust_altitude:
                    await port.climb_to(altitude, precision)
                logger.info("takeoff complete at %.2f m", read_alt() or float("nan"))
                port.events.emit("phase", name="takeoff_complete")
                return True
            if outcome == "lifted":
                raise TakeoffError(
                    f"takeoff to {altitude:.2f} m lifted off but did not settle within "
                    f"{timeout:.0f} s; the vehicle is airborne (not disarmed): land it or "
                    "raise the timeout / _SETTLE_VELOCITY"
                )
            last_reason = (
                "disarmed during the climb" if outcome == "disarmed" else "no liftoff detected"
            )
            logger.warning("takeoff attempt %d: %s; disarming and retrying", attempt, last_reason)
            port.events.emit("phase", name="retry", reason=last_reason)
            await self._safe_disarm()
        raise TakeoffError(
            f"takeoff to {altitude:.2f} m failed after {attempts} attempt(s): {last_reason}"
        )

    ARM_WAIT_REPORT: float = 5.0
    """While the vehicle is not armable yet: one log line when the wait starts (with the
    autopilot's reason), an update this often (s), one line when it is done."""

    async def _arm_until(self, deadline: float) -> None:
        """Arm (firmware mode + arm), retrying rejections until ``deadline``."""
        port = self._port
        clock = port.clock
        started: float | None = None
        next_report = 0.0
        while True:
            try:
                await port.commands.arm()
            except (CommandRejectedError, CommandTimeoutError) as exc:
                now = clock.monotonic()
                reason = _refusal_reason(exc)
                if now + 1.0 >= deadline:
                    raise
                if started is None:
                    started, next_report = now, now + self.ARM_WAIT_REPORT
                    logger.info("waiting for the vehicle to become armable: %s", reason)
                elif now >= next_report:
                    next_report += self.ARM_WAIT_REPORT
                    logger.info("still not armable after %.0f s: %s", now - started, reason)
                else:
                    logger.debug("arming refused (%s); retrying", reason)
                port.events.emit("progress", task="arming", waited=now - started, reason=reason)
                await clock.sleep(1.0)
                continue
            if started is not None:
                logger.info("armed after waiting %.0f s", clock.monotonic() - started)
            return

    async def _safe_disarm(self) -> None:
        try:
            await self._port.commands.disarm()
        except (CommandRejectedError, CommandTimeoutError) as exc:
            logger.warning("disarm after a failed takeoff attempt was refused: %s", exc)

    async def wait_takeoff_settle(
        self,
        target: float,
        start_alt: float,
        read_alt: Callable[[], float | None],
        deadline: float,
        *,
        armed_seq: int | None = None,
        ground: float | None = None,
        settle_timeout: float | None = None,
    ) -> str:
        """Poll until the climb settles. Returns "settled", "lifted" (timeout after
        liftoff), "no_liftoff" or "disarmed".

        ``target`` is a height above ``ground`` (the reading on the ground; default
        ``start_alt``). ``deadline``: for the liftoff; once lifted off, with
        ``settle_timeout`` the climb has that long from the liftoff to settle.
        ``armed_seq``: the state topic's sequence when the arm was accepted; only a state
        published after it can say the vehicle disarmed (the one before the arm always
        does, and on a lossy link it can be the latest for seconds). A vehicle found
        already at its target height (a previous attempt's climb went through without an
        acknowledgement) counts as settled."""
        base = start_alt if ground is None else ground
        port = self._port
        clock = port.clock
        window = _Window(self._SETTLE_WINDOW)
        lifted = False
        next_log = clock.monotonic()
        next_poll = clock.monotonic()
        link = LinkWatch(port, "takeoff")
        while True:
            now = clock.monotonic()
            if not (link.steady() or await link.ok()):
                next_poll += self._SETTLE_POLL
                await clock.sleep_until(next_poll)
                continue
            topic = port.telemetry.state
            state = topic.value
            if (
                state is not None
                and not state.armed
                and (armed_seq is None or topic.sequence > armed_seq)
            ):
                return "disarmed"
            alt = read_alt()
            if alt is not None:
                window.add(now, alt)
            med = window.median()
            climb = (med if med is not None else start_alt) - start_alt
            if climb >= self._LIFTOFF_DELTA and not lifted:
                lifted = True
                if settle_timeout is not None:
                    deadline = max(deadline, now + settle_timeout)
            vz = window.speed()
            if now >= next_log:
                port.events.emit("progress", task="climb", climb=climb, goal=target - start_alt)
                logger.info(
                    "climb: %.2f m of %.2f m (alt %.2f, vz %s)",
                    climb,
                    target - start_alt,
                    alt if alt is not None else float("nan"),
                    "n/a" if vz is None else f"{vz:+.2f} m/s",
                )
                next_log = now + self._SETTLE_LOG_INTERVAL
            if med is not None and vz is not None and window.full():
                band = min(self._SETTLE_ALT_TOLERANCE, self._SETTLE_ALT_FRACTION * max(climb, 0.0))
                slow = abs(vz) < self._SETTLE_VELOCITY
                height = med - base
                if slow and lifted and height >= target - band:
                    logger.info("climb settled at %.2f m (vz %+.2f m/s)", height, vz)
                    port.events.emit("phase", name="settled", altitude=med)
                    return "settled"
                found = min(self._SETTLE_ALT_TOLERANCE, self._SETTLE_ALT_FRACTION * target)
                if slow and not lifted and height >= target - found:
                    # Already at the target height: the climb went through before (its
                    # acknowledgement lost), or the vehicle was in the air.
                    logger.info("already at %.2f m of %.2f m: settled", height, target)
                    port.events.emit("phase", name="settled", altitude=med)
                    return "settled"
            if now >= deadline:
                return "lifted" if lifted else "no_liftoff"
            next_poll += self._SETTLE_POLL
            await clock.sleep_until(next_poll)

    # ------------------------------------------------------------------ landing

    async def land(self, timeout: float = 60.0) -> bool:
        """Land and wait for touchdown + FCU confirmation (docs/behaviour.md#landing).

        False on timeout (the drone turns that into ``MotionTimeoutError``)."""
        port = self._port
        if not math.isfinite(timeout) or timeout <= 0.0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        port.require_ready("land")
        clock = port.clock
        read_alt = port.altitude_reader(None)
        start_alt = read_alt()
        await port.commands.land()
        logger.info("landing from %s m", "?" if start_alt is None else f"{start_alt:.2f}")
        port.events.emit("phase", name="landing", start_alt=start_alt)
        return await self.wait_landed(start_alt, read_alt, clock.monotonic() + timeout)

    LAND_DISARM_WAIT: float = 6.0
    """After the landing is confirmed, how long (s) the landing waits for the autopilot's
    own disarm before it disarms the vehicle itself (recorded: ArduPilot disarms about
    0.4 s after reporting ON_GROUND in LAND; PX4 COM_DISARM_LAND, 2 s after its landing
    detection, shown by the next 1 Hz heartbeat up to 1 s later)."""

    async def _wait_disarmed(self) -> None:
        """Until the vehicle is disarmed: the autopilot's auto-disarm, else (after
        :attr:`LAND_DISARM_WAIT`) a disarm command. Raises :class:`MotionError` when the
        vehicle stays armed (the autopilot refused the disarm)."""
        from nectar_async.errors import MotionError

        port = self._port
        clock = port.clock
        start = clock.monotonic()
        end = start + self.LAND_DISARM_WAIT
        while port.armed and clock.monotonic() < end:
            await clock.sleep(self._SETTLE_POLL)
        if not port.armed:
            logger.info("disarmed %.1f s after the landing", clock.monotonic() - start)
            return
        logger.info("still armed %.0f s after the landing: disarming", self.LAND_DISARM_WAIT)
        try:
            await port.commands.disarm()
        except (CommandRejectedError, CommandTimeoutError) as exc:
            raise MotionError(
                f"landed (the autopilot says so) but still armed: the disarm was refused ({exc})"
            ) from exc
        end = clock.monotonic() + 2.0  # a heartbeat confirming it (lost ones included)
        while port.armed and clock.monotonic() < end:
            await clock.sleep(self._SETTLE_POLL)
        if port.armed:
            raise MotionError("landed (the autopilot says so) but still armed after the disarm")

    async def wait_landed(
        self, start_alt: float | None, read_alt: Callable[[], float | None], deadline: float
    ) -> bool:
        """Velocity touchdown, then FCU confirmation; False at ``deadline``."""
        port = self._port
        clock = port.clock
        window = _Window(self._LAND_SETTLE_WINDOW)
        touchdown = False
        next_log = clock.monotonic()
        next_poll = clock.monotonic()
        link = LinkWatch(port, "land")
        while True:
            now = clock.monotonic()
            if not (link.steady() or await link.ok()):
                next_poll += self._SETTLE_POLL
                await clock.sleep_until(next_poll)
                continue
            state = port.telemetry.state.value
            disarmed = state is not None and not state.armed
            alt = read_alt()
            if alt is not None:
                window.add(now, alt)
                if start_alt is None:
                    start_alt = alt
            if not touchdown:
                med = window.median()
                vz = window.speed()
                descended = med is not None and (
                    (start_alt is not None and start_alt - med > self._LIFTOFF_DELTA)
                    or med < self._LANDED_THRESHOLD
                )
                if disarmed or (
                    descended
                    and window.full()
                    and vz is not None
                    and abs(vz) < self._LAND_STOP_VELOCITY
                ):
                    touchdown = True
                    logger.info("touchdown detected (alt %s)", "?" if med is None else f"{med:.2f}")
                    port.events.emit("phase", name="touchdown")
                elif now >= next_log:
                    if alt is not None and start_alt is not None:
                        port.events.emit("progress", task="land", altitude=alt, start=start_alt)
                    logger.info(
                        "descending: alt %s, vz %s",
                        "?" if alt is None else f"{alt:.2f} m",
                        "n/a" if vz is None else f"{vz:+.2f} m/s",
                    )
                    next_log = now + self._SETTLE_LOG_INTERVAL
            if touchdown:
                no_flight_state = port.telemetry.landed_state.sequence == 0 and (
                    state is None or state.system_status is SystemStatus.UNINIT
                )
                if self.is_fcu_landed() or no_flight_state:
                    logger.info("landed (FCU confirmed; armed=%s)", port.armed)
                    port.events.emit("phase", name="landed")
                    await self._wait_disarmed()
                    return True
            if now >= deadline:
                logger.warning(
                    "land: timeout (touchdown %s, FCU landed %s)", touchdown, self.is_fcu_landed()
                )
                return False
            next_poll += self._SETTLE_POLL
            await clock.sleep_until(next_poll)


def _refusal_reason(exc: Exception) -> str:
    """What the autopilot said (its STATUSTEXTs) or the result, for one log line."""
    if isinstance(exc, CommandRejectedError):
        return exc.detail or exc.result_name
    return "no answer to the arm command"
