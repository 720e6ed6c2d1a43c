"""Injectable faults of one simulated vehicle, all seedable (docs/simulator.md, "Faults")."""

from __future__ import annotations

import random
from dataclasses import dataclass, field


@dataclass
class LinkFaults:
    uplink_loss: float = 0.0
    downlink_loss: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    outage_until: float = 0.0

    def in_outage(self, now: float) -> bool:
        return now < self.outage_until

    def delay(self, rng: random.Random) -> float:
        if self.latency <= 0.0 and self.jitter <= 0.0:
            return 0.0
        return max(
            0.0, self.latency + (rng.uniform(-self.jitter, self.jitter) if self.jitter else 0)
        )


@dataclass
class SensorFaults:
    gps_lost: bool = False
    gps_noise: float = 0.0  # 1-sigma horizontal metres on GPS_RAW_INT
    ekf_drift: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s of estimate drift (ENU)
    spike_probability: float = 0.0  # per rangefinder sample
    spike_amplitude: tuple[float, float] = (0.2, 0.3)


@dataclass
class CommandFaults:
    # queue of (command id or None for any, MAV_RESULT)
    refuse: list[tuple[int | None, int]] = field(default_factory=list)
    fail_liftoffs: int = 0

    def take_refusal(self, command: int) -> int | None:
        for i, (cmd, result) in enumerate(self.refuse):
            if cmd is None or cmd == command:
                del self.refuse[i]
                return result
        return None
