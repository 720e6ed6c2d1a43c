"""Indoor flight on a vision pose (VIO), with the indoor PID preset and a LIDAR altitude.

    nectar-async sim --vio &      # a VIO component publishes ODOMETRY (compid 197)
    python examples/indoor_vision.py [URL]

With ``is_indoor=True`` the pose source is VISION: the PID navigates on the raw
vision pose; ArduPilot gets an EKF origin when it has none.
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async
from nectar_async import AltitudeSource, MoveReference, NavigationMethod

DEFAULT_URL = "udpin://0.0.0.0:14540"


async def main(url: str = DEFAULT_URL) -> None:
    async with nectar_async.connect(url, is_indoor=True) as drone:
        await drone.vision_pose.wait_value(10.0)
        await drone.takeoff(1.2)
        await drone.move_to(x=1.5)  # PID on the vision pose
        await drone.move_to(z=1.0, reference=MoveReference.TAKEOFF,
                            altitude_source=AltitudeSource.LIDAR)  # fmt: skip
        await drone.move_to(x=-1.5, method=NavigationMethod.POSITION)  # local setpoint
        v = drone.vision_pose.get()
        print(f"vision pose ({v.x:+.2f}, {v.y:+.2f}, {v.z:+.2f}) m")
        await drone.land()


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1] if len(sys.argv) > 1 else DEFAULT_URL)
